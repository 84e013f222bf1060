"""Named postures beyond half-sitting: the seated robot of the paper's sitting experiment.

Shared by the controller (which locks the legs there) and the robot bridge (which seats the
simulated robot there), so both agree on one posture.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from motionmesh.kinematics import RobotKinematics

#: Seated leg angles (rad): hips flexed ~90 deg, knees ~90 deg (clipped into the limits).
SEATED_HIP_PITCH = np.radians(-90.0)
SEATED_KNEE_PITCH = np.radians(90.0)
#: Seated angles stay this far inside the joint limits, rad.
SEATED_LIMIT_MARGIN = np.radians(1.0)


def leg_joint_names(kin: RobotKinematics) -> tuple[str, ...]:
    """The joints between the base and the soles (``joint_names`` order)."""
    model = kin.model
    names = set()
    for fid in kin.sole_frame_ids:
        joint = model.frames[fid].parentJoint
        while joint > 1:  # joint 1 is the free flyer
            names.add(model.names[joint])
            joint = model.parents[joint]
    return tuple(n for n in kin.robot.joint_names if n in names)


def _pitch_chain(kin: RobotKinematics, sole_frame: int) -> list[str]:
    # the pitch (about y) joints from the hip down to the sole: hip, knee, ankle
    model = kin.model
    chain = []
    joint = model.frames[sole_frame].parentJoint
    while joint > 1:
        chain.append(joint)
        joint = model.parents[joint]
    return [model.names[j] for j in reversed(chain) if model.joints[j].shortname() == "JointModelRY"]


def sitting_configuration(kin: RobotKinematics) -> np.ndarray:
    """Pinocchio q of the seated posture (the paper's sitting experiment).

    Upper body at half-sitting; in each leg hip pitch ~ -90 deg, knee ~ +90 deg, ankle pitch
    = -(hip + knee) so the soles stay level, each clipped into its limits (HRP-4's hip pitch
    stops at -77 deg, so its thighs are 13 deg short of horizontal); other leg joints 0.
    Base upright, translated so the soles' midpoint is at the world origin (the seat is
    under the waist; the object frames of the models assume this origin).
    """
    robot, model = kin.robot, kin.model
    angles = np.array(robot.half_sitting, dtype=float)
    index = {n: k for k, n in enumerate(robot.joint_names)}
    for name in leg_joint_names(kin):
        angles[index[name]] = 0.0

    def clipped(name, value):
        k = index[name]
        return float(np.clip(value, robot.lower[k] + SEATED_LIMIT_MARGIN, robot.upper[k] - SEATED_LIMIT_MARGIN))

    for fid in kin.sole_frame_ids:
        pitch = _pitch_chain(kin, fid)
        if len(pitch) < 3:
            raise ValueError(f"{robot.name}: expected hip, knee and ankle pitch joints in each leg, got {pitch}")
        hip, knee, ankle = pitch[:3]
        angles[index[hip]] = clipped(hip, SEATED_HIP_PITCH)
        angles[index[knee]] = clipped(knee, SEATED_KNEE_PITCH)
        angles[index[ankle]] = clipped(ankle, -(angles[index[hip]] + angles[index[knee]]))
    q = kin.configuration(np.zeros(3), [0.0, 0.0, 0.0, 1.0], angles)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    soles = [data.oMf[fid].translation for fid in kin.sole_frame_ids]
    q[:3] -= (soles[0] + soles[1]) / 2
    return q
