"""The tick's fallback chain (controller.solve_ik): full -> stage 1 alone -> hold, each with its
reason, driven by the real solvers' caps and by an injected clock (never by wall time)."""

import numpy as np
import pytest

from controller.settings import IKSettings
from controller.solve_ik import FULL, HOLD, PRIMARY, PrioritizedIK, lockstep_clock

N, M1, M2 = 10, 3, 4
BOUNDED = np.arange(2, N)


class SteppingClock:
    """A clock that advances ``step`` seconds each time it is read."""

    def __init__(self, step: float):
        self.now, self.step = 100.0, step

    def __call__(self) -> float:
        self.now += self.step
        return self.now


def _problem(seed: int = 0):
    """A primary met inside the bounds, and a secondary that pushes several joints onto theirs."""
    rng = np.random.default_rng(seed)
    J1 = rng.normal(size=(M1, N))
    r1 = 0.002 * rng.normal(size=M1)
    J2 = rng.normal(size=(M2, N))
    r2 = np.full(M2, 0.5)  # far more than the bounds allow
    lb, ub = np.full(N - 2, -0.01), np.full(N - 2, 0.01)
    return J1, r1, J2, r2, lb, ub


def _stage1_optimum(J1, r1, eps):
    return np.linalg.solve(J1.T @ J1 + eps * np.eye(N), J1.T @ r1)


@pytest.mark.parametrize("qp_solver", ["daqp", "osqp"])
def test_a_tick_within_its_budget_is_full(qp_solver):
    J1, r1, J2, r2, lb, ub = _problem()
    # a budget no descheduled solve can spend (the solvers' own wall-clock limits come from it)
    settings = IKSettings(qp_solver=qp_solver, tick_budget_s=1.0)
    solver = PrioritizedIK(N, M1, M2, BOUNDED, settings, clock=SteppingClock(0.0))
    result = solver.solve(J1, r1, J2, r2, lb, ub)
    assert result.outcome == FULL and result.ok and result.reason == "", result.status
    # the secondary moved the robot beyond stage 1's step, and the primary is kept
    assert np.abs(result.dq - result.dq_primary).max() > 1e-3
    np.testing.assert_allclose(J1 @ result.dq, J1 @ result.dq_primary, atol=1e-7)


@pytest.mark.parametrize("qp_solver", ["daqp", "osqp"])
def test_a_spent_budget_skips_stage_2_and_keeps_stage_1s_step(qp_solver):
    J1, r1, J2, r2, lb, ub = _problem()
    settings = IKSettings(qp_solver=qp_solver, tick_budget_s=0.002)
    # every read of the clock takes 1.5 ms: the budget is gone once stage 1 is done
    solver = PrioritizedIK(N, M1, M2, BOUNDED, settings, clock=SteppingClock(0.0015))
    result = solver.solve(J1, r1, J2, r2, lb, ub)
    assert result.outcome == PRIMARY and result.ok and result.reason == "budget", result.status
    assert "stage 2 skipped" in result.status and "2.00 ms budget" in result.status
    np.testing.assert_array_equal(result.dq, result.dq_primary)
    # stage 1's step is the bounded least-squares optimum of the primary (here inside the bounds)
    expected = _stage1_optimum(J1, r1, settings.damping_primary)
    assert np.abs(expected[BOUNDED]).max() < 0.01
    np.testing.assert_allclose(result.dq, expected, atol=1e-6)
    # a slow clock before the solve moves the deadline with it: a tick given more time is full
    late = solver.solve(J1, r1, J2, r2, lb, ub, deadline=solver.clock() + 1.0)
    assert late.outcome == FULL, late.status


def test_stage_2_at_its_iteration_cap_falls_back_to_stage_1():
    J1, r1, J2, r2, lb, ub = _problem()
    solver = PrioritizedIK(N, M1, M2, BOUNDED, IKSettings(daqp_max_iter=2), clock=lockstep_clock)
    # stage 1's optimum is inside the bounds (one iteration); stage 2 needs several bounds active
    result = solver.solve(J1, r1, J2, r2, lb, ub)
    assert result.outcome == PRIMARY and result.reason == "stage 2: iteration cap", result.status
    assert result.iterations[0] == 1
    np.testing.assert_array_equal(result.dq, result.dq_primary)
    assert np.all(result.dq[BOUNDED] >= lb) and np.all(result.dq[BOUNDED] <= ub)
    # with the cap lifted the same problem solves in full, several bounds active
    solver.backend.set_iteration_cap(200)
    full = solver.solve(J1, r1, J2, r2, lb, ub)
    assert full.outcome == FULL and full.iterations[1] > 1, full.status
    assert np.sum(np.isclose(np.abs(full.dq[BOUNDED]), 0.01)) >= 2


def test_stage_1_at_its_iteration_cap_holds_with_the_reason():
    J1, r1, J2, r2, lb, ub = _problem()
    r1 = 0.5 * np.ones(M1)  # the primary alone now needs its bounds: more than one iteration
    solver = PrioritizedIK(N, M1, M2, BOUNDED, IKSettings(daqp_max_iter=2), clock=lockstep_clock)
    result = solver.solve(J1, r1, J2, r2, lb, ub)
    assert result.outcome == HOLD and not result.ok, result.status
    assert result.reason == "stage 1: iteration cap" and "daqp exit flag -4" in result.status
    np.testing.assert_array_equal(result.dq, 0.0)
    solver.backend.set_iteration_cap(200)
    assert solver.solve(J1, r1, J2, r2, lb, ub).outcome == FULL


def test_osqp_stage_1_counts_an_inaccurate_iterate_as_failure_but_stage_2_keeps_a_feasible_one():
    J1, r1, J2, r2, lb, ub = _problem()
    solver = PrioritizedIK(N, M1, M2, BOUNDED, IKSettings(qp_solver="osqp", osqp_max_iter=1), clock=lockstep_clock)
    held = solver.solve(J1, 0.5 * np.ones(M1), J2, r2, lb, ub)
    assert held.outcome == HOLD and held.reason == "stage 1: iteration cap", held.status
    # stage 1 solves warm in its one iteration? Not guaranteed for ADMM: give it room, cap stage 2
    solver = PrioritizedIK(N, M1, M2, BOUNDED, IKSettings(qp_solver="osqp"), clock=lockstep_clock)
    solver.backend._stage2.update_settings(max_iter=1)
    result = solver.solve(J1, r1, J2, r2, lb, ub)
    assert result.outcome in (FULL, PRIMARY), result.status
    assert np.all(result.dq[BOUNDED] >= lb) and np.all(result.dq[BOUNDED] <= ub)
    if result.outcome == FULL:  # the capped iterate met the bounds and was kept, and says so
        assert "feasible iterate kept" in result.status
    else:
        assert result.reason.startswith("stage 2"), result.status
