"""Chaos (issue 24, part 9): services killed with SIGKILL while ``up`` runs the box in real time,
and the learning service's store killed while it writes. Each run ends with the robot standing,
no joint beyond its limits, and the model store intact.

The kill points are seeded (``MOTIONMESH_CHAOS_SEED``, default 0): a failure names its seed, and
the same seed kills at the same robot times again."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from learning.model_store import ModelStore
from motionmesh.app.reproduce import START_AT_S
from motionmesh.app.up import UpSettings, run_up
from motionmesh.errors import MotionMeshError
from motionmesh.model_artifact import load_model, save_model
from tests.test_services import _free_endpoint
from tests.test_supervisor import _services_of

SEED = int(os.environ.get("MOTIONMESH_CHAOS_SEED", "0"))
SETTLE_S = 1.0  # up's settle: the frames begin this long after START_AT_S


@pytest.fixture(scope="module")
def model_file(box_model, tmp_path_factory):
    return save_model(box_model, tmp_path_factory.mktemp("chaos") / "box.mmm")


def _killer(plan: dict, killed: dict):
    """An ``on_watch`` that SIGKILLs each service of ``plan`` ({robot time s: [names]}) once the
    robot's clock has passed that time; ``killed`` gets {name: robot time}."""
    def watch(supervisor, recorder):
        if not recorder.states:
            return
        now = recorder.states[-1].time_s
        for at_s, names in plan.items():
            if now >= at_s and names[0] not in killed:
                for name in names:
                    supervisor.services[name].process.send_signal(signal.SIGKILL)
                    killed[name] = now
    return watch


def _robot_stood(summary: dict) -> None:
    assert summary["fell"] is False and summary["com_margin_min"] > 0 and summary["feet_drift_max"] < 0.02
    assert summary["limit_violations"] == 0 and summary["self_collisions"] == 0
    assert summary["bridge"]["tripped"] is None and summary["bridge"]["commands_rejected"] == 0


def _store_intact(store, model) -> None:
    entries = ModelStore(store).index(model.robot, model.scenario)
    assert entries and all(load_model(store / model.robot / model.scenario / e["file"]) for e in entries)


def test_the_controller_and_the_learning_service_killed_together_still_carry_the_box(model_file, box_model, tmp_path):
    """Killed together before the grasp, and again mid-carry once the box is up (one run, which
    the second kill needs anyway: it comes only if the first restart carried the box). On main,
    killed before the grasp, the restarted controller joined at the clock's phase (the carry of a
    box it never grasped): the box was never lifted and ended 41 cm from its place. It rejoins
    where the robot stopped now (``controller.rejoin``), and the run goes on until the motion is
    done, past its plan."""
    killed: list[dict] = []  # per kill: robot time, the controller killed, the motion's time it ran
    start_z = []

    def kill_twice(supervisor, recorder):
        if not recorder.states:
            return
        state = recorder.states[-1]
        start_z[:] = start_z or [recorder.states[0].object_poses[0][2]]
        controller = supervisor.services["controller"].process
        lifted = state.object_poses[0][2] > start_z[0] + 0.05
        due = (not killed and state.time_s >= 2.0) or \
            (len(killed) == 1 and lifted and controller.pid != killed[0]["pid"] and controller.poll() is None)
        if due:
            for name in ("controller", "learning"):
                supervisor.services[name].process.send_signal(signal.SIGKILL)
            frame = ((recorder.telemetry or {}).get("tick") or {}).get("frame")
            killed.append({"at_s": state.time_s, "pid": controller.pid,
                           "motion_s": None if frame is None else frame / box_model.rate_hz})

    out = tmp_path / "run"
    settings = UpSettings(model=str(model_file), lockstep=False, out=str(out), endpoint=_free_endpoint(), quiet=True)
    summary = json.loads(run_up(settings, on_watch=kill_twice).read_text())
    assert len(killed) == 2, killed  # the second kill waits for the box to rise: the first restart carried it
    assert summary["restarts"] == {"learning": 2, "recorder": 0, "bridge": 0, "controller": 2}
    _robot_stood(summary)
    task = summary["task"]
    assert task["object_lifted_m"] > 0.1 and not task["object_dropped"] and task["object_final_error_m"] < 0.05, task
    # the last restarted controller rejoined at about the phase the robot was held at (its
    # telemetry's frame then, as the first restart put the motion behind the clock), not the clock's
    rejoined = summary["controller"]["rejoined"]
    held_at = killed[1]["motion_s"]
    assert rejoined["clock_s"] > held_at + 1.0 and abs(rejoined["at_s"] - held_at) < 0.6, (rejoined, held_at)
    planned_end = START_AT_S + SETTLE_S + (box_model.n_frames - 1) / box_model.rate_hz
    assert summary["ended"] == "done" and summary["motion_done_at_s"] > planned_end + 0.5
    _store_intact(out / "models", box_model)
    # the recording tells it: the controller lost and joining again, the holds while it was gone
    from tests.test_recording import read_recording

    recording = read_recording(out / "run.rrd")
    events = [t[0] if isinstance(t, list) else t for t in recording["/events"]["TextLog:text"]]
    lost = [k for k, e in enumerate(events) if e.startswith("controller/main-") and e.endswith(" lost")]
    # lost at each kill and joined again after it (and lost once more as the run stops)
    assert len(lost) >= 2 and all(any(e.startswith("controller/main-") and e.endswith(" joined") for e in events[k:])
                                  for k in lost[:2]), events
    assert any(e.startswith("controller runs model ") for e in events)
    holds = np.asarray(recording["/controller/holds"]["Scalars:scalars"], dtype=float).ravel()
    assert np.sum(np.diff(holds) < 0) == 2  # a running count per controller: it restarts twice, with it
    assert len(recording["/bridge/commands_rejected"]["Scalars:scalars"]) > 10


def test_services_killed_at_seeded_random_points_leave_the_robot_standing(model_file, box_model, tmp_path):
    """The learning service, the recorder and the controller each killed once at a seeded robot
    time of the motion: each is restarted, the motion finishes, and the recordings read back."""
    rng = np.random.default_rng(SEED)
    times = np.sort(rng.uniform(START_AT_S, START_AT_S + SETTLE_S + box_model.n_frames / box_model.rate_hz, 3))
    names = rng.permutation(["learning", "recorder", "controller"])
    plan = {float(t): [str(n)] for t, n in zip(times, names)}
    killed = {}
    out = tmp_path / "run"
    settings = UpSettings(model=str(model_file), lockstep=False, out=str(out), endpoint=_free_endpoint(), quiet=True)
    summary = json.loads(run_up(settings, on_watch=_killer(plan, killed)).read_text())
    assert set(killed) == set(names), (SEED, plan, killed)
    assert summary["restarts"] == {"learning": 1, "recorder": 1, "bridge": 0, "controller": 1}, (SEED, plan)
    _robot_stood(summary)
    assert summary["ended"] == "done" and summary["motion_done_at_s"] is not None
    _store_intact(out / "models", box_model)
    from tests.test_recording import read_recording

    assert summary["recordings"] == ["run-1.rrd", "run.rrd"]
    # the killed recorder's file reads back (it had no time for rerun's footer) with what it had
    # flushed, at most its states until the kill (it sends them in columns of FLUSH_EVERY); its
    # successor's goes on to the end
    from motionmesh.recording import FLUSH_EVERY

    first, second = read_recording(out / "run.rrd", truncated=True), read_recording(out / "run-1.rrd")
    flushed = len(first.get("/transforms/base", {}).get("Transform3D:translation", []))
    assert flushed % FLUSH_EVERY == 0 and flushed <= killed["recorder"] * 200 and "/hrp4" in first
    base = np.array(second["/transforms/base"]["Transform3D:translation"]).reshape(-1, 3)
    assert len(base) > 200 and second["/transforms/base"]["sim_time"][-1].total_seconds() > summary["motion_done_at_s"]


def test_a_killed_bridge_ends_the_run_in_one_line_with_its_summary_and_no_service_left(model_file, box_model,
                                                                                      tmp_path):
    killed = {}
    out = tmp_path / "run"
    settings = UpSettings(model=str(model_file), lockstep=False, out=str(out), endpoint=_free_endpoint(), quiet=True)
    with pytest.raises(MotionMeshError, match=r"^the robot bridge failed \(exit -9\b") as raised:
        run_up(settings, on_watch=_killer({START_AT_S + 1.0: ["bridge"]}, killed))
    assert "\n" not in str(raised.value) and not _services_of(os.getpid())
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"].startswith("the robot bridge failed (exit -9") and len(summary["recordings"]) == 1
    _store_intact(out / "models", box_model)


_WRITER = """
import sys
from learning.model_store import ModelStore
from motionmesh.model_artifact import load_model
from dataclasses import replace
model, store = load_model(sys.argv[1]), ModelStore(sys.argv[2])
print("writing", flush=True)
for k in range(10 ** 6):
    store.add(replace(model, metadata={**model.metadata, "note": str(k)}))
"""


def test_the_store_killed_while_writing_lists_only_complete_models(model_file, box_model, tmp_path):
    """A process adding models to the store is killed at seeded random moments; after each kill
    the store lists only models that load whole (a temporary file is never one), and a new
    model is added after them."""
    rng = np.random.default_rng(SEED)
    store = tmp_path / "store"
    folder = store / box_model.robot / box_model.scenario
    versions = 0
    for delay in rng.uniform(0.2, 1.5, 4):
        writer = subprocess.Popen([sys.executable, "-c", _WRITER, str(model_file), str(store)],
                                  stdout=subprocess.PIPE, cwd=os.getcwd())
        assert writer.stdout.readline() == b"writing\n"
        time.sleep(float(delay))
        writer.kill()
        writer.wait()
        entries = ModelStore(store).index(box_model.robot, box_model.scenario)
        assert len(entries) >= versions, (SEED, delay)
        versions = len(entries)
        assert [e["version"] for e in entries] == list(range(1, versions + 1))
        for entry in entries:
            assert load_model(folder / entry["file"]).n_frames == box_model.n_frames
    assert versions > 0
    entry = ModelStore(store).add(box_model)  # the store goes on from its newest complete version
    assert entry["version"] == versions + 1
    assert ModelStore(store).latest(box_model.robot, box_model.scenario).model_id == box_model.model_id


def test_a_model_published_mid_motion_is_swapped_in_at_the_same_phase_and_the_box_still_carried(model_file, box_model,
                                                                                               tmp_path):
    """A new model of the same task and edges (the learning service's next version) put on the
    wire mid-carry, signed by the run's key: the controller swaps it in at the tick's phase and
    the motion goes on; an unsigned one put beside it is refused."""
    from dataclasses import replace

    import zenoh

    from motionmesh.signing import load_signer
    from motionmesh.wire import encode_json, keys
    from motionmesh.wire.session import open_session

    newer = replace(box_model, weights=box_model.weights * 0.9, metadata={**box_model.metadata, "note": "relearned"})
    endpoint, out, sent = _free_endpoint(), tmp_path / "run", {}
    session = open_session(connect=endpoint)

    def publish(supervisor, recorder):
        if not sent and recorder.states and recorder.states[-1].time_s > START_AT_S + SETTLE_S + 2.0:
            signer = load_signer(next((out / "keys").glob("*.key")))
            key, data = keys.model(box_model.robot, box_model.scenario), newer.to_bytes()
            unsigned = replace(newer, metadata={**newer.metadata, "note": "forged"})
            block = zenoh.CongestionControl.BLOCK  # as the learning service puts a model: never dropped
            session.put(key, unsigned.to_bytes(), attachment=encode_json({"model_id": unsigned.model_id}),
                        congestion_control=block)
            session.put(key, data, attachment=encode_json({"model_id": newer.model_id, "robot": newer.robot,
                                                           "task": newer.scenario, "version": 2,
                                                           "signature": signer.sign(newer.model_id)}),
                        congestion_control=block)
            sent["at_s"] = recorder.states[-1].time_s

    try:
        summary = json.loads(run_up(UpSettings(model=str(model_file), lockstep=False, out=str(out), endpoint=endpoint,
                                               quiet=True), on_watch=publish).read_text())
    finally:
        session.close()
    assert sent and summary["ended"] == "done"
    _robot_stood(summary)
    task = summary["task"]
    assert task["object_lifted_m"] > 0.1 and not task["object_dropped"] and task["object_final_error_m"] < 0.05, task
    assert summary["controller"]["faults"].get("models_unsigned") == 1
    from tests.test_recording import read_recording

    events = [t[0] if isinstance(t, list) else t for t in read_recording(out / "run.rrd")["/events"]["TextLog:text"]]
    assert f"controller runs model {newer.model_id[:12]} (was {box_model.model_id[:12]})" in events, events
    # no hold from the swap on: every tick after it stepped
    assert summary["controller"]["holds"].keys() <= {"no model", "not started", "starting", "done"}


def _router(endpoint: str) -> subprocess.Popen:
    process = subprocess.Popen([sys.executable, "-m", "motionmesh", "router", "--listen", endpoint],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = process.stdout.readline()
    assert line.startswith("router "), (line, process.stderr.read() if process.poll() is not None else "")
    return process


def test_the_zenoh_router_cut_mid_carry_and_back_leaves_the_robot_held_then_carrying_on(model_file, box_model, tmp_path):
    """Every session a client of one router; the router killed with SIGKILL mid-carry and started
    again a second later on its endpoint: the bridge holds the robot while no command comes,
    every client joins the new router, and the motion goes on with the box. In
    lockstep: through a router on two busy cores a real-time run misses about 8 % of its
    states' commands whether cut or not (the real-time tail's issue), which made the outcome
    the machine's load rather than the cut's."""
    from tests.test_router import _client_config

    endpoint = _free_endpoint()
    router = [_router(endpoint)]
    config = _client_config(tmp_path / "client.json5", endpoint)
    cut = {}

    def cut_and_reopen(supervisor, recorder):
        if not cut and recorder.states and recorder.states[-1].time_s > START_AT_S + SETTLE_S + 2.0:
            router[0].kill()
            router[0].wait()
            cut["at_s"] = recorder.states[-1].time_s
            time.sleep(1.0)
            router[0] = _router(endpoint)
            cut["states_then"] = len(recorder.states)

    try:
        # 1.5 s of the carry after the cut: its whole motion through a router in lockstep is a minute
        summary = json.loads(run_up(UpSettings(model=str(model_file), lockstep=True, out=str(tmp_path / "run"),
                                               duration_s=START_AT_S + SETTLE_S + 3.5, quiet=True,
                                               zenoh_config=str(config)),
                                    on_watch=cut_and_reopen).read_text())
    finally:
        router[0].send_signal(signal.SIGINT)
        router[0].wait(10)
    assert cut and summary["ended"] == "done"
    _robot_stood(summary)
    assert summary["bridge"]["missed"] >= 1  # the state of the cut got no command: held until the link was back
    task = summary["task"]
    assert task["object_lifted_m"] > 0.1 and not task["object_dropped"], task
    # every client came back: the bridge's states reached up again, answered, to the run's end
    heard = summary["bridge"]["states_sent"]
    assert heard == round((START_AT_S + SETTLE_S + 3.5) / 0.005) and summary["bridge"]["commands_applied"] >= heard - 5
    assert summary["restarts"] == {"learning": 0, "recorder": 0, "bridge": 0, "controller": 0}
