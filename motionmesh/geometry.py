"""Geometry shared by the controller, the metrics and the robot-model tools."""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def segment_closest_points(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray):
    """Closest points between segments p1-q1 and p2-q2, vectorised over the first axis.

    Ericson, *Real-Time Collision Detection*, 5.1.9 (clamped, handles parallel and
    degenerate segments).

    Args:
        p1, q1, p2, q2: (P, 3) segment end points.

    Returns:
        (c1, c2, s, t): the closest points (P, 3) and their parameters in [0, 1] (P,).
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("pk,pk->p", d1, d1)
    e = np.einsum("pk,pk->p", d2, d2)
    f = np.einsum("pk,pk->p", d2, r)
    c = np.einsum("pk,pk->p", d1, r)
    b = np.einsum("pk,pk->p", d1, d2)
    a_ok, e_ok = a > _EPS, e > _EPS
    a_safe, e_safe = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    general = denom > 1e-12 * np.maximum(a * e, _EPS)
    s = np.where(general, np.clip((b * f - c * e) / np.where(general, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e_safe
    # t outside [0, 1]: clamp it and recompute s for the clamped t
    s = np.where(t < 0, np.clip(-c / a_safe, 0.0, 1.0), np.where(t > 1, np.clip((b - c) / a_safe, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # degenerate segments (single points)
    both = a_ok & e_ok
    s = np.where(both, s, np.where(a_ok, np.clip(-c / a_safe, 0.0, 1.0), 0.0))
    t = np.where(both, t, np.where(e_ok, np.clip(f / e_safe, 0.0, 1.0), 0.0))
    c1 = p1 + s[:, None] * d1
    c2 = p2 + t[:, None] * d2
    return c1, c2, s, t


def segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """Distance (m) between segments p0-p1 and q0-q1; (..., 3) arrays broadcast."""
    p0, p1, q0, q1 = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (p0, p1, q0, q1)))
    shape = p0.shape[:-1]
    c1, c2, _, _ = segment_closest_points(*(x.reshape(-1, 3) for x in (p0, p1, q0, q1)))
    return np.linalg.norm(c1 - c2, axis=-1).reshape(shape)


def fit_rotation(local: np.ndarray, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rigid pose (R (3, 3), t (3,)) best mapping points given in a body's frame onto their
    world positions, world ~ local @ R^T + t, by least squares (Kabsch): marker noise and
    averaged prototypes do not matter. ``local`` and ``world``: (k, 3), k >= 3 not collinear."""
    local = np.asarray(local, dtype=float)
    world = np.asarray(world, dtype=float)
    local_centre, world_centre = local.mean(axis=0), world.mean(axis=0)
    h = (local - local_centre).T @ (world - world_centre)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, world_centre - rot @ local_centre


def quaternion_matrix(quaternion_xyzw) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion x, y, z, w (normalised here)."""
    x, y, z, w = np.asarray(quaternion_xyzw, dtype=float) / np.linalg.norm(quaternion_xyzw)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_quaternion(rotation) -> np.ndarray:
    """(4,) unit quaternion x, y, z, w of a (3, 3) rotation (the inverse of :func:`quaternion_matrix`)."""
    import pinocchio as pin

    return np.array(pin.Quaternion(np.asarray(rotation, dtype=float)).coeffs())
