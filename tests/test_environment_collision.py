"""Environment collision (hands/forearms vs static boxes): distances, Jacobian, damper, IK."""

import numpy as np
import pytest

from controller.settings import IKSettings
from controller.solve_ik import PrioritizedIK, solve_ik, lockstep_clock
from controller.tasks import BoxObstacle, EnvironmentCollisionTask
from controller.tasks.environment_collision_task import DEFAULT_BODIES, as_box
from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import half_sitting_configuration, load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot("hrp4")


@pytest.fixture(scope="module")
def kin(robot):
    return RobotKinematics(robot, [])


def _rotation(rng):
    a = rng.normal(size=3)
    angle = np.linalg.norm(a)
    k = a / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def _point_box_signed(points, box):
    """Signed distance of points (N, 3) to a box: outside the Euclidean one, inside minus depth."""
    local = (points - box.centre) @ box.rotation
    excess = np.abs(local) - box.half_extents
    outside = np.linalg.norm(np.maximum(excess, 0.0), axis=1)
    return np.where(np.all(excess <= 0, axis=1), np.max(excess, axis=1), outside)


def _brute_force(kin, task, q, samples=4001):
    """Per row, min over the body's capsules and sampled axis points of sd(point) - radius.

    The capsule is its axis inflated by a ball, so its signed distance to a convex set is the
    axis' minus the radius, also when they overlap; min over the axis' points equals the axis'
    signed distance while the axis itself stays outside the box (up to the sampling), which
    ``axis_outside`` says per row."""
    kin.update(q)
    t = np.linspace(0.0, 1.0, samples)[:, None]
    out = np.full(task.dim, np.inf)
    axis_outside = np.ones(task.dim, dtype=bool)
    for c in task.cylinders:
        placement = kin.frame_placement(kin.model.getFrameId(c.link))
        w0 = placement.rotation @ c.p0 + placement.translation
        w1 = placement.rotation @ c.p1 + placement.translation
        axis = w0 + t * (w1 - w0)
        body = task.bodies.index(getattr(c, "body", "") or c.link)
        for o, box in enumerate(task.obstacles):
            row = body * len(task.obstacles) + o
            sd = _point_box_signed(axis, box).min()
            out[row] = min(out[row], sd - c.radius)
            axis_outside[row] &= sd > 0
    return out, axis_outside


def _hand_point(kin, q, link="R_WRIST_R_LINK"):
    kin.update(q)
    return kin.frame_placement(kin.model.getFrameId(link)).translation.copy()


def _obstacles_near_hands(kin, q, rng, gaps=(0.02, 0.05)):
    """Two rotated boxes a few cm below/in front of each hand."""
    out = []
    for link, gap in zip(("R_WRIST_R_LINK", "L_WRIST_R_LINK"), gaps):
        hand = _hand_point(kin, q, link)
        half = np.array([0.15, 0.1, 0.02])
        out.append(BoxObstacle(hand + [0.02, 0.0, -0.14 - gap - 0.02], half, _rotation(rng) * 0 + np.eye(3)))
    # a rotated one in front of the right hand
    hand = _hand_point(kin, q)
    out.append(BoxObstacle(hand + [0.2, -0.02, -0.05], np.array([0.05, 0.08, 0.12]), _rotation(rng)))
    return out


def test_distances_match_a_brute_force_sampling(robot, kin):
    rng = np.random.default_rng(3)
    q0 = half_sitting_configuration(robot, kin.model)
    obstacles = _obstacles_near_hands(kin, q0, rng)
    task = EnvironmentCollisionTask(kin, robot.cylinders, obstacles, 0.5, 0.03, influence=1.0)
    assert task.bodies == DEFAULT_BODIES and task.dim == len(DEFAULT_BODIES) * len(obstacles)
    penetrating = 0
    for trial in range(6):
        q = q0.copy()
        q[kin.joint_q_index] += rng.normal(scale=0.15, size=len(kin.joint_q_index))
        kin.update(q)
        d = task.compute_distances(kin).copy()
        reference, checked = _brute_force(kin, task, q)
        assert checked.sum() >= task.dim // 2
        np.testing.assert_allclose(d[checked], reference[checked], atol=2e-4)
        penetrating += int(np.sum(checked & (reference < 0)))
        apart = reference > 0
        # nearest points: the robot's on the box side at distance d from the box's point
        gap = np.linalg.norm(task.closest_robot - task.closest_obstacle, axis=1)
        np.testing.assert_allclose(gap[apart], d[apart], atol=1e-6)
        sd = np.array([_point_box_signed(task.closest_obstacle[i:i + 1], task.obstacles[o])[0]
                       for i, (_, o) in enumerate(task.body_obstacle_pairs)])
        np.testing.assert_allclose(sd, 0.0, atol=1e-6)  # on the box's surface
        np.testing.assert_allclose(np.linalg.norm(task.normals, axis=1), 1.0, atol=1e-9)
    assert penetrating > 0  # the signed (penetration) branch was compared too


def test_penetration_is_negative_with_a_normal(robot, kin):
    q = half_sitting_configuration(robot, kin.model)
    hand = _hand_point(kin, q)
    box = BoxObstacle(hand + [0.0, 0.0, -0.08], np.array([0.1, 0.1, 0.02]))
    task = EnvironmentCollisionTask(kin, robot.cylinders, [box], 0.5, 0.03, bodies=("R_HAND",))
    kin.update(q)
    d = task.compute_distances(kin)
    assert d[0] < -0.005
    assert task.near[0] and task.active[0]
    assert task.normals[0] @ task.normals[0] == pytest.approx(1.0)
    G, h = task.compute_inequality()
    assert h[0] == 0.0  # in contact: may not get any deeper


def test_far_rows_are_inactive_and_unconstrained(robot, kin):
    q = half_sitting_configuration(robot, kin.model)
    box = BoxObstacle(np.array([3.0, 0.0, 0.5]), np.array([0.2, 0.2, 0.2]))
    task = EnvironmentCollisionTask(kin, robot.cylinders, [box], 0.5, 0.03)
    kin.update(q)
    r, J = task.compute(kin, q)
    assert np.all(r == 0) and np.all(J == 0)
    G, h = task.compute_inequality()
    assert np.all(G == 0) and np.all(h == -np.inf)
    assert np.all(np.isinf(task.distances)) and not task.near.any()


def test_jacobian_matches_finite_differences(robot, kin):
    rng = np.random.default_rng(5)
    q0 = half_sitting_configuration(robot, kin.model)
    obstacles = _obstacles_near_hands(kin, q0, rng)
    task = EnvironmentCollisionTask(kin, robot.cylinders, obstacles, 0.5, 10.0, influence=10.0)
    for trial in range(4):
        q = q0.copy()
        q[kin.joint_q_index] += rng.normal(scale=0.1, size=len(kin.joint_q_index))
        kin.update(q)
        r, J = task.compute(kin, q)
        J = J.copy()
        d0 = task.distances.copy()
        caps = task.closest_capsule.copy()
        assert task.active.all()
        dv = rng.normal(size=kin.nv)
        dv /= np.linalg.norm(dv)
        eps = 1e-6
        kin.update(kin.integrate(q, eps * dv))
        d1 = task.compute_distances(kin).copy()
        kin.update(kin.integrate(q, -eps * dv))
        dm = task.compute_distances(kin).copy()
        same = (task.closest_capsule == caps) & (d0 > 0)  # no switch of the closest capsule
        np.testing.assert_allclose((J @ dv)[same], ((d1 - dm) / (2 * eps))[same], atol=1e-5)
        # and the command is eq. 17's K_ca (d^min - d)
        np.testing.assert_allclose(r, 0.5 * (10.0 - d0))


def test_inequality_rows_are_the_velocity_damper(robot, kin):
    q = half_sitting_configuration(robot, kin.model)
    hand = _hand_point(kin, q)
    half = np.array([0.15, 0.15, 0.02])
    probe = EnvironmentCollisionTask(kin, robot.cylinders, [BoxObstacle(hand - [0, 0, 0.3], half)], 0.5, 0.03,
                                     bodies=("R_HAND",), influence=1.0)
    kin.update(q)
    below = 0.3 - probe.compute_distances(kin)[0]  # the hand's lowest point below the wrist + half height
    boxes = [BoxObstacle(hand - [0, 0, below + gap], half) for gap in (0.06, 0.02)]  # 6 cm, 2 cm below
    task = EnvironmentCollisionTask(kin, robot.cylinders, boxes, 0.5, 0.03, bodies=("R_HAND",),
                                    influence=0.1, damper_gain=0.2, d_safe=0.005)
    kin.update(q)
    r, J = task.compute(kin, q)
    d = task.distances.copy()
    assert 0.03 < d[0] < 0.1 and 0.0 < d[1] < 0.03
    G, h = task.compute_inequality()
    np.testing.assert_allclose(h, -0.2 * (d - 0.005))
    assert np.all(np.abs(G).sum(axis=1) > 0)
    # the task rows: only the one inside d_min is active, with its command K_ca (d_min - d)
    assert np.all(J[0] == 0) and r[0] == 0
    np.testing.assert_allclose(J[1], G[1])
    assert r[1] == pytest.approx(0.5 * (0.03 - d[1]))
    # the normal points up (the box is below the hand): lifting the hand increases d
    assert task.normals[1][2] > 0.9


def test_as_box_accepts_plain_tuples_and_rejects_bad_ones():
    box = as_box(([0.0, 0.0, 1.0], [0.1, 0.2, 0.3]))
    np.testing.assert_array_equal(box.rotation, np.eye(3))
    with pytest.raises(ValueError):
        as_box(([0.0, 0.0, 1.0], [0.1, 0.0, 0.3]))
    with pytest.raises(ValueError):
        as_box(([0.0, 0.0, 1.0], [0.1, 0.2, 0.3], np.ones((3, 3))))


class _Stub:
    """An inequality source with fixed rows."""

    def __init__(self, G, h):
        self.G, self.h = G, h
        self.dim = len(h)

    def compute_inequality(self):
        return self.G, self.h


def test_solve_ik_stacks_two_inequality_sources():
    rng = np.random.default_rng(8)
    n, m1, m2 = 8, 2, 3
    ga, gb = rng.normal(size=(2, n)), rng.normal(size=(3, n))
    ha, hb = np.array([-0.001, -np.inf]), np.array([-0.002, -0.0005, -0.001])
    solver = PrioritizedIK(n, m1, m2, np.arange(2, n), IKSettings(), n_inequalities=5, clock=lockstep_clock)

    class _Task:
        def __init__(self, J, r):
            self.J, self.r, self.dim, self.lm_damping = J, r, len(r), 0.0

        def compute(self, kin, q):
            return self.r, self.J

    class _Limits:
        def compute_bounds(self, q):
            return -0.1 * np.ones(n - 2), 0.1 * np.ones(n - 2)

    J1, r1 = rng.normal(size=(m1, n)), 0.01 * rng.normal(size=m1)
    G = np.vstack([ga, gb])
    J2, r2 = -G[[0, 2, 3]], np.full(m2, 0.05)  # pushes straight through both sources' rows
    result = solve_ik(None, None, [_Task(J1, r1)], [_Task(J2, r2)], _Limits(), solver,
                      inequality=[_Stub(ga, ha), _Stub(gb, hb)])
    assert result.ok, result.status
    h = np.concatenate([ha, hb])
    np.testing.assert_array_equal(solver.G, G)
    np.testing.assert_array_equal(solver.h, h)
    assert np.all(G[[0, 2, 3, 4]] @ result.dq >= h[[0, 2, 3, 4]] - 1e-6)
    # the same as passing the stacked rows directly
    direct = PrioritizedIK(n, m1, m2, np.arange(2, n), IKSettings(), n_inequalities=5, clock=lockstep_clock).solve(
        J1, r1, J2, r2, -0.1 * np.ones(n - 2), 0.1 * np.ones(n - 2), G=G, h=h)
    np.testing.assert_allclose(result.dq, direct.dq, atol=1e-9)
    # a wrong total row count is an error, not a silent truncation
    with pytest.raises(ValueError):
        solve_ik(None, None, [_Task(J1, r1)], [_Task(J2, r2)], _Limits(), solver, inequality=[_Stub(ga, ha)])


def test_the_scene_provides_its_table_slabs_as_obstacles(robot):
    """The backend's ``static_obstacles`` are the simulated tables, exactly (PyBullet's AABBs)."""
    import pybullet as p

    from robot_bridge.pybullet_backend import PyBulletBackend
    from robot_bridge.scene import Scene

    backend = PyBulletBackend(robot, Scene.box([0.4, 0.15, 0.85], table_gap_m=0.2))
    backend.configure()
    try:
        obstacles = [as_box(o) for o in backend.static_obstacles()]
        tables = backend.scene_instance.table_bodies
        assert len(obstacles) == len(tables) == 2
        for box, body in zip(obstacles, tables):
            lo, hi = (np.array(x) for x in p.getAABB(body, physicsClientId=backend.client_id))
            np.testing.assert_allclose(box.centre - box.half_extents, lo, atol=1e-3)  # AABB has a 1 mm margin
            np.testing.assert_allclose(box.centre + box.half_extents, hi, atol=1e-3)
            np.testing.assert_array_equal(box.rotation, np.eye(3))
    finally:
        backend.shutdown()
    free = PyBulletBackend(robot, Scene.free())
    free.configure()
    try:
        assert free.static_obstacles() == []
    finally:
        free.shutdown()


def test_a_hand_just_above_a_large_slab_is_seen(robot, kin):
    """A table-sized slab (1.6 x 1.0 x 0.04 m) whose centre is 0.45 m from the hand, and the
    hand's lowest capsule point 1.8 cm above its top: the row must read 1.8 cm, not inf.

    The bounding-sphere prefilter has to subtract the slab's circumradius (0.95 m); without it,
    the centre distance alone (0.45 m) is far beyond the 0.1 m influence distance.
    """
    q = half_sitting_configuration(robot, kin.model)
    task0 = EnvironmentCollisionTask(kin, robot.cylinders, [BoxObstacle(np.zeros(3), np.ones(3) * 0.01)],
                                     0.5, 0.01, bodies=("R_HAND",))
    _, lowest = _lowest_capsule_point(kin, task0, q)
    half = np.array([0.8, 0.5, 0.02])
    top = lowest[2] - 0.018
    slab = BoxObstacle(np.array([lowest[0] + 0.3, lowest[1] - 0.3, top - half[2]]), half)
    task = EnvironmentCollisionTask(kin, robot.cylinders, [slab], 0.5, 0.01, bodies=("R_HAND",))
    kin.update(q)
    assert np.linalg.norm(task._box_centre[0] - lowest) > 0.4  # the centre is far away
    d = task.compute_distances(kin)
    assert d[0] == pytest.approx(0.018, abs=1e-6)
    np.testing.assert_allclose(task.normals[0], [0.0, 0.0, 1.0], atol=1e-6)  # straight up, off the top
    assert task.near[0]


def _lowest_capsule_point(kin, task, q):
    """The lowest point of the task's capsules (its capsule index and world point): the axis end
    lower in z, moved down by the radius."""
    kin.update(q)
    best = (None, np.array([0.0, 0.0, np.inf]))
    for k, c in enumerate(task.cylinders):
        placement = kin.frame_placement(kin.model.getFrameId(c.link))
        for p in (c.p0, c.p1):
            w = placement.rotation @ np.asarray(p) + placement.translation - [0.0, 0.0, c.radius]
            if w[2] < best[1][2]:
                best = (k, w)
    return best
