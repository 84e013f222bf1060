"""The bench's ``loop`` figure on a few seconds of a real-time ``up`` (the bench runs 10 minutes)."""

import pytest

from motionmesh.app.bench import loop_bench


@pytest.fixture(scope="module")
def clap_model():
    from motionmesh.app.bench.box_scene import learned_model

    return learned_model("clap")


def test_the_loop_figure_runs_up_in_real_time_beside_a_bare_loop(clap_model):
    result = loop_bench.loop(clap_model, duration_s=6.0)
    late, bare = result["loop_lateness_ms"], result["bare_loop_lateness_ms"]
    assert result["states_sent"] == 1200 and late["n"] == 1200  # paced: every boundary's wake-up counted
    assert 0 <= late["p50"] <= late["p99"] <= late["max"]
    assert bare["n"] > 500 and result["bare_loop_priority"]  # the floor ran beside it, in its own process
    assert result["ticks_stepped"] > 300 and isinstance(result["bridge_missed"], int)  # the motion ran
    assert result["fell"] is False and result["stood"] is True
    assert 0.9 < result["fall_measures"]["base_height_min_ratio"] <= 1.0
    assert 0.5 < result["recording_mb"] < 20  # the run's run.rrd, measured before its folder went
    # the soak's figures: each service's memory growth from the motion's start, and the counters
    assert set(result["memory_growth_mb"]) == {"learning", "recorder", "bridge", "controller"}
    assert all(abs(mb) < 500 for mb in result["memory_growth_mb"].values())  # MB, not bytes or pages
    assert result["counters"]["bridge"]["states_sent"] == 1200 and result["counters"]["ended"] == "done"
    assert result["counters"]["controller_faults"] == {}  # nothing refused in a clean run


def test_the_loop_judges_the_feet_creep_per_motion():
    """74 box motions one after the other crept 21 mm in 10 minutes: up's whole-run test (2 cm from
    the first frame) said the robot fell; per motion it is 0.3 mm. A sunk base, a tilted sole or
    the COM outside still fail it, and so does one motion's slide of 2 cm."""
    standing = {"feet_drift_max": 0.0211, "com_margin_min": 0.10, "sole_tilt_max_deg": 0.76,
                "base_tilt_max_deg": 13.3, "base_height_min_ratio": 0.98}
    assert loop_bench._stood(standing, 74) is True
    assert loop_bench._stood(standing, 1) is False
    assert loop_bench._stood({**standing, "base_height_min_ratio": 0.5}, 74) is False
    assert loop_bench._stood({**standing, "sole_tilt_max_deg": 5.0}, 74) is False
    assert loop_bench._stood({**standing, "com_margin_min": -0.01}, 74) is False
    assert loop_bench._stood({**standing, "feet_drift_max": None}, 74) is None
