"""``motionmesh bench``'s parts do what they say (never how fast: speed is measured, not
asserted): the resized models, the frame sequence, the tick loop, pink's peer, the CLI."""

import json

import numpy as np
import pytest

from motionmesh.app.bench import box_scene, pink_peer, scaling, tick
from motionmesh.app.cli import main
from motionmesh.distance_mesh import edge_lengths


@pytest.fixture(scope="module")
def box_model():
    return box_scene.learned_model("box")


def test_ping_pong_plays_the_model_back_and_forth_without_jumps():
    frames = box_scene.ping_pong(4, 10)
    np.testing.assert_array_equal(frames, [0, 1, 2, 3, 2, 1, 0, 1, 2, 3])


@pytest.mark.parametrize("n_points", [21, 64])
def test_a_resized_model_keeps_the_box_rows_of_each_edges_sources(box_model, n_points):
    sized = scaling.resized_model(box_model, n_points)
    assert sized.n_points == n_points and sized.n_edges == n_points * (n_points - 1) // 2
    names = list(box_model.point_names)
    for k, (a, b) in enumerate(sized.edges[:: max(sized.n_edges // 50, 1)].tolist()):
        k *= max(sized.n_edges // 50, 1)
        sa, sb = (names.index(sized.point_names[i].rsplit("_", 1)[0]) if sized.point_names[i] not in names
                  else names.index(sized.point_names[i]) for i in (a, b))
        if sa != sb:
            row = [tuple(e) for e in box_model.edges.tolist()].index((min(sa, sb), max(sa, sb)))
            np.testing.assert_array_equal(sized.prototype[:, k], box_model.prototype[:, row])
            np.testing.assert_array_equal(sized.hmm.means[:, k], box_model.hmm.means[:, row])
    if n_points == 21:
        assert sized.object_trajectory is None and set(sized.point_kinds) == {"robot"}
    else:  # corner copies moved by a few centimetres, never onto another point
        objects = sized.object_trajectory[0]
        assert objects.shape == (n_points - 24, 3)
        assert edge_lengths(objects, np.array([(i, j) for i in range(len(objects)) for j in range(i)])).min() > 0.01


def test_the_tick_loop_runs_the_controller_and_counts_its_outcomes(box_model):
    controller, q = tick.make_controller(box_model)
    timing, outcomes = tick.time_ticks(tick.TickRunner(controller, q, warmup=5), 30)
    assert timing["n"] == 30 and 0 < timing["p50"] <= timing["p99"] <= timing["max"]
    assert outcomes == {"full": 35}  # the method's own cost: both stages every tick, warm-up included


def test_the_services_tick_runs_the_core_on_the_box_and_restarts_the_motion(box_model):
    from controller.config import ControllerConfig

    runner = tick.CoreRunner(box_model, warmup=5)
    assert runner.core.controller.object_guard is not None  # the box's points and guard, as the service runs
    timing, outcomes = tick.time_ticks(runner, 30)
    assert timing["n"] == 30 and outcomes == {"full": 35}  # the start's tick, which only resets, is not one
    runner.run(box_model.n_frames + 50, timed=False)  # through the end and the restart
    assert runner.core.phase == "running" and runner.outcomes() == {"full": box_model.n_frames + 85}
    sparse = tick.CoreRunner(box_model, ControllerConfig(edges_fraction=0.1), warmup=5)
    assert sparse.core.controller.edges_in_cost == 50
    _, outcomes = tick.time_ticks(tick.CoreRunner(box_model, budget=True, warmup=5), 30)
    assert sum(outcomes.values()) == 35
    assert set(outcomes) <= {"full", "primary: budget"}  # wall-clock budget: a slow tick skips stage 2


def test_pinks_peer_tracks_the_same_robot_points(box_model):
    assert pink_peer.pink_available()
    timing = pink_peer.time_pink(box_model, "daqp", 20, warmup=5)
    assert timing["n"] == 20 and timing["p50"] > 0


def test_bench_refuses_a_folder_or_a_missing_folder_as_its_output(tmp_path, capsys):
    assert main(["bench", "--quick", "--out", str(tmp_path)]) != 0
    assert "is a folder" in capsys.readouterr().err
    assert main(["bench", "--quick", "--out", str(tmp_path / "no" / "b.json")]) != 0
    err = capsys.readouterr().err
    assert "does not exist" in err and len(err.strip().splitlines()) == 1


def test_the_realtime_loop_freezes_the_gc_and_uses_one_blas_thread_then_restores_both():
    import gc

    from threadpoolctl import threadpool_info

    from motionmesh.realtime import percentiles_ms, realtime_loop

    assert gc.isenabled()
    with realtime_loop():
        assert not gc.isenabled()
        assert all(pool["num_threads"] == 1 for pool in threadpool_info() if pool["user_api"] == "blas")
    assert gc.isenabled()
    figures = percentiles_ms([0.001, 0.002, 0.003])
    assert figures["p50"] == pytest.approx(2.0) and figures["max"] == pytest.approx(3.0) and figures["n"] == 3


def test_interleaved_runners_each_get_their_ticks_in_rounds(box_model):
    first = tick.TickRunner(*tick.make_controller(box_model), warmup=3)
    second = pink_peer.PinkRunner(box_model, "daqp", warmup=3)
    timings = tick.interleaved({"ours": first, "pink": second}, 20, rounds=4)
    assert timings["ours"]["n"] == 20 and timings["pink"]["n"] == 20
    assert first.outcomes() == {"full": 23}  # warm-up included, all both stages


def test_bench_without_pink_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(pink_peer, "pink_available", lambda: False)
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--out", str(out)]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install 'motionmesh[bench]'" in err
    assert not out.exists()  # nothing half-written


def test_the_wire_benchmarks_round_trip_every_state_through_real_zenoh(box_model):
    from motionmesh.app.bench import wire_bench

    patient = 30.0  # a state unanswered within its timeout is left out: a loaded machine's stall is no loss
    floor = wire_bench.floor(50, timeout_s=patient)
    echo = wire_bench.through_controller(50, timeout_s=patient)
    full = wire_bench.through_controller(20, box_model, timeout_s=patient)
    assert floor["n"] == echo["n"] == 50 and full["n"] == 20  # every state answered
    assert 0 < floor["p50"] <= floor["max"] and 0 < echo["p50"]


def test_the_round_trip_through_the_controllers_own_process_is_split_into_its_legs(box_model, tmp_path):
    """The controller run as ``up`` runs it, a state every 5 ms: each answered state's round trip
    is the sum of its legs, from the peer's stamps and the controller's own (one clock)."""
    from motionmesh.app.bench import wire_bench

    result = wire_bench.controller_process(200, box_model, workdir=tmp_path, period_s=0.01)
    legs = result["legs"]
    assert set(legs) == set(wire_bench.LEGS) and result["joined"] > 100  # a loaded machine misses a few
    assert result["states"] == 200 and result["roundtrip"]["n"] == 200 - result["unanswered"]
    assert all(leg["n"] == result["joined"] and leg["p50"] > 0 for leg in legs.values())
    assert result["tick"] == legs["tick"] and legs["tick"]["p50"] > legs["encode"]["p50"]  # the tick solves
    assert sum(leg["p50"] for leg in legs.values()) == pytest.approx(result["roundtrip"]["p50"], rel=0.5)


def test_the_recording_figure_writes_a_real_file_of_the_replayed_run(box_model):
    from motionmesh.app.bench import recording_bench

    result = recording_bench.recording_size(box_model, duration_s=3.0)
    assert result["states"] == 600 and result["mesh_frames"] == 60  # 20 Hz of mesh layers
    assert 0.5 < result["mb"] < 10 and result["mb_per_10_min"] == pytest.approx(result["mb"] * 200, rel=0.02)
    assert result["ms_per_state"] > 0
