"""The number of HMM states from the data: held-out likelihood, leaving one demonstration out.

The paper finds its results "highly sensitive to the number of HMM/GMR states" and gives no
rule. Likelihood on the training data cannot choose it (checked on the box's five
demonstrations: BIC falls from K = 4 to K = 40 on the 496 distances and on their 15 principal
components alike): frames at 200 Hz are far from independent, and a smooth curve is always fitted
better by more pieces. What the model is for is the next repetition, so :func:`choose_n_states`
scores each candidate K by how well GMR (eq. 2), learned from all demonstrations but one,
predicts the one left out (placed on the model's phase by dynamic time warping,
:mod:`learning.alignment`): the Gaussian log-likelihood per frame of its features under the
prototype and the variance, averaged over the demonstrations left out. Too few states cut the
motion's corners (large residuals); too many narrow the variance to one repetition's noise
(the residuals of the next one fall outside it). The smallest K within :data:`TOLERANCE` of the
best is chosen: the curve is flat near its top, and fewer states are cheaper and smoother.

The features are the distances standardised and reduced to their principal components holding
99 % of the variance (15 of the box's 496): the distances of one body are highly redundant,
and the criterion should count the motion's degrees of freedom, not its edges. Measured on the
box (5 demonstrations, the full 200 Hz): -25.9, -20.5, -19.9, -19.8 (K = 14, the best), -20.1,
-21.6 and -22.7 nats per frame at K = 4, 8, 12, 14, 18, 30, 40; the 0.4 s-per-state rule also
gives 14 there. Scored at :data:`CRITERION_RATE_HZ` among the candidates 7-28: -20.49, -19.79
(K = 10, chosen), -19.93, -19.98, -20.65, -21.33.
"""

from __future__ import annotations

import warnings

import numpy as np

from motionmesh.errors import MotionMeshError

#: Share of the standardised features' variance the principal components keep.
VARIANCE_KEPT = 0.99
#: The smallest K whose held-out log-likelihood is within this of the best is chosen, nats per frame.
TOLERANCE = 0.2
#: The criterion scores frames this far apart (at most; 50 Hz is 20 ms), 4 x fewer than the
#: learning rate's: consecutive 200 Hz frames say the same, and on the box the curve stays within
#: 0.17 nats/frame of the full rate's and chooses the same K (6 s instead of 25 s; the whole box learn 16-18 s instead of 30).
CRITERION_RATE_HZ = 50.0
#: Candidates, as multiples of the 0.4 s-per-state rule's count.
CANDIDATE_FACTORS = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0)


def candidate_counts(rule: int, min_frames: int) -> list[int]:
    """Candidate K around the rule's ``rule``, at least 2, at most a quarter of the shortest demonstration's frames."""
    from learning.hmm_gmr import _MIN_FRAMES_PER_STATE

    top = max(2, min_frames // _MIN_FRAMES_PER_STATE)
    return sorted({int(np.clip(round(rule * f), 2, top)) for f in CANDIDATE_FACTORS})


def principal_features(sequences: list[np.ndarray], floor: float) -> list[np.ndarray]:
    """Each sequence standardised (the variance floor added) and projected on the principal
    components holding :data:`VARIANCE_KEPT` of the variance."""
    stacked = np.concatenate(sequences)
    mean, scale = stacked.mean(axis=0), np.sqrt(stacked.var(axis=0) + floor)
    _, singular, components = np.linalg.svd((stacked - mean) / scale, full_matrices=False)
    share = np.cumsum(singular**2) / np.sum(singular**2)
    keep = int(np.searchsorted(share, VARIANCE_KEPT) + 1)
    return [((s - mean) / scale) @ components[:keep].T for s in sequences]


def held_out_log_likelihood(features: list[np.ndarray], k: int, rate_hz: float) -> float:
    """Mean over the demonstrations of the log-likelihood per frame of each, left out, under GMR
    learned from the others (module docstring). The candidates' models are a proxy, whatever the
    settings then learn on: aligned, on the principal features, at the estimator's defaults."""
    from learning.alignment import warp_onto
    from learning.hmm_gmr import SpatioTemporalHMM

    scores = []
    for left_out in range(len(features)):
        train = [f for j, f in enumerate(features) if j != left_out]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            # a variance floor of (0.01)^2 in the standardised distances' units: none of the box's
            # 15 components has less spread than that
            model = SpatioTemporalHMM(n_states=k, min_covar=1e-4, time_base="aligned").fit(train, rate_hz)
        mean, variance = model.predict(model.reproduction_times(rate_hz))
        place = np.clip(np.round(warp_onto(features[left_out], mean)).astype(int), 0, len(mean) - 1)
        residual, var = features[left_out] - mean[place], variance[place]
        scores.append(float(np.sum(-0.5 * (residual**2 / var + np.log(2 * np.pi * var)))) / len(place))
    return float(np.mean(scores))


def choose_n_states(sequences: list[np.ndarray], rate_hz: float, candidates: list[int], floor: float = 1e-6,
                    progress=None) -> tuple[int, dict]:
    """K by held-out likelihood (module docstring); also the curve: ``{"criterion", "candidates",
    "scores", "chosen"}``. ``progress(done, total)`` after each candidate."""
    if len(sequences) < 3:
        raise MotionMeshError(f"choosing the number of states leaves one demonstration out: it needs 3 or more, "
                              f"got {len(sequences)} (give --states K)")
    step = max(1, int(round(rate_hz / CRITERION_RATE_HZ)))
    features = [f[::step] for f in principal_features(sequences, floor)]
    scores = []
    for done, k in enumerate(candidates, 1):
        scores.append(held_out_log_likelihood(features, k, rate_hz / step))
        if progress is not None:
            progress(done, len(candidates))
    best = max(scores)
    chosen = next(k for k, s in zip(candidates, scores) if s >= best - TOLERANCE)
    return chosen, {"criterion": "held-out log-likelihood per frame, one demonstration left out",
                    "candidates": list(map(int, candidates)), "scores": [round(s, 4) for s in scores],
                    "chosen": int(chosen)}
