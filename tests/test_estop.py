"""The latched estop (issue 24, part 2): an estop wins over a reset of the same period; a reset is
the operator's query, answered with the bridge's new mode; after it the robot holds, and the
motion goes on only on ``motion resume``, rejoined from the measured posture without a lurch;
``motionmesh estop`` and ``reset`` wait for the bridge's word."""

import time

import numpy as np
import pytest

from controller.core import ControllerConfig, ControllerCore
from controller.service import ControllerService
from controller.solve_ik import lockstep_clock
from motionmesh.model_artifact import save_model
from motionmesh.wire import decode_json, decode_state, keys
from motionmesh.wire.queries import query_json
from motionmesh.wire.session import free_endpoint, open_session
from robot_bridge.service import BridgeConfig, BridgeService, ResetRequest, simulated_bridge
from tests.test_services import _run


@pytest.fixture()
def kinematic_bridge(robot):
    from motionmesh.robots.registry import build_pinocchio_model, half_sitting_configuration
    from robot_bridge.kinematic_backend import KinematicBackend

    backend = KinematicBackend(robot, half_sitting_configuration(robot, build_pinocchio_model(robot)))
    backend.configure()
    backend.activate()
    yield BridgeService(backend, robot, BridgeConfig(lockstep=True))
    backend.shutdown()


def _reset_now(bridge) -> ResetRequest:
    request = ResetRequest()
    bridge._resets.append(request)
    return request


def test_an_estop_and_a_reset_of_one_period_leave_the_robot_stopped(kinematic_bridge):
    bridge = kinematic_bridge
    bridge._estops_heard += 1
    request = _reset_now(bridge)
    bridge._operator_requests()  # one period boundary takes both
    assert request.reply["ok"] is False and "estop came in the same period" in request.reply["error"]
    assert bridge.backend.safety.mode == "stopped" and bridge.counts["resets_refused"] == 1
    request = _reset_now(bridge)  # the next period's reset, alone, is taken
    bridge._operator_requests()
    assert request.reply == {"ok": True, "mode": "holding", "cleared": "estop"}
    assert bridge.counts == {**bridge.counts, "estops": 1, "resets": 1}


def test_a_reset_of_a_running_robot_is_refused(kinematic_bridge):
    bridge = kinematic_bridge
    state = bridge.backend.read()
    bridge.backend.safety.observe_state(state.seq)
    assert bridge.backend.write(state.joint_positions, state.seq)
    request = _reset_now(bridge)
    bridge._operator_requests()
    assert request.reply["ok"] is False and request.reply["error"] == "nothing to reset: the robot is running"


def test_a_reset_whose_measured_posture_is_not_finite_is_refused_and_the_bridge_goes_on(kinematic_bridge):
    bridge = kinematic_bridge
    bridge._estops_heard += 1
    bridge._operator_requests()
    bridge.backend._joints[3] = np.nan  # a sensor's NaN where the hold posture is read
    request = _reset_now(bridge)
    bridge._operator_requests()
    assert request.reply["ok"] is False and "cannot be held" in request.reply["error"]
    assert bridge.backend.safety.mode == "stopped"


def _until(condition, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_a_reset_after_a_long_estop_holds_and_the_resumed_motion_does_not_lurch(box_model, tmp_path, robot, capsys):
    """The services on real Zenoh and PyBullet, in lockstep: an estop 1 s into the box motion
    (``motionmesh estop``), held 1 s, a reset (``motionmesh reset``) and, later, ``motion
    resume``. The robot holds through the reset, nothing trips, and no measured joint speed
    reaches its limit (on main the reset let the controller drive on from where its reference
    had got to, and the robot tripped on a tilting sole)."""
    from motionmesh.app.cli import main

    endpoint = free_endpoint()
    hub = open_session(connect="", listen=endpoint)
    bridge = simulated_bridge(box_model, BridgeConfig(lockstep=True, wait_for_controller_s=60), connect=endpoint)
    core = ControllerCore(ControllerConfig(start_at_s=0.0, settle_s=0.5), clock=lockstep_clock)
    controller = ControllerService(core.config, model_path=save_model(box_model, tmp_path / "box.mmm"),
                                   connect=endpoint, core=core)
    states = []
    hub.declare_subscriber(keys.robot_state("hrp4"), lambda s: states.append(decode_state(s.payload.to_bytes())))
    ctl_thread, ctl_errors = _run(controller.run, "controller")
    status = {}
    bridge_thread, bridge_errors = _run(lambda: status.update(bridge.run()), "bridge")
    try:
        _until(lambda: bridge._seq >= 200)
        wire = ["--connect", endpoint]
        assert main(["estop", *wire]) == 0
        stopped_at = bridge._seq
        assert "hrp4 is stopped" in capsys.readouterr().out and core.robot_stopped
        _until(lambda: bridge._seq >= stopped_at + 200)  # a long estop: the old controller's reference ran on
        assert main(["reset", *wire]) == 0
        assert "left its stop (estop)" in capsys.readouterr().out
        reset_seen = bridge._seq
        _until(lambda: bridge._seq >= reset_seen + 100)
        assert core.phase == "paused"  # the robot held: the motion waits for the operator
        reply = query_json(hub, keys.controller_control("main"), {"action": "resume"})
        assert reply["ok"], reply
        resumed_at = bridge._seq
        _until(lambda: bridge._seq >= resumed_at + 500)
        bridge.stop()
        bridge_thread.join(30)
    finally:
        controller.stop()
        ctl_thread.join(10)
        hub.close()
        bridge.backend.shutdown()
    assert not bridge_errors and not ctl_errors, (bridge_errors, ctl_errors)
    assert status["tripped"] is None and status["estops"] == 1 and status["resets"] == 1
    states = sorted({s.seq: s for s in states}.values(), key=lambda s: s.seq)
    first_stopped = next(k for k, s in enumerate(states) if s.stopped)
    first_reset = next(k for k in range(first_stopped, len(states)) if not states[k].stopped)
    assert states[first_reset].seq - states[first_stopped].seq >= 200  # a long estop
    assert all(s.stopped for s in states[first_stopped:first_reset])
    # the servos reach the target held at the estop within 0.1 s (the robot was moving); then it
    # stands, through the reset too, until resume
    still = np.array([s.joint_positions for s in states[first_stopped + 40:first_reset + 100]])
    assert np.abs(still - still[0]).max() < 0.005
    reset_at = states[first_reset].seq
    speeds = np.array([np.abs(s.joint_velocities) / robot.velocity_limit for s in states if s.seq > reset_at])
    assert speeds.max() < 1.0, f"joint speed at {speeds.max():.2f} of its limit after the reset"
    assert core.phase in ("running", "done") and core.motion_time_s > 2.0  # the motion went on after resume


def test_the_box_is_put_back_between_runs_of_a_motion_on_the_simulated_robot_only(box_model, kinematic_bridge,
                                                                                   capsys):
    """``motionmesh reset --objects`` (the reset query's ``"objects"`` action) over real Zenoh: the
    simulated box, knocked 30 cm away and spinning, is back at the scene's pose and at rest, the
    robot's mode as it was. Refused while the robot touches the box, and by a robot whose objects
    are put back by hand. (A motion run again from where the last one left the box reached
    further each time: the bench's soak tripped on its fifth run.)"""
    import pybullet as p

    from motionmesh.app.cli import main

    endpoint = free_endpoint()
    hub = open_session(connect="", listen=endpoint)
    bridge = simulated_bridge(box_model, BridgeConfig(lockstep=False), connect=endpoint)
    scene = bridge.backend.scene_instance
    cid = dict(physicsClientId=scene.client_id)
    home = np.array(p.getBasePositionAndOrientation(scene.box_body, **cid)[0])
    p.resetBasePositionAndOrientation(scene.box_body, (home + [0.3, 0.0, 0.0]).tolist(), [0, 0, 0.38, 0.92], **cid)
    p.resetBaseVelocity(scene.box_body, [0.0, 0.5, 0.0], [0.0, 0.0, 3.0], **cid)
    thread, errors = _run(bridge.run, "bridge")
    try:
        _until(lambda: bridge._seq >= 20)
        mode = bridge.backend.safety.mode
        assert main(["reset", "--objects", "--connect", endpoint]) == 0
        assert "objects are back where the scene placed them" in capsys.readouterr().out
        assert bridge.counts["objects_put_back"] == 1  # answered once the loop had put it back
        position, quaternion = (np.array(v) for v in p.getBasePositionAndOrientation(scene.box_body, **cid))
        assert np.linalg.norm(position - home) < 0.01 and abs(abs(quaternion[3]) - 1.0) < 1e-3
        assert np.linalg.norm(p.getBaseVelocity(scene.box_body, **cid)[1]) < 0.1  # at rest, not spinning
        assert bridge.backend.safety.mode == mode
        scene.robot_touches_box = lambda: True  # the robot's hands on it: putting it back would pull them
        assert main(["reset", "--objects", "--connect", endpoint]) == 1
        assert "the robot touches the box" in capsys.readouterr().err
    finally:
        bridge.stop()
        thread.join(30)
        hub.close()
        bridge.backend.shutdown()
    assert not errors, errors
    request = ResetRequest("objects")  # a robot without a simulator's scene
    kinematic_bridge._resets.append(request)
    kinematic_bridge._operator_requests()
    assert request.reply["ok"] is False and request.reply["error"] == "this robot's objects are put back by hand"
    request = ResetRequest("teleport")  # no such reset: refused, not taken for a plain reset
    kinematic_bridge._resets.append(request)
    kinematic_bridge._operator_requests()
    assert request.reply["ok"] is False and "no such reset" in request.reply["error"]
    assert kinematic_bridge.counts["resets"] == 0 and kinematic_bridge.counts["resets_refused"] == 2


@pytest.mark.parametrize("payload, action", [(None, "reset"), (b"", "reset"), (b"\xff\xfe", "reset"),
                                             (b"[1, 2]", "reset"), (b'{"action": 5}', "reset"),
                                             (b"[" * 100_000, "reset"), (b'{"action": "objects"}', "objects")])
def test_a_reset_query_of_any_payload_asks_for_a_reset_or_its_action(payload, action):
    from types import SimpleNamespace

    from robot_bridge.service import _reset_action

    query_payload = None if payload is None else SimpleNamespace(to_bytes=lambda: payload)
    assert _reset_action(query_payload) == action
