"""Manipulability weighting D_man (paper sec. II-D, eq. 18-22)."""

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from controller.manipulability import (
    ManipulabilityWeighting,
    apply,
    directional_manipulability,
    manipulability_weights,
    relative_jacobians,
)
from motionmesh.config import load_scenario
from motionmesh.distance_mesh import all_edges
from motionmesh.errors import MotionMeshError
from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import load_robot


@pytest.fixture(scope="module")
def box_kin():
    scenario = load_scenario("box")
    kin = RobotKinematics(load_robot("hrp4"), scenario.robot_points)
    return kin, scenario


def _joint_config(kin, rng):
    """A configuration inside the joint limits, away from them (for finite differences)."""
    lo, hi = kin.robot.lower, kin.robot.upper
    joints = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo))
    return kin.configuration(rng.uniform(-0.5, 0.5, 3), rng.normal(size=4), joints)


def _point_jacobians6(kin, n_objects=0):
    """(n, 6, n_joints) world-aligned point Jacobians on the joint columns, object rows zero."""
    n_rob = len(kin.point_frame_ids)
    jac = np.zeros((n_rob + n_objects, 6, kin.n_joints))
    for i, fid in enumerate(kin.point_frame_ids):
        jac[i] = kin.frame_jacobian(fid)[:, kin.joint_v_index]
    return jac


# -- eq. 22 -----------------------------------------------------------------------------------
def test_relative_jacobian_is_the_velocity_of_g_seen_from_f(box_kin):
    """Eq. 22 is d/dt of the F-frame coordinates of r_G - r_F, expressed with R_0 = world.

    Numerically: R_F(q0) R_F(q)^T (p_G(q) - p_F(q)) differentiated over each joint.
    """
    kin, scenario = box_kin
    names = list(scenario.robot_points)
    pairs = [("r_shoulder", "r_hand"), ("chest", "l_hand"), ("l_hand", "r_hand"), ("l_knee", "r_toe"),
             ("pelvis", "head")]
    f_idx = np.array([names.index(a) for a, _ in pairs])
    g_idx = np.array([names.index(b) for _, b in pairs])
    rng = np.random.default_rng(3)
    q0 = _joint_config(kin, rng)
    kin.update(q0)
    points = kin.point_positions()
    analytic = relative_jacobians(points, _point_jacobians6(kin), f_idx, g_idx)
    jac_tr = kin.point_jacobians()[:, :, kin.joint_v_index]
    plain = jac_tr[g_idx] - jac_tr[f_idx]
    rot0 = np.array([kin.data.oMf[kin.point_frame_ids[f]].rotation for f in f_idx])

    def relative_in_f(q):
        kin.update(q, jacobians=False)
        p = kin.point_positions()
        rot = np.array([kin.data.oMf[kin.point_frame_ids[f]].rotation for f in f_idx])
        local = np.einsum("eji,ej->ei", rot, p[g_idx] - p[f_idx])  # R_F^T (p_G - p_F)
        return np.einsum("eij,ej->ei", rot0, local)

    h = 1e-6
    numeric = np.zeros_like(analytic)
    for c, vi in enumerate(kin.joint_v_index):
        dv = np.zeros(kin.nv)
        dv[vi] = h
        numeric[:, :, c] = (relative_in_f(kin.integrate(q0, dv)) - relative_in_f(kin.integrate(q0, -dv))) / (2 * h)
    np.testing.assert_allclose(analytic, numeric, atol=1e-7)
    # the cross term matters (F rotates) ...
    assert np.abs(analytic - plain).max() > 1e-2
    # ... but not for the edge length: u^T J_i = u^T (J_G - J_F) = d|p_G - p_F|/dtheta
    u = points[g_idx] - points[f_idx]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("ek,ekc->ec", u, analytic), np.einsum("ek,ekc->ec", u, plain), atol=1e-12)
    # joints moving F and G together as a rigid body drop out (shoulder-hand: chest and shoulder pitch)
    model = kin.model
    f_joint = model.frames[kin.point_frame_ids[f_idx[0]]].parentJoint
    supporting = [j for j in model.supports[f_joint] if j > 1]  # skip universe and the free flyer
    cols = [list(kin.robot.joint_names).index(model.names[j]) for j in supporting]
    assert len(cols) >= 2
    np.testing.assert_allclose(analytic[0][:, cols], 0.0, atol=1e-12)


def test_weighting_matches_the_explicit_formula(box_kin):
    kin, scenario = box_kin
    n_rob, n_obj = len(scenario.robot_points), len(scenario.object_points)
    edges = all_edges(n_rob + n_obj)
    rng = np.random.default_rng(0)
    objects = rng.uniform(-1, 1, (n_obj, 3))
    weighting = ManipulabilityWeighting(kin, edges, n_rob, object_points=objects)
    for _ in range(5):
        kin.update(_joint_config(kin, rng))
        got = weighting(kin).copy()
        points = np.vstack([kin.point_positions(), objects])
        jac6 = _point_jacobians6(kin, n_obj)
        rel = relative_jacobians(points, jac6, weighting.frame_f, weighting.frame_g)
        u = points[weighting.frame_g] - points[weighting.frame_f]
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        # the class expands J_i J_i^T into products of point Jacobians: rounding ~1e-16 m^2 abs.
        np.testing.assert_allclose(got, directional_manipulability(rel, u), rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(got, manipulability_weights(kin, edges, n_rob, objects), rtol=1e-12)
    # a link-object edge uses the robot point's own translational Jacobian; the object is F
    e = int(np.flatnonzero((edges[:, 0] == scenario.robot_points.index("r_hand")) & (edges[:, 1] == n_rob))[0])
    assert weighting.frame_f[e] == n_rob and weighting.frame_g[e] == edges[e, 0]
    hand = kin.point_frame_ids[edges[e, 0]]
    u = objects[0] - kin.point_positions()[edges[e, 0]]
    expected = directional_manipulability(kin.frame_jacobian(hand)[None, :3, kin.joint_v_index],
                                          (u / np.linalg.norm(u))[None])
    np.testing.assert_allclose(got[e], expected[0], rtol=1e-8)


def test_base_columns_change_only_link_object_edges(box_kin):
    kin, scenario = box_kin
    n_rob, n_obj = len(scenario.robot_points), len(scenario.object_points)
    edges = all_edges(n_rob + n_obj)
    objects = np.random.default_rng(1).uniform(-1, 1, (n_obj, 3))
    kin.update(_joint_config(kin, np.random.default_rng(2)))
    joints = manipulability_weights(kin, edges, n_rob, objects, joint_columns=True)
    full = manipulability_weights(kin, edges, n_rob, objects, joint_columns=False)
    robot_robot = edges[:, 1] < n_rob
    link_object = (edges[:, 0] < n_rob) & (edges[:, 1] >= n_rob)
    np.testing.assert_allclose(full[robot_robot], joints[robot_robot], rtol=1e-6, atol=1e-9)
    assert np.all(full[link_object] > joints[link_object])
    # the pelvis is the base link: without base columns nothing moves it relative to the box
    pelvis_box = link_object & (edges[:, 0] == scenario.robot_points.index("pelvis"))
    np.testing.assert_allclose(joints[pelvis_box], 1e-3, rtol=1e-6)


# -- planar 2-link arm: analytic values -------------------------------------------------------
L1, L2 = 0.4, 0.3


def _two_link():
    """A planar arm (two revolute z joints, links L1 and L2 along x) with mesh points at the
    base (on the universe) and the tip, wrapped like a RobotKinematics."""
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "j1")
    model.appendBodyToJoint(j1, pin.Inertia.Random(), pin.SE3.Identity())
    j2 = model.addJoint(j1, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([L1, 0.0, 0.0])), "j2")
    model.appendBodyToJoint(j2, pin.Inertia.Random(), pin.SE3.Identity())
    base = model.addFrame(pin.Frame("mm_base", 0, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    tip = model.addFrame(pin.Frame("mm_tip", j2, 0, pin.SE3(np.eye(3), np.array([L2, 0.0, 0.0])),
                                   pin.FrameType.OP_FRAME))
    data = model.createData()
    kin = SimpleNamespace(model=model, data=data, point_frame_ids=[base, tip], joint_v_index=np.array([0, 1]),
                          nv=2)

    def update(q1, q2):
        q = np.array([q1, q2])
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)

    kin.update = update
    return kin


def _radial_manipulability(q2):
    """Speed along the base-tip line per unit joint-speed norm, in closed form.

    |p|^2 = L1^2 + L2^2 + 2 L1 L2 cos q2; pure radial motion needs q1' = -psi'(q2) q2' (the
    polar angle psi of the tip relative to link 1 must not turn), so with |p|' = 1:
    |q'| = |p| sqrt(1 + psi'^2) / (L1 L2 |sin q2|), psi' = (L1 L2 cos q2 + L2^2) / |p|^2.
    """
    p2 = L1**2 + L2**2 + 2 * L1 * L2 * np.cos(q2)
    dpsi = (L1 * L2 * np.cos(q2) + L2**2) / p2
    return L1 * L2 * abs(np.sin(q2)) / (np.sqrt(p2) * np.sqrt(1 + dpsi**2))


@pytest.mark.parametrize("q1, q2", [(0.0, 1.0), (0.7, 2.2), (-1.3, -0.4), (2.0, 0.05)])
def test_two_link_radial_manipulability_is_analytic(q1, q2):
    kin = _two_link()
    kin.update(q1, q2)
    weighting = ManipulabilityWeighting(kin, np.array([[0, 1]]), 2, damping=1e-14)
    np.testing.assert_allclose(weighting(kin)[0], _radial_manipulability(q2), rtol=1e-6)
    # the same through the J-and-u helper, with the planar J written out
    s1, s12, c1, c12 = np.sin(q1), np.sin(q1 + q2), np.cos(q1), np.cos(q1 + q2)
    jac = np.array([[-L1 * s1 - L2 * s12, -L2 * s12], [L1 * c1 + L2 * c12, L2 * c12], [0.0, 0.0]])
    tip = np.array([L1 * c1 + L2 * c12, L1 * s1 + L2 * s12, 0.0])
    u = tip / np.linalg.norm(tip)
    across = np.array([-u[1], u[0], 0.0])
    got = directional_manipulability(np.stack([jac, jac]), np.stack([u, across]), damping=1e-14)
    j2 = jac[:2]
    for value, direction in zip(got, (u, across)):
        d = direction[:2]
        np.testing.assert_allclose(value, 1 / np.sqrt(d @ np.linalg.solve(j2 @ j2.T, d)), rtol=1e-6)
    np.testing.assert_allclose(got[0], _radial_manipulability(q2), rtol=1e-6)


def test_singular_arm_is_small_along_and_large_across():
    kin = _two_link()
    with np.errstate(all="raise"):
        kin.update(0.3, 0.0)  # straight arm: the tip cannot move along the arm
        along = ManipulabilityWeighting(kin, np.array([[0, 1]]), 2)(kin)[0]
        tip = (L1 + L2) * np.array([np.cos(0.3), np.sin(0.3), 0.0])
        obj = tip + 0.5 * np.array([-np.sin(0.3), np.cos(0.3), 0.0])  # an object point beside the tip
        across = ManipulabilityWeighting(kin, np.array([[0, 1], [1, 2]]), 2, object_points=obj[None])(kin)[1]
    assert np.isfinite(along) and 0 < along <= 1.01e-3  # sqrt(damping)
    np.testing.assert_allclose(across, np.hypot(L1 + L2, L2), rtol=1e-5)  # J columns (L1+L2, L2) across
    assert across > 100 * along
    # the value falls continuously as the arm straightens
    values = []
    for q2 in (1.0, 0.3, 0.1, 0.01, 0.0):
        kin.update(0.3, q2)
        values.append(ManipulabilityWeighting(kin, np.array([[0, 1]]), 2)(kin)[0])
    assert np.all(np.diff(values) < 0)


def test_d_man_is_finite_and_positive_everywhere(box_kin):
    kin, scenario = box_kin
    n_rob, n_obj = len(scenario.robot_points), len(scenario.object_points)
    edges = all_edges(n_rob + n_obj)
    rng = np.random.default_rng(5)
    objects = rng.uniform(-1, 1, (n_obj, 3))
    weighting = ManipulabilityWeighting(kin, edges, n_rob, object_points=objects)
    with np.errstate(all="raise"):
        for _ in range(20):
            kin.update(kin.random_configuration(rng))
            d = weighting(kin)
            assert np.all(np.isfinite(d)) and np.all(d > 0)
        # a straight leg and arm (singular), and an object point sitting on the hand (no direction)
        q = kin.configuration(np.zeros(3), [0, 0, 0, 1], np.zeros(kin.n_joints))
        kin.update(q)
        objects[0] = kin.point_positions()[scenario.robot_points.index("r_hand")]
        d = weighting(kin, objects)
        assert np.all(np.isfinite(d)) and np.all(d > 0)


def test_object_points_are_required(box_kin):
    kin, scenario = box_kin
    edges = all_edges(len(scenario.point_names))
    kin.update(kin.random_configuration(np.random.default_rng(0)))
    weighting = ManipulabilityWeighting(kin, edges, len(scenario.robot_points))
    with pytest.raises(MotionMeshError, match="object"):
        weighting(kin)
    with pytest.raises(MotionMeshError, match="object_points"):
        weighting(kin, np.zeros((3, 3)))


# -- eq. 21 -----------------------------------------------------------------------------------
def test_apply_is_eq21_and_normalises_over_active_edges_keeping_zeros():
    weights = np.array([0.0, 1.0, 2.0, 0.0, 4.0])
    d_man = np.array([100.0, 0.2, 0.4, 1e-3, 0.8])
    np.testing.assert_allclose(apply(weights, d_man), weights * d_man)
    out = apply(weights, d_man, normalise=True)
    np.testing.assert_allclose(out, weights * d_man / 0.4)
    assert out[0] == 0 and out[3] == 0
    active = weights > 0
    np.testing.assert_allclose(np.median(out[active] / weights[active]), 1.0)
    np.testing.assert_allclose(apply(np.zeros(5), d_man), 0.0)
    with pytest.raises(MotionMeshError):
        apply(weights, d_man[:3])


# -- eq. 19 numerics --------------------------------------------------------------------------
def _svd_reference(jac, u, damping):
    """u^T (J J^T + damping I)^-1 u through J's SVD (no cancellation), then eq. 19."""
    left, sv, _ = np.linalg.svd(jac, full_matrices=True)
    s2 = np.zeros(3)
    s2[:len(sv)] = sv[:3] ** 2
    return 1.0 / np.sqrt(np.sum((left.T @ u) ** 2 / (s2 + damping)))


@pytest.mark.parametrize("rank", [1, 2])
def test_rank_deficient_jacobian_is_accurate(rank):
    """An edge across one or two joints has a rank-1/2 J_i: the small (damped) eigenvalue of
    J J^T must survive (the former adjugate form lost it: 57 % error at the default damping,
    NaN at 1e-10)."""
    rng = np.random.default_rng(rank)
    jacs, dirs = [], []
    for _ in range(300):
        jacs.append(rng.normal(size=(3, rank)) @ rng.normal(size=(rank, 8)) * rng.uniform(0.05, 2.0))
        u = rng.normal(size=3)
        dirs.append(u / np.linalg.norm(u))
    jacs, dirs = np.array(jacs), np.array(dirs)
    for damping, rtol in ((1e-6, 1e-6), (1e-10, 1e-2)):
        with np.errstate(all="raise"):
            got = directional_manipulability(jacs, dirs, damping)
        expected = np.array([_svd_reference(j, u, damping) for j, u in zip(jacs, dirs)])
        np.testing.assert_allclose(got, expected, rtol=rtol)
    # tiny damping: finite and >= sqrt(damping) (A >= damping I), never NaN
    with np.errstate(all="raise"):
        got = directional_manipulability(jacs, dirs, 1e-14)
    assert np.all(np.isfinite(got)) and np.all(got >= 1e-7 * (1 - 1e-12))


def test_isotropic_value_for_a_zero_direction():
    rng = np.random.default_rng(4)
    jac = rng.normal(size=(5, 3, 6))
    got = directional_manipulability(jac, np.zeros((5, 3)), 1e-6)
    gram = jac @ jac.transpose(0, 2, 1) + 1e-6 * np.eye(3)
    np.testing.assert_allclose(got, 1 / np.sqrt(np.trace(np.linalg.inv(gram), axis1=1, axis2=2) / 3), rtol=1e-10)
