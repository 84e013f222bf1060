"""The opt-in access control (``configs/zenoh/acl/``): a router with user/password
authentication under which only the controller may publish commands, only the learning service
may publish or serve models, only the bridge may publish states; and a box run of the services
under it, each service its own user, that a rogue session cannot steer."""

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from motionmesh.app.up import ZENOH_IDENTITIES, UpSettings, run_up
from motionmesh.model_artifact import save_model
from motionmesh.wire import keys
from tests.test_services import _free_endpoint

ACL = Path(__file__).resolve().parents[1] / "configs" / "zenoh" / "acl"
SHIPPED_ENDPOINT = "tcp/127.0.0.1:7447"


@pytest.fixture()
def acl(tmp_path):
    """The shipped configs on a free port (copied: their endpoint replaced, the credentials'
    path made absolute) and a router process on them: the folder."""
    endpoint = _free_endpoint()
    folder = tmp_path / "acl"
    folder.mkdir()
    for file in ACL.iterdir():
        text = file.read_text().replace(SHIPPED_ENDPOINT, endpoint)
        folder.joinpath(file.name).write_text(text.replace("configs/zenoh/acl/credentials.txt",
                                                          str(folder / "credentials.txt")))
    router = subprocess.Popen([sys.executable, "-m", "motionmesh", "router", "--zenoh-config", str(folder / "router.json5")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = router.stdout.readline()
    assert line.startswith("router "), router.stderr.read() if router.poll() is not None else line
    yield folder
    router.send_signal(2)
    assert router.wait(10) == 0


def _session(folder, user):
    return zenoh.open(zenoh.Config.from_file(str(folder / f"{user}.json5")))


def _heard(listener, key) -> list:
    heard: list = []
    listener.declare_subscriber(key, lambda sample: heard.append(sample.payload.to_bytes()))
    return heard


def _wait_for(condition, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.02)


def test_every_user_but_the_keys_owner_is_denied_it():
    """The deny subjects list every user of the credentials but the owner (a user added to the
    credentials and forgotten here would be allowed: the default is allow)."""
    router = zenoh.Config.from_file(str(ACL / "router.json5"))
    users = {line.split(":")[0] for line in (ACL / "credentials.txt").read_text().split()}
    assert users == set(ZENOH_IDENTITIES) | {"operator"}
    subjects = {s["id"]: set(s["usernames"]) for s in json.loads(router.get_json("access_control/subjects"))}
    owners = {"all but the controller": "controller", "all but the learning service": "learning",
              "all but the bridge": "bridge"}
    assert {subject: users - members for subject, members in subjects.items()} == \
        {subject: {owner} for subject, owner in owners.items()}


def test_only_the_controller_commands_and_only_the_learning_service_publishes_models(acl):
    # (the listeners are sessions of their own: a session hears its own puts without the router)
    sessions = {user: _session(acl, user) for user in ("controller", "bridge", "learning", "recorder", "operator")}
    try:
        commands = _heard(sessions["bridge"], keys.robot_command("hrp4"))
        models = _heard(sessions["recorder"], keys.model("hrp4", "box"))
        # every put goes once the router has told its sender of the listeners (a loaded machine's
        # router may take longer than a fixed pause; the rules deny puts, not declarations)
        publishers = {(user, "command"): sessions[user].declare_publisher(keys.robot_command("hrp4"))
                      for user in ("operator", "learning", "controller")}
        publishers.update({(user, "model"): sessions[user].declare_publisher(keys.model("hrp4", "box"))
                           for user in ("operator", "controller", "learning")})
        _wait_for(lambda: all(publisher.matching_status.matching for publisher in publishers.values()))
        for (user, what), publisher in publishers.items():  # the owners' last
            publisher.put(f"{what} from {user}".encode())
        # a rogue queryable answering for the newest model is not heard either
        sessions["operator"].declare_queryable(keys.model_latest("hrp4", "box"),
                                               lambda query: query.reply(query.key_expr, b"rogue model"))
        _wait_for(lambda: commands and models)
        time.sleep(0.5)  # what was denied would have come by now too
        replies = [r.ok.payload.to_bytes() for r in sessions["recorder"].get(keys.model_latest("hrp4", "box"), timeout=1.0)
                   if r.ok is not None]
    finally:
        for session in sessions.values():
            session.close()
    assert commands == [b"command from controller"]
    assert models == [b"model from learning"]
    assert replies == []


def test_a_session_without_valid_credentials_cannot_connect(acl, tmp_path):
    for name, auth in (("anonymous", None), ("wrong", {"user": "operator", "password": "guess"})):
        config = {"mode": "client", "connect": {"endpoints": [json.loads(
            zenoh.Config.from_file(str(acl / "operator.json5")).get_json("connect/endpoints"))[0]]},
            "scouting": {"multicast": {"enabled": False}}}
        if auth:
            config["transport"] = {"auth": {"usrpwd": auth}}
        with pytest.raises(Exception, match="Unable to connect"):
            zenoh.open(zenoh.Config.from_json5(json.dumps(config)))


def test_the_services_run_a_box_motion_under_access_control_that_a_rogue_cannot_steer(acl, box_model, tmp_path):
    model_file = save_model(box_model, tmp_path / "box.mmm")
    rogue = _session(acl, "operator")
    attacks = {"models": 0, "commands": 0}
    stop = threading.Event()

    def attack():  # from the motion's start on: a model now and then, commands at 200 Hz
        while not stop.wait(0.005):
            rogue.put(keys.robot_command("hrp4"), b"rogue command")
            attacks["commands"] += 1
            if attacks["commands"] % 100 == 1:
                rogue.put(keys.model("hrp4", "box"), b"MMMD" + b"\0" * 64)  # never decoded: the router drops it
                attacks["models"] += 1

    attacker = threading.Thread(target=attack, daemon=True)

    def watch(supervisor, recorder):
        if not attacker.is_alive() and not stop.is_set() and recorder.states:
            attacker.start()

    try:
        summary_path = run_up(UpSettings(model=str(model_file), lockstep=True, duration_s=2.5, out=str(tmp_path / "run"),
                                         quiet=True, zenoh_config=str(acl)), on_watch=watch)
    finally:
        stop.set()
        attacker.join(5) if attacker.is_alive() else None
        rogue.close()
    summary = json.loads(summary_path.read_text())
    bridge, controller = summary["bridge"], summary["controller"]
    assert attacks["commands"] > 200 and attacks["models"] > 2
    # the bridge heard the controller only: a rogue command would be counted malformed
    assert bridge["commands_malformed"] == 0 and bridge["commands_received"] >= 500
    assert bridge["states_sent"] == 500 and bridge["commands_applied"] == 500 and bridge["commands_rejected"] == 0
    assert controller["missed"] == 0 and controller["outcomes"].get("full", 0) > 300
    assert summary["settings"]["model_id"] == box_model.model_id
    log = (tmp_path / "run" / "logs" / "controller.log").read_text()
    assert "model refused" not in log  # the rogue model never reached the controller to be refused
