"""``motionmesh up`` end to end: three service processes on loopback Zenoh, supervised, in
lockstep with a cached model, and its summary."""

import json
import signal

import numpy as np
import pytest

from motionmesh.app.cli import main
from motionmesh.model_artifact import save_model
from motionmesh.app.up import UpSettings, run_up
from tests.test_services import _free_endpoint


@pytest.fixture(scope="module")
def model_file(box_model, tmp_path_factory):
    return save_model(box_model, tmp_path_factory.mktemp("up") / "box.mmm")


def test_up_runs_the_services_and_summarises_the_run(model_file, tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["up", "--model", str(model_file), "--lockstep", "--duration", "2.5", "--out", str(out),
                 "--endpoint", _free_endpoint(), "--quiet"])
    assert code == 0
    printed = capsys.readouterr().out
    assert f"summary: {out / 'summary.json'}" in printed
    summary = json.loads((out / "summary.json").read_text())
    bridge, controller = summary["bridge"], summary["controller"]
    assert bridge["states_sent"] == 500
    assert bridge["commands_applied"] == 500 and bridge["commands_rejected"] == 0 and bridge["watchdog_holds"] == 0
    assert controller["missed"] == 0 and controller["ticks"] >= 500
    assert controller["outcomes"].get("full", 0) > 300  # the motion ran (from 0.5 s on)
    assert summary["restarts"] == {"learning": 0, "recorder": 0, "bridge": 0, "controller": 0}
    assert set(summary["task"]) == {"object_lifted_m", "object_final_error_m", "object_dropped"}
    assert {p.name for p in (out / "logs").iterdir()} == {"learning.log", "recorder.log", "bridge.log", "controller.log"}
    assert summary["recordings"] == ["run.rrd"] and f"recording: {out / 'run.rrd'}" in printed
    # the recorder heard the run on the wire: every state, every applied command, the same box
    from tests.test_recording import read_recording

    recording = read_recording(out / "run.rrd")
    assert len(recording["/transforms/base"]["Transform3D:translation"]) == 500
    assert len(recording["/joints/right_leg/commanded"]["Scalars:scalars"]) >= bridge["commands_applied"] - 2
    box_z = np.array(recording["/transforms/objects/box"]["Transform3D:translation"]).reshape(-1, 3)[:, 2]
    assert box_z.max() - box_z[0] == pytest.approx(summary["task"]["object_lifted_m"], abs=1e-9)
    assert len(recording["/controller/c_cf"]["Scalars:scalars"]) > 10  # telemetry at 10 Hz while it stepped
    # the mesh of the model the learning service published, drawn at 20 Hz from when the
    # recorder heard the controller run it (its telemetry, 10 a second of wall time: at 0.5 s
    # here, at 0.84 s once on 2 cores busy twice over) to the end, and the COM per state
    mesh = recording["/world/mesh/weight"]
    first, last = mesh["sim_time"][0].total_seconds(), mesh["sim_time"][-1].total_seconds()
    assert 0.5 <= first <= 1.0 and last == pytest.approx(2.495, abs=0.05)
    assert abs(len(mesh["sim_time"]) - ((last - first) / 0.05 + 1)) <= 1
    assert all(len(s) == 496 for s in mesh["LineStrips3D:strips"])
    assert len(recording["/world/balance/com"]["Points3D:positions"]) == 500


def test_up_runs_the_methods_options_in_the_controller_service(model_file, tmp_path):
    from motionmesh.app import reproduce as rp
    from motionmesh.model_artifact import load_model

    heard = []
    up = UpSettings(model=str(model_file), lockstep=True, out=str(tmp_path / "run"), endpoint=_free_endpoint(),
                    quiet=True, method={"manipulability": True, "edges_fraction": 0.1, "selection": "spring"})
    summary = json.loads(run_up(up, on_watch=lambda supervisor, recorder: heard.append(recorder)).read_text())
    # what the controller said it ran, in its telemetry
    assert summary["settings"]["controller"] == {
        "method": "mesh", "posture": "standing", "constraints": True, "manipulability": True,
        "manipulability_scaling": "none", "edges_fraction": 0.1, "selection": "spring"}
    controller = summary["controller"]
    assert controller["edges_in_cost"] == 50  # round(0.1 x 496) springs, chosen when the model was prepared
    assert controller["outcomes"].get("full", 0) > 200 and controller["missed"] == 0
    d_man = controller["d_man"]  # the ticks' mean D_man over the kept edges, m/s per rad/s
    assert d_man["ticks"] == controller["outcomes"]["full"] and 0.01 < d_man["min"] <= d_man["mean"] < 1.0
    # the joints the same options command in reproduce, and not those of the same 50 springs
    # without manipulability (the weighting moved them)
    model = load_model(model_file)
    seqs = rp.MotionTimes(model, 1.0, 1.0, 0.005).seqs
    commanded = np.array([heard[-1].commands[int(seq) - 1] for seq in seqs])
    same = rp.reproduce(model, rp.ReproductionSettings(physics=True, manipulability=True, edges_fraction=0.1))
    springs = rp.reproduce(model, rp.ReproductionSettings(physics=True, edges_fraction=0.1))
    assert np.abs(commanded - same.commanded).max() <= 1e-9
    assert np.abs(commanded - springs.commanded).max() > 1e-3
    # the reduced mesh's point error (Fig. 7), against the full mesh's run with the same weighting
    full = rp.reproduce(model, rp.ReproductionSettings(physics=True, manipulability=True))
    point_error = summary["metrics"]["point_error_mean"]
    assert point_error == pytest.approx(rp.metrics(model, same, full)["point_error_mean"], abs=1e-9)
    assert 0.001 < point_error < 0.2


@pytest.mark.parametrize("flags, said", [
    (["--constraints", "off"], "constraints off holds the robot's base in place"),
    (["--manipulability-scaling", "median"], "--manipulability-scaling applies with --manipulability on"),
    (["--method", "joint", "--manipulability", "on"], "manipulability weighting (eq. 21) weights the distance mesh"),
    (["--posture", "sitting"], "the seated scene has no table"),
])
def test_up_refuses_options_it_cannot_run_before_anything_starts(model_file, tmp_path, capsys, flags, said):
    code = main(["up", "--model", str(model_file), "--out", str(tmp_path / "r"), "--quiet", *flags])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and said in err, err
    assert not (tmp_path / "r").exists()


def test_up_seats_the_robot_for_a_sitting_task_on_the_seat_its_file_places(tmp_path, forget_given_files):
    """The clap of a scenario file of one's own, whose [seat] the bridge builds."""
    from learning.demos.generate import generate_demonstrations
    from learning.pipeline import learn
    from learning.settings import load_learn_settings
    from motionmesh.config import use_scenario
    from tests.test_scenario_files import clap_on_a_stool

    task = clap_on_a_stool(tmp_path)
    files = generate_demonstrations(str(task), tmp_path / "demos", count=3, seed=0)
    clap = save_model(learn(files, use_scenario(str(task)), "hrp4", load_learn_settings()), tmp_path / "clap.mmm")
    out = tmp_path / "run"
    code = main(["up", "--scenario", str(task), "--model", str(clap), "--lockstep",
                 "--out", str(out), "--endpoint", _free_endpoint(), "--quiet", "--posture", "sitting"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["controller"]["posture"] == "sitting"
    assert summary["metrics"]["lap_gap_mean"] < 0.015  # the hands rest on the lap, as demonstrated (Fig. 4)
    assert summary["fell"] is False and summary["com_margin_min"] is None  # no soles carry a seated robot
    assert summary["controller"]["outcomes"].get("full", 0) > 200 and summary["bridge"]["tripped"] is None
    bridge_log = (out / "logs" / "bridge.log").read_text()
    assert "sitting (seated: its soles and COM no longer carry it); the trips watched: joint_beyond_limit, base_tilt" \
        in bridge_log
    assert "the seat: the task's, centre [-0.260, 0.000, 0.170] m, size [0.220, 0.300, 0.340] m" in bridge_log
    from tests.test_recording import read_recording

    base = np.array(read_recording(out / "run.rrd")["/transforms/base"]["Transform3D:translation"]).reshape(-1, 3)
    assert np.abs(base - base[0]).max() < 1e-3  # welded on its seat while the arms clap


def _kill_once(service: str, after_states: int, killed: list):
    """An ``on_watch`` that SIGKILLs ``service`` once the run has recorded ``after_states``."""
    def watch(supervisor, recorder):
        if not killed and len(recorder.states) > after_states:
            supervisor.services[service].process.send_signal(signal.SIGKILL)
            killed.append(len(recorder.states))
    return watch


def test_a_dead_learning_service_changes_nothing_for_the_running_motion(model_file, tmp_path):
    killed = []
    kill_learning_once = _kill_once("learning", 200, killed)

    # long enough for the restart to come within the run: a lockstep robot outruns the wall clock
    # (the kill, asked at 200 states, came at 503 once) and the restart waits out its backoff
    settings = UpSettings(model=str(model_file), lockstep=True, duration_s=5.0, out=str(tmp_path / "run"),
                          endpoint=_free_endpoint(), quiet=True)
    summary = json.loads(run_up(settings, on_watch=kill_learning_once).read_text())
    assert killed and summary["restarts"] == {"learning": 1, "recorder": 0, "bridge": 0, "controller": 0}
    assert summary["bridge"]["commands_applied"] == summary["bridge"]["states_sent"] == 1000
    controller = summary["controller"]
    # no hold once the motion started: every tick of the motion stepped (in full, or stage 1
    # alone where a loaded machine spent the tick's budget)
    assert controller["missed"] == 0 and set(controller["holds"]) <= {"no model", "not started", "starting"}
    outcomes = controller["outcomes"]
    assert outcomes.get("full", 0) + outcomes.get("primary", 0) >= 4.5 * 200 - 5
    assert summary["fell"] is False and summary["bridge"]["watchdog_holds"] == 0


def test_up_refuses_a_model_of_another_task(model_file, tmp_path, capsys):
    code = main(["up", "--scenario", "clap", "--model", str(model_file), "--out", str(tmp_path / "r"), "--quiet"])
    assert code == 2
    assert "is a box model for hrp4, not clap for hrp4" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("flags, said", [(["--physics-step", "0.003"], "the physics step must divide the 5 ms period"),
                                          (["--solver-iterations", "0"], "the solver iterations must be at least 1")])
def test_up_refuses_physics_it_cannot_run_before_anything_starts(model_file, tmp_path, capsys, flags, said):
    code = main(["up", "--model", str(model_file), "--out", str(tmp_path / "r"), "--quiet", *flags])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and said in err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("command", ["up", "reproduce"])
def test_a_box_inside_the_robot_is_refused_before_anything_moves(command, model_file, tmp_path, capsys):
    out = tmp_path / "r"
    extra = ["--physics", "on"] if command == "reproduce" else ["--quiet", "--endpoint", _free_endpoint()]
    code = main([command, "--model", str(model_file), "--object-offset=-0.3,0,0", "--out", str(out), *extra])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "the box starts inside the robot" in err and "--object-offset" in err
    assert not out.exists() or not any(out.iterdir())


def test_the_scene_check_lets_the_experiments_boxes_through(model_file, robot):
    from motionmesh.model_artifact import load_model
    from robot_bridge.service import simulated_scene

    model = load_model(model_file)
    for offset in [(0.0, 0.0, 0.0), (0.0, 0.1, 0.0), (-0.05, 0.0, 0.0)]:
        simulated_scene(model, robot, offset)


def test_operators_pause_resume_and_read_the_status_of_a_running_system(model_file, tmp_path, capsys):
    endpoint = _free_endpoint()
    said = {}

    def operate(supervisor, recorder):
        count = len(recorder.states)
        if count > 250 and "pause" not in said:
            said["pause"] = main(["motion", "pause", "--connect", endpoint])
            said["status"] = main(["status", "--connect", endpoint])
            said["paused_at"] = len(recorder.states)
        elif "pause" in said and "resume" not in said and count > said["paused_at"] + 40:
            said["resume"] = main(["motion", "resume", "--connect", endpoint])
        elif "resume" in said and "again" not in said and (recorder.telemetry or {}).get("phase") == "running":
            # once a tick applied the resume (a fast machine's lockstep run had none in between)
            said["again"] = main(["motion", "resume", "--connect", endpoint])  # nothing to resume

    # (robot time long enough for the operator's commands, each a session of its own, on a fast
    # machine whose lockstep run goes at 500 states a second)
    settings = UpSettings(model=str(model_file), lockstep=True, duration_s=16.0, out=str(tmp_path / "run"),
                          endpoint=endpoint, quiet=True)
    summary = json.loads(run_up(settings, on_watch=operate).read_text())
    out, err = capsys.readouterr()
    assert said["pause"] == 0 and said["status"] == 0 and said["resume"] == 0 and said["again"] == 2, (said, err)
    assert "pause: accepted (the motion was running)" in out and "resume: accepted (the motion was paused)" in out
    assert "alive: bridge/hrp4-" in out and "controller/main-" in out and "learning/" in out
    assert "controller main: paused" in out or "controller main: running" in out
    assert "nothing to resume: the motion is running" in err
    assert summary["controller"]["holds"].get("paused", 0) >= 30  # the robot held while paused


def test_the_box_moved_along_the_table_is_carried_put_down_and_left_on_it(model_file, tmp_path):
    # the issue's moved box, end to end on the suite's model (the pads' release after a
    # put-down is tested on its own in test_physics_reproduction)
    settings = UpSettings(model=str(model_file), lockstep=True, object_offset=(0.0, 0.1, 0.0),
                          out=str(tmp_path / "run"), endpoint=_free_endpoint(), quiet=True)
    heard = []
    summary = json.loads(run_up(settings, on_watch=lambda supervisor, recorder: heard.append(recorder)).read_text())
    task = summary["task"]
    assert task["object_lifted_m"] > 0.08 and task["object_dropped"] is False and task["object_final_error_m"] < 0.15
    assert summary["fell"] is False and summary["limit_violations"] == 0
    # the recording's joint angles are the bridge's states, as up's own subscriber heard them
    from motionmesh.robots.registry import load_robot
    from tests.test_recording import read_recording

    states = {round(s.time_s, 4): s for s in heard[-1].states}
    recording = read_recording(tmp_path / "run" / "run.rrd")
    times = [round(t.total_seconds(), 4) for t in recording["/joints/right_leg/measured"]["sim_time"]]
    leg = np.asarray(recording["/joints/right_leg/measured"]["Scalars:scalars"], dtype=float)
    knee = load_robot("hrp4").joint_names.index("R_KNEE_P")
    column = [name.split()[0] for name in recording["/joints/right_leg/measured"]["SeriesLines:names"][0]].index("R_KNEE_P")
    common = [k for k, t in enumerate(times) if t in states]
    assert len(common) > 1000
    np.testing.assert_allclose(leg[common, column], [states[times[k]].joint_positions[knee] for k in common])


def test_up_live_streams_the_run_to_a_viewer_at_an_address(model_file, tmp_path):
    """``up --live URL``: the recorder streams the run to the viewer there (run headless here)
    beside run.rrd; skipped where no Vulkan driver lets a viewer run."""
    from tests.test_recording import _vulkan_driver, headless_viewer, light_grey_pixels, screenshot_at

    if _vulkan_driver() is not None:
        pytest.skip(_vulkan_driver())
    port = int(_free_endpoint().rsplit(":", 1)[1])
    viewer = headless_viewer(port)
    try:
        settings = UpSettings(model=str(model_file), lockstep=True, duration_s=2.0, out=str(tmp_path / "run"),
                              endpoint=_free_endpoint(), quiet=True, live=f"rerun+http://127.0.0.1:{port}/proxy")
        summary = json.loads(run_up(settings).read_text())
        screenshot_at(viewer, 1.5, tmp_path / "live.png")
    finally:
        viewer.quit()
    assert summary["recordings"] == ["run.rrd"]
    robot = light_grey_pixels(tmp_path / "live.png")
    assert robot > 3000, robot  # the robot stands in the viewer's 3D views


def test_up_starts_the_robots_clock_only_once_the_recorder_listens(tmp_path):
    """``up`` waits for the recorder's token (declared after its subscribers and the model's
    answer) before the bridge starts, so that a slow recorder still hears the run from its first
    state; one that exits meanwhile is a one-line error naming its log."""
    from motionmesh.app.up import Supervisor
    from motionmesh.errors import MotionMeshError
    from motionmesh.wire.session import open_session

    endpoint = _free_endpoint()
    hub = open_session(connect="", listen=endpoint)
    supervisor = Supervisor(UpSettings(quiet=True), tmp_path)
    try:
        supervisor.start("recorder", ["recorder", "--out", str(tmp_path / "run.rrd"), "--connect", endpoint])
        supervisor.wait_until_alive(hub, "recorder", timeout_s=60)
        assert supervisor.services["recorder"].process.poll() is None  # alive, waiting for a bridge
        supervisor.stop("recorder")
        supervisor.start("recorder", ["recorder", "--out", str(tmp_path / "b.rrd"), "--robot", "nao", "--connect", endpoint])
        with pytest.raises(MotionMeshError, match=r"^the recorder exited \(2\): .*: see .*recorder.log$"):
            supervisor.wait_until_alive(hub, "recorder", timeout_s=60)
    finally:
        supervisor.stop_all()
        hub.close()


def test_stopping_gives_the_recorder_time_to_write_and_kills_what_will_not_stop(tmp_path, monkeypatch):
    """The recorder stops last, with its own long grace (it writes what it has queued, most of
    a run on a loaded machine); a service that outlasts its grace is killed and named."""
    import subprocess
    import sys

    from motionmesh.app import up
    from motionmesh.app.up import Supervisor, _Service

    monkeypatch.setattr(up, "STOP_GRACE_S", 0.5)
    monkeypatch.setattr(up, "RECORDER_GRACE_S", 30.0)
    stubborn = "import signal, time; signal.signal(signal.SIGTERM, lambda *a: None); print('up', flush=True); time.sleep({})"
    supervisor = Supervisor(UpSettings(quiet=True), tmp_path)
    for name, busy_s in (("recorder", 3), ("bridge", 60)):  # the recorder ends within its grace, the bridge never
        service = supervisor.services[name] = _Service(name, [], tmp_path / f"{name}.log")
        service.process = subprocess.Popen([sys.executable, "-c", stubborn.format(busy_s)], stdout=subprocess.PIPE)
        service.process.stdout.readline()  # its handler is set
    supervisor.stop_all()
    assert supervisor.killed == ["bridge"]
    assert supervisor.services["recorder"].process.returncode == 0  # finished on its own


def test_reproduce_and_the_services_run_the_same_controller_on_the_same_robot(model_file, tmp_path):
    """One path: ``reproduce --physics on`` drives the same ControllerCore in process as the
    controller service drives over the wire in ``up --lockstep``; the same model and options
    (the joint baseline here) give the same commanded joints, and summary.json's metrics are
    metrics.json's. The baseline tracks its joint prototype closer than the mesh method does."""
    from motionmesh.app import reproduce as rp
    from motionmesh.model_artifact import load_model

    model = load_model(model_file)
    settings = rp.ReproductionSettings(physics=True, method="joint")
    rec = rp.reproduce(model, settings)
    heard = []
    up = UpSettings(model=str(model_file), lockstep=True, out=str(tmp_path / "run"), endpoint=_free_endpoint(),
                    quiet=True, method={"method": "joint"})
    summary = json.loads(run_up(up, on_watch=lambda supervisor, recorder: heard.append(recorder)).read_text())
    assert summary["settings"]["controller"]["method"] == "joint"
    recorder = heard[-1]
    times = rp.MotionTimes(model, settings.settle_s, 1.0, 0.005)
    commanded = np.array([recorder.commands[int(seq) - 1] for seq in times.seqs])
    assert commanded.shape == rec.commanded.shape == (model.n_frames, 34)
    assert np.abs(commanded - rec.commanded).max() <= 1e-9
    expected = rp.metrics(model, rec)
    for key in ("c_cf_mean", "joint_error_cumulative", "hand_object_error_mean", "peak_joint_speed", "task"):
        assert summary["metrics"][key] == pytest.approx(expected[key], abs=1e-9), key
    mesh = rp.metrics(model, rp.reproduce(model, rp.ReproductionSettings(physics=True)))
    assert summary["metrics"]["joint_error_cumulative"] < 0.8 * mesh["joint_error_cumulative"]
