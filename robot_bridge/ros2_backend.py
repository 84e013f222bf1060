"""The ros2 backend: a ros2_control robot behind the same position-control interface as the
simulation, reached over Zenoh (:mod:`robot_bridge.ros2_wire`: rmw_zenoh or
zenoh-bridge-ros2dds).

What the robot runs: ``joint_state_broadcaster`` publishing ``sensor_msgs/msg/JointState`` on
``/joint_states`` at the control rate (its ``publish_rate``: 200 Hz), and a
``forward_command_controller/ForwardCommandController`` with ``interface_name: position``
taking ``std_msgs/msg/Float64MultiArray`` on ``/<controller>/commands`` in the order of its
``joints`` parameter.

The robot owns the clock (as mc_rtc's interfaces do): :meth:`Ros2Backend.step` sends the
period's target and waits for the robot's next JointState; each one is a period (``seq`` + 1).
States are read by name, in any order. Joints the command carries that the model does not drive
(fingers, say) are held where they were measured at :meth:`configure`; a model joint the robot
does not report is a :class:`Ros2RobotError` at configure, before any command.

Safety (:mod:`robot_bridge.safety`, the same filter as the simulation's) sits in front: limits,
watchdog, estop, and :data:`VELOCITY_SCALE` of the velocity limits for a first run, a too fast
step scaled down as a whole (its direction kept, so the soles stay together). The meta tells the
controller that scale, and it plays the motion that much slower (``ControllerConfig.speed``), so
the whole motion happens, slowly, rather than its fast parts being cut. A robot
that stops publishing for ``state_timeout_s`` trips a hold (``robot_silent``: the last target
is sent again every ``state_timeout_s`` while it is silent, and on every state after, until
reset). With ``dry_run`` every command is judged and
counted but none is sent. The base: an odometry topic (``nav_msgs/msg/Odometry``) gives its
pose; an IMU (``sensor_msgs/msg/Imu``, its frame taken as the root link's) its orientation, the
position then coming from the soles (the sole-slip trip then only sees a tilt the legs do not
explain); with neither, nothing measures it: its pose comes from
the joints with the soles where they stood (:mod:`robot_bridge.sole_odometry`), and the trips
that need a measured base (tilt, slipping soles, the COM) are off (``description().base_pose``
is False). The box: a tracker's ``geometry_msgs/msg/PoseStamped`` gives its pose where there is
one; by default it is taken to be held once both palms are at it and, untracked, to move with
the hands (:mod:`robot_bridge.carried_object`), so that the controller follows its plan while
carrying it instead of reaching back for a box that still seems to be on the table.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from motionmesh.errors import ConfigError, MotionMeshError
from robot_bridge import ros2_wire
from robot_bridge.backend import DEFAULT_PERIOD_S, BackendDescription, RobotBackend, RobotState
from robot_bridge.safety import SafetyFilter
from robot_bridge.sole_odometry import SoleOdometry

#: The fraction of the velocity limits the safety filter allows on a robot by default: a first
#: run is slow (the fast parts of a motion lag behind it); raise it once the motion is trusted.
VELOCITY_SCALE = 0.25
#: The robot's default Zenoh endpoint: rmw_zenoh's router (``ros2 run rmw_zenoh_cpp rmw_zenohd``)
#: and zenoh-bridge-ros2dds both listen on port 7447.
ROBOT_ENDPOINT = "tcp/127.0.0.1:7447"


class Ros2RobotError(MotionMeshError):
    """The robot cannot be driven as configured (not reachable, joints missing), with the reason."""


class JointsMissing(Ros2RobotError):
    """A JointState lacks some of the model's joints (``missing``: their names)."""

    def __init__(self, message: str, missing: list[str]):
        super().__init__(message)
        self.missing = missing


@dataclass(frozen=True)
class Ros2Config:
    """The ``[bridge.ros2]`` table: how to reach the robot and map its joints.

    Attributes:
        mode: ``rmw_zenoh`` (ROS 2 Jazzy and later, ``RMW_IMPLEMENTATION=rmw_zenoh_cpp``) or
            ``zenoh_bridge`` (zenoh-bridge-ros2dds, any distribution).
        domain: the ROS domain id (rmw_zenoh's key prefix).
        connect: the Zenoh endpoint of the robot's side (rmw_zenoh's router, or the bridge).
        zenoh_config: a Zenoh JSON5 config for the robot's side instead of ``connect``.
        joint_states_topic: ``joint_state_broadcaster``'s topic.
        command_topic: the ForwardCommandController's ``/<controller>/commands``.
        command_joints: the controller's ``joints`` parameter (the command's order), robot
            names; empty: the model's joints in the robot description's ``joint_names`` order.
        joint_names: model joint -> the robot's name for it, where they differ (default: the
            URDF's names).
        velocity_scale: the fraction of the velocity limits the safety filter allows
            (:data:`VELOCITY_SCALE`: slow, for a first run on hardware).
        state_timeout_s: no JointState for this long trips a hold (``robot_silent``); 0.1 s is
            the watchdog's 20 periods.
        connect_timeout_s: how long configure waits for the robot's first JointState.
        dry_run: compute, judge and count every command but send none (shadow mode).
        imu_topic: a ``sensor_msgs/msg/Imu`` on the root link (its orientation), "" for none:
            the tilt and COM trips watch it.
        odometry_topic: a ``nav_msgs/msg/Odometry`` of the root link in the world, "" for none:
            the base pose itself; all trips watch it.
        object_pose_topic: a ``geometry_msgs/msg/PoseStamped`` of the box in the world (a
            tracker's), "" for none: its pose then comes from there (``object_tracking`` still
            guesses whether it is held).
        object_tracking: ``hands``: a box is held once both palms are at it and moves with them
            (:mod:`robot_bridge.carried_object`); ``none``: it stays where the scene puts it and
            whether it is held is unknown (the controller then reaches for it all along).
        period_s: the robot's control period (``joint_state_broadcaster``'s publish period).
        velocity_clock: what the velocity clamp's time is: ``wall`` (default: a robot's states come
            in real time, and a flood of them must not let it move faster) or ``stamps`` (the
            JointStates' own stamps: a simulated robot whose clock waits for each command, as the
            stand-in's ``--lockstep``, runs faster than the wall clock).
    """

    mode: str = "rmw_zenoh"
    domain: int = 0
    connect: str = ROBOT_ENDPOINT
    zenoh_config: str | None = None
    joint_states_topic: str = "/joint_states"
    command_topic: str = "/position_controller/commands"
    command_joints: tuple[str, ...] = ()
    joint_names: dict[str, str] = field(default_factory=dict, hash=False)
    velocity_scale: float = VELOCITY_SCALE
    state_timeout_s: float = 0.1
    connect_timeout_s: float = 5.0
    dry_run: bool = False
    imu_topic: str = ""
    odometry_topic: str = ""
    object_pose_topic: str = ""
    object_tracking: str = "hands"
    period_s: float = DEFAULT_PERIOD_S
    velocity_clock: str = "wall"

    def __post_init__(self):
        if self.velocity_clock not in ("wall", "stamps"):
            raise ConfigError(f"the ros2 velocity_clock must be wall or stamps, got {self.velocity_clock!r}")
        if self.mode not in ros2_wire.MODES:
            raise ConfigError(f"the ros2 mode must be one of {', '.join(ros2_wire.MODES)}, got {self.mode!r}")
        optional = (self.imu_topic, self.odometry_topic, self.object_pose_topic)  # "" for none
        for topic in (self.joint_states_topic, self.command_topic) + tuple(t for t in optional if t):
            ros2_wire.check_topic(topic, self.mode, self.domain)
        if not 0 < self.velocity_scale <= 1:
            raise ConfigError(f"the ros2 velocity_scale must be in (0, 1], got {self.velocity_scale}")
        for name in ("state_timeout_s", "connect_timeout_s", "period_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"the ros2 {name} must be > 0, got {getattr(self, name)}")
        if self.object_tracking not in ("hands", "none"):
            raise ConfigError(f"the ros2 object_tracking must be hands or none, got {self.object_tracking!r}")
        if len(set(self.command_joints)) != len(self.command_joints):
            raise ConfigError("the ros2 command_joints name a joint twice")


class _Newest:
    """The newest JointState, written by Zenoh's thread and taken by the bridge's loop."""

    def __init__(self):
        self.cond = threading.Condition()
        self.msg: ros2_wire.JointStateMsg | None = None
        self.count = 0  # JointStates received
        self.malformed = 0
        self.missing_attachment = 0


class Ros2Backend(RobotBackend):
    """A ros2_control robot over Zenoh (module docstring).

    Args:
        robot: the robot description (joint order, limits, soles).
        config: the ``[bridge.ros2]`` table.
        objects: name -> (k, 3) points in the object's frame, m (the box's corners).
        object_poses: name -> (position (3,), quaternion xyzw (4,)) where the objects stand.
        object_half_extents: name -> (3,) an object's half sizes, m, for ``object_tracking``.
        obstacles: static boxes (centre, half extents, rotation), world frame, m.
        safety: keyword arguments for :class:`SafetyFilter` (``velocity_scale`` defaults to the
            config's).
    """

    kind = "ros2"
    #: the robot's JointStates pace the loop (the bridge runs no clock of its own)
    paced_by_robot = True

    def __init__(self, robot, config: Ros2Config = Ros2Config(), objects=None, object_poses=None, obstacles=(),
                 safety: dict | None = None, object_half_extents=None):
        super().__init__(robot.joint_names, config.period_s)
        self.robot, self.config = robot, config
        self.objects = {k: np.asarray(v, dtype=float) for k, v in (objects or {}).items()}
        self.object_poses = {k: (np.asarray(p, dtype=float), np.asarray(q, dtype=float))
                             for k, (p, q) in (object_poses or {}).items()}
        self.obstacles = list(obstacles)
        self.carried = {}  # name -> CarriedObject: where the hands put it (object_tracking "hands")
        if config.object_tracking == "hands":
            from robot_bridge.carried_object import CarriedObject

            self.carried = {name: CarriedObject(*self.object_poses[name], half)
                            for name, half in (object_half_extents or {}).items() if name in self.object_poses}
        self.safety = SafetyFilter(robot, config.period_s, **{"velocity_scale": config.velocity_scale,
                                                               "uniform_velocity_clamp": True, **(safety or {})})
        self.robot_names = tuple(config.joint_names.get(n, n) for n in robot.joint_names)
        unknown = sorted(set(config.joint_names) - set(robot.joint_names))
        if unknown:
            raise ConfigError(f"[bridge.ros2] joint_names maps {unknown[0]!r}, which is no joint of {robot.name}")
        self.command_joints = tuple(config.command_joints) or self.robot_names
        self.state_key = ros2_wire.topic_key(config.joint_states_topic, ros2_wire.JOINT_STATE, config.mode, config.domain)
        self.command_key = ros2_wire.topic_key(config.command_topic, ros2_wire.FLOAT64_MULTI_ARRAY, config.mode,
                                               config.domain)
        self.odometry = SoleOdometry(robot)
        self.fault: str | None = None  # why the backend tripped a hold (robot_silent)
        self.counts = {"joint_states": 0, "joint_states_malformed": 0, "commands_sent": 0, "commands_withheld": 0,
                       "robot_silent": 0, "base_sensor_malformed": 0, "joint_states_without_attachment": 0,
                       "joint_states_not_finite": 0}
        self._period_wall: float | None = None  # when the last period's JointState was taken (monotonic s)
        self._newest = _Newest()
        #: the base's sensors: topic -> (message type, decoder, the newest decoded value or None)
        self._base_sensors = {topic: [msgtype, decode, None] for topic, msgtype, decode in (
            (config.imu_topic, ros2_wire.IMU, ros2_wire.decode_imu_orientation),
            (config.odometry_topic, ros2_wire.ODOMETRY, ros2_wire.decode_odometry_pose)) if topic}
        self._sensors = dict(self._base_sensors)  # and the object tracker's, all awaited at configure
        if config.object_pose_topic:
            self._sensors[config.object_pose_topic] = [ros2_wire.POSE_STAMPED, ros2_wire.decode_pose_stamped, None]
        self._session = None
        self._publisher = None
        self._subscriber = None
        self._taken = 0  # the newest JointState's count at the last read
        self._measured: RobotState | None = None
        self._measured_stamp_ns = 0  # the JointState stamp of _measured
        self._seq = 0
        self._sent = 0  # rmw_zenoh's sequence numbers count from 1
        self._gid = os.urandom(16)
        self._by_names: dict[tuple, np.ndarray] = {}
        self._command = None  # (the model joints' command slots, the other joints' slots, their held values)

    # -- lifecycle ----------------------------------------------------------------------------
    def _on_configure(self) -> None:
        from motionmesh.wire.session import open_session

        config = self.config
        try:
            self._session = open_session(connect=config.connect, listen=None, config_file=config.zenoh_config)
        except ConfigError as exc:
            raise Ros2RobotError(f"cannot reach the robot's Zenoh side: {exc}") from None
        try:
            self._subscriber = self._session.declare_subscriber(self.state_key, self._on_joint_state)
            self._sensor_subscribers = [self._session.declare_subscriber(
                ros2_wire.topic_key(topic, sensor[0], config.mode, config.domain),
                lambda sample, sensor=sensor: self._on_base_sensor(sample, sensor)) for topic, sensor in self._sensors.items()]
            first = self._wait_for_state(0, config.connect_timeout_s)
            if first is None:
                raise Ros2RobotError(
                    f"no {ros2_wire.JOINT_STATE} on {self.state_key!r} within {config.connect_timeout_s:g} s "
                    f"(is joint_state_broadcaster running, reachable at {config.zenoh_config or config.connect}, "
                    f"in mode {config.mode}?)")
            self._wait_for_base_sensors(config.connect_timeout_s)
            self._command = self._command_layout(first)
            self._publisher = self._session.declare_publisher(self.command_key, express=True)
            self._measured = self._to_state(first, 0)  # the soles stand where this posture puts them
            if not _finite(self._measured):
                raise Ros2RobotError("the robot's first JointState is not finite (NaN or inf): nothing is sent to a "
                                     "robot whose posture is not known")
        except Exception:
            self._close()
            raise

    def _on_activate(self) -> None:
        self._seq = 0
        self.fault = None
        self._period_wall = None
        msg = self._take(block_s=None) or self._newest.msg
        measured = self._to_state(msg, 0)
        if not _finite(measured):
            raise Ros2RobotError("the robot's JointState is not finite (NaN or inf) at activation: nothing is sent")
        self._measured = measured
        self.safety.reset(posture=self._measured.joint_positions, restart_seq=True)
        self.safety.observe_state(self._seq)

    def _on_shutdown(self) -> None:
        self._close()

    def _close(self) -> None:
        if self._session is not None:
            try:
                self._session.close()
            except Exception:  # already closing
                pass
        self._session = self._publisher = self._subscriber = None

    # -- cycle --------------------------------------------------------------------------------
    def _read(self) -> RobotState:
        if self._seq == 0 and self._newest.count > self._taken:  # before the first period: the newest posture
            self._measured = self._to_state(self._take(block_s=None), 0)
        return self._measured

    def _write(self, joint_position_targets, seq: int | None) -> bool:
        return self.safety.check(joint_position_targets, self._seq if seq is None else seq).accepted

    def _step(self) -> None:
        self._send(self.safety.tick())
        msg = self._take(block_s=self.config.state_timeout_s)
        if msg is None:
            self.counts["robot_silent"] += 1
            if self.fault is None:
                self.fault = (f"robot_silent: no {ros2_wire.JOINT_STATE} for {self.config.state_timeout_s:g} s")
                self.safety.trip("robot_silent", self.fault)
            return  # no new period: the bridge waits again
        stamp_before = self._measured_stamp_ns
        try:
            measured = self._to_state(msg, self._seq + 1)
        except JointsMissing as exc:  # the robot stopped reporting a joint: hold, as if silent
            if self.fault is None:
                self.fault = (f"joints_missing: the robot stopped reporting {_listed(exc.missing)} "
                              f"after state {self._seq}")
                self.safety.trip("joints_missing", self.fault)
            return
        if not _finite(measured):  # a sensor's NaN would blind the watch's trips: hold, as if silent
            self.counts["joint_states_not_finite"] += 1
            if self.fault is None:
                self.fault = f"state_not_finite: the robot's state after {self._seq} is not finite"
                self.safety.trip("state_not_finite", self.fault)
            return
        self._measured = measured
        # the velocity clamp is per wall-clock time: a flood of JointStates (each a period) must not
        # multiply the speed the clamp allows
        now = time.monotonic()
        if self.config.velocity_clock == "stamps":
            elapsed = (msg.stamp_ns - stamp_before) * 1e-9
        else:
            elapsed = now - self._period_wall if self._period_wall is not None else self.period_s
        self._period_wall = now
        self.safety.set_elapsed(elapsed)
        self._seq += 1
        self.safety.observe_state(self._seq)

    # -- estop (the bridge's estop and reset keys) -----------------------------------------------
    def estop(self) -> None:
        self.safety.estop()

    def reset_estop(self) -> None:
        """Leave the estop or a trip: hold the measured posture until the next valid command."""
        self.fault = None
        self.safety.reset(posture=self._measured.joint_positions)

    def description(self) -> BackendDescription:
        """The task's objects and obstacles; the base pose measured where an IMU or odometry is."""
        return BackendDescription(dict(self.objects), list(self.obstacles), base_pose=bool(self._base_sensors))

    def status(self) -> dict:
        """The robot side's counters (the bridge's status carries them)."""
        return {"mode": self.config.mode, "dry_run": self.config.dry_run, "fault": self.fault, **self.counts}

    # -- internals ------------------------------------------------------------------------------
    def _on_joint_state(self, sample) -> None:
        newest = self._newest
        if self.config.mode == "rmw_zenoh":
            # as rmw_zenoh's own subscribers: a sample without a valid attachment is no ROS 2
            # publisher's (a peer beside the robot's), dropped and counted
            try:
                if sample.attachment is None:
                    raise ros2_wire.Ros2WireError("no attachment")
                ros2_wire.parse_rmw_attachment(sample.attachment.to_bytes())
            except ros2_wire.Ros2WireError:
                with newest.cond:
                    newest.missing_attachment += 1
                return
        try:
            msg = ros2_wire.decode_joint_state(sample.payload.to_bytes())
        except ros2_wire.Ros2WireError:
            with newest.cond:
                newest.malformed += 1
            return
        with newest.cond:
            newest.msg = msg
            newest.count += 1
            newest.cond.notify_all()

    def _on_base_sensor(self, sample, sensor: list) -> None:
        try:
            sensor[2] = sensor[1](sample.payload.to_bytes())
        except ros2_wire.Ros2WireError:
            self.counts["base_sensor_malformed"] += 1

    def _wait_for_base_sensors(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        for topic, (msgtype, _, _) in self._sensors.items():
            while self._sensors[topic][2] is None:
                if time.monotonic() > deadline:
                    raise Ros2RobotError(f"no {msgtype} on {topic} within {timeout_s:g} s (configured in "
                                         f"[bridge.ros2]; \"\" if the robot has none)")
                time.sleep(0.01)

    def _wait_for_state(self, after: int, timeout_s: float):
        newest = self._newest
        deadline = time.monotonic() + timeout_s
        with newest.cond:
            while newest.count <= after:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                newest.cond.wait(left)
            return newest.msg

    def _take(self, block_s: float | None):
        """The newest JointState newer than the last taken (waiting ``block_s`` at most; None:
        do not wait), or None."""
        newest = self._newest
        with newest.cond:
            if block_s is not None:
                deadline = time.monotonic() + block_s
                while newest.count <= self._taken:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    newest.cond.wait(left)
            self.counts["joint_states"] = newest.count
            self.counts["joint_states_malformed"] = newest.malformed
            self.counts["joint_states_without_attachment"] = newest.missing_attachment
            if newest.count <= self._taken:
                return None
            self._taken = newest.count
            return newest.msg

    def _indices(self, names: tuple) -> np.ndarray:
        """Where each model joint is in a JointState with these names (cached per name order)."""
        found = self._by_names.get(names)
        if found is None:
            where = {name: i for i, name in enumerate(names)}
            missing = [robot for robot in self.robot_names if robot not in where]
            if missing:
                raise JointsMissing(f"the robot does not report {len(missing)} of the model's joints "
                                    f"({_listed(missing)}): map them with [bridge.ros2] joint_names", missing)
            found = np.array([where[r] for r in self.robot_names])
            self._by_names[names] = found
        return found

    def _to_state(self, msg, seq: int) -> RobotState:
        """The robot's state ``seq`` from a JointState (and the base's and the box's sensors)."""
        index = self._indices(msg.names)
        joints = msg.positions[index]
        if len(msg.velocities):
            velocities = msg.velocities[index]
        elif self._measured is not None:
            # states may have been skipped (only the newest is taken): the stamps say how long it was
            elapsed_ns = msg.stamp_ns - self._measured_stamp_ns
            velocities = (joints - self._measured.joint_positions) / (elapsed_ns * 1e-9 if elapsed_ns > 0 else self.period_s)
        else:
            velocities = np.zeros_like(joints)
        self._measured_stamp_ns = msg.stamp_ns
        imu = self._base_sensors.get(self.config.imu_topic, (None, None, None))[2]
        odometry = self._base_sensors.get(self.config.odometry_topic, (None, None, None))[2]
        if odometry is not None:
            base_position, base_quaternion = odometry[0].copy(), odometry[1].copy()
            self.odometry.set_base(joints, base_position, base_quaternion)
        else:
            base_position, base_quaternion = self.odometry.base_pose(joints, imu)
        poses = {k: (p.copy(), q.copy()) for k, (p, q) in self.object_poses.items()}
        tracked = self._sensors.get(self.config.object_pose_topic, (None, None, None))[2]
        if tracked is not None and "box" in poses:
            poses["box"] = (tracked[0].copy(), tracked[1].copy())
        held = None
        if self.carried:
            palms = self.odometry.palms()
            held = False
            for name, carried in self.carried.items():
                poses[name], in_hands = carried.update(palms, poses[name] if tracked is not None else None)
                held = held or in_hands
        return RobotState(seq=seq, time_s=seq * self.period_s, joint_positions=joints,
                          joint_velocities=velocities, base_position=base_position,
                          base_quaternion_xyzw=base_quaternion, object_poses=poses, objects_held=held)

    def _command_layout(self, msg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(command slots of the model's joints, command slots of the others, their held values)."""
        self._indices(msg.names)  # every model joint reported, or the error
        model_slot = {robot: i for i, robot in enumerate(self.robot_names)}
        reported = {name: i for i, name in enumerate(msg.names)}
        unknown = [j for j in self.command_joints if j not in model_slot and j not in reported]
        if unknown:
            raise Ros2RobotError(f"the command's joints {', '.join(unknown)} are neither the model's nor reported "
                                 f"by the robot: check [bridge.ros2] command_joints")
        lacking = [r for r in self.robot_names if r not in self.command_joints]
        if lacking:
            raise Ros2RobotError(f"the command (the controller's joints parameter) lacks the model's joints "
                                 f"{', '.join(lacking[:5])}: check [bridge.ros2] command_joints")
        slots = np.array([self.command_joints.index(r) for r in self.robot_names])
        others = np.array([i for i, j in enumerate(self.command_joints) if j not in model_slot], dtype=int)
        held = np.array([msg.positions[reported[self.command_joints[i]]] for i in others], dtype=float)
        bad = [self.command_joints[i] for i, v in zip(others, held) if not np.isfinite(v)]
        if bad:
            raise Ros2RobotError(f"the robot reports {_listed(bad)} (held where measured: the model does not drive "
                                 f"them) as not finite: nothing is sent")
        limits = self._urdf_limits()
        outside = [self.command_joints[i] for i, v in zip(others, held) if self.command_joints[i] in limits
                   and not limits[self.command_joints[i]][0] <= v <= limits[self.command_joints[i]][1]]
        if outside:
            raise Ros2RobotError(f"the robot reports {_listed(outside)} (held where measured: the model does not "
                                 f"drive them) beyond their URDF limits: nothing is sent")
        return slots, others, held

    def _urdf_limits(self) -> dict[str, tuple[float, float]]:
        """Position limits of the URDF's 1-dof joints by the robot's names for them (the passive
        ones too), rad."""
        from motionmesh.robots.registry import _full_model

        model = _full_model(self.robot.urdf_path)
        to_robot = {**{n: n for n in model.names}, **dict(self.config.joint_names)}
        return {to_robot.get(name, name): (float(model.lowerPositionLimit[model.idx_qs[j]]),
                                           float(model.upperPositionLimit[model.idx_qs[j]]))
                for j, name in enumerate(model.names) if j > 1 and model.nqs[j] == 1}

    def _send(self, targets) -> None:
        if self.config.dry_run:
            self.counts["commands_withheld"] += 1
            return
        slots, others, held = self._command
        command = np.empty(len(self.command_joints))
        command[slots] = targets
        command[others] = held
        payload = ros2_wire.encode_float64_multi_array(command)
        if self.config.mode == "rmw_zenoh":
            self._sent += 1
            self._publisher.put(payload, attachment=ros2_wire.rmw_attachment(self._sent, time.time_ns(), self._gid))
        else:
            self._publisher.put(payload)
        self.counts["commands_sent"] += 1


def _finite(state: RobotState) -> bool:
    return bool(np.isfinite(state.joint_positions).all() and np.isfinite(state.joint_velocities).all()
                and np.isfinite(state.base_position).all() and np.isfinite(state.base_quaternion_xyzw).all())


def _listed(names: list[str], most: int = 5) -> str:
    return ", ".join(names[:most]) + (", ..." if len(names) > most else "")
