"""The support polygon of flat soles and the COM's margin in it (balance, eq. 15), shared by
the controller's metrics and the bridge's watch on the measured state."""

from __future__ import annotations

import numpy as np


def convex_hull_2d(points) -> np.ndarray:
    """(k, 2) convex hull vertices of 2-d points, counter-clockwise (Andrew's monotone chain).

    Collinear points on the hull's edges are dropped.
    """
    pts = np.unique(np.asarray(points, dtype=float).reshape(-1, 2), axis=0)
    if len(pts) <= 2:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for pt in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], pt) <= 1e-15:
            lower.pop()
        lower.append(pt)
    for pt in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], pt) <= 1e-15:
            upper.pop()
        upper.append(pt)
    return np.array(lower[:-1] + upper[:-1])


_PLACEMENT_FORMS = "a pinocchio SE3, a 4x4 matrix or a tuple (position (3,), rotation (3, 3))"


def _placement(sole) -> tuple[np.ndarray, np.ndarray]:
    try:
        if isinstance(sole, tuple) and len(sole) == 2:
            pos, rot = np.asarray(sole[0], dtype=float), np.asarray(sole[1], dtype=float)
            if pos.shape == (3,) and rot.shape == (3, 3):
                return pos, rot
        else:
            m = np.asarray(sole, dtype=float)  # a pinocchio SE3 converts to its homogeneous 4x4
            if m.shape == (4, 4):
                return m[:3, 3], m[:3, :3]
    except (TypeError, ValueError):
        pass
    raise ValueError(f"a sole placement is {_PLACEMENT_FORMS}, got {type(sole).__name__}")


def support_polygon(sole_placements, sole_size: tuple[float, float]) -> np.ndarray:
    """(k, 2) counter-clockwise support polygon of flat soles: the convex hull of the sole
    rectangles' ground projections.

    Args:
        sole_placements: the soles in contact, each a pinocchio SE3, a 4x4 homogeneous matrix
            or (position (3,), rotation (3, 3)); the sole frame has its origin at the sole's
            centre, x along the foot.
        sole_size: (length along x, width along y) of a sole, m (``robot.sole_size``).
    """
    length, width = sole_size
    local = np.array([[sx * length / 2, sy * width / 2, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    corners = []
    for sole in sole_placements:
        pos, rot = _placement(sole)
        corners.append(pos + local @ rot.T)
    if not corners:
        raise ValueError("no soles")
    return convex_hull_2d(np.concatenate(corners)[:, :2])


def signed_distance_to_polygon(point, polygon) -> float:
    """Signed distance (m) of a 2-d point to a convex polygon (k, 2): > 0 inside, < 0 outside."""
    pt = np.asarray(point, dtype=float)
    poly = np.asarray(polygon, dtype=float)
    if len(poly) < 3:
        raise ValueError("a support polygon needs at least 3 vertices")
    a, b = poly, np.roll(poly, -1, axis=0)
    ab, ap = b - a, pt - a
    t = np.clip(np.einsum("ij,ij->i", ap, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    dist = np.linalg.norm(ap - t[:, None] * ab, axis=1).min()
    area2 = np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])  # > 0 for counter-clockwise
    cross = ab[:, 0] * ap[:, 1] - ab[:, 1] * ap[:, 0]
    inside = np.all(cross * np.sign(area2) >= 0)
    return float(dist if inside else -dist)
