"""The controller service's core: one robot state in, one joint command out (no Zenoh, no clock).

:class:`ControllerCore` has the services' lifecycle (:mod:`motionmesh.lifecycle`) and one
:meth:`~ControllerCore.tick` per state. The run loop (:mod:`controller.service`) owns the
session: it decodes each state, calls ``tick`` and publishes the command stamped with the
state's seq (mc_udp's loop), and hands the tick's record to a side thread for telemetry.

A motion, per tick (the robot's clock is the state's ``time_s``; the core keeps none):

* ``idle``: no motion started (or no model): hold the posture measured at activation;
* ``running``: the first ``settle_s`` move from the measured posture onto the model's first
  frame, then the model's frames follow the robot's time (a 100 Hz robot steps two 200 Hz
  frames per tick, :meth:`~controller.whole_body.MeshIKController.frame_at`);
* ``paused``: hold the reference; the motion's time stands still until ``resume``;
* ``done``: past the last frame: hold the last reference.

A stopped robot (the state's ``stopped``: an estop or a trip holds it until the operator's
reset) pauses the motion and makes the controller hold what is measured, so that after the reset
the robot holds where it stopped; no motion starts, resumes or restarts while it is stopped. A
``resume`` after such a stop rejoins the motion from the measured posture, ramped over
``settle_s`` as a restarted controller joins, instead of driving on from the reference the stop
left behind (the robot lurched towards it).

Feedback: the tick integrates its own reference q (the measured state starts it, and
restarts it), as ``motionmesh reproduce`` does and position-controlled humanoids run
(mc_rtc's default): feeding the measured floating base back into the differential IK lets the
contact dynamics excite it. The object's measured pose closes the loop on the task
(:mod:`controller.object_points`).

Holds, each with its reason in the command's flag and the record: no model, a state that is
not finite, a solver hold (:mod:`controller.solve_ik`'s fallback chain). A hold keeps the last
target; the controller's acceleration limits ramp the motion up again afterwards.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from controller.build import build_controller
from controller.config import CONSTRAINTS_OFF_NEEDS_KINEMATIC, ControllerConfig
from controller.object_points import ObjectPoints
from controller.rejoin import rejoin_frame
from controller.solve_ik import lockstep_clock
from controller.whole_body import MeshIKController, settle_fraction
from motionmesh.distance_mesh import edge_lengths
from motionmesh.errors import MotionMeshError
from motionmesh.lifecycle import LifecycleState, require
from motionmesh.model_artifact import MeshModel
from motionmesh.robots.registry import half_sitting_configuration, load_robot
from motionmesh.wire import CommandMessage, StateMessage

IDLE, RUNNING, PAUSED, DONE = "idle", "running", "paused", "done"
#: The most a state's time may move on from the last one's, s: further is a jump (a bridge's
#: clock that broke, or a hostile state), held for a tick and not played: the motion moves on by
#: at most this per state (20 periods of 200 Hz: a paced robot's states a late tick skipped).
MAX_TIME_STEP_S = 0.1
ACTIONS = ("start", "pause", "resume", "restart")
#: The reasons of the holds a motion's phase makes (no model or motion yet, the start's tick,
#: paused, done, the robot stopped by an estop or a trip); any other hold is a failure: the
#: solver's, or a state that is not finite.
PHASE_HOLDS = ("no model", "not started", "starting", PAUSED, DONE, "robot stopped")

__all__ = ["ACTIONS", "ControllerConfig", "ControllerCore", "TickRecord"]


@dataclass
class TickRecord:
    """What one tick did, for telemetry (built on the tick, published by the side thread)."""

    seq: int
    time_s: float
    phase: str
    frame: float
    c_cf: float
    compute_s: float
    iterations: tuple[int, int]
    outcome: str
    reason: str
    model_id: str
    d_man: float = math.nan  # the tick's mean D_man over the active edges (manipulability on), m/s per rad/s


class ControllerCore:
    """The pure core of the controller service (module docstring).

    Args:
        config: the ``[controller]`` section: the method's options, ``config.ik`` its gains.
        clock: the solver budget's clock (``time.perf_counter``; lockstep tests may inject
            :func:`controller.solve_ik.lockstep_clock`). A bridge whose meta says ``lockstep``
            (its robot's clock waits for each command) replaces it with
            :func:`~controller.solve_ik.lockstep_clock` at :meth:`configure`: with no deadline
            to keep, a budget cut by the wall clock would only let the machine's load change
            the run (a descheduled tick fell back to stage 1 and moved a box run's lift).
    """

    def __init__(self, config: ControllerConfig = ControllerConfig(), clock=time.perf_counter):
        self.config = config
        self.ik = config.ik
        self.clock = clock
        self.state = LifecycleState.UNCONFIGURED
        self.meta: dict | None = None
        self.robot = None
        self.phase = IDLE
        self.controller: MeshIKController | None = None
        self.model: MeshModel | None = None
        self._pending_model: tuple[MeshModel, MeshIKController] | None = None
        #: the running model's id (sha256 hex; computing it hashes the artifact: tens of ms)
        self.model_id = ""
        self._pending_action: str | None = None
        self._next: tuple | None = None  # (model, controller, id) of another motion, for the next start
        self._lock = threading.Lock()
        self._objects: list[ObjectPoints] = []
        self._q_ref: np.ndarray | None = None
        self._target: np.ndarray | None = None
        self._motion_time = 0.0
        self._settle_from = 0.0  # the motion time the settle's ramp began at
        self._started = False
        self._starting = False
        self._last_time: float | None = None
        self.hold_reason = "no model"
        self.robot_stopped = False  # the newest state said the robot is stopped (estop or trip)
        self._rejoin = False  # the motion was paused by a stop: resume rejoins from the measured posture
        #: a late join's phases, s of the motion past its settle: {"clock_s", "at_s"} (None: joined on time)
        self.rejoined: dict | None = None
        #: the robot time (the state's ``time_s``) at which the motion reached its last frame
        self.done_at_s: float | None = None
        self.speed = 1.0  # the motion's playback rate (configure: the config's or the bridge's)

    @property
    def motion_time_s(self) -> float:
        """How far the motion has gone, s of motion time (its settle included; 0 until it starts)."""
        return self._motion_time

    # -- lifecycle ------------------------------------------------------------------------
    def configure(self, meta: dict) -> None:
        """Take the bridge's static facts (its ``meta`` reply): robot, joint order, objects,
        obstacles. A robot whose joint order differs from our model of it is refused, and so is
        constraints off on any robot but a kinematic one (the meta's ``kinematic``)."""
        require(self, self.state, LifecycleState.UNCONFIGURED, "configure")
        try:
            robot = load_robot(meta["robot"])
            joints = list(meta["joint_names"])
            objects = [(str(o["name"]), np.asarray(o["points"], dtype=float).reshape(-1, 3))
                       for o in meta.get("objects", [])]
            obstacles = [(np.asarray(o["centre"], dtype=float), np.asarray(o["half_extents"], dtype=float),
                          np.asarray(o.get("rotation", np.eye(3)), dtype=float).reshape(3, 3))
                         for o in meta.get("obstacles", [])]
        except (KeyError, TypeError, ValueError) as exc:
            raise MotionMeshError(f"the bridge's meta is incomplete or malformed: {exc}") from None
        robot_id = meta.get("robot_id")
        if robot_id is not None and robot_id != robot.description_id:
            raise MotionMeshError(f"the bridge's {robot.name} is described otherwise than this controller's (their "
                                  f"robot.toml or URDF differ): start both with the same --robot")
        if joints != list(robot.joint_names):
            raise MotionMeshError(f"the bridge's {len(joints)} joints are not {robot.name}'s {len(robot.joint_names)} "
                                  f"in its description's order")
        scale = meta.get("velocity_scale", 1.0)
        if not (isinstance(scale, (int, float)) and 0 < scale <= 1):
            raise MotionMeshError(f"the bridge's meta has a velocity_scale of {scale!r}, not within (0, 1]")
        lockstep = meta.get("lockstep", False)
        if not isinstance(lockstep, bool):
            raise MotionMeshError(f"the bridge's meta has a lockstep of {lockstep!r}, not true or false")
        period = meta.get("period_s")
        if isinstance(period, (int, float)) and not isinstance(period, bool) and abs(period - self.ik.dt) > 1e-9:
            raise MotionMeshError(f"the robot ticks every {period:g} s, this controller's [controller.ik] dt is "
                                  f"{self.ik.dt:g} s: its gains and limits are per tick, so set dt = {period:g}")
        posture = meta.get("posture", "standing")
        if posture != self.config.posture:
            raise MotionMeshError(f"the bridge's robot is {posture}, this controller runs the {self.config.posture} "
                                  f"posture: start both with the same --posture")
        if not self.config.constraints and meta.get("kinematic") is not True:
            raise MotionMeshError(CONSTRAINTS_OFF_NEEDS_KINEMATIC)
        if lockstep:
            self.clock = lockstep_clock
        self.meta, self.robot = meta, robot
        self.speed = float(scale) if self.config.speed is None else self.config.speed
        self._object_local = objects
        self._obstacles = obstacles
        self.state = LifecycleState.INACTIVE

    def activate(self) -> None:
        require(self, self.state, LifecycleState.INACTIVE, "activate")
        self.phase = IDLE
        self._target = None
        self.state = LifecycleState.ACTIVE

    def deactivate(self) -> None:
        require(self, self.state, LifecycleState.ACTIVE, "deactivate")
        self.state = LifecycleState.INACTIVE

    def shutdown(self) -> None:
        self.state = LifecycleState.FINALIZED

    # -- from other threads -----------------------------------------------------------------
    def prepare(self, model: MeshModel) -> MeshIKController:
        """Build the controller for ``model`` with the config's options
        (:func:`controller.build.build_controller`; its edge selection included: tens of ms to
        seconds, so call it off the tick's thread). Raises :class:`MotionMeshError` for a model
        of another robot or task, or one the options do not fit (the joint method without a
        joint baseline)."""
        if self.robot is None:
            raise MotionMeshError("configure the controller before giving it a model")
        if model.robot != self.robot.name:
            raise MotionMeshError(f"the model is for {model.robot}, this controller drives {self.robot.name}")
        model_robot_id = model.metadata.get("robot_id") if isinstance(model.metadata, dict) else None
        if model_robot_id is not None and model_robot_id != self.robot.description_id:
            raise MotionMeshError(f"the model was learned for a {model.robot} described otherwise than this "
                                  f"controller's (its robot.toml or URDF differ): learn it again for this robot")
        if model.scenario != self.config.task:
            raise MotionMeshError(f"the model's task is {model.scenario!r}, this controller runs {self.config.task!r}")
        n_objects = sum(k == "object" for k in model.point_kinds)
        if n_objects and (len(self._object_local) != 1 or len(self._object_local[0][1]) != n_objects):
            raise MotionMeshError(f"the model has {n_objects} object points, the bridge's objects "
                                  f"{[(n, len(p)) for n, p in self._object_local]}")
        controller = build_controller(self.robot, model, self.config, obstacles=self._obstacles or None,
                                      guard_object=n_objects == 8, clock=self.clock)
        # one tick here, so that the first real one finds its solvers' workspaces set up
        q = half_sitting_configuration(self.robot, controller.kin.model)
        controller.reset(q)
        controller.step(q, 0.0)
        return controller

    def offer(self, model: MeshModel, controller: MeshIKController | None = None, model_id: str | None = None) -> None:
        """Use ``model`` from the next tick on (a model of another edge set waits for the next
        start; the same task and edges continue at the same phase). ``model_id``: its id where
        the caller has it (:func:`~motionmesh.model_artifact.artifact_id`); else hashed here,
        off the tick's thread."""
        controller = controller or self.prepare(model)
        model_id = model_id or model.model_id
        with self._lock:
            self._pending_model = (model, controller, model_id)

    def request(self, action: str) -> dict:
        """A control request (``start`` / ``pause`` / ``resume`` / ``restart``), applied at the
        next tick; the reply says whether it can be."""
        if action not in ACTIONS:
            return {"ok": False, "error": f"unknown action {action!r} (one of {', '.join(ACTIONS)})"}
        if action in ("start", "restart", "resume") and self.robot_stopped:
            return {"ok": False, "error": "the robot is stopped (an estop or a trip): reset it first "
                                          "(motionmesh reset), then resume"}
        if action in ("start", "restart") and self.model is None and self._pending_model is None:
            return {"ok": False, "error": "no model yet: the controller holds until one is published"}
        if action == "pause" and self.phase != RUNNING:
            return {"ok": False, "error": f"nothing to pause: the motion is {self.phase}"}
        if action == "resume" and self.phase != PAUSED:
            return {"ok": False, "error": f"nothing to resume: the motion is {self.phase}"}
        with self._lock:
            self._pending_action = action
        return {"ok": True, "phase": self.phase}

    # -- the tick ---------------------------------------------------------------------------
    def tick(self, state: StateMessage) -> tuple[CommandMessage, TickRecord]:
        """The command answering ``state`` (its seq echoed) and what the tick did."""
        start = time.perf_counter()
        require(self, self.state, LifecycleState.ACTIVE, "tick")
        joints = state.joint_positions
        time_s = float(state.time_s)
        finite = bool(np.isfinite(joints).all() and np.isfinite(state.base_position).all()
                      and np.isfinite(state.base_quaternion_xyzw).all() and np.isfinite(state.object_poses).all()
                      and math.isfinite(time_s))
        if self._target is None and finite:
            self._target = np.array(joints, dtype=float)  # hold what is measured until told more
        clock = ""  # what is wrong with the state's time, if anything
        if not finite:
            dt = 0.0
        elif self._last_time is None:
            dt, self._last_time = 0.0, time_s
        else:
            dt = time_s - self._last_time
            # a jump or a step back is held for this tick and not played; the clock goes on from it
            # (a restarted bridge counts from 0 again)
            clock = "time jumped" if dt > MAX_TIME_STEP_S else "time ran backwards" if dt < 0 else ""
            dt = dt if not clock else 0.0
            self._last_time = time_s
        self.robot_stopped = bool(state.stopped)
        if self.robot_stopped and self.phase == RUNNING:
            self.phase, self._rejoin = PAUSED, True  # before the motion's time moves on
        if self.phase == RUNNING:
            self._motion_time += dt * self.speed  # first: a model swapped in below continues at this tick's phase
        self._take_pending(state)
        frame, c_cf, iterations, outcome, reason = 0.0, math.nan, (0, 0), "hold", self.hold_reason
        if not finite:
            reason = "non-finite state"
        elif clock:
            reason = clock
        elif self.robot_stopped:
            self._target[:] = joints  # after the reset the robot holds where it stopped
            reason = "robot stopped"
        elif self.phase == RUNNING:
            model = self.model
            frame = max(self._motion_time - self.config.settle_s, 0.0) * model.rate_hz
            if frame >= model.n_frames - 1:
                frame, self.phase, self.done_at_s = float(model.n_frames - 1), DONE, time_s
            objects, free = self._object_points(state, frame)
            if self._starting:  # the start's tick only resets (its cost and a step's missed a period)
                self._starting, reason = False, "starting"
            else:
                settle = settle_fraction(self._motion_time - self._settle_from, self.config.settle_s)
                q_next, info = self.controller.step(self._q_ref, frame, objects, object_free=free, settle=settle)
                c_cf, iterations, outcome, reason = info.c_cf, info.iterations, info.outcome, info.reason
                if info.ok:
                    self._q_ref = q_next
                    self._target = self.controller.kin.joint_angles(q_next)
        elif self.phase in (PAUSED, DONE):
            reason = self.phase
        hold = outcome == "hold"
        model_id = self.model_id
        # no finite state yet: the measured NaN itself, which the bridge rejects and holds on
        target = self._target if self._target is not None else np.asarray(joints, dtype=float)
        command = CommandMessage(state.seq, target, model_id, hold)
        weighting = self.controller.weighting if self.controller is not None else None
        d_man = weighting.d_man_mean if weighting is not None and outcome != "hold" else math.nan
        record = TickRecord(state.seq, time_s, self.phase, frame, c_cf, time.perf_counter() - start,
                            iterations, outcome, reason, model_id[:16], d_man)
        return command, record

    def fail_safe(self, state: StateMessage, reason: str) -> tuple[CommandMessage, TickRecord]:
        """The answer to ``state`` when its tick raised: hold the last target (or, before any, what
        is measured, finite or not), the motion paused, with ``reason``."""
        if self.phase == RUNNING:
            self.phase = PAUSED
        # before any target: what is measured, even if not finite (the bridge rejects a NaN command
        # and holds; any made-up posture would move the robot)
        target = self._target if self._target is not None else np.asarray(state.joint_positions, dtype=float)
        command = CommandMessage(state.seq, target, self.model_id, True)
        record = TickRecord(state.seq, math.nan, self.phase, 0.0, math.nan, 0.0, (0, 0), "hold", reason,
                            self.model_id[:16])
        return command, record

    def _take_pending(self, state: StateMessage) -> None:
        with self._lock:
            pending, self._pending_model = self._pending_model, None
            action, self._pending_action = self._pending_action, None
        if pending is not None:
            model, controller, _ = pending
            same_motion = (self.model is not None and model.scenario == self.model.scenario
                           and np.array_equal(model.edges, self.model.edges))
            if self.phase in (RUNNING, PAUSED) and same_motion:
                # the same phase of the motion, mapped by the models' durations
                old_duration, new_duration = self.model.n_frames / self.model.rate_hz, model.n_frames / model.rate_hz
                moving = max(self._motion_time - self.config.settle_s, 0.0)
                self._motion_time = self.config.settle_s + moving * new_duration / old_duration
                controller.reset(self._q_ref)
                controller.limits.previous_step[:] = self.controller.limits.previous_step
                self._use(pending)
            elif self.phase in (RUNNING, PAUSED):
                self._next = pending  # another motion: it waits for the next start
            else:
                self._use(pending)
                self.hold_reason = "not started"
        start_at = self.config.start_at_s
        joined = 0.0
        if self.robot_stopped and action in ("start", "restart", "resume"):
            action = None  # asked just before the stop came: refused now as it would be then
        if (action is None and start_at is not None and self.phase == IDLE and self.model is not None
                and not self._started and not self.robot_stopped and state.time_s >= start_at):
            action, joined = "start", self._rejoin_time(state, (float(state.time_s) - start_at) * self.speed)
        if action in ("start", "restart"):
            if self._next is not None:
                self._use(self._next)
                self._next = None
            self._start(state, joined)
        elif action == "pause" and self.phase == RUNNING:
            self.phase = PAUSED
        elif action == "resume" and self.phase == PAUSED and self._rejoin:
            self._start(state, self._motion_time)  # from the measured posture, ramped: no lurch
        elif action == "resume" and self.phase == PAUSED:
            self.phase = RUNNING

    def _rejoin_time(self, state: StateMessage, clock_time: float) -> float:
        """The motion time a late join starts at: the clock's (``clock_time``, s of motion time),
        or, with ``rejoin = "matched"`` past the settle, the best-matching frame's up to it
        (:mod:`controller.rejoin`). Said in :attr:`rejoined`."""
        settle, model, controller = self.config.settle_s, self.model, self.controller
        if self.config.rejoin != "matched" or clock_time <= settle:
            return clock_time
        kin = controller.kin
        kin.update(kin.configuration(state.base_position, state.base_quaternion_xyzw, state.joint_positions),
                   jacobians=False)
        points = kin.point_positions()
        if controller.n_object_points:
            points = np.vstack([points, ObjectPoints(self._object_local[0][1]).measured(state.object_poses[0])])
        clock_frame = (clock_time - settle) * model.rate_hz
        frame = rejoin_frame(edge_lengths(points, model.edges), model.prototype, controller.weights, clock_frame)
        self.rejoined = {"clock_s": clock_time - settle, "at_s": frame / model.rate_hz}
        return settle + frame / model.rate_hz

    def _use(self, pending: tuple) -> None:
        self.model, self.controller, self.model_id = pending

    def _start(self, state: StateMessage, motion_time: float = 0.0) -> None:
        """A motion from the measured posture, ``motion_time`` s into it (0: settle onto the
        first frame, then the frames)."""
        kin = self.controller.kin
        q = kin.configuration(state.base_position, state.base_quaternion_xyzw, state.joint_positions)
        self.controller.reset(q)
        self._q_ref = q
        self._motion_time = motion_time
        # a late join (a restart mid-motion) ramps from the measured posture onto the running
        # frames over settle_s, as a start does onto the first frame
        self._settle_from = motion_time
        self._rejoin = False
        self._started = True
        self._starting = True
        self._objects = [ObjectPoints(points) for _, points in self._object_local]
        self.phase = RUNNING

    def _object_points(self, state: StateMessage, frame: float):
        """(object points, free) of this tick: one object's points (the model has one)."""
        if not self._objects or self.controller.n_object_points == 0:
            return None, False
        held = bool(state.objects_held)
        planned = self.controller.planned_object_points(frame)
        return self._objects[0](state.object_poses[0], held, planned), not held
