"""Alignment before GMR (``learning/alignment.py``, ``SpatioTemporalHMM(time_base="aligned")``):
known curves under known time warps of up to +-35 %, where stretching each repetition linearly
turns the timing differences into spatial variance."""

import numpy as np
import pytest

from learning.alignment import align_phases, warp_onto
from learning.hmm_gmr import SpatioTemporalHMM

RATE = 100.0
AMP = 0.1
NOISE = np.array([0.004, 0.002, 0.004, 0.003, 0.004, 0.004])
PHASE = np.linspace(0.0, 2.0, len(NOISE))
OFFSET = np.linspace(0.5, 1.5, len(NOISE))
DURATIONS = (2.0, 2.3, 2.6, 2.2, 2.45)
#: each repetition's warp: its tempo 1 + this x 35 % at its fastest, 1 - at its slowest
WARPS = (-1.0, 0.5, 0.0, 1.0, -0.5)


def curve(phase):
    return OFFSET + AMP * np.sin(2 * np.pi * phase[:, None] + PHASE)


def warped_demos(warp=0.35, seed=0):
    """(demonstrations, their true phases): u + a warp / (2 pi) sin(2 pi u) has the slope 1 +- a warp."""
    rng = np.random.default_rng(seed)
    demos, phases = [], []
    for duration, a in zip(DURATIONS, WARPS):
        n = int(round(duration * RATE)) + 1
        u = np.linspace(0.0, 1.0, n)
        phase = u + a * warp / (2 * np.pi) * np.sin(2 * np.pi * u)
        demos.append(curve(phase) + rng.normal(size=(n, len(NOISE))) * NOISE)
        phases.append(phase)
    return demos, phases


def _std_over_noise(time_base, demos):
    model = SpatioTemporalHMM(n_states=10, time_base=time_base).fit(demos, RATE)
    _, variance = model.predict(model.reproduction_times(RATE))
    return np.sqrt(variance).mean(axis=0) / NOISE


def test_aligned_gmr_keeps_the_variance_at_the_noise_under_strong_time_warps():
    demos, _ = warped_demos(0.35)
    aligned = _std_over_noise("aligned", demos)
    assert np.all(aligned < 1.5), aligned
    # stretched linearly instead, the same demonstrations look 2-5 times as uncertain
    stretched = _std_over_noise("normalized", demos)
    assert np.all(stretched > 2.0), stretched


def test_the_common_phase_is_the_true_one_up_to_one_warp():
    """Phases that put the same moment at the same place: mapped onto each other they agree with
    the true warps to within a frame, whatever the reference's own timing."""
    demos, truth = warped_demos(0.35)
    phases = align_phases(demos)
    for phase, true in zip(phases, truth):
        assert phase[0] == pytest.approx(0.0, abs=1e-12) and phase[-1] == pytest.approx(1.0)
        assert np.all(np.diff(phase) >= 0)
    # the common phase is some monotone function of the true one, the same for every repetition
    grid = np.linspace(0.0, 1.0, 201)
    on_truth = [np.interp(grid, true, phase) for phase, true in zip(phases, truth)]
    spread = np.max(np.ptp(on_truth, axis=0))
    assert spread < 1.5 / (min(DURATIONS) * RATE), spread  # a frame and a half of the shortest


def test_a_known_warp_is_recovered():
    reference = curve(np.linspace(0.0, 1.0, 201))
    u = np.linspace(0.0, 1.0, 260)
    where = u + 0.35 / (2 * np.pi) * np.sin(2 * np.pi * u)  # the warped copy's place on the reference
    warped = curve(where)
    found = warp_onto(warped, reference) / 200
    assert np.abs(found - where).max() < 1.5 / 200


def test_the_learning_settings_and_the_model_file_take_the_aligned_time_base(tmp_path):
    from learning.settings import load_learn_settings
    from motionmesh.errors import ConfigError

    path = tmp_path / "learning.toml"
    path.write_text('[hmm]\ntime_base = "aligned"\n')
    assert load_learn_settings(path).time_base == "aligned"
    path.write_text('[hmm]\ntime_base = "dtw"\n')
    with pytest.raises(ConfigError, match="time_base must be 'normalized', 'absolute' or 'aligned'"):
        load_learn_settings(path)


def _boundary_correlation(times, variance, weights, time_means, time_vars):
    """Pearson correlation over time between the mean relative variance (each edge's variance
    over its own mean) and the entropy of the GMR responsibilities h(t), which peaks where one
    state hands over to the next: near 1, the weights (eq. 4) pulse at the state boundaries."""
    log_p = np.log(weights) - 0.5 * np.log(2 * np.pi * time_vars) - 0.5 * (times[:, None] - time_means) ** 2 / time_vars
    h = np.exp(log_p - log_p.max(axis=1, keepdims=True))
    h /= h.sum(axis=1, keepdims=True)
    entropy = -(h * np.log(np.maximum(h, 1e-300))).sum(axis=1)
    relative = (variance / variance.mean(axis=0)).mean(axis=1)
    return float(np.corrcoef(relative, entropy)[0, 1])


def test_aligned_variance_does_not_pulse_at_the_state_boundaries():
    demos, _ = warped_demos(0.35)
    found = {}
    for time_base in ("aligned", "normalized"):
        model = SpatioTemporalHMM(n_states=10, time_base=time_base).fit(demos, RATE)
        times = model.reproduction_times(RATE)
        _, variance = model.predict(times)
        found[time_base] = _boundary_correlation(times, variance, model.weights_, model.time_means_, model.time_vars_)
    assert found["aligned"] < 0.3 and found["normalized"] > 0.5, found  # measured 0.14 and 0.75


@pytest.fixture(scope="module")
def stretched_box_model(tmp_path_factory):
    """The suite's box model (3 demonstrations) learned on the old, linearly stretched time base."""
    from learning.demos.generate import generate_demonstrations
    from learning.pipeline import learn
    from learning.settings import load_learn_settings

    files = generate_demonstrations("box", tmp_path_factory.mktemp("box_demos"), count=3, seed=0)
    return learn(files, "box", "hrp4", load_learn_settings(time_base="normalized"))


def _model_boundary_correlation(model):
    """A model's stored variance against the responsibilities of its stored HMM."""
    hmm = model.hmm
    return _boundary_correlation(np.asarray(model.times_s), np.asarray(model.variance)[:, ~model.edge_fixed],
                                 hmm.weights, hmm.time_means, hmm.time_vars)


def test_the_box_models_weights_follow_the_task_not_the_state_boundaries(box_model, stretched_box_model):
    """Measured 0.20 on the default (aligned) settings against 0.41 stretched linearly; on 5
    demonstrations 0.26 against 0.87."""
    assert box_model.hmm.time_base == "aligned" and stretched_box_model.hmm.time_base == "normalized"
    assert _model_boundary_correlation(box_model) < 0.3 < _model_boundary_correlation(stretched_box_model)
