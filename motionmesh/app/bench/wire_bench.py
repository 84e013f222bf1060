"""The wire's round trip on loopback: state -> command through the controller service.

Three measurements, side by side in one run, each a robot-side peer that publishes a state
and waits for the command echoing its seq (as the bridge does), all on one endpoint held by a
hub session (``up``'s supervisor):

* ``zenoh_floor_ms``: a bare Zenoh ping-pong of the same payloads (a subscriber that answers a
  command-sized payload from its callback): what Zenoh itself costs;
* ``zenoh_roundtrip_ms``: through the controller service's real loop (its ring, the state's
  decoding, the command's encoding and publishing), its compute left out (a core that answers
  without solving);
* ``zenoh_full_roundtrip_ms``: through the real tick on the box model.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from motionmesh.realtime import percentiles_ms
from motionmesh.wire import (CommandMessage, StateMessage, WireError, decode_command, encode_command, encode_json,
                             encode_state, keys)
from motionmesh.wire.session import free_endpoint, open_session

ROBOT = "bench"



class _RobotPeer:
    """Publishes states, waits for the command answering each (the bridge's side)."""

    def __init__(self, session, states: list[bytes], meta: dict | None = None):
        self.session, self.states = session, states
        self._pub = session.declare_publisher(keys.robot_state(ROBOT), express=True)
        self._answered = threading.Event()
        self._want = -1
        self._sub = session.declare_subscriber(keys.robot_command(ROBOT), self._on_command)
        self._meta = None
        self._next = 0  # seq keeps counting across calls, as a robot's does
        if meta is not None:
            self._meta = session.declare_queryable(keys.robot_meta(ROBOT),
                                                   lambda q: q.reply(q.key_expr, encode_json(meta)))
            # a bridge's token, as a bridge holds: a controller takes the meta only from its holder
            self._token = session.liveliness().declare_token(keys.alive("bridge", f"{ROBOT}-{session.info.zid()}"))

    def _on_command(self, sample) -> None:
        data = sample.payload.to_bytes()
        seq = int.from_bytes(data[16:24], "little")  # the command's seq (docs/wire.md)
        if seq == self._want:
            self._answered.set()

    def roundtrips(self, count: int, timeout_s: float = 1.0) -> list[float]:
        times = []
        for _ in range(count):
            state = self.states[self._next]
            self._next += 1
            seq = int.from_bytes(state[16:24], "little")
            self._answered.clear()
            self._want = seq
            start = time.perf_counter()
            self._pub.put(state)
            if self._answered.wait(timeout_s):
                times.append(time.perf_counter() - start)
        return times

    def close(self) -> None:
        for entity in (self._sub, self._meta):
            if entity is not None:
                entity.undeclare()


def _states(n_joints: int, count: int, joints=None, base=None, quat=None, box=None) -> list[bytes]:
    joints = np.zeros(n_joints) if joints is None else joints
    return [encode_state(StateMessage(seq, seq * 0.005, joints, np.zeros(n_joints),
                                      np.zeros(3) if base is None else base,
                                      np.array([0, 0, 0, 1.0]) if quat is None else quat,
                                      np.zeros((1, 7)) if box is None else box, False))
            for seq in range(count)]


def floor(count: int, n_joints: int = 34, timeout_s: float = 1.0) -> dict:
    """A bare Zenoh ping-pong of a state and a command-sized answer (a state unanswered within
    ``timeout_s`` is left out of the figures)."""
    endpoint = free_endpoint()
    hub = open_session(connect="", listen=endpoint)
    robot, echo = open_session(connect=endpoint), open_session(connect=endpoint)
    try:
        answer = echo.declare_publisher(keys.robot_command(ROBOT), express=True)
        template = bytearray(encode_command(CommandMessage(0, np.zeros(n_joints))))

        def on_state(sample):
            data = sample.payload.to_bytes()
            template[16:24] = data[16:24]  # echo the seq
            answer.put(bytes(template))

        sub = echo.declare_subscriber(keys.robot_state(ROBOT), on_state)
        peer = _RobotPeer(robot, _states(n_joints, count + 100))
        time.sleep(0.5)
        peer.roundtrips(100)  # warm up the links
        times = peer.roundtrips(count, timeout_s)
        sub.undeclare()
        peer.close()
        return percentiles_ms(times)
    finally:
        for session in (robot, echo, hub):
            session.close()


def _standing_scene(model):
    """(robot, kinematics, half-sitting configuration, the bridge's meta, object poses) of
    ``model``'s robot standing at half-sitting, its box (if any) where the motion's first frame
    puts it; HRP-4 without objects for no model."""
    from motionmesh.kinematics import RobotKinematics
    from motionmesh.robots.registry import half_sitting_configuration, load_robot
    from robot_bridge.scene import BOX_CORNER_OFFSETS, box_pose_from_corners

    robot = load_robot("hrp4" if model is None else model.robot)
    kin = RobotKinematics(robot, ())
    q = half_sitting_configuration(robot, kin.model)
    meta = {"robot": robot.name, "joint_names": list(robot.joint_names), "objects": []}
    box = np.zeros((0, 7))
    if model is not None and model.object_trajectory is not None:
        centre, quat = box_pose_from_corners(model.object_trajectory[0], level=False)
        box = np.concatenate([centre, quat])[None]
        meta["objects"] = [{"name": "box", "points": BOX_CORNER_OFFSETS.tolist()}]
    return robot, kin, q, meta, box


def through_controller(count: int, model=None, workdir=None, timeout_s: float = 1.0) -> dict:
    """Through the controller service's loop; ``model`` None: its compute left out (a core
    that answers each state with its measured posture), else the real tick on ``model``
    (written to ``workdir`` for the service to load); ``timeout_s`` as in :func:`floor`."""
    import tempfile
    from pathlib import Path

    from controller.config import ControllerConfig
    from controller.core import ControllerCore, TickRecord
    from controller.service import ControllerService
    from motionmesh.model_artifact import save_model

    robot, kin, q, meta, box = _standing_scene(model)

    class EchoCore(ControllerCore):
        """The service's loop without the solve."""

        def tick(self, state):
            return (CommandMessage(state.seq, state.joint_positions, "", False),
                    TickRecord(state.seq, state.time_s, "idle", 0.0, float("nan"), 0.0, (0, 0), "hold", "", ""))

    config = ControllerConfig(name="bench", robot=ROBOT, task="box" if model is None else model.scenario,
                              start_at_s=0.0)
    model_path = None
    if model is not None:
        model_path = Path(workdir or tempfile.mkdtemp()) / "bench-model.mmm"
        save_model(model, model_path)
    endpoint = free_endpoint()
    hub = open_session(connect="", listen=endpoint)
    robot_session = open_session(connect=endpoint)
    peer = _RobotPeer(robot_session, _states(len(robot.joint_names), count + 200, kin.joint_angles(q), q[:3], q[3:7],
                                             box), meta)
    service = ControllerService(config, model_path=model_path, connect=endpoint,
                                core=EchoCore(config) if model is None else ControllerCore(config))
    thread = threading.Thread(target=service.run, daemon=True)
    thread.start()
    try:
        time.sleep(1.0)
        peer.roundtrips(200)  # the model is in, the links warm
        return percentiles_ms(peer.roundtrips(count, timeout_s))
    finally:
        service.stop()
        thread.join(5)
        peer.close()
        robot_session.close()
        hub.close()


#: The round trip's legs, each between two stamps of a state's way (the peer's send, the
#: controller's stage stamps, the peer's receive of the command), all on CLOCK_MONOTONIC, which
#: ``time.perf_counter_ns`` reads on Linux in every process alike.
LEGS = ("zenoh_in", "decode", "tick", "encode", "put", "zenoh_out")


def controller_process(count: int, model, workdir=None, period_s: float = 0.005, timeout_s: float = 60.0) -> dict:
    """The round trip through the controller service run as ``motionmesh controller`` in its own
    process (as ``up`` runs it) on ``model``, a state every ``period_s`` as the paced bridge sends
    them, each holding the newest command's joints (a kinematic robot): the round trip's
    percentiles, each leg's (:data:`LEGS`, from the controller's stage stamps in its telemetry,
    joined with the peer's own by seq) and, beside them, the same states' tick alone (``tick``). A state unanswered before the next is sent is ``unanswered``."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from motionmesh.model_artifact import save_model
    from motionmesh.realtime import PeriodicClock
    from motionmesh.wire import decode_json

    robot, kin, q, meta, box = _standing_scene(model)
    warm = 400  # the settle and the compiled loops' first calls, left out
    n = len(robot.joint_names)
    # a kinematic robot: each state holds the newest command's joints, as a position-controlled
    # robot reaches them within a period (a robot left standing while the motion ran made every
    # tick chase it: 1.96 ms p50 against 0.65 for the tick bench's, in one process)
    joints = [kin.joint_angles(q)]

    def state(seq: int) -> bytes:
        return encode_state(StateMessage(seq, seq * period_s, joints[0], np.zeros(n), q[:3], q[3:7], box, False))

    model_path = save_model(model, Path(workdir or tempfile.mkdtemp()) / "bench-model.mmm")
    endpoint = free_endpoint()
    hub = open_session(connect="", listen=endpoint)
    session = open_session(connect=endpoint)
    sent, received, stamps = {}, {}, {}

    def on_command(sample):
        now = time.perf_counter_ns()
        data = sample.payload.to_bytes()
        seq = int.from_bytes(data[16:24], "little")  # the command's seq (docs/wire.md)
        received.setdefault(seq, now)
        try:
            joints[0] = decode_command(data, n).joint_positions
        except WireError:  # the bench's own controller: not expected
            pass

    def on_telemetry(sample):
        try:
            for row in decode_json(sample.payload.to_bytes(), "telemetry").get("stamps", []):
                stamps[int(row[0])] = row
        except Exception:  # noqa: BLE001 - the bench's own peer: a bad message is the controller's, not counted
            pass

    entities = [session.declare_subscriber(keys.robot_command(robot.name), on_command),
                session.declare_subscriber(keys.controller_telemetry("bench"), on_telemetry),
                session.declare_queryable(keys.robot_meta(robot.name), lambda query: query.reply(query.key_expr,
                                                                                                  encode_json(meta)))]
    token = session.liveliness().declare_token(keys.alive("bridge", f"{robot.name}-{session.info.zid()}"))
    publisher = session.declare_publisher(keys.robot_state(robot.name), express=True)
    process = subprocess.Popen([sys.executable, "-m", "motionmesh", "controller", "--name", "bench", "--robot", robot.name,
                                "--scenario", model.scenario, "--model", str(model_path), "--start-at", "0",
                                "--connect", endpoint], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + timeout_s
        while 0 not in received:  # up: it answers the first state
            if process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the controller did not answer: {process.stderr.read().decode()[-300:] if process.poll() is not None else 'timeout'}")
            publisher.put(state(0))
            time.sleep(0.05)
        received.clear()
        clock = PeriodicClock(period_s)
        for seq in range(warm + count):
            payload = state(seq)
            clock.wait()
            sent[seq] = time.perf_counter_ns()
            publisher.put(payload)
        time.sleep(0.5)  # the last commands and telemetry
    finally:
        process.terminate()
        try:
            process.wait(15)
        except subprocess.TimeoutExpired:
            process.kill()
        token.undeclare()
        for entity in (*entities, publisher):
            entity.undeclare()
        session.close()
        hub.close()
    measured = range(warm, warm + count)
    # answered within its period, as the paced bridge applies it at the next boundary
    answered = [seq for seq in measured if seq in received and received[seq] - sent[seq] < period_s * 1e9]
    joined = [seq for seq in answered if seq in stamps]
    legs = {}
    for leg, (start, end) in zip(LEGS, ((None, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, None))):
        legs[leg] = percentiles_ms([((received[s] if end is None else stamps[s][end])
                                     - (sent[s] if start is None else stamps[s][start])) * 1e-9 for s in joined])
    return {"roundtrip": percentiles_ms([(received[s] - sent[s]) * 1e-9 for s in answered]),
            "tick": legs["tick"], "legs": legs, "states": count, "unanswered": count - len(answered),
            "joined": len(joined)}
