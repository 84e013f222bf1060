"""Joint limits as step bounds (controller.limits): position with the braking distance,
velocity and acceleration, jointly feasible whatever the state."""

import numpy as np
import pytest

from controller.limits import JointLimits
from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import half_sitting_configuration, load_robot

DT = 0.005


@pytest.fixture(scope="module")
def limits_and_q():
    robot = load_robot("hrp4")
    kin = RobotKinematics(robot, ())
    limits = JointLimits(kin, DT, np.arange(kin.nv))
    return robot, limits, half_sitting_configuration(robot, kin.model)


def test_the_robot_file_gives_every_joint_an_acceleration_limit():
    for name in ("hrp4", "jvrc1"):
        robot = load_robot(name)
        assert robot.acceleration_limit.shape == robot.velocity_limit.shape
        # the stated estimate: top speed within 25 ms
        np.testing.assert_allclose(robot.acceleration_limit, robot.velocity_limit / 0.025)


def test_from_standstill_the_first_step_is_one_acceleration_step(limits_and_q):
    robot, limits, q = limits_and_q
    limits.stop()
    lb, ub = limits.compute_bounds(q)
    c = limits.max_step_change
    angles = q[limits.q_index]
    room_up, room_down = limits.upper - angles > 0.01, angles - limits.lower > 0.01
    assert room_up.sum() >= 30 and room_down.sum() >= 30  # a gripper sits at its limit in half-sitting
    np.testing.assert_allclose(ub[room_up], c[room_up])
    np.testing.assert_allclose(lb[room_down], -c[room_down])
    np.testing.assert_allclose(ub[~room_up], 0.0, atol=1e-12)  # at the limit: no step beyond it
    np.testing.assert_allclose(c, np.asarray(robot.acceleration_limit)[limits.joint_index] * DT**2)


def test_a_joint_driven_at_its_limit_as_fast_as_allowed_brakes_in_time(limits_and_q):
    """Every tick takes the largest step the bounds allow, towards the upper limit: the joint
    speeds up within its acceleration limit, brakes before the limit and never passes it."""
    robot, limits, q0 = limits_and_q
    k = 3  # a knee: its velocity limit is the lowest
    q = q0.copy()
    limits.stop()
    steps = []
    for _ in range(400):
        lb, ub = limits.compute_bounds(q)
        assert np.all(lb <= ub)
        step = ub.copy()
        steps.append(step[k])
        q[limits.q_index] += step
        limits.record_step(step)
    steps = np.array(steps)
    angle = q[limits.q_index[k]]
    assert angle <= limits.upper[k] + 1e-12
    assert angle == pytest.approx(limits.upper[k], abs=1e-3)  # and gets there
    assert np.abs(np.diff(steps, prepend=0.0)).max() <= limits.max_step_change[k] * (1 + 1e-9)
    assert steps.max() == pytest.approx(limits.max_step[k])  # top speed on the way


def test_a_joint_moving_fast_near_its_limit_brakes_as_hard_as_allowed(limits_and_q):
    """At top speed 2 mm from the limit no step meets position, velocity and acceleration together:
    the acceleration bound wins (the joint brakes at its limit), the bounds stay consistent, and
    the joint ends inside its range again."""
    robot, limits, q0 = limits_and_q
    k = 3
    q = q0.copy()
    q[limits.q_index[k]] = limits.upper[k] - 0.002
    limits.record_step(np.where(np.arange(limits.dim) == k, limits.max_step, 0.0))
    path = []
    for _ in range(200):
        lb, ub = limits.compute_bounds(q)
        assert np.all(lb <= ub)
        step = ub.copy()
        if len(path) == 0:
            assert step[k] == pytest.approx(limits.max_step[k] - limits.max_step_change[k])
        q[limits.q_index] += step
        limits.record_step(step)
        path.append(q[limits.q_index[k]])
    path = np.array(path)
    overshoot = path.max() - limits.upper[k]
    # what braking from top speed at the limit's deceleration cannot avoid, and no more
    v, c = limits.max_step[k], limits.max_step_change[k]
    assert 0 < overshoot <= v * v / (2 * c) + v
    assert path[-1] <= limits.upper[k] + 1e-9


def test_a_joint_measured_outside_its_range_is_driven_back(limits_and_q):
    robot, limits, q0 = limits_and_q
    q = q0.copy()
    q[limits.q_index] = limits.lower - 0.05
    limits.stop()
    for _ in range(300):
        lb, ub = limits.compute_bounds(q)
        outside = q[limits.q_index] < limits.lower
        assert np.all(lb <= ub) and np.all(lb[outside] >= 0.0)  # never further out
        q[limits.q_index] += lb  # the smallest step the bounds allow
        limits.record_step(lb.copy())
    assert np.all(q[limits.q_index] >= limits.lower - 1e-9)


def _hrp4_with_acceleration(tmp_path, table: str):
    """A copy of HRP-4's folder whose [limits.acceleration] table is ``table`` ("" for none)."""
    import re
    import shutil
    from pathlib import Path

    ours = Path(load_robot("hrp4").urdf_path).parent
    folder = tmp_path / "hrp4"
    folder.mkdir()
    shutil.copy(ours / "hrp4.urdf", folder)
    text = (ours / "robot.toml").read_text()
    text, found = re.subn(r"\[limits\.acceleration\]\n(?:[^\[\n].*\n)*", table, text)
    assert found == 1
    (folder / "robot.toml").write_text(text)
    return folder


@pytest.mark.parametrize("table, message", [
    ("", "needs a [limits.acceleration] table"),
    ("[limits.acceleration]\ntime_to_top_speed_s = 0\n", "[limits.acceleration]: time_to_top_speed_s must be a number > 0"),
    ('[limits.acceleration]\ntime_to_top_speed_s = "fast"\n', "[limits.acceleration] time_to_top_speed_s must be float"),
    ("[limits.acceleration]\ntime_to_top_speed_s = 0.05\njoints = { NOSE = 10.0 }\n",
     "[limits.acceleration] joints: 'NOSE' is not an actuated joint"),
    ("[limits.acceleration]\ntime_to_top_speed_s = 0.05\njoints = { L_KNEE_P = -1.0 }\n",
     "joints.L_KNEE_P must be a number > 0"),
    ("[limits.acceleration]\ntime_to_top_speed_s = 0.05\nramp = 1\n", "[limits.acceleration]: unknown key 'ramp'"),
])
def test_bad_acceleration_limits_in_a_robot_file_say_what_is_wrong(tmp_path, table, message):
    from motionmesh.errors import ConfigError
    from motionmesh.robots.registry import load_robot_folder

    folder = _hrp4_with_acceleration(tmp_path, table)
    with pytest.raises(ConfigError) as error:
        load_robot_folder(folder)
    assert str(error.value).startswith(f"{folder / 'robot.toml'}: ") and message in str(error.value), error.value


def test_a_joint_of_its_own_in_the_robot_file_overrides_the_estimate(tmp_path):
    from motionmesh.robots.registry import load_robot_folder

    folder = _hrp4_with_acceleration(tmp_path, "[limits.acceleration]\ntime_to_top_speed_s = 0.1\n"
                                               "joints = { L_KNEE_P = 7.0 }\n")
    robot = load_robot_folder(folder)
    expected = robot.velocity_limit / 0.1
    expected[robot.joint_names.index("L_KNEE_P")] = 7.0
    np.testing.assert_allclose(robot.acceleration_limit, expected)
