"""Whole-body controllers on a real learned box model (generated demos, HRP-4)."""

import numpy as np
import pytest

from controller.settings import IKSettings
from controller.solve_ik import IKResult, lockstep_clock
from controller.tasks import point_in_polygon
from controller.tasks.feet_task import SAMPLING_POINTS
from controller.whole_body import JointIKController, MeshIKController
from motionmesh.postures import leg_joint_names, sitting_configuration
from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import half_sitting_configuration, load_robot

TICKS = 300




def _run(ctl, q, ticks, objects=None):
    """Step the controller from q; return the configurations (ticks + 1, nq) and the infos."""
    ctl.reset(q)
    qs, infos = [q.copy()], []
    for t in range(ticks):
        q, info = ctl.step(q, t, None if objects is None else objects(t))
        qs.append(q.copy())
        infos.append(info)
    return np.array(qs), infos


def _check_limits(robot, kin, qs, dt):
    joints = qs[:, kin.joint_q_index]
    assert np.all(joints >= np.asarray(robot.lower) - 1e-12)
    assert np.all(joints <= np.asarray(robot.upper) + 1e-12)
    speed = np.abs(np.diff(joints, axis=0)) / dt
    assert np.all(speed <= np.asarray(robot.velocity_limit) * (1 + 1e-9))
    _check_accelerations(robot, joints, dt)


def _check_accelerations(robot, joints, dt):
    """Commanded joint trajectories (T, nj) starting from standstill stay within the robot's
    acceleration limits (the first step counts from rest)."""
    steps = np.diff(joints, axis=0, prepend=joints[:1])
    acceleration = np.abs(np.diff(steps, axis=0)) / dt**2
    assert np.all(acceleration <= np.asarray(robot.acceleration_limit) * (1 + 1e-6) + 1e-6)


def _feet_points(kin, q):
    kin.update(q, jacobians=False)
    out = []
    for fid in kin.sole_frame_ids:
        placement = kin.frame_placement(fid)
        out.append(SAMPLING_POINTS @ placement.rotation.T + placement.translation)
    return np.concatenate(out)


@pytest.fixture(scope="module")
def standing_mesh_run(robot, box_model):
    ctl = MeshIKController(robot, box_model, IKSettings(), clock=lockstep_clock)
    q0 = half_sitting_configuration(robot, ctl.kin.model)
    return ctl, _run(ctl, q0, TICKS)


def test_standing_mesh_run_keeps_balance_feet_and_limits(robot, standing_mesh_run):
    ctl, (qs, infos) = standing_mesh_run
    assert all(info.ok for info in infos), {info.status for info in infos}
    kin = RobotKinematics(robot, [])  # independent of the controller's own kinematics
    feet0 = _feet_points(kin, qs[0])
    drift = max(np.linalg.norm(_feet_points(kin, q) - feet0, axis=1).max() for q in qs)
    assert drift < 1e-3  # m
    for q in qs:
        com = kin.center_of_mass(q)
        assert point_in_polygon(ctl.support, com[:2]) > 0.05  # inside the support polygon, 5 cm margin
    _check_limits(robot, kin, qs, ctl.settings.dt)
    # self-collision: pairs may dip below d_min but the capsules never touch
    assert min(info.min_distance_m for info in infos) > 0.0


def test_standing_mesh_run_imitates(standing_mesh_run):
    _, (_, infos) = standing_mesh_run
    c = np.array([info.c_cf for info in infos])
    assert c[0] > 5.0  # half-sitting is far from the learned posture at frame 0
    assert c[50] < 0.7 * c[0]  # c_cf decreases from the half-sitting start
    assert np.median(c[50:]) < 0.6 * c[0]


def test_mesh_vs_joint_baseline(robot, box_model, standing_mesh_run):
    """The paper's Fig. 4: the mesh method wins on c_cf, the joint baseline on joint error."""
    _, (_, mesh_infos) = standing_mesh_run
    ctl = JointIKController(robot, box_model, IKSettings(), clock=lockstep_clock)
    qs, infos = _run(ctl, half_sitting_configuration(robot, ctl.kin.model), TICKS)
    assert all(info.ok for info in infos)
    kin = RobotKinematics(robot, [])
    feet0 = _feet_points(kin, qs[0])
    assert max(np.linalg.norm(_feet_points(kin, q) - feet0, axis=1).max() for q in qs) < 1e-3
    _check_limits(robot, kin, qs, ctl.settings.dt)
    mean = lambda xs, f: float(np.mean([getattr(x, f) for x in xs]))  # noqa: E731
    assert mean(mesh_infos, "c_cf") < mean(infos, "c_cf")
    assert mean(infos, "joint_error_rad") < 0.5 * mean(mesh_infos, "joint_error_rad")


def test_sitting_never_moves_base_or_legs(robot, box_model):
    ctl = MeshIKController(robot, box_model, IKSettings(), posture="sitting", clock=lockstep_clock)
    q0 = sitting_configuration(ctl.kin)
    legs = [ctl.kin.joint_q_index[robot.joint_names.index(n)] for n in leg_joint_names(ctl.kin)]
    assert len(legs) == 12
    seated = np.degrees(q0[legs]).reshape(2, 6)[:, 2:4]  # hip pitch, knee per leg
    np.testing.assert_allclose(seated, [[-76.0, 90.0], [-76.0, 90.0]])  # HRP-4's hip stops at -77 deg
    qs, infos = _run(ctl, q0, 200)
    assert all(info.ok for info in infos)
    np.testing.assert_array_equal(qs[:, :7], np.broadcast_to(q0[:7], (len(qs), 7)))  # base
    np.testing.assert_array_equal(qs[:, legs], np.broadcast_to(q0[legs], (len(qs), len(legs))))
    _check_limits(robot, ctl.kin, qs, ctl.settings.dt)
    arms = qs[:, ctl.kin.joint_q_index[robot.joint_names.index("R_SHOULDER_P")]]
    assert np.ptp(arms) > 0.05  # the upper body does move
    c = np.array([info.c_cf for info in infos])
    assert c[-1] < c[0]


def test_environment_adaption_follows_the_object(robot, box_model):
    """Object points come from the object's pose this tick: moving the box moves the hands."""
    ctl = MeshIKController(robot, box_model, IKSettings(), clock=lockstep_clock)
    q0 = half_sitting_configuration(robot, ctl.kin.model)
    hands = [ctl.kin.point_names.index(n) for n in ("l_hand", "r_hand")]

    def hands_y(qs):
        ctl.kin.update(qs[-1], jacobians=False)
        return float(ctl.kin.point_positions()[hands, 1].mean())

    ticks = 200
    base = hands_y(_run(ctl, q0, ticks)[0])
    shift = np.array([0.0, 0.1, 0.0])
    moved = hands_y(_run(ctl, q0, ticks, lambda t: box_model.object_trajectory[t] + shift)[0])
    assert moved - base > 0.02


def test_from_standstill_and_after_a_hold_the_steps_ramp_within_the_acceleration_limits(robot, box_model):
    ctl = MeshIKController(robot, box_model, IKSettings(), clock=lockstep_clock)
    q = half_sitting_configuration(robot, ctl.kin.model)
    ctl.reset(q)
    joints = ctl.kin.joint_q_index
    before, after = [q[joints].copy()], []
    for t in range(60):
        q, info = ctl.step(q, t)
        assert info.outcome == "full", info.status
        before.append(q[joints].copy())
    assert np.abs(before[-1] - before[-2]).max() > 1e-3  # in motion (0.2 rad/s) when the hold comes
    bad = q.copy()
    bad[10] = np.nan
    _, held = ctl.step(bad, 60)  # a bad measurement: the robot is held where it was
    assert held.outcome == "hold" and held.reason == "non-finite state"
    after.append(q[joints].copy())
    for t in range(61, 101):
        q, info = ctl.step(q, t)
        after.append(q[joints].copy())
    _check_accelerations(robot, np.array(before), ctl.settings.dt)
    _check_accelerations(robot, np.array(after), ctl.settings.dt)  # the resume starts from rest
    assert np.abs(after[-1] - after[0]).max() > 1e-3  # and the motion goes on
    assert ctl.outcome_counts["hold", "non-finite state"] == 1 and ctl.outcome_counts["full", ""] == 100


def test_solver_failure_holds(robot, box_model):
    ctl = MeshIKController(robot, box_model, IKSettings(), clock=lockstep_clock)
    q0 = half_sitting_configuration(robot, ctl.kin.model)
    ctl.reset(q0)
    n = len(ctl.columns)
    failed = IKResult(np.zeros(n), np.zeros(n), False, "stage 1: primal infeasible", 0.0, (0, 0))
    ctl.solver.solve = lambda *a, **k: failed
    q1, info = ctl.step(q0, 0)
    assert not info.ok and "infeasible" in info.status
    np.testing.assert_array_equal(q1, q0)
    # a non-finite measured state is never passed to the solver
    bad = q0.copy()
    bad[10] = np.nan
    q2, info = ctl.step(bad, 1)
    assert not info.ok and info.status == "non-finite state"
    np.testing.assert_array_equal(q2[np.isfinite(bad)], bad[np.isfinite(bad)])


def test_weights_override_and_arguments(robot, box_model):
    zero = np.zeros_like(box_model.weights)
    for form in ("equality", "inequality"):
        ctl = MeshIKController(robot, box_model, IKSettings(collision_form=form), weights_override=zero,
                               clock=lockstep_clock)
        q0 = half_sitting_configuration(robot, ctl.kin.model)
        ctl.reset(q0)
        results = []
        solve = ctl.solver.solve
        ctl.solver.solve = lambda *a, **k: results.append(solve(*a, **k)) or results[-1]
        q1, info = ctl.step(q0, 10)
        assert info.ok and info.c_cf == 0.0
        assert len(info.active_pairs)  # collision pairs within d_min at half-sitting
        if form == "equality":  # nothing to imitate: the step is the primary's
            np.testing.assert_allclose(results[0].dq, results[0].dq_primary, atol=1e-12)
        else:  # stage 2 keeps the primary (COM, feet) and the collision bounds hold
            J1 = ctl.solver.J1
            np.testing.assert_allclose(J1 @ results[0].dq, J1 @ results[0].dq_primary, atol=1e-7)
            # the collision rows hold as far as stage 1 met them: from standstill the acceleration
            # limits let eq. 17's push-out (half the gap per tick) only start
            G, h = ctl.solver.G, ctl.solver.h
            reached = G @ results[0].dq_primary
            assert info.shortfall_m == pytest.approx(float(np.max(h - reached, initial=0.0)))
            assert 0 < info.shortfall_m < 0.01
            assert np.all(G @ results[0].dq >= np.minimum(h, reached) - 1e-7)
    with pytest.raises(ValueError):
        MeshIKController(robot, box_model, IKSettings(), weights_override=zero[:, :5], clock=lockstep_clock)
    with pytest.raises(ValueError):
        MeshIKController(robot, box_model, IKSettings(), posture="kneeling", clock=lockstep_clock)
    fresh = MeshIKController(robot, box_model, IKSettings(), clock=lockstep_clock)
    with pytest.raises(RuntimeError):
        fresh.step(q0, 0)
    fresh.reset(q0)
    with pytest.raises(ValueError):
        fresh.step(q0, 0, np.zeros((3, 3)))  # the box has 8 corners
    _, info = fresh.step(q0, 10**6)  # frames past the end stay on the last one
    assert info.frame == box_model.n_frames - 1


def _obstacle_distance(robot, obstacle, qs, bodies=("R_HAND", "R_ELBOW_P_LINK")):
    """Per configuration, the smallest surface distance of the bodies' capsules to the box, m
    (an independent kinematics and task instance; its distances are checked against a
    brute-force sampling in tests/test_environment_collision.py)."""
    from controller.tasks import EnvironmentCollisionTask

    kin = RobotKinematics(robot, [])
    task = EnvironmentCollisionTask(kin, robot.cylinders, [obstacle], 0.5, 0.03, bodies=bodies, influence=10.0)
    out = []
    for q in qs:
        kin.update(q, jacobians=False)
        out.append(float(task.compute_distances(kin).min()))
    return np.array(out)


def test_a_box_obstacle_stops_the_hand_at_the_margin(robot, box_model, standing_mesh_run):
    """The mesh pulls the right hand forward and up through a box obstacle placed on its path;
    with the obstacle known the hand stops in the d_min band and never enters it, while
    balance, feet and limits hold. Without obstacles the run is exactly the plain one."""
    from controller.tasks import BoxObstacle

    _, (free_qs, _) = standing_mesh_run
    kin = RobotKinematics(robot, [])
    wrist = kin.model.getFrameId("R_WRIST_R_LINK")
    path = []
    for q in free_qs:
        kin.update(q, jacobians=False)
        path.append(kin.frame_placement(wrist).translation.copy())
    path = np.array(path)
    assert np.linalg.norm(path[-1] - path[0]) > 0.15  # the hand does travel
    obstacle = BoxObstacle(path[-30], np.array([0.04, 0.05, 0.04]))
    free = _obstacle_distance(robot, obstacle, free_qs)
    assert free[0] > 0.1 and free.min() < -0.02  # unaware of it, the hand goes 2 cm+ into the box

    settings = IKSettings()
    ctl = MeshIKController(robot, box_model, settings, obstacles=[obstacle], clock=lockstep_clock)
    assert ctl.environment is not None and ctl.solver.n_ineq == ctl.collision.dim + ctl.environment.dim
    qs, infos = _run(ctl, free_qs[0], TICKS)
    assert all(info.ok for info in infos), {info.status for info in infos}
    d = _obstacle_distance(robot, obstacle, qs)
    assert d.min() > 0.0  # never touches the box
    assert d.min() < settings.d_min_environment  # pulled into the margin band: the obstacle stops it
    assert any(info.obstacle_active_pairs for info in infos)
    feet0 = _feet_points(kin, qs[0])
    assert max(np.linalg.norm(_feet_points(kin, q) - feet0, axis=1).max() for q in qs) < 1e-3
    _check_limits(robot, kin, qs, settings.dt)

    # no obstacles (None or empty) = the plain controller, to the bit
    ctl_none = MeshIKController(robot, box_model, settings, obstacles=[], clock=lockstep_clock)
    assert ctl_none.environment is None
    qs_none, infos_none = _run(ctl_none, free_qs[0], 50)
    np.testing.assert_array_equal(qs_none, free_qs[:51])
    assert all(info.obstacle_active_pairs == () and info.min_obstacle_distance_m == np.inf for info in infos_none)


def test_the_object_guard_lets_the_hands_touch_a_free_box_but_not_enter_it(robot, box_model):
    """With ``guard_object`` and ``object_free=True`` the hands' capsules stop at the box (a
    still box at its demonstrated start); without the guard the reach takes them into it.
    Held (``object_free=False``) the guard has no rows: the run is the plain one, to the bit."""
    from controller.tasks.environment_collision_task import (
        HAND_KEYPOINTS,
        EnvironmentCollisionTask,
        box_from_corners,
        keypoint_bodies,
    )

    corners = box_model.object_trajectory[0]
    box = box_from_corners(corners)
    ticks = 560  # past the demonstrated grasp (both palms on the box)
    kin = RobotKinematics(robot, [])
    probe = EnvironmentCollisionTask(kin, robot.cylinders, [box], 0.0, 0.0, bodies=keypoint_bodies(robot, HAND_KEYPOINTS))

    def run(guard, free):
        ctl = MeshIKController(robot, box_model, IKSettings(), guard_object=guard, clock=lockstep_clock)
        q = half_sitting_configuration(robot, ctl.kin.model)
        ctl.reset(q)
        qs, infos = [q], []
        for t in range(ticks):
            q, info = ctl.step(q, t, corners, object_free=free)
            qs.append(q)
            infos.append(info)
        d = []
        for x in qs:
            kin.update(x, jacobians=False)
            d.append(float(probe.compute_distances(kin).min()))
        return np.array(qs), infos, np.array(d)

    plain_qs, _, plain_d = run(False, True)
    guarded_qs, infos, guarded_d = run(True, True)
    assert plain_d[0] > 0.1 and plain_d.min() < -0.01  # unguarded, a hand goes 1 cm+ into the box
    assert all(info.ok for info in infos)
    # guarded: a few millimetres at most (one row per hand follows its closest capsule, and a
    # tick is linearised), against centimetres unguarded
    assert guarded_d.min() > -5e-3
    assert guarded_d.min() < 0.01  # and the hands do reach it
    _check_limits(robot, kin, guarded_qs, IKSettings().dt)
    held_qs, _, _ = run(True, False)
    np.testing.assert_array_equal(held_qs, plain_qs)


def test_box_from_corners_recovers_a_turned_box():
    from controller.tasks.environment_collision_task import box_from_corners
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_euler("zyx", [30, -10, 5], degrees=True).as_matrix()
    half = np.array([0.1, 0.15, 0.05])
    centre = np.array([0.3, -0.2, 0.8])
    signs = np.array([[1 if k & 1 else -1, 1 if k & 2 else -1, 1 if k & 4 else -1] for k in range(8)])
    corners = centre + (signs * half) @ rot.T
    box = box_from_corners(corners + np.random.default_rng(0).normal(0, 1e-4, corners.shape))
    np.testing.assert_allclose(box.centre, centre, atol=2e-4)
    np.testing.assert_allclose(box.half_extents, half, atol=2e-4)
    np.testing.assert_allclose(box.rotation, rot, atol=2e-3)
    with pytest.raises(ValueError):
        box_from_corners(corners[:7])
    # Mirrored corners (a left-handed frame) are the same box: every corner is one of its corners.
    mirrored = box_from_corners(corners * [1.0, 1.0, -1.0])
    assert np.linalg.det(mirrored.rotation) == pytest.approx(1.0)
    rebuilt = mirrored.centre + (signs * mirrored.half_extents) @ mirrored.rotation.T
    gaps = np.linalg.norm(rebuilt[:, None] - (corners * [1.0, 1.0, -1.0])[None], axis=2).min(axis=1)
    assert gaps.max() < 1e-9


@pytest.mark.parametrize("robot_name", ["hrp4", "jvrc1"])
def test_guard_and_environment_bodies_are_the_robots_own_hands_and_forearms(robot_name):
    from controller.tasks.environment_collision_task import FOREARM_KEYPOINTS, HAND_KEYPOINTS, keypoint_bodies

    robot = load_robot(robot_name)
    hands = keypoint_bodies(robot, HAND_KEYPOINTS)
    forearms = keypoint_bodies(robot, FOREARM_KEYPOINTS)
    assert len(hands) == 2 and len(forearms) == 2 and not set(hands) & set(forearms)
    bodies = {c.body or c.link for c in robot.cylinders}
    assert set(hands) | set(forearms) <= bodies


def test_the_settle_blends_from_the_start_postures_own_mesh_to_the_first_frames(robot, box_model):
    from controller.whole_body import settle_fraction
    from motionmesh.distance_mesh import edge_lengths

    ramp = [settle_fraction(t, 1.0) for t in np.linspace(0.0, 1.0, 101)]
    assert ramp[0] == 0.0 and ramp[-1] == 1.0 and np.all(np.diff(ramp) >= 0)
    assert ramp[1] < 1e-4 and 1.0 - ramp[-2] < 1e-4  # starts and ends at rest (minimum jerk)
    assert settle_fraction(2.0, 1.0) == settle_fraction(0.3, 0.0) == 1.0

    ctl = MeshIKController(robot, box_model, IKSettings(), clock=lockstep_clock)
    q0 = half_sitting_configuration(robot, ctl.kin.model)
    objects = box_model.object_trajectory[0]
    ctl.reset(q0)
    ctl.step(q0, 0, objects, settle=0.0)
    ctl.kin.update(q0)
    own = edge_lengths(np.vstack([ctl.kin.point_positions(), objects]), box_model.edges)
    np.testing.assert_allclose(ctl.mesh.prototype, own, atol=1e-12)  # settle 0: the posture's own mesh
    ctl.step(q0, 0, objects, settle=0.25)
    np.testing.assert_allclose(ctl.mesh.prototype, 0.75 * own + 0.25 * box_model.prototype[0], atol=1e-12)

    def travel(settle):
        """How far the joints went over the first 0.2 s (rad, summed)."""
        ctl.reset(q0)
        q = q0.copy()
        for tick in range(40):
            q, _ = ctl.step(q, 0, objects, settle=settle(tick))
        return float(np.abs(ctl.kin.joint_angles(q) - ctl.kin.joint_angles(q0)).sum())

    # aiming at the first frame at once throws the joints there; the ramp has barely begun
    ramped, at_once = travel(lambda tick: settle_fraction(tick * 0.005, 1.0)), travel(lambda tick: 1.0)
    assert ramped < 0.3 * at_once, (ramped, at_once)
