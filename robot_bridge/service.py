"""``motionmesh bridge``: the robot bridge service, one backend behind the wire.

The bridge owns the clock, as a robot does. Per period:

1. read the backend's state, watch it (:class:`~robot_bridge.safety.StateWatch`) and publish
   it (``motionmesh/robot/<robot>/state``, binary);
2. paced to the wall clock (hardware in the loop, the default), as a robot runs: take the
   newest command, the answer to the last period's state (its seq), so that the controller has
   the whole period and the physics steps while it computes; in lockstep (tests, ``up
   --lockstep``) wait for the answer to this state: up to ``lockstep_wait_s`` while the
   controller answers, so that a loaded machine's pauses cannot change the run, and only the
   watchdog period after a miss, so that a dead controller cannot stall the robot;
3. hand it to the backend, whose safety filter clamps, rejects or holds it
   (:mod:`robot_bridge.safety`), step one period and (paced) sleep to the next. A state that
   got no command in time is a miss (counted); the filter holds the last target, its watchdog
   after ``watchdog_periods`` of them.

Also: the ``meta`` queryable (joint order, limits, objects with their points, obstacles, the
backend's kind and period), ``status`` at 10 Hz (mode, counters with their reasons), the
``estop`` and ``reset`` keys, and a liveliness token. Commands arrive on a Zenoh thread; the
loop takes only the newest, under a lock.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from motionmesh.errors import ConfigError, MotionMeshError
from motionmesh.config import POSTURES
from motionmesh.realtime import LatenessHistogram, PeriodicClock, raise_priority, realtime_loop
from motionmesh.wire import StateMessage, WireError, decode_command, encode_json, encode_state, keys
from motionmesh.wire.session import open_session
from robot_bridge.ros2_backend import Ros2Config
from robot_bridge.safety import RUNNING, STOPPED, TripLimits

#: While waiting for a controller with a model, the first state is published this often, s.
WAIT_REPEAT_S = 0.05
#: How often status is published, Hz.
STATUS_HZ = 10.0
#: How long a reset query waits for the loop to take it, s (a lockstep loop waiting for a silent
#: controller's command takes up to its watchdog's periods; a paced one a period).
RESET_REPLY_S = 2.0
#: Reset queries waiting for the loop at most: more are refused at once (a flood holds no thread).
RESETS_QUEUED = 4
#: The backends a bridge serves: the PyBullet simulation, or a ros2_control robot over Zenoh.
BACKENDS = ("pybullet", "ros2")
#: Why a real robot is never watched as seated: that turns its sole and COM trips off, which only
#: the simulation's seated scene (its base welded to the seat) may do.
SEATED_ROBOT_REFUSED = ("a seated robot's watch leaves its soles and COM unwatched: only the simulation's seated "
                        "scene, its base welded to the seat, runs sitting (a ros2 robot stands)")


@dataclass(frozen=True)
class BridgeConfig:
    """The ``[bridge]`` section of a service config.

    Attributes:
        robot: the robot's name on the wire and its description (``hrp4``, ``jvrc1``).
        lockstep: wait for each command instead of pacing the wall clock; for tests and ``up
            --lockstep``. The meta says so, and the controller then budgets its ticks by the
            robot's clock, which waits, instead of the wall's.
        lockstep_wait_s: in lockstep, how long a state waits for its command while the
            controller answers, s (wall time; after a miss: ``watchdog_periods``, as a robot):
            10 s outlasts a loaded machine's pauses (at the old 100 ms, a tick descheduled for 50 ms
            and more changed a box run's outcome; 1 s was seen on 2 oversubscribed cores, so 2 s
            left too little room) and still holds a dead controller's simulated robot within 10 s.
        duration_s: stop after this much robot time (None: until stopped).
        trips: what the robot measures that trips a hold (:class:`~robot_bridge.safety.TripLimits`).
        physics_step_s, solver_iterations: the simulation's step and solver iterations (None:
            the PyBullet backend's defaults).
        wait_for_controller_s: a simulation's clock may wait, this long at most, for a
            controller with a model (a command carrying a model id) before its first period, so
            that a run starts when the system is up (``up``); None: start at once, as a robot.
            On a robot the first period waits the same way (nothing is sent meanwhile).
        backend: ``pybullet`` (the simulation) or ``ros2`` (a ros2_control robot, ``[bridge.ros2]``).
        ros2: how to reach the ros2 backend's robot (:class:`~robot_bridge.ros2_backend.Ros2Config`).
        posture: ``standing``, or ``sitting``: the seated scene (the base welded on a seat, the
            legs at their seated angles), watched by the trips that apply to a seated robot (its
            joints and the base's tilt; not its soles or COM, which no longer carry it); the
            simulation's only. The meta says which, and a controller of the other posture
            refuses the robot.
    """

    robot: str = "hrp4"
    backend: str = "pybullet"
    lockstep: bool = False
    lockstep_wait_s: float = 10.0
    duration_s: float | None = None
    wait_for_controller_s: float | None = None
    trips: TripLimits = TripLimits()
    physics_step_s: float | None = None
    solver_iterations: int | None = None
    ros2: Ros2Config = field(default_factory=Ros2Config)
    posture: str = "standing"

    def __post_init__(self):
        if self.posture not in POSTURES:
            raise ConfigError(f"the bridge's posture must be one of {', '.join(POSTURES)}, got {self.posture!r}")
        if self.posture == "sitting" and self.backend == "ros2":
            raise ConfigError(SEATED_ROBOT_REFUSED)
        if self.backend not in BACKENDS:
            raise ConfigError(f"the bridge's backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        if not self.lockstep_wait_s > 0:
            raise ConfigError(f"the bridge's lockstep_wait_s must be > 0, got {self.lockstep_wait_s}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ConfigError(f"the bridge's duration_s must be > 0, got {self.duration_s}")
        if self.wait_for_controller_s is not None and not self.wait_for_controller_s >= 0:
            raise ConfigError(f"the bridge's wait_for_controller_s must be >= 0, got {self.wait_for_controller_s}")


def robot_meta(backend, robot, posture: str = "standing", lockstep: bool = False) -> dict:
    """The robot's static facts, the ``meta`` a controller configures from (docs/wire.md): its
    joints and limits, its objects with their points and its obstacles (the backend's
    :meth:`~robot_bridge.backend.RobotBackend.description`), its posture, whether its clock waits
    for each command (``lockstep``) and whether it is a kinematic robot (``kinematic``: one that
    can hold its base in place, as constraints off needs)."""
    description = backend.description()
    return {"robot": robot.name, "robot_id": robot.description_id, "backend": backend.kind,
            "period_s": backend.period_s, "posture": posture, "kinematic": backend.kind == "kinematic",
            "lockstep": lockstep, "joint_names": list(backend.joint_names),
            "lower": list(map(float, robot.lower)), "upper": list(map(float, robot.upper)),
            "velocity_limit": list(map(float, robot.velocity_limit)),
            "velocity_scale": float(backend.safety.velocity_scale),
            "objects": [{"name": name, "points": np.asarray(points, dtype=float).tolist()}
                        for name, points in description.objects.items()],
            "obstacles": [{"centre": np.asarray(c).tolist(), "half_extents": np.asarray(h).tolist(),
                           "rotation": np.asarray(r).tolist()} for c, h, r in description.obstacles]}


def state_message(state, object_names, stopped: bool = False) -> StateMessage:
    """A backend's :class:`~robot_bridge.backend.RobotState` on the wire (objects in the meta's
    order); ``stopped``: an estop or a trip holds the robot (the safety filter's mode)."""
    poses = np.array([np.concatenate(state.object_poses[name]) for name in object_names]).reshape(-1, 7)
    return StateMessage(state.seq, state.time_s, state.joint_positions, state.joint_velocities,
                        state.base_position, state.base_quaternion_xyzw, poses, state.objects_held, stopped)


def _reset_action(payload) -> str:
    """The action a reset query asks for: its JSON payload's ``action`` (``"reset"`` by default,
    and for any payload that is not a JSON object with a string ``action``)."""
    import json

    try:
        request = json.loads(payload.to_bytes()[:4096]) if payload is not None else {}
    except (ValueError, UnicodeDecodeError, RecursionError):
        return "reset"
    action = request.get("action", "reset") if isinstance(request, dict) else "reset"
    return action if isinstance(action, str) else "reset"


class ResetRequest:
    """The operator's reset, answered by the bridge's loop at a period boundary (where the estop
    is taken too, so that an estop and a reset of one period are judged together)."""

    def __init__(self, action: str = "reset"):
        self.action = action  # "reset", or "objects": the scene's objects put back (a simulator's)
        self.done = threading.Event()
        self.reply: dict | None = None
        self.withdrawn = False  # its asker gave up waiting: the loop must not apply it

    def answer(self, reply: dict) -> None:
        self.reply = reply
        self.done.set()


class BridgeService:
    """A backend served on the wire (module docstring).

    Args:
        backend: a configured and activated :class:`~robot_bridge.backend.RobotBackend`.
        robot: its :class:`~motionmesh.robots.registry.RobotDescription`.
        config: the ``[bridge]`` section.
        connect, zenoh_config: the Zenoh endpoint to join, or a Zenoh config file.
    """

    def __init__(self, backend, robot, config: BridgeConfig = BridgeConfig(), connect: str | None = None,
                 zenoh_config=None):
        self.backend, self.robot, self.config = backend, robot, config
        description = backend.description()
        self.objects = {name: np.asarray(points, dtype=float) for name, points in description.objects.items()}
        self.obstacles = list(description.obstacles)
        self.connect, self.zenoh_config = connect, zenoh_config
        from robot_bridge.safety import StateWatch

        self.watch = StateWatch(robot, backend.safety, config.trips, base_pose=description.base_pose,
                                seated=config.posture == "sitting")
        self.stop_event = threading.Event()
        self._lock = threading.Condition()
        self._seq = 0  # the newest state's seq
        self._newest = None  # the newest decoded command
        self._published = {}  # seq -> when its state went out (the newest few), for the latency
        self.latency = LatenessHistogram()  # state out -> its command in, over the whole run
        self.physics = LatenessHistogram()  # the backend's step (a period of physics), wall time
        self.publish = LatenessHistogram()  # read, watch, encode and put a state
        self.clock: PeriodicClock | None = None  # the paced loop's (its wake-up lateness)
        self.loop_worst: dict | None = None  # the latest wake-up: the state it published, and how late
        self.missed_seqs: collections.deque = collections.deque(maxlen=32)  # the newest missed states'
        self.priority: str | None = None  # the scheduling the loop got (raise_priority)
        # the estop callback counts what it heard (under a lock: Zenoh calls back on several
        # threads), the loop what it took: no estop is lost between the two
        self._estop_lock = threading.Lock()
        self._estops_heard = self._estops_taken = 0
        self._resets: collections.deque = collections.deque()
        self.counts = {"states_sent": 0, "commands_received": 0, "commands_malformed": 0, "commands_applied": 0,
                       "commands_rejected": 0, "late_commands": 0, "missed": 0, "overruns": 0,
                       "estops": 0, "resets": 0, "resets_refused": 0, "objects_put_back": 0, "foreign_keys": 0}
        self._keys = {name: getattr(keys, f"robot_{name}")(robot.name)
                      for name in ("state", "command", "meta", "estop", "reset")}

    @property
    def lockstep_clock(self) -> bool:
        """The robot's clock waits for each command: a lockstep simulation (a robot paces its own
        clock whatever the bridge waits for)."""
        return self.config.lockstep and not self.backend.paced_by_robot

    def meta(self) -> dict:
        return robot_meta(self.backend, self.robot, self.config.posture, self.lockstep_clock)

    def status(self) -> dict:
        """Mode, counters, the safety filter's counts, and over the whole run the percentiles
        of the command's latency (state out to command in) and of the paced loop's wake-up
        lateness (None in lockstep)."""
        safety = self.backend.safety
        clock = self.clock
        return {"robot": self.robot.name, "backend": self.backend.kind, "mode": safety.mode,
                "tripped": self.watch.tripped, "seq": int(self._seq),
                "time_s": float(self._seq * self.backend.period_s), **self.counts,
                "command_latency_ms": self.latency.summary_ms(),
                "loop_lateness_ms": None if clock is None or self.config.lockstep else clock.lateness.summary_ms(),
                "loop_worst": self.loop_worst, "step_ms": self.physics.summary_ms(),
                "publish_ms": self.publish.summary_ms(), "missed_seqs": list(self.missed_seqs),
                "priority": self.priority, "robot_side": self.backend.status(),
                "safety": {k: int(v) for k, v in safety.counts.items()}}

    def stop(self) -> None:
        self.stop_event.set()
        with self._lock:
            self._lock.notify_all()

    # -- Zenoh callbacks --------------------------------------------------------------------------
    def _foreign(self, key_expr, serves: str) -> bool:
        """A sample or query whose key is not exactly the one this entity serves (a wildcard, a
        prefix: it reached us by matching, not by naming us): counted, and to be dropped."""
        if str(key_expr) == self._keys[serves]:
            return False
        self.counts["foreign_keys"] += 1
        return True

    def _on_command(self, sample) -> None:
        if self._foreign(sample.key_expr, "command"):
            return
        try:
            command = decode_command(sample.payload.to_bytes(), len(self.backend.joint_names))
        except WireError:
            self.counts["commands_malformed"] += 1
            return
        sent = self._published.get(command.seq)
        if sent is not None:
            self.latency.add(time.monotonic() - sent)
        with self._lock:
            self.counts["commands_received"] += 1
            self._newest = command
            self._lock.notify_all()

    def _on_meta(self, query) -> None:
        if self._foreign(query.key_expr, "meta"):
            return
        query.reply(self._keys["meta"], encode_json(self.meta()))

    def _on_estop(self, sample) -> None:
        if self._foreign(sample.key_expr, "estop"):
            return
        with self._estop_lock:
            self._estops_heard += 1

    def _serve_resets(self, queryable) -> None:
        """The reset queryable's thread: each query waits here (not on a Zenoh thread, which
        would hold the commands back) until the loop answers it, at most :data:`RESET_REPLY_S`."""
        while not self.stop_event.is_set():
            try:
                query = queryable.try_recv()  # polled: a recv() blocked in it cannot be undeclared
            except Exception:  # undeclared: stopping
                return
            if query is None:
                self.stop_event.wait(0.01)
                continue
            try:
                if self._foreign(query.key_expr, "reset"):
                    continue
                request = ResetRequest(_reset_action(query.payload))
                with self._lock:
                    queued = len(self._resets) < RESETS_QUEUED
                    if queued:
                        self._resets.append(request)
                if not queued:
                    reply = {"ok": False, "error": "too many resets waiting: try again"}
                elif request.done.wait(RESET_REPLY_S):
                    reply = request.reply
                else:
                    with self._lock:
                        request.withdrawn = True
                    reply = request.reply if request.done.is_set() else {
                        "ok": False, "error": f"the bridge's loop did not take the reset within {RESET_REPLY_S:g} s"}
                query.reply(self._keys["reset"], encode_json({"robot": self.robot.name, **reply}))
            except Exception:  # a closing session: the asker times out
                pass
            finally:
                query.drop()

    def _operator_requests(self) -> None:
        """At a period boundary: the estop first, then the reset. An estop heard in the same
        period wins over the reset, which is refused (the operator resets again)."""
        heard = self._estops_heard
        estopped = heard != self._estops_taken
        if estopped:
            self._estops_taken = heard
            self.counts["estops"] += 1
            self.backend.estop()
        with self._lock:
            request = self._resets.popleft() if self._resets else None
            if request is not None and request.withdrawn:
                request = None
        if request is not None:
            if request.action == "objects":
                reply = self._put_objects_back()
                self.counts["objects_put_back" if reply["ok"] else "resets_refused"] += 1
            elif request.action == "reset":
                reply = self._reset(estopped)
                self.counts["resets" if reply["ok"] else "resets_refused"] += 1
            else:
                reply = {"ok": False, "mode": self.backend.safety.mode,
                         "error": f"no such reset: {request.action[:40]!r} (reset or objects)"}
                self.counts["resets_refused"] += 1
            request.answer(reply)

    def _put_objects_back(self) -> dict:
        """The scene's objects back where it placed them, between runs of a motion (a simulator's
        only, and only once the robot has let go); the robot's own mode is left as it is."""
        why_not = self.backend.put_objects_back()
        if why_not is not None:
            return {"ok": False, "mode": self.backend.safety.mode, "error": why_not}
        return {"ok": True, "mode": self.backend.safety.mode, "objects": "put back"}

    def _reset(self, estopped_now: bool) -> dict:
        """Leave a stop (estop or trip) or a hold: the robot then holds its measured posture until
        the controller's next command, which a paused controller holds too (its motion goes on
        only on ``motion resume``)."""
        safety = self.backend.safety
        if estopped_now:
            return {"ok": False, "mode": safety.mode,
                    "error": "an estop came in the same period and wins: the robot stays stopped"}
        if safety.mode == RUNNING:
            return {"ok": False, "mode": safety.mode, "error": "nothing to reset: the robot is running"}
        cleared = self.watch.tripped or ("estop" if safety.mode == STOPPED else safety.mode)
        try:
            self.backend.reset_estop()
        except ValueError as exc:  # a measured posture that is not finite cannot be held
            return {"ok": False, "mode": safety.mode, "error": f"the measured posture cannot be held ({exc})"}
        self.watch.reset()
        return {"ok": True, "mode": safety.mode, "cleared": cleared}

    # -- run ----------------------------------------------------------------------------------
    def run(self) -> dict:
        """Serve until stopped or ``duration_s``; returns the final status."""
        robot = self.robot.name
        self._seq = 0
        self.priority = raise_priority()  # before the session: Zenoh's threads inherit it
        session = open_session(self.connect, config_file=self.zenoh_config)
        try:
            self._token = session.liveliness().declare_token(keys.alive("bridge", f"{robot}-{session.info.zid()}"))
            import zenoh

            resets = session.declare_queryable(keys.robot_reset(robot), zenoh.handlers.RingChannel(RESETS_QUEUED))
            declared = [session.declare_queryable(keys.robot_meta(robot), self._on_meta),
                        session.declare_subscriber(keys.robot_command(robot), self._on_command),
                        session.declare_subscriber(keys.robot_estop(robot), self._on_estop), resets]
            self._state_pub = session.declare_publisher(keys.robot_state(robot), express=True)
            self._status_pub = session.declare_publisher(keys.robot_status(robot))
            status_thread = threading.Thread(target=self._status_loop, daemon=True)
            status_thread.start()
            threading.Thread(target=self._serve_resets, args=(resets,), daemon=True, name="resets").start()
            with realtime_loop():  # no collection in a period (the controller's tick runs the same way)
                self._loop()
            for entity in declared:
                entity.undeclare()
            self.stop_event.set()
            status_thread.join(1.0)  # its last status must not land after the final one
            self._status_pub.put(encode_json(self.status()))
            return self.status()
        finally:
            self.stop_event.set()
            session.close()

    def _wait_for_controller(self, names) -> None:
        """Publish the first state, every :data:`WAIT_REPEAT_S`, until a command with a model id
        answers it (not faster: a controller without a model answers each at once, and that
        ping-pong starved a loaded machine's learning service that it waited for)."""
        deadline = time.monotonic() + self.config.wait_for_controller_s
        while not self.stop_event.is_set():
            sent = time.monotonic()
            self._operator_requests()
            stopped = self.backend.safety.mode == STOPPED
            self._state_pub.put(encode_state(state_message(self.backend.read(), names, stopped)))  # as it stands now
            with self._lock:
                self._lock.wait(WAIT_REPEAT_S)
                command, self._newest = self._newest, None
            if command is not None and command.model_id:
                return
            if time.monotonic() > deadline:
                raise MotionMeshError(f"no controller with a model answered within {self.config.wait_for_controller_s:g} s")
            self.stop_event.wait(max(WAIT_REPEAT_S - (time.monotonic() - sent), 0.0))

    def _loop(self) -> None:
        backend, period = self.backend, self.backend.period_s
        names = list(self.objects)
        # the watch's first look builds the support polygon and loads its compiled code (0.5 s
        # once: the first paced period woke half a second late); it stands anew at the first state
        self.watch.observe(backend.read())
        self.watch.reset()
        if self.config.wait_for_controller_s is not None:
            self._wait_for_controller(names)
        limit = None if self.config.duration_s is None else int(round(self.config.duration_s / period))
        watchdog_wait = backend.safety.watchdog_periods * period
        lockstep_wait = self.config.lockstep_wait_s if self.lockstep_clock else watchdog_wait
        answering = True  # the controller answered the last state (lockstep's long wait)
        previous = None  # the state published at the last boundary (paced)
        clock = self.clock = PeriodicClock(period)
        robot_paced = backend.paced_by_robot  # a robot's states are its clock
        while not self.stop_event.is_set() and (limit is None or self.counts["states_sent"] < limit):
            if not self.config.lockstep and not robot_paced:
                clock.wait()
                self.counts["overruns"] = clock.overruns
            self._operator_requests()
            published = time.perf_counter()
            state = self._publish(names)
            self.publish.add(time.perf_counter() - published)
            if not self.config.lockstep and not robot_paced and clock.worst_wakeup == clock.wakeups:
                self.loop_worst = {"seq": int(state.seq), "ms": clock.worst_s * 1e3}
            if self.config.lockstep:  # the answer to this state drives this period
                answered = state
                wait = lockstep_wait if answering else watchdog_wait
                command = self._wait_for(state.seq, time.monotonic() + wait)
                answering = command is not None and command.seq == state.seq
            else:  # the newest answer, to the last boundary's state, drives this period
                answered = previous
                command = self._wait_for(previous.seq, 0.0) if previous is not None else None
            previous = state
            if answered is not None:
                if command is not None and command.seq == answered.seq:
                    accepted = backend.write(command.joint_positions, command.seq)
                    self.counts["commands_applied" if accepted else "commands_rejected"] += 1
                else:
                    self.counts["missed"] += 1  # that state got no command in time
                    self.missed_seqs.append(answered.seq)
                    self.counts["late_commands"] += command is not None
            stepped = time.perf_counter()
            backend.step()
            while robot_paced and backend.read().seq == state.seq and not self.stop_event.is_set():
                self.watch.note_fault(backend.fault)  # the robot fell silent: held, and said
                backend.step()
            self.physics.add(time.perf_counter() - stepped)

    def _publish(self, names):
        """Read and publish the backend's state, then watch it; returns it. The watch (0.5 ms:
        the COM, the soles, the support polygon) comes after the put so that the controller
        computes meanwhile; a trip still holds the command applied after it."""
        state = self.backend.read()
        self._seq = state.seq
        data = encode_state(state_message(state, names, self.backend.safety.mode == STOPPED))
        self._published[state.seq] = time.monotonic()
        self._published.pop(state.seq - 64, None)
        self._state_pub.put(data)
        self.counts["states_sent"] += 1
        self.watch.observe(state)  # a measured anomaly holds the robot until reset
        return state

    def _wait_for(self, seq: int, deadline: float):
        """The newest command, once one answering ``seq`` (or a newer state) is there or
        ``deadline`` passed (0: do not wait); None if none came."""
        with self._lock:
            while True:
                command = self._newest
                if command is not None and command.seq >= seq:
                    self._newest = None
                    return command
                left = deadline - time.monotonic()
                if left <= 0 or self.stop_event.is_set():
                    self._newest = None
                    return command  # an older state's, or None
                self._lock.wait(left)

    def _status_loop(self) -> None:
        while not self.stop_event.wait(1.0 / STATUS_HZ):
            try:
                self._status_pub.put(encode_json(self.status()))
            except Exception:  # closing
                return


def _furniture(model) -> tuple:
    """The static boxes of the model's task, ((centre, half extents), ...) m, from the scenario
    file the model carries (``metadata.scenario_toml``); () for the family's scene."""
    from motionmesh.config import model_task

    task = model_task(model)
    return () if task is None else tuple((tuple(f.centre), tuple(np.asarray(f.size) / 2)) for f in task.furniture)


def _seat(model):
    """The seat the model's scenario places (``[seat]``), or None: fitted under the thighs."""
    from motionmesh.config import model_task

    task = model_task(model)
    return task.seat if task is not None and task.seat.given else None


def _box_physics(model) -> dict:
    """The simulated box's mass and friction where the model's scenario sets them (``[object]``)."""
    from motionmesh.config import model_task

    task = model_task(model)
    if task is None:
        return {}
    given = {"box_mass_kg": task.places.mass_kg, "box_friction": task.places.friction}
    return {k: v for k, v in given.items() if v is not None}


def simulated_scene(model, robot, object_offset=(0.0, 0.0, 0.0), posture: str = "standing"):
    """The scene of ``model``'s task: the seated robot (``posture`` sitting), the box on its
    table where the demonstrations had it, moved by ``object_offset``, or the robot alone. A
    scene that cannot start safely (the box inside the robot, below the floor) is a
    :class:`~robot_bridge.scene.SceneError` here, before anything moves."""
    from motionmesh.config import model_box_size
    from robot_bridge.scene import Scene

    if posture == "sitting":
        if model.object_trajectory is not None:
            raise MotionMeshError(f"the seated scene has no table: the {model.scenario} model's object has nowhere "
                                  f"to stand (sitting runs a task without an object, such as clap)")
        seat = _seat(model)
        scene = Scene.sitting(None if seat is None else (seat.centre, np.asarray(seat.size) / 2))
    elif model.object_trajectory is not None:
        scene = Scene.reproduction_box(model.object_trajectory[0], object_offset, end_corners=model.object_trajectory[-1],
                                       furniture=_furniture(model), demo_box_size_m=tuple(model_box_size(model)),
                                       **_box_physics(model))
    else:
        scene = Scene.free()
    scene.check(robot)
    return scene


def robot_bridge(model, config: BridgeConfig, object_offset=(0.0, 0.0, 0.0), connect: str | None = None,
                 zenoh_config=None) -> BridgeService:
    """The ros2 backend (a ros2_control robot, ``config.ros2``) with the objects and obstacles of
    ``model``'s task where its scene puts them (:func:`simulated_scene`: no physics, the box's
    pose is the scene's), configured, activated and served. Unreachable robots and missing
    joints are one-line errors here, before any command."""
    from motionmesh.robots.registry import load_robot
    from robot_bridge.ros2_backend import Ros2Backend

    robot = load_robot(config.robot)
    if model.robot != robot.name:
        raise MotionMeshError(f"the model is for {model.robot}, the bridge drives {robot.name}")
    scene = simulated_scene(model, robot, object_offset, config.posture)
    objects, poses, halves = {}, {}, {}
    if scene.kind == "box":
        objects["box"] = scene.corner_offsets.copy()
        halves["box"] = np.array(scene.demo_box_size_m) / 2  # the demonstrated box: the robot's own is the user's
        poses["box"] = (np.array(scene.box_position), np.array(scene.box_quaternion_xyzw))
    backend = Ros2Backend(robot, config.ros2, objects, poses, scene.static_obstacles(), object_half_extents=halves)
    backend.configure()
    try:
        backend.activate()
        return BridgeService(backend, robot, config, connect, zenoh_config)
    except BaseException:
        backend.shutdown()
        raise


def simulated_backend(model, robot, object_offset=(0.0, 0.0, 0.0), posture: str = "standing",
                      physics_step_s: float | None = None, solver_iterations: int | None = None):
    """The PyBullet robot with the scene of ``model``'s task (:func:`simulated_scene`), in
    lockstep (its caller paces the clock), configured and activated: what the bridge serves and
    ``reproduce --physics on`` drives."""
    from robot_bridge.pybullet_backend import PyBulletBackend

    if model.robot != robot.name:
        raise MotionMeshError(f"the model is for {model.robot}, the bridge simulates {robot.name}")
    scene = simulated_scene(model, robot, object_offset, posture)
    physics = {k: v for k, v in (("physics_step_s", physics_step_s), ("solver_iterations", solver_iterations))
               if v is not None}
    backend = PyBulletBackend(robot, scene, lockstep=True, **physics)
    backend.configure()
    backend.activate()
    return backend


def simulated_bridge(model, config: BridgeConfig = BridgeConfig(), object_offset=(0.0, 0.0, 0.0),
                     connect: str | None = None, zenoh_config=None) -> BridgeService:
    """The PyBullet backend with the scene of ``model``'s task (:func:`simulated_backend`),
    served."""
    from motionmesh.robots.registry import load_robot

    robot = load_robot(config.robot)
    backend = simulated_backend(model, robot, object_offset, config.posture, config.physics_step_s,
                                config.solver_iterations)
    return BridgeService(backend, robot, config, connect, zenoh_config)