"""The safety layer next to the hardware: never trust a command (DESIGN.md, "Safety lives in the bridge").

:class:`SafetyFilter` sits between whoever sends joint position targets (the controller, over
Zenoh or in-process) and the motors. Per command it

* rejects a command of the wrong length or shape (``wrong_length``), one that is not numeric
  (``malformed``) or holds NaN/inf (``non_finite``);
* rejects a command answering an old state: ``repeated_seq`` (the seq already accepted),
  ``stale_seq`` (older than the last accepted one, or more than ``max_command_age_periods``
  behind the newest state), ``future_seq`` (a state that was never published);
* rejects every command while the emergency stop is latched (``estop``);
* clamps targets into the joint limits (``position_limit``) and then to at most
  ``velocity_scale * velocity_limit * period_s`` away from the target currently applied
  (``velocity_limit``): joint by joint, or (``uniform_velocity_clamp``) the whole step scaled
  down by its worst joint, which keeps the step's direction: the legs, which close a chain
  through the floor, then keep their soles together (joint by joint, a quarter of the limits
  pulled a kinematic robot's soles 3.7 cm apart during the box motion); and then so that the
  step changes by at most ``acceleration_limit * period_s^2`` from the last applied step
  (``acceleration_limit``: the robot's ``[limits.acceleration]``, the bounds the controller's own
  steps keep, so that only a command the controller would never send is clamped), the position
  limits still first.
  With ``position_margin_rad`` > 0 the targets are kept that far inside the limits (soft
  limits: a position servo overshoots a target on its hard limit by its tracking error); a
  target between a soft and a hard limit is moved in without being counted, only one beyond
  the hard limit is a ``position_limit`` clamp.

Every rejection and clamp is counted under its reason (``counts``) and logged (the first of
each reason as a warning, later ones at debug level, so a 200 Hz stream does not flood the log).

Hold: the motors always get the last safe target (the last accepted command, or the posture
the filter was seeded with). A rejected command leaves it in place (mode ``holding``); so does
the watchdog when no valid command came for ``watchdog_periods`` periods (reason ``watchdog``,
counted once per lapse); the estop latches ``stopped`` until :meth:`SafetyFilter.reset`.
Modes are the bridge status' ``running`` / ``holding`` / ``stopped``.

The filter is pure Python and clock-free: the backend calls :meth:`SafetyFilter.observe_state`
when it publishes a state and :meth:`SafetyFilter.tick` once per period to get the target to
apply. Units: rad, rad/s, s.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass

import numpy as np

from motionmesh.errors import ConfigError
from motionmesh.robots.registry import RobotDescription
from motionmesh.support import signed_distance_to_polygon, support_polygon

log = logging.getLogger(__name__)

RUNNING, HOLDING, STOPPED = "running", "holding", "stopped"

#: Reasons a command is rejected (the command is dropped, the hold target stays).
REJECT_REASONS = ("wrong_length", "malformed", "non_finite", "repeated_seq", "stale_seq", "future_seq", "estop")
#: Reasons a command is modified but applied.
CLAMP_REASONS = ("position_limit", "velocity_limit", "acceleration_limit")
#: How far a step may pass the acceleration bound before it is clamped, rad: the controller's steps
#: keep the same bound, up to rounding.
ACCELERATION_SLACK_RAD = 1e-9
#: Events that put the filter into hold without a command.
EVENT_REASONS = ("watchdog", "estop_triggered")


@dataclass(frozen=True)
class SafetyVerdict:
    """The outcome of :meth:`SafetyFilter.check` for one command.

    Attributes:
        accepted: True if the command will be applied (possibly clamped).
        target: (n,) the target the motors get from the next period on, rad (a copy).
        reasons: why the command was rejected (one reason) or clamped (zero to two reasons).
    """

    accepted: bool
    target: np.ndarray
    reasons: tuple[str, ...]


class SafetyFilter:
    """Checks, clamps or rejects joint position commands; holds on rejection, watchdog, estop.

    Args:
        robot: limits (``lower``, ``upper``, ``velocity_limit``) and joint order.
        period_s: control period, s; the velocity clamp allows ``velocity_limit * period_s``
            of motion per accepted command (one command per period).
        watchdog_periods: hold after this many periods without a valid command.
        max_command_age_periods: a command answering a state older than this many periods
            is stale (the controller fell behind; its targets are out of date).
        initial_posture: the first hold target (rad); default ``robot.half_sitting``. The
            backend seeds it with the measured posture on activation (:meth:`reset`).
        velocity_scale: fraction of the velocity limits allowed (<= 1 to keep a margin).
        position_margin_rad: keep targets this far inside the joint limits, rad (0 = on them).
        uniform_velocity_clamp: scale a too fast step as a whole instead of joint by joint
            (module docstring).
        acceleration_limit: bound the change of the step per period (module docstring): True
            (default) with the robot's ``acceleration_limit``, rad/s^2, False for none.
    """

    def __init__(
        self,
        robot: RobotDescription,
        period_s: float,
        watchdog_periods: int = 20,
        max_command_age_periods: int = 10,
        initial_posture=None,
        velocity_scale: float = 1.0,
        position_margin_rad: float = 0.0,
        uniform_velocity_clamp: bool = False,
        acceleration_limit: bool = True,
    ):
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        if watchdog_periods < 1 or max_command_age_periods < 0:
            raise ValueError("watchdog_periods must be >= 1 and max_command_age_periods >= 0")
        if not 0 < velocity_scale <= 1:
            raise ValueError(f"velocity_scale must be in (0, 1], got {velocity_scale}")
        if not position_margin_rad >= 0:
            raise ValueError(f"position_margin_rad must be >= 0, got {position_margin_rad}")
        self.robot = robot
        self.n = len(robot.joint_names)
        self.period_s = float(period_s)
        self.watchdog_periods = int(watchdog_periods)
        self.max_command_age_periods = int(max_command_age_periods)
        self.lower = np.array(robot.lower, dtype=float)
        self.upper = np.array(robot.upper, dtype=float)
        margin = np.minimum(float(position_margin_rad), (self.upper - self.lower) / 4)
        self.soft_lower, self.soft_upper = self.lower + margin, self.upper - margin
        self.velocity_scale = float(velocity_scale)
        self.uniform_velocity_clamp = bool(uniform_velocity_clamp)
        self.max_step = np.array(robot.velocity_limit, dtype=float) * self.period_s * velocity_scale
        accelerations = getattr(robot, "acceleration_limit", None)
        self.max_step_change = (np.array(accelerations, dtype=float) * self.period_s ** 2
                                if acceleration_limit and accelerations is not None else None)
        self._last_step = np.zeros(self.n)  # the last applied change of the target, rad per period
        self._step_fraction = 1.0  # of max_step allowed now (set_elapsed)
        self.counts: Counter[str] = Counter()
        self.last_reason: str | None = None
        self.last_accepted_seq: int | None = None
        self.state_seq: int | None = None
        self._applied = self._hold_posture(robot.half_sitting if initial_posture is None else initial_posture,
                                           f"initial_posture must have shape ({self.n},) and be finite")
        self._pending: np.ndarray | None = None
        self._idle_periods = 0
        self.mode = HOLDING  # until the first valid command

    # -- inputs -----------------------------------------------------------------------------
    def set_elapsed(self, elapsed_s: float) -> None:
        """The wall time since the last period, s, for a robot whose states are its clock: the next
        command's step is bounded by the speed over that time (at most a period's), so that
        states that come faster than the period do not let the robot move faster."""
        fraction = min(max(float(elapsed_s) / self.period_s, 0.0), 1.0) if np.isfinite(elapsed_s) else 1.0
        self._step_fraction = fraction

    def observe_state(self, seq: int) -> None:
        """The backend published the state ``seq``: commands are judged against it."""
        self.state_seq = int(seq)

    def check(self, targets, seq: int | None) -> SafetyVerdict:
        """Judge one command: joint position targets (rad, joint order) answering state ``seq``.

        ``seq`` None skips the sequence checks (only for callers that have no states, e.g. a
        test); the backends always pass one.
        """
        self.counts["commands"] += 1
        if self.mode == STOPPED:
            return self._reject("estop")
        try:
            cmd = np.array(targets, dtype=float)
        except (TypeError, ValueError):
            return self._reject("malformed")
        if cmd.shape != (self.n,):
            return self._reject("wrong_length", f"shape {cmd.shape}, expected ({self.n},)")
        if not np.all(np.isfinite(cmd)):
            return self._reject("non_finite", f"joints {np.flatnonzero(~np.isfinite(cmd)).tolist()}")
        if seq is not None:
            if isinstance(seq, bool) or not isinstance(seq, (int, np.integer)):
                return self._reject("malformed", f"seq {seq!r} is not an integer")
            seq = int(seq)
            if self.last_accepted_seq is not None and seq == self.last_accepted_seq:
                return self._reject("repeated_seq", f"seq {seq}")
            if self.last_accepted_seq is not None and seq < self.last_accepted_seq:
                return self._reject("stale_seq", f"seq {seq} < last accepted {self.last_accepted_seq}")
            if self.state_seq is not None:
                if seq > self.state_seq:
                    return self._reject("future_seq", f"seq {seq} > newest state {self.state_seq}")
                if seq < self.state_seq - self.max_command_age_periods:
                    return self._reject("stale_seq", f"seq {seq} is {self.state_seq - seq} periods old")

        reasons = []
        beyond = (cmd < self.lower) | (cmd > self.upper)
        clipped = np.clip(cmd, self.soft_lower, self.soft_upper)
        if np.any(beyond):
            reasons.append("position_limit")
            self._count("position_limit", f"joints {np.flatnonzero(beyond).tolist()}")
        max_step = self.max_step * self._step_fraction if self._step_fraction < 1.0 else self.max_step
        if self.uniform_velocity_clamp:
            step = clipped - self._applied
            worst = float(np.max(np.abs(step) / np.maximum(max_step, 1e-12)))
            limited = self._applied + step / worst if worst > 1.0 else clipped
        else:
            limited = np.clip(clipped, self._applied - max_step, self._applied + max_step)
        if np.any(limited != clipped):
            reasons.append("velocity_limit")
            self._count("velocity_limit", f"joints {np.flatnonzero(limited != clipped).tolist()}")
        if self.max_step_change is not None:
            step = limited - self._applied
            bound = self.max_step_change + ACCELERATION_SLACK_RAD
            if self.uniform_velocity_clamp:  # the step scaled as a whole: its direction kept
                scale = _scale_within(step, self._last_step, bound)
                ramped = limited if scale >= 1.0 else self._applied + scale * step
            else:
                ramped = self._applied + self._last_step + np.clip(step - self._last_step, -bound, bound)
            ramped = np.clip(ramped, self.soft_lower, self.soft_upper)  # a limit before a smooth stop
            if np.any(ramped != limited):
                reasons.append("acceleration_limit")
                self._count("acceleration_limit", f"joints {np.flatnonzero(ramped != limited).tolist()}")
                limited = ramped

        self.counts["accepted"] += 1
        self._pending = limited
        self._idle_periods = 0
        if seq is not None:
            self.last_accepted_seq = seq
        self.mode = RUNNING
        return SafetyVerdict(True, limited.copy(), tuple(reasons))

    def trip(self, reason: str, detail: str = "") -> None:
        """A measured anomaly (:class:`StateWatch`): hold the applied target until :meth:`reset`,
        like the estop, counted under ``reason``."""
        if self.mode != STOPPED:
            self._count(reason, detail)
        self._pending = None
        self.mode = STOPPED

    def estop(self) -> None:
        """Emergency stop: drop any pending command and hold the applied target until :meth:`reset`."""
        if self.mode != STOPPED:
            self._count("estop_triggered", "estop")
        self._pending = None
        self.mode = STOPPED

    def reset(self, posture=None, restart_seq: bool = False) -> None:
        """Clear the estop and the watchdog; optionally re-seed the hold target (rad).

        After a reset the filter holds until the next valid command. Re-seeding with the
        measured posture (as the backend does on activation) makes the first command's
        velocity clamp start from where the robot really is. ``restart_seq`` forgets the
        last accepted seq and the newest state (the backend's seq restarts at 0 on activation).
        """
        if restart_seq:
            self.last_accepted_seq = None
            self.state_seq = None
        if posture is not None:
            self._applied = self._hold_posture(posture, f"posture must be ({self.n},) finite")
        self._last_step = np.zeros(self.n)
        self._pending = None
        self._idle_periods = 0
        self.mode = HOLDING

    def tick(self) -> np.ndarray:
        """One period passes: return the target to apply now (rad, a copy).

        Applies the pending accepted command if any; otherwise holds, and after
        ``watchdog_periods`` periods without a valid command switches to ``holding``.
        """
        if self._pending is not None:
            self._last_step = self._pending - self._applied
            self._applied = self._pending
            self._pending = None
        else:
            self._last_step[:] = 0.0  # the target stands: the next step starts from standstill
            self._idle_periods += 1
            # once it fires the mode is holding: it fires again only after a new valid command
            if self._idle_periods >= self.watchdog_periods and self.mode == RUNNING:
                self.mode = HOLDING
                self._count("watchdog", f"no valid command for {self._idle_periods} periods")
        return self._applied.copy()

    # -- outputs ----------------------------------------------------------------------------
    @property
    def hold_target(self) -> np.ndarray:
        """The target currently applied (the last safe posture), rad (a copy)."""
        return self._applied.copy()

    def status(self) -> dict:
        """Mode, counters and the last reason, for the bridge's status message and logs."""
        return {
            "mode": self.mode,
            "counts": dict(self.counts),
            "last_reason": self.last_reason,
            "last_accepted_seq": self.last_accepted_seq,
        }

    # -- internals --------------------------------------------------------------------------
    def _hold_posture(self, posture, message: str) -> np.ndarray:
        """``posture`` (rad) as a hold target inside the soft limits; ValueError(message) unless (n,) finite."""
        hold = np.array(posture, dtype=float)
        if hold.shape != (self.n,) or not np.all(np.isfinite(hold)):
            raise ValueError(message)
        return np.clip(hold, self.soft_lower, self.soft_upper)

    def _reject(self, reason: str, detail: str = "") -> SafetyVerdict:
        self._count(reason, detail)
        self.counts["rejected"] += 1
        if self.mode != STOPPED and self._pending is None:
            self.mode = HOLDING
        target = self._applied if self._pending is None else self._pending
        return SafetyVerdict(False, target.copy(), (reason,))

    def _count(self, reason: str, detail: str) -> None:
        self.counts[reason] += 1
        self.last_reason = reason
        level = logging.WARNING if self.counts[reason] == 1 else logging.DEBUG
        log.log(level, "%s command safety: %s%s (count %d)", self.robot.name, reason,
                f" ({detail})" if detail else "", self.counts[reason])


def _scale_within(step: np.ndarray, last: np.ndarray, bound: np.ndarray) -> float:
    """The largest a in [0, 1] with |a * step - last| <= bound joint by joint (the step scaled as
    a whole, so a chain through the floor keeps its soles together); where none is (a reversal
    no scaling reaches within the bound), the one nearest to it."""
    moving = step != 0
    if not np.all(np.abs(last[~moving]) <= bound[~moving]):
        return 0.0  # a joint the step holds still was moving faster than a period may brake
    ends = np.stack([(last[moving] - bound[moving]) / step[moving], (last[moving] + bound[moving]) / step[moving]])
    low, high = float(np.max(ends.min(axis=0), initial=0.0)), float(np.min(ends.max(axis=0), initial=1.0))
    return min(max(high if high >= low else (low + high) / 2, 0.0), 1.0)


@dataclass(frozen=True)
class TripLimits:
    """What the robot measures that trips a hold (:class:`StateWatch`); the defaults trip in no
    run of ``motionmesh experiments`` at seeds 0-2 where the robot kept its feet (there the
    fingers pressed by the box sit a few mrad past their limits, HRP-4's base bows up to 25
    degrees in PyBullet with the box 10 cm along the table (its plan: 21-23; JVRC-1's plan: 25),
    the soles turn less than 1.3 degrees and slide < 5 mm).

    Attributes:
        joint_beyond_rad: a measured joint this far beyond its hard limit, rad.
        tilt_deg: the base's z axis this far from the vertical, degrees (a bow is no fall: the
            box plan bows 21-23 degrees; this is the backstop of the sole's tilt).
        sole_tilt_deg: a sole's z axis turned this far from how it stood at activation, degrees:
            the robot rocks over a sole's edge (the run whose feet slid 8.6 cm tilted one 5 degrees).
        sole_slip_m: a sole this far from where it stood at activation, m.
        com_outside_m: the COM's ground projection this far outside the support polygon, m.
    """

    joint_beyond_rad: float = 0.05
    tilt_deg: float = 35.0
    sole_tilt_deg: float = 4.0
    sole_slip_m: float = 0.03
    com_outside_m: float = 0.03

    def __post_init__(self):
        for name in ("joint_beyond_rad", "tilt_deg", "sole_tilt_deg", "sole_slip_m", "com_outside_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"trip limit {name} must be > 0, got {getattr(self, name)}")


class StateWatch:
    """Watches each measured state (not only the commands): a joint beyond its limit, the base
    tilting, a sole tilting or slipping or the COM leaving the support polygon trips the filter's hold
    (latched like the estop, until reset) with its reason. Tilt, soles and COM need the base
    pose; a backend without one (``base_pose=False``) leaves them off.

    Args:
        robot: the robot description (limits, soles).
        safety: the :class:`SafetyFilter` to trip.
        limits: the thresholds.
        base_pose: the backend measures the base pose (the simulator does).
        seated: the robot sits, its base welded on a seat: its soles and COM no longer carry it,
            so the sole-tilt, sole-slip and COM trips are off (its joints and the base's tilt stay
            watched).
    """

    REASONS = ("joint_beyond_limit", "base_tilt", "sole_tilt", "sole_slip", "com_outside_support")

    def __init__(self, robot: RobotDescription, safety: SafetyFilter, limits: TripLimits = TripLimits(),
                 base_pose: bool = True, seated: bool = False):
        from motionmesh.kinematics import RobotKinematics

        self.robot, self.safety, self.limits, self.base_pose = robot, safety, limits, bool(base_pose)
        self.seated = bool(seated)
        self.kin = RobotKinematics(robot, ())
        self.lower = np.array(robot.lower, dtype=float) - limits.joint_beyond_rad
        self.upper = np.array(robot.upper, dtype=float) + limits.joint_beyond_rad
        self._soles0 = None
        self._normals0 = None
        self._support = None
        self.tripped: str | None = None

    def watched(self) -> tuple[str, ...]:
        """The trips this watch can make (what the bridge says at start)."""
        if not self.base_pose:
            return self.REASONS[:1]
        return self.REASONS[:2] if self.seated else self.REASONS

    def reset(self) -> None:
        """Stand where the robot is now: soles and support polygon from the next state."""
        self._soles0 = None
        self.tripped = None

    def note_fault(self, reason: str | None) -> None:
        """A trip the backend made itself (a robot that fell silent): shown as this watch's."""
        if reason is not None and self.tripped is None:
            self.tripped = reason

    def observe(self, state) -> str | None:
        """Check one measured state; trip the filter and return the reason, or None."""
        reason = self._check(state)
        if reason is not None and self.tripped is None:
            self.tripped = reason
            self.safety.trip(reason.split(":")[0], reason)
        return reason

    def _check(self, state) -> str | None:
        joints = np.asarray(state.joint_positions, dtype=float)
        beyond = np.flatnonzero((joints < self.lower) | (joints > self.upper))
        if len(beyond):
            name = self.robot.joint_names[int(beyond[0])]
            return f"joint_beyond_limit: {name} measured at {joints[beyond[0]]:.3f} rad"
        if not self.base_pose:
            return None
        quat = np.asarray(state.base_quaternion_xyzw, dtype=float)
        x, y, z, w = quat / np.linalg.norm(quat)
        tilt = float(np.degrees(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0))))
        if tilt > self.limits.tilt_deg:
            return f"base_tilt: {tilt:.0f} degrees"
        if self.seated:
            return None
        q = self.kin.configuration(state.base_position, quat, joints)
        self.kin.update(q, jacobians=False)
        soles = [self.kin.frame_placement(f) for f in self.kin.sole_frame_ids]
        positions = np.array([sole.translation for sole in soles])
        normals = np.array([sole.rotation[:, 2] for sole in soles])
        if self._soles0 is None:
            self._soles0 = positions.copy()
            self._normals0 = normals.copy()
            self._support = support_polygon([sole.homogeneous for sole in soles], self.robot.sole_size)
        # against how each sole stood at activation: an IMU's bias or mounting offset is no tilt
        turned = float(np.clip(np.einsum("ij,ij->i", normals, self._normals0).min(), -1.0, 1.0))
        sole_tilt = float(np.degrees(np.arccos(turned)))
        if sole_tilt > self.limits.sole_tilt_deg:
            return f"sole_tilt: {sole_tilt:.0f} degrees"
        slip = float(np.linalg.norm(positions - self._soles0, axis=1).max())
        if slip > self.limits.sole_slip_m:
            return f"sole_slip: {slip * 100:.1f} cm"
        com = self.kin.center_of_mass(q)[:2]
        margin = signed_distance_to_polygon(com, self._support)
        if margin < -self.limits.com_outside_m:
            return f"com_outside_support: {-margin * 100:.1f} cm outside"
        return None
