"""The ros2 backend against a stand-in ros2_control robot in another process (``motionmesh
ros2-peer``: rosbags' encoder and zenoh's own serializer, not the bridge's), in both wire modes:
states read by name, commands in the controller's joint order with the joints the model does not
drive held, rmw_zenoh's attachment, and the safety around it (missing joints and a robot that
is not there refused before any command, a dry run that sends nothing, a silent robot held)."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from motionmesh.wire.session import free_endpoint
from robot_bridge.ros2_backend import Ros2Backend, Ros2Config, Ros2RobotError

MODES = ("rmw_zenoh", "zenoh_bridge")


class Peer:
    """``motionmesh ros2-peer`` in its own process; :meth:`stop` returns what it saw."""

    def __init__(self, tmp_path, mode, *flags):
        self.endpoint = free_endpoint()
        self.out = tmp_path / f"peer-{mode}-{time.monotonic_ns()}.json"
        self.process = subprocess.Popen(
            [sys.executable, "-m", "motionmesh", "ros2-peer", "--mode", mode, "--listen", self.endpoint,
             "--out", str(self.out), *flags], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        said = self.process.stdout.readline()  # it listens once it has said so
        assert said.startswith("ros2-peer:"), said

    def stop(self, by_itself: bool = False) -> dict:
        """What it saw: once it ended ``by_itself`` (its --duration), else once asked to stop."""
        if not by_itself and self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        assert self.process.wait(timeout=20) == 0, self.process.stdout.read()
        return json.loads(self.out.read_text())


@pytest.fixture()
def peers(tmp_path):
    started = []

    def start(mode, *flags):
        started.append(Peer(tmp_path, mode, *flags))
        return started[-1]

    yield start
    for peer in started:
        if peer.process.poll() is None:
            peer.process.kill()
            peer.process.wait()


def _backend(robot, peer, mode, **config):
    """The backend against ``peer``; silence trips after 2 s (a loaded machine's stall is no
    silent robot) unless a test sets ``state_timeout_s``."""
    # (a --lockstep peer's clock runs faster than the wall's: the velocity clamp takes its stamps)
    config = {"connect_timeout_s": 10.0, "state_timeout_s": 2.0, "velocity_clock": "stamps", **config}
    return Ros2Backend(robot, Ros2Config(mode=mode, connect=peer.endpoint, **config))


@pytest.mark.parametrize("mode", MODES)
def test_states_are_read_by_name_and_commands_go_in_the_controllers_order(mode, peers, robot):
    order = ("R_FINGER",) + tuple(robot.joint_names)[::-1]  # the peer's ForwardCommandController joints
    peer = peers(mode, "--lockstep", "--extra-joint", "R_FINGER=0.3", "--command-joints", ",".join(order))
    backend = _backend(robot, peer, mode, command_joints=order, velocity_scale=1.0)
    with backend:
        state = backend.read()
        # the peer reports its joints sorted by name: read by name they are half-sitting, model order
        np.testing.assert_allclose(state.joint_positions, robot.half_sitting, atol=1e-12)
        chest = robot.joint_names.index("CHEST_Y")
        for k in range(50):
            state = backend.read()
            target = np.array(robot.half_sitting, dtype=float)
            target[chest] += 0.002 * (k + 1)
            assert backend.write(target, state.seq)
            backend.step()
        assert backend.read().seq == 50
    seen = peer.stop()
    assert seen["command_joints"] == list(order)
    assert seen["commands_received"] == 50 and seen["commands_without_attachment"] == 0
    assert seen["commands_wrong_length"] == 0 and seen["beyond_position_limits"] == 0
    final = dict(zip(seen["command_joints"], seen["final_positions"]))
    half_sitting = dict(zip(robot.joint_names, robot.half_sitting))
    assert final["CHEST_Y"] == pytest.approx(half_sitting["CHEST_Y"] + 0.1, abs=1e-9)  # 50 x 2 mrad, ideal servos
    assert final["R_HIP_P"] == pytest.approx(half_sitting["R_HIP_P"], abs=1e-12)
    finger = seen["command_joints"].index("R_FINGER")
    assert seen["commanded_min"][finger] == seen["commanded_max"][finger] == pytest.approx(0.3)  # held as measured
    if mode == "rmw_zenoh":  # the attachment rmw_zenoh's subscribers require, its sequence counting up
        assert seen["attachment_seqs_increasing"] is True
    assert backend.status()["commands_sent"] == 50


def test_a_model_joint_the_robot_lacks_is_refused_before_any_command(peers, robot):
    peer = peers("rmw_zenoh", "--omit", "NECK_Y")
    backend = _backend(robot, peer, "rmw_zenoh")
    with pytest.raises(Ros2RobotError, match="does not report 1 of the model's joints \\(NECK_Y\\).*joint_names"):
        backend.configure()
    assert peer.stop()["commands_received"] == 0


def test_joints_named_otherwise_on_the_robot_are_mapped_by_config(peers, robot, tmp_path):
    """The peer's NECK_Y is missing; the robot calls it HEAD_YAW (an extra joint): mapped, it runs."""
    peer = peers("zenoh_bridge", "--omit", "NECK_Y", "--extra-joint", "HEAD_YAW=0.2", "--lockstep")
    order = tuple(n for n in robot.joint_names if n != "NECK_Y") + ("HEAD_YAW",)
    backend = _backend(robot, peer, "zenoh_bridge", joint_names={"NECK_Y": "HEAD_YAW"}, command_joints=order)
    neck = robot.joint_names.index("NECK_Y")
    with backend:
        state = backend.read()
        assert state.joint_positions[neck] == pytest.approx(0.2)
        target = state.joint_positions.copy()
        target[neck] += 0.001
        assert backend.write(target, state.seq)
        deadline = time.monotonic() + 10  # until the robot's HEAD_YAW moves: the command reached it
        while backend.read().joint_positions[neck] < 0.2005 and time.monotonic() < deadline:
            backend.step()
        assert backend.read().joint_positions[neck] == pytest.approx(0.201, abs=2e-4)
    seen = peer.stop()
    assert seen["commands_received"] >= 1
    head_yaw = seen["command_joints"].index("HEAD_YAW")
    assert seen["commanded_max"][head_yaw] == pytest.approx(0.201)  # NECK_Y's target, on HEAD_YAW


def test_a_robot_that_is_not_there_is_a_clear_error(robot):
    backend = Ros2Backend(robot, Ros2Config(connect=free_endpoint(), connect_timeout_s=0.5))
    with pytest.raises(Ros2RobotError, match="no sensor_msgs/msg/JointState on '0/joint_states/sensor_msgs::msg"):
        backend.configure()


def test_a_dry_run_judges_every_command_and_sends_none(peers, robot):
    peer = peers("rmw_zenoh")  # at 200 Hz, as a robot
    with _backend(robot, peer, "rmw_zenoh", dry_run=True) as backend:
        for _ in range(40):
            state = backend.read()
            target = state.joint_positions + 0.5  # far too fast: clamped, counted
            backend.write(target, state.seq)
            backend.step()
        status = backend.status()
    assert status["commands_withheld"] == 40 and status["commands_sent"] == 0
    assert backend.safety.counts["velocity_limit"] == 40
    seen = peer.stop()
    assert seen["commands_received"] == 0 and seen["states_published"] > 40


def test_a_robot_that_falls_silent_trips_a_hold_with_its_reason(peers, robot):
    peer = peers("zenoh_bridge", "--duration", "1.0")  # publishes for a second, then is gone
    with _backend(robot, peer, "zenoh_bridge", state_timeout_s=0.1) as backend:
        deadline = time.monotonic() + 10
        while backend.fault is None and time.monotonic() < deadline:
            state = backend.read()
            backend.write(state.joint_positions, state.seq)
            backend.step()
        assert backend.fault.startswith("robot_silent: no sensor_msgs/msg/JointState for 0.1 s")
        assert backend.safety.mode == "stopped" and backend.safety.counts["robot_silent"] == 1
        state = backend.read()
        assert not backend.write(state.joint_positions, state.seq)  # held until reset
    peer.stop(by_itself=True)


def test_a_joint_the_robot_stops_reporting_trips_a_hold_with_its_name(peers, robot):
    peer = peers("zenoh_bridge", "--drop", "R_WRIST_Y", "--drop-at", "0.5")
    with _backend(robot, peer, "zenoh_bridge") as backend:
        deadline = time.monotonic() + 10
        answered = 0
        while backend.fault is None and time.monotonic() < deadline:
            state = backend.read()
            answered += backend.write(state.joint_positions, state.seq)
            backend.step()
        assert answered > 10  # it ran before the encoder went
        assert backend.fault == f"joints_missing: the robot stopped reporting R_WRIST_Y after state {state.seq}"
        assert backend.safety.mode == "stopped"
        state = backend.read()
        assert not backend.write(state.joint_positions, state.seq)  # held: the last full state stays the measure
        backend.step()  # and the loop goes on (the bridge keeps publishing its held state)
    seen = peer.stop()
    assert seen["commands_received"] >= answered


def test_the_velocity_scale_slows_a_step_as_a_whole(robot):
    """A quarter of the limits, the step scaled as one: its direction (the legs' coordination) kept."""
    from robot_bridge.safety import SafetyFilter

    safety = SafetyFilter(robot, 0.005, velocity_scale=0.25, uniform_velocity_clamp=True, acceleration_limit=False)
    safety.reset(posture=robot.half_sitting)
    step = np.linspace(-1.0, 1.0, len(robot.joint_names)) * robot.velocity_limit * 0.005  # the limits' own
    verdict = safety.check(robot.half_sitting + step, None)
    moved = verdict.target - np.clip(robot.half_sitting, safety.soft_lower, safety.soft_upper)
    np.testing.assert_allclose(moved, step * 0.25, atol=1e-12)
    assert verdict.reasons == ("velocity_limit",)
    # and from standstill the acceleration bound scales it as a whole too: the same direction
    ramped = SafetyFilter(robot, 0.005, velocity_scale=0.25, uniform_velocity_clamp=True)
    ramped.reset(posture=robot.half_sitting)
    verdict = ramped.check(robot.half_sitting + step, None)
    moved = verdict.target - np.clip(robot.half_sitting, ramped.soft_lower, ramped.soft_upper)
    assert set(verdict.reasons) == {"velocity_limit", "acceleration_limit"}
    np.testing.assert_allclose(moved / np.abs(moved).max(), step / np.abs(step).max(), atol=1e-9)
    assert np.all(np.abs(moved) <= robot.acceleration_limit * 0.005 ** 2 + 1e-9)


def test_an_imu_turns_the_tilt_trip_on(peers, robot):
    """With the IMU's topic configured the base's orientation is measured: the peer's IMU pitching
    30 degrees tips the soles with it and trips sole_tilt (without one the tilt trips are off,
    said by base_pose False)."""
    from robot_bridge.safety import StateWatch, TripLimits

    peer = peers("rmw_zenoh", "--imu-topic", "/imu", "--tilt-at", "3.0")
    with _backend(robot, peer, "rmw_zenoh", imu_topic="/imu") as backend:
        assert backend.description().base_pose
        watch = StateWatch(robot, backend.safety, TripLimits(), base_pose=True)
        first = backend.read()
        np.testing.assert_allclose(first.base_quaternion_xyzw, [0, 0, 0, 1], atol=1e-12)
        deadline = time.monotonic() + 10
        while watch.tripped is None and time.monotonic() < deadline:
            state = backend.read()
            watch.observe(state)
            backend.write(state.joint_positions, state.seq)
            backend.step()
        assert watch.tripped == "sole_tilt: 30 degrees"
        assert state.seq > 100  # upright at first
    peer.stop()
    without = Ros2Backend(robot, Ros2Config())
    assert not without.description().base_pose


def test_odometry_gives_the_base_pose(peers, robot):
    peer = peers("zenoh_bridge", "--odometry-topic", "/odom")
    with _backend(robot, peer, "zenoh_bridge", odometry_topic="/odom") as backend:
        state = backend.read()
        assert backend.description().base_pose
        np.testing.assert_allclose(state.base_position, [0.0, 0.0, 0.75])
        np.testing.assert_allclose(state.base_quaternion_xyzw, [0.0, 0.0, 0.0, 1.0])
    peer.stop()
    peer = peers("zenoh_bridge")  # configured, but the robot publishes none: refused at start
    with pytest.raises(Ros2RobotError, match="no nav_msgs/msg/Odometry on /odom within 5 s"):
        Ros2Backend(robot, Ros2Config(mode="zenoh_bridge", connect=peer.endpoint, odometry_topic="/odom",
                                      connect_timeout_s=5.0)).configure()
    peer.stop()


def test_a_trackers_pose_places_the_box(peers, robot):
    half = np.array([0.1, 0.15, 0.1])
    peer = peers("rmw_zenoh", "--object-pose-topic", "/box_pose")
    backend = Ros2Backend(robot, Ros2Config(connect=peer.endpoint, object_pose_topic="/box_pose", connect_timeout_s=10),
                          objects={"box": np.zeros((8, 3))}, object_poses={"box": ([0.3, 0.0, 0.8], [0, 0, 0, 1])},
                          object_half_extents={"box": half})
    with backend:
        state = backend.read()
        np.testing.assert_allclose(state.object_poses["box"][0], [0.35, -0.2, 0.85])  # the tracker's, not the scene's
        assert state.objects_held is False  # the palms hang far from it
    peer.stop()


def test_the_bridge_service_holds_a_silent_robot_says_why_and_still_stops(peers, robot, box_model):
    """The bridge's own loop over the ros2 backend (robot-paced): once the robot falls silent the
    loop keeps waiting one state_timeout_s at a time, its status names the trip, and it stops when
    asked instead of waiting forever."""
    import threading

    from motionmesh.wire import decode_json, keys
    from motionmesh.wire.session import open_session
    from robot_bridge.service import BridgeConfig, robot_bridge

    peer = peers("zenoh_bridge", "--duration", "2.0")
    endpoint = free_endpoint()
    hub = open_session(connect="", listen=endpoint)
    try:
        statuses = []
        hub.declare_subscriber(keys.robot_status("hrp4"), lambda s: statuses.append(decode_json(s.payload.to_bytes())))
        config = BridgeConfig(backend="ros2", ros2=Ros2Config(mode="zenoh_bridge", connect=peer.endpoint,
                                                              connect_timeout_s=10.0))
        bridge = robot_bridge(box_model, config, connect=endpoint)
        final = {}
        thread = threading.Thread(target=lambda: final.update(bridge.run()), daemon=True)
        try:
            thread.start()
            deadline = time.monotonic() + 15
            while time.monotonic() < deadline and bridge.backend.fault is None:
                time.sleep(0.05)
            silent_since = bridge.status()["robot_side"]["robot_silent"]
            time.sleep(1.0)
            assert bridge.status()["robot_side"]["robot_silent"] >= silent_since + 3  # still waiting, 0.1 s at a time
            time.sleep(0.3)  # a few statuses (10 a second) while silent
            assert any((s.get("tripped") or "").startswith("robot_silent") for s in statuses)
        finally:
            bridge.stop()
            thread.join(5)
            bridge.backend.shutdown()  # its Zenoh session's threads would keep the process alive
        assert not thread.is_alive()
        assert final["tripped"].startswith("robot_silent: no sensor_msgs/msg/JointState for 0.1 s"), final["tripped"]
        # (how many states it published before the robot went depends on the machine's load)
        assert final["mode"] == "stopped" and final["states_sent"] >= 1 and final["commands_applied"] == 0
        peer.stop(by_itself=True)
    finally:
        hub.close()


def test_a_flood_of_joint_states_does_not_let_the_robot_move_faster(peers, robot):
    """Each JointState is a period: a robot (or a peer beside it) publishing ten times too fast
    multiplied the velocity clamp's allowance on main. The clamp now counts wall time."""
    peer = peers("rmw_zenoh", "--rate", "2000")
    backend = _backend(robot, peer, "rmw_zenoh", velocity_clock="wall", velocity_scale=0.25)
    chest = robot.joint_names.index("CHEST_Y")
    with backend:
        start = backend.read()
        began, periods = time.monotonic(), 0
        while time.monotonic() - began < 1.0:
            state = backend.read()
            target = state.joint_positions.copy()
            target[chest] = robot.upper[chest]  # as far as it goes, every period
            backend.write(target, state.seq)
            backend.step()
            periods += 1
        elapsed = time.monotonic() - began
        moved = backend.read().joint_positions[chest] - start.joint_positions[chest]
    peer.stop()
    allowed = 0.25 * robot.velocity_limit[chest] * elapsed
    # the states did come faster than the period (2 kHz asked; a loaded machine gives less)
    assert periods > 1.2 * elapsed / 0.005
    assert moved <= allowed * 1.1 + 0.25 * robot.velocity_limit[chest] * 0.005, (moved, allowed)


def test_joint_states_without_rmw_zenohs_attachment_are_dropped(robot):
    """On main they were taken (and counted): a peer beside the robot could feed the bridge."""
    from types import SimpleNamespace

    import zenoh

    backend = Ros2Backend(robot, Ros2Config())
    for attachment in (None, zenoh.ZBytes(b"short")):
        backend._on_joint_state(SimpleNamespace(attachment=attachment, payload=zenoh.ZBytes(b"")))
    assert backend._newest.missing_attachment == 2 and backend._newest.count == 0 and backend._newest.malformed == 0
