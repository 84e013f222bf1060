"""IK tasks (eq. 11-17, 29) and joint limits: errors, Jacobians vs finite differences, geometry."""

import numpy as np
import pytest

from controller.limits import JointLimits
from controller.tasks import (
    ComTask,
    FeetTask,
    MeshTask,
    PostureTask,
    SelfCollisionTask,
    point_in_polygon,
    segment_closest_points,
    support_polygon,
)
from motionmesh.distance_mesh import all_edges, edge_lengths
from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import half_sitting_configuration, load_robot

H = 1e-6  # finite-difference step, in units of v


@pytest.fixture(scope="module")
def robot():
    return load_robot("hrp4")


@pytest.fixture(scope="module")
def kin(robot):
    return RobotKinematics(robot, ["pelvis", "l_hand", "r_hand", "head", "l_knee"])


def _random_q(kin, seed):
    rng = np.random.default_rng(seed)
    # joints well inside their limits, a moderate base pose
    lo, hi = np.asarray(kin.robot.lower), np.asarray(kin.robot.upper)
    joints = lo + (hi - lo) * rng.uniform(0.2, 0.8, len(lo))
    return kin.configuration(rng.uniform(-0.2, 0.2, 3), rng.normal(size=4) * [0.1, 0.1, 0.1, 1.0], joints)


def _numeric_jacobian(kin, q, f):
    """d f / d v by central differences on the configuration manifold."""
    cols = []
    for e in np.eye(kin.nv):
        kin.update(kin.integrate(q, H * e))
        plus = np.array(f(), dtype=float)
        kin.update(kin.integrate(q, -H * e))
        minus = np.array(f(), dtype=float)
        cols.append((plus - minus) / (2 * H))
    kin.update(q)
    return np.stack(cols, axis=-1)


# -- COM (eq. 15) -------------------------------------------------------------------------------
def test_com_jacobian_matches_finite_differences(kin):
    task = ComTask(kin, gain=0.3)
    q = _random_q(kin, 1)
    kin.update(q)
    task.set_reference(np.array([0.05, -0.02]))
    command, jac = task.compute(kin, q)
    jac = jac.copy()
    numeric = _numeric_jacobian(kin, q, lambda: task.com_position(kin)[:2].copy())
    np.testing.assert_allclose(jac, numeric, atol=1e-7)
    com = kin.center_of_mass(q)
    np.testing.assert_allclose(task.compute_error(kin, q), [0.05, -0.02] - com[:2], atol=1e-12)
    np.testing.assert_allclose(command, 0.3 * (np.array([0.05, -0.02]) - com[:2]), atol=1e-12)


def test_support_polygon_is_the_hull_of_both_soles(robot, kin):
    q = half_sitting_configuration(robot, kin.model)
    kin.update(q)
    soles = [kin.frame_placement(fid) for fid in kin.sole_frame_ids]
    poly = support_polygon(soles, robot.sole_size)
    length, width = robot.sole_size
    left, right = soles[0].translation, soles[1].translation
    # both soles' corners are inside or on the hull, the midpoint is well inside
    for sole in soles:
        for sx in (-1, 1):
            for sy in (-1, 1):
                corner = sole.rotation @ [sx * length / 2, sy * width / 2, 0] + sole.translation
                assert point_in_polygon(poly, corner[:2]) > -1e-9
    centre = (left[:2] + right[:2]) / 2
    assert point_in_polygon(poly, centre) == pytest.approx(length / 2, abs=2e-3)
    assert point_in_polygon(poly, centre + [0.3, 0.0]) < 0
    task = ComTask(kin, 0.3)
    np.testing.assert_allclose(task.set_reference_from_soles(kin), centre)


# -- feet (eq. 16) ------------------------------------------------------------------------------
def test_feet_jacobian_matches_finite_differences(kin):
    task = FeetTask(kin, gain=0.3)
    q = _random_q(kin, 2)
    kin.update(q)
    task.set_reference(kin)
    assert task.dim == 18
    np.testing.assert_allclose(task.compute_error(kin, q), 0.0, atol=1e-15)
    _, jac = task.compute(kin, q)
    jac = jac.copy()
    numeric = _numeric_jacobian(kin, q, lambda: task.point_positions(kin).ravel().copy())
    np.testing.assert_allclose(jac, numeric, atol=1e-7)


def test_feet_sampling_points_fix_position_and_orientation(kin):
    task = FeetTask(kin, gain=0.3)
    q = _random_q(kin, 3)
    kin.update(q)
    task.set_reference(kin)
    # an ankle roll tilts the sole: its sampling points move differently (orientation error)
    q2 = q.copy()
    ankle_roll = kin.joint_q_index[kin.robot.joint_names.index("L_ANKLE_R")]
    q2[ankle_roll] += 0.01
    kin.update(q2)
    err = task.compute_error(kin, q2).reshape(2, 3, 3)
    assert np.linalg.norm(err[0, 0] - err[0, 2]) > 5e-4  # origin vs z point of the left sole
    np.testing.assert_allclose(err[1], 0.0, atol=1e-12)  # right foot untouched
    assert task.cost(kin, q2) == pytest.approx(float(np.sum(err**2)))


# -- self-collision (eq. 17) --------------------------------------------------------------------
def _brute_force_segment_distance(p1, q1, p2, q2, n=801):
    s = np.linspace(0, 1, n)
    a = p1 + s[:, None] * (q1 - p1)
    b = p2 + s[:, None] * (q2 - p2)
    return np.min(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2))


def test_segment_closest_points_against_brute_force():
    rng = np.random.default_rng(4)
    p1, q1, p2, q2 = (rng.normal(size=(40, 3)) for _ in range(4))
    q2[0] = p2[0] + (q1[0] - p1[0]) * 0.7  # parallel
    q2[1] = p2[1] + (q1[1] - p1[1])  # parallel, same length
    q1[2] = p1[2]  # degenerate: a point
    q1[3], q2[3] = p1[3], p2[3]  # two points
    c1, c2, s, t = segment_closest_points(p1, q1, p2, q2)
    assert np.all((s >= 0) & (s <= 1) & (t >= 0) & (t <= 1))
    np.testing.assert_allclose(c1, p1 + s[:, None] * (q1 - p1))
    d = np.linalg.norm(c1 - c2, axis=1)
    brute = np.array([_brute_force_segment_distance(*x) for x in zip(p1, q1, p2, q2)])
    assert np.all(d <= brute + 1e-12)
    np.testing.assert_allclose(d, brute, atol=5e-3)  # grid resolution ~ |segment| / 800


def _body_rows(robot):
    """{(body, body): [capsule pairs]} of robot.collision_pairs."""
    rows = {}
    for a, b in robot.collision_pairs:
        key = tuple(sorted((robot.cylinders[a].body, robot.cylinders[b].body)))
        rows.setdefault(key, []).append((a, b))
    return rows


def test_collision_distances_against_brute_force(robot, kin):
    # One row per body pair, at the distance of its closest capsule pair (HRP-4's hands are
    # six capsules each, so e.g. the hand-hand row takes the min over 36 capsule pairs), and a
    # runner-up row, at the second smallest, for each contact body pair of several capsule pairs
    # (palm on palm, hand on thigh: their d^min of 5 mm is a small margin).
    task = SelfCollisionTask(kin, robot.cylinders, robot.collision_pairs, gain=0.5, d_min=0.03)
    rows = _body_rows(robot)
    contact = {tuple(sorted(pair)) for pair in robot.contact_pairs}
    multi = [key for key, pairs in rows.items() if len(pairs) > 1 and any(tuple(sorted(p)) in contact for p in pairs)]
    assert ("L_HAND", "R_HAND") in multi and task.dim == len(rows) + len(multi) < len(robot.collision_pairs)
    assert len(rows[("L_HAND", "R_HAND")]) == 36
    q = _random_q(kin, 5)
    kin.update(q)
    d = task.compute_distances(kin)
    from controller.metrics import capsule_distance

    def ends(c):
        placement = kin.frame_placement(kin.model.getFrameId(c.link))
        return [placement.rotation @ p + placement.translation for p in (c.p0, c.p1)]

    seen = set()
    for i, key in enumerate(task.body_pairs):
        runner_up = key in seen  # a body pair's second row
        seen.add(key)
        candidates = rows[tuple(sorted(key))]
        each = sorted(capsule_distance(*ends(robot.cylinders[a]), robot.cylinders[a].radius,
                                       *ends(robot.cylinders[b]), robot.cylinders[b].radius) for a, b in candidates)
        assert d[i] == pytest.approx(each[1] if runner_up else each[0], abs=1e-12)
        a, b = task.pairs[i]  # the row's closest (runner-up: second closest) capsule pair
        assert (min(a, b), max(a, b)) in candidates
        if runner_up:
            first = task.body_pairs.index(key)
            assert sorted(task.pairs[first]) != sorted(task.pairs[i])
        brute = _brute_force_segment_distance(*ends(robot.cylinders[a]), *ends(robot.cylinders[b]))
        brute -= robot.cylinders[a].radius + robot.cylinders[b].radius
        assert d[i] <= brute + 1e-12
        assert d[i] == pytest.approx(brute, abs=1e-3)


def test_collision_jacobian_matches_finite_differences(robot, kin):
    # d_min large: every pair is active, so every row is the Jacobian of its distance
    task = SelfCollisionTask(kin, robot.cylinders, robot.collision_pairs, gain=0.5, d_min=10.0, d_min_contact=10.0)
    q = _random_q(kin, 6)
    kin.update(q)
    command, jac = task.compute(kin, q)
    jac = jac.copy()
    assert np.all(task.active)
    np.testing.assert_allclose(command, 0.5 * (10.0 - task.distances))
    numeric = _numeric_jacobian(kin, q, lambda: task.compute_distances(kin).copy())
    np.testing.assert_allclose(jac, numeric, atol=1e-6)
    assert np.abs(jac).max() > 0.1


def test_inactive_collision_pairs_are_zero_rows(robot, kin):
    task = SelfCollisionTask(kin, robot.cylinders, robot.collision_pairs, gain=0.5, d_min=0.03)
    q = half_sitting_configuration(robot, kin.model)
    kin.update(q)
    command, jac = task.compute(kin, q)
    assert jac.shape == (task.dim, kin.nv)
    inactive = task.distances >= task.d_min_rows
    assert inactive.any()
    assert np.all(jac[inactive] == 0) and np.all(command[inactive] == 0)
    active = task.active_pairs
    np.testing.assert_allclose(command[active], 0.5 * (task.d_min_rows[active] - task.distances[active]))
    assert np.all(command[active] > 0)  # push the pair apart


def test_contact_pairs_get_their_own_margin(robot, kin):
    # Palm on its thigh and palm on palm (robot.toml contact_pairs) are kept d_min_contact
    # apart, every other pair d_min: with d_min = 10 m and d_min_contact = 0 at half-sitting
    # (nothing touches) exactly the non-contact rows are active.
    names = {tuple(sorted(k)) for k in (("L_HAND", "L_HIP_P_LINK"), ("R_HAND", "R_HIP_P_LINK"), ("L_HAND", "R_HAND"))}
    task = SelfCollisionTask(kin, robot.cylinders, robot.collision_pairs, gain=0.5, d_min=10.0, d_min_contact=0.0)
    assert {tuple(sorted(task.body_pairs[i])) for i in np.flatnonzero(task.contact)} == names
    q = half_sitting_configuration(robot, kin.model)
    kin.update(q)
    command, jac = task.compute(kin, q)
    assert np.all(task.distances > 0)
    np.testing.assert_array_equal(task.active, ~task.contact)
    assert np.all(command[task.contact] == 0) and np.all(jac[task.contact] == 0)
    # The damper still guards the contact rows once near (J dq >= -xi d).
    G, h = task.compute_inequality()
    near = task.contact & (task.distances < task.influence)
    np.testing.assert_allclose(h[near], -task.damper_gain * task.distances[near])
    # Defaults: contact pairs from the robot, d_min_contact from IKSettings (capped at d_min).
    from controller.settings import IKSettings

    default = SelfCollisionTask(kin, robot.cylinders, robot.collision_pairs, gain=0.5, d_min=0.03)
    np.testing.assert_array_equal(default.contact, task.contact)
    assert default.d_min_contact == IKSettings().d_min_contact < 0.03
    np.testing.assert_allclose(default.d_min_rows, np.where(task.contact, IKSettings().d_min_contact, 0.03))
    capped = SelfCollisionTask(kin, robot.cylinders, robot.collision_pairs, gain=0.5, d_min=0.001)
    assert capped.d_min_contact == 0.001
    with pytest.raises(ValueError, match="d_min_contact"):
        IKSettings(d_min_contact=0.05)


def test_inequality_form_bounds_the_normal_speed_continuously(robot, kin):
    """Inequality form: no equality rows; J dq >= K_ca (d_min - d) inside d_min and
    >= -xi (d - d_min) outside, the same Jacobian rows as the equality form's damper."""
    q = half_sitting_configuration(robot, kin.model)
    kin.update(q)
    args = (kin, robot.cylinders, robot.collision_pairs)
    eq = SelfCollisionTask(*args, gain=0.5, d_min=0.03, influence=0.1, damper_gain=0.2)
    ineq = SelfCollisionTask(*args, gain=0.5, d_min=0.03, influence=0.1, damper_gain=0.2, form="inequality")
    c_eq, j_eq = eq.compute(kin, q)
    c_in, j_in = ineq.compute(kin, q)
    assert ineq.active.any() and np.abs(c_eq).max() > 0  # pairs inside d_min at half-sitting
    assert np.all(c_in == 0) and np.all(j_in == 0)
    G_eq, _ = eq.compute_inequality()
    G_in, h = ineq.compute_inequality()
    np.testing.assert_array_equal(G_in, G_eq)
    d, dmin = ineq.distances, ineq.d_min_rows
    inside, outside = ineq.active, ineq.near & ~ineq.active
    assert inside.any() and outside.any()
    np.testing.assert_allclose(h[inside], 0.5 * (dmin[inside] - d[inside]))
    np.testing.assert_allclose(h[outside], -0.2 * (d[outside] - dmin[outside]))
    assert np.all(np.isneginf(h[~ineq.near]))
    with pytest.raises(ValueError, match="form"):
        SelfCollisionTask(*args, gain=0.5, d_min=0.03, form="soft")


# -- mesh (eq. 11-12) and posture (eq. 29) ------------------------------------------------------
def test_mesh_task_is_the_cost_gradient_step(kin):
    n_robot = len(kin.point_names)
    objects = np.array([[0.4, 0.1, 0.8], [0.4, -0.1, 0.8]])
    edges = all_edges(n_robot + len(objects))
    task = MeshTask(kin, edges, len(objects), gain=0.2)
    q = _random_q(kin, 7)
    kin.update(q)
    rng = np.random.default_rng(7)
    proto = edge_lengths(np.vstack([kin.point_positions(), objects]), edges) * rng.uniform(0.8, 1.2, len(edges))
    task.set_target(proto, rng.uniform(0.5, 2.0, len(edges)), objects)
    command, jac = task.compute(kin, q)
    c = task.value
    assert c > 0 and command[0] == pytest.approx(-0.2 * c)
    assert task.compute_error(kin, q)[0] == pytest.approx(-c)

    def cost():
        task.compute_error(kin, None)
        return [task.value]

    jac = jac.copy()
    np.testing.assert_allclose(jac, _numeric_jacobian(kin, q, cost), rtol=1e-5, atol=1e-7)


def test_posture_task(kin):
    task = PostureTask(kin, gain=0.3)
    q = _random_q(kin, 8)
    target = np.asarray(kin.robot.half_sitting)
    task.set_target(target)
    command, jac = task.compute(kin, q)
    np.testing.assert_allclose(command, 0.3 * (target - kin.joint_angles(q)))
    assert jac.shape == (kin.n_joints, kin.nv)
    np.testing.assert_array_equal(jac[:, :6], 0.0)
    np.testing.assert_array_equal(jac[:, kin.joint_v_index], np.eye(kin.n_joints))


# -- joint limits -------------------------------------------------------------------------------
def test_joint_limit_bounds(robot, kin):
    dt = 0.005
    limits = JointLimits(kin, dt, np.arange(kin.nv))
    np.testing.assert_array_equal(limits.variable_index, kin.joint_v_index)  # base unbounded
    q = half_sitting_configuration(robot, kin.model)
    k = robot.joint_names.index("R_KNEE_P")
    q[kin.joint_q_index[k]] = robot.lower[k] + 1e-3  # 1 mrad from its lower limit
    j = robot.joint_names.index("L_KNEE_P")
    q[kin.joint_q_index[j]] = robot.lower[j] - 0.5  # outside: must come back, at most at vmax
    vdt = np.asarray(robot.velocity_limit) * dt
    c = np.asarray(robot.acceleration_limit) * dt**2  # the most a step changes in one tick
    braking = c[k] * (np.sqrt(1 + 2e-3 / c[k]) - 1)  # the largest step that can stop in 1 mrad
    assert braking < c[k] < 1e-2
    # from standstill every step is at most one acceleration step, and towards the near limit
    # no more than can still stop before it
    lb, ub = limits.compute_bounds(q)
    assert lb[k] == pytest.approx(-braking) and ub[k] == pytest.approx(c[k])
    assert lb[j] == pytest.approx(c[j]) and ub[j] == pytest.approx(c[j])  # back inside, from rest
    # at top speed away from the limit: the velocity limit, and at most one step's deceleration
    limits.record_step(np.where(np.isin(np.arange(limits.dim), [k, j]), vdt, -vdt))
    lb, ub = limits.compute_bounds(q)
    assert ub[k] == pytest.approx(vdt[k]) and lb[k] == pytest.approx(vdt[k] - c[k])
    assert lb[j] == pytest.approx(vdt[j]) and ub[j] == pytest.approx(vdt[j])
    assert np.all(lb <= ub) and np.all(lb >= -vdt - 1e-15) and np.all(ub <= vdt + 1e-15)
    limits.record_step(-vdt)
    lb, ub = limits.compute_bounds(q)
    # at top speed towards a limit 1 mrad away no step can stop in time: it brakes as hard as allowed
    assert lb[k] == pytest.approx(-vdt[k] + c[k]) and ub[k] == pytest.approx(-vdt[k] + c[k])
    limits.stop()
    # a subset of columns (sitting: no base, no legs)
    cols = np.asarray(kin.joint_v_index[:5])
    sub = JointLimits(kin, dt, cols)
    np.testing.assert_array_equal(sub.variable_index, np.arange(5))


def test_the_support_margin_is_the_exact_signed_distance_inside_and_out():
    from controller.tasks import SupportMargin, point_in_polygon

    rng = np.random.default_rng(5)
    polygon = np.array([[0.0, 0.0], [0.3, -0.05], [0.35, 0.2], [0.1, 0.3], [-0.05, 0.15]])
    margin = SupportMargin(polygon)
    for point in rng.uniform(-0.2, 0.5, size=(300, 2)):
        assert margin(point) == pytest.approx(point_in_polygon(polygon, point), abs=1e-12)
    # clockwise vertices describe the same polygon
    assert SupportMargin(polygon[::-1])(np.array([0.15, 0.1])) == pytest.approx(margin(np.array([0.15, 0.1])))
