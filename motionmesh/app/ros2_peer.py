"""``motionmesh ros2-peer``: a stand-in ros2_control robot on the Zenoh wire, to dry-run the
ros2 backend (and to test it) where no robot and no ROS 2 run.

It speaks the wire as the robot's side would, with its own encoders, not the bridge's: the
messages through rosbags' Jazzy typestore (``serialize_cdr`` / ``deserialize_cdr``), rmw_zenoh's
attachment through zenoh's own serializer (``zenoh.ext.z_serialize((Int64, Int64, bytes))``),
the keys from rosbags' ``hash_rihs01``. Like ``joint_state_broadcaster`` it publishes
``sensor_msgs/msg/JointState`` (by name, in its own order: sorted); like a
``ForwardCommandController`` it takes ``std_msgs/msg/Float64MultiArray`` on
``/<controller>/commands`` in its ``joints`` order, and in rmw_zenoh mode drops a command without
the attachment, as rmw_zenoh's subscribers do. Its joints are ideal position servos: each period
a joint moves toward its command at most at its URDF velocity limit.

It paces itself at 200 Hz, or with ``--lockstep`` publishes the next state as soon as a command
came (at most ``--lockstep-timeout`` later), so that a test on a loaded machine stays
deterministic. On exit it writes what it saw (``--out``, JSON): the commands received, dropped and
malformed, and the commanded joints' range against the URDF's position and velocity limits.
"""

from __future__ import annotations

import json
import os
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from motionmesh.errors import ConfigError

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
#: A commanded step this much beyond the velocity limit counts as too fast (float round-off).
SPEED_TOLERANCE = 1e-6


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def ros2_key(topic: str, msgtype: str, mode: str, domain: int, store) -> str:
    """The key a ROS 2 topic has on Zenoh: rmw_zenoh's ``<domain>/<topic>/<type>/<hash>`` or
    zenoh-bridge-ros2dds' topic name (written from rmw_zenoh's design.md)."""
    name = topic.strip("/")
    if mode == "zenoh_bridge":
        return name
    package, _, message = msgtype.split("/")
    return f"{domain}/{name}/{package}::msg::dds_::{message}_/{store.hash_rihs01(msgtype)}"


@dataclass
class PeerConfig:
    """What the stand-in robot is (each maps to one option)."""

    robot: str = "hrp4"
    mode: str = "rmw_zenoh"
    domain: int = 0
    listen: str = "tcp/127.0.0.1:7447"
    joint_states_topic: str = "/joint_states"
    command_topic: str = "/position_controller/commands"
    rate_hz: float = 200.0
    lockstep: bool = False
    lockstep_timeout_s: float = 0.02
    duration_s: float | None = None  # it stops publishing this long after its JointState first has a subscriber
    extra_joints: dict[str, float] = field(default_factory=dict)  # reported and commanded, not the model's
    omit_joints: tuple[str, ...] = ()  # the model's joints this robot lacks
    command_joints: tuple[str, ...] = ()  # its controller's `joints` parameter (default: model order, then extras)
    out: str | None = None
    imu_topic: str = ""  # publish its base's orientation here ("" for no IMU)
    # The events and the duration count from the bridge's arrival (its first command, its
    # subscription), not from start: a bridge still starting on a loaded machine would
    # otherwise meet them before its first state.
    tilt_at_s: float | None = None  # s after the first command on, the IMU reports the base pitched by tilt_deg
    drop_joints: tuple[str, ...] = ()  # joints its JointState stops reporting drop_at_s after the first command
    drop_at_s: float = 0.0
    tilt_deg: float = 30.0
    odometry_topic: str = ""  # publish its base's pose here ("" for none)
    base_position: tuple[float, float, float] = (0.0, 0.0, 0.75)  # where its odometry says the base is, m
    object_pose_topic: str = ""  # publish a tracked box's pose here ("" for none)
    object_position: tuple[float, float, float] = (0.35, -0.2, 0.85)  # where the tracker sees it, m

    def __post_init__(self):
        if self.mode not in ("rmw_zenoh", "zenoh_bridge"):
            raise ConfigError(f"--mode must be rmw_zenoh or zenoh_bridge, got {self.mode!r}")
        if not self.rate_hz > 0 or not self.lockstep_timeout_s > 0:
            raise ConfigError("--rate and --lockstep-timeout must be > 0")
        if not self.joint_states_topic or not self.command_topic:
            raise ConfigError("--joint-states-topic and --command-topic must name a topic")


class Ros2Peer:
    """The stand-in robot (module docstring); :meth:`run` until :meth:`stop`, or the duration
    once something subscribes to its JointState (never, if nothing does)."""

    def __init__(self, config: PeerConfig, on_ready=None):
        from motionmesh.robots.registry import load_robot

        self.config = config
        self.on_ready = on_ready  # called once it listens and publishes
        robot = load_robot(config.robot)
        unknown = [j for j in config.omit_joints if j not in robot.joint_names]
        if unknown:
            raise ConfigError(f"--omit {unknown[0]}: no joint of {robot.name}")
        names = [n for n in robot.joint_names if n not in config.omit_joints]
        dropped = [j for j in config.drop_joints if j not in names]
        if dropped:
            raise ConfigError(f"--drop {dropped[0]}: not a joint it reports")
        model = {n: i for i, n in enumerate(robot.joint_names)}
        self.command_joints = tuple(names) + tuple(config.extra_joints)  # the controller's `joints` parameter
        if config.command_joints:
            if sorted(config.command_joints) != sorted(self.command_joints):
                raise ConfigError(f"--command-joints must name each of its {len(self.command_joints)} joints once")
            self.command_joints = tuple(config.command_joints)
        self.lower = np.array([robot.lower[model[n]] if n in model else -np.inf for n in self.command_joints])
        self.upper = np.array([robot.upper[model[n]] if n in model else np.inf for n in self.command_joints])
        self.speed = np.array([robot.velocity_limit[model[n]] if n in model else 1.0 for n in self.command_joints])
        self.q = np.array([robot.half_sitting[model[n]] if n in model else config.extra_joints[n]
                           for n in self.command_joints], dtype=float)
        self.state_order = np.argsort(self.command_joints)  # its own order: by name
        self.state_order_dropped = np.array([i for i in self.state_order
                                             if self.command_joints[i] not in config.drop_joints], dtype=int)
        self._dropping = False
        self.period_s = 1.0 / config.rate_hz
        self._clock_ns: int | None = None  # the lockstep clock of the newest state, ns
        self.store = _typestore()
        self.stop_event = threading.Event()
        self._cond = threading.Condition()
        self._command: np.ndarray | None = None
        self._fresh = False
        self._previous_command: np.ndarray | None = None
        self._gid = os.urandom(16)
        self.counts = {"states_published": 0, "commands_received": 0, "commands_applied": 0,
                       "commands_without_attachment": 0, "commands_malformed": 0, "commands_wrong_length": 0}
        self.commanded_min = np.full(len(self.command_joints), np.inf)
        self.commanded_max = np.full(len(self.command_joints), -np.inf)
        self.beyond_position_limits = 0
        self.beyond_velocity_limits = 0
        self.attachment_seqs: list[int] = []

    def stop(self) -> None:
        self.stop_event.set()
        with self._cond:
            self._cond.notify_all()

    # -- the wire -----------------------------------------------------------------------------
    def _on_command(self, sample) -> None:
        from zenoh.ext import Int64, z_deserialize

        if self.config.mode == "rmw_zenoh":
            if sample.attachment is None:
                self.counts["commands_without_attachment"] += 1
                return
            try:
                seq, _stamp, gid = z_deserialize(tuple[Int64, Int64, bytes], sample.attachment)
            except Exception:
                self.counts["commands_without_attachment"] += 1
                return
            if len(gid) != 16:
                self.counts["commands_without_attachment"] += 1
                return
            if len(self.attachment_seqs) < 100000:
                self.attachment_seqs.append(int(seq))
        try:
            msg = self.store.deserialize_cdr(sample.payload.to_bytes(), FLOAT64_MULTI_ARRAY)
        except Exception:
            self.counts["commands_malformed"] += 1
            return
        data = np.asarray(msg.data, dtype=float)
        if data.shape != self.q.shape:
            self.counts["commands_wrong_length"] += 1
            return
        with self._cond:
            self.counts["commands_received"] += 1
            self._judge(data)
            self._command, self._fresh = data, True
            self._cond.notify_all()

    def _judge(self, command: np.ndarray) -> None:
        """Each command against the URDF's limits: its positions, and its step from the command
        before it (one period apart, as the robot's controller takes them)."""
        self.commanded_min = np.minimum(self.commanded_min, command)
        self.commanded_max = np.maximum(self.commanded_max, command)
        self.beyond_position_limits += int(np.any((command < self.lower) | (command > self.upper)))
        if self._previous_command is not None:
            step = np.abs(command - self._previous_command)
            self.beyond_velocity_limits += int(np.any(step > self.speed * self.period_s * (1 + SPEED_TOLERANCE)))
        self._previous_command = command

    def _header(self, frame_id: str):
        types = self.store.types
        # in lockstep the robot's own clock, a period per state (a simulated robot's sim time, as
        # ROS's use_sim_time), else the wall's
        now = self._clock_ns if self.config.lockstep and self._clock_ns is not None else time.time_ns()
        return types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=now // 10**9,
                                                                                        nanosec=now % 10**9),
                                            frame_id=frame_id)

    def _pose(self, position, pitch_rad: float = 0.0):
        types = self.store.types
        x, y, z = (float(v) for v in position)
        return types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=float(np.sin(pitch_rad / 2)), z=0.0,
                                                              w=float(np.cos(pitch_rad / 2))))

    def _serialize(self, msg, msgtype: str) -> bytes:
        return bytes(self.store.serialize_cdr(msg, msgtype))

    def _imu(self, pitch_rad: float) -> bytes:
        types = self.store.types
        zero = types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        gravity = types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=9.81)
        msg = types[IMU](header=self._header("base_link"), orientation=self._pose((0, 0, 0), pitch_rad).orientation,
                         orientation_covariance=np.zeros(9), angular_velocity=zero,
                         angular_velocity_covariance=np.zeros(9), linear_acceleration=gravity,
                         linear_acceleration_covariance=np.zeros(9))
        return self._serialize(msg, IMU)

    def _odometry(self) -> bytes:
        types = self.store.types
        zero = types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        msg = types[ODOMETRY](
            header=self._header("odom"), child_frame_id="base_link",
            pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=self._pose(self.config.base_position),
                                                               covariance=np.zeros(36)),
            twist=types["geometry_msgs/msg/TwistWithCovariance"](
                twist=types["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=np.zeros(36)))
        return self._serialize(msg, ODOMETRY)

    def _object_pose(self) -> bytes:
        msg = self.store.types[POSE_STAMPED](header=self._header("world"), pose=self._pose(self.config.object_position))
        return self._serialize(msg, POSE_STAMPED)

    def _joint_state(self, velocities: np.ndarray) -> bytes:
        order = self.state_order_dropped if self._dropping else self.state_order
        msg = self.store.types[JOINT_STATE](header=self._header(""), name=[self.command_joints[i] for i in order],
                                            position=self.q[order].copy(), velocity=velocities[order].copy(),
                                            effort=np.zeros(0))
        return self._serialize(msg, JOINT_STATE)

    # -- the robot ----------------------------------------------------------------------------
    def _integrate(self) -> np.ndarray:
        """One period of the servos toward the newest command; the joint velocities, rad/s."""
        with self._cond:
            command, fresh, self._fresh = self._command, self._fresh, False
        if command is None:
            return np.zeros_like(self.q)
        if fresh:
            self.counts["commands_applied"] += 1
        before = self.q.copy()
        reach = self.speed * self.period_s
        self.q = self.q + np.clip(command - self.q, -reach, reach)
        return (self.q - before) / self.period_s

    def run(self) -> dict:
        import zenoh
        from zenoh.ext import Int64, z_serialize

        from motionmesh.realtime import PeriodicClock
        from motionmesh.wire.session import session_config

        config = self.config
        state_key = ros2_key(config.joint_states_topic, JOINT_STATE, config.mode, config.domain, self.store)
        command_key = ros2_key(config.command_topic, FLOAT64_MULTI_ARRAY, config.mode, config.domain, self.store)
        try:
            session = zenoh.open(session_config(connect="", listen=config.listen))
        except Exception as exc:
            raise ConfigError(f"the ROS 2 peer cannot listen on {config.listen}: {exc}") from None
        try:
            subscriber = session.declare_subscriber(command_key, self._on_command)
            topics = [(config.joint_states_topic, JOINT_STATE), (config.object_pose_topic, POSE_STAMPED),
                      (config.odometry_topic, ODOMETRY), (config.imu_topic, IMU)]
            publishers = {msgtype: session.declare_publisher(ros2_key(topic, msgtype, config.mode, config.domain,
                                                                      self.store), express=True)
                          for topic, msgtype in topics if topic}
            if self.on_ready is not None:
                self.on_ready()
            commanded_since = None  # when the first command came: the events' time origin
            listened_since = None  # when its JointState first had a subscriber: the duration's
            joint_states = publishers[JOINT_STATE]
            clock = PeriodicClock(self.period_s)
            velocities = np.zeros_like(self.q)
            sent = 0
            started_ns = time.time_ns()
            while not self.stop_event.is_set():
                if not config.lockstep:
                    clock.wait()
                if commanded_since is None and self.counts["commands_received"]:
                    commanded_since = time.monotonic()
                since = -1.0 if commanded_since is None else time.monotonic() - commanded_since
                if listened_since is None and joint_states.matching_status.matching:
                    listened_since = time.monotonic()
                if (config.duration_s is not None and listened_since is not None
                        and time.monotonic() - listened_since >= config.duration_s):
                    break
                tilted = config.tilt_at_s is not None and since >= config.tilt_at_s
                self._dropping = bool(config.drop_joints) and since >= config.drop_at_s
                sent += 1  # one sample per publisher per period: rmw_zenoh's sequence numbers count them
                self._clock_ns = started_ns + sent * int(round(self.period_s * 1e9))
                for msgtype, publisher in publishers.items():
                    payload = {JOINT_STATE: lambda: self._joint_state(velocities), POSE_STAMPED: self._object_pose,
                               ODOMETRY: self._odometry,
                               IMU: lambda: self._imu(np.radians(config.tilt_deg) if tilted else 0.0)}[msgtype]()
                    if config.mode == "rmw_zenoh":
                        publisher.put(payload, attachment=z_serialize((Int64(sent), Int64(time.time_ns()), self._gid)))
                    else:
                        publisher.put(payload)
                self.counts["states_published"] += 1
                if config.lockstep:  # the next state once this one is answered
                    with self._cond:
                        self._cond.wait_for(lambda: self._fresh or self.stop_event.is_set(),
                                            timeout=config.lockstep_timeout_s)
                velocities = self._integrate()
            subscriber.undeclare()
        finally:
            session.close()
        summary = self.summary()
        if config.out:
            from motionmesh.atomic_file import write_atomic

            write_atomic(config.out, json.dumps(summary, indent=2) + "\n")
        return summary

    def summary(self) -> dict:
        seen = np.isfinite(self.commanded_min)
        seqs = self.attachment_seqs
        return {"mode": self.config.mode, "command_joints": list(self.command_joints), **self.counts,
                "beyond_position_limits": self.beyond_position_limits,
                "beyond_velocity_limits": self.beyond_velocity_limits,
                "attachment_seqs_increasing": bool(all(b > a for a, b in zip(seqs, seqs[1:]))) if seqs else None,
                "commanded_min": [float(v) if s else None for v, s in zip(self.commanded_min, seen)],
                "commanded_max": [float(v) if s else None for v, s in zip(self.commanded_max, seen)],
                "final_positions": self.q.tolist()}


def _extra_joint(text: str) -> tuple[str, float]:
    import argparse

    name, sep, value = text.partition("=")
    try:
        return name.strip(), float(value) if sep else 0.0
    except ValueError:
        raise argparse.ArgumentTypeError(f"--extra-joint takes NAME=RADIANS, got {text!r}") from None


def cmd_ros2_peer(args) -> int:
    from motionmesh.app.services import serve

    config = PeerConfig(robot=args.robot, mode=args.mode, domain=args.domain, listen=args.listen,
                        joint_states_topic=args.joint_states_topic, command_topic=args.command_topic,
                        rate_hz=args.rate, lockstep=args.lockstep, lockstep_timeout_s=args.lockstep_timeout,
                        duration_s=args.duration, extra_joints=dict(args.extra_joint or ()),
                        omit_joints=tuple(args.omit or ()), out=args.out,
                        command_joints=tuple(j for j in (args.command_joints or "").split(",") if j),
                        imu_topic=args.imu_topic or "", tilt_at_s=args.tilt_at, tilt_deg=args.tilt_deg,
                        drop_joints=tuple(args.drop or ()), drop_at_s=args.drop_at,
                        odometry_topic=args.odometry_topic or "", object_pose_topic=args.object_pose_topic or "")
    def ready():
        print(f"ros2-peer: a stand-in {config.robot} ({config.mode}, domain {config.domain}) listening on "
              f"{config.listen}, {'lockstep' if config.lockstep else f'{config.rate_hz:g} Hz'}; command joints: "
              f"{len(peer.command_joints)}", flush=True)

    peer = Ros2Peer(config, on_ready=ready)
    return serve(peer, "ros2-peer")


def add_parser(sub, formatter) -> None:
    from motionmesh.app.services import ROBOT_HELP, robot_argument

    peer = sub.add_parser("ros2-peer", help="a stand-in ros2_control robot on Zenoh, to dry-run the ros2 backend",
                          description="A stand-in ros2_control robot: publishes sensor_msgs/msg/JointState on "
                                      "/joint_states and takes std_msgs/msg/Float64MultiArray position commands, "
                                      "over rmw_zenoh's or zenoh-bridge-ros2dds' wire, with ideal position servos. "
                                      "Run the bridge with --backend ros2 against it. Stops on Ctrl-C.",
                          formatter_class=formatter)
    peer.add_argument("--robot", default="hrp4", type=robot_argument, help=ROBOT_HELP + ": whose joints, limits and "
                      "half-sitting")
    peer.add_argument("--mode", default="rmw_zenoh", choices=("rmw_zenoh", "zenoh_bridge"),
                      help="rmw_zenoh's keys and attachments, or zenoh-bridge-ros2dds' plain topics")
    peer.add_argument("--domain", type=int, default=0, help="the ROS domain id (rmw_zenoh)")
    peer.add_argument("--listen", default="tcp/127.0.0.1:7447", metavar="ENDPOINT",
                      help="where the bridge reaches it (rmw_zenoh's router port by default)")
    peer.add_argument("--joint-states-topic", default="/joint_states", metavar="TOPIC")
    peer.add_argument("--command-topic", default="/position_controller/commands", metavar="TOPIC")
    peer.add_argument("--rate", type=float, default=200.0, metavar="HZ", help="its states per second")
    peer.add_argument("--lockstep", action="store_true",
                      help="publish the next state once a command came (at most --lockstep-timeout later)")
    peer.add_argument("--lockstep-timeout", type=float, default=0.02, metavar="S")
    peer.add_argument("--duration", type=float, default=None, metavar="S", help="stop this long after its JointState first has a subscriber (wall time; never, if none comes)")
    peer.add_argument("--extra-joint", action="append", type=_extra_joint, metavar="NAME=RAD",
                      help="a joint it reports and commands that the model does not drive (a finger); repeat")
    peer.add_argument("--omit", action="append", metavar="JOINT", help="a model joint this robot lacks; repeat")
    peer.add_argument("--drop", action="append", metavar="JOINT",
                      help="a joint its JointState stops reporting at --drop-at (an encoder lost); repeat")
    peer.add_argument("--drop-at", type=float, default=0.0, metavar="S", help="when --drop's joints go (s after the first command)")
    peer.add_argument("--command-joints", default=None, metavar="A,B,...",
                      help="its controller's joints parameter, the commands' order (default: the model's, then extras)")
    peer.add_argument("--out", default=None, metavar="FILE.json", help="write what it saw here on exit")
    peer.add_argument("--imu-topic", default=None, metavar="TOPIC",
                      help="also publish its base's orientation as sensor_msgs/msg/Imu here (default: no IMU)")
    peer.add_argument("--tilt-at", type=float, default=None, metavar="S",
                      help="S s after the first command on, its IMU reports the base pitched by --tilt-deg (to see the tilt trip)")
    peer.add_argument("--tilt-deg", type=float, default=30.0, metavar="DEG")
    peer.add_argument("--odometry-topic", default=None, metavar="TOPIC",
                      help="also publish its base's pose as nav_msgs/msg/Odometry here (at x y z = 0 0 0.75, upright)")
    peer.add_argument("--object-pose-topic", default=None, metavar="TOPIC",
                      help="also publish a tracked box's pose as geometry_msgs/msg/PoseStamped here (at 0.35 -0.2 0.85)")
    peer.set_defaults(handler=cmd_ros2_peer)
