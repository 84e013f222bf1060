"""The 200 Hz tick's compiled loops (numba): capsule-pair distances and rows (eq. 17), the
residual mesh rows (eq. 5-8) and the joint step bounds (the points' positions and Jacobians
are :mod:`motionmesh.kinematics`').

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


def warm_up() -> None:
    """Initialise numba (its typing context: about 200 ms, tens of them holding the GIL) with
    one call of the smallest kernel; a service calls it before its tick thread runs, so that
    the first model prepared beside the ticks does not stall them (measured: the worst wait
    of a 200 Hz thread fell from 53 ms to 5 ms)."""
    z = np.zeros(1)
    joint_step_bounds(z, z - 1.0, z + 1.0, z, z + 1.0, z + 1.0, np.empty(1), np.empty(1))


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
def capsule_distances(joint_placements, joint_of, p0, p1, radius, pairs, row_of, second, w0, w1, dist, best,
                      closest_a, closest_b):  # pragma: no cover - compiled
    """Per row, the smallest surface distance over its capsule pairs, and in the row's runner-up
    row (``second[row] >= 0``) the second smallest.

    Args:
        joint_placements: (njoints, 4, 4) world placements of the joints
            (``RobotKinematics.joint_placements``).
        joint_of: (C,) joint of each capsule; p0, p1: (C, 3) axis ends in that joint's frame;
            radius: (C,).
        pairs: (P, 2) capsule pairs; row_of: (P,) the row of each; second: (R,) each row's
            runner-up row, or -1 (the runner-up rows themselves hold -1).
        w0, w1: (C, 3) out: the axis ends in the world.
        dist: (R,) out: distance of each row, m; best: (R,) out: its closest capsule pair;
        closest_a, closest_b: (R, 3) out: that pair's closest axis points.
    """
    for k in range(len(joint_of)):
        h = joint_placements[joint_of[k]]
        for i in range(3):
            w0[k, i] = h[i, 3] + h[i, 0] * p0[k, 0] + h[i, 1] * p0[k, 1] + h[i, 2] * p0[k, 2]
            w1[k, i] = h[i, 3] + h[i, 0] * p1[k, 0] + h[i, 1] * p1[k, 1] + h[i, 2] * p1[k, 2]
    dist[:] = np.inf
    x1 = np.empty(3)
    x2 = np.empty(3)
    for k in range(len(pairs)):
        a = pairs[k, 0]
        b = pairs[k, 1]
        _closest_points(w0, w1, a, b, x1, x2)
        d = np.sqrt((x1[0] - x2[0]) ** 2 + (x1[1] - x2[1]) ** 2 + (x1[2] - x2[2]) ** 2) - radius[a] - radius[b]
        r = row_of[k]
        s = second[r]
        if d < dist[r]:
            if s >= 0:  # the closest so far becomes the runner-up
                dist[s] = dist[r]
                best[s] = best[r]
                for i in range(3):
                    closest_a[s, i] = closest_a[r, i]
                    closest_b[s, i] = closest_b[r, i]
            dist[r] = d
            best[r] = k
            for i in range(3):
                closest_a[r, i] = x1[i]
                closest_b[r, i] = x2[i]
        elif s >= 0 and d < dist[s]:
            dist[s] = d
            best[s] = k
            for i in range(3):
                closest_a[s, i] = x1[i]
                closest_b[s, i] = x2[i]


@njit(cache=True)
def unit_normals(rows, closest_a, closest_b, eps, normal, crossing):  # pragma: no cover - compiled
    """normal[row] = (c_a - c_b) / |c_a - c_b| for the given rows; where the two points coincide
    (closer than eps: crossing axes) crossing[k] is True and the normal is left to the caller.
    Returns how many rows cross."""
    count = 0
    for k in range(len(rows)):
        row = rows[k]
        d0 = closest_a[row, 0] - closest_b[row, 0]
        d1 = closest_a[row, 1] - closest_b[row, 1]
        d2 = closest_a[row, 2] - closest_b[row, 2]
        length = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        crossing[k] = length < eps
        if crossing[k]:
            count += 1
            continue
        normal[row, 0] = d0 / length
        normal[row, 1] = d1 / length
        normal[row, 2] = d2 / length
    return count


@njit(cache=True)
def normal_rows(rows, J, support, joint_a, joint_b, closest_a, closest_b, normal, out):  # pragma: no cover
    """out[row] = n^T (J(c_a) - J(c_b)) for the given rows, J(c) the world-aligned Jacobian of
    the point c fixed on its joint: column v is v_v + w_v x c where the column moves the joint,
    so n^T J(c)[:, v] = n . v_v + w_v . (c x n).

    Args:
        rows: (k,) rows to fill; joint_a, joint_b: (k,) the joints of each row's two points
            (joint 0, the universe, for a point that does not move: a static obstacle's);
        J: (6, nv) pinocchio's world-frame joint Jacobians; support: (njoints, nv) which columns
            move each joint (``RobotKinematics.joint_jacobians``, ``support``);
        closest_a, closest_b, normal: (R, 3) world points and unit normals; out: (R, nv).
    """
    nv = out.shape[1]
    for k in range(len(rows)):
        row = rows[k]
        ja = joint_a[k]
        jb = joint_b[k]
        n0, n1, n2 = normal[row, 0], normal[row, 1], normal[row, 2]
        a0, a1, a2 = closest_a[row, 0], closest_a[row, 1], closest_a[row, 2]
        b0, b1, b2 = closest_b[row, 0], closest_b[row, 1], closest_b[row, 2]
        # c x n: the normal's moment about the world origin
        ma0, ma1, ma2 = a1 * n2 - a2 * n1, a2 * n0 - a0 * n2, a0 * n1 - a1 * n0
        mb0, mb1, mb2 = b1 * n2 - b2 * n1, b2 * n0 - b0 * n2, b0 * n1 - b1 * n0
        for v in range(nv):
            linear = n0 * J[0, v] + n1 * J[1, v] + n2 * J[2, v]
            value = 0.0
            if support[ja, v]:
                value += linear + ma0 * J[3, v] + ma1 * J[4, v] + ma2 * J[5, v]
            if support[jb, v]:
                value -= linear + mb0 * J[3, v] + mb1 * J[4, v] + mb2 * J[5, v]
            out[row, v] = value


@njit(cache=True)
def _edge_residual(points, edges, e, prototype, sqrt_w, min_length, error, diff, length) -> float:  # pragma: no cover
    """Edge e's weighted relative error, error[e] = -sqrt(w_e) (|p_a - p_b| - d^_e) / d^_e (with
    diff[e], length[e] its vector and length); returns the scale sqrt(w_e) / d^_e / |p_a - p_b|
    of its row c_e = scale diff[e] (0 for an edge of zero weight)."""
    a = edges[e, 0]
    b = edges[e, 1]
    for i in range(3):
        diff[e, i] = points[a, i] - points[b, i]
    length[e] = np.sqrt(diff[e, 0] ** 2 + diff[e, 1] ** 2 + diff[e, 2] ** 2)
    proto = max(prototype[e], min_length)
    error[e] = -sqrt_w[e] * (length[e] - proto) / proto
    if sqrt_w[e] == 0.0:
        return 0.0
    return sqrt_w[e] / proto / max(length[e], 1e-12)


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
        scale = _edge_residual(points, edges, e, prototype, sqrt_w, min_length, error, diff, length)
        value += error[e] * error[e]
        if scale == 0.0:
            jacobian[e, :] = 0.0
            continue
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


@njit(cache=True)
def mesh_normal_equations(points, n_robot, edges, prototype, sqrt_w, min_length, error, diff, length, laplacian,
                          gradient):  # pragma: no cover - compiled
    """The residual mesh task's normal equations on the robot points, without its E rows.

    Each row of :func:`mesh_residual_rows` is c_e^T (J_a - J_b), c_e = sqrt(w_e) / d^_e u_e, so
    J^T J = Jp^T L Jp and J^T e = Jp^T g over the stacked robot-point Jacobians Jp (3 n_robot,
    nv), with the weighted edge Laplacian L (3 n_robot, 3 n_robot; blocks +c c^T on the diagonal,
    -c c^T between an edge's two points) and g (3 n_robot,) (blocks +-e_e c_e); object points have
    no Jacobian and drop out. Fills ``error`` as :func:`mesh_residual_rows`; returns c_cf.
    """
    laplacian[:, :] = 0.0
    gradient[:] = 0.0
    value = 0.0
    for e in range(len(edges)):
        a = edges[e, 0]
        b = edges[e, 1]
        scale = _edge_residual(points, edges, e, prototype, sqrt_w, min_length, error, diff, length)
        value += error[e] * error[e]
        if scale == 0.0:
            continue
        c = (diff[e, 0] * scale, diff[e, 1] * scale, diff[e, 2] * scale)
        a_in = a < n_robot
        b_in = b < n_robot
        for i in range(3):
            if a_in:
                gradient[3 * a + i] += error[e] * c[i]
            if b_in:
                gradient[3 * b + i] -= error[e] * c[i]
            for j in range(3):
                cc = c[i] * c[j]
                if a_in:
                    laplacian[3 * a + i, 3 * a + j] += cc
                if b_in:
                    laplacian[3 * b + i, 3 * b + j] += cc
                if a_in and b_in:
                    laplacian[3 * a + i, 3 * b + j] -= cc
                    laplacian[3 * b + i, 3 * a + j] -= cc
    return value


@njit(cache=True)
def _box_signed_distance(x0, x1, x2, half):  # pragma: no cover - compiled
    """Signed distance of a point (box frame) to the box of half extents ``half``: the
    Euclidean distance outside, minus the depth to the nearest face inside."""
    q0, q1, q2 = abs(x0) - half[0], abs(x1) - half[1], abs(x2) - half[2]
    o0, o1, o2 = max(q0, 0.0), max(q1, 0.0), max(q2, 0.0)
    return np.sqrt(o0 * o0 + o1 * o1 + o2 * o2) + min(max(q0, max(q1, q2)), 0.0)


#: Golden-section iterations on the capsule's axis: the interval shrinks to 0.618^40 = 4e-9 of
#: the axis' length.
_GOLDEN_ITERATIONS = 40


@njit(cache=True)
def capsule_box_distances(joint_placements, joint_of, p0, p1, radius, box_centre, box_rot, box_half, pair_cyl,
                          pair_obs, row_of, influence, dist, closest_capsule, closest_robot, closest_box,
                          normals):  # pragma: no cover - compiled
    """Per row, the smallest signed distance between its capsules and its box (environment
    collision, eq. 17's form), with the closest points and the unit normal from the box to the
    robot.

    The signed distance of a point to a box is convex, so along a capsule's axis its minimum
    is found by golden-section search; the capsule's is that minus its radius (exact while the
    axis is outside the box; inside, the depth of the axis' deepest point). The robot's closest
    point is on the capsule's surface, the box's on the box (its nearest face from inside).

    Args:
        joint_placements: (njoints, 4, 4); joint_of: (C,) each capsule's joint; p0, p1: (C, 3)
            axis ends in the joint frame; radius: (C,).
        box_centre, box_rot, box_half: (O, 3), (O, 3, 3), (O, 3) the boxes, world.
        pair_cyl, pair_obs, row_of: (P,) each capsule-box pair and its row.
        influence: pairs whose capsule's bounding sphere is farther than this from the box are
            not measured (their rows stay inf), m.
        dist (R,), closest_capsule (R,), closest_robot, closest_box, normals (R, 3): out.
    """
    dist[:] = np.inf
    gr = 0.6180339887498949
    a = np.empty(3)
    b = np.empty(3)
    for k in range(len(pair_cyl)):
        c = pair_cyl[k]
        o = pair_obs[k]
        h = joint_placements[joint_of[c]]
        for i in range(3):
            a[i] = h[i, 3] + h[i, 0] * p0[c, 0] + h[i, 1] * p0[c, 1] + h[i, 2] * p0[c, 2]
            b[i] = h[i, 3] + h[i, 0] * p1[c, 0] + h[i, 1] * p1[c, 1] + h[i, 2] * p1[c, 2]
        rot = box_rot[o]
        half = box_half[o]
        # broad phase: the capsule's bounding sphere against the box
        reach = 0.5 * np.sqrt((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2 + (b[2] - a[2]) ** 2) + radius[c]
        m0 = m1 = m2 = 0.0
        for i in range(3):
            dm = 0.5 * (a[i] + b[i]) - box_centre[o, i]
            m0 += rot[i, 0] * dm
            m1 += rot[i, 1] * dm
            m2 += rot[i, 2] * dm
        if _box_signed_distance(m0, m1, m2, half) - reach >= influence:
            continue
        # both ends in the box's frame
        la0 = la1 = la2 = lb0 = lb1 = lb2 = 0.0
        for i in range(3):
            da = a[i] - box_centre[o, i]
            db = b[i] - box_centre[o, i]
            la0 += rot[i, 0] * da
            la1 += rot[i, 1] * da
            la2 += rot[i, 2] * da
            lb0 += rot[i, 0] * db
            lb1 += rot[i, 1] * db
            lb2 += rot[i, 2] * db
        e0, e1, e2 = lb0 - la0, lb1 - la1, lb2 - la2
        lo, hi = 0.0, 1.0
        t1 = hi - gr * (hi - lo)
        t2 = lo + gr * (hi - lo)
        f1 = _box_signed_distance(la0 + t1 * e0, la1 + t1 * e1, la2 + t1 * e2, half)
        f2 = _box_signed_distance(la0 + t2 * e0, la1 + t2 * e1, la2 + t2 * e2, half)
        for _ in range(_GOLDEN_ITERATIONS):
            if f1 < f2:
                hi, t2, f2 = t2, t1, f1
                t1 = hi - gr * (hi - lo)
                f1 = _box_signed_distance(la0 + t1 * e0, la1 + t1 * e1, la2 + t1 * e2, half)
            else:
                lo, t1, f1 = t1, t2, f2
                t2 = lo + gr * (hi - lo)
                f2 = _box_signed_distance(la0 + t2 * e0, la1 + t2 * e1, la2 + t2 * e2, half)
        t = 0.5 * (lo + hi)
        best = _box_signed_distance(la0 + t * e0, la1 + t * e1, la2 + t * e2, half)
        for end in (0.0, 1.0):  # the minimum may sit on an end, where the search only nears it
            f = _box_signed_distance(la0 + end * e0, la1 + end * e1, la2 + end * e2, half)
            if f < best:
                best, t = f, end
        d = best - radius[c]
        row = row_of[k]
        if d >= dist[row]:
            continue
        dist[row] = d
        closest_capsule[row] = c
        x0, x1, x2 = la0 + t * e0, la1 + t * e1, la2 + t * e2
        q0, q1, q2 = abs(x0) - half[0], abs(x1) - half[1], abs(x2) - half[2]
        s0 = 1.0 if x0 >= 0 else -1.0
        s1 = 1.0 if x1 >= 0 else -1.0
        s2 = 1.0 if x2 >= 0 else -1.0
        if q0 > 0 or q1 > 0 or q2 > 0:  # outside: from the nearest box point towards the axis'
            n0, n1, n2 = s0 * max(q0, 0.0), s1 * max(q1, 0.0), s2 * max(q2, 0.0)
            norm = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
            n0, n1, n2 = n0 / norm, n1 / norm, n2 / norm
            c0 = min(max(x0, -half[0]), half[0])
            c1 = min(max(x1, -half[1]), half[1])
            c2 = min(max(x2, -half[2]), half[2])
        else:  # inside: out through the nearest face
            n0 = n1 = n2 = 0.0
            c0, c1, c2 = x0, x1, x2
            if q0 >= q1 and q0 >= q2:
                n0, c0 = s0, s0 * half[0]
            elif q1 >= q2:
                n1, c1 = s1, s1 * half[1]
            else:
                n2, c2 = s2, s2 * half[2]
        for i in range(3):
            n = rot[i, 0] * n0 + rot[i, 1] * n1 + rot[i, 2] * n2
            normals[row, i] = n
            closest_box[row, i] = box_centre[o, i] + rot[i, 0] * c0 + rot[i, 1] * c1 + rot[i, 2] * c2
            closest_robot[row, i] = a[i] + t * (b[i] - a[i]) - radius[c] * n
