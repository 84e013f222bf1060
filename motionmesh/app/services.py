"""The services' command lines (``motionmesh bridge``, ``controller``, ``learning-service``) and
the operator's (``status``, ``estop``, ``reset``, ``motion``): app layer, so it may import every
service package.

Each service runs on a worker thread while the main thread waits for SIGINT / SIGTERM, so a
service blocked waiting for the wire still stops at once.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import signal
import sys
import threading
import time

from motionmesh.errors import MotionMeshError
from motionmesh.wire import decode_json, keys
from motionmesh.wire.queries import token_alive


#: ``--robot``'s help, everywhere a robot is taken.
ROBOT_HELP = ("the robot: a name (hrp4, jvrc1, or an installed package's) or the path of a robot folder (its "
              "robot.toml and URDF; `motionmesh robot check DIR`)")


def robot_argument(text: str) -> str:
    """``--robot NAME|PATH``: the robot's name; a robot folder given by path is known by its name
    from then on, in this process (:func:`motionmesh.robots.registry.use_robot`)."""
    from motionmesh.robots.registry import use_robot

    try:
        return use_robot(text)
    except MotionMeshError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


#: ``--scenario``'s help, everywhere a task is taken.
SCENARIO_HELP = ("the task: a name (a file's in configs/scenarios/: box, clap, ...) or the path of a scenario file "
                 "(its point set, its demonstrations' generator family)")


def scenario_argument(text: str) -> str:
    """``--scenario NAME|PATH``: the task's name; a scenario file given by path is known by its
    name from then on, in this process (:func:`motionmesh.config.use_scenario`)."""
    from motionmesh.config import use_scenario

    try:
        return use_scenario(text)
    except MotionMeshError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def task_argument(text: str) -> str:
    """A service's ``--scenario NAME``: the task whose models it takes (any name a model may
    carry; the scenario file itself travels in the model)."""
    from motionmesh.config import check_task_name

    try:
        return check_task_name(text, "the task")
    except MotionMeshError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def robot_argv(name: str) -> str:
    """How to name robot ``name`` to another process: its folder where this one was given it by
    path (or an installed package's), else the name."""
    from motionmesh.robots import KNOWN_ROBOTS
    from motionmesh.robots.registry import robot_folder

    return name if name in KNOWN_ROBOTS else str(robot_folder(name))


#: How long a service may take to stop once a signal asked it to, s; past it the process ends
#: itself (exit 3). Its supervisor kills a slow service after its own grace, but a service whose
#: ``up`` died (the parent-death signal) has no supervisor left: a learning service whose
#: session blocked while closing ran on after ``up`` was killed. The recorder writes its queue
#: when it stops, so it gets as long as ``up`` gives it.
STOP_DEADLINE_S = 10.0
RECORDER_STOP_DEADLINE_S = 120.0


#: Seconds past a stop's deadline after which the kernel ends a service (SIGALRM, its default
#: action) if its own deadline could not.
KERNEL_BACKSTOP_S = 5


#: How often serve()'s main thread looks whether a signal asked the service to stop, s.
SIGNAL_POLL_S = 0.1


def serve(service, name: str, stop_deadline_s: float = STOP_DEADLINE_S, backstop_s: int = KERNEL_BACKSTOP_S) -> int:
    """Run ``service.run()`` until it returns or a signal asks it to stop; 0, or 2 with its
    one-line error. Stopping takes at most ``stop_deadline_s`` (then exit 3, said on stderr), or
    if the process can no longer run Python, ``backstop_s`` more (the kernel's SIGALRM)."""
    errors: list[BaseException] = []

    def run():
        try:
            service.run()
        except BaseException as exc:  # surfaced below, on the main thread
            errors.append(exc)
        finally:
            service.stop()

    asked: list[int] = []  # the signals that asked the service to stop

    def on_signal(signum, frame):
        # Python runs this between any two bytecodes of the main thread, itself included: Linux
        # sends the parent-death signal again for each thread of a dying parent, and a handler
        # that called stop() re-entered it while its Event's lock was held, and hung for good (a
        # controller found 9 minutes after up's SIGKILL). So no lock here: the kernel's backstop
        # (armed first, so nothing below can keep it from being armed) and a note for the loop.
        if not asked:
            signal.alarm(math.ceil(stop_deadline_s) + int(backstop_s))
        asked.append(signum)

    signal.signal(signal.SIGALRM, signal.SIG_DFL)  # the backstop's action: end the process
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    worker = threading.Thread(target=run, name=name, daemon=True)
    worker.start()
    stopping = False
    try:
        while worker.is_alive():
            if asked and not stopping:
                stopping = True
                deadline = threading.Timer(stop_deadline_s, _end_now, args=(name, stop_deadline_s))
                deadline.daemon = True
                deadline.start()
                service.stop()
            worker.join(SIGNAL_POLL_S)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if errors:
        raise errors[0]
    return 0


def _end_now(name: str, after_s: float) -> None:
    import os

    os.write(2, f"motionmesh: {name} did not stop within {after_s:g} s of being asked: ending now\n".encode())
    os._exit(3)


def service_config(args, section: str, config_class, **flags):
    """The service's config: the ``[section]`` of ``--config`` (or the defaults), then every flag
    given on the command line (not None) over it."""
    from motionmesh.config import section_from_toml

    config = section_from_toml(args.config, section, config_class) if args.config else config_class()
    return dataclasses.replace(config, **{k: v for k, v in flags.items() if v is not None})


def cmd_bridge(args) -> int:
    from motionmesh.model_artifact import load_model
    from robot_bridge.service import BridgeConfig, robot_bridge, simulated_bridge

    config = service_config(args, "bridge", BridgeConfig, robot=args.robot, lockstep=args.lockstep,
                            duration_s=args.duration, wait_for_controller_s=args.wait_for_controller,
                            physics_step_s=args.physics_step, solver_iterations=args.solver_iterations,
                            backend=args.backend, posture=args.posture)
    ros2 = {"mode": args.ros2_mode, "connect": args.ros2_connect, "domain": args.ros2_domain,
            "dry_run": True if args.dry_run else None}
    config = dataclasses.replace(config, ros2=dataclasses.replace(config.ros2, **{k: v for k, v in ros2.items()
                                                                                    if v is not None}))
    model = load_model(args.scene_model)
    from motionmesh.app.cli import _parse_offset

    build = robot_bridge if config.backend == "ros2" else simulated_bridge
    bridge = build(model, config, _parse_offset(args.object_offset), connect=args.connect, zenoh_config=args.zenoh_config)
    try:
        where = f"on {args.connect or args.zenoh_config or 'the default endpoint'}"
        if config.backend == "ros2":
            ros2, backend = config.ros2, bridge.backend
            print(f"bridge: {config.robot} over ROS 2 ({ros2.mode}, domain {ros2.domain}, "
                  f"{ros2.zenoh_config or ros2.connect}): states on {backend.state_key!r}, commands on "
                  f"{backend.command_key!r} ({len(backend.command_joints)} joints), velocities at "
                  f"{ros2.velocity_scale:g} of their limits; {where}", flush=True)
            if ros2.odometry_topic:
                print(f"bridge: the base pose from {ros2.odometry_topic}: every trip watches it", flush=True)
            elif ros2.imu_topic:
                print(f"bridge: the base's orientation from the IMU on {ros2.imu_topic}, its position from the joints "
                      "on fixed soles: the tilt and COM trips watch them", flush=True)
            else:
                print("bridge: no IMU or odometry: the base pose comes from the joints on fixed soles, and the tilt, "
                      "sole-slip and COM trips are off", flush=True)
            if ros2.dry_run:
                print("bridge: DRY RUN: every command is computed, judged and counted, none is sent to the robot",
                      flush=True)
        else:
            print(f"bridge: {config.robot} in PyBullet, {'lockstep' if config.lockstep else 'paced to the wall clock'}, "
                  f"{where}", flush=True)
        seated = " (seated: its soles and COM no longer carry it)" if config.posture == "sitting" else ""
        print(f"bridge: {config.posture}{seated}; the trips watched: {', '.join(bridge.watch.watched())}", flush=True)
        scene = getattr(bridge.backend, "scene", None)
        if scene is not None and scene.kind == "sitting":
            print(f"bridge: the seat: {scene.describe_seat()}", flush=True)
        return serve(bridge, "bridge")
    finally:
        bridge.backend.shutdown()


def cmd_controller(args) -> int:
    from controller.config import CONSTRAINTS_OFF_NEEDS_KINEMATIC
    from controller.service import ControllerService

    config = controller_config(args, name=args.name, robot=args.robot, task=args.task, settle_s=args.settle,
                               start_at_s=args.start_at, trusted_keys=tuple(args.trusted_key) or None)
    if not config.constraints:
        raise MotionMeshError(CONSTRAINTS_OFF_NEEDS_KINEMATIC)
    service = ControllerService(config, model_path=args.model, connect=args.connect, zenoh_config=args.zenoh_config,
                                meta_timeout_s=args.wait)
    options = ", ".join(f"{k} {v}" for k, v in config.options().items() if v is not None)
    source = args.model or (f"from the learning service, signed by one of {len(config.trusted_keys)} trusted keys"
                            if config.trusted_keys else "none from the wire: no --trusted-key (motionmesh keys init)")
    print(f"controller {config.name}: {config.robot} / {config.task} ({options}), model {source}", flush=True)
    return serve(service, "controller")


def cmd_recorder(args) -> int:
    from motionmesh.memory import limit_malloc_arenas

    limit_malloc_arenas()  # before its threads: a long recording's memory stays flat
    from recorder.service import RecorderConfig, RecorderService

    config = service_config(args, "recorder", RecorderConfig, robot=args.robot, controller=args.controller,
                            task=args.task, live_url=args.live)
    service = RecorderService(args.out, config, connect=args.connect, zenoh_config=args.zenoh_config)
    print(f"recorder: {config.robot} to {service.out}, on {args.connect or 'the default endpoint'}", flush=True)
    return serve(service, "recorder", RECORDER_STOP_DEADLINE_S)


def cmd_learning_service(args) -> int:
    from motionmesh.memory import limit_malloc_arenas

    limit_malloc_arenas()  # before its threads: a service up for hours stays flat
    from learning.service import LearningConfig, LearningService

    from motionmesh.model_artifact import load_model

    from motionmesh.signing import read_signature

    config = service_config(args, "learning", LearningConfig, store=args.store, demos_root=args.demos_root,
                            sign_key=args.sign_key)
    models = [(path, load_model(path)) for path in args.add]  # every file checked before the store changes
    service = LearningService(config, connect=args.connect, zenoh_config=args.zenoh_config)
    print(f"learning service: store {config.store}; jobs' demonstrations under {service.demos_root}", flush=True)
    for path, model in models:
        entry = service.store.add(model, read_signature(path))  # a `learn --sign-key` file's signature with it
        print(f"learning service: {path} is {model.robot}/{model.scenario} version {entry['version']}", flush=True)
    return serve(service, "learning")


def cmd_acl_init(args) -> int:
    from motionmesh.app.acl import write_acl

    paths = write_acl(args.dir, args.robot, tuple(args.name or ["main"]), tuple(args.task or ["box"]), args.listen,
                      args.connect_to, args.force, tls=args.tls)
    print(f"wrote {paths['router']} (deny by default; `motionmesh router --zenoh-config {paths['router']}`), "
          f"{paths['credentials']} and a client config per user ({', '.join(p.name for k, p in paths.items() if k not in ('router', 'credentials'))}; "
          f"`up --zenoh-config {args.dir}`), each mode 0600")
    return 0


def cmd_router(args) -> int:
    from motionmesh.wire.session import Router

    return serve(Router(args.listen, args.zenoh_config), "router")


def _session(args, settle_s: float = 0.5):
    """An operator's session, given ``settle_s`` to find the running peers through the endpoint
    (gossip) before it speaks: a query sent at once reached only some of them."""
    from motionmesh.wire.session import open_session

    session = open_session(args.connect, config_file=args.zenoh_config)
    time.sleep(settle_s)
    return session


#: ``status`` hears the liveliness tokens for at least this long, s (a peer found through gossip
#: shows up late: a query sent at once reached only some of them), and until none came for
#: :data:`STATUS_QUIET_S`.
STATUS_SETTLE_S = 1.0
STATUS_QUIET_S = 0.3


def _instance(key: str) -> tuple[str, str]:
    """(service, instance name) of a liveliness token ``.../alive/<service>/<name>-<id>``."""
    service, instance = key.rsplit("/", 2)[-2:]
    return service, instance.rsplit("-", 1)[0]


def cmd_status(args) -> int:
    """Who is alive, the bridge's mode and counters, the controller's phase and statistics:
    it listens until the alive bridge and controller have each said how they are (10 times
    a second), at most ``--wait`` s."""
    import zenoh

    from motionmesh.wire.session import open_session

    session = open_session(args.connect, config_file=args.zenoh_config)
    try:
        received: dict = {}
        alive: set = set()
        changed = [time.monotonic()]

        def on_token(sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:  # the service went away while we listened
                alive.discard(str(sample.key_expr))
            else:
                alive.add(str(sample.key_expr))
            changed[0] = time.monotonic()

        subs = [session.declare_subscriber(keys.robot_status(args.robot),
                                           lambda s: received.__setitem__("bridge", decode_json(s.payload.to_bytes()))),
                session.declare_subscriber(keys.controller_telemetry(args.name),
                                           lambda s: received.__setitem__("controller", decode_json(s.payload.to_bytes()))),
                session.liveliness().declare_subscriber(keys.ALIVE_ALL, on_token, history=True)]
        started = time.monotonic()

        def heard_all() -> bool:
            instances = {_instance(key) for key in tuple(alive)}  # (a snapshot: the callback adds meanwhile)
            wanted = {"bridge": ("bridge", args.robot), "controller": ("controller", args.name)}
            return (time.monotonic() - changed[0] >= STATUS_QUIET_S
                    and all(who in received for who, instance in wanted.items() if instance in instances))

        while time.monotonic() - started < args.wait and (time.monotonic() - started < STATUS_SETTLE_S
                                                          or not heard_all()):
            time.sleep(0.05)
        for sub in subs:
            sub.undeclare()
        alive = sorted(tuple(alive))
    finally:
        session.close()
    print("alive: " + (", ".join(k.split("/", 2)[2] for k in alive) if alive else "nothing"))
    bridge = received.get("bridge")
    if bridge:
        safety = ", ".join(f"{k} {v}" for k, v in bridge.get("safety", {}).items() if v) or "none"
        print(f"bridge {bridge['robot']}: {bridge['mode']}, t = {bridge['time_s']:.2f} s, states {bridge['states_sent']}, "
              f"commands applied {bridge['commands_applied']}, rejected {bridge['commands_rejected']}; safety: {safety}"
              + (f"; tripped: {bridge['tripped']}" if bridge.get("tripped") else ""))
    side = (bridge or {}).get("robot_side") or {}
    if side:
        print(f"robot ({side.get('mode')}{', DRY RUN' if side.get('dry_run') else ''}): joint states "
              f"{side.get('joint_states')}, commands sent {side.get('commands_sent')}, withheld "
              f"{side.get('commands_withheld')}{', fault: ' + side['fault'] if side.get('fault') else ''}")
    controller = received.get("controller")
    if controller:
        tick = controller.get("tick") or {}
        print(f"controller {controller['controller']}: {controller['phase']}, ticks {controller['ticks']}, missed "
              f"{controller['missed']}, p99 {controller.get('tick_ms_p99', float('nan')):.2f} ms, holds "
              f"{controller.get('holds') or 'none'}, model {tick.get('model_id') or 'none'}")
    return 0


def cmd_estop(args) -> int:
    """Put the estop and wait for the bridge's status to say the robot is stopped: exit 1 if no
    bridge says so within ``--wait`` s (the robot may still be moving)."""
    from motionmesh.wire import WireError

    session = _session(args)
    stopped = threading.Event()

    def on_status(sample) -> None:
        try:
            if decode_json(sample.payload.to_bytes(), "status").get("mode") == "stopped":
                stopped.set()
        except WireError:
            pass

    try:
        session.declare_subscriber(keys.robot_status(args.robot), on_status)
        session.put(keys.robot_estop(args.robot), b"estop")
        deadline = time.monotonic() + args.wait
        while not stopped.wait(0.25) and time.monotonic() < deadline:
            session.put(keys.robot_estop(args.robot), b"estop")  # again: a put may be lost before routes settle
    finally:
        session.close()
    if not stopped.is_set():
        print(f"motionmesh: error: no bridge of {args.robot} said it stopped within {args.wait:g} s: "
              f"the robot may still be moving", file=sys.stderr)
        return 1
    print(f"estop: {args.robot} is stopped, held until `motionmesh reset`")
    return 0


def cmd_reset(args) -> int:
    """Ask the bridge to leave its stop; exit 1 unless it answers that it did (it refuses while
    the robot runs, and when an estop came in the same period)."""
    from motionmesh.wire import WireError
    from motionmesh.wire.queries import query_json

    session = _session(args)
    action = "objects" if args.objects else "reset"
    try:
        reply = query_json(session, keys.robot_reset(args.robot), {"action": action}, timeout_s=args.wait,
                           service="bridge")
    except WireError as exc:
        reply = {"ok": False, "error": str(exc)}
    finally:
        session.close()
    if reply is None:
        print(f"motionmesh: error: no bridge of {args.robot} answered the reset within {args.wait:g} s",
              file=sys.stderr)
        return 1
    if not reply.get("ok"):
        print(f"motionmesh: error: {args.robot} refused the reset: {reply.get('error')}", file=sys.stderr)
        return 1
    if action == "objects":
        print(f"reset: {args.robot}'s objects are back where the scene placed them (the robot's mode: "
              f"{reply.get('mode')}); `motionmesh motion restart` runs the motion again")
        return 0
    print(f"reset: {args.robot} left its stop ({reply.get('cleared')}) and holds its measured posture; "
          f"`motionmesh motion resume` goes on with the motion")
    return 0


def _wait_for_token(session, key: str, timeout_s: float) -> bool:
    """Until a liveliness token matching ``key`` is visible from this session (the peer is
    reachable), at most ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if token_alive(session, key):
            return True
        time.sleep(0.1)
    return False


def request_motion(connect: str | None, action: str, name: str = "main", zenoh_config=None) -> dict:
    """Ask controller ``name`` to ``action`` its motion; its reply (``ok``, ``phase`` or
    ``error``). Raises :class:`MotionMeshError` if no such controller answers."""
    from motionmesh.wire.queries import query_json
    from motionmesh.wire.session import open_session

    session = open_session(connect, config_file=zenoh_config)
    try:
        reply = None
        if _wait_for_token(session, keys.alive_of("controller", name), 5.0):
            reply = query_json(session, keys.controller_control(name), {"action": action}, timeout_s=3.0,
                               service="controller")
    finally:
        session.close()
    if reply is None:
        raise MotionMeshError(f"no controller {name!r} answered (is it running on this endpoint?)")
    return reply


def request_objects_back(connect: str | None, robot: str, zenoh_config=None) -> dict:
    """Ask the bridge of ``robot`` to put its scene's objects back (``motionmesh reset
    --objects``); its reply (``ok``, ``mode``, ``error``). Raises :class:`MotionMeshError` if no
    bridge answers."""
    from motionmesh.wire.queries import query_json
    from motionmesh.wire.session import open_session

    session = open_session(connect, config_file=zenoh_config)
    try:
        reply = query_json(session, keys.robot_reset(robot), {"action": "objects"}, timeout_s=3.0, service="bridge")
    finally:
        session.close()
    if reply is None:
        raise MotionMeshError(f"no bridge of {robot} answered (is it running on this endpoint?)")
    return reply


def cmd_motion(args) -> int:
    reply = request_motion(args.connect, args.action, args.name, args.zenoh_config)
    if not reply.get("ok"):
        raise MotionMeshError(reply.get("error", "refused"))
    print(f"{args.action}: accepted (the motion was {reply.get('phase')})")
    return 0


def physics_options(parser) -> None:
    """The simulation's step and solver iterations (the PyBullet backend's defaults otherwise)."""
    parser.add_argument("--physics-step", type=float, default=None, metavar="S",
                        help="PyBullet's time step, dividing the 5 ms period (default: the backend's)")
    parser.add_argument("--solver-iterations", type=int, default=None, metavar="N",
                        help="PyBullet's constraint-solver iterations per step (default: the backend's)")


#: The method's flags: (flag, ControllerConfig field, parse), the same in ``controller``, ``up``
#: and ``reproduce``.
METHOD_FLAGS = (("--method", "method", str), ("--posture", "posture", str),
                ("--constraints", "constraints", lambda v: v == "on"),
                ("--manipulability", "manipulability", lambda v: v == "on"),
                ("--manipulability-scaling", "manipulability_scaling", str),
                ("--edges-fraction", "edges_fraction", float), ("--selection", "selection", str))


def method_options(parser) -> None:
    """The method's options (:class:`controller.config.ControllerConfig`), flags over ``--config``'s
    ``[controller]`` table; each default is the config's."""
    from controller.config import MANIPULABILITY_SCALINGS, METHODS, POSTURES, SELECTIONS, ControllerConfig

    d = ControllerConfig()
    on_off = lambda value: "on" if value else "off"  # noqa: E731
    group = parser.add_argument_group("the method (ControllerConfig: [controller] in --config; flags win over it)")
    group.add_argument("--method", default=None, choices=METHODS,
                       help=f"mesh: the distance mesh (eq. 10-17); joint: the joint-angle baseline (eq. 29) "
                            f"(default: {d.method})")
    group.add_argument("--posture", default=None, choices=POSTURES,
                       help=f"sitting: the waist fixed on a seat and the leg joints locked (Fig. 4, bottom) "
                            f"(default: {d.posture})")
    group.add_argument("--constraints", default=None, choices=("on", "off"),
                       help="balance and feet tasks (eq. 15-16); off holds the base (Fig. 6, left): a kinematic "
                            f"robot's only. Self-collision avoidance (eq. 17) always stays on (default: "
                            f"{on_off(d.constraints)})")
    group.add_argument("--manipulability", default=None, choices=("on", "off"),
                       help=f"W = D_man S^-1 (eq. 21), reweighted every tick; with --method mesh (default: "
                            f"{on_off(d.manipulability)})")
    group.add_argument("--manipulability-scaling", default=None, choices=MANIPULABILITY_SCALINGS,
                       help="with --manipulability on: D_man as eq. 21 writes it (none; it also scales the whole "
                            "cost), D_man over its median (the typical edge keeps its weight), or the control that "
                            f"applies only the median's global scale (default: {d.manipulability_scaling})")
    group.add_argument("--edges-fraction", type=float, default=None, metavar="F",
                       help=f"fraction of the mesh's edges kept (sec. II-E), 0 < F <= 1 (default: {d.edges_fraction:g})")
    group.add_argument("--selection", default=None, choices=SELECTIONS,
                       help="with --edges-fraction below 1: keep the largest weights (simple) or the springs that "
                            f"hold the points best (spring, eq. 23-28) (default: {d.selection})")


def method_flags(args) -> dict:
    """The method's flags given on the command line, as ControllerConfig fields."""
    return {name: parse(getattr(args, name)) for _, name, parse in METHOD_FLAGS if getattr(args, name, None) is not None}


def method_argv(fields: dict) -> list[str]:
    """ControllerConfig's method ``fields`` (:func:`method_flags`) as the flags that give them,
    to hand to a controller process."""
    argv: list[str] = []
    for flag, name, _ in METHOD_FLAGS:
        if name in fields:
            value = fields[name]
            argv += [flag, ("on" if value else "off") if isinstance(value, bool) else repr(value)
                     if isinstance(value, float) else str(value)]
    return argv


def controller_config(args, **fields):
    """The controller's settings: ``--config``'s ``[controller]`` table (or the defaults), the
    method's flags and ``fields`` over it. A flag that would have no effect under the others is
    an error, not silently ignored."""
    from controller.config import ControllerConfig

    config = service_config(args, "controller", ControllerConfig, **method_flags(args), **fields)
    check_method_flags(args, config)
    return config


def check_method_flags(args, config) -> None:
    """A method flag that has no effect under ``config`` (the merged settings) is an error."""
    if getattr(args, "manipulability_scaling", None) is not None and not config.manipulability:
        raise MotionMeshError("--manipulability-scaling applies with --manipulability on")
    if getattr(args, "selection", None) is not None and not config.edges_fraction < 1.0:
        raise MotionMeshError("--selection chooses the edges kept with --edges-fraction below 1")


def ros2_options(parser) -> None:
    """The bridge's backend and how to reach a ros2_control robot (``[bridge.ros2]`` otherwise)."""
    parser.add_argument("--backend", default=None, choices=("pybullet", "ros2"),
                        help="the simulation, or a ros2_control robot over Zenoh (default: pybullet)")
    group = parser.add_argument_group("ros2 backend (a ros2_control robot; the rest is [bridge.ros2] in --config)")
    group.add_argument("--ros2-mode", default=None, choices=("rmw_zenoh", "zenoh_bridge"),
                       help="rmw_zenoh (Jazzy and later) or zenoh-bridge-ros2dds (default: rmw_zenoh)")
    group.add_argument("--ros2-connect", default=None, metavar="ENDPOINT",
                       help="the robot's Zenoh endpoint: rmw_zenoh's router or the bridge (default: tcp/127.0.0.1:7447)")
    group.add_argument("--ros2-domain", type=int, default=None, metavar="ID", help="the ROS domain id (default: 0)")
    group.add_argument("--dry-run", action="store_true",
                       help="shadow mode: compute, judge and count every command, send none to the robot")


def add_parsers(sub, formatter) -> None:
    """The services' and operators' subcommands."""
    from motionmesh.config import POSTURES
    from motionmesh.wire.session import DEFAULT_ENDPOINT

    def wire_options(parser):
        group = parser.add_argument_group("Zenoh")
        group.add_argument("--connect", default=None, metavar="ENDPOINT",
                           help=f"the endpoint where the system's peers meet (default {DEFAULT_ENDPOINT}, or "
                                "$MOTIONMESH_ZENOH_ENDPOINT)")
        group.add_argument("--zenoh-config", default=None, metavar="FILE.json5",
                           help="a Zenoh config file to use instead (e.g. a router on another machine)")

    def robot_option(parser):
        parser.add_argument("--robot", default="hrp4", type=robot_argument, help=ROBOT_HELP)

    def config_option(parser, section):
        parser.add_argument("--config", default=None, metavar="FILE.toml",
                            help=f"read this service's settings from the [{section}] table of a TOML file "
                                 "(configs/services.toml lists them all); flags given here win over it")

    def service_robot_option(parser):
        parser.add_argument("--robot", default=None, type=robot_argument, help=ROBOT_HELP + " (default: hrp4)")

    bridge = sub.add_parser("bridge", help="serve the simulated robot (PyBullet) or a ros2_control robot on the wire",
                            description="The robot bridge: PyBullet's robot and scene, or a ros2_control robot over "
                                        "Zenoh (--backend ros2), behind the position-control interface, state out at "
                                        "200 Hz, commands in through the safety filter.",
                            formatter_class=formatter)
    config_option(bridge, "bridge")
    service_robot_option(bridge)
    bridge.add_argument("--scene-model", required=True, metavar="MODEL.mmm",
                        help="a model whose task places the scene (the box on its table where the demonstrations had it)")
    bridge.add_argument("--object-offset", default="0,0,0", metavar="DX,DY,DZ", help="move the box by this much, m")
    bridge.add_argument("--posture", default=None, choices=POSTURES,
                        help="sitting: the seated scene (the base welded on a seat, the legs locked), watched by a "
                             "seated robot's trips (its joints and the base's tilt, not its soles or COM); the "
                             f"simulation's only (default: {POSTURES[0]})")
    bridge.add_argument("--lockstep", action=argparse.BooleanOptionalAction, default=None,
                        help="wait for each command (at most the watchdog period) instead of pacing the wall clock")
    bridge.add_argument("--duration", type=float, default=None, metavar="S", help="stop after this much robot time")
    bridge.add_argument("--wait-for-controller", type=float, default=None, metavar="S",
                        help="hold the simulation's clock until a controller with a model answers (at most S)")
    physics_options(bridge)
    ros2_options(bridge)
    wire_options(bridge)
    bridge.set_defaults(handler=cmd_bridge)

    recorder = sub.add_parser("recorder", help="record the running system to a rerun file (.rrd)",
                              description="Listen to the robot's states, the controller's commands and telemetry "
                                          "and the bridge's status, and write them as a rerun recording (open it "
                                          "with `rerun FILE.rrd`). Stops cleanly on Ctrl-C.",
                              formatter_class=formatter)
    recorder.add_argument("--out", required=True, metavar="FILE.rrd",
                          help="the recording (an existing one is kept: a new FILE-1.rrd is written beside it)")
    config_option(recorder, "recorder")
    service_robot_option(recorder)
    recorder.add_argument("--controller", default=None, help="the controller whose telemetry to record (default: main)")
    recorder.add_argument("--scenario", "--task", dest="task", default=None, type=task_argument, metavar="NAME",
                          help="the task whose models it draws as the distance mesh (default: box)")
    recorder.add_argument("--live", default=None, metavar="URL",
                          help="also stream to the rerun viewer at this address while recording "
                               "(rerun+http://127.0.0.1:9876/proxy: a `rerun` started on this machine)")
    wire_options(recorder)
    recorder.set_defaults(handler=cmd_recorder)

    ctl = sub.add_parser("controller", help="run the 200 Hz controller service",
                         description="The controller: answers every robot state with a joint command (the "
                                     "distance-mesh IK), models from the learning service or a file.",
                         formatter_class=formatter)
    config_option(ctl, "controller")
    service_robot_option(ctl)
    ctl.add_argument("--scenario", "--task", dest="task", default=None, type=task_argument, metavar="NAME",
                     help="the task whose models it runs (default: box)")
    ctl.add_argument("--name", default=None, help="this controller's name on the wire (default: main)")
    ctl.add_argument("--model", default=None, metavar="MODEL.mmm",
                     help="run this model instead of the learning service's newest")
    ctl.add_argument("--settle", type=float, default=None, metavar="S",
                     help="time to move from the measured posture onto the model's first frame (default: 1)")
    ctl.add_argument("--start-at", type=float, default=None, metavar="S",
                     help="start the motion at this robot time (default: on `motionmesh motion start`)")
    ctl.add_argument("--wait", type=float, default=30.0, metavar="S", help="how long to wait for the robot bridge")
    ctl.add_argument("--trusted-key", action="append", default=[], metavar="HEX|FILE.pub",
                     help="take models from the wire signed by this key (repeatable; `motionmesh keys init`): "
                          "without one, only --model's file runs")
    method_options(ctl)
    wire_options(ctl)
    ctl.set_defaults(handler=cmd_controller)

    learn = sub.add_parser("learning-service", help="train models on request and publish them",
                           description="The learning service: training jobs on the wire, a model store on disk, "
                                       "each new model published, the newest answered to late joiners.",
                           formatter_class=formatter)
    config_option(learn, "learning")
    learn.add_argument("--store", default=None, metavar="DIR", help="the model store's folder (default: models)")
    learn.add_argument("--sign-key", default=None, metavar="FILE.key",
                       help="sign every model published and served with this private key (`motionmesh keys "
                            "init`): controllers take models only from signers they trust")
    learn.add_argument("--demos-root", default=None, metavar="DIR",
                       help="jobs' demonstrations must lie under this folder, and nothing else on this machine "
                            "is read or said to exist (default: the working directory)")
    learn.add_argument("--robot", action="append", default=[], type=robot_argument, metavar="NAME|PATH",
                       help="also learn for this robot (repeatable): the path of a robot folder, which jobs then "
                            "name by its robot's name (the shipped robots need none)")
    learn.add_argument("--add", action="append", default=[], metavar="MODEL.mmm",
                       help="store this model file before serving (repeatable; one the store holds already is "
                            "kept as it is): a model learned offline (`motionmesh learn`) served to the running "
                            "system, as the newest of its robot and task")
    wire_options(learn)
    learn.set_defaults(handler=cmd_learning_service)

    acl = sub.add_parser("acl", help="access control for a Zenoh router: deny by default, exact keys per user")
    acl_sub = acl.add_subparsers(dest="acl_command", required=True, parser_class=type(acl))  # one-line errors
    acl_init = acl_sub.add_parser(
        "init", formatter_class=formatter, help="write a router config, fresh credentials and a client config per user",
        description="Write DIR/router.json5 (a Zenoh router whose access control denies by default and allows each "
                    "user its own exact keys: only the bridge publishes states and answers meta and reset, only the "
                    "controller commands, only the learning service publishes and serves models, estop from the "
                    "operator, the controller and up, reset and motion control from the operator), "
                    "DIR/credentials.txt with fresh passwords, and DIR/<user>.json5 for bridge, controller, "
                    "learning, recorder, up and operator (all mode 0600).")
    acl_init.add_argument("dir", metavar="DIR")
    robot_option(acl_init)
    acl_init.add_argument("--name", action="append", metavar="CONTROLLER",
                          help="a controller's name its keys are allowed for (repeatable; default: main)")
    acl_init.add_argument("--task", action="append", metavar="TASK",
                          help="a task whose models are allowed (repeatable; default: box)")
    acl_init.add_argument("--listen", default="tcp/127.0.0.1:7447", metavar="ENDPOINT", help="where the router listens")
    acl_init.add_argument("--connect-to", default=None, metavar="ENDPOINT",
                          help="where the clients reach it (default: --listen)")
    acl_init.add_argument("--force", action="store_true", help="replace an existing config and its credentials")
    acl_init.add_argument("--tls", action="store_true",
                          help="TLS links: a certificate authority of the deployment's own and the router's "
                               "certificate are made in DIR (ca.pem, router.pem, router.key); the endpoints become "
                               "tls/HOST:PORT and clients check the router's name")
    acl_init.set_defaults(handler=cmd_acl_init)
    router = sub.add_parser("router", help="run a Zenoh router the services meet through (across machines)",
                            description="A Zenoh router in this process (for users without zenohd). Services reach "
                                        "it as clients, each with --zenoh-config configs/zenoh/client.json5 (its "
                                        "endpoint edited to this router's), and then talk only through it. Stops "
                                        "cleanly on Ctrl-C.",
                            formatter_class=formatter)
    router.add_argument("--listen", default=DEFAULT_ENDPOINT, metavar="ENDPOINT",
                        help="where it listens (loopback; tcp/0.0.0.0:7447 opens it to other machines)")
    router.add_argument("--zenoh-config", default=None, metavar="FILE.json5",
                        help="a Zenoh router config file to use instead (listen endpoints, access control)")
    router.set_defaults(handler=cmd_router)

    from motionmesh.app.ros2_peer import add_parser as add_ros2_peer

    add_ros2_peer(sub, formatter)

    status = sub.add_parser("status", help="which services are alive, the robot's mode, the controller's statistics",
                            formatter_class=formatter)
    robot_option(status)
    status.add_argument("--name", default="main", help="the controller's name")
    status.add_argument("--wait", type=float, default=5.0, metavar="S",
                        help="listen at most this long for the alive bridge's and controller's word")
    wire_options(status)
    status.set_defaults(handler=cmd_status)
    for name, handler, text, description in (
            ("estop", cmd_estop, "stop the robot and hold until reset",
             "Stop the robot: the bridge holds it and takes no command until `motionmesh reset`; the controller "
             "pauses its motion. Waits for the bridge's status to say it stopped, and exits 1 if it does not."),
            ("reset", cmd_reset, "leave the estop or a trip: hold the measured posture",
             "Leave a stop (an estop or a trip): the robot holds its measured posture, and the motion goes on "
             "only on `motionmesh motion resume` (or restart), ramped from where the robot is. Refused while the "
             "robot runs and when an estop came in the same period (the estop wins); exits 1 unless the bridge "
             "answers that it reset.")):
        parser = sub.add_parser(name, help=text, description=description, formatter_class=formatter)
        robot_option(parser)
        parser.add_argument("--wait", type=float, default=2.0, metavar="S",
                            help="how long to wait for the bridge's word")
        if name == "reset":
            parser.add_argument("--objects", action="store_true",
                                help="instead: put the scene's objects back where it placed them, to run the motion "
                                     "again (a simulated robot's only, once the robot has let go; its mode is kept)")
        wire_options(parser)
        parser.set_defaults(handler=handler)
    motion = sub.add_parser("motion", help="start, pause, resume or restart the controller's motion",
                            formatter_class=formatter)
    motion.add_argument("action", choices=("start", "pause", "resume", "restart"))
    motion.add_argument("--name", default="main", help="the controller's name")
    wire_options(motion)
    motion.set_defaults(handler=cmd_motion)
