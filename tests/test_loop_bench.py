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
    assert result["fell"] is False
    assert 0.5 < result["recording_mb"] < 20  # the run's run.rrd, measured before its folder went
    # the soak's figures: each service's memory growth from the motion's start, and the counters
    assert set(result["memory_growth_mb"]) == {"learning", "recorder", "bridge", "controller"}
    assert all(abs(mb) < 500 for mb in result["memory_growth_mb"].values())  # MB, not bytes or pages
    assert result["counters"]["bridge"]["states_sent"] == 1200 and result["counters"]["ended"] == "done"
    assert result["counters"]["controller_faults"] == {}  # nothing refused in a clean run
