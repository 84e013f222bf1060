"""The bridge's watch on what the robot measures: each anomaly trips a latched hold with its reason."""

from dataclasses import dataclass

import numpy as np
import pytest

from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import half_sitting_configuration
from robot_bridge.safety import STOPPED, SafetyFilter, StateWatch, TripLimits


@dataclass
class State:
    joint_positions: np.ndarray
    base_position: np.ndarray
    base_quaternion_xyzw: np.ndarray


@pytest.fixture()
def standing(robot):
    kin = RobotKinematics(robot, ())
    q = half_sitting_configuration(robot, kin.model)
    return State(kin.joint_angles(q), q[:3].copy(), q[3:7].copy())


def _watch(robot, **limits):
    safety = SafetyFilter(robot, 0.005)
    return StateWatch(robot, safety, TripLimits(**limits)), safety


def test_standing_still_trips_nothing(robot, standing):
    watch, safety = _watch(robot)
    for _ in range(3):
        assert watch.observe(standing) is None
    assert safety.mode != STOPPED


def test_a_joint_beyond_its_limit_trips_with_its_name(robot, standing):
    watch, safety = _watch(robot)
    watch.observe(standing)
    joints = standing.joint_positions.copy()
    k = 5
    joints[k] = robot.upper[k] + 0.04  # within the margin: fingers pressed by the box do this
    assert watch.observe(State(joints, standing.base_position, standing.base_quaternion_xyzw)) is None
    joints[k] = robot.upper[k] + 0.06
    reason = watch.observe(State(joints, standing.base_position, standing.base_quaternion_xyzw))
    assert reason.startswith("joint_beyond_limit") and robot.joint_names[k] in reason
    assert safety.mode == STOPPED and safety.counts["joint_beyond_limit"] == 1
    assert not safety.check(standing.joint_positions, None).accepted  # held until reset
    watch.reset()
    safety.reset()
    assert watch.tripped is None and safety.check(standing.joint_positions, None).accepted


def _about_y(degrees: float) -> np.ndarray:
    angle = np.radians(degrees)
    return np.array([0.0, np.sin(angle / 2), 0.0, np.cos(angle / 2)])


def test_a_robot_rocking_over_its_soles_trips_and_a_bow_does_not(robot, standing):
    """The whole robot pitched 30 degrees tilts its soles with it: a fall. A base bowed 25
    degrees over ankles that keep the soles flat (the box plan bows 21-23) is none."""
    watch, safety = _watch(robot)
    watch.observe(standing)
    reason = watch.observe(State(standing.joint_positions, standing.base_position, _about_y(30.0)))
    assert reason == "sole_tilt: 30 degrees" and safety.mode == STOPPED
    bowed = standing.joint_positions.copy()
    for ankle in ("L_ANKLE_P", "R_ANKLE_P"):
        bowed[robot.joint_names.index(ankle)] -= np.radians(25.0)  # the ankles undo the base's pitch
    watch, safety = _watch(robot, com_outside_m=1.0)  # (the COM of this made-up bow leaves the soles)
    assert watch.observe(State(bowed, standing.base_position, _about_y(25.0))) is None
    assert safety.mode != STOPPED


def test_a_base_tilted_past_its_backstop_trips(robot, standing):
    watch, safety = _watch(robot)
    watch.observe(standing)
    reason = watch.observe(State(standing.joint_positions, standing.base_position, _about_y(40.0)))
    assert reason == "base_tilt: 40 degrees" and safety.mode == STOPPED


def test_a_slipping_sole_trips(robot, standing):
    watch, _ = _watch(robot, sole_slip_m=0.03)
    watch.observe(standing)
    moved = standing.base_position + [0.02, 0.0, 0.0]
    assert watch.observe(State(standing.joint_positions, moved, standing.base_quaternion_xyzw)) is None
    moved = standing.base_position + [0.04, 0.0, 0.0]
    assert watch.observe(State(standing.joint_positions, moved, standing.base_quaternion_xyzw)).startswith("sole_slip")


def test_the_com_leaving_the_support_polygon_trips(robot, standing):
    watch, _ = _watch(robot)
    watch.observe(standing)
    watch._support = watch._support + [0.5, 0.0]  # the soles' polygon half a metre ahead of the COM
    assert watch.observe(standing).startswith("com_outside_support")


def test_without_a_base_pose_only_the_joints_are_watched(robot, standing):
    safety = SafetyFilter(robot, 0.005)
    watch = StateWatch(robot, safety, base_pose=False)
    tilted = np.array([0.0, 0.5, 0.0, 0.87])
    assert watch.observe(State(standing.joint_positions, standing.base_position + 1.0, tilted)) is None


def test_a_seated_robot_is_watched_by_its_joints_not_by_soles_or_com_that_no_longer_carry_it(robot, standing):
    safety = SafetyFilter(robot, 0.005)
    seated = StateWatch(robot, safety, TripLimits(), seated=True)
    assert seated.watched() == ("joint_beyond_limit", "base_tilt")
    assert StateWatch(robot, SafetyFilter(robot, 0.005), TripLimits()).watched() == StateWatch.REASONS
    seated.observe(standing)
    slid = State(standing.joint_positions, standing.base_position + [0.0, 0.0, 0.3], standing.base_quaternion_xyzw)
    assert seated.observe(slid) is None  # soles 30 cm off the floor: a standing robot's sole_slip
    standing_watch, _ = _watch(robot)
    standing_watch.observe(standing)
    assert standing_watch.observe(slid).startswith("sole_slip")
    joints = standing.joint_positions.copy()
    joints[3] = robot.upper[3] + 0.06
    assert seated.observe(State(joints, slid.base_position, slid.base_quaternion_xyzw)).startswith("joint_beyond_limit")


def _bowed(robot, standing, degrees: float) -> State:
    """The base pitched ``degrees`` over ankles that keep the soles flat."""
    joints = standing.joint_positions.copy()
    for ankle in ("L_ANKLE_P", "R_ANKLE_P"):
        joints[robot.joint_names.index(ankle)] -= np.radians(degrees)
    return State(joints, standing.base_position, _about_y(degrees))


def _com_outside_by(watch, state, metres: float) -> State:
    """``state``, with the watch's support polygon moved along x so that the COM lies ``metres``
    outside it (white box: the polygon is the soles' at the first state; moving the soles would
    trip their slip first)."""
    from motionmesh.support import signed_distance_to_polygon

    q = watch.kin.configuration(state.base_position, state.base_quaternion_xyzw, state.joint_positions)
    com = watch.kin.center_of_mass(q)[:2]
    polygon = watch._support.copy()
    lo, hi = 0.0, 1.0  # shift ahead: the margin falls from inside to outside
    for _ in range(60):
        mid = (lo + hi) / 2
        if -signed_distance_to_polygon(com, polygon + [mid, 0.0]) < metres:
            lo = mid
        else:
            hi = mid
    watch._support = polygon + [(lo + hi) / 2, 0.0]
    return state


@pytest.mark.parametrize("trip", StateWatch.REASONS)
def test_each_trip_fires_just_over_its_default_threshold_and_not_just_under(robot, standing, trip):
    """Every threshold pinned at its default (TripLimits): 2 % under it nothing trips, 2 % over
    it the trip fires. (A COM trip at ten times its limit, a sole-tilt trip at three, passed the
    suite on main.)"""
    limits = TripLimits()
    threshold = getattr(limits, {"joint_beyond_limit": "joint_beyond_rad", "base_tilt": "tilt_deg",
                                 "sole_tilt": "sole_tilt_deg", "sole_slip": "sole_slip_m",
                                 "com_outside_support": "com_outside_m"}[trip])
    for factor, fires in ((0.98, False), (1.02, True)):
        # a made-up 35-degree bow swings the legs with the base: its soles and COM go far (those
        # checks come after the base's tilt; relaxed here, they are not the subject)
        others = {} if trip != "base_tilt" else {"com_outside_m": 10.0, "sole_slip_m": 10.0}
        watch, safety = _watch(robot, **others)
        watch.observe(standing)
        value = threshold * factor
        if trip == "joint_beyond_limit":
            joints = standing.joint_positions.copy()
            joints[5] = robot.upper[5] + value
            state = State(joints, standing.base_position, standing.base_quaternion_xyzw)
        elif trip == "base_tilt":
            state = _bowed(robot, standing, value)
        elif trip == "sole_tilt":  # the whole robot rocked about the soles' midpoint (the origin)
            from scipy.spatial.transform import Rotation

            rocked = Rotation.from_quat(_about_y(value)).apply(standing.base_position)
            state = State(standing.joint_positions, rocked, _about_y(value))
        elif trip == "sole_slip":
            state = State(standing.joint_positions, standing.base_position + [value, 0.0, 0.0],
                          standing.base_quaternion_xyzw)
        else:
            state = _com_outside_by(watch, standing, value)
        reason = watch.observe(state)
        if fires:
            assert reason is not None and reason.startswith(trip) and safety.mode == STOPPED, (factor, reason)
        else:
            assert reason is None and safety.mode != STOPPED, (factor, reason)
