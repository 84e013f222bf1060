"""Retargeting (paper sec. III): human motion onto the robot, feet flat, limits held."""

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from learning.demos.generate import generate_motion
from learning.retarget import Retargeter, normalise_heading
from motionmesh.robots.registry import load_robot


@pytest.fixture(scope="module")
def box_demo():
    return generate_motion("box", seed=0, index=1).to_demonstration()


@pytest.fixture(scope="module", params=["hrp4", "jvrc1"])
def retargeted(request, box_demo):
    robot = load_robot(request.param)
    retargeter = Retargeter(robot)
    return robot, retargeter, retargeter.retarget(box_demo)


def test_joint_limits_are_never_exceeded(retargeted):
    robot, _, result = retargeted
    assert np.all(result.joint_angles >= robot.lower)
    assert np.all(result.joint_angles <= robot.upper)


def test_feet_stay_flat_on_the_ground(retargeted):
    robot, retargeter, result = retargeted
    kin = retargeter.kin
    for q in result.q[::25]:
        kin.update(q, jacobians=False)
        for fid in kin.sole_frame_ids:
            placement = kin.frame_placement(fid)
            assert abs(placement.translation[2]) < 0.005
            tilt = np.degrees(np.arccos(np.clip(placement.rotation[2, 2], -1, 1)))
            assert tilt < 1.0


def test_robot_follows_the_human(retargeted):
    _, _, result = retargeted
    assert result.target_error_rms_m < 0.05
    # The hands travel from the right side of the body to the left, as the human's do.
    i = result.point_names.index("r_hand")
    robot_y, human_y = result.robot_points[:, i, 1], result.human_points[:, i, 1]
    assert np.corrcoef(robot_y, human_y)[0, 1] > 0.9


def test_heading_is_normalised(box_demo):
    """A demonstration recorded facing another way, elsewhere in the room, gives the same result."""
    yaw = np.radians(70.0)
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    shift = np.array([1.5, -2.0, 0.0])
    turned = replace(box_demo, keypoints=box_demo.keypoints @ rot.T + shift,
                     object_points=box_demo.object_points @ rot.T + shift)
    a_h, a_o = normalise_heading(box_demo)
    b_h, b_o = normalise_heading(turned)
    np.testing.assert_allclose(a_h, b_h, atol=1e-9)
    np.testing.assert_allclose(a_o, b_o, atol=1e-9)
    # and the human faces +x: the left hip is at +y of the right hip
    names = box_demo.keypoint_names
    assert b_h[0, names.index("l_hip"), 1] > b_h[0, names.index("r_hip"), 1]


def test_sole_orientation_error_is_used_not_ignored(box_demo):
    """Feet start flat even when the first IK step starts from a tilted base."""
    robot = load_robot("hrp4")
    retargeter = Retargeter(robot)
    q_home = retargeter.q_home.copy()
    tilted = pin.SE3(pin.rpy.rpyToMatrix(0.1, 0.15, 0.0), q_home[:3])
    q_home[3:7] = pin.Quaternion(tilted.rotation).coeffs()
    retargeter.q_home = q_home
    short = replace(box_demo, keypoints=box_demo.keypoints[:3], object_points=box_demo.object_points[:3])
    result = retargeter.retarget(short)
    retargeter.kin.update(result.q[0], jacobians=False)
    for fid in retargeter.kin.sole_frame_ids:
        assert retargeter.kin.frame_placement(fid).rotation[2, 2] > np.cos(np.radians(1.0))


def test_hull_distance_of_a_box():
    from learning.retarget import _hull_distance

    corners = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (-0.15, 0.15) for z in (-0.1, 0.1)])
    assert _hull_distance(np.array([0.0, 0.20, 0.0]), corners) == pytest.approx(0.05)  # off the +y face
    assert _hull_distance(np.array([0.0, 0.0, 0.0]), corners) == pytest.approx(-0.1)  # inside: to the x and z faces
    # A flat (coplanar) object falls back to the nearest point.
    flat = corners[corners[:, 2] < 0]
    assert _hull_distance(np.array([0.0, 0.0, 1.0]), flat) == pytest.approx(np.linalg.norm([0.1, 0.15, 1.1]))


def test_hand_object_blend_is_one_on_the_object_zero_far_away_and_monotone():
    retargeter = Retargeter(load_robot("hrp4"))
    corners = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (-0.15, 0.15) for z in (-0.1, 0.1)])
    gaps = np.linspace(0.0, 0.4, 81)
    hands = np.column_stack([np.zeros_like(gaps), 0.15 + gaps, np.zeros_like(gaps)])
    blend = retargeter.hand_object_blend(hands, np.repeat(corners[None], len(gaps), axis=0))
    st = retargeter.settings
    np.testing.assert_allclose(blend[gaps <= st.hand_contact_m - 1e-9], 1.0, atol=1e-12)
    np.testing.assert_allclose(blend[gaps >= st.hand_free_m + 1e-9], 0.0, atol=1e-12)
    assert 0.0 < blend[np.argmin(abs(gaps - 0.125))] < 1.0
    assert np.all(np.diff(blend) <= 0)


@pytest.mark.parametrize("robot_name", ["hrp4", "jvrc1"])
def test_hands_on_the_box_are_where_the_human_puts_them(box_demo, robot_name):
    """With object-relative hands the robot's palms hold the demonstrated box's width while the
    human's hands are on it (scaled arms alone leave HRP-4's 0.11 m closer together)."""
    from learning.retarget import RetargetSettings, _hull_distance

    robot = load_robot(robot_name)
    res = Retargeter(robot).retarget(box_demo)  # object_relative_hands is the default
    scaled = Retargeter(robot, RetargetSettings(object_relative_hands=False)).retarget(box_demo)
    li, ri = res.point_names.index("l_hand"), res.point_names.index("r_hand")
    on_box = np.array([[_hull_distance(res.human_points[t, i], res.object_points[t]) < 0.05 for i in (li, ri)]
                       for t in range(len(res.q))]).all(axis=1)
    assert on_box.sum() > 200

    robot_apart = np.linalg.norm(res.robot_points[on_box, li] - res.robot_points[on_box, ri], axis=1).mean()
    human_apart = np.linalg.norm(res.human_points[on_box, li] - res.human_points[on_box, ri], axis=1).mean()
    assert abs(robot_apart - human_apart) < 0.02
    if robot_name == "hrp4":  # HRP-4's scaled arms alone hold its palms 10 cm+ closer together
        scaled_apart = np.linalg.norm(scaled.robot_points[on_box, li] - scaled.robot_points[on_box, ri], axis=1).mean()
        assert human_apart - scaled_apart > 0.1
    hand_error = np.linalg.norm(res.robot_points[on_box][:, [li, ri]] - res.human_points[on_box][:, [li, ri]], axis=2)
    assert hand_error.mean() < 0.04
    # Joint limits still hold (checked on every frame by the retargeting's clamp).
    assert np.all(res.joint_angles >= robot.lower) and np.all(res.joint_angles <= robot.upper)
