"""A controller that joins a running motion (restarted after a crash) picks it up where the
robot is, not where the clock has got to (:mod:`controller.rejoin`)."""

import numpy as np
import pytest

from controller.core import ControllerConfig, ControllerCore
from controller.rejoin import rejoin_frame
from controller.solve_ik import lockstep_clock
from motionmesh.kinematics import RobotKinematics
from robot_bridge.scene import box_pose_from_corners
from motionmesh.wire import StateMessage
from tests.test_controller_core import _meta


def test_the_matched_frame_is_the_best_weighted_match_up_to_the_clocks():
    rng = np.random.default_rng(0)
    prototype = rng.uniform(0.1, 1.0, (50, 12))
    weights = rng.uniform(0.5, 2.0, (50, 12))
    measured = prototype[20] + 0.001
    assert rejoin_frame(measured, prototype, weights, 40.7) == 20
    assert rejoin_frame(measured, prototype, weights, 12.0) <= 12  # never ahead of the clock
    weights[20] = 0.0  # a frame that weights no edge is not a match
    assert rejoin_frame(measured, prototype, weights, 40.0) != 20
    # each frame's error is over its own total weight: a frame weighted ten times over is no worse
    scaled = weights.copy()
    scaled[25] *= 10.0
    measured = prototype[25] + 0.01
    assert rejoin_frame(measured, prototype, scaled, 49.0) == 25
    assert rejoin_frame(measured, prototype, np.zeros_like(weights), 30.0) == 30  # nothing weighted: the clock's


def test_of_frames_that_match_alike_the_earliest_is_taken():
    """A motion that stands still for its first 20 frames: a posture of that stillness rejoins
    at its start, whichever of those frames the noise favours."""
    still = np.full((20, 6), 0.5) + np.random.default_rng(1).normal(0, 0.001, (20, 6))
    moving = 0.5 + np.linspace(0.05, 0.5, 30)[:, None] * np.ones(6)
    prototype, weights = np.vstack([still, moving]), np.ones((50, 6))
    assert rejoin_frame(prototype[15], prototype, weights, 49.0) == 0
    assert rejoin_frame(prototype[40], prototype, weights, 49.0) == 40  # a moving frame is its own


@pytest.fixture(scope="module")
def reproduced(box_model):
    """The box motion on the ideal kinematic robot: its configurations and points per frame."""
    from motionmesh.app.reproduce import ReproductionSettings, reproduce

    return reproduce(box_model, ReproductionSettings())


@pytest.mark.parametrize("rejoin, expected", [("matched", 300), ("clock", 460)])
def test_a_late_join_picks_the_motion_up_at_the_robots_posture_or_the_clocks(robot, box_model, reproduced,
                                                                               rejoin, expected):
    """The robot held at frame 300's posture (the box where it was then) while the clock ran on
    to frame 460: ``matched`` rejoins at about 300, ``clock`` at 460."""
    settle, start_at = 0.1, 0.5
    core = ControllerCore(ControllerConfig(settle_s=settle, start_at_s=start_at, rejoin=rejoin), clock=lockstep_clock)
    core.configure(_meta(robot))
    core.activate()
    core.offer(box_model)
    q = reproduced.q[300]
    n_robot = list(box_model.point_kinds).count("robot")
    centre, quat = box_pose_from_corners(reproduced.points[300, n_robot:], level=False)
    seq = int(round((start_at + settle) * 200)) + 460
    state = StateMessage(seq, seq * 0.005, RobotKinematics(robot, ()).joint_angles(q), np.zeros(len(robot.joint_names)),
                         q[:3], q[3:7], np.concatenate([centre, quat])[None], False)
    _, record = core.tick(state)
    assert core.phase == "running"
    # the IK's posture trails its frame by a few; of the frames that match alike (within
    # rejoin.TIE_M), the earliest: at most 0.3 s back
    assert expected - 60 <= record.frame <= expected + 10
    if rejoin == "matched":
        assert core.rejoined["clock_s"] == pytest.approx(460 / 200) and core.rejoined["at_s"] == pytest.approx(
            record.frame / 200)
    else:
        assert core.rejoined is None
