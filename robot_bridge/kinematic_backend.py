"""An ideal position-controlled robot: the kinematic backend of ``motionmesh reproduce``.

Each period its joints reach the targets its safety filter lets through (the same
:class:`~robot_bridge.safety.SafetyFilter` as the simulation's), with no dynamics: what the
paper's kinematic reproductions are. The controller talks to it through the same
:class:`~robot_bridge.backend.RobotBackend` interface as to PyBullet or a robot, and never knows
which.

The base, which no joint drives:

* ``base="soles"`` (standing): the robot stands on its first sole where it stood at
  activation; the base follows from the joints (the controller's feet task keeps the other
  sole within a fraction of a millimetre);
* ``base="fixed"`` (sitting, welded on a seat; or constraints off, where the controller holds
  the base: Fig. 6, left): the base stays where it is.

Objects follow a script of the robot's time, the environment moving them (the box as it was
demonstrated, shifted by the run's offset); ``objects_held`` says True throughout: the object
moves as planned, so the controller's mesh sees the plan anchored where the object really is
(:class:`controller.object_points.ObjectPoints`), as the paper's kinematic runs do.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import RobotDescription
from robot_bridge.backend import DEFAULT_PERIOD_S, BackendDescription, RobotBackend, RobotState
from robot_bridge.safety import SafetyFilter

BASES = ("soles", "fixed")


class KinematicBackend(RobotBackend):
    """The ideal position-controlled robot of the module docstring.

    Args:
        robot: the robot description.
        initial_q: (nq,) pinocchio configuration it starts in (half-sitting, seated).
        base: ``soles`` or ``fixed`` (module docstring).
        objects: object name -> (k, 3) its points in its own frame, m (the meta's).
        object_script: ``time_s -> {name: (position (3,), quaternion xyzw (4,))}``, the objects'
            poses at the robot's time; None for a scene without objects.
        period_s: the control period, s.
        safety: keyword arguments for :class:`SafetyFilter`.
    """

    kind = "kinematic"

    def __init__(self, robot: RobotDescription, initial_q: np.ndarray, base: str = "soles",
                 objects: dict[str, np.ndarray] | None = None,
                 object_script: Callable[[float], dict] | None = None, period_s: float = DEFAULT_PERIOD_S,
                 safety: dict | None = None):
        super().__init__(robot.joint_names, period_s)
        if base not in BASES:
            raise ValueError(f"base must be one of {BASES}, got {base!r}")
        if bool(objects) != (object_script is not None):
            raise ValueError("objects and their script come together")
        self.robot, self.base = robot, base
        self.kin = RobotKinematics(robot, ())
        q = np.asarray(initial_q, dtype=float)
        if q.shape != (self.kin.nq,) or not np.all(np.isfinite(q)):
            raise ValueError(f"initial_q must be a finite ({self.kin.nq},) configuration")
        self._q0 = q.copy()
        self.objects = {name: np.asarray(points, dtype=float).reshape(-1, 3) for name, points in (objects or {}).items()}
        self.object_script = object_script
        self.safety = SafetyFilter(robot, period_s, **(safety or {}))
        self._q = q.copy()
        self._joints = self.kin.joint_angles(q)
        self._seq = 0
        self._sole_in_world = None  # the standing sole's placement (base "soles")

    def description(self) -> BackendDescription:
        """Its objects' points, no obstacles (the paper's kinematic runs have no table), and the
        base pose measured (computed)."""
        return BackendDescription({name: p.copy() for name, p in self.objects.items()}, [], base_pose=True)

    # -- lifecycle ------------------------------------------------------------------------
    def _on_configure(self) -> None:
        self._q = self._q0.copy()
        self._joints = self.kin.joint_angles(self._q)

    def _on_activate(self) -> None:
        self._seq = 0
        self.kin.update(self._q, jacobians=False)
        self._sole_in_world = self.kin.frame_placement(self.kin.sole_frame_ids[0]).copy()
        self.safety.reset(posture=self._joints.copy(), restart_seq=True)
        self.safety.observe_state(self._seq)

    def _on_shutdown(self) -> None:
        pass

    # -- cycle ------------------------------------------------------------------------------
    def _read(self) -> RobotState:
        time_s = self._seq * self.period_s
        poses = self.object_script(time_s) if self.object_script is not None else {}
        return RobotState(seq=self._seq, time_s=time_s, joint_positions=self._joints.copy(),
                          joint_velocities=np.zeros(len(self._joints)), base_position=self._q[:3].copy(),
                          base_quaternion_xyzw=self._q[3:7].copy(), object_poses=poses,
                          objects_held=True if self.objects else None)

    def _write(self, joint_position_targets, seq: int | None) -> bool:
        return self.safety.check(joint_position_targets, self._seq if seq is None else seq).accepted

    def _step(self) -> None:
        self._joints = np.asarray(self.safety.tick(), dtype=float).copy()
        q = self.kin.configuration(self._q[:3], self._q[3:7], self._joints)
        if self.base == "soles":
            q = self._on_the_sole(q)
        self._q = q
        self._seq += 1
        self.safety.observe_state(self._seq)

    def estop(self) -> None:
        self.safety.estop()

    def reset_estop(self) -> None:
        self.safety.reset(posture=self._joints.copy())

    def _on_the_sole(self, q: np.ndarray) -> np.ndarray:
        """``q`` with its base moved so that the standing sole is where it stood at activation."""
        self.kin.update(q, jacobians=False)
        sole_now = self.kin.frame_placement(self.kin.sole_frame_ids[0])
        correction = self._sole_in_world * sole_now.inverse()  # in the world: the sole now onto the sole then
        out = q.copy()
        out[:7] = pin.SE3ToXYZQUAT(correction * pin.XYZQUATToSE3(q[:7]))
        return out
