"""The base pose of a robot that measures only its joints: legged odometry on fixed soles.

A ros2_control robot without an IMU and odometry reports its joint angles only, but the
controller's kinematics (the distance mesh in the world frame, the balance and fixed-feet tasks)
need the base's pose. The soles do not move (the fixed-feet task is the controller's first
priority, and the bridge keeps the robot standing), so the base is where the soles, kept
where they stood, put it:

    T_world_base = T_world_sole(0) * inverse(T_base_sole(q))

averaged over both soles (positions averaged, orientations as the normalised sum of their
quaternions). At :meth:`SoleOdometry.reset` the robot is taken upright (base quaternion
identity, as nothing measures a tilt) with the soles' midpoint at the world origin on the floor,
where the simulation stands it (:func:`motionmesh.robots.registry.half_sitting_configuration`).
Units: m, quaternions x, y, z, w.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from motionmesh.geometry import matrix_quaternion, quaternion_matrix
from motionmesh.robots.registry import RobotDescription, build_pinocchio_model


class SoleOdometry:
    """Base pose from the joint angles, the soles held where they stood (module docstring)."""

    def __init__(self, robot: RobotDescription):
        self.model = build_pinocchio_model(robot)
        self.data = self.model.createData()
        self.sole_ids = [self.model.getFrameId(name) for name in robot.sole_frames]
        #: the palms (the ``l_hand`` / ``r_hand`` keypoints) where the robot has them
        self.palm_ids = [self.model.getFrameId(f"mm_{side}_hand") for side in ("l", "r")
                         if self.model.existFrame(f"mm_{side}_hand")]
        self._q = pin.neutral(self.model)  # base at the identity: frames are base-relative
        self._soles_world: list[pin.SE3] | None = None

    def _soles_in_base(self, joints) -> list[pin.SE3]:
        self._q[7:] = joints
        pin.framesForwardKinematics(self.model, self.data, self._q)
        return [self.data.oMf[i].copy() for i in self.sole_ids]

    def reset(self, joints) -> None:
        """Stand here: upright, the soles' midpoint at the world origin (module docstring)."""
        soles = self._soles_in_base(np.asarray(joints, dtype=float))
        shift = -(soles[0].translation + soles[1].translation) / 2
        self._soles_world = [pin.SE3(s.rotation, s.translation + shift) for s in soles]

    def base_pose(self, joints, orientation_xyzw=None) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,) m, quaternion xyzw (4,)) of the base at ``joints`` (rad, joint order);
        :meth:`palms` then gives the palms at this posture. ``orientation_xyzw``: the base's
        measured orientation (an IMU's): then only the position comes from the soles (their
        midpoint kept where it stood), and the tilt and the COM are the measured ones."""
        if self._soles_world is None:
            self.reset(joints)
        soles = self._soles_in_base(np.asarray(joints, dtype=float))
        if orientation_xyzw is not None:
            quat = np.asarray(orientation_xyzw, dtype=float)
            quat = quat / np.linalg.norm(quat)
            rotation = quaternion_matrix(quat)
            position = np.mean([world.translation - rotation @ sole.translation
                                for world, sole in zip(self._soles_world, soles)], axis=0)
        else:
            bases = [world * sole.inverse() for world, sole in zip(self._soles_world, soles)]
            quats = [matrix_quaternion(b.rotation) for b in bases]
            if np.dot(quats[0], quats[1]) < 0:
                quats[1] = -quats[1]
            quat = quats[0] + quats[1]
            quat = quat / np.linalg.norm(quat)
            rotation = quaternion_matrix(quat)
            position = (bases[0].translation + bases[1].translation) / 2
        self._base = pin.SE3(rotation, position)
        return position, quat

    def set_base(self, joints, position, quaternion_xyzw) -> None:
        """A measured base pose (odometry) at ``joints``, for :meth:`palms`."""
        self._soles_in_base(np.asarray(joints, dtype=float))  # the frames at this posture
        self._base = pin.SE3(quaternion_matrix(quaternion_xyzw), np.asarray(position, dtype=float))

    def palms(self) -> np.ndarray:
        """(2, 3) world positions of the left and right palm at the last :meth:`base_pose`, m
        ((0, 3) for a robot without hand keypoints)."""
        return np.array([self._base.act(self.data.oMf[i].translation) for i in self.palm_ids]).reshape(-1, 3)
