"""The number of HMM states from the data (``learning/state_count.py``, ``--states auto``): held-out
likelihood leaving one demonstration out recovers a known number of segments."""

import numpy as np
import pytest

from learning.state_count import candidate_counts, choose_n_states
from motionmesh.errors import MotionMeshError

RATE = 100.0


def segmented(n_segments, count=5, seed=0, noise=0.05, spread=0.1):
    """Repetitions of ``n_segments`` constant postures of 3 latent degrees of freedom seen through
    20 correlated features, each segment 0.4-0.7 s long at random, each repetition's postures a
    little off the others'."""
    rng = np.random.default_rng(seed)
    levels = rng.normal(size=(n_segments, 3))
    mix = rng.normal(size=(3, 20))
    demos = []
    for _ in range(count):
        lengths = rng.integers(40, 70, size=n_segments)
        mine = levels + rng.normal(size=levels.shape) * spread
        latent = np.concatenate([np.repeat(mine[s][None], n, axis=0) for s, n in enumerate(lengths)])
        demos.append(latent @ mix + rng.normal(size=(len(latent), 20)) * noise)
    return demos


@pytest.mark.parametrize("n_segments", [4, 6])
def test_a_known_number_of_segments_is_recovered(n_segments):
    chosen, curve = choose_n_states(segmented(n_segments), RATE, list(range(2, 11)))
    assert chosen == n_segments, curve
    scores = dict(zip(curve["candidates"], curve["scores"]))
    assert scores[n_segments] > scores[n_segments - 1] + 0.1  # one state short merges two postures
    assert curve["chosen"] == chosen and curve["criterion"].startswith("held-out log-likelihood")


def test_candidates_surround_the_rule_and_fit_the_demonstrations():
    assert candidate_counts(14, 1150) == [7, 10, 14, 18, 21, 28]
    assert candidate_counts(14, 40) == [7, 10]  # at most a quarter of the shortest's frames
    assert min(candidate_counts(2, 100)) == 2


def test_two_demonstrations_cannot_choose():
    with pytest.raises(MotionMeshError, match="needs 3 or more, got 2"):
        choose_n_states(segmented(4, count=2), RATE, [2, 4])


def test_the_settings_and_the_cli_take_auto(tmp_path, capsys):
    from learning.settings import load_learn_settings
    from motionmesh.app.cli import main
    from motionmesh.errors import ConfigError

    path = tmp_path / "learning.toml"
    path.write_text('[hmm]\nn_states = "auto"\n')
    assert load_learn_settings(path).n_states == "auto"
    assert load_learn_settings(n_states="auto").n_states == "auto"
    path.write_text('[hmm]\nn_states = "many"\n')
    with pytest.raises(ConfigError, match="n_states must be a whole number or 'auto', got 'many'"):
        load_learn_settings(path)
    with pytest.raises(SystemExit) as exit_:  # argparse's one line, as every bad flag
        main(["learn", "--demos", str(tmp_path), "--scenario", "box", "--out", str(tmp_path / "m.mmm"),
              "--states", "many"])
    assert exit_.value.code == 2 and "a whole number or auto, got 'many'" in capsys.readouterr().err


def test_model_info_shows_the_criterions_curve(tmp_path, capsys):
    from motionmesh.app.cli import main
    from motionmesh.model_artifact import save_model
    from tests.test_model_artifact import make_model

    model = make_model()
    model.metadata["state_selection"] = {"criterion": "held-out log-likelihood per frame, one demonstration left out",
                                         "candidates": [2, 4, 6], "scores": [-3.0, -1.5, -1.6], "chosen": 4}
    path = save_model(model, tmp_path / "m.mmm")
    assert main(["model", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "states chosen by held-out log-likelihood" in out
    assert "K =   4     -1.500  <- chosen" in out and "K =   6     -1.600\n" in out


def test_learn_with_auto_states_learns_on_the_chosen_count_and_keeps_the_curve(tmp_path, monkeypatch):
    """The pipeline's wiring (the criterion itself is tested above, and costs six fits per demonstration)."""
    import learning.state_count as state_count
    from learning.demos.generate import generate_demonstrations
    from learning.pipeline import learn
    from learning.settings import load_learn_settings

    asked = {}

    def choose(sequences, rate_hz, candidates, floor=1e-6, progress=None):
        asked.update(n=len(sequences), candidates=candidates)
        return 5, {"criterion": "stand-in", "candidates": candidates, "scores": [0.0] * len(candidates), "chosen": 5}

    monkeypatch.setattr(state_count, "choose_n_states", choose)
    files = generate_demonstrations("clap", tmp_path, count=3, seed=0)
    model = learn(files, "clap", "hrp4", load_learn_settings(n_states="auto"))
    assert asked["n"] == 3 and model.hmm.n_states == 5 and model.joint_baseline.hmm.n_states == 5
    assert model.metadata["state_selection"]["chosen"] == 5
    assert len(asked["candidates"]) >= 3 and min(asked["candidates"]) >= 2  # around the 0.4 s rule


def test_learn_with_auto_states_and_two_demonstrations_says_so_and_takes_the_duration_rule(tmp_path, monkeypatch):
    import learning.state_count as state_count
    from learning.demos.generate import generate_demonstrations
    from learning.hmm_gmr import suggest_n_states
    from learning.pipeline import learn
    from learning.settings import load_learn_settings

    def never(*args, **kwargs):
        raise AssertionError("two demonstrations cannot leave one out")

    monkeypatch.setattr(state_count, "choose_n_states", never)
    files = generate_demonstrations("clap", tmp_path, count=2, seed=0)
    with pytest.warns(UserWarning, match=r"2 demonstration\(s\): too few to leave one out .* from the duration"):
        model = learn(files, "clap", "hrp4", load_learn_settings(n_states="auto"))
    durations = [f["frames"] / f["rate_hz"] for f in model.metadata["demonstrations"]]
    assert model.hmm.n_states == suggest_n_states(model.times_s[-1], 10**6) and "state_selection" not in model.metadata
    assert 4 <= model.hmm.n_states <= round(max(durations) / 0.4) + 1
