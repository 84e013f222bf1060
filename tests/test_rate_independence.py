"""The controller at 100, 200 and 500 Hz (issue: a robot at another rate needs no retuning):
gains per 5 ms become the same decay per second, dampings follow the task error, and the
model's time base is sampled at the robot's rate."""

import numpy as np
import pytest

from controller.settings import IKSettings
from controller.solve_ik import lockstep_clock
from controller.whole_body import MeshIKController
from motionmesh.robots.registry import half_sitting_configuration

DURATION_S = 1.5
SAMPLE_S = 0.02  # compare the runs every 20 ms, a multiple of every period




def _run(robot, model, settings):
    """Joint angles (every SAMPLE_S) and the mean c_cf of DURATION_S of the box at settings.dt."""
    ctl = MeshIKController(robot, model, settings, clock=lockstep_clock)
    q = half_sitting_configuration(robot, ctl.kin.model)
    ctl.reset(q)
    ticks = int(round(DURATION_S / settings.dt))
    every = int(round(SAMPLE_S / settings.dt))
    samples, costs = [], []
    for tick in range(ticks + 1):
        if tick % every == 0:
            samples.append(q[ctl.kin.joint_q_index].copy())
        q, info = ctl.step(q, ctl.frame_at(tick * settings.dt))
        assert info.outcome == "full", info.status
        costs.append(info.c_cf)
    return np.array(samples), float(np.mean(costs))


@pytest.fixture(scope="module")
def reference(robot, box_model):
    return _run(robot, box_model, IKSettings())


@pytest.mark.parametrize("rate_hz", [100, 500])
def test_another_rate_follows_the_same_trajectory(robot, box_model, reference, rate_hz):
    joints, cost = _run(robot, box_model, IKSettings(dt=1.0 / rate_hz))
    ref_joints, ref_cost = reference
    deviation = np.abs(joints - ref_joints).max()
    # the same gains read per tick of the other rate (the old behaviour): K_com = 0.3 per 10 ms
    # is half as fast per second, per 2 ms 2.5 times as fast
    naive, naive_cost = _run(robot, box_model, IKSettings(dt=1.0 / rate_hz, gain_period_s=1.0 / rate_hz))
    naive_deviation = np.abs(naive - ref_joints).max()
    # measured: 0.042 rad at 100 Hz, 0.026 at 500 Hz (a coarser or finer discretisation of the
    # same motion), c_cf within 0.4 %; the per-tick reading of the gains: 0.24 and 0.30 rad
    assert deviation < 0.05  # rad, over 1.5 s of the motion
    assert cost == pytest.approx(ref_cost, rel=0.02)
    assert naive_deviation > 4 * deviation


def test_at_the_gains_own_period_every_number_is_the_papers():
    s = IKSettings()
    for gain in (s.k_cf, s.k_com, s.k_feet, s.k_ca, s.k_theta, s.collision_damper_gain):
        assert s.tick_gain(gain) == gain and s.damping_scale(gain) == 1.0
    slow = IKSettings(dt=0.01)  # two 5 ms ticks in one: 1 - (1 - k)^2 of the error
    assert slow.tick_gain(0.3) == pytest.approx(1 - 0.7**2)
    assert slow.tick_gain(0.3) * slow.damping_scale(0.3) == pytest.approx(0.3)


def test_fractional_frames_interpolate_the_model(robot, box_model):
    ctl = MeshIKController(robot, box_model, IKSettings(dt=0.0025), clock=lockstep_clock)
    halfway = ctl._sample(box_model.prototype, 10.5)
    np.testing.assert_allclose(halfway, 0.5 * (box_model.prototype[10] + box_model.prototype[11]))
    np.testing.assert_array_equal(ctl._sample(box_model.prototype, 1e9), box_model.prototype[-1])
    assert ctl.frame_at(0.1) == pytest.approx(20.0) and ctl.frame_index(20.7) == 20
