"""Tasks of the prioritized whole-body IK (paper sec. II-C, eq. 9-17, and eq. 29).

Every task maps the robot's state to a desired change r (per control tick, see
:mod:`controller.settings`) and a Jacobian J with ``nv`` columns w.r.t. pinocchio's
generalised velocity v, so that J dq ~ r for the tangent step dq of one tick (eq. 9):

- ``compute_error(kin, q)``: the task error e (units in each class), ``(dim,)``;
- ``compute_jacobian(kin, q)``: de/dv up to sign, ``(dim, nv)``, so that the command is
  r = gain * e and J dq = r drives e down;
- ``compute(kin, q)``: ``(r, J)`` at once (what :func:`controller.solve_ik.solve_ik` calls).

``kin`` is a :class:`motionmesh.kinematics.RobotKinematics` already updated at ``q``
(``kin.update(q)``, Jacobians on). Returned arrays are reused buffers: copy to keep them.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from controller.tasks.com_task import ComTask, SupportMargin, point_in_polygon, support_polygon
from controller.tasks.environment_collision_task import BoxObstacle, EnvironmentCollisionTask
from controller.tasks.feet_task import FeetTask
from controller.tasks.mesh_task import MeshResidualTask, MeshTask
from controller.tasks.posture_task import PostureTask
from controller.tasks.self_collision_task import SelfCollisionTask, segment_closest_points


class Task(Protocol):
    """What :func:`controller.solve_ik.solve_ik` needs from a task."""

    dim: int
    gain: float
    lm_damping: float  # mu: adds mu |r| to its stage's damping (see solve_ik)

    def compute_error(self, kin, q: np.ndarray) -> np.ndarray: ...

    def compute_jacobian(self, kin, q: np.ndarray) -> np.ndarray: ...

    def compute(self, kin, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


__all__ = [
    "Task",
    "ComTask",
    "BoxObstacle",
    "EnvironmentCollisionTask",
    "FeetTask",
    "MeshTask",
    "MeshResidualTask",
    "PostureTask",
    "SelfCollisionTask",
    "support_polygon",
    "SupportMargin",
    "point_in_polygon",
    "segment_closest_points",
]
