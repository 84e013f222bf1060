"""The controller service's core without the wire: a motion's phases on the robot's clock,
control requests, holds with their reasons, models swapped at a tick boundary."""

from dataclasses import replace

import numpy as np
import pytest

from controller.core import ControllerConfig, ControllerCore
from controller.solve_ik import lockstep_clock
from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import half_sitting_configuration
from motionmesh.wire import StateMessage
from robot_bridge.scene import BOX_CORNER_OFFSETS, box_pose_from_corners

PERIOD = 0.005


def _meta(robot, with_box=True):
    return {"robot": robot.name, "joint_names": list(robot.joint_names),
            "objects": [{"name": "box", "points": BOX_CORNER_OFFSETS.tolist()}] if with_box else []}


class Robot:
    """States of a robot standing in half-sitting, its clock at ``rate_hz``, the box where the
    model's first frame has it (the core integrates its own reference: nothing needs to move)."""

    def __init__(self, robot, model, rate_hz=200.0):
        kin = RobotKinematics(robot, ())
        q = half_sitting_configuration(robot, kin.model)
        self.base, self.quat, self.joints = q[:3], q[3:7], kin.joint_angles(q)
        centre, quat = box_pose_from_corners(model.object_trajectory[0], level=False)
        self.box = np.concatenate([centre, quat])[None]
        self.seq, self.dt = 0, 1.0 / rate_hz

    def state(self, joints=None) -> StateMessage:
        state = StateMessage(self.seq, self.seq * self.dt, self.joints if joints is None else joints,
                             np.zeros(len(self.joints)), self.base, self.quat, self.box, False)
        self.seq += 1
        return state


@pytest.fixture()
def core(robot, box_model):
    core = ControllerCore(ControllerConfig(settle_s=0.1), clock=lockstep_clock)
    core.configure(_meta(robot))
    core.activate()
    return core


def test_without_a_model_it_holds_the_measured_posture_and_says_why(core, robot, box_model):
    states = Robot(robot, box_model)
    first = states.state()
    command, record = core.tick(first)
    assert command.seq == first.seq and command.hold and record.reason == "no model"
    np.testing.assert_array_equal(command.joint_positions, first.joint_positions)
    assert core.request("start") == {"ok": False, "error": "no model yet: the controller holds until one is published"}
    core.offer(box_model)
    command, record = core.tick(states.state())
    assert command.hold and record.reason == "not started" and command.model_id == box_model.model_id


def test_start_pause_resume_follow_the_robots_clock(core, robot, box_model):
    states = Robot(robot, box_model)
    core.offer(box_model)
    core.tick(states.state())
    assert core.request("pause")["ok"] is False  # nothing runs yet
    assert core.request("dance")["ok"] is False
    assert core.request("start")["ok"]
    frames, reasons = [], []
    for _ in range(60):
        command, record = core.tick(states.state())
        frames.append(record.frame)
        reasons.append(record.reason)
    assert record.outcome == "full" and not command.hold and core.phase == "running"
    assert reasons[0] == "starting" and reasons[1] == ""  # the start's tick only resets
    # the start's tick is the motion's time 0; 0.1 s settle at frame 0, then a 200 Hz frame per 5 ms state
    assert max(frames[:21]) < 1e-9 and frames[21] == pytest.approx(1.0) and frames[-1] == pytest.approx(39.0)
    assert core.request("pause")["ok"]
    held, _ = core.tick(states.state())
    for _ in range(10):
        command, record = core.tick(states.state())
        np.testing.assert_array_equal(command.joint_positions, held.joint_positions)
    assert record.reason == "paused" and command.hold
    assert core.request("resume")["ok"]
    _, record = core.tick(states.state())
    assert record.frame == pytest.approx(40.0)  # the motion's time stood still while paused


def test_a_robot_at_another_rate_steps_the_models_frames_by_its_time(core, robot, box_model):
    states = Robot(robot, box_model, rate_hz=100.0)
    core.offer(box_model)
    core.tick(states.state())
    core.request("start")
    frames = [core.tick(states.state())[1].frame for _ in range(30)]
    assert frames[-1] - frames[-2] == pytest.approx(2.0)  # two 200 Hz frames per 100 Hz state


def test_a_state_that_is_not_finite_is_held(core, robot, box_model):
    states = Robot(robot, box_model)
    core.offer(box_model)
    core.tick(states.state())
    core.request("start")
    good, _ = core.tick(states.state())
    bad = states.joints.copy()
    bad[3] = np.nan
    command, record = core.tick(states.state(bad))
    assert command.hold and record.reason == "non-finite state"
    np.testing.assert_array_equal(command.joint_positions, good.joint_positions)


def _stretched(model, factor):
    """The same task and edges, ``factor`` times as long (frames repeated by index)."""
    n = int(round(model.n_frames * factor))
    index = np.minimum((np.arange(n) / factor).astype(int), model.n_frames - 1)
    baseline = model.joint_baseline
    if baseline is not None:
        baseline = replace(baseline, prototype=baseline.prototype[index], variance=baseline.variance[index])
    return replace(model, times_s=np.arange(n) / model.rate_hz, prototype=model.prototype[index],
                   variance=model.variance[index], weights=model.weights[index] * 0.9, joint_baseline=baseline,
                   object_trajectory=model.object_trajectory[index])


def test_a_model_of_the_same_task_and_edges_continues_at_the_same_phase(core, robot, box_model):
    states = Robot(robot, box_model)
    core.offer(box_model)
    core.tick(states.state())
    core.request("start")
    for _ in range(120):
        _, before = core.tick(states.state())
    slower = _stretched(box_model, 2.0)
    core.offer(slower)
    command, after = core.tick(states.state())
    assert command.model_id == slower.model_id and after.outcome == "full"
    # 99 frames into the motion, the next tick's phase is frame 100 of 200 Hz: frame 200 of the
    # twice-as-long model
    assert before.frame == pytest.approx(99.0) and after.frame == pytest.approx(200.0)


def test_a_model_of_other_edges_waits_for_the_next_start(core, robot, box_model):
    states = Robot(robot, box_model)
    core.offer(box_model)
    core.tick(states.state())
    core.request("start")
    for _ in range(40):
        core.tick(states.state())
    keep = np.ones(box_model.n_edges, dtype=bool)
    keep[:10] = False
    other = replace(box_model, edges=box_model.edges[keep], edge_fixed=box_model.edge_fixed[keep],
                    prototype=box_model.prototype[:, keep], variance=box_model.variance[:, keep],
                    weights=box_model.weights[:, keep],
                    hmm=replace(box_model.hmm, means=box_model.hmm.means[:, keep], covars=box_model.hmm.covars[:, keep],
                                cross_covars=box_model.hmm.cross_covars[:, keep]))
    core.offer(other)
    command, _ = core.tick(states.state())
    assert command.model_id == box_model.model_id  # the running motion keeps its model
    core.request("restart")
    command, record = core.tick(states.state())
    assert command.model_id == other.model_id and record.frame == 0.0


def _core_with_model(robot, model, **config) -> ControllerCore:
    """A configured, active core with ``model`` offered (``config``: ControllerConfig fields)."""
    core = ControllerCore(ControllerConfig(**config), clock=lockstep_clock)
    core.configure(_meta(robot))
    core.activate()
    core.offer(model)
    return core


def test_a_controller_that_starts_late_joins_the_motion_at_the_robots_time(robot, box_model):
    core = _core_with_model(robot, box_model, settle_s=0.1, start_at_s=0.5, rejoin="clock")
    states = Robot(robot, box_model)
    states.seq = 200  # the robot's clock reads 1.0 s when this controller first sees it
    _, record = core.tick(states.state())
    assert core.phase == "running" and record.frame == pytest.approx((1.0 - 0.5 - 0.1) * 200)
    # it ramps from the measured posture onto the running frames: its first step aims at the
    # standing posture's own mesh, not at the frame's
    from motionmesh.distance_mesh import edge_lengths

    _, record = core.tick(states.state())
    kin = core.controller.kin
    kin.update(kin.configuration(states.base, states.quat, states.joints))
    mesh = core.controller.mesh
    corners = mesh._points[mesh.n_robot_points:]  # the box corners this tick saw
    own = edge_lengths(np.vstack([kin.point_positions(), corners]), box_model.edges)
    frame = box_model.prototype[int(record.frame)]
    gap_to_own = np.abs(mesh.prototype - own).max()
    assert gap_to_own < 1e-3 < np.abs(frame - own).max()


def test_a_bridge_whose_joints_differ_is_refused(robot):
    core = ControllerCore()
    meta = _meta(robot)
    meta["joint_names"] = meta["joint_names"][::-1]
    with pytest.raises(Exception, match="not hrp4's 34 in its description's order"):
        core.configure(meta)


def test_a_lockstep_robots_ticks_are_budgeted_by_its_clock_not_the_machines_load(robot, box_model):
    """A robot whose clock waits for each command (the meta's ``lockstep``) gets every tick's
    whole solve however slow the machine: a wall-clock budget there would only let the load
    change the run (a descheduled tick fell back to stage 1 and moved a lockstep box run)."""
    def crawling_machine(ticks=iter(range(10**9))):  # 10 ms pass between any two looks
        return next(ticks) * 0.010

    outcomes = {}
    for lockstep in (False, True):
        core = ControllerCore(ControllerConfig(settle_s=0.1, start_at_s=0.0), clock=crawling_machine)
        core.configure({**_meta(robot), "lockstep": lockstep})
        core.activate()
        core.offer(box_model)
        states = Robot(robot, box_model)
        outcomes[lockstep] = [core.tick(states.state())[1].outcome for _ in range(40)][1:]
    assert set(outcomes[True]) == {"full"}
    assert "full" not in outcomes[False]  # the same ticks on the machine's clock: all cut short


def test_a_meta_whose_lockstep_is_not_a_flag_is_refused(robot):
    with pytest.raises(Exception, match="lockstep of 'yes', not true or false"):
        ControllerCore().configure({**_meta(robot), "lockstep": "yes"})


def _run(config, robot, box_model, ticks=40):
    """The joint targets of ``ticks`` running ticks of a core with ``config``, and its records."""
    core = ControllerCore(config, clock=lockstep_clock)
    core.configure(_meta(robot))
    core.activate()
    states = Robot(robot, box_model)
    core.offer(box_model)
    core.tick(states.state())
    core.request("start")
    out = [core.tick(states.state()) for _ in range(ticks)]
    return core, np.array([c.joint_positions for c, _ in out]), [r for _, r in out]


def test_every_option_of_the_method_runs_in_the_core_and_changes_what_it_commands(robot, box_model):
    from controller.whole_body import JointIKController, MeshIKController

    base = ControllerConfig(settle_s=0.05)
    core, mesh, records = _run(base, robot, box_model)
    assert type(core.controller) is MeshIKController and core.controller.edges_in_cost == 438  # the free edges
    assert all(r.d_man != r.d_man for r in records)  # no manipulability: no D_man
    core, joint, _ = _run(replace(base, method="joint"), robot, box_model)
    assert type(core.controller) is JointIKController
    assert np.abs(joint - mesh).max() > 1e-3
    core, weighted, records = _run(replace(base, manipulability=True), robot, box_model)
    d_man = [r.d_man for r in records if r.outcome == "full"]
    assert len(d_man) > 30 and all(0.01 < d < 1.0 for d in d_man)  # m/s per rad/s (~0.1-0.2 on HRP-4)
    assert np.abs(weighted - mesh).max() > 1e-4
    core, sparse, _ = _run(replace(base, edges_fraction=0.1, selection="spring"), robot, box_model)
    assert core.controller.edges_in_cost == 50  # round(0.1 x 496), chosen when the model was prepared
    assert np.abs(sparse - mesh).max() > 1e-4


def test_constraints_off_is_only_for_a_kinematic_robot(robot, box_model):
    from motionmesh.errors import MotionMeshError

    with pytest.raises(MotionMeshError, match="only a kinematic robot"):
        ControllerCore(ControllerConfig(constraints=False)).configure(_meta(robot))
    ControllerCore(ControllerConfig(constraints=False)).configure({**_meta(robot), "kinematic": True})


def test_a_robot_that_ticks_at_another_period_than_the_ik_is_refused(robot):
    from controller.settings import IKSettings
    from motionmesh.errors import MotionMeshError

    with pytest.raises(MotionMeshError, match="the robot ticks every 0.01 s, this controller's"):
        ControllerCore().configure({**_meta(robot), "period_s": 0.01})
    ControllerCore(ControllerConfig(ik=IKSettings(dt=0.01))).configure({**_meta(robot), "period_s": 0.01})


def test_a_bridge_of_the_other_posture_is_refused(robot):
    from motionmesh.errors import MotionMeshError

    with pytest.raises(MotionMeshError, match="the bridge's robot is standing, this controller runs the sitting"):
        ControllerCore(ControllerConfig(posture="sitting", task="clap")).configure(_meta(robot, with_box=False))
    ControllerCore(ControllerConfig(posture="sitting", task="clap")).configure(
        {**_meta(robot, with_box=False), "posture": "sitting"})


def test_a_stopped_robot_pauses_the_motion_and_resume_rejoins_from_the_measured_posture(core, robot, box_model):
    """A state saying the robot is stopped (an estop or a trip) pauses the motion (its time
    stands still) and the command is the measured posture; start, resume and restart are refused
    while stopped; after the reset the controller holds until resume, which rejoins from the
    measured posture (a start's tick, then a ramp) instead of driving on from its old reference."""
    from dataclasses import replace as with_

    states = Robot(robot, box_model)
    core.offer(box_model)
    core.tick(states.state())
    assert core.request("start")["ok"]
    for _ in range(60):
        command, _ = core.tick(states.state())
    assert core.phase == "running"
    moved_to = core.motion_time_s
    measured = command.joint_positions + 0.01  # where the held robot really is
    command, record = core.tick(with_(states.state(measured), stopped=True))
    assert core.phase == "paused" and record.reason == "robot stopped" and command.hold
    np.testing.assert_array_equal(command.joint_positions, measured)
    assert core.request("resume")["ok"] is False and "reset it first" in core.request("restart")["error"]
    for _ in range(40):
        core.tick(with_(states.state(measured), stopped=True))
    assert core.motion_time_s == moved_to  # stood still while stopped
    command, record = core.tick(states.state(measured))  # reset: the robot holds, so does the controller
    assert core.phase == "paused" and record.reason == "paused"
    np.testing.assert_array_equal(command.joint_positions, measured)
    assert core.request("resume")["ok"]
    _, record = core.tick(states.state(measured))
    assert core.phase == "running" and record.reason == "starting"  # rejoined from what is measured
    command, record = core.tick(states.state(measured))
    assert record.outcome != "hold" and np.abs(command.joint_positions - measured).max() < 0.02  # a ramp, no jump
    assert core.motion_time_s > moved_to


def test_no_motion_starts_on_its_own_while_the_robot_is_stopped(robot, box_model):
    from dataclasses import replace as with_

    core = _core_with_model(robot, box_model, settle_s=0.1, start_at_s=0.0)
    states = Robot(robot, box_model)
    for _ in range(5):
        _, record = core.tick(with_(states.state(), stopped=True))
    assert core.phase == "idle" and record.reason == "robot stopped"
    core.tick(states.state())
    assert core.phase == "running"  # the start it waited for, once the robot was reset


def test_a_state_whose_time_is_not_finite_or_jumps_is_held_and_the_motion_does_not_move_on(core, robot, box_model):
    """A NaN time raised on main (and nothing caught it); a time of 1e6 jumped the motion to done.
    Now each is held for its tick with its reason, the motion's time stands still, and the
    clock goes on from the next state."""
    from dataclasses import replace as with_

    states = Robot(robot, box_model)
    core.offer(box_model)
    core.tick(states.state())
    core.request("start")
    for _ in range(30):
        core.tick(states.state())
    at = core.motion_time_s
    for time_s, said in ((float("nan"), "non-finite state"), (1e6, "time jumped"), (0.0, "time ran backwards")):
        command, record = core.tick(with_(states.state(), time_s=time_s))
        assert command.hold and record.reason == said and np.isfinite(command.joint_positions).all()
        assert core.phase == "running" and core.motion_time_s == at
    states.seq = 2  # the clock goes on from where the last state put it: 0.0, then this one's 0.01 s
    _, record = core.tick(states.state())
    assert record.outcome != "hold" and core.motion_time_s == pytest.approx(at + 0.01 * core.speed)


def test_a_first_state_that_is_not_finite_is_answered_with_no_made_up_posture(core, robot, box_model):
    states = Robot(robot, box_model)
    joints = states.joints.copy()
    joints[4] = np.nan
    command, record = core.tick(states.state(joints))
    assert record.reason == "non-finite state" and command.hold
    assert np.isnan(command.joint_positions[4])  # the bridge rejects it and holds: nothing moves
    command, _ = core.tick(states.state())
    np.testing.assert_array_equal(command.joint_positions, states.joints)
