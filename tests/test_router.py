"""``motionmesh router`` and the services meeting through it: every session a client of the
router, none linked to another directly, and ``up`` completes over it."""

import json
import subprocess
import sys

import pytest

from motionmesh.app.up import UpSettings, run_up
from motionmesh.model_artifact import save_model
from motionmesh.wire.session import open_session
from tests.test_services import _free_endpoint


@pytest.fixture()
def router():
    """A ``motionmesh router`` process on a free loopback port: (endpoint, its zid)."""
    endpoint = _free_endpoint()
    process = subprocess.Popen([sys.executable, "-m", "motionmesh", "router", "--listen", endpoint],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = process.stdout.readline()
    assert line.startswith("router ") and endpoint in line, (line, process.stderr.read() if process.poll() else "")
    yield endpoint, line.split()[1]
    process.send_signal(2)  # Ctrl-C: it closes and exits 0
    assert process.wait(10) == 0


def _client_config(path, endpoint):
    path.write_text(json.dumps({"mode": "client", "connect": {"endpoints": [endpoint]},
                                "scouting": {"multicast": {"enabled": False}}}))
    return path


def _router_sessions(session, zid) -> list[tuple[str, str]]:
    """(zid, whatami) of the sessions the router holds, from its admin space."""
    for reply in session.get(f"@/{zid}/router", timeout=2.0):
        if reply.ok is not None:
            return [(s["peer"], s["whatami"]) for s in json.loads(reply.ok.payload.to_bytes())["sessions"]]
    return []


def test_the_services_run_a_box_motion_through_the_router_only(router, box_model, tmp_path):
    endpoint, router_zid = router
    config = _client_config(tmp_path / "client.json5", endpoint)
    model_file = save_model(box_model, tmp_path / "box.mmm")
    probe = open_session(config_file=config)
    seen: list = []

    def watch(supervisor, recorder):
        if not seen and recorder.states and recorder.states[-1].time_s > 1.0:
            seen.append(_router_sessions(probe, router_zid))
            seen.append(list(probe.info.peers_zid()))

    try:
        summary_path = run_up(UpSettings(model=str(model_file), lockstep=True, duration_s=2.5, out=str(tmp_path / "run"),
                                         quiet=True, zenoh_config=str(config)), on_watch=watch)
    finally:
        probe.close()
    summary = json.loads(summary_path.read_text())
    bridge, controller = summary["bridge"], summary["controller"]
    assert bridge["states_sent"] == 500 and bridge["commands_applied"] == 500 and controller["missed"] == 0
    assert controller["outcomes"].get("full", 0) > 300  # the motion ran
    sessions, probe_peers = seen
    # up, the learning service, the recorder, the bridge, the controller and this probe: all
    # clients of the router; a client has no link but to its router
    assert len(sessions) >= 6 and {whatami for _, whatami in sessions} == {"client"}
    assert probe_peers == []


def test_a_router_that_cannot_listen_is_one_line(capsys):
    from motionmesh.app.cli import main

    assert main(["router", "--listen", "tcp/127.0.0.1:99999"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("motionmesh: error: cannot start a Zenoh router on tcp/127.0.0.1:99999") and "\n" not in err
