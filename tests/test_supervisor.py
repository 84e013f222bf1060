"""``up`` as a supervisor under faults (issue 24, part 8): restarts back off and a storm of them
stops the robot and ends the run with its reason; SIGTERM stops the robot, the services in order
and writes the summary; up killed with SIGKILL leaves no service running."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import motionmesh.app.up as up
from motionmesh.errors import MotionMeshError
from motionmesh.model_artifact import save_model
from tests.test_services import _free_endpoint


@pytest.fixture(scope="module")
def model_file(box_model, tmp_path_factory):
    return save_model(box_model, tmp_path_factory.mktemp("supervisor") / "box.mmm")


def _services_of(up_pid: int) -> list[int]:
    """The pids of the services up (process ``up_pid``) started: each carries its pid in its
    environment (MOTIONMESH_DIE_WITH), which /proc shows as the process began."""
    wanted = f"MOTIONMESH_DIE_WITH={up_pid}".encode()
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            environ = (proc / "environ").read_bytes().split(b"\0")
            state = (proc / "stat").read_text().split()[2]
        except OSError:
            continue
        if wanted in environ and state != "Z":  # a zombie has ended (its parent reaps it)
            pids.append(int(proc.name))
    return pids


def test_a_restart_storm_stops_the_robot_and_ends_the_run_with_its_reason(model_file, tmp_path, monkeypatch):
    """A controller that dies as soon as it is up (as one hostile message could make it) was
    restarted at once, without end, on main; now the restarts back off, and the fourth death
    within a minute ends the run: the robot estopped, the reason in summary.json."""
    monkeypatch.setattr(up, "RESTART_BACKOFF_S", 0.05)
    monkeypatch.setattr(up, "MAX_RESTARTS_PER_MINUTE", 3)
    deaths, spawned = [], []

    def kill_the_controller(supervisor, recorder):
        process = supervisor.services["controller"].process
        if process.poll() is None and process.pid not in spawned:
            spawned.append(process.pid)
            process.send_signal(signal.SIGKILL)
            deaths.append(time.monotonic())

    out = tmp_path / "run"
    settings = up.UpSettings(model=str(model_file), lockstep=True, duration_s=30.0, out=str(out),
                             endpoint=_free_endpoint(), quiet=True)
    with pytest.raises(MotionMeshError, match="the run ended early, the robot stopped .restart storm: controller "
                                              "died 4 times within a minute"):
        up.run_up(settings, on_watch=kill_the_controller)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"].startswith("restart storm: controller died 4 times") and summary["restarts"]["controller"] == 3
    assert summary["bridge"]["estops"] >= 1 and summary["bridge"]["mode"] == "stopped"
    gaps = [b - a for a, b in zip(deaths, deaths[1:])]
    assert len(deaths) == 4 and gaps[1] > 0.1 - 0.05  # the second restart waited twice the first's backoff
    assert not _services_of(os.getpid())


def _up_process(model_file, out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "motionmesh", "up", "--model", str(model_file), "--lockstep",
                             "--duration", "60", "--out", str(out), "--endpoint", _free_endpoint(), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def _until_running(process, out: Path, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    log = out / "logs" / "controller.log"
    while not (log.exists() and "controller" in log.read_text(errors="replace")):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "up did not start its controller"
        time.sleep(0.2)
    time.sleep(2.0)  # the robot's clock runs


def test_sigterm_stops_the_robot_then_the_services_and_writes_the_summary(model_file, tmp_path):
    """And a second SIGTERM while it stops (Ctrl-C twice, a supervisor's repeat) is ignored: on
    main it raised again wherever it landed, breaking off the stop in order and the summary."""
    out = tmp_path / "run"
    process = _up_process(model_file, out)
    _until_running(process, out)
    assert len(_services_of(process.pid)) == 4
    process.send_signal(signal.SIGTERM)
    time.sleep(0.5)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=180)
    assert process.returncode == 2 and "the run ended early, the robot stopped (stopped by SIGTERM)" in err.decode()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "stopped by SIGTERM" and summary["bridge"]["mode"] == "stopped"
    assert summary["recordings"] == ["run.rrd"] and not _services_of(process.pid)


def test_up_killed_with_sigkill_takes_its_services_along(model_file, tmp_path):
    """On main the services shared up's process group and had no parent-death signal: they ran on."""
    out = tmp_path / "run"
    process = _up_process(model_file, out)
    _until_running(process, out)
    assert len(_services_of(process.pid)) == 4
    process.kill()
    process.wait()
    deadline = time.monotonic() + 30
    while _services_of(process.pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = {pid: Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")[:120] for pid in _services_of(process.pid)}
    assert not left, (left, {p.name: p.read_text()[-400:] for p in (out / "logs").iterdir()})


_STUCK = """
import sys, time
from motionmesh.app.services import serve
class Stuck:  # its stop() does not stop its run(): a session blocked while closing
    def run(self):
        print("up", flush=True)
        time.sleep(60)
    def stop(self):
        pass
sys.exit(serve(Stuck(), "stuck", stop_deadline_s=1.0))
"""


_WEDGED = """
import ctypes, sys, time
from motionmesh.app.services import serve
class Wedged:  # its stop() holds the interpreter's lock for a minute: no Python thread runs
    def run(self):
        print("up", flush=True)
        time.sleep(60)
    def stop(self):
        ctypes.PyDLL(None).sleep(60)
sys.exit(serve(Wedged(), "wedged", stop_deadline_s=1.0, backstop_s=1))
"""


def test_a_service_wedged_while_stopping_is_ended_by_the_kernel_past_its_deadline():
    """A controller left running 30 s after up's SIGKILL was found in CI. A stop() that holds the
    interpreter's lock kept the deadline's timer from ever running (on main it was armed after
    stop(), and needs the lock to run): the kernel's alarm ends it a few seconds past it."""
    process = subprocess.Popen([sys.executable, "-c", _WEDGED], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert process.stdout.readline() == b"up\n"
    asked = time.monotonic()
    process.send_signal(signal.SIGTERM)
    process.communicate(timeout=30)
    assert process.returncode == -signal.SIGALRM and time.monotonic() - asked < 1.0 + 1 + 3


def test_a_service_that_does_not_stop_when_asked_ends_itself_at_its_deadline():
    """With its up gone (the parent-death signal) nobody would kill it: a learning service left
    running after up's SIGKILL was found once. It ends itself, exit 3, and says so."""
    process = subprocess.Popen([sys.executable, "-c", _STUCK], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert process.stdout.readline() == b"up\n"
    asked = time.monotonic()
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=30)
    assert process.returncode == 3 and time.monotonic() - asked < 10
    assert b"stuck did not stop within 1 s of being asked: ending now" in err



_RESIGNALLED = """
import os, signal, sys, threading
from motionmesh.app.services import serve
class Resignalled:  # a second SIGTERM lands while stop() holds its lock, as an Event's set() does
    def __init__(self):
        self.lock, self.stopped = threading.Lock(), threading.Event()
    def run(self):
        print("up", flush=True)
        self.stopped.wait(60)
    def stop(self):
        with self.lock:
            os.kill(os.getpid(), signal.SIGTERM)
            self.stopped.set()
sys.exit(serve(Resignalled(), "resignalled", stop_deadline_s=1.0))
"""


def test_a_service_signalled_again_while_it_stops_still_stops_at_once():
    """Linux sends the parent-death signal again for each thread of a dying up: a controller was
    found 9 minutes after up's SIGKILL, its main thread in a nested signal handler's stop(),
    waiting for the Event lock its outer stop() held (and the kernel's backstop never armed).
    On main this one hangs in stop() until its deadline ends it (exit 3); now it stops cleanly."""
    process = subprocess.Popen([sys.executable, "-c", _RESIGNALLED], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert process.stdout.readline() == b"up\n"
    asked = time.monotonic()
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=30)
    assert process.returncode == 0 and time.monotonic() - asked < 3, (process.returncode, err[-400:])


def test_up_does_not_wait_for_a_state_it_missed_on_the_way():
    """The router cut of the chaos test lost a state to up in about half the runs: up's end of run
    waited for up to have heard as many states as the bridge sent, which never came, and a
    lockstep run sat 30 s on it (on main this returns False after its timeout). It waits for
    the last state and the controller's tick of it."""
    from types import SimpleNamespace

    recorder = up._Recorder.__new__(up._Recorder)
    recorder.states = [SimpleNamespace(seq=seq) for seq in range(1000) if seq != 500]  # one lost at the cut
    recorder.bridge_status = {"states_sent": 1000}
    recorder.telemetry = {"tick": {"seq": 999}}
    started = time.monotonic()
    assert recorder.wait_for_last_tick(2.0) and time.monotonic() - started < 1.0
    recorder.telemetry = {"tick": {"seq": 990}}  # the controller's telemetry behind: still waited for
    assert not recorder.wait_for_last_tick(0.3)
    recorder.telemetry, recorder.states = {"tick": {"seq": 999}}, recorder.states[:-1]  # the last state not heard yet
    assert not recorder.wait_for_last_tick(0.3)
