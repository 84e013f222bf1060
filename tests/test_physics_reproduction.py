"""The box task reproduced in PyBullet (paper sec. III): the robot itself carries the box.

End-to-end runs: 3 generated box demonstrations, a model learned with 8 HMM states, and the
reproduction with physics on (``Scene.reproduction_box``: the sponge-padded, slightly
shallower box of the paper's real experiment), the box as demonstrated and 8 cm farther to
the right, where the right hand reaches it well before the left (the object guard keeps
that hand from pushing it). The box is a real body: it must leave the table only while the
grasp assist holds it (both palms touching), be lifted, and end on the table's other side;
the robot must stay up and inside its joint limits.
"""

import numpy as np
import pybullet as p
import pytest

from learning import pipeline
from learning.demos.generate import generate_demonstrations
from learning.settings import load_learn_settings
from motionmesh.model_artifact import load_model
from motionmesh.app import reproduce as rp


@pytest.fixture(scope="module")
def box_model(tmp_path_factory):
    files = generate_demonstrations("box", tmp_path_factory.mktemp("demos"), count=3, seed=0)
    out = tmp_path_factory.mktemp("model") / "box.mmm"
    pipeline.learn_to_file(out, files, "box", "hrp4", load_learn_settings(n_states=8))
    return load_model(out)


@pytest.fixture(scope="module", params=[(0.0, 0.0, 0.0), (0.0, -0.08, 0.0)],
                ids=["as-demonstrated", "moved-8cm-right"])
def physics_run(box_model, request):
    """(metrics, per-tick trace of the simulated box and the grasp) of one physics run."""
    trace = []

    def factory(robot, model, settings):
        backend = rp.pybullet_backend_factory(robot, model, settings)
        inst, step = backend.scene_instance, backend.step

        def traced_step():
            step()
            pos, _ = p.getBasePositionAndOrientation(inst.box_body, physicsClientId=backend.client_id)
            on_table = any(p.getContactPoints(inst.box_body, t, physicsClientId=backend.client_id)
                           for t in inst.table_bodies)
            trace.append((np.array(pos), inst.grasp.engaged, on_table, inst.grasp.engagements))

        backend.step = traced_step
        return backend

    settings = rp.ReproductionSettings(physics=True, object_offset=request.param)
    rec, reference = rp.run_with_reference(box_model, settings, backend_factory=factory)
    return rp.metrics(box_model, rec, reference), rec, trace


def test_the_robot_carries_the_box_to_the_other_side(physics_run):
    result, rec, trace = physics_run
    box = np.array([t[0] for t in trace])
    engaged = np.array([t[1] for t in trace])
    on_table = np.array([t[2] for t in trace])
    start, end = box[0], box[-1]
    # From the right side of the table (y < 0) to its left side, more than 0.2 m.
    assert start[1] < -0.1 and end[1] > 0.05
    assert end[1] - start[1] > 0.2
    # Lifted off the table while carried, and back on it (resting, level) at the end.
    assert box[:, 2].max() - start[2] > 0.08
    assert not on_table.all() and on_table[-1]
    assert abs(end[2] - start[2]) < 0.01
    # Honest: the box only left the table while the grasp held it (a few ticks of slack for
    # the box settling after the release), it was grasped and let go again.
    lifted = box[:, 2] > start[2] + 0.01
    held_recently = np.convolve(engaged, np.ones(20), mode="full")[: len(engaged)] > 0
    assert np.all(held_recently[lifted])
    assert trace[-1][3] >= 1 and not engaged[-1]
    # The recorded object points are the simulated box's corners (the metrics score them).
    n_robot = rec.points.shape[1] - 8
    np.testing.assert_allclose(rec.points[-1, n_robot:].mean(axis=0), end, atol=1e-6)
    # metrics.json's task, as up's summary has it, from the same measured box
    task = result["task"]
    assert task["object_lifted_m"] == pytest.approx(box[:, 2].max() - start[2], abs=0.01)
    assert task["object_dropped"] is False and task["object_final_error_m"] < 0.1


def test_the_robot_stays_up_and_inside_its_limits(physics_run):
    result, _, _ = physics_run
    assert result["fell"] is False
    assert result["com_margin_min"] > 0.03
    assert result["limit_violations"] == 0
    assert result["self_collisions"] == 0
    assert result["feet_drift_max"] < 0.02
    # The paper's criterion for the mesh method is 3 cm on the demonstrated box. This box is
    # 0.16 m deep instead of 0.20 (Scene.reproduction_box): each corner sits 2 cm nearer the
    # box's centre than the one the prototype was learned on, which moves any hand-corner
    # distance by at most 2 cm (triangle inequality). So 3 + 2 cm.
    assert result["hand_object_error_mean"] < 0.03 + 0.02


def test_the_commands_are_recorded_apart_from_what_the_robot_measured(physics_run, robot):
    """In physics the measured joints lag their targets; the targets the IK sent stay within the
    speed limits it bounds them by (so a measured overshoot is the physics')."""
    _, rec, _ = physics_run
    assert rec.commanded.shape == rec.joint_angles.shape
    assert np.abs(rec.commanded - rec.joint_angles).max() > 1e-4  # not the measured joints again
    speed = np.abs(np.diff(rec.commanded, axis=0)) / rec.ik_settings.dt
    assert np.all(speed <= robot.velocity_limit * (1 + 1e-6))


def test_sponge_grasp_needs_both_palms_and_a_squeeze_carries_and_lets_go():
    """The sponge hold on stand-in palms (spheres moved by constraints): engages only with both
    palms touching, holds nothing until they squeeze (the pads' friction is bounded by their
    squeeze), carries the box while they do, lets it go as they open, and never pulls it."""
    from robot_bridge.scene import GraspAssist

    cid = p.connect(p.DIRECT)
    kw = dict(physicsClientId=cid)
    try:
        p.setGravity(0, 0, -9.81, **kw)
        p.setTimeStep(0.005, **kw)
        table = p.createMultiBody(0, p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.3, 0.5, 0.02], **kw),
                                  basePosition=[0.4, 0, 0.58], **kw)
        box = p.createMultiBody(0.5, p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.08, 0.10, 0.10], **kw),
                                basePosition=[0.4, 0, 0.70], **kw)
        sphere = p.createCollisionShape(p.GEOM_SPHERE, radius=0.03, **kw)
        palms, holds = [], []
        for y in (0.3, -0.3):
            palms.append(p.createMultiBody(0.3, sphere, basePosition=[0.4, y, 0.72], **kw))
            holds.append(p.createConstraint(palms[-1], -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                                            [0.4, y, 0.72], **kw))
        grasp = GraspAssist(cid, box, [[(palms[0], -1)], [(palms[1], -1)]], mode="sponge", max_force_n=30.0)

        def run(n, left, right):
            for k in range(1, n + 1):
                for c, (start, end) in zip(holds, (left, right)):
                    pos = np.asarray(start) + (np.asarray(end) - start) * k / n
                    p.changeConstraint(c, jointChildPivot=pos.tolist(), maxForce=500, **kw)
                grasp.before_step()
                p.stepSimulation(**kw)
                grasp.update()

        def box_position():
            return np.array(p.getBasePositionAndOrientation(box, **kw)[0])

        run(100, ([0.4, 0.3, 0.72], [0.4, 0.13, 0.72]), ([0.4, -0.3, 0.72], [0.4, -0.3, 0.72]))
        assert not grasp.engaged  # one palm on the box is not a grasp
        run(100, ([0.4, 0.13, 0.72], [0.4, 0.13, 0.72]), ([0.4, -0.3, 0.72], [0.4, -0.13, 0.72]))
        assert grasp.engaged and grasp.engagements == 1
        z0 = box_position()[2]
        # touching is not squeezing: eased back to where the grasp began (the second palm engaged
        # 1 cm out and pressed on), palms rising 4 cm slide up the pads and the box stays put
        run(20, ([0.4, 0.13, 0.72], [0.4, 0.135, 0.72]), ([0.4, -0.13, 0.72], [0.4, -0.135, 0.72]))
        assert grasp.engaged and max(grasp.squeeze_n) < 1.0
        run(60, ([0.4, 0.135, 0.72], [0.4, 0.135, 0.76]), ([0.4, -0.135, 0.72], [0.4, -0.135, 0.76]))
        assert grasp.engaged and box_position()[2] == pytest.approx(z0, abs=0.005)
        # pressed 1.5 cm into its pads (9 N each, friction 1: 18 N of grip for the 4.9 N box), it is carried
        run(40, ([0.4, 0.135, 0.76], [0.4, 0.115, 0.76]), ([0.4, -0.135, 0.76], [0.4, -0.115, 0.76]))
        run(200, ([0.4, 0.115, 0.76], [0.4, 0.315, 0.91]), ([0.4, -0.115, 0.76], [0.4, 0.085, 0.91]))
        pos = box_position()
        assert grasp.engaged and pos[2] - z0 == pytest.approx(0.15, abs=0.015) and pos[1] == pytest.approx(0.2, abs=0.01)
        assert min(grasp.squeeze_n) > 5.0
        # opening the grip lets go before the palms are clear of the box: nothing holds it up
        run(20, ([0.4, 0.315, 0.91], [0.4, 0.34, 0.91]), ([0.4, 0.085, 0.91], [0.4, 0.06, 0.91]))
        run(20, ([0.4, 0.34, 0.91], [0.4, 0.34, 0.91]), ([0.4, 0.06, 0.91], [0.4, 0.06, 0.91]))
        assert max(grasp.squeeze_n) == 0.0 and box_position()[2] < pos[2] - 0.02
        run(50, ([0.4, 0.34, 0.91], [0.4, 0.40, 0.91]), ([0.4, 0.06, 0.91], [0.4, 0.06, 0.91]))
        assert not grasp.engaged  # the left palm left: the box falls back onto the table
        for _ in range(200):
            p.stepSimulation(**kw)
            grasp.update()
        assert p.getContactPoints(box, table, **kw)
        assert box_position()[2] == pytest.approx(z0, abs=0.01)
    finally:
        p.disconnect(cid)
