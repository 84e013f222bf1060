"""The robot bridge's hardware interface: one position-control API for a simulator or a robot.

Modelled on ros2_control's hardware components: the controller never learns whether it talks
to PyBullet or to a real HRP-4. A backend has a small lifecycle

    unconfigured --configure()--> inactive --activate()--> active
    active --deactivate()--> inactive --shutdown()--> finalized   (shutdown() from any state)

and, while active, a cycle ``read() -> write(targets) -> step()`` at a fixed period. As with
a real robot (and mc_rtc's interfaces), the backend owns the clock: :meth:`RobotBackend.step`
advances exactly one period, and ``RobotState.seq`` counts those periods, so a command can
say which state it answers.

Units and frames: metres, radians, seconds; world frame x forward, y left, z up, ground at
z = 0; quaternions x, y, z, w. Joint vectors are in ``RobotDescription.joint_names`` order.
The base pose is the pose of the root link's frame (the URDF root link, pinocchio's
free-flyer joint), so ``RobotKinematics.configuration(state.base_position,
state.base_quaternion_xyzw, state.joint_positions)`` reproduces the robot's link poses.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from motionmesh.lifecycle import LifecycleError, LifecycleState, require

#: The control period every backend runs at, s (200 Hz, as the paper's mocap and controller).
DEFAULT_PERIOD_S = 0.005


__all__ = ["DEFAULT_PERIOD_S", "BackendDescription", "LifecycleError", "LifecycleState", "RobotBackend", "RobotState"]


@dataclass
class RobotState:
    """What the robot (or simulator) measured at one period.

    Attributes:
        seq: period counter (0 after ``activate()``, +1 per ``step()``); a command answering
            this state echoes it.
        time_s: backend time, s (``seq * period_s`` for the simulator).
        joint_positions: (n,) rad, joint order.
        joint_velocities: (n,) rad/s, joint order.
        base_position: (3,) world position of the root link's frame, m.
        base_quaternion_xyzw: (4,) world orientation of the root link's frame.
        object_poses: object name -> (position (3,) m, quaternion xyzw (4,)) in the world
            frame; for the box scene ``"box"`` is the box's centre and orientation.
        objects_held: whether the robot holds the objects, where the backend knows (a grasp
            sensor, or contact); None where it does not.
    """

    seq: int
    time_s: float
    joint_positions: np.ndarray
    joint_velocities: np.ndarray
    base_position: np.ndarray
    base_quaternion_xyzw: np.ndarray
    object_poses: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    objects_held: bool | None = None


@dataclass
class BackendDescription:
    """What a backend knows that does not change while it runs (the bridge's ``meta``).

    Attributes:
        objects: movable object name -> (k, 3) its points in its own frame, m (for the box,
            its eight corners ``box_c{k}``); their poses come in every ``RobotState``.
        obstacles: static boxes the robot must keep off, [(centre (3,), half extents (3,),
            rotation (3, 3))], world frame, m.
        base_pose: the backend measures the base's pose (a simulator does; a robot without an
            IMU and odometry does not), so balance and sole slip can be watched.
    """

    objects: dict[str, np.ndarray] = field(default_factory=dict)
    obstacles: list = field(default_factory=list)
    base_pose: bool = False


class RobotBackend(abc.ABC):
    """Abstract position-controlled robot: the simulator and the real robot implement it.

    Subclasses implement the ``_on_*`` hooks and :meth:`_read`, :meth:`_write`, :meth:`_step`;
    this class enforces the lifecycle (raising :class:`LifecycleError` on a call the current
    state does not allow).
    """

    #: "pybullet" or "ros2".
    kind: str = ""
    #: :meth:`step` waits for the robot's next state itself (a robot's clock), so the bridge runs
    #: no clock of its own; a simulation is paced by the bridge.
    paced_by_robot: bool = False

    def __init__(self, joint_names, period_s: float = DEFAULT_PERIOD_S):
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self._joint_names = tuple(joint_names)
        self._period_s = float(period_s)
        self._state = LifecycleState.UNCONFIGURED

    # -- properties ---------------------------------------------------------------------
    @property
    def joint_names(self) -> tuple[str, ...]:
        """The joint order of every joint vector read or written."""
        return self._joint_names

    @property
    def period_s(self) -> float:
        """Control period, s (one :meth:`step`)."""
        return self._period_s

    @property
    def lifecycle_state(self) -> LifecycleState:
        return self._state

    def description(self) -> BackendDescription:
        """The backend's static facts (configured); none by default."""
        return BackendDescription()

    def status(self) -> dict:
        """The backend's own counters for the bridge's status (a robot's link); none by default."""
        return {}

    def put_objects_back(self) -> str | None:
        """Put the scene's movable objects back where the scene placed them (a simulator's reset
        between runs of a motion); None when done, else why not. A real robot's objects are put
        back by hand, so by default: why not."""
        return "this robot's objects are put back by hand"

    # -- lifecycle ------------------------------------------------------------------------
    def configure(self) -> None:
        """Connect to the hardware / create the simulation (unconfigured -> inactive)."""
        self._require(LifecycleState.UNCONFIGURED, "configure")
        self._on_configure()
        self._state = LifecycleState.INACTIVE

    def activate(self) -> None:
        """Start commanding: hold the current posture, reset seq to 0 (inactive -> active)."""
        self._require(LifecycleState.INACTIVE, "activate")
        self._on_activate()
        self._state = LifecycleState.ACTIVE

    def deactivate(self) -> None:
        """Stop accepting commands (active -> inactive); the robot keeps its last hold."""
        self._require(LifecycleState.ACTIVE, "deactivate")
        self._on_deactivate()
        self._state = LifecycleState.INACTIVE

    def shutdown(self) -> None:
        """Release everything (any state -> finalized); idempotent."""
        if self._state is LifecycleState.FINALIZED:
            return
        if self._state is LifecycleState.ACTIVE:
            self._on_deactivate()
        if self._state is not LifecycleState.UNCONFIGURED:
            self._on_shutdown()
        self._state = LifecycleState.FINALIZED

    # -- cycle ----------------------------------------------------------------------------
    def read(self) -> RobotState:
        """The current measured state (inactive or active)."""
        self._require((LifecycleState.INACTIVE, LifecycleState.ACTIVE), "read")
        return self._read()

    def write(self, joint_position_targets, seq: int | None = None) -> bool:
        """Submit joint position targets (rad, joint order) for the next period.

        The backend's safety layer may clamp or reject them (see
        :class:`robot_bridge.safety.SafetyFilter`). ``seq`` is the seq of the state the command
        answers; None means "the current state" (an in-process controller answering the
        latest ``read()``). Returns True if the command was accepted (possibly clamped).
        """
        self._require(LifecycleState.ACTIVE, "write")
        return self._write(joint_position_targets, seq)

    def step(self) -> None:
        """Advance one period (apply the newest valid command, or hold)."""
        self._require(LifecycleState.ACTIVE, "step")
        self._step()

    # -- context manager: configure + activate, shutdown on exit --------------------------
    def __enter__(self):
        if self._state is LifecycleState.UNCONFIGURED:
            self.configure()
        if self._state is LifecycleState.INACTIVE:
            self.activate()
        return self

    def __exit__(self, *exc):
        self.shutdown()
        return False

    # -- hooks ----------------------------------------------------------------------------
    @abc.abstractmethod
    def _on_configure(self) -> None: ...

    @abc.abstractmethod
    def _on_activate(self) -> None: ...

    def _on_deactivate(self) -> None:
        pass

    @abc.abstractmethod
    def _on_shutdown(self) -> None: ...

    @abc.abstractmethod
    def _read(self) -> RobotState: ...

    @abc.abstractmethod
    def _write(self, joint_position_targets, seq: int | None) -> bool: ...

    @abc.abstractmethod
    def _step(self) -> None: ...

    def _require(self, allowed, what: str) -> None:
        require(self, self._state, allowed, what)
