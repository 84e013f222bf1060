"""Which object points the controller's mesh sees each tick (environment adaption, sec. III).

The bridge measures each object's pose; the object's points (the model's object points, e.g.
the box's eight corners ``box_c{k}``) are fixed in it (the meta's ``objects[].points``). So

* while the object is free (before the grasp, after the release) the mesh sees the measured
  points: the hands go for the box wherever it really is;
* while it is held, the measured pose is a consequence of the robot's own hands, and feeding it
  back closes a positive loop (the hand-object distances the mesh cannot reach push the hands,
  the held box moves with them, the error never shrinks: a physics run threw the box over the
  robot's head within a second). The mesh then sees the task's planned points for this tick,
  moved by the rigid transform that took the planned object onto the real one when the grasp
  took hold.

Controller policy, so it lives here and not in the bridge (the bridge only says whether the
object is held, where its backend knows: a grasp sensor, or contact).
"""

from __future__ import annotations

import numpy as np

from motionmesh.geometry import fit_rotation, quaternion_matrix


class ObjectPoints:
    """Object points for the mesh, from one measured object's pose (module docstring).

    Args:
        local_points: (k, 3) the object's points in its own frame, m (the model's order).
    """

    def __init__(self, local_points: np.ndarray):
        self.local_points = np.asarray(local_points, dtype=float).reshape(-1, 3)
        self._anchor = None  # (R, t): planned -> real when the grasp took hold

    def measured(self, pose: np.ndarray) -> np.ndarray:
        """(k, 3) world points of the object at ``pose`` (x y z qx qy qz qw), m."""
        pose = np.asarray(pose, dtype=float)
        return pose[:3] + self.local_points @ quaternion_matrix(pose[3:7]).T

    def __call__(self, pose: np.ndarray, held: bool, planned: np.ndarray | None = None) -> np.ndarray:
        """This tick's points: measured while free, ``planned`` (k, 3) anchored while ``held``."""
        real = self.measured(pose)
        if planned is None or not held:
            self._anchor = None
            return real
        planned = np.asarray(planned, dtype=float)
        if self._anchor is None:
            # each fitted onto the object's own frame, as the grasp took hold
            rot_real, shift_real = fit_rotation(self.local_points, real)
            rot_plan, shift_plan = fit_rotation(self.local_points, planned)
            rot = rot_real @ rot_plan.T
            self._anchor = (rot, shift_real - rot @ shift_plan)
        rot, shift = self._anchor
        return planned @ rot.T + shift
