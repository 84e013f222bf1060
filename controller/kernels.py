"""The 200 Hz tick's compiled loops (numba): capsule-pair distances and rows (eq. 17), the
residual mesh rows (eq. 5-8), points' rows on a link (eq. 16) and the joint step bounds.

The maths is each task's (its docstring); here it runs as loops compiled by numba, because in
numpy the tick spent its time in hundreds of small array operations: on HRP-4's 221 capsule
pairs the self-collision measure took 340 us against 99 us here, measured side by side, and
the self-collision and mesh tasks together were half the tick. Results agree with the numpy
forms to round-off (tests/test_tasks.py and tests/test_cost.py check them against brute force
and finite differences).

``cache=True``: compiled once per machine into ``__pycache__`` (about 20 s), then loaded.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_EPS = 1e-12


@njit(cache=True)
def _closest_points(w0, w1, a, b, out1, out2):  # pragma: no cover - compiled
    """Closest points of the axes of capsules a and b (rows of w0, w1), Ericson 5.1.9 as
    motionmesh.geometry, in scalars (no temporary arrays: this runs for every pair, every tick)."""
    d1x, d1y, d1z = w1[a, 0] - w0[a, 0], w1[a, 1] - w0[a, 1], w1[a, 2] - w0[a, 2]
    d2x, d2y, d2z = w1[b, 0] - w0[b, 0], w1[b, 1] - w0[b, 1], w1[b, 2] - w0[b, 2]
    rx, ry, rz = w0[a, 0] - w0[b, 0], w0[a, 1] - w0[b, 1], w0[a, 2] - w0[b, 2]
    aa = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    if aa <= _EPS and e <= _EPS:
        s = 0.0
        t = 0.0
    elif aa <= _EPS:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= _EPS:
            t = 0.0
            s = min(max(-c / aa, 0.0), 1.0)
        else:
            bb = d1x * d2x + d1y * d2y + d1z * d2z
            denom = aa * e - bb * bb
            s = min(max((bb * f - c * e) / denom, 0.0), 1.0) if denom > 1e-12 * max(aa * e, _EPS) else 0.0
            t = (bb * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / aa, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((bb - c) / aa, 0.0), 1.0)
    out1[0] = w0[a, 0] + s * d1x
    out1[1] = w0[a, 1] + s * d1y
    out1[2] = w0[a, 2] + s * d1z
    out2[0] = w0[b, 0] + t * d2x
    out2[1] = w0[b, 1] + t * d2y
    out2[2] = w0[b, 2] + t * d2z


@njit(cache=True)
def capsule_distances(rot, pos, frame_of, p0, p1, radius, pairs, row_of, w0, w1, dist, best, closest_a,
                      closest_b):  # pragma: no cover - compiled
    """Per row, the smallest surface distance over its capsule pairs.

    Args:
        rot, pos: (F, 3, 3), (F, 3) world placements of the links carrying capsules.
        frame_of: (C,) link of each capsule; p0, p1: (C, 3) axis ends in the link frame;
            radius: (C,).
        pairs: (P, 2) capsule pairs; row_of: (P,) the row of each.
        w0, w1: (C, 3) out: the axis ends in the world.
        dist: (R,) out: distance of each row, m; best: (R,) out: its closest capsule pair;
        closest_a, closest_b: (R, 3) out: that pair's closest axis points.
    """
    for k in range(len(frame_of)):
        f = frame_of[k]
        for i in range(3):
            w0[k, i] = pos[f, i] + rot[f, i, 0] * p0[k, 0] + rot[f, i, 1] * p0[k, 1] + rot[f, i, 2] * p0[k, 2]
            w1[k, i] = pos[f, i] + rot[f, i, 0] * p1[k, 0] + rot[f, i, 1] * p1[k, 1] + rot[f, i, 2] * p1[k, 2]
    dist[:] = np.inf
    x1 = np.empty(3)
    x2 = np.empty(3)
    for k in range(len(pairs)):
        a = pairs[k, 0]
        b = pairs[k, 1]
        _closest_points(w0, w1, a, b, x1, x2)
        d = np.sqrt((x1[0] - x2[0]) ** 2 + (x1[1] - x2[1]) ** 2 + (x1[2] - x2[2]) ** 2) - radius[a] - radius[b]
        r = row_of[k]
        if d < dist[r]:
            dist[r] = d
            best[r] = k
            for i in range(3):
                closest_a[r, i] = x1[i]
                closest_b[r, i] = x2[i]


@njit(cache=True)
def normal_rows(rows, link_a, link_b, pos, jac, closest_a, closest_b, normal, out):  # pragma: no cover
    """out[row] = n^T (J_a(c_a) - J_b(c_b)) for the given rows, J_x(c) = J_v - [c - o]_x J_w.

    Args:
        rows: (k,) rows to fill; link_a, link_b: (R,) link (into pos / jac) of each row's two
            capsules; pos: (F, 3) link origins; jac: (F, 6, nv) world-aligned link Jacobians
            (only the links of these rows need to be filled); closest_a, closest_b, normal:
            (R, 3); out: (R, nv).
    """
    nv = out.shape[1]
    for row in rows:
        n = normal[row]
        fa = link_a[row]
        fb = link_b[row]
        ma = np.empty(3)
        mb = np.empty(3)
        ra = closest_a[row] - pos[fa]
        rb = closest_b[row] - pos[fb]
        # (c - o) x n: the moment of the normal about the link origin
        ma[0] = ra[1] * n[2] - ra[2] * n[1]
        ma[1] = ra[2] * n[0] - ra[0] * n[2]
        ma[2] = ra[0] * n[1] - ra[1] * n[0]
        mb[0] = rb[1] * n[2] - rb[2] * n[1]
        mb[1] = rb[2] * n[0] - rb[0] * n[2]
        mb[2] = rb[0] * n[1] - rb[1] * n[0]
        for v in range(nv):
            value = 0.0
            for i in range(3):
                value += n[i] * (jac[fa, i, v] - jac[fb, i, v]) + ma[i] * jac[fa, 3 + i, v] - mb[i] * jac[fb, 3 + i, v]
            out[row, v] = value


@njit(cache=True)
def mesh_residual_rows(points, point_jac, n_robot, edges, prototype, sqrt_w, min_length, error, jacobian,
                       diff, length):  # pragma: no cover - compiled
    """The residual distance-mesh task's rows (:class:`~controller.tasks.mesh_task.MeshResidualTask`).

    error[e] = -sqrt(w_e) (|p_a - p_b| - d^_e) / d^_e and jacobian[e] = its derivative's
    negative, sqrt(w_e) / d^_e u_e^T (J_a - J_b) (u_e the unit edge direction; object points,
    index >= n_robot, have no Jacobian); rows of zero weight are zero. Returns c_cf (eq. 6).
    """
    nv = jacobian.shape[1]
    value = 0.0
    for e in range(len(edges)):
        a = edges[e, 0]
        b = edges[e, 1]
        for i in range(3):
            diff[e, i] = points[a, i] - points[b, i]
        length[e] = np.sqrt(diff[e, 0] ** 2 + diff[e, 1] ** 2 + diff[e, 2] ** 2)
        proto = max(prototype[e], min_length)
        error[e] = -sqrt_w[e] * (length[e] - proto) / proto
        value += error[e] * error[e]
        if sqrt_w[e] == 0.0:
            jacobian[e, :] = 0.0
            continue
        scale = sqrt_w[e] / proto / max(length[e], 1e-12)
        c0 = diff[e, 0] * scale
        c1 = diff[e, 1] * scale
        c2 = diff[e, 2] * scale
        for v in range(nv):
            row = 0.0
            if a < n_robot:
                row += c0 * point_jac[a, 0, v] + c1 * point_jac[a, 1, v] + c2 * point_jac[a, 2, v]
            if b < n_robot:
                row -= c0 * point_jac[b, 0, v] + c1 * point_jac[b, 1, v] + c2 * point_jac[b, 2, v]
            jacobian[e, v] = row
    return value


@njit(cache=True)
def point_rows(jac, rotation, offsets, out):  # pragma: no cover - compiled
    """Translational Jacobians of points rigidly on one link, world-aligned: for each offset o
    (link frame), out[3k:3k+3] = J_v - [R o]_x J_w, with jac (6, nv) the link's Jacobian."""
    nv = jac.shape[1]
    for k in range(offsets.shape[0]):
        w = np.empty(3)
        for i in range(3):
            w[i] = rotation[i, 0] * offsets[k, 0] + rotation[i, 1] * offsets[k, 1] + rotation[i, 2] * offsets[k, 2]
        for v in range(nv):
            # [w]_x J_w: (w x column of J_w)
            out[3 * k + 0, v] = jac[0, v] - (w[1] * jac[5, v] - w[2] * jac[4, v])
            out[3 * k + 1, v] = jac[1, v] - (w[2] * jac[3, v] - w[0] * jac[5, v])
            out[3 * k + 2, v] = jac[2, v] - (w[0] * jac[4, v] - w[1] * jac[3, v])


@njit(cache=True)
def joint_step_bounds(angles, lower, upper, previous, max_step, max_change, lb, ub):  # pragma: no cover
    """lb, ub of :class:`~controller.limits.JointLimits` (its docstring has the maths): the
    velocity and acceleration window around the previous step, and the position bound with the
    braking distance clipped into it (acceleration wins); lb <= ub always."""
    for k in range(len(angles)):
        c = max_change[k]
        low = max(previous[k] - c, -max_step[k])
        high = min(previous[k] + c, max_step[k])
        low = min(low, high)
        room_up = upper[k] - angles[k]
        room_down = angles[k] - lower[k]
        up = c * (np.sqrt(1.0 + 2.0 * room_up / c) - 1.0) if room_up > 0.0 else room_up
        down = -(c * (np.sqrt(1.0 + 2.0 * room_down / c) - 1.0) if room_down > 0.0 else room_down)
        ub[k] = min(max(up, low), high)
        lb[k] = min(min(max(down, low), high), ub[k])
