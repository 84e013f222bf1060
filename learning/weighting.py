"""Variance -> importance weights W_t = f(S_t^-1) (paper sec. II-B, eq. 3-4).

Eq. 3 uses the raw precision W_t = S_t^-1 of the GMR variance (eq. 2) as the importance of
every distance-mesh element. On real demonstrations those precisions span 4-6 orders of
magnitude: a distance the demonstrator happened to hold nearly constant (or one that barely
moves because both points sit on the same limb) gets a variance at the noise floor and a
weight 10^4-10^6 times that of a distance that varies between repetitions. A handful of
such near-constant distances then dominate c_cf (eq. 6) and the IK's gradient, and the task
is reproduced by "keeping the forearm length right" rather than by putting the hands on the
box. The paper's discussion (sec. IV) names this large discrepancy of the variance elements,
"prioritizing occasionally the wrong distance mesh elements", as its main open challenge,
and eq. 4 leaves room for a taming function f.

The f used here (documented in :func:`precision_to_weight`) is a power law relative to the
median precision, clipped to a fixed dynamic range. It keeps the ordering of eq. 3 (more
precise = more important), is positive (W_t positive definite over the edges in the cost)
and scale-free (the same for metres or millimetres, and independent of the absolute noise).
"""

from __future__ import annotations

import numpy as np

from motionmesh.errors import MotionMeshError

__all__ = ["movement_relative_variance", "precision_to_weight"]


def precision_to_weight(
    variance: np.ndarray,
    exponent: float = 0.5,
    dynamic_range: float = 1e3,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """Importance weights W_t = f(S_t^-1) from GMR variances (eq. 4).

    With precision p = 1 / S (element-wise, S the diagonal of eq. 2) and m = 1 / median(S),
    the median precision, taken over all frames and all edges in the cost:

        f(p) = clip((p / m) ** exponent, 1 / dynamic_range, dynamic_range)

    * ``exponent`` (0 < exponent; default 0.5) compresses orders of magnitude: 0.5 weights
      by inverse standard deviation instead of inverse variance, so a 10^6 spread of
      precisions becomes a 10^3 spread of weights. ``exponent=1`` and an infinite dynamic
      range give eq. 3 up to the factor 1/m.
    * ``dynamic_range`` (>= 1; default 1e3) bounds every weight to [1/dynamic_range,
      dynamic_range] times the median weight (which is 1), so no edge can outweigh the
      typical one by more than that, however constant it was in the demonstrations.
    * The median makes the weights dimensionless with a typical value of 1, so the gain
      K_cf (eq. 12) has the same meaning for every task.

    f is monotone non-decreasing in p and strictly positive, so W_t = diag(f) is positive
    definite over the edges in the cost (eq. 4).

    Args:
        variance: (T, E) GMR variances S_t (or (E,) for one frame), data units squared.
            Must be positive and finite on edges in the cost.
        exponent: power applied to the relative precision.
        dynamic_range: clip bound relative to the median weight.
        mask: optional (E,) or (T, E) bool, True for edges **left out** of the cost (e.g.
            ``MeshModel.edge_fixed``: distances the robot's geometry holds constant). Those
            get weight exactly 0 and do not enter the median; their variance is ignored.

    Returns:
        Weights with the shape of ``variance``: in [1/dynamic_range, dynamic_range] on
        edges in the cost, 0 on masked edges.

    Raises:
        MotionMeshError: bad parameters, a mask of the wrong shape, every edge masked, or a
            non-positive / non-finite variance on an edge in the cost.
    """
    var = np.asarray(variance, dtype=float)
    if var.ndim not in (1, 2) or var.size == 0:
        raise MotionMeshError(f"variance must be a non-empty (T, E) or (E,) array, got shape {var.shape}")
    if not (np.isfinite(exponent) and exponent > 0):
        raise MotionMeshError(f"exponent must be positive, got {exponent!r}")
    if not (dynamic_range >= 1):  # also rejects NaN
        raise MotionMeshError(f"dynamic_range must be >= 1, got {dynamic_range!r}")

    if mask is None:
        excluded = np.zeros(var.shape, dtype=bool)
    else:
        m = np.asarray(mask)
        if m.dtype != bool:
            raise MotionMeshError(f"mask must be a bool array, got dtype {m.dtype}")
        try:
            excluded = np.broadcast_to(m, var.shape)
        except ValueError:
            raise MotionMeshError(
                f"mask of shape {m.shape} does not match variance of shape {var.shape}"
            ) from None
    included = ~excluded
    if not included.any():
        raise MotionMeshError("every edge is masked; no weights to compute")

    v = var[included]
    if not (np.isfinite(v).all() and (v > 0).all()):
        n_bad = int((~(np.isfinite(v) & (v > 0))).sum())
        raise MotionMeshError(f"{n_bad} variances of edges in the cost are not positive and finite")

    # Relative precision p / m = median(S) / S: computed from variances so that tiny
    # variances cannot overflow 1 / S.
    median_var = float(np.median(v))
    rel = (median_var / v) ** float(exponent)
    lo = 1.0 / float(dynamic_range)
    out = np.zeros(var.shape, dtype=float)
    out[included] = np.clip(rel, lo, float(dynamic_range))
    return out


def movement_relative_variance(variance: np.ndarray, prototype: np.ndarray, floor: float = 1e-6) -> np.ndarray:
    """Each edge's GMR variance over its own movement: S_t / Var_t(d^), (T, E) (a deviation from
    eq. 3, ``[weights] basis = "movement"``).

    Eq. 3 ranks edges by precision alone, so the most precise edges are those the demonstrations
    held constant: on the box model the top 20 by summed weight were all at the weight cap, feet
    to feet, head to shoulder, elbow to hand (ranges 0.00-0.05 cm), which the feet and balance
    tasks hold anyway and which carry nothing of the task. Relative to how far each edge moves
    over the motion, an edge counts as precise where its repetitions agree much more closely than
    it moves: the box's top 20 become wrist, thumb and hand to the box (ranges 36-42 cm) and toe
    and knee to the box (where the box goes relative to the standing feet). ``floor`` (data
    units squared) keeps an edge that never moves from dividing by zero; such an edge gets a
    large relative variance, so a small weight.
    """
    var = np.asarray(variance, dtype=float)
    proto = np.asarray(prototype, dtype=float)
    if var.shape != proto.shape or var.ndim != 2:
        raise MotionMeshError(f"variance {var.shape} and prototype {proto.shape} must be the same (T, E)")
    return var / np.maximum(proto.var(axis=0), float(floor))
