"""The controller service and the robot bridge over real Zenoh sessions on loopback, in lockstep:
every state answered by a command echoing its seq, the simulated robot moved by it."""

import threading
import time

import numpy as np
import pytest

from controller.core import ControllerConfig, ControllerCore
from controller.service import ControllerService
from controller.solve_ik import lockstep_clock
from motionmesh.model_artifact import save_model
from motionmesh.wire import decode_json, keys
from motionmesh.wire.session import free_endpoint as _free_endpoint
from motionmesh.wire.session import open_session
from robot_bridge.service import BridgeConfig, simulated_bridge



@pytest.fixture()
def hub():
    """The supervisor's part: a session holding the endpoint the services join."""
    endpoint = _free_endpoint()
    session = open_session(connect="", listen=endpoint)
    yield endpoint, session
    session.close()


def _run(target, name):
    errors = []

    def guarded():
        try:
            target()
        except BaseException as exc:  # surfaced by the test
            errors.append(exc)

    thread = threading.Thread(target=guarded, name=name, daemon=True)
    thread.start()
    return thread, errors


def test_the_controller_answers_every_state_and_drives_the_simulated_robot(box_model, hub, tmp_path):
    endpoint, session = hub
    model_path = save_model(box_model, tmp_path / "box.mmm")
    periods = 300
    bridge = simulated_bridge(box_model, BridgeConfig(lockstep=True, duration_s=periods * 0.005, wait_for_controller_s=60), connect=endpoint)
    start = bridge.backend.read().joint_positions.copy()
    core = ControllerCore(ControllerConfig(start_at_s=0.0, settle_s=0.5), clock=lockstep_clock)
    controller = ControllerService(core.config, model_path=model_path, connect=endpoint, core=core)
    telemetry = []
    session.declare_subscriber(keys.controller_telemetry("main"), lambda s: telemetry.append(decode_json(s.payload.to_bytes())))
    ctl_thread, ctl_errors = _run(controller.run, "controller")
    status = {}
    bridge_thread, bridge_errors = _run(lambda: status.update(bridge.run()), "bridge")
    bridge_thread.join(120)
    time.sleep(0.3)
    controller.stop()
    ctl_thread.join(10)
    assert not bridge_errors and not ctl_errors, (bridge_errors, ctl_errors)
    assert status["states_sent"] == periods
    # the clock started when the controller answered with its model: every state got its command
    assert status["commands_applied"] == periods and status["commands_rejected"] == 0
    assert status["late_commands"] == 0 and status["safety"].get("watchdog", 0) == 0
    stats = controller.stats.summary()
    assert stats["ticks"] >= periods and stats["missed"] == 0  # (and the first state, answered while it waited)
    assert core.phase == "running" and core.model is not None
    moved = np.abs(bridge.backend.read().joint_positions - start).max()
    assert moved > 0.02  # the settle onto the model's first frame moved the arms
    assert telemetry and telemetry[-1]["ticks"] > 0 and telemetry[-1]["tick"]["model_id"] == box_model.model_id[:16]
    # where each state's time went in the controller's process (issue 25): every answered state's
    # stages counted, the tick's stage holding the core's own compute time
    stages = controller.stage_times.summary()
    assert set(stages) == {"decode", "tick", "encode", "put", "in_process"}
    assert all(stage["n"] == stats["ticks"] for stage in stages.values())
    assert stats["tick_ms_p50"] * 0.9 <= stages["tick"]["p50"] <= stages["in_process"]["p50"]
    assert any(message.get("stages_ms") for message in telemetry)
    stamped = [stamps for message in telemetry for stamps in message["stamps"]]
    assert len(stamped) > periods / 2 and all(list(s[1:]) == sorted(s[1:]) for s in stamped)  # in stage order
    assert all(0 <= s[0] < periods for s in stamped) and [s[0] for s in stamped] == sorted(s[0] for s in stamped)
    bridge.backend.shutdown()


def test_the_controller_counts_the_states_it_never_answered_and_says_where():
    """A state the ring dropped while a tick ran late is a miss; telemetry names where they began."""
    from controller.service import MISSES_KEPT, Statistics

    stats = Statistics()
    for last, seq in ((None, 0), (0, 1), (1, 4), (4, 5), (5, 5), (5, 9)):
        stats.note_states(last, seq)
    assert stats.counts()["missed"] == 5 and stats.counts()["missed_at"] == [[2, 2], [6, 3]]
    for k in range(MISSES_KEPT + 5):
        stats.note_states(100 + 2 * k, 102 + 2 * k)
    assert len(stats.counts()["missed_at"]) == MISSES_KEPT and stats.counts()["missed_at"][-1] == [149, 1]


def test_a_lockstep_bridge_waits_out_a_slow_answer_and_holds_a_silent_controller(box_model, hub):
    """In lockstep the simulation waits for each state's command: a controller descheduled
    for 0.4 s (a loaded machine) misses nothing, where the old 100 ms wait let the load change
    the run; one that stops answering is a miss per state and the watchdog holds the robot."""
    from motionmesh.wire import CommandMessage, decode_state, encode_command

    endpoint, session = hub
    periods, slow_at, silent_from = 120, 40, 90
    bridge = simulated_bridge(box_model, BridgeConfig(lockstep=True, duration_s=periods * 0.005), connect=endpoint)
    command_pub = session.declare_publisher(keys.robot_command("hrp4"))

    def answer(sample):
        state = decode_state(sample.payload.to_bytes())
        if state.seq >= silent_from:
            return
        if state.seq == slow_at:
            time.sleep(0.4)
        command_pub.put(encode_command(CommandMessage(state.seq, state.joint_positions)))

    session.declare_subscriber(keys.robot_state("hrp4"), answer)
    status = {}
    bridge_thread, bridge_errors = _run(lambda: status.update(bridge.run()), "bridge")
    bridge_thread.join(60)
    bridge.backend.shutdown()
    assert not bridge_errors, bridge_errors
    assert status["states_sent"] == periods and status["commands_rejected"] == 0
    assert status["commands_applied"] == silent_from  # the slow answer too
    assert status["missed"] == periods - silent_from and status["late_commands"] == 0
    assert status["safety"].get("watchdog", 0) == 1  # held once the silence outlasted it


def test_a_controller_up_before_the_learning_service_runs_its_model_once_it_comes(box_model, hub, tmp_path):
    """The learning service publishes only what it trains and answers the newest to whoever
    asks: a controller that asked before it was up (a loaded machine imports slowly) asks
    again until it has a model, instead of holding the robot forever."""
    from learning.model_store import ModelStore
    from learning.service import LearningConfig, LearningService

    from motionmesh.signing import generate_keys

    endpoint, _ = hub
    ModelStore(tmp_path / "store").add(box_model)
    private, public = generate_keys(tmp_path / "keys")
    periods = 40
    bridge = simulated_bridge(box_model, BridgeConfig(lockstep=True, duration_s=periods * 0.005, wait_for_controller_s=120),
                              connect=endpoint)
    controller = ControllerService(ControllerConfig(start_at_s=0.0, trusted_keys=(str(public),)), connect=endpoint)
    learning = LearningService(LearningConfig(store=str(tmp_path / "store"), sign_key=str(private)), connect=endpoint)
    status = {}
    bridge_thread, bridge_errors = _run(lambda: status.update(bridge.run()), "bridge")
    ctl_thread, ctl_errors = _run(controller.run, "controller")
    learning_thread, learning_errors = None, []
    try:
        deadline = time.monotonic() + 30
        while controller.core.meta is None and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(2.5)  # it has asked (for 2 s), and found no learning service
        assert controller.core.model is None and not controller._models
        learning_thread, learning_errors = _run(learning.run, "learning")
        bridge_thread.join(60)
    finally:
        for service in (controller, learning, bridge):
            service.stop()
        ctl_thread.join(10)
        if learning_thread is not None:
            learning_thread.join(10)
        bridge_thread.join(10)
        bridge.backend.shutdown()
    assert not bridge_errors and not ctl_errors and not learning_errors, (bridge_errors, ctl_errors, learning_errors)
    assert status["states_sent"] == periods and status["commands_applied"] == periods
    assert controller.core.model_id == box_model.model_id


def test_a_bridge_waiting_for_a_model_repeats_its_first_state_at_20_hz_not_as_fast_as_answered(box_model, hub):
    """A controller without a model answers each repeated first state at once: the bridge
    repeats it every 50 ms (a ping-pong as fast as the answers starved a loaded machine's
    learning service), and gives up with a one-line reason."""
    from motionmesh.errors import MotionMeshError
    from motionmesh.wire import CommandMessage, decode_state, encode_command
    from robot_bridge.service import WAIT_REPEAT_S

    endpoint, session = hub
    bridge = simulated_bridge(box_model, BridgeConfig(lockstep=True, duration_s=1.0, wait_for_controller_s=1.0),
                              connect=endpoint)
    command_pub = session.declare_publisher(keys.robot_command("hrp4"))
    heard = []

    def answer_without_a_model(sample):
        state = decode_state(sample.payload.to_bytes())
        heard.append(state.seq)
        command_pub.put(encode_command(CommandMessage(state.seq, state.joint_positions, hold=True)))

    session.declare_subscriber(keys.robot_state("hrp4"), answer_without_a_model)
    try:
        with pytest.raises(MotionMeshError, match="no controller with a model answered within 1 s"):
            bridge.run()
    finally:
        bridge.backend.shutdown()
    assert 2 <= len(heard) <= 1.0 / WAIT_REPEAT_S + 2 and set(heard) == {0}


def test_hostile_models_and_a_wildcard_put_leave_the_model_thread_taking_the_next_valid_model(box_model, hub,
                                                                                              tmp_path):
    """A model whose header nests past the recursion limit and one with a shape too big to exist,
    each re-sealed (a valid sha256), raised on main before anything checked them and ended the
    controller's model thread for good; a model put on a wildcard key reached the subscriber; a
    changed model re-sealed by anyone was swapped in. Now an unsigned model and one signed by a
    key the controller does not trust are refused before they are decoded, the hostile ones (here
    signed by the trusted key itself: a learning service gone bad) are refused by the decoder, each
    counted, and the valid model that follows is taken."""
    from motionmesh.model_artifact import artifact_id
    from motionmesh.signing import generate_keys, load_signer
    from motionmesh.wire import encode_json
    from tests.test_model_artifact import _resealed

    endpoint, session = hub
    trusted = load_signer(generate_keys(tmp_path / "keys", "trusted")[0])
    stranger = load_signer(generate_keys(tmp_path / "keys", "stranger")[0])

    def signed(data, by=trusted):
        return encode_json({"signature": by.sign(artifact_id(data))})

    bridge = simulated_bridge(box_model, BridgeConfig(lockstep=True, duration_s=0.1, wait_for_controller_s=60),
                              connect=endpoint)
    controller = ControllerService(ControllerConfig(start_at_s=0.0, trusted_keys=(trusted.public_hex,)),
                                   connect=endpoint)
    status = {}
    bridge_thread, bridge_errors = _run(lambda: status.update(bridge.run()), "bridge")
    ctl_thread, ctl_errors = _run(controller.run, "controller")
    key = keys.model("hrp4", "box")
    try:
        deadline = time.monotonic() + 30
        while controller._model_sub is None and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # routed
        hostile = [_resealed("[" * 100_000 + "]" * 100_000),
                   _resealed('{"arrays": [["edges", "<i8", [4611686018427387904, 0]]]}')]
        for data in hostile:
            session.put(key, data, attachment=signed(data))
            time.sleep(0.5)
        valid = box_model.to_bytes()
        session.put("motionmesh/models/hrp4/*", valid, attachment=signed(valid))  # matches our key, names no task
        session.put(key, valid)  # unsigned
        time.sleep(0.5)
        session.put(key, valid, attachment=signed(valid, by=stranger))
        time.sleep(1.0)
        assert controller.core.model is None
        session.put(key, valid, attachment=signed(valid))
        bridge_thread.join(60)
    finally:
        controller.stop()
        bridge.stop()
        ctl_thread.join(10)
        bridge_thread.join(10)
        bridge.backend.shutdown()
    assert not bridge_errors and not ctl_errors, (bridge_errors, ctl_errors)
    assert controller.core.model_id == box_model.model_id and status["commands_applied"] == 20
    assert controller.faults["foreign_keys"] == 1
    assert controller.faults["models_unsigned"] == 1 and controller.faults["models_untrusted"] == 1
    assert controller.faults["models_refused"] == 4  # the two hostile ones, the unsigned, the stranger's


def test_a_forged_meta_or_model_answer_beside_the_real_one_is_passed_over(box_model, hub, tmp_path):
    """A peer answering the bridge's meta query (a robot of other joints) and the learning
    service's newest-model query beside the real services: on main the asker took the first
    answer, perhaps the forger's (Zenoh merged them per key). Now only an answer from a session
    holding the service's liveliness token counts."""
    from learning.model_store import ModelStore
    from learning.service import LearningConfig, LearningService
    from motionmesh.wire import encode_json
    from motionmesh.wire.queries import ask_for_newest_model, query_json, wait_for_meta

    endpoint, session = hub
    bridge = simulated_bridge(box_model, BridgeConfig(lockstep=True, duration_s=30.0), connect=endpoint)
    ModelStore(tmp_path / "store").add(box_model)
    learning = LearningService(LearningConfig(store=str(tmp_path / "store")), connect=endpoint)
    forger = open_session(connect=endpoint)
    forged_meta = encode_json({**bridge.meta(), "joint_names": ["NOSE"]})
    forger.declare_queryable(keys.robot_meta("hrp4"), lambda q: q.reply(q.key_expr, forged_meta))
    forger.declare_queryable(keys.model_latest("hrp4", "box"), lambda q: q.reply(q.key_expr, b"forged"))
    bridge_thread, bridge_errors = _run(bridge.run, "bridge")
    learning_thread, learning_errors = _run(learning.run, "learning")
    asker = open_session(connect=endpoint)
    try:
        stop = threading.Event()
        for _ in range(5):  # whoever answers first, every time
            meta = wait_for_meta(asker, "hrp4", 30.0, stop)
            assert meta["joint_names"] == list(bridge.robot.joint_names)
        assert query_json(asker, keys.robot_meta("hrp4"), service="learning") is None  # nobody of that service
        heard = []
        deadline = time.monotonic() + 20
        while not heard and time.monotonic() < deadline:
            ask_for_newest_model(asker, "hrp4", "box", heard.append)
            time.sleep(1.0)
        time.sleep(1.0)
        assert heard and all(data == box_model.to_bytes() for data in heard)  # never the forger's b"forged"
    finally:
        for service in (bridge, learning):
            service.stop()
        bridge_thread.join(10)
        learning_thread.join(10)
        bridge.backend.shutdown()
        asker.close()
        forger.close()
    assert not bridge_errors and not learning_errors, (bridge_errors, learning_errors)


def test_a_model_announced_but_lost_on_the_way_is_asked_for_again(box_model, hub, tmp_path):
    """The learning service announces each model it published (its job's ``done``, with the id):
    a controller running an older one that did not receive the new one (the put lost on a busy
    link) asks for the newest again, and runs it. On main it never asked again once it had a model."""
    from dataclasses import replace

    from learning.model_store import ModelStore
    from learning.service import LearningConfig, LearningService
    from motionmesh.signing import generate_keys
    from motionmesh.wire import encode_json

    endpoint, session = hub
    private, public = generate_keys(tmp_path / "keys")
    store = ModelStore(tmp_path / "store")
    store.add(box_model)
    newer = replace(box_model, metadata={**box_model.metadata, "note": "learned again"})
    learning = LearningService(LearningConfig(store=str(tmp_path / "store"), sign_key=str(private)), connect=endpoint)
    bridge = simulated_bridge(box_model, BridgeConfig(), connect=endpoint)  # paced: ticks until stopped
    controller = ControllerService(ControllerConfig(trusted_keys=(str(public),)), connect=endpoint)
    threads = [_run(service.run, name) for service, name in ((learning, "learning"), (bridge, "bridge"),
                                                               (controller, "controller"))]
    try:
        deadline = time.monotonic() + 30
        while controller.core.model_id != box_model.model_id and time.monotonic() < deadline:
            time.sleep(0.05)
        assert controller.core.model_id == box_model.model_id
        time.sleep(1.5)
        store.add(newer)  # learned, but its put never reached the controller
        announcer = session.declare_publisher(keys.learning_progress())
        deadline = time.monotonic() + 20
        while controller.core.model_id != newer.model_id and time.monotonic() < deadline:
            announcer.put(encode_json({"job": "j", "state": "done", "model_id": newer.model_id,
                                       "robot": "hrp4", "task": "box", "version": 2}))
            time.sleep(0.5)
    finally:
        for service in (controller, bridge, learning):
            service.stop()
        for thread, _ in threads:
            thread.join(10)
        bridge.backend.shutdown()
    assert all(not errors for _, errors in threads), [errors for _, errors in threads]
    assert controller.core.model_id == newer.model_id, (controller.faults, controller.error)
    assert controller.faults["models_asked_again"] >= 1
