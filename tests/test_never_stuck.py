"""The controller never freezes (issue: every case that froze or could): each case is built on
the real HRP-4 controller with the real solver; in each it makes progress or holds with a
reason, and goes on once the state allows."""

import dataclasses

import numpy as np
import pytest

from controller.settings import IKSettings
from controller.solve_ik import lockstep_clock
from controller.whole_body import JointIKController, MeshIKController
from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import Cylinder, half_sitting_configuration




def _run(ctl, q, frames):
    infos = []
    for t in frames:
        q, info = ctl.step(q, t)
        infos.append(info)
    return q, infos


def _crossing_capsules(robot):
    """Two capsules, on the two wrists, whose axes cross at half-sitting (world x and y axes
    through the point between the hands): their closest points coincide and define no normal."""
    kin = RobotKinematics(robot, ())
    q = half_sitting_configuration(robot, kin.model)
    kin.update(q, jacobians=False)
    links = ("L_WRIST_R_LINK", "R_WRIST_R_LINK")
    poses = [kin.frame_placement(kin.model.getFrameId(link)) for link in links]
    centre = 0.5 * (poses[0].translation + poses[1].translation)
    capsules = []
    for link, pose, axis in zip(links, poses, np.eye(3)[:2]):
        ends = [pose.rotation.T @ (centre + sign * 0.05 * axis - pose.translation) for sign in (-1, 1)]
        capsules.append(Cylinder(link, ends[0], ends[1], 0.02, body=link))
    return dataclasses.replace(robot, cylinders=tuple(capsules), collision_pairs=((0, 1),), contact_pairs=()), q


def test_capsules_whose_axes_cross_are_pushed_apart(robot, box_model):
    crossed, q = _crossing_capsules(robot)
    ctl = MeshIKController(crossed, box_model, IKSettings(), clock=lockstep_clock)
    ctl.reset(q)
    q, infos = _run(ctl, q, range(60))
    gaps = np.array([info.min_distance_m for info in infos])
    assert gaps[0] == pytest.approx(-0.04, abs=1e-6)  # axes crossing: two radii deep
    assert all(info.outcome == "full" for info in infos), {info.status for info in infos}
    # the crossing pair's row has a normal from the first tick: it already moves them apart by
    # millimetres (a zero row would leave its push-out, K_ca (d_min - d), wholly unmet and
    # only the other tasks' motion would change the gap, by ~0.05 mm)
    push_out = ctl.settings.k_ca * (ctl.settings.d_min - gaps[0])
    assert infos[0].shortfall_m < push_out - 1e-3
    assert gaps[1] > gaps[0] + 1e-3
    # out of the intersection in a few ticks (the acceleration ramp first), then beyond d_min
    assert gaps[5] > gaps[0] + 0.02
    assert gaps[-1] >= ctl.settings.d_min - 1e-3
    assert infos[0].shortfall_m > 0 and infos[-1].shortfall_m == 0.0


def test_a_row_without_a_normal_from_coal_still_pushes_out(robot, box_model):
    """Coal returned a normal in every case we built (deep inside, touching, a corner), so the
    test takes it away after the distance query, as a degenerate GJK answer would."""
    ctl = MeshIKController(robot, box_model, IKSettings(), clock=lockstep_clock, obstacles=[])
    q = half_sitting_configuration(robot, ctl.kin.model)
    ctl.kin.update(q, jacobians=False)
    hand = ctl.kin.frame_placement(ctl.kin.model.getFrameId("R_WRIST_R_LINK")).translation
    table = ((hand[0] + 0.1, hand[1], hand[2] - 0.25), (0.15, 0.15, 0.25))  # the hand 8 cm deep in it
    ctl = MeshIKController(robot, box_model, IKSettings(), clock=lockstep_clock, obstacles=[table])
    env = ctl.environment
    measure = env._measure

    def measure_without_normals(kin):
        measure(kin)
        env.normals[:] = 0.0

    env._measure = measure_without_normals
    ctl.reset(q)
    q, infos = _run(ctl, q, range(80))
    depth = np.array([info.min_obstacle_distance_m for info in infos])
    assert depth[0] < -0.05
    assert all(info.ok for info in infos), {info.status for info in infos}
    assert depth[-1] > depth[0] + 0.04  # out along the fallback normal (box centre -> hand)


def test_a_reference_beyond_the_joint_limits_settles_at_the_limit(robot, box_model):
    """The joint baseline asks for a knee 0.3 rad beyond its upper limit: the knee goes to the
    limit, stays there, and the controller never holds."""
    model = dataclasses.replace(box_model)
    baseline = dataclasses.replace(model.joint_baseline, prototype=model.joint_baseline.prototype.copy())
    column = baseline.joint_names.index("R_ELBOW_P")
    joint = robot.joint_names.index("R_ELBOW_P")
    baseline.prototype[:, column] = robot.upper[joint] + 0.3
    model = dataclasses.replace(model, joint_baseline=baseline)
    ctl = JointIKController(robot, model, IKSettings(), clock=lockstep_clock)
    q = half_sitting_configuration(robot, ctl.kin.model)
    ctl.reset(q)
    angles = []
    for t in range(300):
        q, info = ctl.step(q, t)
        assert info.ok, info.status
        angles.append(q[ctl.kin.joint_q_index[joint]])
    angles = np.array(angles)
    assert angles.max() <= robot.upper[joint] + 1e-9
    assert angles[-1] == pytest.approx(robot.upper[joint], abs=1e-3)


def test_a_solver_that_fails_holds_with_its_reason_and_the_controller_goes_on(robot, box_model):
    """The real DAQP workspace at an iteration cap it cannot meet: stage 1 fails, the robot is
    held with DAQP's own reason; with the cap back, the next tick moves again."""
    ctl = MeshIKController(robot, box_model, IKSettings(), clock=lockstep_clock)
    q = half_sitting_configuration(robot, ctl.kin.model)
    ctl.reset(q)
    q, infos = _run(ctl, q, range(20))
    assert all(info.outcome == "full" for info in infos)
    ctl.solver.backend.set_iteration_cap(1)
    held_q, held = ctl.step(q, 20)
    assert held.outcome == "hold" and not held.ok
    assert held.reason == "stage 1: iteration cap" and "daqp exit flag -4" in held.status
    np.testing.assert_array_equal(held_q, q)
    ctl.solver.backend.set_iteration_cap(IKSettings().daqp_max_iter)
    moved_q, info = ctl.step(held_q, 21)
    assert info.outcome == "full", info.status
    assert np.abs(moved_q - held_q).max() > 0
    assert ctl.outcome_counts["hold", "stage 1: iteration cap"] == 1


def test_stage_2_on_the_primarys_rows_equals_the_null_space_form_and_falls_back_to_it(robot, box_model):
    """Stage 2 keeps J_1 dq = J_1 dq_1* as equality rows (COM rows and the soles' frame
    Jacobians) instead of a null-space basis: the same steps; and where that solve fails (here:
    the real DAQP workspace capped at one iteration) the tick takes the basis and stays full."""
    def run(ctl, ticks=120):
        q = half_sitting_configuration(robot, ctl.kin.model)
        ctl.reset(q)
        qs = []
        for t in range(ticks):
            q, info = ctl.step(q, t)
            assert info.outcome == "full", info.status
            qs.append(q.copy())
        return np.array(qs)

    def counting_bases(ctl):
        calls = []
        compute = ctl.solver._null_space_basis
        ctl.solver._null_space_basis = lambda: calls.append(1) or compute()
        return calls

    rows = MeshIKController(robot, box_model, IKSettings(), clock=lockstep_clock)
    assert rows.solver.primary_rows.shape == (14, rows.kin.nv)  # COM 2 + two soles x 6
    rows_bases = counting_bases(rows)
    basis = MeshIKController(robot, box_model, IKSettings(), clock=lockstep_clock)
    basis.solver.primary_rows = None
    reference = run(basis)
    np.testing.assert_allclose(run(rows), reference, atol=1e-6)
    assert rows_bases == []  # no tick needed the basis
    capped = MeshIKController(robot, box_model, IKSettings(), clock=lockstep_clock)
    run(capped, 1)  # sets the rows workspace up
    capped.solver.backend._rows_model.settings = {"iter_limit": 1}
    capped_bases = counting_bases(capped)
    np.testing.assert_allclose(run(capped), reference, atol=1e-6)
    assert len(capped_bases) > 100  # the rows' solve failed and the basis took over
