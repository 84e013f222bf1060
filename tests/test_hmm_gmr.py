"""SpatioTemporalHMM: left-right HMM + eq.-1 Gaussians + GMR over time (paper eq. 1-2)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from sklearn.exceptions import NotFittedError

from learning.hmm_gmr import DEFAULT_N_STATES, SECONDS_PER_STATE, SpatioTemporalHMM, suggest_n_states
from motionmesh.errors import MotionMeshError

RATE = 100.0
D = 6
AMP = 0.1
# Dimension-specific noise (m), deliberately not sorted, so that "ordered by noise" is not
# "ordered by index".
NOISE = np.array([0.016, 0.002, 0.064, 0.004, 0.032, 0.008])
PHASE = np.linspace(0.0, 2.0, D)
OFFSET = np.linspace(0.5, 1.5, D)
DURATIONS = (2.0, 2.3, 2.6, 2.2, 2.45)
WARPS = (-0.1, 0.05, 0.0, 0.1, -0.05)


def true_curve(phase: np.ndarray) -> np.ndarray:
    return OFFSET + AMP * np.sin(2 * np.pi * phase[:, None] + PHASE)


def make_demos(seed: int = 0, durations=DURATIONS, warps=WARPS):
    """Noisy, time-warped (different tempo and non-linear warp) copies of known curves."""
    rng = np.random.default_rng(seed)
    seqs = []
    for dur, a in zip(durations, warps):
        n = int(round(dur * RATE)) + 1
        u = np.linspace(0.0, 1.0, n)
        phase = u + a * u * (1.0 - u)  # monotone warp, fixed end points
        seqs.append(true_curve(phase) + rng.normal(size=(n, D)) * NOISE)
    return seqs


@pytest.fixture(scope="module")
def demos():
    return make_demos()


@pytest.fixture(scope="module")
def model(demos):
    return SpatioTemporalHMM(n_states=10).fit(demos, RATE)


def _gmr_reference(m: SpatioTemporalHMM, d: int, t: float):
    """Mean and variance of p(x_d | t) from the independent `gmr` package."""
    from gmr import GMM

    k = m.n_states_
    means = np.column_stack([m.time_means_, m.means_[:, d]])
    covs = np.empty((k, 2, 2))
    covs[:, 0, 0] = m.time_vars_
    covs[:, 0, 1] = covs[:, 1, 0] = m.cross_covars_[:, d]
    covs[:, 1, 1] = m.covars_[:, d]
    gmm = GMM(n_components=k, priors=m.weights_, means=means, covariances=covs)
    mvn = gmm.condition([0], np.array([t])).to_mvn()
    return float(mvn.mean[0]), float(mvn.covariance[0, 0]), gmm


# ---------------------------------------------------------------------- learning quality
def test_prototype_tracks_true_curve(model):
    t = model.reproduction_times(RATE)
    mean, var = model.predict(t)
    truth = true_curve(t / model.duration_s_)
    rmse = np.sqrt(((mean - truth) ** 2).mean(axis=0))
    assert (rmse < 0.012).all(), rmse  # amplitude 0.1 m, noise up to 0.064 m
    assert np.abs(mean - truth).max() < 0.05


def test_variance_orders_dimensions_by_noise(model):
    t = model.reproduction_times(RATE)
    _, var = model.predict(t)
    mean_var = var.mean(axis=0)
    assert list(np.argsort(mean_var)) == list(np.argsort(NOISE))
    ratio = np.sqrt(mean_var) / NOISE
    assert (ratio > 0.7).all() and (ratio < 4.0).all(), ratio


def test_left_right_structure(model):
    k = model.n_states_
    assert k == 10
    np.testing.assert_array_equal(model.startprob_, np.eye(k)[0])
    a = model.transmat_
    assert np.allclose(a.sum(axis=1), 1.0)
    allowed = np.eye(k, dtype=bool) | np.eye(k, k=1, dtype=bool)
    assert (a[~allowed] == 0).all()
    assert (np.diag(a) > 0).all()
    # States follow time.
    assert (np.diff(model.time_means_) > 0).all()


def test_learned_attributes(model, demos):
    k = model.n_states_
    assert model.n_features_in_ == D
    assert model.n_sequences_ == len(demos)
    for name in ("means_", "covars_", "cross_covars_"):
        assert getattr(model, name).shape == (k, D)
    for name in ("time_means_", "time_vars_", "weights_", "startprob_"):
        assert getattr(model, name).shape == (k,)
    assert model.transmat_.shape == (k, k)
    assert model.weights_.sum() == pytest.approx(1.0)
    assert (model.weights_ > 0).all()
    durations = [(len(s) - 1) / RATE for s in demos]
    assert model.duration_s_ == pytest.approx(np.mean(durations))
    # The normalized clock puts every state inside [0, mean duration].
    assert (model.time_means_ >= 0).all() and (model.time_means_ <= model.duration_s_).all()
    # Means in data units (not standardised).
    assert np.abs(model.means_.mean(axis=0) - OFFSET).max() < 0.03


def test_eq1_covariances_are_positive_definite(model):
    det = model.covars_ * model.time_vars_[:, None] - model.cross_covars_**2
    assert (det > 0).all()
    # Within-state conditional variance is floored at min_covar.
    cond = model.covars_ - model.cross_covars_**2 / model.time_vars_[:, None]
    assert (cond >= model.min_covar * (1 - 1e-9)).all()


# ---------------------------------------------------------------------- GMR vs gmr
def test_gmr_matches_independent_gmr_package(model):
    times = np.array([-0.2, 0.0, 0.37, 0.9, 1.234, 1.8, model.duration_s_, model.duration_s_ + 0.3])
    mean, var = model.predict(times)
    for d in range(D):
        for i, t in enumerate(times):
            ref_mean, ref_var, gmm = _gmr_reference(model, d, t)
            assert mean[i, d] == pytest.approx(ref_mean, rel=1e-9, abs=1e-12)
            assert var[i, d] == pytest.approx(ref_var, rel=1e-9, abs=1e-15)
        # gmr's own batched regression, over a dense grid.
        grid = np.linspace(0.0, model.duration_s_, 57)
        ours, _ = model.predict(grid)
        np.testing.assert_allclose(ours[:, d], gmm.predict([0], grid[:, None])[:, 0], rtol=1e-9, atol=1e-12)


def test_variance_includes_between_state_spread(model):
    t = np.linspace(0.0, model.duration_s_, 200)
    _, var = model.predict(t)
    h = model.responsibilities(t)
    within = h @ (model.covars_ - model.cross_covars_**2 / model.time_vars_[:, None])
    assert (var >= within * (1 - 1e-12)).all()
    assert np.allclose(h.sum(axis=1), 1.0)


def test_predict_on_a_full_mesh_is_finite_and_positive():
    rng = np.random.default_rng(3)
    e = 496
    base = rng.uniform(0.2, 1.5, e)
    seqs = [base + 0.05 * np.sin(np.linspace(0, 3, n))[:, None] * rng.uniform(0, 1, e)
            + rng.normal(scale=0.003, size=(n, e)) for n in (150, 170, 160)]
    m = SpatioTemporalHMM(n_states=12, n_iter=5).fit(seqs, 50.0)
    times = np.linspace(0.0, m.duration_s_, 1000)
    mean, var = m.predict(times)  # speed: benchmarks/bench_hmm_gmr.py
    assert mean.shape == var.shape == (1000, e)
    assert np.all(np.isfinite(mean)) and np.all(var > 0)
    assert np.abs(mean.mean(axis=0) - base).max() < 0.06


# ---------------------------------------------------------------------- variants
def test_unequal_lengths_and_rates():
    seqs = make_demos(seed=1)
    rates = [RATE] * len(seqs)
    # Same motion sampled at half rate for one demo.
    seqs[2] = seqs[2][::2]
    rates[2] = RATE / 2
    m = SpatioTemporalHMM(n_states=8).fit(seqs, rates)
    t = m.reproduction_times(RATE)
    mean, _ = m.predict(t)
    truth = true_curve(t / m.duration_s_)
    assert np.sqrt(((mean - truth) ** 2).mean()) < 0.015


def test_absolute_time_base(demos):
    m = SpatioTemporalHMM(n_states=8, time_base="absolute").fit(demos, RATE)
    assert (m.time_means_ >= 0).all() and (m.time_means_ <= max(DURATIONS)).all()
    assert (np.diff(m.time_means_) > 0).all()
    # Tempo differences widen the temporal spread compared with the normalized clock.
    n = SpatioTemporalHMM(n_states=8, time_base="normalized").fit(demos, RATE)
    assert m.time_vars_[-1] > n.time_vars_[-1]


def test_constant_feature_is_floored_not_degenerate(demos):
    seqs = [np.column_stack([s, np.full(len(s), 0.42)]) for s in demos]
    m = SpatioTemporalHMM(n_states=6, min_covar=1e-6).fit(seqs, RATE)
    mean, var = m.predict(m.reproduction_times(RATE))
    assert np.isfinite(var).all()
    np.testing.assert_allclose(mean[:, -1], 0.42, atol=1e-12)
    np.testing.assert_allclose(var[:, -1], 1e-6, rtol=1e-6)
    assert (var >= 1e-6 * (1 - 1e-9)).all()


def test_single_demonstration_warns_and_learns(demos):
    with pytest.warns(UserWarning, match="single demonstration"):
        m = SpatioTemporalHMM(n_states=6).fit([demos[0]], RATE)
    mean, var = m.predict(m.reproduction_times(RATE))
    assert np.isfinite(mean).all() and (var > 0).all()
    assert m.n_sequences_ == 1


def test_deterministic(demos):
    a = SpatioTemporalHMM(n_states=7).fit(demos, RATE)
    b = SpatioTemporalHMM(n_states=7).fit(demos, RATE)
    np.testing.assert_array_equal(a.means_, b.means_)
    np.testing.assert_array_equal(a.transmat_, b.transmat_)


def test_n_states_by_duration(demos):
    assert DEFAULT_N_STATES == "by_duration" and SpatioTemporalHMM().n_states == "by_duration"
    assert suggest_n_states(5.0, 1000) == 12  # ~0.4 s per state: 12 for the tasks' ~5 s
    assert suggest_n_states([5.0, 6.0], [20, 1200]) == 5  # capped by the shortest demo
    assert suggest_n_states(0.1, 3) == 1
    m = SpatioTemporalHMM().fit(demos, RATE)
    assert m.n_states_ == round(np.mean([(len(s) - 1) / RATE for s in demos]) / SECONDS_PER_STATE)
    with pytest.raises(MotionMeshError, match="positive int or 'by_duration'"):
        SpatioTemporalHMM(n_states="auto").fit(demos, RATE)


def _held_levels(seed: int, noise: float) -> list[np.ndarray]:
    """Five repetitions of four held levels, each level held 0.65-1.35 x its share of 3 s."""
    rng = np.random.default_rng(seed)
    seqs = []
    for _ in range(5):
        share = 1.0 + rng.uniform(-0.35, 0.35, LEVELS.size)
        frames = np.round(share / share.sum() * 300).astype(int)
        x = np.repeat(LEVELS, frames)
        seqs.append((x + rng.normal(0.0, noise, x.size))[:, None])
    return seqs


LEVELS = np.array([0.0, 1.0, 0.3, 0.8])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_baum_welch_finds_each_held_level_whatever_its_duration(seed):
    """Eq. 1's statistics come from the states Baum-Welch found, not from equal time slices.

    Each repetition holds the levels for different times, so equal slices of the stretched
    clock straddle level changes. Measured: with Baum-Welch each state's std is 0.94-1.04 x
    the noise; with its iterations removed (the initial slices' posteriors) up to 4.8 x, with
    the slices themselves 9-36 x.
    """
    noise = 0.01
    m = SpatioTemporalHMM(n_states=LEVELS.size, time_base="normalized").fit(_held_levels(seed, noise), RATE)
    np.testing.assert_allclose(m.means_[:, 0], LEVELS, atol=3 * noise)
    assert np.sqrt(m.covars_[:, 0]).max() < 1.3 * noise


def test_sklearn_style_params():
    from sklearn.base import clone

    est = SpatioTemporalHMM(n_states=5, tol=1e-2)
    assert est.get_params()["n_states"] == 5
    c = clone(est)
    assert c.get_params() == est.get_params() and c is not est
    assert not hasattr(c, "means_")
    with pytest.raises(ValueError):
        est.set_params(bogus=1)
    assert "n_states=5" in repr(est)


# ---------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize(
    "make, match",
    [
        (lambda s: [], "no demonstrations"),
        (lambda s: [s[0][:5], s[1]], "fewer than"),
        (lambda s: [s[0], s[1][:, :4]], "features"),
        (lambda s: [s[0], np.where(np.arange(len(s[1]))[:, None] == 7, np.nan, s[1])], "NaN"),
        (lambda s: [s[0], np.where(np.arange(len(s[1]))[:, None] == 3, np.inf, s[1])], "NaN or inf"),
        (lambda s: [s[0][:, 0], s[1]], "frames, features"),
        (lambda s: s[0], "list"),
    ],
)
def test_bad_sequences(demos, make, match):
    with pytest.raises(MotionMeshError, match=match):
        SpatioTemporalHMM(n_states=10).fit(make(demos), RATE)


def test_bad_rates_and_params(demos):
    with pytest.raises(MotionMeshError, match="sample rates given"):
        SpatioTemporalHMM().fit(demos, [RATE, RATE])
    with pytest.raises(MotionMeshError, match="positive"):
        SpatioTemporalHMM().fit(demos, 0.0)
    with pytest.raises(MotionMeshError, match="time_base"):
        SpatioTemporalHMM(time_base="warped").fit(demos, RATE)
    with pytest.raises(MotionMeshError, match="n_states"):
        SpatioTemporalHMM(n_states=0).fit(demos, RATE)
    with pytest.raises(MotionMeshError, match="min_covar"):
        SpatioTemporalHMM(min_covar=-1.0).fit(demos, RATE)


def test_predict_errors(model):
    with pytest.raises(NotFittedError):
        SpatioTemporalHMM().predict(np.zeros(3))
    with pytest.raises(MotionMeshError, match="NaN"):
        model.predict(np.array([0.0, np.nan]))
    with pytest.raises(MotionMeshError, match="1-D"):
        model.predict(np.zeros((2, 2)))


def test_no_warnings_on_normal_fit(demos):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        SpatioTemporalHMM(n_states=10).fit(demos, RATE)
