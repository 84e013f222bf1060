"""Reproduction metrics against hand-computed cases."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from controller import metrics as m
from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import half_sitting_configuration, load_robot


def test_c_cf_mean():
    assert m.c_cf_mean([1.0, 2.0, 6.0]) == pytest.approx(3.0)
    with pytest.raises(ValueError):
        m.c_cf_mean([])


def test_joint_error_cumulative():
    theta_hat = np.array([[0.0, 0.0], [0.1, 0.2], [0.3, 0.0]])
    theta = np.array([[0.0, 0.1], [0.0, 0.0], [0.0, 0.3]])
    # per frame L1: 0.1, 0.3, 0.6 -> running 0.1, 0.4, 1.0
    np.testing.assert_allclose(m.joint_error_curve(theta_hat, theta), [0.1, 0.4, 1.0])
    assert m.joint_error_cumulative(theta_hat, theta) == pytest.approx(1.0)
    assert m.joint_error_cumulative(theta_hat, theta, dt=0.005) == pytest.approx(0.005)
    with pytest.raises(ValueError):
        m.joint_error_cumulative(theta_hat, theta[:2])


def test_hand_object_error_mean():
    # One frame, one hand at the origin, two object points at 1 m and 2 m.
    hands = np.zeros((1, 1, 3))
    objs = np.array([[[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]]])
    proto = np.array([[[1.5, 1.0]]])  # errors 0.5 and 1.0
    assert m.hand_object_error_mean(hands, objs, proto) == pytest.approx(0.75)
    with pytest.raises(ValueError):
        m.hand_object_error_mean(hands, objs, proto[:, :, :1])


def test_hand_object_prototype_picks_the_edges():
    model = SimpleNamespace(
        point_names=["l_hand", "r_hand", "box_c0", "box_c1"],
        point_kinds=["robot", "robot", "object", "object"],
        edges=np.array([[0, 1], [0, 2], [0, 3], [1, 2], [3, 1], [2, 3]]),
        prototype=np.array([[9.0, 1.0, 2.0, 3.0, 4.0, 9.0], [9.0, 5.0, 6.0, 7.0, 8.0, 9.0]]),
    )
    out = m.hand_object_prototype(model)
    np.testing.assert_array_equal(out, [[[1, 2], [3, 4]], [[5, 6], [7, 8]]])
    with pytest.raises(ValueError, match="no edge"):
        m.hand_object_prototype(model, hands=("l_hand",), objects=("r_hand", "l_hand"))


def test_joint_speed():
    theta = np.array([[0.0, 0.0], [0.01, -0.02], [0.01, -0.02], [0.04, -0.02]])
    np.testing.assert_allclose(m.joint_speed_curve(theta, 0.01), [2.0, 0.0, 3.0])
    assert m.peak_joint_speed(theta, 0.01) == pytest.approx(3.0)
    assert m.peak_joint_speed(theta[:1], 0.01) == 0.0


def test_point_error_mean():
    ref = np.zeros((2, 2, 3))
    pts = np.array([[[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]], [[0.0, 0.0, 0.0], [0.0, 2.0, 0.0]]])
    assert m.point_error_mean(pts, ref) == pytest.approx((5 + 1 + 0 + 2) / 4)


def test_limit_violations():
    lower, upper, vmax = np.array([-1.0, -1.0]), np.array([1.0, 1.0]), np.array([1.0, 10.0])
    theta = np.array([[0.0, 0.0], [0.005, 0.05], [1.2, 0.05], [1.0, -1.0 - 1e-12]])
    # position: (2, 0) is 1.2 > 1; (3, 1) is within tol
    # velocity at dt = 0.01: steps 0.5 / 5 rad/s (ok), 119.5 (bad) / 0, -20 (bad) / -105 (bad)
    assert m.limit_violations(theta, lower, upper, vmax, 0.01) == 1 + 3
    assert m.limit_violations(theta[:1], lower, upper, vmax, 0.01) == 0
    # a gap between samples 1 and 2 (states not heard) is no step: its two speeds leave the count
    gap = np.array([True, False, True])
    assert m.limit_violations(theta, lower, upper, vmax, 0.01, adjacent=gap) == 1 + 2
    assert m.peak_joint_speed(theta, 0.01, adjacent=gap) == pytest.approx(105.0)
    assert m.peak_joint_speed(theta, 0.01) == pytest.approx(119.5)


def test_limit_violations_counts_each_kind_of_limit():
    """A recording with a known fault of every kind, per-joint limits, and counts chosen so that
    ignoring a kind, mixing up the joints' limits or counting frames instead of samples changes
    the answer."""
    lower, upper, vmax = np.array([-1.0, -3.0]), np.array([2.0, 1.0]), np.array([10.0, 1.0])
    dt = 0.1
    theta = np.array([
        [-0.98, 0.85],
        [-1.02, 1.01],  # both joints out in the same frame: joint 0 below, joint 1 above
        [-1.03, 1.005],  # ... and again
        [-1.01, 0.50],
        [-1.005, 0.70],
    ])
    # joint 0 below its lower limit -1 in frames 1-4: 4 samples; its steps are <= 0.04 rad
    # (0.4 rad/s, within its 10 rad/s).
    # joint 1 above its upper limit 1 in frames 1 and 2: 2 samples; its steps +0.16, -0.005,
    # -0.505, +0.2 rad are 1.6, 0.05, 5.05, 2.0 rad/s: the first (the first step of all), third
    # (downwards) and last exceed its 1 rad/s: 3 samples.
    wide = np.full(2, 100.0)
    assert m.limit_violations(theta, lower, upper + 100, wide, dt) == 4  # lower only
    assert m.limit_violations(theta, lower - 100, upper, wide, dt) == 2  # upper only
    assert m.limit_violations(theta, lower - 100, upper + 100, vmax, dt) == 3  # velocity only
    assert m.limit_violations(theta, lower, upper, vmax, dt) == 4 + 2 + 3
    # The velocity limit is a speed per second: the same steps at dt = 1 s are all within it.
    assert m.limit_violations(theta, lower, upper, vmax, 1.0) == 4 + 2
    # Within tol of a limit is not a violation; tol beyond it is.
    at = np.array([[-1.0 - 1e-12, 1.0 + 1e-12]])
    assert m.limit_violations(at, lower, upper, vmax, dt) == 0
    assert m.limit_violations(at - [1e-6, -1e-6], lower, upper, vmax, dt) == 2


def test_feet_drift_is_the_largest_slide_of_either_sole_from_its_start():
    # Soles start at y = +-0.09, z = 0.1 (not the origin, so a position is not a displacement).
    start = np.array([[0.01, 0.09, 0.1], [0.01, -0.09, 0.1]])
    slide = np.zeros((5, 2, 3))
    # the left sole slides forward and out, lifting 4 cm at frame 3 (|(0.02, 0.04, 0.04)| = 0.06 m),
    # then comes partly back; the right sole slides 3 cm inward by the last frame.
    slide[:, 0] = [[0, 0, 0], [0.01, 0, 0], [0.02, 0.02, 0], [0.02, 0.04, 0.04], [0.02, 0.02, 0]]
    slide[:, 1] = [[0, 0, 0], [0, -0.01, 0], [0, -0.02, 0], [0, -0.02, 0], [0, 0.03, 0]]
    soles = start + slide
    assert m.feet_drift_max(soles) == pytest.approx(0.06)
    # the right sole alone: its largest displacement is the last frame's 3 cm
    assert m.feet_drift_max(soles[:, 1:]) == pytest.approx(0.03)
    assert m.feet_drift_max(np.repeat(start[None], 4, axis=0)) == 0.0


def test_com_margin_outside_the_support_polygon_of_two_soles():
    # Soles 0.2 x 0.1 m at y = +-0.1: the polygon is x in [-0.1, 0.1], y in [-0.15, 0.15].
    poly = m.support_polygon([(np.array([0.0, 0.1, 0.0]), np.eye(3)), (np.array([0.0, -0.1, 0.0]), np.eye(3))],
                             (0.2, 0.1))
    com = np.array([[0.0, 0.0], [0.07, 0.0], [0.16, 0.19], [0.0, -0.17], [-0.13, 0.0]])
    # inside 0.1 and 0.03 from the nearest edge; outside: 0.06 and 0.04 past the corner
    # (0.1, 0.15), 0.02 past y = -0.15, 0.03 past x = -0.1.
    corner = -np.hypot(0.06, 0.04)
    margins = [m.signed_distance_to_polygon(c, poly) for c in com]
    np.testing.assert_allclose(margins, [0.1, 0.03, corner, -0.02, -0.03], atol=1e-12)
    assert m.com_margin_min(com, poly) == pytest.approx(corner)
    assert m.com_margin_min(com[[0, 1, 3]], poly) == pytest.approx(-0.02)
    assert m.com_margin_min(com[:2], poly) == pytest.approx(0.03)


def test_fell_is_any_frame_below_the_threshold():
    heights = [0.75, 0.70, 0.44, 0.72]  # dips to 0.44 m and gets up again
    assert m.fell(heights, 0.45) is True
    assert m.fell(heights, 0.44) is False  # strictly below
    assert m.fell(heights[:2] + heights[3:], 0.45) is False


def test_self_collisions_counts_frames_of_checked_pairs_only():
    """Three capsules (r = 0.1 m, axes along x from 0 to 1 m): 0 on the x axis, 1 shifted by
    y1, 2 by (y2, z2). Checked pairs (0, 1) and (0, 2); (1, 2) is not checked."""
    frames = [  # (y1, (y2, z2))
        (0.50, (0.50, 0.10)),  # only the unchecked pair penetrates (axes 0.1 apart)
        (0.15, (0.00, 0.50)),  # (0, 1) 0.05 deep
        (0.19, (0.00, 0.12)),  # (0, 1) 0.01 and (0, 2) 0.08 deep: one frame, two pairs
        (0.21, (0.00, 0.30)),  # (0, 1) 0.01 apart: clear
        (0.50, (0.00, 0.15)),  # (0, 2) 0.05 deep
    ]
    seg = np.zeros((len(frames), 3, 2, 3))
    for t, (y1, (y2, z2)) in enumerate(frames):
        seg[t, 0] = [[0, 0, 0], [1, 0, 0]]
        seg[t, 1] = [[0, y1, 0], [1, y1, 0]]
        seg[t, 2] = [[0, y2, z2], [1, y2, z2]]
    radii = [0.1, 0.1, 0.1]
    d01 = m.capsule_distance(seg[:, 0, 0], seg[:, 0, 1], 0.1, seg[:, 1, 0], seg[:, 1, 1], 0.1)
    np.testing.assert_allclose(d01, [0.3, -0.05, -0.01, 0.01, 0.3], atol=1e-12)
    pairs = [(0, 1), (0, 2)]
    assert m.self_collisions(seg, radii, pairs) == 3  # frames 1, 2, 4
    assert m.self_collisions(seg, radii, pairs, margin=0.03) == 3  # all three deeper than 3 cm
    assert m.self_collisions(seg, radii, pairs, margin=0.06) == 1  # only frame 2's 8 cm
    assert m.self_collisions(seg, radii, [(1, 2)]) == 1  # frame 0
    assert m.self_collisions(seg, radii, [(0, 2)]) == 2  # frames 2, 4


def test_self_collisions_of_a_long_run_count_across_the_blocks_of_frames():
    """A run longer than a block (a 10-minute up is 120,000 frames: measured whole, 7 GB of
    temporaries): the frames at each block's edges and the last one all count."""
    frames = 2 * m.FRAMES_PER_BLOCK + 1
    seg = np.zeros((frames, 2, 2, 3))
    seg[:, 0] = [[0, 0, 0], [1, 0, 0]]
    seg[:, 1] = [[0, 0.5, 0], [1, 0.5, 0]]  # apart
    hit = [m.FRAMES_PER_BLOCK - 1, m.FRAMES_PER_BLOCK, frames - 1]
    seg[hit, 1] = [[0, 0.1, 0], [1, 0.1, 0]]  # 0.1 deep
    assert m.self_collisions(seg, [0.1, 0.1], [(0, 1)]) == 3


def test_clapped_hrp4_hands_count_the_clapped_frames():
    robot = load_robot("hrp4")
    kin = RobotKinematics(robot, ["l_hand"])
    seg = m.capsule_segments(robot, kin, half_sitting_configuration(robot, kin.model))
    li = [k for k, c in enumerate(robot.cylinders) if c.link == "L_WRIST_R_LINK"]
    ri = [k for k, c in enumerate(robot.cylinders) if c.link == "R_WRIST_R_LINK"]
    clapped = seg.copy()
    clapped[ri] = clapped[li]  # the right wrist's capsules where the left's are
    traj = np.stack([seg, clapped, clapped, seg, clapped, seg])
    radii = [c.radius for c in robot.cylinders]
    assert m.self_collisions(traj, radii, robot.collision_pairs) == 3  # frames 1, 2, 4


def test_support_polygon_two_soles():
    left = (np.array([0.0, 0.1, 0.0]), np.eye(3))
    right = (np.array([0.0, -0.1, 0.0]), np.eye(3))
    poly = m.support_polygon([left, right], (0.2, 0.1))
    expected = {(-0.1, -0.15), (0.1, -0.15), (0.1, 0.15), (-0.1, 0.15)}
    assert {tuple(np.round(v, 9)) for v in poly} == expected
    assert len(poly) == 4
    # Counter-clockwise: positive area.
    x, y = poly[:, 0], poly[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) == pytest.approx(0.2 * 0.3)
    # Accepts SE3 and 4x4 too; a yawed sole.
    se3 = pin.SE3(pin.rpy.rpyToMatrix(0, 0, np.pi / 2), np.array([1.0, 0.0, 0.0]))
    poly = m.support_polygon([se3], (0.2, 0.1))
    assert {tuple(np.round(v, 9)) for v in poly} == {(0.95, -0.1), (1.05, -0.1), (1.05, 0.1), (0.95, 0.1)}
    np.testing.assert_allclose(m.support_polygon([se3.homogeneous], (0.2, 0.1)), poly)


def test_com_margin():
    square = np.array([[-0.1, -0.15], [0.1, -0.15], [0.1, 0.15], [-0.1, 0.15]])
    assert m.signed_distance_to_polygon([0.0, 0.0], square) == pytest.approx(0.1)
    assert m.signed_distance_to_polygon([0.05, 0.1], square) == pytest.approx(0.05)
    assert m.signed_distance_to_polygon([0.2, 0.0], square) == pytest.approx(-0.1)
    assert m.signed_distance_to_polygon([0.13, 0.19], square) == pytest.approx(-0.05)
    assert m.signed_distance_to_polygon([0.0, 0.0], square[::-1]) == pytest.approx(0.1)  # clockwise
    com = np.array([[0.0, 0.0], [0.08, 0.0], [0.0, 0.1]])
    assert m.com_margin_min(com, square) == pytest.approx(0.02)
    shifted = [square, square + [0.1, 0.0], square]
    assert m.com_margin_min(com, shifted) == pytest.approx(0.05)


def test_feet_drift_and_fall():
    soles = np.zeros((3, 2, 3))
    soles[1, 0] = [0.003, 0.004, 0.0]
    soles[2, 1] = [0.0, 0.0, 0.002]
    assert m.feet_drift_max(soles) == pytest.approx(0.005)
    assert m.fell([0.75, 0.74, 0.70], 0.4) is False
    assert m.fell([0.75, 0.3, 0.70], 0.4) is True


def test_segment_and_capsule_distance():
    o, x = np.zeros(3), np.array([1.0, 0.0, 0.0])
    # Crossing segments 1 m apart in z.
    assert m.segment_distance(o, x, [0.5, -1, 1], [0.5, 1, 1]) == pytest.approx(1.0)
    # Parallel, overlapping in x, 0.3 apart.
    assert m.segment_distance(o, x, [0.5, 0.3, 0], [2, 0.3, 0]) == pytest.approx(0.3)
    # Collinear, end to end gap 0.5.
    assert m.segment_distance(o, x, [1.5, 0, 0], [3, 0, 0]) == pytest.approx(0.5)
    # Degenerate: point to segment, point to point.
    assert m.segment_distance(o, x, [2, 1, 0], [2, 1, 0]) == pytest.approx(np.sqrt(2))
    assert m.segment_distance(o, o, [0, 3, 4], [0, 3, 4]) == pytest.approx(5.0)
    # Closest points at the ends: skew segments.
    assert m.segment_distance(o, x, [-1, -1, 0], [-2, -3, 0]) == pytest.approx(np.sqrt(2))
    # Capsules: radii 0.1 and 0.2 around axes 0.25 apart -> penetration 0.05.
    assert m.capsule_distance(o, x, 0.1, [0, 0.25, 0], [1, 0.25, 0], 0.2) == pytest.approx(-0.05)
    # Broadcasting.
    d = m.segment_distance(np.zeros((2, 3)), np.tile(x, (2, 1)), [[0, 1, 0], [0, 2, 0]], [[1, 1, 0], [1, 2, 0]])
    np.testing.assert_allclose(d, [1.0, 2.0])


def test_self_collisions_counts_frames():
    # Capsules: 0 fixed, 1 approaching; pair (0, 1). Radii 0.1 each: contact when axes < 0.2.
    seg = np.zeros((3, 2, 2, 3))
    seg[:, 0] = [[0, 0, 0], [1, 0, 0]]
    for t, y in enumerate([0.5, 0.15, 0.19]):
        seg[t, 1] = [[0, y, 0], [1, y, 0]]
    assert m.self_collisions(seg, [0.1, 0.1], [(0, 1)]) == 2
    assert m.self_collisions(seg, [0.1, 0.1], [(0, 1)], margin=0.02) == 1
    assert m.self_collisions(seg, [0.1, 0.1], []) == 0


def test_capsule_segments_of_hrp4_half_sitting_do_not_collide():
    robot = load_robot("hrp4")
    kin = RobotKinematics(robot, ["l_hand"])
    q = half_sitting_configuration(robot, kin.model)
    seg = m.capsule_segments(robot, kin, q)
    assert seg.shape == (len(robot.cylinders), 2, 3)
    radii = [c.radius for c in robot.cylinders]
    assert m.self_collisions(seg[None], radii, robot.collision_pairs) == 0
    # Both hands at the same place: the left-right wrist pair penetrates.
    li = next(k for k, c in enumerate(robot.cylinders) if c.link == "L_WRIST_R_LINK")
    ri = next(k for k, c in enumerate(robot.cylinders) if c.link == "R_WRIST_R_LINK")
    clapped = seg.copy()
    clapped[ri] = clapped[li]
    assert m.self_collisions(clapped[None], radii, robot.collision_pairs) == 1


# -- the URDF's real collision shapes (coal) -----------------------------------------------------
def _zero_pose(robot, kin, **degrees):
    """q at zero joint angles (arms hanging straight, legs straight), base 0.8 m up."""
    angles = np.zeros(len(robot.joint_names))
    for name, value in degrees.items():
        angles[robot.joint_names.index(name)] = np.radians(value)
    return kin.configuration([0.0, 0.0, 0.8], [0.0, 0.0, 0.0, 1.0], angles)


def test_hand_thigh_gap_is_the_palm_to_thigh_surface_distance():
    # At zero joint angles every HRP-4 frame is world-aligned: the palm box (70 x 40 x 100 mm,
    # faces at y = +-20 mm of the hand) hangs beside the thigh cylinder (r = 55 mm, axis at the
    # HIP_P link's origin), so the gap is y_hand - 20 mm - y_thigh - 55 mm (7 mm).
    robot = load_robot("hrp4")
    kin = RobotKinematics(robot, ["l_hand"])
    q = _zero_pose(robot, kin)
    kin.update(q, jacobians=False)
    y = {link: kin.data.oMf[kin.model.getFrameId(link)].translation[1]
         for link in ("L_WRIST_R_LINK", "L_HIP_P_LINK", "R_WRIST_R_LINK", "R_HIP_P_LINK")}
    expected_l = y["L_WRIST_R_LINK"] - 0.02 - y["L_HIP_P_LINK"] - 0.055
    expected_r = y["R_HIP_P_LINK"] - 0.055 - (y["R_WRIST_R_LINK"] + 0.02)
    gap = m.hand_thigh_gap(robot, q[None])
    assert gap.shape == (1, 2)
    np.testing.assert_allclose(gap[0], [expected_l, expected_r], atol=1e-6)
    assert 0.0 < gap[0, 0] < 0.01
    # Rolling the left arm 3 deg inward (within its limits) pushes the palm into the thigh.
    pressed = _zero_pose(robot, kin, L_SHOULDER_R=-3.0)
    gap = m.hand_thigh_gap(robot, np.stack([q, pressed]))
    assert gap[1, 0] < -0.01 and gap[1, 1] == pytest.approx(gap[0, 1])


def test_urdf_self_collisions_count_real_interpenetration_only():
    robot = load_robot("hrp4")
    kin = RobotKinematics(robot, ["l_hand"])
    half = half_sitting_configuration(robot, kin.model)
    beside = _zero_pose(robot, kin)  # palms 7 mm beside the thighs: no collision
    pressed = _zero_pose(robot, kin, L_SHOULDER_R=-3.0)  # left palm ~2.6 cm into its thigh
    traj = np.stack([half, beside, pressed, pressed, beside])
    assert m.urdf_self_collisions(robot, traj) == 2
    assert m.urdf_self_collisions(robot, traj, stride=2) == 1  # frames 0, 2, 4
    assert m.urdf_self_collisions(robot, traj, tolerance=0.05) == 0
    assert m.urdf_self_collisions(robot, traj[:2]) == 0
    shapes = m.UrdfShapes(robot)
    d = shapes.distances(pressed)
    worst = shapes.pair_links[int(np.argmin(d))]
    assert set(worst) == {"L_WRIST_R_LINK", "L_HIP_P_LINK"} and d.min() < -0.01
    # The checked pairs are PyBullet's: >= URDF_MIN_JOINTS_APART joints apart, not touching
    # at half-sitting; they include every controller pair of links with a URDF shape.
    assert ("L_WRIST_R_LINK", "L_HIP_P_LINK") in shapes.pair_links
    assert ("L_WRIST_R_LINK", "R_WRIST_R_LINK") in shapes.pair_links
    assert not any({"L_ELBOW_P_LINK", "L_WRIST_R_LINK"} == set(p) for p in shapes.pair_links)  # 3 joints
    assert np.all(shapes.distances(half) > m.URDF_TOUCHING_AT_HALF_SITTING)
    # The tight hand capsules agree on the hand-thigh pair in both frames (they enclose the
    # boxes, bulging <= 3.2 mm). (Elsewhere capsules stay conservative: at zero angles the
    # hanging arms are inside the waist's r = 16 cm capsule though 5 mm from its real box.)
    seg = np.array([m.capsule_segments(robot, kin, x) for x in (beside, pressed)])
    radii = [c.radius for c in robot.cylinders]
    lap = [(i, k) for i, k in robot.collision_pairs
           if {robot.cylinders[i].body, robot.cylinders[k].body} == {"L_HAND", "L_HIP_P_LINK"}]
    assert len(lap) == 6
    assert m.self_collisions(seg[:1], radii, lap) == 0 and m.self_collisions(seg[1:], radii, lap) == 1


def test_urdf_check_strides_over_mesh_robots_only():
    from controller.metrics import MESH_CHECK_STRIDE, UrdfShapes
    from motionmesh.robots.registry import load_robot

    assert not UrdfShapes(load_robot("hrp4"), pairs=[]).has_meshes  # boxes and cylinders: every frame
    assert UrdfShapes(load_robot("jvrc1"), pairs=[]).has_meshes  # triangle meshes: every 20th
    assert MESH_CHECK_STRIDE > 1


# -- input checks: each metric names the argument that is wrong, and what it expected ----------
Z3 = np.zeros((2, 1, 3))


@pytest.mark.parametrize("call, message", [
    (lambda: m.c_cf_mean(np.zeros((2, 2))), "costs: expected a 1-d array, got shape (2, 2)"),
    (lambda: m.joint_error_curve(np.zeros(3), np.zeros((3, 1))), "theta_hat: expected a 2-d array, got shape (3,)"),
    (lambda: m.joint_error_curve(np.zeros((3, 1)), np.zeros(3)), "theta: expected a 2-d array, got shape (3,)"),
    (lambda: m.joint_error_curve(np.zeros((3, 1)), np.zeros((2, 1))), "theta_hat, theta: shapes differ, (3, 1) vs (2, 1)"),
    (lambda: m.hand_object_error_mean(np.zeros((2, 1, 2)), Z3, np.zeros((2, 1, 1))),
     "hand_points: expected a 3-d array ending in (3,), got shape (2, 1, 2)"),
    (lambda: m.hand_object_error_mean(np.zeros((2, 3)), Z3, np.zeros((2, 1, 1))),
     "hand_points: expected a 3-d array ending in (3,), got shape (2, 3)"),
    (lambda: m.hand_object_error_mean(Z3, np.zeros((2, 1, 2)), np.zeros((2, 1, 1))),
     "object_points: expected a 3-d array ending in (3,), got shape (2, 1, 2)"),
    (lambda: m.hand_object_error_mean(Z3, Z3, np.zeros((2, 1))), "prototype: expected a 3-d array, got shape (2, 1)"),
    (lambda: m.point_error_mean(np.zeros((2, 1, 2)), Z3), "points: expected a 3-d array ending in (3,), got shape (2, 1, 2)"),
    (lambda: m.point_error_mean(Z3, np.zeros((2, 1, 2))),
     "reference_points: expected a 3-d array ending in (3,), got shape (2, 1, 2)"),
    (lambda: m.point_error_mean(Z3, np.zeros((3, 1, 3))), "points, reference_points: shapes differ, (2, 1, 3) vs (3, 1, 3)"),
    (lambda: m.joint_speed_curve(np.zeros(3), 0.1), "theta: expected a 2-d array, got shape (3,)"),
    (lambda: m.joint_speed_curve(np.zeros((3, 1)), 0.0), "dt must be > 0, got 0.0"),
    (lambda: m.limit_violations(np.zeros(3), [0], [0], [0], 0.1), "theta: expected a 2-d array, got shape (3,)"),
    (lambda: m.limit_violations(np.zeros((3, 2)), [0, 0], [0, 0], [0], 0.1), r"limits must have shape (2,)"),
    (lambda: m.limit_violations(np.zeros((3, 2)), [0, 0], [0], [0, 0], 0.1), r"limits must have shape (2,)"),
    (lambda: m.limit_violations(np.zeros((3, 2)), [0], [0, 0], [0, 0], 0.1), r"limits must have shape (2,)"),
    (lambda: m.limit_violations(np.zeros((3, 1)), [-1], [1], [1], 0.0), "dt must be > 0, got 0.0"),
    (lambda: m.com_margin_min(np.zeros((2, 3)), np.zeros((3, 2))), "com_xy: expected a 2-d array ending in (2,), got shape (2, 3)"),
    (lambda: m.com_margin_min(np.zeros((3, 2)), [np.eye(3)[:, :2]] * 2), "2 polygons for 3 frames"),
    (lambda: m.feet_drift_max(np.zeros((2, 2, 2))), "sole_positions: expected a 3-d array ending in (3,), got shape (2, 2, 2)"),
    (lambda: m.fell(np.zeros((2, 2)), 0.3), "base_heights: expected a 1-d array, got shape (2, 2)"),
    (lambda: m.fell([], 0.3), "base_heights: empty trajectory"),
    (lambda: m.self_collisions(np.zeros((2, 1, 2)), [0.1], []), r"segments: expected (T, C, 2, 3), got (2, 1, 2)"),
    (lambda: m.self_collisions(np.zeros((2, 1, 3, 3)), [0.1], []), r"segments: expected (T, C, 2, 3), got (2, 1, 3, 3)"),
    (lambda: m.signed_distance_to_polygon([0, 0], [[0, 0], [1, 0]]), "a support polygon needs at least 3 vertices"),
    (lambda: m.support_polygon([], (0.2, 0.1)), "no soles"),
])
def test_bad_inputs_name_the_argument(call, message):
    with pytest.raises(ValueError) as exc:
        call()
    assert str(exc.value) == message


def test_limit_violations_boundaries_with_and_without_tolerance():
    """A sample exactly on a limit is inside; so is one past it by less than the tolerance."""
    dt = 0.005
    on = np.array([[-1.0], [1.0]])  # on the lower limit, then on the upper one (400 rad/s)
    assert m.limit_violations(on, [-1.0], [1.0], [400.0], dt, tol=0.0) == 0
    # past by 1e-10 < tol 1e-9 (the default): inside; by 2e-9: outside, each counted once
    assert m.limit_violations(on + [[-1e-10], [1e-10]], [-1.0], [1.0], [1000.0], dt) == 0
    assert m.limit_violations(on + [[-2e-9], [2e-9]], [-1.0], [1.0], [1000.0], dt) == 2
    # speed: the tolerance is on the position, so tol / dt on the speed (2e-7 rad/s here)
    step = np.array([[0.0], [0.5 * dt]])  # exactly 0.5 rad/s
    assert m.limit_violations(step, [-1.0], [1.0], [0.5], dt, tol=0.0) == 0
    assert m.limit_violations(step, [-1.0], [1.0], [0.5 - 1e-7], dt) == 0  # over by 1e-7 < 2e-7
    assert m.limit_violations(step, [-1.0], [1.0], [0.5 - 3e-7], dt) == 1  # over by 3e-7 > 2e-7
    # two frames, one joint: one velocity sample; one frame: position samples only
    assert m.limit_violations(np.array([[0.0], [0.1]]), [-1.0], [1.0], [1.0], dt) == 1
    assert m.limit_violations(np.array([[2.0]]), [-1.0], [1.0], [1.0], 0.0) == 1  # dt unused for one frame
    # position_tol widens the position limits only (a measured joint pressed by contact)
    pressed = np.array([[1.0011], [1.0011], [1.0031]])  # 1.1 mrad past, still; then 3.1 mrad past (0.4 rad/s)
    assert m.limit_violations(pressed, [-1.0], [1.0], [0.3], dt) == 3 + 1
    assert m.limit_violations(pressed, [-1.0], [1.0], [0.3], dt, position_tol=0.002) == 1 + 1  # the speed still counts
    assert m.limit_violations(-pressed, [-1.0], [1.0], [1.0], dt, position_tol=0.002) == 1
    assert m.limit_violations(pressed, [-1.0], [1.0], [1.0], dt, position_tol=0.0) == 3


def test_joint_speed_curve_sizes():
    """T frames give T - 1 speeds, whatever the number of joints."""
    np.testing.assert_allclose(m.joint_speed_curve(np.array([[0.0], [0.3]]), 0.1), [3.0])
    np.testing.assert_allclose(m.joint_speed_curve(np.array([[0.0], [0.3], [0.2]]), 0.1), [3.0, 1.0])
    assert m.joint_speed_curve(np.array([[0.0, 1.0]]), 0.1).shape == (0,)
    assert m.peak_joint_speed(np.array([[0.0, 1.0]]), 0.1) == 0.0
    assert m.peak_joint_speed(np.array([[0.0, 1.0], [0.1, 0.6]]), 0.1) == pytest.approx(4.0)


def test_joint_error_of_opposite_angles():
    """|theta^ - theta| with both non-zero: 0.2 vs -0.1 is 0.3 apart (not 0.1)."""
    np.testing.assert_allclose(m.joint_error_curve([[0.2, -0.5]], [[-0.1, -0.5]]), [0.3])


def test_convex_hull_matches_an_independent_one():
    """Andrew's monotone chain against scipy's Qhull on random clouds: same vertices, ccw."""
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(5)
    for trial in range(20):
        pts = rng.normal(size=(int(rng.integers(4, 40)), 2)) + rng.normal(size=2) * 3
        hull = m.convex_hull_2d(pts)
        ref = pts[ConvexHull(pts).vertices]  # counter-clockwise for 2-d input
        start = int(np.argmin(np.linalg.norm(ref - hull[0], axis=1)))
        np.testing.assert_allclose(hull, np.roll(ref, -start, axis=0), atol=1e-12)


def test_convex_hull_small_and_collinear_sets():
    # three points given clockwise come back counter-clockwise, from the lowest-x point
    np.testing.assert_allclose(m.convex_hull_2d([[0, 0], [0, 1], [1, 0]]), [[0, 0], [1, 0], [0, 1]])
    # a point on an edge is dropped
    square = m.convex_hull_2d([[0, 0], [1, 0], [2, 0], [2, 2], [0, 2]])
    np.testing.assert_allclose(square, [[0, 0], [2, 0], [2, 2], [0, 2]])
    np.testing.assert_allclose(m.convex_hull_2d([[1, 1], [0, 0], [1, 1]]), [[0, 0], [1, 1]])


@pytest.mark.parametrize("clockwise", [False, True])
def test_signed_distance_to_an_irregular_polygon(clockwise):
    """A quadrilateral (0,0) (4,0) (4,1) (1,3), either orientation, off the origin's axes."""
    poly = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 1.0], [1.0, 3.0]]) + [10.0, 20.0]
    if clockwise:
        poly = poly[::-1]
    at = lambda x, y: m.signed_distance_to_polygon([10.0 + x, 20.0 + y], poly)  # noqa: E731
    assert at(3.0, 0.5) == pytest.approx(0.5)  # inside, nearest the bottom edge
    assert at(3.9, 0.5) == pytest.approx(0.1)  # inside, nearest the right edge
    assert at(2.0, -0.5) == pytest.approx(-0.5)  # below
    assert at(5.0, 2.0) == pytest.approx(-np.hypot(1.0, 1.0))  # past the (4, 1) corner
    # the slanted edge (4,1)-(1,3): its midpoint (2.5, 2), outward normal (2, 3)/sqrt(13)
    normal = np.array([2.0, 3.0]) / np.sqrt(13)
    assert at(*(np.array([2.5, 2.0]) + 0.3 * normal)) == pytest.approx(-0.3)
    assert at(*(np.array([2.5, 2.0]) - 0.2 * normal)) == pytest.approx(0.2)
    assert at(0.0, 0.0) == 0.0 and at(2.0, 0.0) == 0.0  # on a vertex and on an edge: inside, 0


@pytest.mark.parametrize("sole, kind", [
    ([np.zeros(3), np.eye(3)], "list"),  # a list is not the (position, rotation) tuple
    ((np.zeros(2), np.eye(3)), "tuple"),
    ((np.zeros(3), np.eye(2)), "tuple"),
    (("a", "b"), "tuple"),
    (np.eye(3), "ndarray"),
    ("sole", "str"),
    (SimpleNamespace(translation=np.zeros(3)), "SimpleNamespace"),
    ((np.zeros(3), np.full((3, 3), "x")), "tuple"),
    ((np.full(3, "x"), np.eye(3)), "tuple"),
    (np.full((4, 4), "x"), "ndarray"),
])
def test_a_bad_sole_placement_is_refused(sole, kind):
    with pytest.raises(ValueError) as exc:
        m.support_polygon([sole], (0.2, 0.1))
    assert str(exc.value) == ("a sole placement is a pinocchio SE3, a 4x4 matrix or a tuple (position (3,), "
                              f"rotation (3, 3)), got {kind}")


def test_a_pitched_sole_projects_shorter():
    """A sole pitched 60 deg about y: its 0.2 m length projects to 0.1 m on the ground."""
    pitch = pin.rpy.rpyToMatrix(0, np.pi / 3, 0)
    poly = m.support_polygon([(np.array([1.0, 2.0, 0.3]), pitch)], (0.2, 0.1))
    assert {tuple(np.round(v, 9)) for v in poly} == {(0.95, 1.95), (1.05, 1.95), (1.05, 2.05), (0.95, 2.05)}


def test_com_margin_takes_each_form_of_support():
    """One polygon as an array or as a list of vertices, or one polygon per frame as a list
    or as a (T, k, 2) array; a COM 0.02 m inside at frame 1 in every form."""
    square = np.array([[-0.1, -0.15], [0.1, -0.15], [0.1, 0.15], [-0.1, 0.15]])
    com = np.array([[0.0, 0.0], [0.08, 0.0]])
    assert m.com_margin_min(com, square) == pytest.approx(0.02)
    assert m.com_margin_min(com, square.tolist()) == pytest.approx(0.02)
    per_frame = np.stack([square, square + [0.1, 0.0]])  # frame 1: the COM 0.08 from the left edge
    assert m.com_margin_min(com, per_frame) == pytest.approx(0.08)
    assert m.com_margin_min(com, list(per_frame)) == pytest.approx(0.08)
    assert m.com_margin_min(com[:1], [square]) == pytest.approx(0.1)  # one frame, one polygon


def test_self_collisions_margin_boundary_and_asymmetric_capsules():
    """Pair (0, 1): capsule 1 runs from (0, 0.15) to (1, 0.5), so only its first end point is near
    capsule 0's axis (the x axis); radii 0.1 each: surface distance 0.15 - 0.2 = -0.05."""
    seg = np.zeros((1, 2, 2, 3))
    seg[0, 0] = [[0, 0, 0], [1, 0, 0]]
    seg[0, 1] = [[0, 0.15, 0], [1, 0.5, 0]]
    assert m.self_collisions(seg, [0.1, 0.1], [(0, 1)]) == 1
    assert m.self_collisions(seg, [0.1, 0.1], [(0, 1)], margin=0.05 - 1e-12) == 1
    assert m.self_collisions(seg, [0.1, 0.1], [(0, 1)], margin=0.05 + 1e-12) == 0
    flipped = seg[:, :, ::-1]  # the same capsules, end points swapped
    assert m.self_collisions(flipped, [0.1, 0.1], [[0, 1]]) == 1
    touching = seg.copy()
    touching[0, 1] = [[0, 0.2, 0], [1, 0.2, 0]]  # surfaces exactly touching: not a collision
    assert m.self_collisions(touching, [0.1, 0.1], [(0, 1)]) == 0


@pytest.mark.parametrize("call", [
    lambda: m.self_collisions(np.zeros((1, 2, 2, 3)), ["a", "b"], [(0, 1)]),
    lambda: m.self_collisions(np.full((1, 2, 2, 3), "x"), [0.1, 0.1], [(0, 1)]),
    lambda: m.self_collisions(np.zeros((1, 2, 2, 3)), [0.1, 0.1], [("a", "b")]),
    lambda: m.signed_distance_to_polygon(["a", "b"], np.eye(3)[:, :2]),
    lambda: m.signed_distance_to_polygon([0.0, 0.0], [["a", "b"]] * 3),
    lambda: m.convex_hull_2d([["a", "b"], ["c", "d"]]),
    lambda: m.limit_violations([[0.0]], ["a"], [1.0], [1.0], 0.1),
    lambda: m.c_cf_mean(["a", "b"]),
    lambda: m.feet_drift_max(np.full((2, 2, 3), "x")),
])
def test_non_numeric_inputs_are_value_errors(call):
    with pytest.raises(ValueError):
        call()


def test_urdf_tolerance_is_strict_and_strides_follow_the_shapes(monkeypatch):
    """A frame counts when some pair is deeper than the tolerance, not when exactly at it; the
    default stride is every frame for HRP-4's primitive shapes and MESH_CHECK_STRIDE for meshes."""
    robot = load_robot("hrp4")
    kin = RobotKinematics(robot, ["l_hand"])
    pressed = _zero_pose(robot, kin, L_SHOULDER_R=-3.0)
    depth = -float(m.UrdfShapes(robot).distances(pressed).min())
    assert depth > 0.01
    assert m.urdf_self_collisions(robot, pressed[None], tolerance=np.nextafter(depth, 0.0)) == 1
    assert m.urdf_self_collisions(robot, pressed[None], tolerance=depth) == 0
    # every frame pressed but frame 1: stride 1 counts 4 of 5; a stride of 2 reads frames 0, 2, 4
    traj = np.stack([pressed, _zero_pose(robot, kin), pressed, pressed, pressed])
    assert m.urdf_self_collisions(robot, traj) == 4
    monkeypatch.setattr(m.UrdfShapes, "has_meshes", property(lambda self: True))
    monkeypatch.setattr(m, "MESH_CHECK_STRIDE", 2)
    assert m.urdf_self_collisions(robot, traj) == 3


def test_urdf_pairs_naming_a_link_without_a_shape_are_refused():
    robot = load_robot("hrp4")
    for pair, missing in ((("L_WRIST_R_LINK", "NO_SUCH_LINK"), "NO_SUCH_LINK"), (("NOPE", "L_HIP_P_LINK"), "NOPE")):
        with pytest.raises(ValueError) as exc:
            m.UrdfShapes(robot, pairs=[pair])
        assert str(exc.value) == f"hrp4: no URDF collision shape on {missing!r}"


def test_default_urdf_pairs_are_pybullets_rule_recomputed():
    """The default pairs, recomputed here: every two URDF shapes whose joints are at least 4
    apart on the tree (path length through their common ancestor, free flyer excluded), and
    more than 1 mm apart at half-sitting (pinocchio's own distance on a fresh geometry model)."""
    robot = load_robot("hrp4")
    shapes = m.UrdfShapes(robot)
    model = shapes.model
    geometry = pin.buildGeomFromUrdf(model, str(robot.urdf_path), pin.GeometryType.COLLISION)
    objects = list(geometry.geometryObjects)

    def depth_and_ancestors(j):
        path = []
        while j > 1:
            path.append(j)
            j = model.parents[j]
        return path

    def apart(ja, jb):
        pa, pb = depth_and_ancestors(ja), depth_and_ancestors(jb)
        common = len(set(pa) & set(pb))
        return (len(pa) - common) + (len(pb) - common)

    data = model.createData()
    q = half_sitting_configuration(robot, model)
    far = [(a, b) for a in range(len(objects)) for b in range(a + 1, len(objects))
           if apart(objects[a].parentJoint, objects[b].parentJoint) >= 4]
    for a, b in far:
        geometry.addCollisionPair(pin.CollisionPair(a, b))
    gdata = pin.GeometryData(geometry)
    pin.forwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, geometry, gdata)
    pin.computeDistances(geometry, gdata)
    kept = [(a, b) for (a, b), r in zip(far, gdata.distanceResults) if r.min_distance >= 1e-3]
    names = [model.frames[g.parentFrame].name for g in objects]
    assert shapes.pair_links == [(names[a], names[b]) for a, b in kept]
    assert len(kept) > 100 and any(apart(objects[a].parentJoint, objects[b].parentJoint) == 4 for a, b in kept)


def test_errors_measure_differences_not_sums_off_the_origin():
    """Four frames, two hands, three object points (T != H != O), all away from the origin."""
    hands = np.array([[[1.0, 1.0, 1.0], [1.0, -1.0, 1.0]]] * 4)  # (4, 2, 3)
    objects = np.array([[[2.0, 1.0, 1.0], [1.0, 1.0, 3.0], [1.0, -1.0, 1.5]]] * 4)  # (4, 3, 3)
    # hand-object distances: hand 0: 1, 2, sqrt(4 + 0.25); hand 1: sqrt(1 + 4), sqrt(4 + 4), 0.5
    d = np.array([[1.0, 2.0, np.sqrt(4.25)], [np.sqrt(5.0), np.sqrt(8.0), 0.5]])
    prototype = np.stack([d + 0.1, d - 0.3, d + 0.1, d - 0.3])  # errors 0.1 and 0.3
    assert m.hand_object_error_mean(hands, objects, prototype) == pytest.approx(0.2)
    moved = hands + [0.0, 0.0, 0.4]
    assert m.point_error_mean(moved, hands) == pytest.approx(0.4)
    with pytest.raises(ValueError, match=r"^shapes do not match: hands \(4, 2, 3\), objects \(1, 3, 3\)"):
        m.hand_object_error_mean(hands, objects[:1], prototype)
    with pytest.raises(ValueError, match=r"^shapes do not match"):
        m.hand_object_error_mean(hands, objects, prototype[:, :1])


@pytest.mark.parametrize("link", ["L_WRIST_R_LINK", "R_WRIST_R_LINK", "L_ELBOW_P_LINK", "CHEST_Y_LINK"])
def test_shape_links_below_follow_the_urdf_tree(link):
    """Read straight from hrp4.urdf's XML: the links below ``link`` (child links of its joints,
    recursively) that carry a <collision> element, with ``link`` itself."""
    import xml.etree.ElementTree as ET

    robot = load_robot("hrp4")
    root = ET.parse(robot.urdf_path).getroot()
    children = {}
    for joint in root.findall("joint"):
        children.setdefault(joint.find("parent").get("link"), []).append(joint.find("child").get("link"))
    with_shape = {el.get("name") for el in root.findall("link") if el.find("collision") is not None}
    found, todo = set(), [link]
    while todo:
        here = todo.pop()
        found.add(here)
        todo += children.get(here, [])
    expected = sorted(found & with_shape)
    got = m.shape_links_below(m.UrdfShapes(robot, pairs=[]), link)
    assert got == expected
    if link.endswith("WRIST_R_LINK"):  # the palm box, the gripper and the thumb
        assert got == [link.replace("WRIST_R", "HAND_J0"), link.replace("WRIST_R", "HAND_J1"), link]


def test_a_triangle_is_a_polygon():
    triangle = [[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]]
    assert m.signed_distance_to_polygon([0.5, 0.6], triangle) == pytest.approx(0.5)
    assert m.signed_distance_to_polygon([-1.0, 1.0], triangle) == pytest.approx(-1.0)


def test_urdf_shapes_read_integer_configurations_and_name_a_bad_trajectory():
    robot = load_robot("hrp4")
    shapes = m.UrdfShapes(robot, pairs=[("L_WRIST_R_LINK", "L_HIP_P_LINK")])
    q = np.zeros(shapes.model.nq, dtype=int)
    q[6] = 1  # identity quaternion, every joint at 0: the palm 7 mm beside the thigh
    np.testing.assert_allclose(shapes.distances(q), shapes.distances(q.astype(float)), atol=1e-8)  # GJK warm start
    with pytest.raises(ValueError) as exc:
        shapes.trajectory(np.zeros(shapes.model.nq))
    assert str(exc.value) == f"q: expected a 2-d array, got shape ({shapes.model.nq},)"


def test_a_pair_exactly_at_the_touching_distance_is_checked(monkeypatch):
    """Pairs closer than URDF_TOUCHING_AT_HALF_SITTING at half-sitting are left out; one exactly
    at it stays in."""
    robot = load_robot("hrp4")
    shapes = m.UrdfShapes(robot)
    d0 = shapes.distances(half_sitting_configuration(robot, shapes.model))
    k = int(np.argmin(d0))
    monkeypatch.setattr(m, "URDF_TOUCHING_AT_HALF_SITTING", float(d0[k]))
    again = m.UrdfShapes(robot)
    assert again.pair_links == shapes.pair_links
    monkeypatch.setattr(m, "URDF_TOUCHING_AT_HALF_SITTING", float(np.nextafter(d0[k], np.inf)))
    assert m.UrdfShapes(robot).pair_links == shapes.pair_links[:k] + shapes.pair_links[k + 1:]
