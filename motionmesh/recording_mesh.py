"""What a recording draws of the distance mesh and of balance: the edges as line segments
coloured by their weight W_t (eq. 4) or by their relative error against the prototype d^_t
(eq. 2), and the COM's ground projection in the support polygon.

Pure numpy (plus matplotlib's colour maps): a run's recording (:mod:`motionmesh.recording`)
and a model's (``motionmesh model view``) share it, and a test can check a colour against a
known weight.
"""

from __future__ import annotations

import numpy as np

from motionmesh.geometry import quaternion_matrix
from motionmesh.support import signed_distance_to_polygon, support_polygon

#: Relative error |d - d^_t| / d^_t drawn at the red end of the error layer.
ERROR_FULL_SCALE = 0.2
#: Colour of the edges left out of the cost (``edge_fixed``): grey, thin.
FIXED_EDGE_COLOUR = (110, 110, 110)
#: Shorter prototype distances than this count as this in the relative error, m (touching
#: points: a 1 mm error on a 2 mm distance is not a 50 % miss).
ERROR_FLOOR_M = 0.01


class MeshColours:
    """Edge colours of one model: weights on a log scale over the model's own range (viridis:
    dark = low weight, yellow = high), errors from green (0) to red (``ERROR_FULL_SCALE``).

    Args:
        model: a :class:`~motionmesh.model_artifact.MeshModel`.
    """

    def __init__(self, model):
        import matplotlib

        self.model = model
        self.fixed = np.asarray(model.edge_fixed, dtype=bool)
        free = model.weights[:, ~self.fixed] if (~self.fixed).any() else model.weights
        positive = free[free > 0]
        #: log10 of the weights at the dark and the bright end of the map
        self.log_range = (float(np.log10(positive.min())), float(np.log10(positive.max()))) if positive.size \
            else (0.0, 1.0)
        self._weight_map = matplotlib.colormaps["viridis"]
        self._error_map = matplotlib.colormaps["RdYlGn_r"]

    def frame_index(self, frame: float) -> int:
        return int(np.clip(round(float(frame)), 0, self.model.n_frames - 1))

    def weight_colours(self, frame: float) -> np.ndarray:
        """(E, 3) uint8: each edge's W_t at ``frame`` on the viridis map; fixed edges grey."""
        lo, hi = self.log_range
        w = self.model.weights[self.frame_index(frame)]
        level = (np.log10(np.maximum(w, 10.0 ** lo)) - lo) / max(hi - lo, 1e-12)
        return self._paint(self._weight_map, level)

    def relative_errors(self, lengths: np.ndarray, frame: float) -> np.ndarray:
        """(E,) |d - d^_t| / max(d^_t, ``ERROR_FLOOR_M``) of measured edge lengths (E,), m."""
        prototype = self.model.prototype[self.frame_index(frame)]
        return np.abs(np.asarray(lengths, dtype=float) - prototype) / np.maximum(prototype, ERROR_FLOOR_M)

    def error_colours(self, lengths: np.ndarray, frame: float) -> np.ndarray:
        """(E, 3) uint8: green where the edge has its prototype length, red at
        ``ERROR_FULL_SCALE`` relative error and beyond; fixed edges grey."""
        return self._paint(self._error_map, self.relative_errors(lengths, frame) / ERROR_FULL_SCALE)

    def _paint(self, colour_map, level: np.ndarray) -> np.ndarray:
        rgb = (np.asarray(colour_map(np.clip(level, 0.0, 1.0)))[:, :3] * 255).round().astype(np.uint8)
        rgb[self.fixed] = FIXED_EDGE_COLOUR
        return rgb


def edge_segments(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(E, 2, 3) the edges' end points, from points (n, 3) and edges (E, 2)."""
    return np.asarray(points, dtype=float)[np.asarray(edges)]


def object_world_points(local_points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(k, 3) an object's points in the world from its pose (x y z qx qy qz qw)."""
    pose = np.asarray(pose, dtype=float)
    return pose[:3] + np.asarray(local_points, dtype=float) @ quaternion_matrix(pose[3:7]).T


def balance(kin, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(COM (3,), support polygon (k, 2), the COM's signed distance inside it, m) at q, both
    soles on the ground (as the controller's balance task assumes)."""
    kin.update(q, jacobians=False)
    com = kin.center_of_mass(q)
    polygon = support_polygon([kin.frame_placement(f) for f in kin.sole_frame_ids], kin.robot.sole_size)
    return com, polygon, float(signed_distance_to_polygon(com[:2], polygon))
