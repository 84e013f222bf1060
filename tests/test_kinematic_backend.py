"""The kinematic backend: an ideal position-controlled robot behind the same interface as the
simulation's, its base on its sole or held, its objects moved by a script of its time."""

import numpy as np
import pytest

from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import half_sitting_configuration
from robot_bridge.kinematic_backend import KinematicBackend
from robot_bridge.scene import BOX_CORNER_OFFSETS


@pytest.fixture()
def start(robot):
    kin = RobotKinematics(robot, ())
    return kin, half_sitting_configuration(robot, kin.model)


def _backend(robot, q, **kw):
    backend = KinematicBackend(robot, q, **kw)
    backend.configure()
    backend.activate()
    return backend


def test_its_joints_reach_the_targets_its_safety_filter_lets_through(robot, start):
    kin, q = start
    backend = _backend(robot, q)
    state = backend.read()
    assert state.seq == 0 and backend.kind == "kinematic"
    np.testing.assert_allclose(state.joint_positions, kin.joint_angles(q))
    target = state.joint_positions.copy()
    k = robot.joint_names.index("R_ELBOW_P")
    target[k] -= 0.9 * robot.acceleration_limit[k] * 0.005 ** 2  # within a 5 ms step from standstill
    assert backend.write(target, state.seq)
    backend.step()
    moved = backend.read()
    assert moved.seq == 1 and moved.time_s == pytest.approx(0.005)
    np.testing.assert_allclose(moved.joint_positions, target, atol=1e-12)
    target[k] -= 1.0  # far past its speed limit: the filter cuts the step
    backend.write(target, moved.seq)
    backend.step()
    step = abs(backend.read().joint_positions[k] - moved.joint_positions[k])
    assert 0 < step <= robot.velocity_limit[k] * 0.005 + 1e-12


def test_a_standing_robot_stays_on_its_sole_and_a_held_base_stays_put(robot, start):
    kin, q = start
    standing, held = _backend(robot, q), _backend(robot, q, base="fixed")
    sole = kin.sole_frame_ids[0]
    kin.update(q, jacobians=False)
    sole_then = kin.frame_placement(sole).copy()
    target = kin.joint_angles(q).copy()
    knee = robot.joint_names.index("L_KNEE_P")
    for _ in range(20):  # bend the standing leg's knee: its base must sink
        target[knee] += 0.005
        for backend in (standing, held):
            backend.write(target)
            backend.step()
    state = standing.read()
    q_now = kin.configuration(state.base_position, state.base_quaternion_xyzw, state.joint_positions)
    kin.update(q_now, jacobians=False)
    sole_now = kin.frame_placement(sole)
    np.testing.assert_allclose(sole_now.translation, sole_then.translation, atol=1e-9)
    np.testing.assert_allclose(sole_now.rotation, sole_then.rotation, atol=1e-9)
    assert state.base_position[2] < q[2] - 0.005
    np.testing.assert_array_equal(held.read().base_position, q[:3])


def test_its_objects_follow_their_script_and_count_as_held(robot, start):
    _, q = start
    script = lambda t: {"box": (np.array([0.4, 0.0, 0.8 + t]), np.array([0.0, 0.0, 0.0, 1.0]))}  # noqa: E731
    backend = _backend(robot, q, objects={"box": BOX_CORNER_OFFSETS}, object_script=script)
    assert set(backend.description().objects) == {"box"} and backend.description().obstacles == []
    for _ in range(3):
        backend.write(backend.read().joint_positions)
        backend.step()
    state = backend.read()
    assert state.objects_held is True
    np.testing.assert_allclose(state.object_poses["box"][0], [0.4, 0.0, 0.815])
    assert _backend(robot, q).read().objects_held is None
    with pytest.raises(ValueError, match="come together"):
        KinematicBackend(robot, q, objects={"box": BOX_CORNER_OFFSETS})
