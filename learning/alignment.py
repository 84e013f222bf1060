"""A common phase for demonstrations that differ in tempo: dynamic time warping onto a mean.

The statistics of eq. 1 and the GMR of eq. 2 regress every distance on time. If each
repetition is only stretched linearly onto the mean duration, the repetitions' timing
differences become spatial variance: a distance that changes fast looks uncertain because it
moves fast, and loses weight (eq. 3-4) for that reason alone. Measured on known curves under
known time warps: GMR's std was 3.1 x the noise at +-10 % warps and 121 x at +-35 %.

So each demonstration gets a phase in [0, 1] per frame that puts the same moment of the task
at the same phase in every repetition, as the paper's ref. [4] does with dynamic time warping
(DTW), here onto a mean that is refined from the aligned repetitions
(:func:`align_phases`, DTW barycentre averaging in its simplest form). The HMM then segments the
aligned demonstrations and GMR regresses on that phase mapped onto the mean duration
(``SpatioTemporalHMM(time_base="aligned")``).

Features are compared standardised (each dimension by its spread over all frames, with the
variance floor added, so that near-constant distances do not steer the warp); a Sakoe-Chiba band
keeps the warp within ``band`` of the diagonal (a third of the motion by default: +-35 % warps
fit inside it). Units: phases are dimensionless; times in the caller's seconds.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from learning.demos.skeleton_map import resample_uniform
from motionmesh.errors import MotionMeshError

#: The warp stays within this fraction of the motion from the diagonal (Sakoe-Chiba band).
BAND = 0.35
#: The DTW path, a staircase at frame resolution, is smoothed over this fraction of the motion
#: either side (a frame's error on a fast distance is spatial error again).
SMOOTHING = 0.02
#: Refinements of the mean the demonstrations are aligned onto (one more changed the phases by
#: less than a frame on the test curves).
ITERATIONS = 3


@njit(cache=True)
def _dtw_path(cost, band):  # pragma: no cover - compiled
    """The monotone path through ``cost`` (n, m) of least summed cost from (0, 0) to the end,
    steps (1, 0), (0, 1), (1, 1), within ``band`` of the diagonal; as (k, 2) indices."""
    n, m = cost.shape
    acc = np.full((n, m), np.inf)
    for i in range(n):
        centre = i * (m - 1) / max(n - 1, 1)
        lo = max(0, int(centre - band))
        hi = min(m - 1, int(centre + band) + 1)
        for j in range(lo, hi + 1):
            if i == 0 and j == 0:
                acc[i, j] = cost[i, j]
                continue
            best = np.inf
            if i > 0 and acc[i - 1, j] < best:
                best = acc[i - 1, j]
            if j > 0 and acc[i, j - 1] < best:
                best = acc[i, j - 1]
            if i > 0 and j > 0 and acc[i - 1, j - 1] < best:
                best = acc[i - 1, j - 1]
            acc[i, j] = cost[i, j] + best
    path = np.empty((n + m, 2), dtype=np.int64)
    i, j, k = n - 1, m - 1, 0
    while True:
        path[k, 0], path[k, 1] = i, j
        k += 1
        if i == 0 and j == 0:
            break
        if i == 0:
            j -= 1
        elif j == 0:
            i -= 1
        else:
            diag, up, left = acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1]
            if diag <= up and diag <= left:
                i, j = i - 1, j - 1
            elif up <= left:
                i -= 1
            else:
                j -= 1
    return path[:k][::-1]


def _squared_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, m) squared Euclidean distances between the rows of ``a`` and ``b``."""
    d = (a * a).sum(axis=1)[:, None] + (b * b).sum(axis=1)[None, :] - 2.0 * a @ b.T
    return np.maximum(d, 0.0)


def warp_onto(sequence: np.ndarray, reference: np.ndarray, band: float = BAND) -> np.ndarray:
    """For each frame of ``sequence`` (n, D), where it falls on ``reference`` (m, D): a
    fractional reference index, non-decreasing, from the mean of the reference frames the first
    frame matches (0 unless it matches several) to that of the last's (m - 1 likewise)."""
    n, m = len(sequence), len(reference)
    if n < 2 or m < 2:
        raise MotionMeshError(f"time warping needs 2 frames or more on each side, got {n} and {m}")
    path = _dtw_path(_squared_distances(sequence, reference), float(band * max(n, m)))
    # frames matched to several reference frames take their mean; frames sharing a reference
    # frame are spread evenly up to the next one, so that the phase keeps increasing
    where = np.zeros(n)
    count = np.zeros(n)
    np.add.at(where, path[:, 0], path[:, 1].astype(float))
    np.add.at(count, path[:, 0], 1.0)
    where /= count
    index = np.arange(n, dtype=float)
    steps = np.flatnonzero(np.diff(where) > 0) + 1
    knots = np.concatenate([[0], steps, [n - 1]])
    values = np.concatenate([[where[0]], where[steps], [where[-1]]])
    knots, first = np.unique(knots, return_index=True)
    warp = np.interp(index, knots, values[first])
    return _smooth(warp, max(1, int(round(SMOOTHING * n))))


def _smooth(warp: np.ndarray, half: int) -> np.ndarray:
    """A moving average over 2 half + 1 frames (monotone stays monotone), the ends pinned."""
    if half < 1 or len(warp) < 3:
        return warp
    padded = np.concatenate([2 * warp[0] - warp[half:0:-1], warp, 2 * warp[-1] - warp[-2:-half - 2:-1]])
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    return np.convolve(padded, kernel, mode="valid")


def align_phases(sequences: list[np.ndarray], floor: float = 1e-6, band: float = BAND,
                 iterations: int = ITERATIONS) -> list[np.ndarray]:
    """A phase in [0, 1] per frame of each sequence (T_i, D), common to all (module docstring).

    The reference starts as the demonstration of median length; each iteration warps every
    demonstration onto it and replaces it by their mean at each reference frame.
    """
    stacked = np.concatenate(sequences)
    mean, scale = stacked.mean(axis=0), np.sqrt(stacked.var(axis=0) + floor)
    z = [(np.asarray(s, dtype=float) - mean) / scale for s in sequences]
    lengths = [len(s) for s in z]
    reference = z[int(np.argsort(lengths)[len(lengths) // 2])].copy()
    m = len(reference)
    grid = np.arange(m, dtype=float)
    rounds = max(1, int(iterations))
    for done in range(1, rounds + 1):
        warps = [warp_onto(s, reference, band) for s in z]
        if done < rounds:  # each demonstration resampled at the reference's frames, then averaged
            reference = np.mean([resample_uniform(w, s, grid) for s, w in zip(z, warps)], axis=0)
    return [w / (m - 1) for w in warps]
