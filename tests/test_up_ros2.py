"""``motionmesh up --backend ros2``: the services drive a ros2_control robot, a stand-in one in
another process (``motionmesh ros2-peer``, its own encoders), in both wire modes, through a full
box motion; the peer says what it was commanded."""

import json

import numpy as np
import pytest

from motionmesh.app.cli import main
from motionmesh.app.up import ROBOT_SETTLE_S, START_AT_S, TAIL_S, UpSettings, run_up
from motionmesh.model_artifact import save_model
from motionmesh.robots.registry import load_robot
from motionmesh.wire.session import free_endpoint
from tests.test_ros2_backend import Peer


@pytest.fixture(scope="module")
def model_file(box_model, tmp_path_factory):
    return save_model(box_model, tmp_path_factory.mktemp("up_ros2") / "box.mmm")


@pytest.mark.parametrize("mode, velocity_scale", [("rmw_zenoh", None), ("zenoh_bridge", 1.0)])
def test_up_runs_a_full_box_motion_on_a_ros2_control_robot(mode, velocity_scale, model_file, box_model, tmp_path,
                                                           capsys):
    # the stand-in robot is a Python process beside five others on two cores: descheduled for
    # more than the default 0.1 s it looked silent and tripped the run (the silence trip has its
    # own test, tests/test_ros2_backend.py)
    config = tmp_path / "services.toml"
    # (and its lockstep clock runs faster than the wall's: the velocity clamp takes its stamps' time)
    text = "[bridge.ros2]\nstate_timeout_s = 0.5\nvelocity_clock = \"stamps\"\n"
    if velocity_scale is not None:  # the default quarter speed in one mode, full speed in the other
        text += f"velocity_scale = {velocity_scale}\n"
    config.write_text(text)
    peer = Peer(tmp_path, mode, "--lockstep")
    endpoint = free_endpoint()
    said = {}

    def operator(supervisor, recorder):  # an operator asks how the robot is doing, once
        if len(recorder.states) > 400 and not said:
            said["status"] = main(["status", "--connect", endpoint])

    settings = UpSettings(model=str(model_file), lockstep=True, backend="ros2", ros2_mode=mode,
                          ros2_connect=peer.endpoint, endpoint=endpoint, out=str(tmp_path / "run"), quiet=True,
                          config=str(config))
    summary = json.loads(run_up(settings, on_watch=operator).read_text())
    seen = peer.stop()
    assert said == {"status": 0}
    assert f"robot ({mode}): joint states " in capsys.readouterr().out
    robot = load_robot("hrp4")
    speed = 0.25 if velocity_scale is None else velocity_scale
    motion_s = (ROBOT_SETTLE_S + box_model.n_frames / box_model.rate_hz) / speed  # the robot's slow settle, then the frames
    bridge = summary["bridge"]
    # the whole motion (done at its last frame) and its tail, when up ends the run
    done_at = START_AT_S + (ROBOT_SETTLE_S + (box_model.n_frames - 1) / box_model.rate_hz) / speed
    assert summary["motion_done_at_s"] == pytest.approx(done_at, abs=0.011) and summary["ended"] == "done"
    assert done_at + TAIL_S <= bridge["states_sent"] * 0.005 <= done_at + TAIL_S + 1.0
    assert bridge["robot_side"]["mode"] == mode and bridge["tripped"] is None and bridge["commands_rejected"] == 0
    # every command the bridge sent reached the robot (rmw_zenoh's with the attachment it requires)
    assert seen["commands_received"] == bridge["robot_side"]["commands_sent"] >= bridge["states_sent"] - 2
    assert seen["commands_without_attachment"] == 0 and seen["commands_malformed"] == 0
    # ... within the joint limits, positions and speeds
    assert seen["beyond_position_limits"] == 0 and seen["beyond_velocity_limits"] == 0
    assert np.all(np.array(seen["commanded_min"]) >= robot.lower) and np.all(np.array(seen["commanded_max"]) <= robot.upper)
    # ... and it was the box motion: the arms swung the box across (the palms held it for a while)
    # A robot's clock does not wait: a tick over its budget (a loaded machine) steps on stage 1
    # alone, and that is no failure; a hold would be. About 95 % run in full here.
    outcomes = summary["controller"]["outcomes"]
    assert outcomes.get("full", 0) + outcomes.get("primary", 0) >= motion_s / 0.005 - 5
    assert outcomes.get("full", 0) > 0.1 * motion_s / 0.005
    assert summary["objects_held_s"] > 1.0 / speed
    commanded = dict(zip(seen["command_joints"], np.subtract(seen["commanded_max"], seen["commanded_min"])))
    assert commanded["R_SHOULDER_P"] > 0.5 and commanded["L_SHOULDER_P"] > 0.5
    # the feet stayed (the base pose is the soles' odometry) and the whole body moved as planned
    assert not summary["fell"] and summary["feet_drift_max"] < 1e-3
    assert summary["task"] is None  # nothing measured the box
