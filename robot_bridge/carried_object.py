"""Where a box is that the robot carries and nothing tracks: an estimate for a robot's backend.

The controller needs to know whether the object is held (:mod:`controller.object_points`: a
held object's measured pose is the robot's own doing, so its mesh follows the plan instead)
and, while it is free, where it is. The simulation measures both; a robot without a grasp
sensor or object tracking does not. :class:`CarriedObject` guesses them from the palms: the box
is held once both palms are within ``engage_m`` of its sides, then moves rigidly with the
hands (their midpoint, and the yaw of the line between them; it stays level, as the scene puts
it), and is let go, where it then is, once the palms are ``open_m`` farther apart than when they
took hold. This is the
simulation's grasp assist (:class:`robot_bridge.scene.GraspAssist`) without the physics.
Units: m; quaternions x, y, z, w.
"""

from __future__ import annotations

import numpy as np

from motionmesh.geometry import matrix_quaternion, quaternion_matrix

#: Both palms this close to the box (its surface, as the task's box is sized) engage the hold, m:
#: HRP-4's palms, fed a box that stays on the table, close to 2.3 cm of its sides on the box task's
#: model (the sponge pads' thickness) and lift from there; 4 cm leaves room for a real hand.
ENGAGE_M = 0.04
#: The palms this much farther apart than when they took hold let the box go, m (a held box
#: moves with the hands, so their distance to it says nothing: their opening does).
OPEN_M = 0.03


def _hands_frame(palms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotation (3, 3), origin (3,)): y from the right palm to the left, z up, x forward."""
    across = palms[0] - palms[1]
    across[2] = 0.0
    norm = np.linalg.norm(across)
    y = across / norm if norm > 1e-9 else np.array([0.0, 1.0, 0.0])
    z = np.array([0.0, 0.0, 1.0])
    return np.column_stack([np.cross(y, z), y, z]), palms.mean(axis=0)


class CarriedObject:
    """A box's pose and whether it is held, from the palms (module docstring).

    Args:
        position, quaternion_xyzw: where the box stands at the start.
        half_extents: (3,) the box's half sizes in its frame, m.
        engage_m, open_m: the palms' distance to the box that engages the hold, and their
            opening that releases it.
    """

    def __init__(self, position, quaternion_xyzw, half_extents, engage_m: float = ENGAGE_M, open_m: float = OPEN_M):
        if not (engage_m > 0 and open_m > 0):
            raise ValueError("engage_m and open_m must be > 0")
        self.position = np.asarray(position, dtype=float).copy()
        self.quaternion = np.asarray(quaternion_xyzw, dtype=float).copy()
        self.half = np.asarray(half_extents, dtype=float)
        self.engage_m, self.open_m = float(engage_m), float(open_m)
        self.held = False
        self._grip = None  # (box rotation, box offset) in the hands' frame, palms' separation

    def distances(self, palms: np.ndarray) -> np.ndarray:
        """(2,) each palm's distance to the box's surface (0 inside it), m."""
        rotation = quaternion_matrix(self.quaternion)
        local = (np.asarray(palms, dtype=float) - self.position) @ rotation
        return np.linalg.norm(np.maximum(np.abs(local) - self.half, 0.0), axis=1)

    def update(self, palms, measured=None) -> tuple[tuple[np.ndarray, np.ndarray], bool]:
        """The box's ((position, quaternion), held) with the palms (2, 3) where they are now;
        ``measured``: the box's pose as a tracker sees it, which then stands and only whether
        it is held is guessed."""
        palms = np.asarray(palms, dtype=float)
        if measured is not None:
            self.position, self.quaternion = (np.asarray(v, dtype=float).copy() for v in measured)
        if len(palms) != 2:
            return (self.position.copy(), self.quaternion.copy()), False
        separation = float(np.linalg.norm(palms[0] - palms[1]))
        rotation, origin = _hands_frame(palms)
        if not self.held and self.distances(palms).max() < self.engage_m:
            box = quaternion_matrix(self.quaternion)
            self._grip = (rotation.T @ box, rotation.T @ (self.position - origin), separation)
            self.held = True
        elif self.held and separation > self._grip[2] + self.open_m:
            self.held = False
        if self.held and measured is None:
            box_rotation, box_offset, _ = self._grip
            self.position = origin + rotation @ box_offset
            self.quaternion = matrix_quaternion(rotation @ box_rotation)
        return (self.position.copy(), self.quaternion.copy()), self.held
