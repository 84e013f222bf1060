"""Manipulability along each distance-mesh element: D_man and W_t = D_man S_t^-1 (paper sec. II-D).

For edge i between points F and G (eq. 22, after [14]) the relative translational Jacobian is

    J_i = R_0 { J_G,tr - J_F,tr + (r_G - r_F) x J_F,omega }                        (eq. 22)

with J_*,tr / J_*,omega the translational / rotational rows of pinocchio's world-aligned
frame Jacobians and r_* the world positions (m). It maps joint rates to the velocity of G as
seen by an observer riding on F's link: v_G - v_F - omega_F x (r_G - r_F). Joints that move F
and G together as one rigid body therefore drop out (e.g. the shoulder joints for a
shoulder-hand edge), which is what eq. 22 is for.

Choices the paper leaves open (one line each):

* R_0 = identity, i.e. J_i is expressed in the world-aligned frame: eq. 19 is invariant to
  any rotation applied to both J_i and the direction u_i, so R_0 only has to match the frame of
  u_i, which we take in world coordinates.
* F (the "base" link of Fig. 2) is the endpoint nearer the root of the kinematic tree (fewer
  supporting joints; an object point, fixed in the world, counts as the root; ties -> lower
  point index). For a robot-object edge J_i is thus the robot point's own J_tr.
* Only the joint columns of v are used (``joint_columns=True``): the paper's Fig. 2 reasons
  about arm joint speeds and the floating base is not actuated. (With the base columns, robot-
  robot edges are unchanged, since base motion moves F and G rigidly; only link-object edges
  gain the base's mobility.)
* The direction u_i is the current edge direction (r_G - r_F) / |r_G - r_F| in the world
  (eq. 19: "the direction the i-th element of d_t accounts for").
* J_i J_i^T is damped, A_i = J_i J_i^T + damping I (damping in m^2 per (rad/s)^2), so a singular
  J_i gives the small finite value sqrt(damping) (1e-3 m/s per rad/s by default) instead of 0/NaN;
  it matters only where u_i is (nearly) outside the range of J_i. eq. 19 is evaluated through a
  Cholesky factor of A_i (not adj(A)/det(A)), which keeps a rank-deficient J_i (an edge across
  one or two joints) accurate to ~eps |A| / damping.
* A zero-length edge (no direction) uses the isotropic value 1 / sqrt(trace(A_i^-1) / 3).

Manipulability along u_i (eq. 18-20): the ellipsoid r^T (J_i J_i^T)^-1 r = 1 meets the ray
r = s u_i at

    |r_i| = 1 / sqrt(u_i^T (J_i J_i^T)^-1 u_i),                                 (eq. 19)

the speed of G relative to F along the edge (m/s) reachable with unit joint-speed norm (1 rad/s).
D_man = diag(|r_1|, ..., |r_E|) (eq. 20), and W_t = D_man S_t^-1 (eq. 21), applied here to the
already-tamed weights W_t = f(S_t^-1) of eq. 4 (:func:`apply`). The weighting is switchable: the
caller multiplies by D_man or does not.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from motionmesh.errors import MotionMeshError

__all__ = [
    "DEFAULT_DAMPING",
    "ManipulabilityReweighting",
    "ManipulabilityWeighting",
    "apply",
    "directional_manipulability",
    "manipulability_weights",
    "reweight",
    "relative_jacobians",
]

#: Default damping of J J^T, m^2 per (rad/s)^2: a singular direction scores sqrt(1e-6) = 1 mm/s.
DEFAULT_DAMPING = 1e-6

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_MIN_LENGTH = 1e-9  # m; below this an edge has no direction


def directional_manipulability(jacobians: np.ndarray, directions: np.ndarray, damping: float = DEFAULT_DAMPING,
                               out: np.ndarray | None = None) -> np.ndarray:
    """|r_i| = 1 / sqrt(u_i^T (J_i J_i^T + damping I)^-1 u_i) (eq. 19) for a stack of Jacobians.

    Args:
        jacobians: (E, 3, k) translational Jacobians (m per rad).
        directions: (E, 3) unit directions; a zero row selects the isotropic value
            1 / sqrt(trace(A^-1) / 3).
        damping: added to the diagonal of J J^T (m^2), > 0.
        out: optional (E,) output buffer.

    Returns:
        (E,) manipulability along each direction, m/s per rad/s; finite, >= ~sqrt(damping).
    """
    jac = np.asarray(jacobians, dtype=float)
    u = np.asarray(directions, dtype=float)
    a = np.matmul(jac, jac.transpose(0, 2, 1))
    return _from_gram(a, u, float(damping), out if out is not None else np.empty(len(jac)), np.empty((len(jac), 6)))


def _from_gram(a: np.ndarray, u: np.ndarray, damping: float, out: np.ndarray, cof: np.ndarray) -> np.ndarray:
    """eq. 19 from the (symmetric) Gram matrices A = J J^T (E, 3, 3); modifies ``a`` in place.

    Closed-form 3x3 Cholesky of the damped A = L L^T: u^T A^-1 u = |L^-1 u|^2 (and trace(A^-1)
    = |L^-1|_F^2 for a zero direction). Cholesky is backward stable (L L^T = A + O(eps |A|)), so
    the result stays accurate to ~eps |A| / damping even for a rank-deficient J; the adjugate
    form adj(A) / det(A) used before lost the small eigenvalue to cancellation (57 % error for a
    rank-1 J with |J|^2 ~ 4 at damping 1e-6, NaN below ~1e-10). ``cof`` is an (E, 6) workspace.
    """
    if not damping > 0:
        raise MotionMeshError(f"damping must be positive, got {damping!r}")
    tiny = np.finfo(float).tiny
    a[:, 0, 0] += damping
    a[:, 1, 1] += damping
    a[:, 2, 2] += damping
    l00, l10, l20, l11, l21, l22 = (cof[:, k] for k in range(6))
    # Every pivot of A >= damping I is >= damping (a Schur complement of A >= its smallest
    # eigenvalue), so clamping the pivots there only removes rounding and keeps L^-1 bounded.
    np.sqrt(np.maximum(a[:, 0, 0], damping), out=l00)
    np.divide(a[:, 0, 1], l00, out=l10)
    np.divide(a[:, 0, 2], l00, out=l20)
    np.sqrt(np.maximum(a[:, 1, 1] - l10 * l10, damping), out=l11)
    np.divide(a[:, 1, 2] - l20 * l10, l11, out=l21)
    np.sqrt(np.maximum(a[:, 2, 2] - l20 * l20 - l21 * l21, damping), out=l22)
    # y = L^-1 u (forward substitution)
    y0 = u[:, 0] / l00
    y1 = (u[:, 1] - l10 * y0) / l11
    y2 = (u[:, 2] - l20 * y0 - l21 * y1) / l22
    quad = y0 * y0 + y1 * y1 + y2 * y2
    no_dir = (u[:, 0] ** 2 + u[:, 1] ** 2 + u[:, 2] ** 2) < 0.5
    if no_dir.any():
        # trace(A^-1) / 3 = |L^-1|_F^2 / 3, L^-1 lower triangular
        i00, i11, i22 = 1.0 / l00[no_dir], 1.0 / l11[no_dir], 1.0 / l22[no_dir]
        i10 = -l10[no_dir] * i00 * i11
        i21 = -l21[no_dir] * i11 * i22
        i20 = -(l20[no_dir] * i00 + l21[no_dir] * i10) * i22
        quad[no_dir] = (i00 ** 2 + i11 ** 2 + i22 ** 2 + i10 ** 2 + i20 ** 2 + i21 ** 2) / 3.0
    # A >= damping I, so u^T A^-1 u <= 1 / damping: the value is >= sqrt(damping) exactly; the
    # clamp only catches rounding (quad > 0: y0 = u_0 / l00 etc. with |u| = 1).
    np.divide(1.0, np.maximum(quad, tiny), out=out)
    np.maximum(out, damping, out=out)
    np.sqrt(out, out=out)
    return out


def relative_jacobians(points: np.ndarray, jacobians6: np.ndarray, frame_f: np.ndarray, frame_g: np.ndarray,
                       out: np.ndarray | None = None) -> np.ndarray:
    """J_i = J_G,tr - J_F,tr + (r_G - r_F) x J_F,omega (eq. 22, R_0 = identity: world-aligned).

    Args:
        points: (n, 3) world positions r, m (object points included).
        jacobians6: (n, 6, k) world-aligned Jacobians, linear rows first (rows of object points
            zero: fixed in the world).
        frame_f, frame_g: (E,) point indices of F and G per edge.
        out: optional (E, 3, k) output buffer.

    Returns:
        (E, 3, k) relative translational Jacobians, m per rad.
    """
    jf = jacobians6[frame_f]
    d = points[frame_g] - points[frame_f]
    out = np.subtract(jacobians6[frame_g, :3], jf[:, :3], out=out)
    w = jf[:, 3:]
    out[:, 0] += d[:, 1, None] * w[:, 2] - d[:, 2, None] * w[:, 1]
    out[:, 1] += d[:, 2, None] * w[:, 0] - d[:, 0, None] * w[:, 2]
    out[:, 2] += d[:, 0, None] * w[:, 1] - d[:, 1, None] * w[:, 0]
    return out


def _base_endpoints(model: pin.Model, frame_ids, edges: np.ndarray, n_robot_points: int):
    """(F, G) index arrays: F is the endpoint nearer the kinematic root (object points: depth 0)."""
    depth = np.array([len(model.supports[model.frames[int(f)].parentJoint]) for f in frame_ids[:n_robot_points]])
    n_points = int(edges.max()) + 1 if len(edges) else n_robot_points
    depth = np.concatenate([depth, np.zeros(max(0, n_points - n_robot_points), dtype=depth.dtype)])
    a, b = edges[:, 0], edges[:, 1]
    swap = depth[b] < depth[a]  # ties keep the lower index (edges are i < j) as F
    return np.where(swap, b, a), np.where(swap, a, b)


class ManipulabilityWeighting:
    """D_man (eq. 20) every control tick, with preallocated buffers (no per-edge Python loop).

    Args:
        kinematics: a :class:`motionmesh.kinematics.RobotKinematics` whose ``point_names`` are the
            first ``n_robot_points`` mesh points.
        edges: (E, 2) point index pairs (robot points first, then object points).
        n_robot_points: number of robot mesh points.
        object_points: (O, 3) world positions of the object points (m) for link-object edges; may
            also be given (or changed) per call. Only the positions matter (the object is fixed in
            the world: its Jacobian is zero).
        joint_columns: use only the joint columns of v (default; the floating base is not
            "manipulated") or all nv columns.
        damping: damping of J J^T, m^2 (see the module docstring).

    Call it after ``kinematics.update(q)`` (with Jacobians) to get D_man (E,), m/s per rad/s; the
    returned array is reused by the next call.
    """

    def __init__(self, kinematics, edges: np.ndarray, n_robot_points: int, object_points: np.ndarray | None = None,
                 joint_columns: bool = True, damping: float = DEFAULT_DAMPING):
        self.edges = np.ascontiguousarray(edges, dtype=np.int64)
        if self.edges.ndim != 2 or self.edges.shape[1] != 2:
            raise MotionMeshError(f"edges must be (E, 2), got shape {self.edges.shape}")
        if not damping > 0:
            raise MotionMeshError(f"damping must be positive, got {damping!r}")
        self.n_robot_points = int(n_robot_points)
        if self.n_robot_points > len(kinematics.point_frame_ids):
            raise MotionMeshError(f"n_robot_points={n_robot_points} but the kinematics has "
                                  f"{len(kinematics.point_frame_ids)} mesh points")
        self.n_points = max(int(self.edges.max()) + 1 if len(self.edges) else 0, self.n_robot_points)
        self.n_object_points = self.n_points - self.n_robot_points
        self.damping = float(damping)
        self.joint_columns = bool(joint_columns)
        if self.joint_columns:
            cols = np.asarray(kinematics.joint_v_index)
            lo = int(cols.min())
            self._cols = slice(lo, lo + len(cols)) if np.array_equal(cols, np.arange(lo, lo + len(cols))) else cols
            k = len(cols)
        else:
            self._cols = slice(0, kinematics.nv)
            k = kinematics.nv
        self._frame_ids = [int(f) for f in kinematics.point_frame_ids[: self.n_robot_points]]
        self.frame_f, self.frame_g = _base_endpoints(kinematics.model, self._frame_ids, self.edges,
                                                     self.n_robot_points)
        n_edges = len(self.edges)
        n_rob = self.n_robot_points
        self._points = np.zeros((self.n_points, 3))
        # Stacked Jacobian rows (m or rad per rad), robot points then one all-zero "point" that
        # stands for every object point (fixed in the world).
        self._jtr = np.zeros((n_rob + 1, 3, k))
        self._jw = np.zeros((n_rob + 1, 3, k))
        self._xtr = self._jtr.reshape(-1, k)
        self._xw = self._jw.reshape(-1, k)
        m = 3 * (n_rob + 1)
        self._p_all = np.zeros((m, m))  # J_tr J_tr^T, all point pairs
        self._r_all = np.zeros((m, m))  # J_tr J_omega^T, all point pairs
        self._q_pts = np.zeros((n_rob + 1, 3, 3))  # J_omega J_omega^T, per point
        jac_f = np.minimum(self.frame_f, n_rob)
        jac_g = np.minimum(self.frame_g, n_rob)
        r = np.arange(3)

        def block(p, s, transpose=False):
            """Flat indices (E, 3, 3) of the 3x3 block (p, s) of an (m, m) matrix (or its transpose)."""
            rows = 3 * p[:, None, None] + (r[None, None, :] if transpose else r[None, :, None])
            cols = 3 * s[:, None, None] + (r[None, :, None] if transpose else r[None, None, :])
            return np.ascontiguousarray(rows * m + cols)

        self._p_idx = [block(jac_g, jac_g), block(jac_f, jac_f), block(jac_g, jac_f), block(jac_g, jac_f, True)]
        self._rt_idx = [block(jac_g, jac_f, True), block(jac_f, jac_f, True)]  # (R_GF)^T, (R_FF)^T
        self._q_f = jac_f
        self._blk = np.zeros((4, n_edges, 3, 3))
        self._skew = np.zeros((n_edges, 3, 3))
        self._tmp = np.zeros((n_edges, 3, 3))
        self._tmp2 = np.zeros((n_edges, 3, 3))
        self._gram = np.zeros((n_edges, 3, 3))
        self._dir = np.zeros((n_edges, 3))
        self._diff = np.zeros((n_edges, 3))
        self._len = np.zeros(n_edges)
        self._cof = np.zeros((n_edges, 6))
        self._out = np.zeros(n_edges)
        self._have_objects = False
        if object_points is not None:
            self.set_object_points(object_points)

    def set_object_points(self, object_points: np.ndarray) -> None:
        """Object point positions (O, 3), m, used until changed."""
        obj = np.asarray(object_points, dtype=float)
        if obj.shape != (self.n_object_points, 3):
            raise MotionMeshError(f"object_points must be ({self.n_object_points}, 3), got {obj.shape}")
        self._points[self.n_robot_points:] = obj
        self._have_objects = True

    def __call__(self, kinematics, object_points: np.ndarray | None = None) -> np.ndarray:
        """D_man (E,) at the kinematics' current configuration (eq. 19-20), m/s per rad/s.

        J_i is never formed: with a = J_G,tr - J_F,tr, w = J_F,omega and S = [r_G - r_F]_x,
        J_i J_i^T = a a^T + S w a^T + a w^T S^T + S w w^T S^T (eq. 22), and every product of
        two point Jacobians is a 3x3 block of J_tr J_tr^T or J_tr J_omega^T over all points'
        stacked rows (two BLAS calls) instead of E batched (3 x k)(k x 3) products.
        """
        if object_points is not None:
            self.set_object_points(object_points)
        elif self.n_object_points and not self._have_objects:
            raise MotionMeshError("the mesh has object points: give their positions (object_points)")
        model, data, cols = kinematics.model, kinematics.data, self._cols
        for k, fid in enumerate(self._frame_ids):
            self._points[k] = data.oMf[fid].translation
            jac = pin.getFrameJacobian(model, data, fid, _WORLD_ALIGNED)
            self._jtr[k] = jac[:3, cols]
            self._jw[k] = jac[3:, cols]
        np.dot(self._xtr, self._xtr.T, out=self._p_all)
        np.dot(self._xtr, self._xw.T, out=self._r_all)
        np.matmul(self._jw, self._jw.transpose(0, 2, 1), out=self._q_pts)
        p_flat, r_flat = self._p_all.reshape(-1), self._r_all.reshape(-1)
        blk, gram, tmp, tmp2, skew = self._blk, self._gram, self._tmp, self._tmp2, self._skew
        # a a^T = P_GG + P_FF - P_GF - P_FG
        for slot, idx in enumerate(self._p_idx):
            np.take(p_flat, idx, out=blk[slot])
        np.add(blk[0], blk[1], out=gram)
        gram -= blk[2]
        gram -= blk[3]
        d = np.subtract(self._points[self.frame_g], self._points[self.frame_f], out=self._diff)
        skew[:, 0, 1] = -d[:, 2]; skew[:, 0, 2] = d[:, 1]; skew[:, 1, 2] = -d[:, 0]
        skew[:, 1, 0] = d[:, 2]; skew[:, 2, 0] = -d[:, 1]; skew[:, 2, 1] = d[:, 0]
        # C = S w a^T = S B^T, B = a w^T = R_GF - R_FF; add C + C^T
        np.take(r_flat, self._rt_idx[0], out=blk[0])
        np.take(r_flat, self._rt_idx[1], out=blk[1])
        np.subtract(blk[0], blk[1], out=tmp2)
        np.matmul(skew, tmp2, out=tmp)
        gram += tmp
        gram += tmp.transpose(0, 2, 1)
        # S Q S^T = -(S Q) S, since S^T = -S
        np.take(self._q_pts, self._q_f, axis=0, out=blk[2])
        np.matmul(skew, blk[2], out=tmp2)
        np.matmul(tmp2, skew, out=tmp)
        gram -= tmp
        np.sqrt(np.einsum("ek,ek->e", d, d), out=self._len)
        ok = self._len > _MIN_LENGTH
        np.divide(d, np.where(ok, self._len, 1.0)[:, None], out=self._dir)
        self._dir[~ok] = 0.0
        return _from_gram(gram, self._dir, self.damping, self._out, self._cof)


def manipulability_weights(kinematics, edges: np.ndarray, n_robot_points: int,
                           object_points: np.ndarray | None = None, joint_columns: bool = True,
                           damping: float = DEFAULT_DAMPING) -> np.ndarray:
    """D_man (E,) (eq. 20) at the kinematics' current configuration; one-shot form of
    :class:`ManipulabilityWeighting` (same arguments). m/s per rad/s; a new array."""
    weighting = ManipulabilityWeighting(kinematics, edges, n_robot_points, object_points, joint_columns, damping)
    return weighting(kinematics).copy()


def apply(weights_t: np.ndarray, d_man: np.ndarray, normalise: bool = False) -> np.ndarray:
    """W_t = D_man W_t (eq. 21), element-wise on the diagonals.

    By default D_man enters as eq. 21 writes it, in m/s per rad/s (median ~0.18 on HRP-4's box
    mesh). Both mesh forms are invariant to a global weight scale except through the LM damping
    (``IKSettings.lm_damping_mesh*``), so this also acts as ~5x lower weights, i.e. a lower gain
    near singular configurations. With ``normalise`` D_man is divided by its median over the
    active edges (weight > 0), so the typical edge keeps its weight and the gain K_cf (eq. 12)
    its meaning; only D_man's distribution over the edges then acts. Zero-weight edges (left
    out or not selected) stay zero. Measured on four box models (seeds 0-2, 3 or 5
    demonstrations, constraints off), against the peak joint speed without manipulability:
    eq. 21 as written lowered it in 4 of 4, by 3-23 %; scaling the unweighted W_t by the same
    median (the control) lowered it in 4 of 4 too, more than eq. 21 in 1 of them; the
    median-normalised D_man lowered it in 2 of 4. So the paper's effect shows, but D_man's
    per-edge share of it is not robust on these runs, which come nowhere near a singularity.

    Args:
        weights_t: (E,) (or (T, E)) weights W_t >= 0, dimensionless.
        d_man: (E,) D_man of :class:`ManipulabilityWeighting`, > 0.

    Returns:
        A new array shaped like ``weights_t``.
    """
    w = np.asarray(weights_t, dtype=float)
    d = np.asarray(d_man, dtype=float)
    if w.shape[-1] != d.shape[-1]:
        raise MotionMeshError(f"weights ({w.shape}) and D_man ({d.shape}) disagree on the edge count")
    out = w * d
    if normalise:
        active = w > 0
        if active.ndim > d.ndim:
            active = active.any(axis=tuple(range(active.ndim - d.ndim)))
        if active.any():
            out /= np.median(d[active])
    return out


class ManipulabilityReweighting:
    """A controller's per-tick ``weighting``: W_t = D_man f(S_t^-1) (eq. 21) at the measured q.

    Called by :class:`controller.whole_body.MeshIKController` after its forward kinematics, so
    that D_man (eq. 20) is that of this tick's configuration. ``scaling`` is
    :attr:`controller.config.ControllerConfig.manipulability_scaling` (:func:`reweight`).
    ``d_man_mean`` is the last tick's mean D_man over the active edges (weight > 0), m/s per
    rad/s, for telemetry (a dot product into preallocated buffers: no allocation on the tick).

    Args:
        kinematics: the controller's :class:`~motionmesh.kinematics.RobotKinematics`.
        edges: (E, 2) the model's edges.
        n_robot_points: the mesh's robot points (the rest are object points).
        scaling: see above.
    """

    def __init__(self, kinematics, edges: np.ndarray, n_robot_points: int, scaling: str = "none"):
        from controller.config import MANIPULABILITY_SCALINGS

        if scaling not in MANIPULABILITY_SCALINGS:
            raise MotionMeshError(f"manipulability scaling must be one of {', '.join(MANIPULABILITY_SCALINGS)}, "
                                  f"got {scaling!r}")
        self.d_man = ManipulabilityWeighting(kinematics, edges, n_robot_points)
        self.scaling = scaling
        self.d_man_mean = float("nan")
        self._active = np.zeros(len(edges))

    def __call__(self, kinematics, weights_t: np.ndarray, object_points: np.ndarray) -> np.ndarray:
        d_man = self.d_man(kinematics, object_points if len(object_points) else None)
        np.greater(weights_t, 0.0, out=self._active, casting="unsafe")
        count = float(self._active.sum())
        self.d_man_mean = float(d_man @ self._active) / count if count else float("nan")
        return reweight(weights_t, d_man, self.scaling)


def reweight(weights_t: np.ndarray, d_man: np.ndarray, scaling: str = "none") -> np.ndarray:
    """W_t from f(S_t^-1) and D_man (eq. 21) under a scaling (:class:`ManipulabilityReweighting`):
    ``none`` and ``median`` are :func:`apply` without and with ``normalise``; ``scale-only``
    multiplies every weight by the median D_man over the active edges (weight > 0)."""
    if scaling == "scale-only":
        active = weights_t > 0
        return weights_t * (np.median(d_man[active]) if active.any() else 1.0)
    return apply(weights_t, d_man, normalise=scaling == "median")
