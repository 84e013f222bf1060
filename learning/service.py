"""``motionmesh learning-service``: trains models on request and publishes them (docs/wire.md).

* ``motionmesh/learning/jobs`` (queryable): a job ``{"demos": PATH, "scenario": ..., "robot":
  ..., "settings": {"n_states": ...}}`` is checked, queued and answered at once with its id;
  one job trains at a time on a worker thread, and its progress goes to
  ``motionmesh/learning/progress`` (``{"job", "state": "queued" / "running" / "done" /
  "failed", "stage", "done", "total", ...}``).
* Each new model goes into the store (:class:`~learning.model_store.ModelStore`), then out on
  ``motionmesh/models/<robot>/<task>`` (the artifact's bytes; attachment: a JSON header with its
  id and version).
* ``motionmesh/models/<robot>/<task>/latest`` (queryable) answers the store's newest model, so
  a controller that starts later gets it.
"""

from __future__ import annotations

import collections
import logging
import queue
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from learning.model_store import ModelStore
from motionmesh.errors import MotionMeshError
from motionmesh.robots.registry import known_robots
from motionmesh.wire import WireError, decode_json, encode_json, keys
from motionmesh.wire.session import open_session

log = logging.getLogger(__name__)

#: The largest scenario file a job may carry, bytes (a point set and a scene are a few kB).
MAX_SCENARIO_BYTES = 65536
#: The settings a job may override (``motionmesh learn``'s options).
JOB_SETTINGS = ("n_states", "n_iter", "min_covar")
#: The largest job message, bytes (a scenario file of at most MAX_SCENARIO_BYTES and a list of files).
MAX_JOB_BYTES = 4 * MAX_SCENARIO_BYTES
#: The most demonstration files a job names.
MAX_JOB_FILES = 1000


#: Jobs waiting for the worker at most: more are refused at once ("busy"), so a flood of jobs
#: holds no memory and no thread.
JOBS_QUEUED = 8


@dataclass(frozen=True)
class LearningConfig:
    """The ``[learning]`` section of a service config.

    Attributes:
        store: the model store's folder.
        demos_root: a job's demonstrations must lie under this folder (resolved, links
            followed): a job names no other path on this machine, and its reply says nothing of
            what lies outside it. Default: the service's working directory; ``up`` gives its run's
            demonstrations' folder.
        jobs_per_minute: jobs taken per minute at most, whoever sends them (a query carries no
            sender: per-user limits are the router's ACL); more are refused until the minute
            has passed.
        sign_key: the private key (PEM, ``motionmesh keys init``) the service signs every model it
            publishes and serves with (:mod:`motionmesh.signing`); "": unsigned, which a controller
            takes from no one.
    """

    store: str = "models"
    demos_root: str = "."
    jobs_per_minute: int = 30
    sign_key: str = ""

    def __post_init__(self):
        from motionmesh.errors import ConfigError

        if isinstance(self.jobs_per_minute, bool) or not 1 <= self.jobs_per_minute <= 10_000:
            raise ConfigError(f"the learning service's jobs_per_minute must be within 1 and 10000, "
                              f"got {self.jobs_per_minute!r}")


class LearningService:
    """The running service (module docstring)."""

    def __init__(self, config: LearningConfig = LearningConfig(), connect: str | None = None, zenoh_config=None):
        self.config = config
        self.store = ModelStore(config.store)
        self.connect, self.zenoh_config = connect, zenoh_config
        self.stop_event = threading.Event()
        self.demos_root = Path(config.demos_root).resolve()
        self._jobs: queue.Queue = queue.Queue(maxsize=JOBS_QUEUED)
        self._taken: collections.deque = collections.deque()  # when the last minute's jobs were taken
        #: the newest model's bytes per (robot, task), by its store file: a query for it reads and
        #: encodes nothing again
        self._latest: dict = {}
        self.faults: collections.Counter = collections.Counter()
        from motionmesh.signing import load_signer

        self.signer = load_signer(config.sign_key) if config.sign_key else None
        #: jobs refused when sent, by reason kind: ``malformed`` (our one-line error) or
        #: ``internal`` (anything else a hostile job raised: answered and counted, never raised
        #: into Zenoh's callback thread)
        self.jobs_refused: collections.Counter = collections.Counter()

    def run(self) -> None:
        session = open_session(self.connect, config_file=self.zenoh_config)
        self._session = session
        try:
            self._progress = session.declare_publisher(keys.learning_progress())
            declared = [session.declare_queryable(keys.learning_jobs(), self._on_job),
                        session.declare_queryable(keys.MODELS_LATEST_ALL, self._on_latest)]
            # after the queryables: alive means answering (``up`` starts the others then)
            self._token = session.liveliness().declare_token(keys.alive("learning", str(session.info.zid())))
            worker = threading.Thread(target=self._work, daemon=True, name="learning-worker")
            worker.start()
            self.stop_event.wait()
            for entity in declared:
                entity.undeclare()
            worker.join(1.0)  # between jobs it wakes every 0.2 s; a job in training is left to exit with us
        finally:
            self.stop_event.set()
            session.close()

    def stop(self) -> None:
        self.stop_event.set()

    # -- queryables ---------------------------------------------------------------------------
    def _on_latest(self, query) -> None:
        from motionmesh.config import check_task_name
        from motionmesh.errors import ConfigError

        key = str(query.key_expr)
        parts = key.split("/")  # motionmesh/models/<robot>/<task>/latest
        try:
            if len(parts) != 5 or parts[:2] != ["motionmesh", "models"] or parts[4] != "latest":
                raise ConfigError("not a latest key")
            robot, task = check_task_name(parts[2]), check_task_name(parts[3])  # no wildcard, no "..", no "."
        except ConfigError:
            self.faults["foreign_keys"] += 1  # a wildcard, or a key that is no robot's and task's
            return
        try:
            newest = self._newest(robot, task)
        except Exception as exc:  # noqa: BLE001 - a damaged store answers nothing, and is said
            self.faults[f"latest: {type(exc).__name__}"] += 1
            log.warning("newest model of %s/%s not served: %s", robot, task, exc)
            return
        if newest is not None:
            data, header = newest
            query.reply(keys.model_latest(robot, task), data, attachment=encode_json(header))

    def _newest(self, robot: str, task: str):
        """(bytes, header) of the store's newest model of (robot, task), cached by its file."""
        entries = self.store.index(robot, task)
        if not entries:
            return None
        cached = self._latest.get((robot, task))
        if cached is not None and cached[0] == entries[-1]["file"]:
            return cached[1]
        model = self.store.latest(robot, task)
        if model is None:
            return None
        newest = (model.to_bytes(), self._header(model))
        self._latest[(robot, task)] = (entries[-1]["file"], newest)
        return newest

    def _on_job(self, query) -> None:
        if str(query.key_expr) != keys.learning_jobs():
            self.faults["foreign_keys"] += 1
            return
        now = time.monotonic()
        while self._taken and now - self._taken[0] > 60.0:
            self._taken.popleft()
        if len(self._taken) >= self.config.jobs_per_minute:
            self.jobs_refused["rate"] += 1
            query.reply(query.key_expr, encode_json({"ok": False, "error": f"busy: more than "
                                                     f"{self.config.jobs_per_minute} jobs this minute"}))
            return
        if query.payload is not None and len(query.payload) > MAX_JOB_BYTES:
            self.jobs_refused["malformed"] += 1
            query.reply(query.key_expr, encode_json({"ok": False, "error": f"a job is at most {MAX_JOB_BYTES} bytes"}))
            return
        try:
            job = self._check_job(decode_json(query.payload.to_bytes() if query.payload is not None else b"", "job"),
                                  self.demos_root)
        except (WireError, MotionMeshError) as exc:
            self.jobs_refused["malformed"] += 1
            query.reply(query.key_expr, encode_json({"ok": False, "error": str(exc)}))
            return
        except Exception as exc:  # a job no check foresaw: refused, said and counted; the service goes on
            self.jobs_refused["internal"] += 1
            log.warning("job refused: %s: %s", type(exc).__name__, exc)
            query.reply(query.key_expr, encode_json({"ok": False, "error": f"job refused ({type(exc).__name__})"}))
            return
        try:
            self._jobs.put_nowait(job)
        except queue.Full:
            self.jobs_refused["busy"] += 1
            query.reply(query.key_expr, encode_json({"ok": False, "error": f"busy: {JOBS_QUEUED} jobs wait already"}))
            return
        self._taken.append(now)
        self._publish_progress(job["job"], state="queued")
        query.reply(query.key_expr, encode_json({"ok": True, "job": job["job"]}))

    @staticmethod
    def _check_job(request: dict, demos_root: Path) -> dict:
        from learning.demos.loader import find_demonstration_files
        from learning.settings import load_learn_settings
        from motionmesh.config import check_task_name, known_scenarios, scenario_from_text, shipped_scenarios

        scenario, robot, text = request.get("scenario"), request.get("robot", "hrp4"), request.get("scenario_toml")
        if text is not None:  # a task of the user's, by content (a path is the user's machine's, not ours)
            if not isinstance(text, str) or len(text.encode()) > MAX_SCENARIO_BYTES:
                raise MotionMeshError(f"a job's scenario_toml must be a scenario file's text of at most "
                                      f"{MAX_SCENARIO_BYTES} bytes")
            check_task_name(scenario, "a job's scenario")
            task = scenario_from_text(text, f"job scenario {scenario}", scenario)
            if task.name != scenario:
                raise MotionMeshError(f"the job's scenario file names its task {task.name!r}, not {scenario!r}")
            shipped = shipped_scenarios().get(scenario)
            if shipped is not None and shipped.read_text() != text:  # its models would replace the shipped task's
                raise MotionMeshError(f"the job's scenario file names its task {scenario!r}, as the shipped "
                                      f"{shipped.name} with other text: give it another name")
        elif not isinstance(scenario, str) or scenario not in known_scenarios():
            raise MotionMeshError(f"unknown scenario {scenario!r} (known: {', '.join(known_scenarios())}; another "
                                  f"task's job carries its file's text as scenario_toml)")
        if not isinstance(robot, str) or robot not in known_robots():
            raise MotionMeshError(f"unknown robot {robot!r} (known: {', '.join(known_robots())}; a robot folder is "
                                  f"given to the service by `learning-service --robot PATH`)")
        demos = request.get("demos")
        if not isinstance(demos, (str, list)) or not demos:
            raise MotionMeshError("a job needs 'demos': a folder or a list of demonstration files")
        paths = [demos] if isinstance(demos, str) else [str(p) for p in demos]
        if len(paths) > MAX_JOB_FILES or not all(isinstance(p, str) and 0 < len(p) < 4096 for p in paths):
            raise MotionMeshError(f"a job's demos are a folder or at most {MAX_JOB_FILES} files")
        for path in paths:  # before anything looks at them: the reply says nothing of other paths
            resolved = Path(path).resolve()
            if not resolved.is_relative_to(demos_root):
                raise MotionMeshError(f"a job's demonstrations must lie under the service's demos root "
                                      f"({demos_root}); {path!r} does not")
        if not find_demonstration_files(paths):
            raise MotionMeshError(f"no demonstration files in {', '.join(paths)}")
        settings = request.get("settings", {}) or {}
        if not isinstance(settings, dict):
            raise MotionMeshError(f"a job's settings must be a table of {', '.join(JOB_SETTINGS)}, got {settings!r}")
        unknown = sorted(set(settings) - set(JOB_SETTINGS))
        if unknown:
            raise MotionMeshError(f"unknown job settings {unknown} (known: {', '.join(JOB_SETTINGS)})")
        load_learn_settings(**settings)  # their types and ranges: refused now, not in the worker
        return {"job": uuid.uuid4().hex[:12], "paths": paths, "scenario": scenario, "scenario_toml": text,
                "robot": robot, "settings": settings}

    # -- the worker ---------------------------------------------------------------------------
    def _work(self) -> None:
        while not self.stop_event.is_set():
            try:
                job = self._jobs.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                import zenoh

                model = self._train(job)
                entry = self.store.add(model)
                # blocking: a 15 MB model on a busy link waits for room instead of being dropped
                # without a word (a controller that misses it anyway asks for the newest)
                self._session.put(keys.model(model.robot, model.scenario), model.to_bytes(),
                                  attachment=encode_json(self._header(model, entry["version"])),
                                  congestion_control=zenoh.CongestionControl.BLOCK)
                # announced after the model: a controller that did not receive it asks for it by this
                self._publish_progress(job["job"], state="done", version=entry["version"], model_id=model.model_id,
                                       robot=model.robot, task=model.scenario)
            except MotionMeshError as exc:
                self._publish_progress(job["job"], state="failed", error=str(exc))
            except Exception as exc:  # noqa: BLE001 - a job never kills the service
                log.exception("job %s failed", job["job"])
                self._publish_progress(job["job"], state="failed", error=f"internal error: {type(exc).__name__}: {exc}")

    def _train(self, job: dict):
        from learning.pipeline import learn
        from learning.settings import load_learn_settings

        settings = load_learn_settings(**job["settings"])

        def progress(stage: str, total: int):
            done = [0]
            self._publish_progress(job["job"], state="running", stage=stage, done=0, total=total)

            def tick(n: int = 1) -> None:
                done[0] += n
                if done[0] == total or done[0] % max(total // 20, 1) == 0:
                    self._publish_progress(job["job"], state="running", stage=stage, done=done[0], total=total)
            return tick

        from motionmesh.config import load_scenario, scenario_from_text

        text = job.get("scenario_toml")
        scenario = (scenario_from_text(text, f"job scenario {job['scenario']}", job["scenario"]) if text is not None
                    else load_scenario(job["scenario"]))
        return learn([Path(p) for p in job["paths"]], scenario, job["robot"], settings, progress)

    def _header(self, model, version: int | None = None) -> dict:
        """The model's wire header: its id, robot, task, version and, signed by this service's key
        or by whoever signed it before (the store's index), its signature."""
        entries = self.store.index(model.robot, model.scenario)
        entry = next((e for e in entries if e.get("model_id") == model.model_id), {})
        if version is None:
            version = entry.get("version")
        header = {"model_id": model.model_id, "robot": model.robot, "task": model.scenario, "version": version}
        signature = self.signer.sign(model.model_id) if self.signer is not None else entry.get("signature")
        if signature is not None:
            header["signature"] = signature
        return header

    def _publish_progress(self, job: str, **fields) -> None:
        try:
            self._progress.put(encode_json({"job": job, **fields}))
        except Exception:  # closing
            pass
