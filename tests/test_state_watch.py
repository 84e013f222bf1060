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


def test_a_tilted_base_trips(robot, standing):
    watch, safety = _watch(robot)
    watch.observe(standing)
    angle = np.radians(30.0)
    tilted = np.array([0.0, np.sin(angle / 2), 0.0, np.cos(angle / 2)])  # 30 degrees about y
    reason = watch.observe(State(standing.joint_positions, standing.base_position, tilted))
    assert reason == "base_tilt: 30 degrees" and safety.mode == STOPPED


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
