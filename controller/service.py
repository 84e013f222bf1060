"""``motionmesh controller``: the 200 Hz controller service, a thin loop around :class:`ControllerCore`.

The loop owns the Zenoh session (docs/wire.md):

* the tick thread takes the newest state (a ``RingChannel`` of one: a late tick answers the
  newest state, never a queue of old ones), runs :meth:`ControllerCore.tick` and publishes the
  command stamped with the state's seq; nothing else happens on it (no I/O, no logging, one
  BLAS thread, the GC frozen: :func:`motionmesh.realtime.realtime_loop`);
* a side thread drains the ticks' records from a bounded deque and publishes the telemetry
  (10 Hz: the newest tick and the running statistics);
* models arrive on ``motionmesh/models/<robot>/<task>`` (and ``.../latest`` at start); each
  controller is built on the model thread and swapped in at a tick boundary;
* the control queryable takes ``{"action": ...}``;
* a liveliness token says the controller is up.

A miss is a state that got no command: its seq was skipped because the tick was late.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time

import numpy as np

from controller.config import ControllerConfig
from controller.core import ControllerCore, TickRecord
from controller.kernels import warm_up
from controller.stage_times import StageTimes
from motionmesh.errors import MotionMeshError
from motionmesh.model_artifact import MAX_MODEL_BYTES, MeshModel, artifact_id, load_model
from motionmesh.realtime import raise_priority, realtime_loop, yielding_to_the_loop
from motionmesh.wire import WireError, decode_json, decode_state, encode_command, encode_json, keys
from motionmesh.wire.queries import MODEL_ASK_PERIOD_S, ask_for_newest_model, wait_for_meta
from motionmesh.wire.session import open_session

log = logging.getLogger(__name__)

#: How often the side thread publishes telemetry, Hz.
TELEMETRY_HZ = 10.0
#: How often it recomputes the running percentiles (a sort of the window: about a millisecond
#: with the GIL held, which the tick thread would wait for), Hz.
STATISTICS_HZ = 1.0
#: A state this many periods older than the newest one answered comes from a bridge that
#: restarted (its seq counts from 0 again), not from the past.
RESTART_GAP = 200
#: Tick records kept for the running statistics (a minute at 200 Hz).
STATS_WINDOW = 12000
#: Where the newest misses began, kept for telemetry (where to look in a run's logs).
MISSES_KEPT = 20
#: Models waiting for the model thread at most: a newer one pushes the oldest out (the newest is
#: the one to run), so a flood of models holds at most this many in memory.
MODELS_QUEUED = 2


class Statistics:
    """Running tick statistics over the last :data:`STATS_WINDOW` ticks (side thread only)."""

    def __init__(self):
        self.compute_s: collections.deque = collections.deque(maxlen=STATS_WINDOW)
        self.ticks = 0
        self.missed = 0
        self.missed_at: collections.deque = collections.deque(maxlen=MISSES_KEPT)  # (first seq, states)
        self.holds: collections.Counter = collections.Counter()
        self.outcomes: collections.Counter = collections.Counter()
        self.worst: TickRecord | None = None
        self.d_man_ticks, self.d_man_sum, self.d_man_min = 0, 0.0, math.inf  # manipulability on (eq. 20)

    def add(self, record: TickRecord) -> None:
        self.ticks += 1
        if record.d_man == record.d_man:  # not NaN: a tick that weighted by manipulability
            self.d_man_ticks += 1
            self.d_man_sum += record.d_man
            self.d_man_min = min(self.d_man_min, record.d_man)
        if self.worst is None or record.compute_s > self.worst.compute_s:
            self.worst = record
        self.compute_s.append(record.compute_s)
        self.outcomes[record.outcome] += 1
        if record.outcome == "hold":
            self.holds[record.reason] += 1

    def note_states(self, last_seq: int | None, seq: int) -> None:
        """Count the states between ``last_seq`` and ``seq`` (answered in turn) as missed: the
        ring kept only the newest while a tick ran late (tick thread; a deque append)."""
        if last_seq is not None and seq > last_seq + 1:
            self.missed += seq - last_seq - 1
            self.missed_at.append((last_seq + 1, seq - last_seq - 1))

    def counts(self) -> dict:
        """The counts (cheap: every telemetry message carries them up to date)."""
        # tuple() copies in one C call: the tick thread may append while this thread iterates
        d_man = ({"ticks": self.d_man_ticks, "mean": self.d_man_sum / self.d_man_ticks, "min": self.d_man_min}
                 if self.d_man_ticks else None)  # the ticks' mean D_man over the active edges, m/s per rad/s
        return {"ticks": self.ticks, "missed": self.missed, "missed_at": [list(gap) for gap in tuple(self.missed_at)],
                "holds": dict(self.holds), "outcomes": dict(self.outcomes), "d_man": d_man}

    def summary(self) -> dict:
        """The counts, the tick's percentiles and the worst tick (a sort: once a second)."""
        ms = np.asarray(self.compute_s) * 1e3
        times = ({"tick_ms_p50": float(np.percentile(ms, 50)), "tick_ms_p99": float(np.percentile(ms, 99)),
                  "tick_ms_max": float(ms.max())} if len(ms) else {})
        worst = self.worst
        return {**times, **self.counts(),
                "worst_tick": None if worst is None else {"seq": worst.seq, "time_s": worst.time_s, "phase": worst.phase,
                                                          "ms": worst.compute_s * 1e3, "outcome": worst.outcome}}


class ControllerService:
    """The running service: session, threads and the core (module docstring).

    Args:
        config: the ``[controller]`` section.
        model_path: a model file to run instead of waiting for the learning service's.
        connect, zenoh_config: the Zenoh endpoint to join, or a Zenoh config file.
        meta_timeout_s: how long to wait for the robot bridge's meta.
        core: a :class:`ControllerCore` to run (tests inject one with a lockstep clock).
    """

    def __init__(self, config: ControllerConfig = ControllerConfig(), model_path=None, connect: str | None = None,
                 zenoh_config=None, meta_timeout_s: float = 30.0, core: ControllerCore | None = None):
        self.config = config
        self.core = core or ControllerCore(config)
        self.model_path = model_path
        self.connect, self.zenoh_config = connect, zenoh_config
        self.meta_timeout_s = meta_timeout_s
        self.stop_event = threading.Event()
        self.records: collections.deque = collections.deque(maxlen=4096)
        self.stamps: collections.deque = collections.deque(maxlen=4096)  # the tick thread's stage stamps
        self.stage_times = StageTimes()
        self.stats = Statistics()
        self._models: collections.deque = collections.deque(maxlen=MODELS_QUEUED)
        self._model_ready = threading.Event()
        #: what went wrong, by kind: messages refused (foreign keys, oversize models, models that
        #: do not decode) and errors caught on the tick, per exception class; each service loop
        #: goes on
        self.faults: collections.Counter = collections.Counter()
        from motionmesh.signing import public_key

        self._trusted = frozenset(public_key(spec) for spec in config.trusted_keys)  # a bad key: refused at once
        self._model_sub = None  # models from the learning service (None: a model file)
        self._announced: tuple[str, float] | None = None  # (the newest announced model's id, when)
        self._seen: set[str] = set()  # ids of the models received (taken or refused), the newest thousand
        self.priority: str | None = None  # the scheduling the tick's thread got (raise_priority)
        self._threads: list[threading.Thread] = []
        self.error: str | None = None

    # -- run ----------------------------------------------------------------------------------
    def run(self) -> None:
        """Serve until :meth:`stop`; raises :class:`MotionMeshError` on a setup problem."""
        config = self.config
        if self.model_path is not None:
            model = load_model(self.model_path)  # a bad file is refused before anything connects
        # before the session: Zenoh's threads, which carry the states in and the commands out,
        # inherit the control priority
        self.priority = raise_priority()
        session = open_session(self.connect, config_file=self.zenoh_config)
        self._session = session
        try:
            self._token = session.liveliness().declare_token(keys.alive("controller", f"{config.name}-{session.info.zid()}"))
            warm_up()  # numba's first call holds the GIL for tens of ms: not while ticking
            meta = wait_for_meta(session, config.robot, self.meta_timeout_s, self.stop_event)
            self.core.configure(meta)
            self.core.activate()
            self._expected_joints = len(meta["joint_names"])
            if self.model_path is not None:
                self.core.offer(model)
            else:
                self._subscribe_models(session)
            self._control = session.declare_queryable(keys.controller_control(config.name), self._on_control)
            self._telemetry = session.declare_publisher(keys.controller_telemetry(config.name))
            self._command = session.declare_publisher(keys.robot_command(config.robot), express=True)
            import zenoh

            self._state_key = keys.robot_state(config.robot)
            self._states = session.declare_subscriber(self._state_key, zenoh.handlers.RingChannel(1))
            for target in (self._telemetry_loop, self._model_loop):
                thread = threading.Thread(target=target, daemon=True, name=target.__name__)
                thread.start()
                self._threads.append(thread)
            threading.Thread(target=self._close_on_stop, daemon=True).start()
            self._tick_loop()
        finally:
            self.stop_event.set()
            session.close()
            for thread in self._threads:
                thread.join(1.0)

    def stop(self) -> None:
        self.stop_event.set()

    def _close_on_stop(self) -> None:
        self.stop_event.wait()
        try:
            self._session.close()  # wakes the tick thread's recv (undeclaring the subscriber does not)
        except Exception:  # closed already
            pass

    def _tick_loop(self) -> None:
        last_seq = None
        core, records, publish, expected = self.core, self.records, self._command.put, self._expected_joints
        stamps, clock = self.stamps, time.perf_counter_ns
        with realtime_loop():  # on run()'s thread, whose priority was raised before the session
            while not self.stop_event.is_set():
                try:
                    sample = self._states.recv()
                except Exception:  # undeclared on stop, or the session closed
                    break
                received = clock()
                if str(sample.key_expr) != self._state_key:  # a wildcard's put: not our bridge's state
                    self.faults["foreign_keys"] += 1
                    continue
                try:
                    state = decode_state(sample.payload.to_bytes(), expected)
                except WireError:
                    records.append(None)  # counted by the side thread as a bad state
                    continue
                if last_seq is not None and last_seq - RESTART_GAP < state.seq < last_seq:
                    continue  # an old state, overtaken (far older: a restarted bridge counting anew)
                decoded = clock()
                try:
                    command, record = core.tick(state)  # a repeated state is answered again (a bridge waiting)
                except Exception as exc:  # noqa: BLE001 - no state may end the loop: hold, say why
                    self.faults[f"tick: {type(exc).__name__}"] += 1
                    command, record = core.fail_safe(state, f"error: {type(exc).__name__}")
                ticked = clock()
                payload = encode_command(command)
                encoded = clock()
                try:
                    publish(payload)
                except Exception:  # noqa: BLE001 - the session closed under us (stopping), or a put refused
                    if self.stop_event.is_set():
                        break
                    self.faults["command_put"] += 1
                stamps.append((state.seq, received, decoded, ticked, encoded, clock()))
                self.stats.note_states(last_seq, state.seq)
                last_seq = state.seq
                records.append(record)

    # -- side threads ---------------------------------------------------------------------------
    def _telemetry_loop(self) -> None:
        period = 1.0 / TELEMETRY_HZ
        bad_states = 0
        options = self.config.options()
        newest, summary, summarised = None, self.stats.summary(), time.monotonic()
        stages = {}
        while not self.stop_event.wait(period):
            bad_states, newest = self._collect_records(bad_states, newest)
            if time.monotonic() - summarised >= 1.0 / STATISTICS_HZ or self.stop_event.is_set():
                summary, summarised = self.stats.summary(), time.monotonic()
                stages = self.stage_times.summary()
            running = self.core.controller
            message = {"controller": self.config.name, "phase": self.core.phase, "options": options,
                       "edges_in_cost": None if running is None else running.edges_in_cost,
                       "rejoined": self.core.rejoined, "done_at_s": self.core.done_at_s,
                       **summary, **self.stats.counts(),
                       "bad_states": bad_states,
                       "faults": dict(self.faults),
                       "priority": self.priority,
                       "error": self.error,
                       # where a state's time went in this process (controller/stage_times.py)
                       "stages_ms": stages, "stamps": self.stage_times.take_newest()}
            if newest is not None:
                message["tick"] = {"seq": newest.seq, "time_s": newest.time_s, "phase": newest.phase, "frame": newest.frame,
                                   "c_cf": None if newest.c_cf != newest.c_cf else newest.c_cf,
                                   "compute_ms": newest.compute_s * 1e3, "iterations": list(newest.iterations),
                                   "outcome": newest.outcome, "reason": newest.reason, "model_id": newest.model_id}
            try:
                self._telemetry.put(encode_json(message))
            except Exception:  # closing
                break
        self._collect_records(bad_states, newest)  # the last ticks count in the run's statistics too

    def _collect_records(self, bad_states: int, newest):
        """The tick thread's queued records into the statistics; the bad-state count and the newest record."""
        while self.records:
            record = self.records.popleft()
            if record is None:
                bad_states += 1
                continue
            self.stats.add(record)
            newest = record
        while self.stamps:
            self.stage_times.add(self.stamps.popleft())
        return bad_states, newest

    def _take_model(self, sample, key: str) -> None:
        """A model's sample or reply (a Zenoh thread): queued for the model thread if it is on our
        own key and no larger than a model may be, checked before its bytes are copied."""
        if str(sample.key_expr) != key:
            self.faults["foreign_keys"] += 1
            return
        if len(sample.payload) > MAX_MODEL_BYTES or (sample.attachment is not None and len(sample.attachment) > 65536):
            self.faults["models_oversize"] += 1
            return
        attachment = None if sample.attachment is None else sample.attachment.to_bytes()
        self._models.append((sample.payload.to_bytes(), attachment))
        self._model_ready.set()

    def _subscribe_models(self, session) -> None:
        key = keys.model(self.config.robot, self.config.task)
        self._model_key = key
        self._model_sub = session.declare_subscriber(key, lambda sample: self._take_model(sample, key))
        self._announcements = session.declare_subscriber(keys.learning_progress(), self._on_progress)
        self._ask_for_model()

    def _on_progress(self, sample) -> None:
        """A learning job's progress: a ``done`` of our robot and task announces a model, which the
        model thread asks for if it has not received it (a put lost on the way is asked for again)."""
        if str(sample.key_expr) != keys.learning_progress():
            self.faults["foreign_keys"] += 1
            return
        try:
            if len(sample.payload) > 4096:
                raise WireError("a progress message larger than 4 KiB")
            progress = decode_json(sample.payload.to_bytes(), "progress")
        except WireError:
            self.faults["progress_malformed"] += 1
            return
        model_id = progress.get("model_id")
        if (progress.get("state") == "done" and progress.get("robot") == self.config.robot
                and progress.get("task") == self.config.task and isinstance(model_id, str) and len(model_id) == 64):
            if self._announced is None or self._announced[0] != model_id:  # when it was first announced
                self._announced = (model_id, time.monotonic())
            self._model_ready.set()

    def _ask_for_model(self) -> None:
        latest = keys.model_latest(self.config.robot, self.config.task)
        ask_for_newest_model(self._session, self.config.robot, self.config.task,
                             lambda sample: self._take_model(sample, latest), raw=True)

    def _check_signed(self, data: bytes, attachment: bytes | None) -> str:
        """The model's id if a key this controller trusts signed it (its wire header's
        ``signature``); else a :class:`MotionMeshError` saying why not."""
        from motionmesh.signing import check_signature

        model_id = artifact_id(data)
        header = None
        if attachment is not None:
            try:
                header = decode_json(attachment, "a model's header")
            except WireError:
                header = None
        why = check_signature(model_id, (header or {}).get("signature"), self._trusted)
        if why is not None:
            self.faults["models_unsigned" if why == "unsigned" else "models_untrusted"] += 1
            raise MotionMeshError(f"a model from the wire {why}: this controller takes models only signed by a key "
                                  f"it trusts (--trusted-key)")
        return model_id

    def _model_loop(self) -> None:
        offered, asked = False, time.monotonic()
        while not self.stop_event.is_set():
            announced = self._announced
            # no model yet, or one announced that has not come: ask (again) for the newest
            missing = announced is not None and announced[0] != self.core.model_id and announced[0] not in self._seen
            if (self._model_sub is not None and (not offered or missing)
                    and time.monotonic() - asked >= MODEL_ASK_PERIOD_S
                    and (not missing or time.monotonic() - announced[1] >= MODEL_ASK_PERIOD_S)):
                if missing:
                    self.faults["models_asked_again"] += 1
                self._ask_for_model()
                asked = time.monotonic()
            if not self._model_ready.wait(0.2):
                continue
            self._model_ready.clear()
            while self._models:
                try:
                    data, attachment = self._models.popleft()
                except IndexError:
                    break
                try:
                    if len(self._seen) > 1000:  # a flood of distinct models: forget, do not grow
                        self._seen.clear()
                    self._seen.add(artifact_id(data))
                    model_id = self._check_signed(data, attachment)
                    if model_id == self.core.model_id:
                        continue
                    with yielding_to_the_loop():  # tens of ms of Python: the ticks get the GIL back within 0.2 ms
                        self.core.offer(MeshModel.from_bytes(data, "a published model"), model_id=model_id)
                    offered = True
                    self.error = None
                except MotionMeshError as exc:
                    self.faults["models_refused"] += 1
                    self.error = f"model refused: {exc}"
                    log.warning(self.error)
                except Exception as exc:  # noqa: BLE001 - no model may end this thread: later ones must be taken
                    self.faults[f"model: {type(exc).__name__}"] += 1
                    self.error = f"model refused: {type(exc).__name__}: {str(exc)[:200]}"
                    log.warning(self.error)

    def _on_control(self, query) -> None:
        if str(query.key_expr) != keys.controller_control(self.config.name):
            self.faults["foreign_keys"] += 1
            return
        try:
            request = decode_json(query.payload.to_bytes() if query.payload is not None else b"", "control request")
            reply = self.core.request(str(request.get("action")))
        except WireError as exc:
            reply = {"ok": False, "error": str(exc)}
        query.reply(query.key_expr, encode_json(reply))
