"""Complexity reduction: choose a subset of the distance-mesh elements (paper sec. II-E).

Two methods pick one subset for the whole motion (the paper: recomputing it per time step
makes the mesh, and so the motion, discontinuous); edges left out of the cost
(``edge_fixed``) are never selected, and ``fraction`` counts the whole mesh as the paper
does: round(fraction * E) of the E edges are kept, at least one and at most the non-fixed
("candidate") ones (on the box's 496 edges, 438 free: 5 % keeps 25; above 88 % every free edge).

* **simple** (:func:`select_simple`): the edges with the largest weights summed over time.
* **spring** (:func:`select_spring`, eq. 23-28): every edge j = (a, b) is a spring of stiffness

      D_j = W_jj / (d^_j^T d^_j)                                            (sec. II-E)
      D_j (3x3) = D_j R_j diag(1, 0, 0) R_j^T = D_j u_j u_j^T               (eq. 28)

  with u_j the unit edge direction. Point i is held by K_i = sum_{j at i} D_j (eq. 24); the
  volume of its unit-energy ellipsoid (eq. 25) is, up to a constant factor,

      v_i = sqrt(det(K_i^-1)) = det(K_i)^(-1/2)                              (eq. 26)

  and c_r = sum_i v_i over all n points (eq. 27). Springs are removed greedily, each time
  the one whose removal increases c_r least, until the wanted number remains.

Choices the paper leaves open (one line each):

* "Summed W_t and d^_t": W_jj is the time mean of W_t (the sum / T) and |d^_j| the time mean
  of the prototype length d^_t (m); a common factor on every D_j scales c_r uniformly and
  does not change the selection, so sum and mean are equivalent.
* The direction u_j of "summed d^" is that of the time-mean edge vector, from the points'
  mean positions ``mean_points`` (any rigid motion or reflection of them gives the same
  selection: det(K_i) is rotation invariant). Learning records them where it saw the points
  (``MeshModel.mean_points``); :func:`mean_points_from_prototype` recovers such positions
  for a model without them (multidimensional scaling of the mean prototype: on the 5-demo box
  model it places the points 5.7 cm rms, 12.8 cm at most, from where learning saw them, and
  the 5 % spring selection then shares 12 of its 25 edges with the one on the real points).
* Stiffnesses are divided by their median over the candidates (dimensionless, typical 1), and
  every K_i gets a tiny isotropic stiffness ``regularisation * I`` (default 1e-6): a point with
  fewer than 3 independent springs then has a large but finite volume (regularisation^-1/2 per
  missing direction: 1e3, 1e6, 1e9 for 1, 2, 3 missing), so c_r stays comparable.
* c_r sums every point of the mesh, object points included (eq. 27 runs over i = 1..n).
* A spring whose endpoints' mean positions coincide has no direction and stiffens nothing.
* Ties in the greedy step go to the lower edge index; in the simple method to the lower index.

Cost: after a removal only the two endpoints' K change, so only the springs at those points
get a new removal cost (batched 3x3 eigenvalues, accurate for the near-singular K of
points with one spring left); 496 edges down to 5 % take a few tens of milliseconds.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from motionmesh.errors import MotionMeshError

__all__ = [
    "DEFAULT_REGULARISATION",
    "SpringRemoval",
    "greedy_spring_removal",
    "mean_points_from_prototype",
    "n_selected",
    "select_edges",
    "select_simple",
    "select_spring",
    "selected_weights",
    "spring_cost",
    "spring_directions",
    "spring_stiffness",
    "spring_volumes",
]

#: Isotropic stiffness added to every K_i, relative to the median spring stiffness.
DEFAULT_REGULARISATION = 1e-6

METHODS = ("simple", "spring")


# -- common ---------------------------------------------------------------------------------
def n_selected(fraction: float, n_candidates: int, n_edges: int | None = None) -> int:
    """Edges kept: round(fraction * n_edges), at least 1 and at most ``n_candidates``;
    ``0 < fraction <= 1``. ``n_edges`` (default ``n_candidates``): the whole mesh, as the paper
    counts its fractions (5 % of the box's 496 edges: 25), though only the ``n_candidates``
    edges in the cost can be kept."""
    if isinstance(fraction, bool) or not isinstance(fraction, numbers.Real):
        raise MotionMeshError(f"fraction must be a number in (0, 1], got {fraction!r}")
    f = float(fraction)
    if not (math.isfinite(f) and 0.0 < f <= 1.0):
        raise MotionMeshError(f"fraction must be in (0, 1], got {fraction!r}")
    if n_candidates < 1:
        raise MotionMeshError("no edges to select from: every edge is left out of the cost")
    total = n_candidates if n_edges is None else int(n_edges)
    if total < n_candidates:
        raise MotionMeshError(f"{n_candidates} candidate edges out of a mesh of {total}")
    return min(n_candidates, max(1, int(math.floor(f * total + 0.5))))


def _weights_2d(weights) -> np.ndarray:
    w = np.asarray(weights, dtype=float)
    if w.ndim == 1:
        w = w[None]
    if w.ndim != 2 or w.shape[1] == 0:
        raise MotionMeshError(f"weights must be (T, E) or (E,), got shape {np.shape(weights)}")
    if not (np.isfinite(w).all() and (w >= 0).all()):
        raise MotionMeshError("weights must be finite and >= 0")
    return w


def _candidates(edge_fixed, n_edges: int) -> np.ndarray:
    if edge_fixed is None:
        return np.ones(n_edges, dtype=bool)
    fixed = np.asarray(edge_fixed)
    if fixed.dtype != bool or fixed.shape != (n_edges,):
        raise MotionMeshError(f"edge_fixed must be a ({n_edges},) bool array, got {fixed.dtype} {fixed.shape}")
    return ~fixed


def selected_weights(weights: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """W_t with the unselected edges zeroed: (T, E) or (E,) -> a new array of the same shape.

    The kept weights are not rescaled: c_cf then sums fewer terms, as in the paper's Fig. 7.
    """
    w = np.asarray(weights, dtype=float)
    m = np.asarray(mask)
    if m.dtype != bool or m.shape != (w.shape[-1],):
        raise MotionMeshError(f"mask must be a ({w.shape[-1]},) bool array, got {m.dtype} {m.shape}")
    return np.where(m, w, 0.0)


# -- simple method ----------------------------------------------------------------------------
def select_simple(weights: np.ndarray, fraction: float, edge_fixed: np.ndarray | None = None) -> np.ndarray:
    """Keep the ``fraction`` of candidate edges with the largest weights summed over time.

    Args:
        weights: (T, E) W_t (or (E,)), dimensionless, >= 0.
        fraction: share of all the edges to keep (of the mesh's E, as the paper counts), among
            the non-fixed ones, 0 < fraction <= 1.
        edge_fixed: (E,) bool, edges left out of the cost (never selected).

    Returns:
        (E,) bool mask of the selected edges.
    """
    w = _weights_2d(weights)
    cand = _candidates(edge_fixed, w.shape[1])
    idx = np.flatnonzero(cand)
    k = n_selected(fraction, len(idx), w.shape[1])
    summed = w.sum(axis=0)[idx]
    keep = idx[np.argsort(-summed, kind="stable")[:k]]
    mask = np.zeros(w.shape[1], dtype=bool)
    mask[keep] = True
    return mask


# -- spring method ----------------------------------------------------------------------------
def spring_stiffness(weights: np.ndarray, prototype: np.ndarray) -> np.ndarray:
    """D_j = mean_t W_jj,t / (mean_t d^_j,t)^2 (sec. II-E), 1/m^2 (W is dimensionless).

    Args:
        weights: (T, E) W_t (or (E,)).
        prototype: (T, E) d^_t in metres (or (E,)), positive.
    """
    w = _weights_2d(weights)
    d = np.asarray(prototype, dtype=float)
    d = d[None] if d.ndim == 1 else d
    if d.ndim != 2 or d.shape[1] != w.shape[1]:
        raise MotionMeshError(f"prototype {np.shape(prototype)} does not match weights {np.shape(weights)}")
    length = d.mean(axis=0)
    if not (np.isfinite(length).all() and (length > 0).all()):
        raise MotionMeshError("prototype lengths must be positive and finite")
    return w.mean(axis=0) / length**2


def spring_directions(mean_points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(E, 3) unit directions u_j of the edges between the mean points (n, 3); zero rows for
    coincident endpoints."""
    pts = np.asarray(mean_points, dtype=float)
    edges = np.asarray(edges)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.isfinite(pts).all():
        raise MotionMeshError(f"mean_points must be a finite (n, 3) array, got shape {pts.shape}")
    if edges.size and edges.max() >= len(pts):
        raise MotionMeshError(f"edges refer to point {int(edges.max())} but mean_points has {len(pts)} rows")
    diff = pts[edges[:, 1]] - pts[edges[:, 0]]
    length = np.linalg.norm(diff, axis=1)
    ok = length > 1e-12
    return np.where(ok[:, None], diff / np.where(ok, length, 1.0)[:, None], 0.0)


def _rank_one(stiffness: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(E, 3, 3) D_j u_j u_j^T (eq. 28)."""
    return stiffness[:, None, None] * directions[:, :, None] * directions[:, None, :]


def _point_stiffness(rank1: np.ndarray, edges: np.ndarray, active: np.ndarray, n_points: int,
                     isotropic: float) -> np.ndarray:
    """(n, 3, 3) K_i = isotropic I + sum of the active springs at i (eq. 24)."""
    k = np.zeros((n_points, 3, 3))
    k[:] = isotropic * np.eye(3)
    np.add.at(k, edges[active, 0], rank1[active])
    np.add.at(k, edges[active, 1], rank1[active])
    return k


def _logdet(k: np.ndarray, floor: float) -> np.ndarray:
    """log det of stacked SPD 3x3 matrices from their eigenvalues, each floored at ``floor``
    (the isotropic stiffness: a lower bound of every eigenvalue in exact arithmetic)."""
    return np.log(np.maximum(np.linalg.eigvalsh(k), floor)).sum(axis=-1)


def spring_volumes(stiffness: np.ndarray, directions: np.ndarray, edges: np.ndarray, n_points: int,
                   active: np.ndarray | None = None, isotropic: float = DEFAULT_REGULARISATION) -> np.ndarray:
    """(n,) v_i = sqrt(det(K_i^-1)) (eq. 26) for the ``active`` springs (default all).

    ``stiffness`` (E,) and ``isotropic`` share units (e.g. 1/m^2); v in the matching units.
    """
    edges = np.asarray(edges)
    act = np.ones(len(edges), dtype=bool) if active is None else np.asarray(active, dtype=bool)
    k = _point_stiffness(_rank_one(np.asarray(stiffness, float), np.asarray(directions, float)), edges, act,
                         n_points, isotropic)
    return np.exp(-0.5 * _logdet(k, isotropic))


def spring_cost(stiffness, directions, edges, n_points: int, active=None,
                isotropic: float = DEFAULT_REGULARISATION) -> float:
    """c_r = sum_i v_i (eq. 27)."""
    return float(spring_volumes(stiffness, directions, edges, n_points, active, isotropic).sum())


@dataclass(frozen=True)
class SpringRemoval:
    """Result of :func:`greedy_spring_removal`.

    Attributes:
        kept: (E,) bool, the springs left.
        order: (R,) edge indices in the order they were removed.
        cost: (R + 1,) c_r (eq. 27) before any and after each removal; non-decreasing.
    """

    kept: np.ndarray
    order: np.ndarray
    cost: np.ndarray


def greedy_spring_removal(stiffness: np.ndarray, directions: np.ndarray, edges: np.ndarray, n_points: int,
                          candidates: np.ndarray, n_keep: int,
                          isotropic: float = DEFAULT_REGULARISATION) -> SpringRemoval:
    """Remove springs one by one, each time the one increasing c_r (eq. 27) least.

    Removing spring j = (a, b) changes only K_a and K_b, so its cost increase is
    v_a' - v_a + v_b' - v_b with v' = exp(-log det(K - D_j u_j u_j^T) / 2); it is cached per
    spring and recomputed only for the springs at the two points a removal touches.

    Args:
        stiffness: (E,) D_j >= 0 (any unit; ``isotropic`` in the same unit, > 0).
        directions: (E, 3) unit u_j (zero rows: no stiffness).
        edges: (E, 2) point indices.
        n_points: n.
        candidates: (E,) bool, the springs present at the start (the others never count).
        n_keep: springs to leave (1 <= n_keep <= number of candidates).
    """
    edges = np.asarray(edges, dtype=np.int64)
    stiffness = np.asarray(stiffness, dtype=float)
    active = np.asarray(candidates, dtype=bool).copy()
    if not isotropic > 0:
        raise MotionMeshError(f"the isotropic stiffness must be positive, got {isotropic!r}")
    if not 0 < n_keep <= active.sum():
        raise MotionMeshError(f"n_keep={n_keep} must be in [1, {int(active.sum())}]")
    if not (np.isfinite(stiffness).all() and (stiffness >= 0).all()):
        raise MotionMeshError("spring stiffnesses must be finite and >= 0")
    rank1 = _rank_one(stiffness, np.asarray(directions, dtype=float))
    k = _point_stiffness(rank1, edges, active, n_points, isotropic)
    logdet = _logdet(k, isotropic)
    volume = np.exp(-0.5 * logdet)
    incident = [np.flatnonzero((edges[:, 0] == p) | (edges[:, 1] == p)) for p in range(n_points)]
    delta = np.full(len(edges), np.inf)  # c_r increase if removed; inf for absent springs
    part = np.zeros((len(edges), 2))  # the two endpoints' shares of delta

    def refresh(springs: np.ndarray) -> None:
        springs = springs[active[springs]]
        if not len(springs):
            return
        for side in (0, 1):
            p = edges[springs, side]
            ld = _logdet(k[p] - rank1[springs], isotropic)
            part[springs, side] = volume[p] * np.expm1(-0.5 * (ld - logdet[p]))
        delta[springs] = part[springs].sum(axis=1)

    refresh(np.flatnonzero(active))
    n_remove = int(active.sum()) - int(n_keep)
    order = np.empty(n_remove, dtype=np.int64)
    cost = np.empty(n_remove + 1)
    cost[0] = volume.sum()
    for step in range(n_remove):
        j = int(np.argmin(delta))
        order[step] = j
        active[j] = False
        delta[j] = np.inf
        ends = np.unique(edges[j])
        for p in ends:
            inc = incident[p][active[incident[p]]]
            k[p] = isotropic * np.eye(3) + rank1[inc].sum(axis=0)
        logdet[ends] = _logdet(k[ends], isotropic)
        volume[ends] = np.exp(-0.5 * logdet[ends])
        refresh(np.unique(np.concatenate([incident[p] for p in ends])))
        cost[step + 1] = volume.sum()
    return SpringRemoval(kept=active, order=order, cost=cost)


def select_spring(weights: np.ndarray, prototype: np.ndarray, edges: np.ndarray, mean_points: np.ndarray,
                  fraction: float, edge_fixed: np.ndarray | None = None,
                  regularisation: float = DEFAULT_REGULARISATION) -> np.ndarray:
    """The spring method of sec. II-E (eq. 23-28): greedy removal minimising c_r.

    Args:
        weights: (T, E) W_t, dimensionless.
        prototype: (T, E) d^_t, m.
        edges: (E, 2) point index pairs.
        mean_points: (n, 3) the points' mean positions over the motion (m; any frame), for the
            spring directions.
        fraction: share of all the edges to keep (of the mesh's E, as the paper counts), among
            the non-fixed ones, 0 < fraction <= 1.
        edge_fixed: (E,) bool, edges left out of the cost (never springs, never selected).
        regularisation: isotropic stiffness added to every K_i, relative to the median spring.

    Returns:
        (E,) bool mask of the selected edges.
    """
    w = _weights_2d(weights)
    edges = np.asarray(edges, dtype=np.int64)
    if edges.ndim != 2 or edges.shape != (w.shape[1], 2):
        raise MotionMeshError(f"edges must be ({w.shape[1]}, 2), got shape {edges.shape}")
    cand = _candidates(edge_fixed, w.shape[1])
    k = n_selected(fraction, int(cand.sum()), len(cand))
    if not (math.isfinite(regularisation) and regularisation > 0):
        raise MotionMeshError(f"regularisation must be positive, got {regularisation!r}")
    stiffness = spring_stiffness(w, prototype)
    positive = stiffness[cand][stiffness[cand] > 0]
    if not len(positive):
        raise MotionMeshError("every candidate edge has zero weight: nothing to select by")
    stiffness = np.where(cand, stiffness / np.median(positive), 0.0)
    directions = spring_directions(mean_points, edges)
    n_points = max(int(edges.max()) + 1, len(mean_points))
    return greedy_spring_removal(stiffness, directions, edges, n_points, cand, k, regularisation).kept


# -- mean positions from a model ------------------------------------------------------------
def mean_points_from_prototype(prototype: np.ndarray, edges: np.ndarray, n_points: int,
                               iterations: int = 200) -> np.ndarray:
    """(n, 3) point positions whose distances best match the time-mean prototype (m).

    Classical multidimensional scaling of the mean distances, refined by SMACOF stress
    majorisation (the mean distances of moving points, and the mix of robot link-link and
    human link-object distances, are not exactly Euclidean). Defined up to a rigid motion and
    reflection, which do not change the spring selection. Needs every pair as an edge.
    """
    d = np.asarray(prototype, dtype=float)
    mean = d.mean(axis=0) if d.ndim == 2 else d
    edges = np.asarray(edges, dtype=np.int64)
    dist = np.zeros((n_points, n_points))
    seen = np.zeros((n_points, n_points), dtype=bool)
    dist[edges[:, 0], edges[:, 1]] = dist[edges[:, 1], edges[:, 0]] = mean
    seen[edges[:, 0], edges[:, 1]] = seen[edges[:, 1], edges[:, 0]] = True
    np.fill_diagonal(seen, True)
    if not seen.all():
        raise MotionMeshError("mean positions need the complete distance mesh (every pair an edge)")
    centre = np.eye(n_points) - 1.0 / n_points
    gram = -0.5 * centre @ (dist**2) @ centre
    val, vec = np.linalg.eigh(gram)
    top = np.argsort(val)[::-1][:3]
    x = vec[:, top] * np.sqrt(np.maximum(val[top], 0.0))
    for _ in range(int(iterations)):  # SMACOF (Guttman transform, unit weights)
        cur = np.linalg.norm(x[:, None] - x[None], axis=-1)
        ratio = np.where(cur > 1e-12, dist / np.where(cur > 1e-12, cur, 1.0), 0.0)
        b = -ratio
        np.fill_diagonal(b, 0.0)
        np.fill_diagonal(b, -b.sum(axis=1))
        x = b @ x / n_points
    return x


def select_edges(model, fraction: float, method: str = "simple", mean_points: np.ndarray | None = None,
                 regularisation: float = DEFAULT_REGULARISATION) -> np.ndarray:
    """The selection mask (E,) for a :class:`~motionmesh.model_artifact.MeshModel`.

    ``method`` is ``"simple"`` or ``"spring"``; for ``"spring"`` without ``mean_points`` the
    positions are the model's own (``model.mean_points``, where learning saw the points), or
    for a model without them :func:`mean_points_from_prototype`. Use :func:`selected_weights`
    to get the weights the controller should use.
    """
    if method == "simple":
        return select_simple(model.weights, fraction, model.edge_fixed)
    if method == "spring":
        if mean_points is None:
            mean_points = model.mean_points
        if mean_points is None:
            mean_points = mean_points_from_prototype(model.prototype, model.edges, model.n_points)
        return select_spring(model.weights, model.prototype, model.edges, mean_points, fraction,
                             model.edge_fixed, regularisation)
    raise MotionMeshError(f"unknown edge-selection method {method!r} (use one of {', '.join(METHODS)})")
