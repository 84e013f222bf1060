"""The bridge's safety filter: clamps, rejections with reasons, hold, watchdog, estop."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from motionmesh.robots.registry import load_robot
from robot_bridge.safety import HOLDING, RUNNING, STOPPED, SafetyFilter

PERIOD = 0.005


@pytest.fixture()
def toy():
    """Three joints, limits +-1 rad, 10 rad/s (0.05 rad per 5 ms period), home at 0."""
    return SimpleNamespace(
        name="toy",
        joint_names=("a", "b", "c"),
        lower=np.array([-1.0, -1.0, -1.0]),
        upper=np.array([1.0, 1.0, 1.0]),
        velocity_limit=np.array([10.0, 10.0, 20.0]),
        half_sitting=np.zeros(3),
    )


def test_valid_command_is_applied_on_the_next_tick(toy):
    f = SafetyFilter(toy, PERIOD)
    assert f.mode == HOLDING  # nothing commanded yet
    v = f.check([0.01, -0.02, 0.03], seq=0)
    assert v.accepted and v.reasons == () and f.mode == RUNNING
    np.testing.assert_array_equal(f.hold_target, 0.0)  # not before the tick
    np.testing.assert_allclose(f.tick(), [0.01, -0.02, 0.03])
    assert f.counts["accepted"] == 1 and f.counts["rejected"] == 0


@pytest.mark.parametrize("cmd, reason", [
    ([0.0, 0.0], "wrong_length"),
    ([[0.0, 0.0, 0.0]], "wrong_length"),
    ([0.0, np.nan, 0.0], "non_finite"),
    ([np.inf, 0.0, 0.0], "non_finite"),
    (["x", 0.0, 0.0], "malformed"),
    (None, "wrong_length"),
])
def test_bad_commands_are_rejected_and_hold(toy, cmd, reason):
    f = SafetyFilter(toy, PERIOD)
    f.check([0.02, 0.0, 0.0], seq=0)
    f.tick()
    v = f.check(cmd, seq=1)
    assert not v.accepted and v.reasons == (reason,)
    assert f.counts[reason] == 1 and f.counts["rejected"] == 1 and f.last_reason == reason
    assert f.mode == HOLDING
    np.testing.assert_allclose(f.tick(), [0.02, 0.0, 0.0])  # the last safe posture


def test_position_limits_are_clamped(toy):
    f = SafetyFilter(toy, PERIOD, initial_posture=[0.98, -0.98, 0.0])
    v = f.check([1.5, -3.0, 0.01], seq=0)
    assert v.accepted and v.reasons == ("position_limit",)
    np.testing.assert_allclose(v.target, [1.0, -1.0, 0.01])
    assert f.counts["position_limit"] == 1


def test_velocity_is_clamped_from_the_applied_target(toy):
    f = SafetyFilter(toy, PERIOD)
    # max step per period: 10 rad/s * 5 ms = 0.05 rad (joint c: 0.1 rad)
    v = f.check([0.3, -0.04, -0.3], seq=0)
    assert v.accepted and v.reasons == ("velocity_limit",)
    np.testing.assert_allclose(v.target, [0.05, -0.04, -0.1])
    np.testing.assert_allclose(f.tick(), [0.05, -0.04, -0.1])
    v = f.check([0.3, -0.04, -0.3], seq=1)
    np.testing.assert_allclose(v.target, [0.10, -0.04, -0.2])
    assert f.counts["velocity_limit"] == 2


def test_both_clamps_together(toy):
    f = SafetyFilter(toy, PERIOD, initial_posture=[0.99, 0.0, 0.0])
    v = f.check([2.0, 0.5, 0.0], seq=0)
    assert v.reasons == ("position_limit", "velocity_limit")
    np.testing.assert_allclose(v.target, [1.0, 0.05, 0.0])


def test_sequence_checks(toy):
    f = SafetyFilter(toy, PERIOD, max_command_age_periods=3)
    f.observe_state(10)
    assert f.check([0.0] * 3, seq=10).accepted
    assert f.check([0.01] * 3, seq=10).reasons == ("repeated_seq",)
    assert f.check([0.01] * 3, seq=9).reasons == ("stale_seq",)
    assert f.check([0.01] * 3, seq=11).reasons == ("future_seq",)  # never published
    f.tick()
    f.observe_state(20)
    assert f.check([0.01] * 3, seq=16).reasons == ("stale_seq",)  # 4 periods old > 3
    assert f.check([0.01] * 3, seq=17).accepted  # 3 periods old: still fine
    assert f.check([0.01] * 3, seq=True).reasons == ("malformed",)
    assert f.counts["repeated_seq"] == 1 and f.counts["stale_seq"] == 2 and f.counts["future_seq"] == 1


def test_rejection_keeps_a_pending_valid_command(toy):
    f = SafetyFilter(toy, PERIOD)
    f.check([0.01, 0.0, 0.0], seq=0)
    v = f.check([np.nan, 0.0, 0.0], seq=1)
    assert not v.accepted and f.mode == RUNNING
    np.testing.assert_allclose(v.target, [0.01, 0.0, 0.0])
    np.testing.assert_allclose(f.tick(), [0.01, 0.0, 0.0])


def test_watchdog_holds_then_resumes(toy):
    f = SafetyFilter(toy, PERIOD, watchdog_periods=5)
    f.check([0.03, 0.0, 0.0], seq=0)
    f.tick()
    for _ in range(4):
        f.tick()
    assert f.mode == RUNNING and f.counts["watchdog"] == 0
    target = f.tick()  # 5th period without a command
    assert f.mode == HOLDING and f.counts["watchdog"] == 1 and f.last_reason == "watchdog"
    np.testing.assert_allclose(target, [0.03, 0.0, 0.0])
    for _ in range(20):
        np.testing.assert_allclose(f.tick(), [0.03, 0.0, 0.0])
    assert f.counts["watchdog"] == 1  # once per lapse
    assert f.check([0.04, 0.0, 0.0], seq=1).accepted and f.mode == RUNNING
    np.testing.assert_allclose(f.tick(), [0.04, 0.0, 0.0])


def test_estop_holds_until_reset(toy):
    f = SafetyFilter(toy, PERIOD)
    f.check([0.02, 0.0, 0.0], seq=0)
    f.tick()
    f.check([0.04, 0.0, 0.0], seq=1)  # pending: dropped by the estop
    f.estop()
    assert f.mode == STOPPED and f.counts["estop_triggered"] == 1
    np.testing.assert_allclose(f.tick(), [0.02, 0.0, 0.0])
    v = f.check([0.03, 0.0, 0.0], seq=2)
    assert not v.accepted and v.reasons == ("estop",)
    for _ in range(50):
        np.testing.assert_allclose(f.tick(), [0.02, 0.0, 0.0])
    assert f.mode == STOPPED  # the watchdog does not clear it
    f.reset()
    assert f.mode == HOLDING
    assert f.check([0.03, 0.0, 0.0], seq=3).accepted
    np.testing.assert_allclose(f.tick(), [0.03, 0.0, 0.0])
    status = f.status()
    assert status["mode"] == RUNNING and status["counts"]["estop"] == 1 and status["last_accepted_seq"] == 3


def test_reset_reseeds_the_hold_posture(toy):
    f = SafetyFilter(toy, PERIOD)
    f.observe_state(5)
    f.check([0.0] * 3, seq=5)
    f.reset(posture=[0.5, 2.0, 0.0], restart_seq=True)
    np.testing.assert_allclose(f.hold_target, [0.5, 1.0, 0.0])  # clamped into the limits
    assert f.last_accepted_seq is None
    assert f.check([0.5, 1.0, 0.0], seq=0).accepted  # seq restarts


def test_with_hrp4_limits():
    robot = load_robot("hrp4")
    f = SafetyFilter(robot, PERIOD)
    cmd = robot.upper + 1.0
    v = f.check(cmd, seq=0)
    assert v.accepted and set(v.reasons) == {"position_limit", "velocity_limit", "acceleration_limit"}
    step = np.abs(v.target - robot.half_sitting)
    assert np.all(step <= robot.velocity_limit * PERIOD + 1e-12)
    assert np.all(step <= robot.acceleration_limit * PERIOD ** 2 + 1e-9)  # from standstill
    assert np.all(v.target <= robot.upper) and np.all(v.target >= robot.lower)


def test_soft_limits_keep_targets_inside_by_the_margin(toy):
    """position_margin_rad = 0.1: targets are clipped to +-0.9 rad, the hard limits are +-1 rad.

    A target between a soft and a hard limit is moved in silently; only one past the hard
    limit counts as a ``position_limit`` clamp. Joint c (20 rad/s) may move 0.1 rad a period.
    """
    f = SafetyFilter(toy, PERIOD, initial_posture=[0.88, -0.88, 0.0], position_margin_rad=0.1)
    v = f.check([0.95, -0.95, 0.0], seq=None)  # inside the hard limits, outside the soft ones
    assert v.accepted and v.reasons == ()
    np.testing.assert_allclose(v.target, [0.9, -0.9, 0.0])
    f.tick()
    v = f.check([1.2, -1.2, 0.0], seq=None)  # beyond the hard limits
    assert v.reasons == ("position_limit",)
    np.testing.assert_allclose(v.target, [0.9, -0.9, 0.0])
    assert f.counts["position_limit"] == 1


def test_soft_limit_margin_is_capped_at_a_quarter_of_the_range(toy):
    """A margin wider than the range would invert the limits: it is capped at (2 rad) / 4 = 0.5 rad."""
    f = SafetyFilter(toy, PERIOD, position_margin_rad=3.0)
    np.testing.assert_allclose(f.soft_lower, [-0.5, -0.5, -0.5])
    np.testing.assert_allclose(f.soft_upper, [0.5, 0.5, 0.5])
    f.reset(posture=[0.9, -0.9, 0.2])
    np.testing.assert_allclose(f.hold_target, [0.5, -0.5, 0.2])  # the seed is kept inside too


def test_initial_posture_is_clipped_into_the_soft_limits(toy):
    f = SafetyFilter(toy, PERIOD, initial_posture=[0.97, -0.99, 0.0], position_margin_rad=0.05)
    np.testing.assert_allclose(f.hold_target, [0.95, -0.95, 0.0])


def test_velocity_scale_shrinks_the_step_per_period(toy):
    """velocity_scale 0.5: 10 rad/s * 5 ms * 0.5 = 0.025 rad a period (joint c: 0.05 rad)."""
    f = SafetyFilter(toy, PERIOD, velocity_scale=0.5)
    v = f.check([0.3, -0.02, -0.3], seq=None)
    assert v.reasons == ("velocity_limit",)
    np.testing.assert_allclose(v.target, [0.025, -0.02, -0.05])
    np.testing.assert_allclose(f.tick(), [0.025, -0.02, -0.05])
    v = f.check([0.3, -0.02, -0.3], seq=None)
    np.testing.assert_allclose(v.target, [0.05, -0.02, -0.1])


@pytest.mark.parametrize("kwargs, message", [
    ({"period_s": 0.0}, "period_s must be > 0"),
    ({"watchdog_periods": 0}, "watchdog_periods must be >= 1"),
    ({"max_command_age_periods": -1}, "max_command_age_periods >= 0"),
    ({"velocity_scale": 0.0}, r"velocity_scale must be in \(0, 1\]"),
    ({"velocity_scale": 1.5}, r"velocity_scale must be in \(0, 1\]"),
    ({"position_margin_rad": -0.1}, "position_margin_rad must be >= 0"),
    ({"position_margin_rad": float("nan")}, "position_margin_rad must be >= 0"),
    ({"initial_posture": [0.0, 0.0]}, r"initial_posture must have shape \(3,\)"),
    ({"initial_posture": [0.0, np.inf, 0.0]}, "and be finite"),
])
def test_bad_settings_are_refused(toy, kwargs, message):
    args = {"period_s": PERIOD, **kwargs}
    with pytest.raises(ValueError, match=message):
        SafetyFilter(toy, **args)


@pytest.mark.parametrize("posture", [[0.0, 0.0], [0.0, np.nan, 0.0]])
def test_reset_refuses_a_bad_posture_and_keeps_the_hold(toy, posture):
    f = SafetyFilter(toy, PERIOD, initial_posture=[0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match=r"posture must be \(3,\) finite"):
        f.reset(posture=posture)
    np.testing.assert_allclose(f.hold_target, [0.1, 0.2, 0.3])


def test_defaults_hold_after_20_idle_periods_and_allow_commands_10_periods_old(toy):
    f = SafetyFilter(toy, PERIOD)
    f.observe_state(100)
    assert f.check([0.0] * 3, seq=89).reasons == ("stale_seq",)  # 11 periods old
    assert f.check([0.0] * 3, seq=90).accepted  # 10 periods old
    for _ in range(20):  # the applying tick + 19 idle periods
        f.tick()
    assert f.mode == RUNNING
    f.tick()  # the 20th idle period
    assert f.mode == HOLDING and f.counts["watchdog"] == 1


def test_tightest_settings_are_allowed(toy):
    f = SafetyFilter(toy, PERIOD, watchdog_periods=1, max_command_age_periods=0)
    f.observe_state(3)
    assert f.check([0.0] * 3, seq=2).reasons == ("stale_seq",)
    assert f.check([0.0] * 3, seq=3).accepted
    f.tick()
    assert f.mode == RUNNING
    f.tick()
    assert f.mode == HOLDING


def test_a_fresh_filter_holds_its_seed_and_reports_no_reason(toy):
    f = SafetyFilter(toy, PERIOD, initial_posture=[0.1, 0.2, 0.3])
    for _ in range(30):
        np.testing.assert_allclose(f.tick(), [0.1, 0.2, 0.3])
    assert f.mode == HOLDING and f.counts["watchdog"] == 0  # nothing was running
    assert f.status() == {"mode": HOLDING, "counts": {}, "last_reason": None, "last_accepted_seq": None}


def test_counts_every_command_accepted_and_rejected(toy):
    f = SafetyFilter(toy, PERIOD)
    v = f.check([np.nan, 0.0, 0.0], seq=None)
    assert v.accepted is False
    f.check([0.0, 0.0], seq=None)
    assert f.check([0.01, 0.0, 0.0], seq=None).accepted is True
    f.check([0.02, 0.0, 0.0], seq=None)
    assert f.status()["counts"] == {"commands": 4, "rejected": 2, "accepted": 2, "non_finite": 1, "wrong_length": 1}


def test_a_command_exactly_on_the_hard_limits_is_not_a_clamp(toy):
    f = SafetyFilter(toy, PERIOD, initial_posture=[0.98, -0.98, 0.0])
    v = f.check([1.0, -1.0, 0.0], seq=None)
    assert v.accepted and v.reasons == ()
    np.testing.assert_allclose(v.target, [1.0, -1.0, 0.0])


def test_reset_without_restart_keeps_the_sequence(toy):
    f = SafetyFilter(toy, PERIOD)
    f.observe_state(7)
    f.check([0.0] * 3, seq=7)
    f.reset()
    assert f.last_accepted_seq == 7 and f.state_seq == 7
    assert f.check([0.0] * 3, seq=7).reasons == ("repeated_seq",)
    np.testing.assert_allclose(f.tick(), 0.0)  # the dropped pending command was never applied
    assert f.mode == HOLDING  # a reset holds until the next valid command


def test_a_pending_command_is_dropped_by_reset(toy):
    f = SafetyFilter(toy, PERIOD)
    f.check([0.04, 0.0, 0.0], seq=None)
    f.reset()
    for _ in range(3):
        np.testing.assert_allclose(f.tick(), 0.0)


def test_the_first_of_each_reason_is_a_warning_with_its_detail_later_ones_debug(toy, caplog):
    import logging

    f = SafetyFilter(toy, PERIOD)
    with caplog.at_level(logging.DEBUG, logger="robot_bridge.safety"):
        f.check([0.0, 0.0], seq=None)
        f.check([0.0, 0.0], seq=None)
        f.check([0.0, np.inf, 0.0], seq=None)
        f.check([0.3, 0.0, 0.0], seq=None)
        f.check([5.0, 0.0, 0.0], seq=None)
        f.observe_state(30)
        f.check([0.0] * 3, seq=1)
        f.check([0.0] * 3, seq=31)
        f.check([0.0] * 3, seq=True)
        f.estop()
        f.check([0.0] * 3, seq=None)
    got = [(r.levelname, r.getMessage()) for r in caplog.records]
    assert got == [
        ("WARNING", "toy command safety: wrong_length (shape (2,), expected (3,)) (count 1)"),
        ("DEBUG", "toy command safety: wrong_length (shape (2,), expected (3,)) (count 2)"),
        ("WARNING", "toy command safety: non_finite (joints [1]) (count 1)"),
        ("WARNING", "toy command safety: velocity_limit (joints [0]) (count 1)"),
        ("WARNING", "toy command safety: position_limit (joints [0]) (count 1)"),
        ("DEBUG", "toy command safety: velocity_limit (joints [0]) (count 2)"),
        ("WARNING", "toy command safety: stale_seq (seq 1 is 29 periods old) (count 1)"),
        ("WARNING", "toy command safety: future_seq (seq 31 > newest state 30) (count 1)"),
        ("WARNING", "toy command safety: malformed (seq True is not an integer) (count 1)"),
        ("WARNING", "toy command safety: estop_triggered (estop) (count 1)"),
        ("WARNING", "toy command safety: estop (count 1)"),
    ]


def test_sequence_rejections_say_which_seq(toy, caplog):
    import logging

    f = SafetyFilter(toy, PERIOD)
    f.observe_state(5)
    f.check([0.0] * 3, seq=5)
    with caplog.at_level(logging.DEBUG, logger="robot_bridge.safety"):
        f.check([0.0] * 3, seq=5)
        f.check([0.0] * 3, seq=4)
    assert [r.getMessage() for r in caplog.records] == [
        "toy command safety: repeated_seq (seq 5) (count 1)",
        "toy command safety: stale_seq (seq 4 < last accepted 5) (count 1)",
    ]


def test_watchdog_says_how_long_it_waited(toy, caplog):
    import logging

    f = SafetyFilter(toy, PERIOD, watchdog_periods=3)
    f.check([0.0] * 3, seq=None)
    with caplog.at_level(logging.DEBUG, logger="robot_bridge.safety"):
        for _ in range(4):
            f.tick()
    assert [r.getMessage() for r in caplog.records] == ["toy command safety: watchdog (no valid command for 3 periods) (count 1)"]


def test_a_non_numeric_posture_is_a_value_error(toy):
    with pytest.raises(ValueError):
        SafetyFilter(toy, PERIOD, initial_posture=["x", 0.0, 0.0])
    f = SafetyFilter(toy, PERIOD)
    with pytest.raises(ValueError):
        f.reset(posture=["x", 0.0, 0.0])


def test_the_step_changes_at_most_by_the_acceleration_limit_per_period(toy):
    """A command that would jump from standstill to full speed is ramped: each step changes by at
    most a * dt^2 from the last applied one (clamped and counted); steps within it pass as sent,
    and a hold brings the ramp back to standstill."""
    robot = SimpleNamespace(**vars(toy), acceleration_limit=np.array([400.0, 400.0, 400.0]))  # 0.01 rad/period^2
    f = SafetyFilter(robot, PERIOD)
    v = f.check([0.05, 0.0, 0.0], seq=0)  # full speed at once
    assert v.accepted and v.reasons == ("acceleration_limit",)
    np.testing.assert_allclose(f.tick(), [0.01, 0.0, 0.0], atol=1e-8)
    applied, step = 0.01, 0.01
    for seq in range(1, 4):  # a ramp of 0.01 rad/period^2: as sent
        step += 0.01
        applied += step
        v = f.check([applied, 0.0, 0.0], seq=seq)
        assert v.reasons == () and f.tick()[0] == pytest.approx(applied)
    v = f.check([applied - 0.04, 0.0, 0.0], seq=4)  # reversing at once: braked instead
    assert v.reasons == ("acceleration_limit",)
    assert f.tick()[0] == pytest.approx(applied + step - 0.01, abs=1e-8)
    assert f.counts["acceleration_limit"] == 2
    f.tick()  # no command: the target stands
    v = f.check([f.hold_target[0] + 0.05, 0.0, 0.0], seq=5)
    assert v.reasons == ("acceleration_limit",) and v.target[0] == pytest.approx(f.hold_target[0] + 0.01, abs=1e-8)


def test_without_acceleration_limits_the_velocity_clamp_alone_bounds_a_step(toy):
    robot = SimpleNamespace(**vars(toy), acceleration_limit=np.array([400.0, 400.0, 400.0]))
    f = SafetyFilter(robot, PERIOD, acceleration_limit=False)
    assert f.check([0.05, 0.0, 0.0], seq=0).reasons == ()
