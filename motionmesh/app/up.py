"""``motionmesh up``: the whole system as separate processes on loopback Zenoh, supervised.

The supervisor (this process):

1. holds the one endpoint where the peers meet (``tcp/127.0.0.1:7447`` by default), so any
   service may die without cutting the others apart (with ``--zenoh-config``, a router holds
   it and every process, up too, is its client);
2. starts the learning service (its store in ``DIR/models``) and, unless ``--model`` is given,
   has it learn the scenario from generated demonstrations (or ``--demos``): a job on the wire;
3. starts the robot bridge (PyBullet, the model's scene) and the controller, which gets the
   model from the learning service and starts the motion at robot time 0.5 s;
4. restarts a service that dies (counted in ``summary.json``'s ``restarts``), after a backoff
   that doubles with each restart of the last minute; a restarted controller joins the motion at
   the robot's current time; the run goes on. A service restarted :data:`MAX_RESTARTS_PER_MINUTE`
   times within a minute is a storm: up stops the robot (an estop) and ends the run, the reason
   in ``summary.json``'s ``ended``. SIGTERM and SIGINT do the same. Each service runs in its own
   process group and gets a parent-death signal, so up killed with SIGKILL takes them along;
5. records the robot's states from the wire and, when the bridge's duration is over, writes
   ``DIR/summary.json``: the reproduction's metrics, the controller's and the bridge's counters,
   and whether the task succeeded; each service's log is in ``DIR/logs/``.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from controller.config import ControllerConfig as _ControllerConfig
from motionmesh.app.reproduce import START_AT_S  # a run of the services starts as a reproduction does
from motionmesh.errors import MotionMeshError
from motionmesh.wire import WireError, decode_command, decode_json, decode_state, encode_json, keys
from motionmesh.wire.queries import token_alive
from motionmesh.wire.session import DEFAULT_ENDPOINT, open_session

#: Robot time after the motion's last frame before the run ends, s.
TAIL_S = 1.0
#: Robot time a run without ``--duration`` may go on past its plan while the motion is not done,
#: s: a restarted controller rejoins where the robot is (``controller.rejoin``), so the motion
#: ends later than planned by however long the restart took; past this the robot has stood held
#: long enough and the run ends anyway.
RESTART_ALLOWANCE_S = 20.0
#: How long a stopping service gets before it is killed, s.
STOP_GRACE_S = 5.0
#: A service's first restart waits this long, each further one of the last minute twice as long
#: (at most :data:`RESTART_BACKOFF_MAX_S`), s: a message that kills a service at once must not
#: become a storm of restarts.
RESTART_BACKOFF_S = 0.5
RESTART_BACKOFF_MAX_S = 8.0
#: Restarts of one service within a minute that end the run, the robot stopped.
MAX_RESTARTS_PER_MINUTE = 5
#: The environment variable that tells a service which process it must die with.
DIE_WITH_PARENT_ENV = "MOTIONMESH_DIE_WITH"
#: How long the recorder gets, stopped last: it writes what it has queued, which on a loaded
#: machine can be most of the run (killed after 5 s, it left files without rerun's footer), s.
RECORDER_GRACE_S = 120.0


@dataclass
class UpSettings:
    """What ``motionmesh up`` varies (each maps to one option)."""

    scenario: str = "box"
    robot: str = "hrp4"
    object_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    demos: str | None = None
    model: str | None = None
    duration_s: float | None = None
    lockstep: bool = False
    out: str | None = None
    endpoint: str = DEFAULT_ENDPOINT
    demo_count: int = 5
    settle_s: float | None = None
    quiet: bool = False
    physics_step_s: float | None = None
    solver_iterations: int | None = None
    config: str | None = None
    live: str | None = None
    zenoh_config: str | None = None
    backend: str = "pybullet"
    ros2_mode: str | None = None
    ros2_connect: str | None = None
    dry_run: bool = False
    #: the method's options given as flags (:class:`controller.config.ControllerConfig` fields),
    #: over ``config``'s ``[controller]`` table
    method: dict = field(default_factory=dict)

    def controller_config(self):
        """The controller's settings this run gives it: ``config``'s ``[controller]`` table (or
        the defaults) with the method's flags over it."""
        from controller.config import ControllerConfig
        from motionmesh.config import section_from_toml, sections_in_toml

        has_table = self.config is not None and "controller" in sections_in_toml(self.config, SERVICE_SECTIONS)
        config = section_from_toml(self.config, "controller", ControllerConfig) if has_table else ControllerConfig()
        return replace(config, **self.method)

    @property
    def settle(self) -> float:
        """The move onto the motion's first frame, s: :data:`SETTLE_S`, or on a robot the slow
        :data:`ROBOT_SETTLE_S`."""
        if self.settle_s is not None:
            return self.settle_s
        return ROBOT_SETTLE_S if self.backend == "ros2" else SETTLE_S


#: The settle onto the motion's first frame in the simulation, s (the controller's default, as
#: ``reproduce``'s).
SETTLE_S = _ControllerConfig.settle_s
#: On a robot, s of motion time: a slow first move from wherever it stands, played at the ros2
#: backend's quarter speed (8 s: its minimum-jerk ramp moves a joint 1 rad at 0.23 rad/s at most).
ROBOT_SETTLE_S = 2.0

#: Where a viewer spawned by ``up --live`` listens (rerun's default gRPC port).
LIVE_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"


def live_viewer(live: str | None) -> str | None:
    """The address the recorder streams to: ``live`` itself, or for ``"spawn"`` a rerun viewer
    started here (a one-line error where no display exists)."""
    if live is None or live != "spawn":
        return live
    check_display()
    viewer = Path(sys.executable).parent / "rerun"
    subprocess.Popen([str(viewer if viewer.exists() else "rerun")], stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL, start_new_session=True)  # the user's window: it outlives the run
    time.sleep(2.0)  # its server comes up before the recorder connects
    return LIVE_VIEWER_URL


def check_display() -> None:
    """A one-line error where ``up --live`` could open no viewer window."""
    from motionmesh.recording import display_missing

    if display_missing():
        raise MotionMeshError("--live: no display here to open a viewer on (DISPLAY and WAYLAND_DISPLAY are unset); "
                              "give the address of a viewer elsewhere (--live rerun+http://HOST:9876/proxy), or open "
                              "run.rrd afterwards")


#: How long a service may take to come up (its imports and session, on a loaded machine), s.
SERVICE_START_TIMEOUT_S = 120.0
#: The controller's name in the system ``up`` runs: its own recorder and the recorder service
#: listen to this one's telemetry, whatever a config file names it.
CONTROLLER_NAME = "main"
#: A services file's sections and the config object each one builds (``motionmesh up --config``).
SERVICE_SECTIONS = ("learning", "recorder", "bridge", "controller")


def check_services_config(path) -> dict[str, list[str]]:
    """``--config FILE`` for each service whose section ``path`` holds, every section parsed
    first so that a bad value is one line before anything starts."""
    from controller.config import ControllerConfig
    from learning.service import LearningConfig
    from motionmesh.config import section_from_toml, sections_in_toml
    from motionmesh.errors import ConfigError
    from recorder.service import RecorderConfig
    from robot_bridge.service import BridgeConfig

    classes = dict(zip(SERVICE_SECTIONS, (LearningConfig, RecorderConfig, BridgeConfig, ControllerConfig)))
    from robot_bridge.backend import DEFAULT_PERIOD_S
    from robot_bridge.pybullet_backend import check_physics

    present = sections_in_toml(path, SERVICE_SECTIONS)
    for name in present:
        config = section_from_toml(path, name, classes[name])
        if name == "bridge":
            try:
                check_physics(DEFAULT_PERIOD_S, config.physics_step_s, config.solver_iterations)
            except MotionMeshError as exc:
                raise ConfigError(f"{path}: [bridge]: {exc}") from None
    return {name: (["--config", str(Path(path).resolve())] if name in present else []) for name in SERVICE_SECTIONS}


@dataclass
class _Service:
    name: str
    argv: list[str]
    log: Path
    process: subprocess.Popen | None = None
    restarts: int = 0
    exits: list = field(default_factory=list)
    restarted_at: list = field(default_factory=list)  # when, monotonic s
    due: float | None = None  # when the dead service is started again (its backoff)

    def last_line(self) -> str:
        """The last line its log says (``""``: none yet)."""
        if not self.log.exists():
            return ""
        lines = [line.strip() for line in self.log.read_text(errors="replace").splitlines() if line.strip()]
        return lines[-1] if lines else ""


class Supervisor:
    """Starts, watches and restarts the services (module docstring)."""

    def __init__(self, settings: UpSettings, out: Path):
        self.settings = settings
        self.out = out
        (out / "logs").mkdir(parents=True, exist_ok=True)
        self.services: dict[str, _Service] = {}
        self.killed: list[str] = []  # the services stop_all had to kill
        self._stopping = False
        self.storm: str | None = None  # why the run must end: a service restarted too often

    def say(self, text: str) -> None:
        if not self.settings.quiet:
            print(f"up: {text}", file=sys.stderr, flush=True)

    def start(self, name: str, argv: list[str]) -> None:
        service = _Service(name, argv, self.out / "logs" / f"{name}.log")
        self.services[name] = service
        self._spawn(service)

    def _spawn(self, service: _Service) -> None:
        log = open(service.log, "ab")
        # the service dies with up (motionmesh.app.cli sets the parent-death signal), and runs in
        # its own process group: a terminal's Ctrl-C reaches up alone, which stops them in order
        env = {**os.environ, "PYTHONUNBUFFERED": "1", DIE_WITH_PARENT_ENV: str(os.getpid())}
        service.process = subprocess.Popen([sys.executable, "-m", "motionmesh", *service.argv], stdout=log,
                                           stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                           start_new_session=True)
        service.due = None
        log.close()

    def watch(self, keep_running: tuple[str, ...]) -> str | None:
        """Restart the ``keep_running`` services that died, each after its backoff; the name of
        another that exited. Too many restarts of one within a minute set :attr:`storm`."""
        now = time.monotonic()
        for name, service in self.services.items():
            code = service.process.poll()
            if code is None:
                continue
            if name in keep_running and not self._stopping:
                if service.due is None:  # just found dead
                    service.exits.append(code)
                    service.restarted_at = [t for t in service.restarted_at if now - t < 60.0]
                    if len(service.restarted_at) >= MAX_RESTARTS_PER_MINUTE:
                        self.storm = (f"{name} died {len(service.restarted_at) + 1} times within a minute (exit "
                                      f"{code}; see {service.log})")
                        return name
                    wait = min(RESTART_BACKOFF_S * 2 ** len(service.restarted_at), RESTART_BACKOFF_MAX_S)
                    service.due = now + wait
                    self.say(f"{name} exited ({code}); restarting it in {wait:g} s (see {service.log})")
                if now >= service.due:
                    service.restarts += 1
                    service.restarted_at.append(now)
                    self._spawn(service)
            else:
                return name
        return None

    def wait_until_alive(self, hub, name: str, timeout_s: float) -> None:
        """Wait for service ``name``'s liveliness token on ``hub``'s session; a service that
        exits or stays silent meanwhile is a one-line error naming its log."""
        service, key = self.services[name], keys.alive_any(name)
        deadline = time.monotonic() + timeout_s
        while not token_alive(hub, key, timeout_s=1.0):
            if service.process.poll() is not None or time.monotonic() > deadline:
                said = service.last_line()
                state = (f"exited ({service.process.returncode})" if service.process.poll() is not None
                         else f"did not come up within {timeout_s:g} s")
                raise MotionMeshError(f"the {name} {state}{': ' + said if said else ''}: see {service.log}")
            time.sleep(0.1)

    def stop(self, name: str, grace_s: float | None = None) -> int | None:
        """SIGTERM, then SIGKILL after ``grace_s`` (:data:`STOP_GRACE_S`; noted in
        :attr:`killed`); its exit code."""
        grace_s = STOP_GRACE_S if grace_s is None else grace_s
        service = self.services.get(name)
        if service is None or service.process is None:
            return None
        process = service.process
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(grace_s)
            except subprocess.TimeoutExpired:
                self._kill_group(process)
                process.wait()
                self.killed.append(name)
                self.say(f"{name} did not stop within {grace_s:g} s: killed (see {service.log})")
        return process.returncode

    @staticmethod
    def _kill_group(process: subprocess.Popen) -> None:
        """SIGKILL the service's process group (its own: ``start_new_session``), the last resort,
        and the process itself (one not leading a group of its own was missed, and waited for)."""
        try:
            os.killpg(process.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        process.kill()

    def stop_all(self) -> None:
        """Every service, the recorder last and with :data:`RECORDER_GRACE_S` to write."""
        self._stopping = True
        for name in [n for n in self.services if n != "recorder"]:
            self.stop(name)
        if "recorder" in self.services and self.services["recorder"].process.poll() is None:
            self.say("the recorder is writing what it has heard")
            self.stop("recorder", RECORDER_GRACE_S)


class _Recorder:
    """The run's states, status and telemetry from the wire (Zenoh threads write, the
    supervisor reads at the end)."""

    def __init__(self, session, robot: str, controller: str = CONTROLLER_NAME):
        from motionmesh.robots.registry import load_robot

        self.states: list = []
        self.commands: dict = {}  # seq of the state answered -> the joint targets (the newest answer)
        self._joints = len(load_robot(robot).joint_names)
        self.bridge_status: dict | None = None
        self.telemetry: dict | None = None
        self.done_at_s: float | None = None  # the robot time the controller's motion was done at
        self.progress: list[dict] = []
        self._subs = [
            session.declare_subscriber(keys.robot_state(robot), self._on_state),
            session.declare_subscriber(keys.robot_command(robot), self._on_command),
            session.declare_subscriber(keys.robot_status(robot), lambda s: self._keep("bridge_status", s)),
            session.declare_subscriber(keys.controller_telemetry(controller), lambda s: self._keep("telemetry", s)),
            session.declare_subscriber(keys.learning_progress(), lambda s: self.progress.append(decode_json(s.payload.to_bytes()))),
        ]

    def _on_state(self, sample) -> None:
        state = decode_state(sample.payload.to_bytes())
        if self.states and state.seq <= self.states[-1].seq:
            return  # the bridge repeats its first state until a controller answers
        self.states.append(state)

    def _on_command(self, sample) -> None:
        try:
            command = decode_command(sample.payload.to_bytes(), self._joints)
        except WireError:
            return  # the bridge counts what it cannot read; so does the summary's bridge section
        if np.isfinite(command.joint_positions).all():
            self.commands[int(command.seq)] = command.joint_positions

    def motion_over(self, tail_s: float) -> bool:
        """Whether the robot's clock is ``tail_s`` past the robot time at which the controller's
        telemetry says its motion reached the last frame (:attr:`done_at_s`, s)."""
        done_at = (self.telemetry or {}).get("done_at_s")
        if self.done_at_s is None and isinstance(done_at, (int, float)) and math.isfinite(done_at):
            self.done_at_s = float(done_at)
        return self.done_at_s is not None and bool(self.states) and self.states[-1].time_s >= self.done_at_s + tail_s

    def wait_for_last_tick(self, timeout_s: float, give_up=lambda: False) -> bool:
        """Wait until up has heard the bridge's last state (seq ``states_sent - 1``) and the
        controller's telemetry reports its tick (its counts lag by up to a telemetry period);
        False if it did not within ``timeout_s`` or ``give_up()`` says it never will (the
        controller is gone). A state up missed on the way (a link cut) is not waited for: it
        never comes (on main, a router cut that lost one kept a lockstep run waiting 30 s)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not give_up():
            if self.last_tick_heard():
                return True
            time.sleep(0.05)
        return False

    def last_tick_heard(self) -> bool:
        """Up has heard the bridge's last state and the controller's tick of it (whatever the
        status and telemetry hold: a field of another type is not yet)."""
        tick = (self.telemetry or {}).get("tick")
        seq = tick.get("seq") if isinstance(tick, dict) else None
        sent = (self.bridge_status or {}).get("states_sent")
        if not self.states or not all(isinstance(v, int) and not isinstance(v, bool) for v in (seq, sent)):
            return False
        return self.states[-1].seq >= sent - 1 and seq >= self.states[-1].seq

    def _keep(self, name: str, sample) -> None:
        setattr(self, name, decode_json(sample.payload.to_bytes()))


#: The processes of a run, each with its own Zenoh session (and, under access control, its own
#: identity: ``DIR/<name>.json5`` of ``motionmesh acl init DIR``).
ZENOH_IDENTITIES = ("up", "learning", "recorder", "bridge", "controller")


def service_zenoh_configs(path: str) -> dict[str, str]:
    """The Zenoh config file of each process in :data:`ZENOH_IDENTITIES`: ``path`` for all, or,
    for a folder, its ``<name>.json5`` each (``motionmesh acl init``: one user per service); a
    missing or unreadable one is a one-line error before anything starts."""
    from motionmesh.wire.session import session_config

    folder = Path(path)
    files = {name: folder / f"{name}.json5" if folder.is_dir() else folder for name in ZENOH_IDENTITIES}
    for file in set(files.values()):
        session_config(config_file=file)  # a ConfigError naming the file
    return {name: str(file.resolve()) for name, file in files.items()}


def default_out() -> Path:
    return Path("runs") / datetime.datetime.now().strftime("%Y-%m-%d-%H%M%S")


def run_up(settings: UpSettings, on_watch=None) -> Path:
    """The whole run (module docstring); returns the path of ``summary.json``.

    ``on_watch(supervisor, recorder)``: called at every watch while the motion runs (tests)."""
    from controller.build import check_model_fits
    from motionmesh.app.services import method_argv, robot_argv
    from motionmesh.model_artifact import load_model
    from motionmesh.robots.registry import load_robot
    from robot_bridge.service import simulated_scene

    out = Path(settings.out) if settings.out else default_out()
    if out.exists() and any(out.iterdir()):
        raise MotionMeshError(f"--out {out} is not empty: give a new folder")
    from robot_bridge.backend import DEFAULT_PERIOD_S
    from robot_bridge.pybullet_backend import check_physics

    if settings.backend == "ros2" and (settings.physics_step_s is not None or settings.solver_iterations is not None):
        raise MotionMeshError("--physics-step and --solver-iterations are the simulation's: a robot has its own physics")
    if settings.backend != "ros2" and (settings.dry_run or settings.ros2_mode or settings.ros2_connect):
        raise MotionMeshError("--dry-run, --ros2-mode and --ros2-connect need --backend ros2")
    check_physics(DEFAULT_PERIOD_S, settings.physics_step_s, settings.solver_iterations)
    configs = check_services_config(settings.config) if settings.config else {name: [] for name in SERVICE_SECTIONS}
    from controller.config import CONSTRAINTS_OFF_NEEDS_KINEMATIC
    from motionmesh.app.reproduce import ReproductionSettings
    from motionmesh.config import use_scenario
    from robot_bridge.service import SEATED_ROBOT_REFUSED

    settings.scenario = use_scenario(settings.scenario)  # a file's path: its task's name from here on

    controller = settings.controller_config()
    if not controller.constraints:
        raise MotionMeshError(CONSTRAINTS_OFF_NEEDS_KINEMATIC)
    if controller.posture == "sitting" and settings.backend == "ros2":
        raise MotionMeshError(SEATED_ROBOT_REFUSED)
    ReproductionSettings.of(controller, settings.object_offset, physics=True)  # the box's offset: before anything runs
    if settings.live == "spawn":
        check_display()
    elif settings.live is not None:
        from recorder.service import RecorderConfig

        RecorderConfig(live_url=settings.live)  # a bad address: one line before anything starts
    model = None
    if settings.model is not None:
        model = load_model(settings.model)
        if model.robot != settings.robot or model.scenario != settings.scenario:
            raise MotionMeshError(f"{settings.model} is a {model.scenario} model for {model.robot}, not "
                                  f"{settings.scenario} for {settings.robot}")
        check_model_fits(model, controller)
    robot = load_robot(settings.robot)
    if model is not None:
        # a box inside the robot, a seated box task: refused before anything runs
        simulated_scene(model, robot, settings.object_offset, controller.posture)
    if settings.zenoh_config is not None:  # through a router: up is one more client of it
        zenoh_configs = service_zenoh_configs(settings.zenoh_config)
        hub = open_session(config_file=zenoh_configs["up"])
        wire = {name: ["--zenoh-config", path] for name, path in zenoh_configs.items()}
    else:
        hub = open_session(connect="", listen=settings.endpoint)  # a taken port is a one-line error
        wire = {name: ["--connect", settings.endpoint] for name in ZENOH_IDENTITIES}
    out.mkdir(parents=True, exist_ok=True)
    from motionmesh.signing import generate_keys

    # the run's own key pair: its learning service signs the models, its controller trusts only them
    private_key, public_key = generate_keys(out / "keys", f"up-{os.getpid()}-{time.time_ns()}")
    supervisor = Supervisor(settings, out)
    ended_early = None  # why the run ended before the motion's end
    bridge_failed = None  # how the bridge failed, if it did
    handlers = {}  # SIGTERM and SIGINT stop the robot and the services in order, and write the summary
    if threading.current_thread() is threading.main_thread():
        _interrupted.clear()
        handlers = {number: signal.signal(number, _interrupt) for number in (signal.SIGTERM, signal.SIGINT)}
    recorder = _Recorder(hub, settings.robot)
    try:
        store = out / "models"
        if model is not None:
            from learning.model_store import ModelStore

            ModelStore(store).add(model)
        robot_arg = robot_argv(settings.robot)  # a robot folder given by path: each service gets the folder
        demos = Path(settings.demos if settings.demos is not None else out / "demos").resolve()
        root = demos if settings.demos is None or demos.is_dir() else demos.parent  # the job's demonstrations only
        supervisor.start("learning", ["learning-service", "--store", str(store), "--robot", robot_arg,
                                      "--demos-root", str(root), "--sign-key", str(private_key),
                                      *configs["learning"], *wire["learning"]])
        # answering before the others ask it for the newest model (a recorder that asked first
        # drew the mesh from 1.4 s on instead of 0.5 s)
        supervisor.wait_until_alive(hub, "learning", SERVICE_START_TIMEOUT_S)
        if model is None:
            model = _learn_on_the_wire(hub, supervisor, recorder, settings, out)
        check_model_fits(model, controller)
        simulated_scene(model, robot, settings.object_offset, controller.posture)  # checked before it moves
        model_file = _store_file(store, model)
        supervisor.say(f"model {model.model_id[:12]}: {model.n_frames / model.rate_hz:.1f} s of motion, "
                       f"{model.n_edges} edges")
        duration = settings.duration_s
        ends_when_done = duration is None  # at the motion's end (the controller's word), however late
        if ends_when_done:
            speed = _playback_speed(settings)
            planned = START_AT_S + (settings.settle + model.n_frames / model.rate_hz) / speed + TAIL_S
            duration = planned + RESTART_ALLOWANCE_S  # the bridge's own end: the motion never finished
        # first: it waits for the bridge's meta, and hears every state from the first on
        url = live_viewer(settings.live)
        live = ["--live", url] if url else []
        supervisor.start("recorder", ["recorder", "--robot", robot_arg, "--scenario", settings.scenario,
                                      "--controller", CONTROLLER_NAME,
                                      "--out", str(out / "run.rrd"), *configs["recorder"], *live, *wire["recorder"]])
        # its subscribers are declared once it is alive: the robot's clock starts with it listening
        supervisor.wait_until_alive(hub, "recorder", SERVICE_START_TIMEOUT_S)
        offset = ",".join(f"{v:g}" for v in settings.object_offset)
        supervisor.start("bridge", ["bridge", "--robot", robot_arg, "--scene-model", str(model_file),
                                    f"--object-offset={offset}", "--duration", f"{duration:g}",
                                    "--wait-for-controller", "120",
                                    "--posture", controller.posture,
                                    "--lockstep" if settings.lockstep else "--no-lockstep", *_physics_flags(settings),
                                    *_backend_flags(settings),
                                    *configs["bridge"], *wire["bridge"]])
        supervisor.start("controller", ["controller", "--name", CONTROLLER_NAME, "--robot", robot_arg,
                                        "--scenario", settings.scenario, "--trusted-key", str(public_key),
                                        "--start-at", f"{START_AT_S:g}", "--settle", f"{settings.settle:g}",
                                        *configs["controller"], *method_argv(settings.method),
                                        *wire["controller"]])
        if settings.backend == "ros2":
            supervisor.say(f"on the ros2_control robot at {settings.ros2_connect or 'the [bridge.ros2] endpoint'}"
                           f"{' (DRY RUN: no command is sent)' if settings.dry_run else ''}")
        length = (f"the motion ({planned:.1f} s of robot time; up to {RESTART_ALLOWANCE_S:g} s more if a restart "
                  f"delays it)" if ends_when_done else f"{duration:.1f} s of robot time")
        supervisor.say(f"running {length} ({'lockstep' if settings.lockstep else 'real time'}); logs in {out / 'logs'}")
        try:
            while True:
                ended = supervisor.watch(keep_running=("controller", "learning", "recorder"))
                if supervisor.storm is not None:
                    ended_early = f"restart storm: {supervisor.storm}"
                    break
                if ended == "bridge":
                    break
                if ends_when_done and recorder.motion_over(TAIL_S):
                    supervisor.stop("bridge")  # it publishes its final status, and exits 0
                    break
                if on_watch is not None:
                    on_watch(supervisor, recorder)
                time.sleep(0.1)
        except _Interrupted as exc:
            ended_early = f"stopped by {exc}"
        bridge = supervisor.services["bridge"]
        if ended_early is not None:
            supervisor.say(f"{ended_early}: stopping the robot and the services")
            _stop_the_robot(hub, robot.name, recorder)
        elif bridge.process.returncode != 0:  # the run's record up to it still goes into summary.json
            said = bridge.last_line()
            bridge_failed = (f"the robot bridge failed (exit {bridge.process.returncode}"
                             f"{': ' + said if said else ''}): see {bridge.log}")
        # the telemetry counted the last state's tick (at once, if it has; a loaded machine's
        # lockstep run may take seconds)
        controller_gone = lambda: supervisor.services["controller"].process.poll() is not None  # noqa: E731
        if ended_early is None and bridge_failed is None and not recorder.wait_for_last_tick(30.0 if settings.lockstep else 3.0,
                                                                   give_up=controller_gone):
            supervisor.say("the controller's telemetry did not reach the last state: its counts in summary.json lag")
    finally:
        supervisor.stop_all()
        hub.close()
        for number, handler in handlers.items():
            signal.signal(number, handler)
    summary = _summary(model, settings, recorder, supervisor)
    summary["ended"] = ended_early or bridge_failed or "done"
    path = out / "summary.json"
    from motionmesh.atomic_file import write_atomic

    write_atomic(path, json.dumps(summary, indent=2, default=_jsonable) + "\n")
    if bridge_failed is not None:
        raise MotionMeshError(f"{bridge_failed} (summary: {path})")
    if ended_early is not None:
        raise MotionMeshError(f"the run ended early, the robot stopped ({ended_early}): see {path}")
    return path


class _Interrupted(MotionMeshError):
    """SIGTERM or SIGINT reached up (while the robot runs: caught, the robot stopped, the summary
    written; before: the services stopped, one line)."""


def _interrupt(number, _frame) -> None:
    """The first SIGTERM or SIGINT ends the run; later ones are ignored (Ctrl-C twice, or a
    supervisor's repeat): raised again, one broke off the robot's stop and the services' stop
    in order, wherever it landed."""
    if not _interrupted:
        _interrupted.append(number)
        raise _Interrupted(signal.Signals(number).name)


_interrupted: list[int] = []  # the signal that ended this run (up's handlers are its process's)


def _stop_the_robot(hub, robot: str, recorder: "_Recorder", timeout_s: float = 2.0) -> None:
    """Estop the robot from up's session, and wait (at most ``timeout_s``) for the bridge's status
    to say it is stopped, before the services are stopped."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        hub.put(keys.robot_estop(robot), b"up")
        if (recorder.bridge_status or {}).get("mode") == "stopped":
            return
        time.sleep(0.1)


def _physics_flags(settings: UpSettings) -> list[str]:
    flags = [] if settings.physics_step_s is None else ["--physics-step", f"{settings.physics_step_s:g}"]
    return flags + ([] if settings.solver_iterations is None else ["--solver-iterations", str(settings.solver_iterations)])


def _playback_speed(settings: UpSettings) -> float:
    """How fast the controller plays the motion, as it decides (``ControllerConfig.speed``): the
    config's ``[controller] speed`` if it sets one, else the bridge's velocity scale (the ros2
    backend's ``[bridge.ros2]``, or its default; 1 in the simulation)."""
    from motionmesh.config import section_from_toml, sections_in_toml
    from robot_bridge.service import BridgeConfig

    speed = settings.controller_config().speed
    if speed is not None:
        return speed
    if settings.backend != "ros2":
        return 1.0
    sections = sections_in_toml(settings.config, SERVICE_SECTIONS) if settings.config else ()
    bridge = section_from_toml(settings.config, "bridge", BridgeConfig) if "bridge" in sections else BridgeConfig()
    return bridge.ros2.velocity_scale


def _backend_flags(settings: UpSettings) -> list[str]:
    if settings.backend != "ros2":
        return []
    flags = ["--backend", "ros2"]
    flags += [] if settings.ros2_mode is None else ["--ros2-mode", settings.ros2_mode]
    flags += [] if settings.ros2_connect is None else ["--ros2-connect", settings.ros2_connect]
    return flags + (["--dry-run"] if settings.dry_run else [])


def _store_file(store: Path, model) -> Path:
    from learning.model_store import ModelStore

    entries = ModelStore(store).index(model.robot, model.scenario)
    entry = next(e for e in entries if e.get("model_id") in (model.model_id, None))
    return store / model.robot / model.scenario / entry["file"]


def _learn_on_the_wire(hub, supervisor: Supervisor, recorder: _Recorder, settings: UpSettings, out: Path):
    """Generated demonstrations (or ``--demos``) learned by the learning service; the model."""
    from learning.model_store import ModelStore

    demos = settings.demos
    if demos is None:
        from learning.demos.generate import generate_demonstrations

        demos = str(out / "demos")
        supervisor.say(f"generating {settings.demo_count} {settings.scenario} demonstrations in {demos}")
        generate_demonstrations(settings.scenario, Path(demos), count=settings.demo_count, seed=0, progress=False)
    job = {"demos": demos, "scenario": settings.scenario, "robot": settings.robot}
    from motionmesh.config import load_scenario, shipped_scenarios

    task = load_scenario(settings.scenario)
    if task.name not in shipped_scenarios():  # a task of the user's travels by content, not by path
        job["scenario_toml"] = task.source
    from motionmesh.wire.queries import query_json

    reply = None
    deadline = time.monotonic() + 60.0
    while reply is None and time.monotonic() < deadline:  # the service may still be starting
        reply = query_json(hub, keys.learning_jobs(), job, timeout_s=2.0, service="learning")
        if reply is None:
            supervisor.watch(keep_running=("learning",))
            time.sleep(0.3)
    if reply is None:
        raise MotionMeshError(f"the learning service did not answer: see {supervisor.services['learning'].log}")
    if not reply.get("ok"):
        raise MotionMeshError(f"the learning service refused the job: {reply.get('error')}")
    supervisor.say(f"learning {settings.scenario} for {settings.robot} (job {reply['job']})")
    shown = None
    while True:
        mine = [p for p in recorder.progress if p.get("job") == reply["job"]]
        last = mine[-1] if mine else {}
        if last.get("state") == "done":
            return ModelStore(out / "models").latest(settings.robot, settings.scenario)
        if last.get("state") == "failed":
            raise MotionMeshError(f"learning failed: {last.get('error')}")
        if last.get("stage") and last.get("stage") != shown:
            shown = last["stage"]
            supervisor.say(f"  {shown}")
        supervisor.watch(keep_running=("learning",))
        time.sleep(0.2)


def _summary(model, settings: UpSettings, recorder: _Recorder, supervisor: Supervisor) -> dict:
    from robot_bridge.backend import DEFAULT_PERIOD_S

    telemetry = recorder.telemetry or {}
    bridge = recorder.bridge_status or {}
    summary = {"settings": {"scenario": settings.scenario, "robot": settings.robot,
                            "object_offset": list(settings.object_offset), "lockstep": settings.lockstep,
                            "model_id": model.model_id, "backend": settings.backend, "dry_run": settings.dry_run,
                            # what the controller said it ran (its telemetry), not what up asked for
                            "controller": telemetry.get("options")},
               "controller": {k: telemetry.get(k) for k in ("ticks", "missed", "missed_at", "tick_ms_p50", "tick_ms_p99",
                                                             "tick_ms_max", "worst_tick", "holds", "outcomes",
                                                             "edges_in_cost", "d_man", "faults", "rejoined", "stages_ms")},
               "bridge": {k: bridge.get(k) for k in ("states_sent", "commands_received", "commands_malformed",
                                                     "commands_applied", "commands_rejected",
                                                     "missed", "late_commands", "overruns", "command_latency_ms",
                                                     "loop_lateness_ms", "loop_worst", "missed_seqs", "step_ms", "publish_ms", "mode",
                                                     "tripped", "estops", "resets", "foreign_keys")},
               "motion_done_at_s": recorder.done_at_s,
               "restarts": {name: s.restarts for name, s in supervisor.services.items()},
               "killed_at_stop": list(supervisor.killed),
               "recordings": sorted(p.name for p in supervisor.out.glob("run*.rrd"))}
    summary["bridge"]["watchdog_holds"] = (bridge.get("safety") or {}).get("watchdog", 0)
    summary["bridge"]["robot_side"] = bridge.get("robot_side")
    # a robot's objects are not tracked: their poses are the scene's, so no task outcome is measured
    summary["task"] = _task(model, recorder.states, settings) if settings.backend != "ros2" else None
    # how long the objects were held: the grasp's (simulation) or the palms' estimate (a robot)
    held = [s.objects_held for s in recorder.states if s.objects_held is not None]
    summary["objects_held_s"] = sum(held) * DEFAULT_PERIOD_S if held else None
    summary.update(_robot_metrics(settings.robot, recorder.states, settings.controller_config().posture))
    summary["metrics"] = _motion_metrics(model, settings, recorder, telemetry) if settings.backend != "ros2" else None
    return summary


def _motion_metrics(model, settings: UpSettings, recorder: _Recorder, telemetry: dict) -> dict | None:
    """``reproduce``'s ``metrics.json`` of this run, by the same code (:func:`motionmesh.app.reproduce.metrics`
    over :func:`~motionmesh.app.reproduce.recording_from_states`): the model's frames as the robot
    measured them. A reduced mesh is scored against the full mesh's run (Fig. 7's point error),
    which ``reproduce`` drives in process on the simulated robot: the same controller core through
    the same backend, so in lockstep the very run this one would have been with every edge. A run
    that did not reach every frame has an ``error`` instead."""
    from controller.core import PHASE_HOLDS
    from motionmesh.app.reproduce import (MotionTimes, ReproductionSettings, metrics, recording_from_states,
                                          reproduce)
    from robot_bridge.backend import DEFAULT_PERIOD_S
    from motionmesh.config import model_box_size
    from robot_bridge.scene import box_corner_offsets

    config = replace(settings.controller_config(), settle_s=settings.settle)
    run = ReproductionSettings.of(config, settings.object_offset, physics=True)
    times = MotionTimes(model, config.settle_s, _playback_speed(settings), DEFAULT_PERIOD_S)
    has_box = model.object_trajectory is not None and recorder.states and len(recorder.states[0].object_poses)
    holds = (telemetry.get("holds") or {})
    failures = sum(n for reason, n in holds.items() if reason not in PHASE_HOLDS)
    try:
        rec = recording_from_states(model, run, recorder.states, recorder.commands, times,
                                    box_corner_offsets(model_box_size(model)) if has_box else None, config.ik,
                                    solver_failures=failures)
    except MotionMeshError as exc:
        return {"error": str(exc)}
    reference = None
    if config.edges_fraction < 1.0:
        reference = reproduce(model, replace(run, edges_fraction=1.0), config.ik)
    return metrics(model, rec, reference)


def _robot_metrics(robot_name: str, states, posture: str = "standing") -> dict:
    """What the robot did, from its measured states (``metrics.json``'s balance, limits and
    self-collision fields): did it fall, leave its support polygon, slide its feet, pass a
    limit or hit itself. A seated robot has no support polygon and no soles to slide (its base
    is welded), as in ``metrics.json``."""
    from controller.metrics import (base_tilt_deg, capsule_segments, com_margin_min, feet_drift_max,
                                    limit_violations, peak_joint_speed, self_collisions, sole_tilt_max_deg,
                                    support_polygon)
    from motionmesh.kinematics import RobotKinematics
    from motionmesh.robots.registry import load_robot
    from motionmesh.app.reproduce import MEASURED_LIMIT_TOL_RAD, fallen

    if len(states) < 2:
        return {}
    robot = load_robot(robot_name)
    kin = RobotKinematics(robot, ())
    angles = np.array([s.joint_positions for s in states])
    dt = float(np.median(np.diff([s.time_s for s in states]))) or 0.005
    # the states up heard: a gap (a link cut, a loaded machine) is no step of the robot's
    adjacent = np.diff([int(s.seq) for s in states]) == 1
    q_all, com, soles, sole_normals, segments = [], [], [], [], []
    for state in states:
        q = kin.configuration(state.base_position, state.base_quaternion_xyzw, state.joint_positions)
        segments.append(capsule_segments(robot, kin, q))  # also places the frames at q
        soles.append([kin.frame_placement(f).translation.copy() for f in kin.sole_frame_ids])
        sole_normals.append([kin.frame_placement(f).rotation[:, 2].copy() for f in kin.sole_frame_ids])
        com.append(kin.center_of_mass(q)[:2])
        q_all.append(q)
    kin.update(q_all[0], jacobians=False)
    support = support_polygon([kin.frame_placement(f) for f in kin.sole_frame_ids], robot.sole_size)
    heights = np.array([q[2] for q in q_all])
    radii = np.array([c.radius for c in robot.cylinders])
    seated = posture == "sitting"
    out = {"com_margin_min": None if seated else com_margin_min(np.array(com), support),
           "feet_drift_max": 0.0 if seated else feet_drift_max(np.array(soles)),
           "base_tilt_max_deg": float(base_tilt_deg(np.array(q_all)).max()),
           "base_height_min_ratio": float(heights.min() / heights[0]),  # the fall test's "sank" below 0.6
           "sole_tilt_max_deg": sole_tilt_max_deg(np.array(sole_normals))}
    out["fell"] = fallen(heights, out["sole_tilt_max_deg"], out["com_margin_min"], out["feet_drift_max"])
    return {**out,
            "peak_joint_speed": peak_joint_speed(angles, dt, adjacent),
            "limit_violations": limit_violations(angles, robot.lower, robot.upper, robot.velocity_limit, dt,
                                                 position_tol=MEASURED_LIMIT_TOL_RAD,  # measured, as reproduce's
                                                 adjacent=adjacent),
            "self_collisions": self_collisions(np.array(segments), radii, np.array(robot.collision_pairs))}


def _task(model, states, settings: UpSettings) -> dict | None:
    """The box task's outcome (:func:`controller.metrics.box_task`) over the whole run."""
    from controller.metrics import box_task

    if model.object_trajectory is None or not states or not len(states[0].object_poses):
        return None
    planned_end = model.object_trajectory[-1].mean(axis=0) + np.asarray(settings.object_offset, dtype=float)
    return box_task(np.array([s.object_poses[0][:3] for s in states]), planned_end)


def _jsonable(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON")
