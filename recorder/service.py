"""``motionmesh recorder``: listens to the robot's states, the controller's commands and
telemetry and the bridge's status on the wire, and writes them to a rerun recording
(:class:`motionmesh.recording.RunRecording`). The rerun work happens here, in its own process:
the control path never logs.

It also takes the models the learning service publishes for the robot and the task (and,
until it has one, asks for the newest every second: a learning service may come up after it),
so that the recording draws the distance mesh of the model the
controller's telemetry names.

The loop: Zenoh's threads only put the decoded messages on a queue; one thread feeds the
recording and flushes its columns. Stopping (Ctrl-C, SIGTERM) writes what is buffered and
closes the file, which rerun's reader then reads whole.
"""

from __future__ import annotations

import os

# rerun's allocator (mimalloc) returns freed pages to the system at once rather than after a
# delay: set before rerun loads, a long run's resident memory then tracks what is live
os.environ.setdefault("MIMALLOC_PURGE_DELAY", "0")

import collections  # noqa: E402
import functools
import queue
import threading
import time

import zenoh
from dataclasses import dataclass
from pathlib import Path

from motionmesh.errors import ConfigError
from motionmesh.wire import decode_command, decode_json, decode_state, keys
from motionmesh.wire.queries import MODEL_ASK_PERIOD_S, ask_for_newest_model, wait_for_meta
from motionmesh.wire.session import open_session


#: Messages waiting for the recording thread at most (20 s of a 200 Hz run's four streams): more
#: are dropped and counted (``dropped``), so a flood cannot grow the recorder without bound.
INBOX_SIZE = 16000
#: The largest message taken, bytes, by kind (a state or command of a few hundred joints; a model
#: as :data:`~motionmesh.model_artifact.MAX_MODEL_BYTES`); larger ones are dropped before their
#: bytes are copied.
MAX_MESSAGE_BYTES = 2**20
#: The most a state's seq may move on from the last recorded one (10 min at 200 Hz): a seq that
#: jumps further (2^64 - 1 from a hostile peer) is no state of this run's robot.
MAX_SEQ_JUMP = 120_000
#: How long the recorder waits for the learning service's answer before it says it is alive, s
#: (``up`` starts the robot's clock then: a model that came after the run's first states, on a
#: loaded machine, drew the mesh from later on; the ask's own timeout is 2 s).
FIRST_MODEL_WAIT_S = 2.5


@dataclass(frozen=True)
class RecorderConfig:
    """The ``[recorder]`` section.

    Attributes:
        robot: the robot whose bridge it records.
        controller: the controller whose telemetry it records.
        task: the task whose models it takes (their meshes are drawn).
        meta_timeout_s: how long to wait for the bridge's meta (its objects), s.
        mesh_rate_hz: mesh layers per second of robot time: two layers of every edge are the
            heavy part of a file (20 Hz: a 10-minute box run well under 500 MB).
        live_url: also stream to a rerun viewer at this gRPC address while recording (None:
            the file only).
    """

    robot: str = "hrp4"
    controller: str = "main"
    task: str = "box"
    meta_timeout_s: float = 120.0
    mesh_rate_hz: float = 20.0
    live_url: str | None = None

    def __post_init__(self):
        from motionmesh.config import check_task_name

        check_task_name(self.task, "the recorder's task")
        if not self.meta_timeout_s > 0:
            raise ConfigError(f"the recorder's meta_timeout_s must be > 0, got {self.meta_timeout_s}")
        if not 0 < self.mesh_rate_hz <= 200:
            raise ConfigError(f"the recorder's mesh_rate_hz must be within (0, 200], got {self.mesh_rate_hz}")
        if self.live_url is not None and not self.live_url.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise ConfigError(f"the recorder's live_url must be a rerun gRPC address (rerun+http://HOST:PORT/proxy), "
                              f"got {self.live_url!r}")


def _fresh(path: Path) -> Path:
    """``path``, or ``<stem>-1.rrd``, ``-2``, ... if it exists."""
    candidate, n = path, 0
    while candidate.exists():
        n += 1
        candidate = path.with_name(f"{path.stem}-{n}{path.suffix}")
    return candidate


class RecorderService:
    """The recorder on the wire (module docstring); ``out``: the ``.rrd`` file to write."""

    def __init__(self, out, config: RecorderConfig = RecorderConfig(), connect: str | None = None,
                 zenoh_config=None):
        from motionmesh.robots.registry import load_robot

        from motionmesh.recording import recording_path

        self.out = _fresh(recording_path(out))  # a restarted recorder starts a new file beside the first
        self.config = config
        self.robot = load_robot(config.robot)
        self.connect, self.zenoh_config = connect, zenoh_config
        self.stop_event = threading.Event()
        self._inbox: queue.Queue = queue.Queue(maxsize=INBOX_SIZE)
        self.bad_messages = 0
        #: messages refused, by why: ``foreign_keys``, ``oversize``, ``dropped`` (a full inbox), and
        #: per kind and exception class those that did not record (``bad_messages`` counts these)
        self.faults: collections.Counter = collections.Counter()
        self.recording = None
        self.has_model = False  # a model drawn as the distance mesh (asked for until one is)
        self._model_answered = threading.Event()

    def stop(self) -> None:
        self.stop_event.set()

    def run(self) -> dict:
        """Record until stopped; returns what was recorded."""
        from motionmesh.recording import RunRecording

        session = open_session(self.connect, config_file=self.zenoh_config)
        try:
            robot = self.config.robot
            streams = {"state": keys.robot_state(robot), "command": keys.robot_command(robot),
                       "status": keys.robot_status(robot), "telemetry": keys.controller_telemetry(self.config.controller),
                       "model": keys.model(robot, self.config.task)}
            subscribers = [session.declare_subscriber(key, functools.partial(self._hear, kind, key))
                           for kind, key in streams.items()]
            subscribers.append(session.liveliness().declare_subscriber(keys.ALIVE_ALL, lambda s: self._put(
                ("alive", (str(s.key_expr), s.kind == zenoh.SampleKind.PUT)))))
            # asked first: the recording's setup may take seconds on a loaded machine, and a reply
            # that came after the run's last message would be lost
            self._ask_for_the_newest_model(session)
            asked = time.monotonic()
            self._model_answered.wait(FIRST_MODEL_WAIT_S)
            # after the subscribers and the model's answer: alive means listening, with the mesh
            # to draw (``up`` starts the robot's clock then)
            self._token = session.liveliness().declare_token(keys.alive("recorder", str(session.info.zid())))
            meta = wait_for_meta(session, robot, self.config.meta_timeout_s, self.stop_event)
            self.recording = RunRecording(self.out, self.robot, mesh_rate_hz=self.config.mesh_rate_hz,
                                          live_url=self.config.live_url)
            self.recording.set_meta(meta)
            try:
                while not self.stop_event.is_set() or not self._inbox.empty():
                    if not self.has_model and time.monotonic() - asked >= MODEL_ASK_PERIOD_S:
                        self._ask_for_the_newest_model(session)
                        asked = time.monotonic()
                    try:
                        kind, data = self._inbox.get(timeout=0.2)
                    except queue.Empty:
                        continue
                    self._take(kind, data)
            finally:
                for subscriber in subscribers:
                    subscriber.undeclare()
                self.recording.close()
        finally:
            session.close()
        return {"out": str(self.out), "states": self.recording.states_recorded, "bad_messages": self.bad_messages,
                "faults": dict(self.faults)}

    def _hear(self, kind: str, key: str, sample) -> None:
        """A sample on a Zenoh thread: onto the inbox if it is on its stream's own key and of a
        size its kind may have (checked before its bytes are copied)."""
        from motionmesh.model_artifact import MAX_MODEL_BYTES

        if str(sample.key_expr) != key:  # a wildcard or a prefix put: not the stream's own
            self.faults["foreign_keys"] += 1
            return
        if len(sample.payload) > (MAX_MODEL_BYTES if kind == "model" else MAX_MESSAGE_BYTES):
            self.faults["oversize"] += 1
            return
        self._put((kind, sample.payload.to_bytes()))

    def _put(self, item) -> None:
        try:
            self._inbox.put_nowait(item)
        except queue.Full:
            self.faults["dropped"] += 1

    def _ask_for_the_newest_model(self, session) -> None:
        """The learning service's newest model, its reply to the inbox (no wait)."""
        latest = keys.model_latest(self.config.robot, self.config.task)

        def take(sample) -> None:
            self._hear("model", latest, sample)
            self._model_answered.set()

        ask_for_newest_model(session, self.config.robot, self.config.task, take, raw=True)

    def _take(self, kind: str, data: bytes) -> None:
        recording = self.recording
        try:
            if kind == "state":
                state = decode_state(data)
                newest = recording.newest_seq
                if newest is not None and state.seq > newest + MAX_SEQ_JUMP:
                    raise ValueError(f"a state's seq {state.seq} jumps from {newest}")
                recording.add_state(state)
            elif kind == "command":
                recording.add_command(decode_command(data))
            elif kind == "status":
                recording.add_status(decode_json(data, "status"))
            elif kind == "alive":
                key, joined = data
                name = key.split("/alive/", 1)[-1]
                if not name.startswith("recorder/"):
                    recording.add_event(f"{name} {'joined' if joined else 'lost'}", warn=not joined)
            elif kind == "model":
                from motionmesh.model_artifact import MeshModel

                recording.set_model(MeshModel.from_bytes(data, "a published model"))
                self.has_model = True
            else:
                recording.add_telemetry(decode_json(data, "telemetry"))
        except Exception as exc:  # noqa: BLE001
            # a malformed message or model, or one whose fields are not what they should be (any
            # Zenoh peer may publish on the endpoint): counted by kind, never recorded, never fatal
            self.bad_messages += 1
            self.faults[f"{kind}: {type(exc).__name__}"] += 1
