"""Left-right continuous HMM + Gaussian Mixture Regression over time (paper sec. II-B, eq. 1-2).

The paper encodes every element of the distance mesh d_t of several demonstrations with a
continuous HMM (CHMM), then extracts per state g and per dimension the spatio-temporal
Gaussian of eq. 1::

    mu_g = [mu_s,g, mu_t,g],   Sigma_g = [[Sigma_s,g, Sigma_ts,g], [Sigma_ts,g, Sigma_t,g]]

and reproduces a prototype d^_t with its spatial variance (eq. 2) by GMR over time
(Calinon & Billard, the paper's ref. [11]).

How this module does it:

* The HMM is hmmlearn's ``GaussianHMM`` with diagonal covariances, constrained to be
  **left-right**: ``startprob = [1, 0, ..., 0]``, ``transmat`` upper bidiagonal (stay or move
  to the next state). Baum-Welch keeps zero probabilities at zero, so the structure survives
  training. It is initialised by cutting every demonstration into K equal time segments, so
  state k starts out as "the k-th K-th of the motion" and states follow time.
* The HMM only does the temporal alignment of demonstrations that differ in tempo. The eq.-1
  statistics are then computed in data units from its state posteriors gamma (one
  ``predict_proba`` per sequence) and the time stamp of every frame.
* GMR conditions the mixture over (t, d) on t, per dimension, vectorised over t and D.

Units: everything the estimator reports (means_, covars_, cross_covars_, predict) is in data
units (metres for distances, radians for joint angles) and seconds. Internally the features
are standardised for the HMM, which only changes numerics.
"""

from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np
from hmmlearn.hmm import GaussianHMM
from scipy.special import logsumexp
from sklearn.exceptions import NotFittedError

from motionmesh.errors import MotionMeshError

__all__ = [
    "DEFAULT_N_STATES",
    "DEFAULT_TIME_BASE",
    "SECONDS_PER_STATE",
    "SpatioTemporalHMM",
    "TIME_BASES",
    "suggest_n_states",
]

#: Default number of HMM states: ``"by_duration"``, about one state per ``SECONDS_PER_STATE``
#: of motion (:func:`suggest_n_states`; the learning settings' ``n_states = 0``). The paper
#: (sec. IV) notes that HMM/GMR results are highly sensitive to the count: too few states smear
#: distinct phases of the motion into one linear piece (the prototype cuts corners, the variance
#: absorbs the curvature), too many leave each with a handful of frames per demonstration (noisy
#: variances, over-fitted alignment); a fixed count over-smooths long tasks and over-fits short
#: ones (12 states suit the 4-6 s clap and box).
DEFAULT_N_STATES = "by_duration"
#: Default time base: each frame at its phase from dynamic time warping (why:
#: :class:`learning.settings.LearnSettings`, whose default this is).
DEFAULT_TIME_BASE = "aligned"

#: Motion time covered by one state in :func:`suggest_n_states`.
SECONDS_PER_STATE = 0.4

#: Fewest frames per state (per demonstration) ``suggest_n_states`` allows, so that each
#: state's variance is estimated from more than a couple of samples.
_MIN_FRAMES_PER_STATE = 4

#: The time bases GMR can regress on (``time_base``).
TIME_BASES = ("normalized", "absolute", "aligned")


def suggest_n_states(
    durations_s: Sequence[float] | float,
    n_frames: Sequence[int] | int,
    seconds_per_state: float = SECONDS_PER_STATE,
) -> int:
    """A sane number of HMM states: one per ``seconds_per_state`` of mean motion duration,
    capped so that the shortest demonstration has at least a few frames per state.

    Args:
        durations_s: duration of each demonstration (or one value).
        n_frames: frame count of each demonstration (or one value).
        seconds_per_state: motion time per state (default 0.4 s).

    Returns:
        An int >= 1.
    """
    durations = np.atleast_1d(np.asarray(durations_s, dtype=float))
    frames = np.atleast_1d(np.asarray(n_frames, dtype=int))
    if durations.size == 0 or frames.size == 0:
        raise MotionMeshError("suggest_n_states needs at least one demonstration")
    if not seconds_per_state > 0:
        raise MotionMeshError(f"seconds_per_state must be positive, got {seconds_per_state}")
    by_time = int(round(float(durations.mean()) / seconds_per_state))
    by_frames = int(frames.min()) // _MIN_FRAMES_PER_STATE
    return max(1, min(by_time, by_frames))


class _LeftRightGaussianHMM(GaussianHMM):
    """``GaussianHMM`` whose M-step (a) floors each feature's variance at its own value, and
    (b) leaves states that received no posterior mass untouched.

    hmmlearn's ``min_covar`` is only used at initialisation and is one scalar; here the
    floor is per feature because the features are standardised with per-feature scales while
    the floor is meant in data units. A left-right state that no sequence reaches (or only
    at its very last frame) would otherwise get NaN means or an all-zero transmat row.
    """

    # Set by SpatioTemporalHMM before fitting; (D,) floor in standardised units.
    covar_floor: np.ndarray | float = 0.0

    def _compute_log_likelihood(self, X):
        # Same diagonal Gaussian log-density as hmmlearn's, expanded into matrix products
        # instead of a (frames, states, features) temporary: ~10x faster for D ~ 500. The
        # features are standardised and the variances floored, so the expansion loses
        # nothing of note to cancellation.
        precision = 1.0 / self._covars_                                   # (K, D)
        const = (
            self.n_features * np.log(2.0 * np.pi)
            + np.log(self._covars_).sum(axis=1)
            + (self.means_**2 * precision).sum(axis=1)
        )
        quad = (X**2) @ precision.T - 2.0 * X @ (self.means_ * precision).T
        return -0.5 * (quad + const[None, :])

    def _do_mstep(self, stats):
        prev_means = np.array(self.means_, copy=True)
        prev_covars = np.array(self._covars_, copy=True)
        prev_transmat = np.array(self.transmat_, copy=True)
        super()._do_mstep(stats)
        dead = stats["post"] < 1e-10
        if dead.any():
            self.means_[dead] = prev_means[dead]
            self._covars_[dead] = prev_covars[dead]
        stuck = self.transmat_.sum(axis=1) < 0.5
        if stuck.any():
            self.transmat_[stuck] = prev_transmat[stuck]
        self._covars_ = np.maximum(self._covars_, self.covar_floor)


class SpatioTemporalHMM:
    """Left-right Gaussian HMM with per-state spatio-temporal Gaussians (eq. 1) and GMR over
    time (eq. 2), in the hmmlearn / scikit-learn estimator style.

    Parameters:
        n_states: number of HMM states K, or ``"by_duration"`` (default, see
            :data:`DEFAULT_N_STATES` for why) for :func:`suggest_n_states` of the training data (the
            learning settings' ``n_states = "auto"`` is another thing: a held-out choice,
            :mod:`learning.state_count`).
        n_iter: maximum Baum-Welch iterations.
        min_covar: variance floor in data units squared. The default 1e-6 m^2 = (1 mm)^2 is
            below any motion-capture noise, so it only bites on distances the robot's
            geometry holds constant (link-link distances across one rigid link), which
            would otherwise have zero variance and infinite weight (eq. 3). The floor holds
            for the HMM's emission variances, for Sigma_s,g and for the within-state
            conditional variance Sigma_s,g - Sigma_ts,g^2 / Sigma_t,g of eq. 1.
        time_base: ``"normalized"`` maps each demonstration's frames linearly onto
            [0, mean duration]: repetitions differ in tempo, the HMM does the alignment, and
            the normalized clock keeps the temporal variances Sigma_t,g about alignment
            rather than speed. ``"absolute"`` uses seconds from each demonstration's start.
            ``"aligned"`` (default): each frame at its phase from dynamic time warping onto the
            demonstrations' mean (:mod:`learning.alignment`), mapped onto [0, mean duration],
            so that GMR regresses on the task's phase and the repetitions' timing differences
            do not become spatial variance (the paper's ref. [4] aligns by DTW).
        random_state: passed to hmmlearn (the initialisation itself is deterministic).
        tol: EM stops when the log-likelihood *per frame* improves by less than this.

    Attributes (after :meth:`fit`), K states, D features:
        startprob_ (K,): one-hot [1, 0, ...] (left-right).
        transmat_ (K, K): upper bidiagonal, rows sum to 1.
        means_ (K, D): spatial means mu_s,g (data units).
        covars_ (K, D): spatial variances Sigma_s,g (data units squared, floored).
        time_means_ (K,): temporal means mu_t,g (s, on the time base).
        time_vars_ (K,): temporal variances Sigma_t,g (s^2).
        cross_covars_ (K, D): time-space covariances Sigma_ts,g (data units x s).
        weights_ (K,): state occupancy (mean posterior over all frames), the GMR priors w_g.
        duration_s_: length of the time base: the mean demonstration duration (s).
        n_features_in_: D.
        n_sequences_: number of demonstrations.
        n_states_: K actually used (resolves ``"by_duration"``).
        hmm_: the fitted hmmlearn model, in standardised feature units.
        feature_mean_, feature_scale_ (D,): the standardisation (z = (x - mean) / scale).
        log_likelihood_: final total log-likelihood of the standardised data.
        n_iter_: Baum-Welch iterations run; converged_: whether EM met ``tol``.
    """

    def __init__(
        self,
        n_states: int | str = DEFAULT_N_STATES,
        n_iter: int = 30,
        min_covar: float = 1e-6,
        time_base: str = DEFAULT_TIME_BASE,
        random_state: int = 0,
        tol: float = 1e-3,
    ):
        self.n_states = n_states
        self.n_iter = n_iter
        self.min_covar = min_covar
        self.time_base = time_base
        self.random_state = random_state
        self.tol = tol

    # ------------------------------------------------------------------ sklearn plumbing
    def get_params(self, deep: bool = True) -> dict:
        return {
            "n_states": self.n_states,
            "n_iter": self.n_iter,
            "min_covar": self.min_covar,
            "time_base": self.time_base,
            "random_state": self.random_state,
            "tol": self.tol,
        }

    def set_params(self, **params) -> "SpatioTemporalHMM":
        valid = self.get_params()
        for key, value in params.items():
            if key not in valid:
                raise ValueError(f"invalid parameter {key!r} for SpatioTemporalHMM")
            setattr(self, key, value)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"SpatioTemporalHMM({args})"

    # ------------------------------------------------------------------ fit
    def fit(self, sequences: list[np.ndarray], rates_hz: list[float] | float) -> "SpatioTemporalHMM":
        """Learn the left-right HMM and the eq.-1 Gaussians from demonstrations.

        Args:
            sequences: one (T_i, D) array per demonstration (D = number of distance-mesh
                edges, or joint angles for the baseline); the T_i may differ.
            rates_hz: the sample rate of each demonstration, or one rate for all.

        Returns:
            self.

        Raises:
            MotionMeshError: no sequences, NaN/inf values, differing D, a demonstration
                with fewer frames than states (or fewer than 2), bad rates or parameters.

        Warns:
            UserWarning: with a single demonstration. The model is still learned, but the
                variance then reflects only the within-state spread of that one motion
                (how much it changes within a state's time window, plus noise), not the
                variability across repetitions the paper's weighting (eq. 3-4) relies on.
        """
        self._check_params()
        seqs, rates = _validate_sequences(sequences, rates_hz)
        n_seq = len(seqs)
        lengths = np.array([s.shape[0] for s in seqs])
        durations = (lengths - 1) / rates

        if self.n_states == "by_duration":
            k = suggest_n_states(durations, lengths)
        else:
            k = int(self.n_states)
        short = int(np.argmin(lengths))
        if lengths[short] < max(k, 2):
            raise MotionMeshError(
                f"demonstration {short} has {lengths[short]} frames, fewer than the "
                f"{max(k, 2)} needed for n_states={k}; use fewer states or longer demonstrations"
            )
        if n_seq == 1:
            warnings.warn(
                "learning from a single demonstration: the variance reflects only the "
                "within-state spread of that one motion, not the variability across "
                "repetitions; record several demonstrations for meaningful weights",
                UserWarning,
                stacklevel=2,
            )

        duration = float(durations.mean())
        if self.time_base == "normalized":
            times = [np.linspace(0.0, duration, n) for n in lengths]
        elif self.time_base == "aligned":
            from learning.alignment import align_phases

            times = [phase * duration for phase in align_phases(seqs, float(self.min_covar))]
        else:
            times = [np.arange(n) / r for n, r in zip(lengths, rates)]

        X = np.concatenate(seqs, axis=0)
        t_all = np.concatenate(times)
        min_covar = float(self.min_covar)

        # Standardise so that EM sees features of comparable magnitude; the scale includes
        # min_covar so that (near-)constant features map to ~0 with unit floor instead of
        # blowing up, and the floor in data units stays exactly min_covar.
        mean = X.mean(axis=0)
        scale = np.sqrt(X.var(axis=0) + min_covar)
        Z = (X - mean) / scale
        floor_z = min_covar / scale**2

        # equal time segments per sequence: frame j of a T-frame sequence in state floor(j K / T);
        # aligned, equal stretches of the common phase, unless one would hold no frame at all
        seg = np.concatenate([(np.arange(n) * k) // n for n in lengths])
        if self.time_base == "aligned":
            by_phase = np.minimum((t_all / duration * k).astype(int), k - 1)
            if np.bincount(by_phase, minlength=k).min() > 0:
                seg = by_phase
        hmm = self._make_hmm(k, Z, lengths, floor_z, seg)
        # log(0) of the forbidden left-right transitions is intended (-inf stays -inf);
        # np.errstate is thread-local, unlike warnings filters.
        with np.errstate(divide="ignore"):
            hmm.fit(Z, lengths)
            # The posteriors gamma of every frame (per sequence, via lengths) and the
            # final log-likelihood in one forward-backward pass.
            log_likelihood, gamma = hmm.score_samples(Z, lengths)

        self._set_spatiotemporal(gamma, X, t_all, seg, k, duration, lengths)
        self.startprob_ = np.array(hmm.startprob_, dtype=float)
        self.transmat_ = np.array(hmm.transmat_, dtype=float)
        self.hmm_ = hmm
        self.feature_mean_ = mean
        self.feature_scale_ = scale
        self.log_likelihood_ = float(log_likelihood)
        self.n_iter_ = int(hmm.monitor_.iter)
        # hmmlearn's monitor also calls "converged" a run that merely hit n_iter.
        history = list(hmm.monitor_.history)
        self.converged_ = bool(len(history) >= 2 and history[-1] - history[-2] < hmm.monitor_.tol)
        self.n_features_in_ = int(X.shape[1])
        self.n_sequences_ = n_seq
        self.n_states_ = k
        self.duration_s_ = duration
        return self

    def _check_params(self) -> None:
        if self.n_states != "by_duration":
            if isinstance(self.n_states, bool) or not isinstance(self.n_states, (int, np.integer)) or self.n_states < 1:
                raise MotionMeshError(f"n_states must be a positive int or 'by_duration', got {self.n_states!r}")
        if not isinstance(self.n_iter, (int, np.integer)) or self.n_iter < 1:
            raise MotionMeshError(f"n_iter must be a positive int, got {self.n_iter!r}")
        if not (np.isfinite(self.min_covar) and self.min_covar > 0):
            raise MotionMeshError(f"min_covar must be a positive number, got {self.min_covar!r}")
        if self.time_base not in TIME_BASES:
            raise MotionMeshError(f"time_base must be one of {TIME_BASES}, got {self.time_base!r}")
        if not (np.isfinite(self.tol) and self.tol >= 0):
            raise MotionMeshError(f"tol must be a non-negative number, got {self.tol!r}")

    def _make_hmm(self, k: int, Z: np.ndarray, lengths: np.ndarray, floor_z: np.ndarray, seg: np.ndarray) -> GaussianHMM:
        hmm = _LeftRightGaussianHMM(
            n_components=k,
            covariance_type="diag",
            n_iter=int(self.n_iter),
            # hmmlearn compares the total log-likelihood; ours is per frame.
            tol=float(self.tol) * float(lengths.sum()),
            random_state=self.random_state,
            # Everything is set here (left-right, time segments); hmmlearn must not re-init.
            init_params="",
            params="stmc",
            # Plain maximum likelihood; the floor below is the only regulariser.
            covars_prior=0.0,
            covars_weight=1.0,
            means_weight=0.0,
            min_covar=1e-12,
        )
        hmm.covar_floor = floor_z

        # The initial segments (fit): the initial states follow time in every demonstration.
        means = np.empty((k, Z.shape[1]))
        covars = np.empty((k, Z.shape[1]))
        for s in range(k):
            zs = Z[seg == s]
            means[s] = zs.mean(axis=0)
            covars[s] = zs.var(axis=0)
        hmm.means_ = means
        hmm.covars_ = np.maximum(covars, floor_z)

        startprob = np.zeros(k)
        startprob[0] = 1.0
        frames_per_state = lengths.mean() / k
        # Expected dwell of frames_per_state frames; kept strictly inside (0, 1) because a
        # zero here would stay zero for ever in Baum-Welch.
        stay = float(np.clip(1.0 - 1.0 / frames_per_state, 0.1, 0.999))
        transmat = np.zeros((k, k))
        idx = np.arange(k - 1)
        transmat[idx, idx] = stay
        transmat[idx, idx + 1] = 1.0 - stay
        transmat[k - 1, k - 1] = 1.0
        hmm.startprob_ = startprob
        hmm.transmat_ = transmat
        return hmm

    def _set_spatiotemporal(self, gamma, X, t_all, seg, k, duration, lengths) -> None:
        """Eq. 1 per state and dimension from the state posteriors and frame time stamps."""
        min_covar = float(self.min_covar)
        n_frames, d = X.shape
        occupancy = gamma.sum(axis=0)

        means = np.empty((k, d))
        covars = np.empty((k, d))
        cross = np.empty((k, d))
        t_means = np.empty(k)
        t_vars = np.empty(k)
        for s in range(k):
            g = gamma[:, s]
            if occupancy[s] < 1e-8:
                # No sequence reaches this state: describe it by its initial time segment
                # so that its parameters stay finite; its weight is ~0, so GMR ignores it.
                g = (seg == s).astype(float)
            g = g / g.sum()
            mu_t = float(g @ t_all)
            mu_s = g @ X
            dt = t_all - mu_t
            dx = X - mu_s
            t_means[s] = mu_t
            t_vars[s] = float(g @ dt**2)
            means[s] = mu_s
            covars[s] = g @ dx**2
            cross[s] = (g * dt) @ dx

        # Temporal floor of one frame period squared: a state that covers a single frame
        # per demonstration must still have a usable temporal Gaussian.
        frame_period = duration / max(float(lengths.mean()) - 1.0, 1.0)
        t_vars = np.maximum(t_vars, frame_period**2)
        # Raising Sigma_s (rather than shrinking Sigma_ts) keeps the regression slope
        # Sigma_ts / Sigma_t exact and guarantees Sigma_s Sigma_t - Sigma_ts^2 >= min_covar
        # Sigma_t > 0, i.e. a conditional variance of at least min_covar.
        covars = np.maximum(covars, cross**2 / t_vars[:, None] + min_covar)

        self.means_ = means
        self.covars_ = covars
        self.cross_covars_ = cross
        self.time_means_ = t_means
        self.time_vars_ = t_vars
        self.weights_ = occupancy / n_frames

    # ------------------------------------------------------------------ predict
    def predict(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """GMR over time (ref. [11]): prototype d^_t and its variance (eq. 2) per dimension.

        With responsibilities h_g(t) = w_g N(t; mu_t,g, Sigma_t,g) / sum_j (...), the
        per-state conditionals are

            m_g(t)   = mu_s,g + Sigma_ts,g / Sigma_t,g (t - mu_t,g)
            s2_g     = Sigma_s,g - Sigma_ts,g^2 / Sigma_t,g

        and the returned mean and variance are those of the conditional mixture:

            d^_t = sum_g h_g m_g(t)
            S_t  = sum_g h_g (s2_g + m_g(t)^2) - d^_t^2
                 = sum_g h_g s2_g + sum_g h_g (m_g(t) - d^_t)^2

        This exact mixture variance is what an independent GMR implementation (``gmr``'s
        ``GMM.condition(...).to_mvn()``) gives. It is always >= the within-state part
        sum_g h_g s2_g (the form some GMR papers use, sum_g h_g^2 s2_g, is smaller still):
        between states it adds the disagreement of their regression lines, which is real
        uncertainty about d^_t. It is >= min_covar by construction (see ``min_covar``).

        Args:
            times_s: (T,) times on the model's time base, e.g. ``reproduction_times(rate)``.

        Returns:
            (mean, variance), both (T, D) in data units (squared for the variance).
        """
        self._check_fitted()
        t = np.asarray(times_s, dtype=float)
        if t.ndim == 0:
            t = t[None]
        if t.ndim != 1:
            raise MotionMeshError(f"times_s must be a 1-D array, got shape {t.shape}")
        if not np.isfinite(t).all():
            raise MotionMeshError("times_s contains NaN or inf")

        h = self.responsibilities(t)                      # (T, K)
        slope = self.cross_covars_ / self.time_vars_[:, None]          # (K, D)
        offset = self.means_ - slope * self.time_means_[:, None]        # (K, D)
        within = self.covars_ - self.cross_covars_ * slope              # (K, D)

        # m_g(t) = offset_g + slope_g t, so the mixture mean is two matrix products.
        mean = h @ offset + t[:, None] * (h @ slope)
        var = h @ within
        # The between-state term in its centred form (no cancellation of large means);
        # chunked over time to bound the (chunk, K, D) temporary.
        chunk = max(1, int(4_000_000 // max(1, slope.size)))
        for start in range(0, t.size, chunk):
            sl = slice(start, start + chunk)
            m = offset[None] + t[sl, None, None] * slope[None]          # (c, K, D)
            m -= mean[sl, None, :]
            var[sl] += np.einsum("ck,ckd->cd", h[sl], m * m)
        return mean, var

    def responsibilities(self, times_s: np.ndarray) -> np.ndarray:
        """(T, K) GMR responsibilities h_g(t) = w_g N(t; mu_t,g, Sigma_t,g) / sum_j (...)."""
        self._check_fitted()
        t = np.atleast_1d(np.asarray(times_s, dtype=float))
        with np.errstate(divide="ignore"):
            log_w = np.log(self.weights_)
        log_p = (
            log_w[None, :]
            - 0.5 * np.log(2.0 * np.pi * self.time_vars_)[None, :]
            - 0.5 * (t[:, None] - self.time_means_[None, :]) ** 2 / self.time_vars_[None, :]
        )
        return np.exp(log_p - logsumexp(log_p, axis=1, keepdims=True))

    def reproduction_times(self, rate_hz: float) -> np.ndarray:
        """Time stamps 0, 1/rate, ... up to ``duration_s_`` on the model's time base."""
        self._check_fitted()
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise MotionMeshError(f"rate must be positive, got {rate_hz!r}")
        n = int(np.floor(self.duration_s_ * rate_hz + 1e-9)) + 1
        return np.arange(n) / float(rate_hz)

    def _check_fitted(self) -> None:
        if not hasattr(self, "means_"):
            raise NotFittedError("this SpatioTemporalHMM is not fitted yet; call fit() first")


def _validate_sequences(sequences, rates_hz) -> tuple[list[np.ndarray], np.ndarray]:
    if isinstance(sequences, np.ndarray) and sequences.ndim == 2:
        raise MotionMeshError("sequences must be a list of (T_i, D) arrays, got one 2-D array; wrap it in a list")
    seqs = list(sequences) if sequences is not None else []
    if not seqs:
        raise MotionMeshError("no demonstrations to learn from")
    out = []
    for i, s in enumerate(seqs):
        a = np.asarray(s, dtype=float)
        if a.ndim != 2:
            raise MotionMeshError(f"demonstration {i} must be a (frames, features) array, got shape {a.shape}")
        if a.shape[1] == 0:
            raise MotionMeshError(f"demonstration {i} has no features")
        bad = ~np.isfinite(a)
        if bad.any():
            frame, feat = np.argwhere(bad)[0]
            raise MotionMeshError(
                f"demonstration {i} contains NaN or inf ({int(bad.sum())} values, first at "
                f"frame {frame}, feature {feat})"
            )
        if out and a.shape[1] != out[0].shape[1]:
            raise MotionMeshError(
                f"demonstration {i} has {a.shape[1]} features, demonstration 0 has {out[0].shape[1]}"
            )
        out.append(a)
    rates = np.atleast_1d(np.asarray(rates_hz, dtype=float))
    if rates.size == 1:
        rates = np.full(len(out), float(rates[0]))
    if rates.ndim != 1 or rates.size != len(out):
        raise MotionMeshError(f"{rates.size} sample rates given for {len(out)} demonstrations")
    if not (np.isfinite(rates).all() and (rates > 0).all()):
        raise MotionMeshError(f"sample rates must be positive and finite, got {rates.tolist()}")
    return out, rates
