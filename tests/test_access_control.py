"""Access control (``motionmesh acl init``): a router that denies by default, a user per
service, allow rules on exact keys, fresh credentials; wildcard puts, rogue answers, tokens and
resets refused; and a box run of the services under it, each service its own user, that a rogue
session cannot steer."""

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from motionmesh.app.acl import USERS, write_acl
from motionmesh.app.up import ZENOH_IDENTITIES, UpSettings, run_up
from motionmesh.errors import ConfigError
from motionmesh.model_artifact import save_model
from motionmesh.wire import keys
from tests.test_services import _free_endpoint


@pytest.fixture()
def acl(tmp_path):
    """``acl init`` on a free port and a router process on it: the folder."""
    endpoint = _free_endpoint()
    folder = tmp_path / "acl"
    write_acl(folder, "hrp4", ("main",), ("box",), listen=endpoint)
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


def test_acl_init_writes_fresh_credentials_for_every_service_and_the_operator(tmp_path):
    first, second = write_acl(tmp_path / "a", "hrp4"), write_acl(tmp_path / "b", "hrp4")
    users = {line.split(":")[0] for line in first["credentials"].read_text().split()}
    assert users == set(ZENOH_IDENTITIES) | {"operator"} == set(USERS)
    assert first["credentials"].read_text() != second["credentials"].read_text()
    assert all(oct(path.stat().st_mode & 0o777) == "0o600" for path in first.values())
    router = zenoh.Config.from_file(str(first["router"]))
    assert json.loads(router.get_json("access_control/default_permission")) == "deny"
    with pytest.raises(ConfigError, match="exists"):
        write_acl(tmp_path / "a", "hrp4")


def test_the_shipped_placeholder_passwords_are_refused(tmp_path):
    from motionmesh.wire.session import session_config

    client = tmp_path / "operator.json5"
    client.write_text('{mode: "client", transport: {auth: {usrpwd: {user: "operator", password: "operator-change-me"}}}}')
    with pytest.raises(ConfigError, match="placeholder password.*acl init"):
        session_config(config_file=client)
    (tmp_path / "credentials.txt").write_text("operator:operator-change-me\n")
    router = tmp_path / "router.json5"
    router.write_text('{mode: "router", transport: {auth: {usrpwd: {user: "router", password: "x", '
                      f'dictionary_file: "{tmp_path / "credentials.txt"}"}}}}}}}}')
    with pytest.raises(ConfigError, match="credentials.txt holds a placeholder password"):
        session_config(config_file=router)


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
        _wait_for(lambda: publishers[("controller", "command")].matching_status.matching
                  and publishers[("learning", "model")].matching_status.matching)
        time.sleep(0.5)  # (the others' puts are denied at the router: their matching may never come)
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


@pytest.mark.parametrize("key", ["motionmesh/robot/hrp4/*", "motionmesh/**", "motionmesh/robot/*/estop",
                                 "motionmesh/robot/**", "motionmesh/robot/hrp4/est$*"])
def test_a_put_on_a_wildcard_or_prefix_reaches_no_service_whoever_sends_it(acl, key):
    """On main a wildcard put by any user reached the bridge's command, estop and reset keys and
    the controller's models: the deny rules fired only on keys wholly inside them. Now nothing is
    allowed but exact keys."""
    sessions = {user: _session(acl, user) for user in USERS}
    # the listeners are sessions of their own (a session hears its own puts without the router)
    listeners = {"bridge": _session(acl, "bridge"), "controller": _session(acl, "controller")}
    sessions_and_listeners = [*sessions.values(), *listeners.values()]
    try:
        heard = {name: _heard(listeners["bridge"], k) for name, k in
                 (("command", keys.robot_command("hrp4")), ("estop", keys.robot_estop("hrp4")))}
        heard["model"] = _heard(listeners["controller"], keys.model("hrp4", "box"))
        estop = sessions["operator"].declare_publisher(keys.robot_estop("hrp4"))
        _wait_for(lambda: estop.matching_status.matching)
        time.sleep(0.5)
        for user, session in sessions.items():
            session.put(key, f"wildcard from {user}".encode())
        estop.put(b"the operator's own estop")
        _wait_for(lambda: heard["estop"])
        time.sleep(0.5)
    finally:
        for session in sessions_and_listeners:
            session.close()
    assert heard == {"command": [], "estop": [b"the operator's own estop"], "model": []}


def test_only_the_bridge_answers_meta_and_reset_and_only_services_declare_their_tokens(acl):
    """A rogue meta answer, a rogue bridge token and a reset by anyone but the operator: on main
    any user could do each. Now the router lets none of them through."""
    sessions = {user: _session(acl, user) for user in USERS}
    try:
        bridge, operator, recorder = sessions["bridge"], sessions["operator"], sessions["recorder"]
        bridge.declare_queryable(keys.robot_meta("hrp4"), lambda q: q.reply(q.key_expr, b"the bridge's meta"))
        bridge.declare_queryable(keys.robot_reset("hrp4"), lambda q: q.reply(q.key_expr, b"reset"))
        operator.declare_queryable(keys.robot_meta("hrp4"), lambda q: q.reply(q.key_expr, b"forged meta"))
        declared = [bridge.liveliness().declare_token(keys.alive("bridge", "hrp4-real")),  # (kept: a dropped
                    operator.liveliness().declare_token(keys.alive("bridge", "hrp4-rogue")),  # token is undeclared)
                    recorder.liveliness().declare_token(keys.alive("controller", "main-rogue"))]
        time.sleep(1.0)

        def answers(session, key):
            return sorted(r.ok.payload.to_bytes() for r in session.get(key, timeout=1.0,
                                                                       consolidation=zenoh.ConsolidationMode.NONE)
                          if r.ok is not None)

        def tokens(session):
            return sorted(str(r.ok.key_expr) for r in session.liveliness().get(keys.ALIVE_ALL, timeout=1.0)
                          if r.ok is not None)

        metas = answers(sessions["controller"], keys.robot_meta("hrp4"))
        resets = {user: answers(sessions[user], keys.robot_reset("hrp4")) for user in ("operator", "controller", "up")}
        seen = tokens(sessions["up"])
    finally:
        for session in sessions.values():
            session.close()
    assert metas == [b"the bridge's meta"]
    assert resets == {"operator": [b"reset"], "controller": [], "up": []}
    assert seen == [keys.alive("bridge", "hrp4-real")] and len(declared) == 3


def test_acl_init_with_tls_runs_the_router_on_tls_and_clients_check_its_certificate(tmp_path):
    """``acl init --tls``: the router listens on TLS with a certificate of the deployment's own
    authority; a client of the folder reaches it and a put gets through; one that trusts another
    authority cannot connect."""
    port = _free_endpoint().rsplit(":", 1)[1]
    folder = tmp_path / "acl"
    paths = write_acl(folder, "hrp4", listen=f"tcp/localhost:{port}", tls=True)
    assert {"ca", "certificate", "key"} <= set(paths) and oct(paths["key"].stat().st_mode & 0o777) == "0o600"
    router = subprocess.Popen([sys.executable, "-m", "motionmesh", "router", "--zenoh-config", str(folder / "router.json5")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = router.stdout.readline()
    try:
        assert line.startswith("router ") and f"tls/localhost:{port}" in line, router.stderr.read() if router.poll() else line
        bridge, operator = _session(folder, "bridge"), _session(folder, "operator")
        try:
            estops = _heard(bridge, keys.robot_estop("hrp4"))
            publisher = operator.declare_publisher(keys.robot_estop("hrp4"))
            _wait_for(lambda: publisher.matching_status.matching)
            publisher.put(b"estop over tls")
            _wait_for(lambda: estops)
        finally:
            bridge.close()
            operator.close()
        assert estops == [b"estop over tls"]
        other = write_acl(tmp_path / "other", "hrp4", listen=f"tcp/localhost:{port}", tls=True)  # another authority
        config = json.loads((folder / "operator.json5").read_text().split("\n", 1)[1])
        config["transport"]["link"]["tls"]["root_ca_certificate"] = str(other["ca"])
        with pytest.raises(Exception, match="Unable to connect"):
            zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
    finally:
        router.send_signal(2)
        router.wait(10)


def test_a_client_flooding_jobs_is_held_to_its_own_rate_and_another_client_still_gets_through(acl, tmp_path):
    """A query names no sender the learning service could trust; the router knows each link and
    holds each client's job queries to JOBS_PER_CLIENT_PER_MINUTE: an operator's flood of ten
    jobs gets one answer, and ``up``'s job, sent right after, is answered."""
    from learning.service import LearningConfig, LearningService
    from motionmesh.wire import decode_json, encode_json
    from motionmesh.wire.queries import token_alive

    service = LearningService(LearningConfig(store=str(tmp_path / "store"), demos_root=str(tmp_path)),
                              zenoh_config=str(acl / "learning.json5"))
    thread = threading.Thread(target=service.run, daemon=True)
    thread.start()
    operator, up = _session(acl, "operator"), _session(acl, "up")
    try:
        _wait_for(lambda: token_alive(operator, keys.alive_any("learning"), timeout_s=0.5))
        job = encode_json({"demos": str(tmp_path / "none"), "scenario": "box"})  # refused: answered at once

        def answers(session, count):
            pending = [session.get(keys.learning_jobs(), payload=job, timeout=3.0) for _ in range(count)]
            return [decode_json(reply.ok.payload.to_bytes()) for replies in pending for reply in replies if reply.ok]

        flood = answers(operator, 10)
        assert len(flood) == 1 and flood[0]["ok"] is False, flood
        other = answers(up, 1)
        assert len(other) == 1 and other[0]["ok"] is False, other
    finally:
        service.stop()
        thread.join(10)
        operator.close()
        up.close()
