"""The two-stage prioritized IK (eq. 10): pinv reference, priority, bounds, singularities."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from controller.settings import IKSettings
from controller.solve_ik import PrioritizedIK, solve_ik, solve_ik_pinv, lockstep_clock

N, M1, M2 = 20, 12, 3
BASE = 6  # the first variables are unbounded (a free-flyer base)
BOUNDED = np.arange(BASE, N)


def _instance(rng, m1=M1, m2=M2, zero_rows=3, duplicate=True):
    """Random tasks with the primary's structure: zero rows (inactive pairs) and redundant rows."""
    j1 = rng.normal(size=(m1, N))
    j1[-zero_rows:] = 0.0
    if duplicate:
        j1[1] = 2.0 * j1[0]  # rank-deficient, consistent
    x = rng.normal(size=N) * 1e-3
    r1 = j1 @ x  # feasible primary
    j2 = rng.normal(size=(m2, N))
    r2 = rng.normal(size=m2) * 0.05
    return j1, r1, j2, r2


def _dampings(settings, r1, r2, mu1=1.0, mu2=1.0):
    """What solve_ik uses: floor + mu |r| per stage."""
    return settings.damping_primary + mu1 * np.linalg.norm(r1), settings.damping_secondary + mu2 * np.linalg.norm(r2)


def test_equals_the_pinv_reference_without_active_bounds():
    rng = np.random.default_rng(0)
    settings = IKSettings()
    ik = PrioritizedIK(N, M1, M2, BOUNDED, settings, clock=lockstep_clock)
    wide = np.full(len(BOUNDED), 10.0)
    for k in range(30):
        j1, r1, j2, r2 = _instance(rng)
        # residual damping as solve_ik computes it, and the bare floors
        eps1, eps2 = _dampings(settings, r1, r2) if k % 2 else (settings.damping_primary, settings.damping_secondary)
        res = ik.solve(j1, r1, j2, r2, -wide, wide, eps1, eps2)
        assert res.ok, res.status
        ref = solve_ik_pinv(j1, r1, j2, r2, eps1, eps2, settings.rank_tolerance)
        assert np.abs(ref[BOUNDED]).max() < 1.0  # no bound active
        np.testing.assert_allclose(res.dq, ref, atol=1e-6 * np.abs(ref).max(), rtol=0)


def test_eq10_reference_is_the_papers_formula():
    # undamped, full-rank: dq = J1+ r1 + (J2 N1)+ (r2 - J2 J1+ r1), and J1 dq = r1 exactly
    rng = np.random.default_rng(1)
    j1, r1, j2, r2 = _instance(rng, zero_rows=0, duplicate=False)
    p1 = np.linalg.pinv(j1)
    n1 = np.eye(N) - p1 @ j1
    expected = p1 @ r1 + np.linalg.pinv(j2 @ n1) @ (r2 - j2 @ p1 @ r1)
    dq = solve_ik_pinv(j1, r1, j2, r2)
    np.testing.assert_allclose(dq, expected, atol=1e-12)
    np.testing.assert_allclose(j1 @ dq, r1, atol=1e-12)


def test_secondary_never_changes_a_feasible_primary():
    """When the primary is feasible, J_1 dq equals the primary command, bounds active or not."""
    rng = np.random.default_rng(2)
    settings = IKSettings()
    ik = PrioritizedIK(N, M1, M2, BOUNDED, settings, clock=lockstep_clock)
    bound = np.full(len(BOUNDED), 0.02)
    n_active = 0
    for _ in range(40):
        j1, r1, j2, r2 = _instance(rng)
        r2 = r2 * rng.uniform(1, 100)  # a secondary that would like to go far (hits bounds)
        # stage 1 at the damping floor (no residual term): its damping bias is < 1e-6 here
        res = ik.solve(j1, r1, j2, r2, -bound, bound, *_dampings(settings, r1, r2, mu1=0.0))
        assert res.ok, res.status
        np.testing.assert_allclose(j1 @ res.dq, j1 @ res.dq_primary, atol=1e-9)
        np.testing.assert_allclose(j1 @ res.dq, r1, atol=1e-6 * np.abs(r1).max())
        n_active += int(np.sum(np.isclose(np.abs(res.dq[BOUNDED]), 0.02, atol=1e-9)))
        # and the secondary did move: the result is not just the primary's
        assert np.linalg.norm(res.dq - res.dq_primary) > 1e-6
    assert n_active > 40  # the bounds were really in play


def test_bounds_are_never_exceeded():
    rng = np.random.default_rng(3)
    settings = IKSettings()
    ik = PrioritizedIK(N, M1, M2, BOUNDED, settings, clock=lockstep_clock)
    failures = 0
    for _ in range(60):
        j1, r1, j2, r2 = _instance(rng)
        r1 = r1 * rng.uniform(1, 1e3)  # often infeasible within the bounds
        r2 = r2 * rng.uniform(1, 1e3)
        lb = -rng.uniform(0, 0.03, len(BOUNDED))
        ub = rng.uniform(0, 0.03, len(BOUNDED))
        lb[::5] = ub[::5] = rng.uniform(-0.01, 0.01, len(lb[::5]))  # pinned joints (lb = ub)
        res = ik.solve(j1, r1, j2, r2, lb, ub, *_dampings(settings, r1, r2))
        if not res.ok:  # a (rare) failure is flagged and returns no step: the controller holds
            failures += 1
            np.testing.assert_array_equal(res.dq, 0.0)
            continue
        assert np.all(res.dq[BOUNDED] >= lb) and np.all(res.dq[BOUNDED] <= ub)
        assert np.all(res.dq_primary[BOUNDED] >= lb) and np.all(res.dq_primary[BOUNDED] <= ub)
        np.testing.assert_allclose(j1 @ res.dq, j1 @ res.dq_primary, atol=1e-5)  # clipping <= 1e-6 rad
    assert failures <= 1  # adversarial: most bounds saturated by stage 1 (none in the robot runs)


def test_stage1_is_the_bounded_least_squares_optimum():
    rng = np.random.default_rng(4)
    settings = IKSettings()
    ik = PrioritizedIK(N, M1, M2, BOUNDED, settings, clock=lockstep_clock)
    for _ in range(10):
        j1, r1, j2, r2 = _instance(rng)
        r1 = r1 * 50
        lb, ub = np.full(len(BOUNDED), -0.02), np.full(len(BOUNDED), 0.02)
        eps = _dampings(settings, r1, r2)[0]
        res = ik.solve(j1, r1, j2, r2, lb, ub, damping1=eps)
        lo = np.full(N, -np.inf)
        hi = np.full(N, np.inf)
        lo[BOUNDED], hi[BOUNDED] = lb, ub
        ref = lsq_linear(np.vstack([j1, np.sqrt(eps) * np.eye(N)]), np.concatenate([r1, np.zeros(N)]),
                         bounds=(lo, hi), tol=1e-12, lsmr_tol="auto", max_iter=10000)
        np.testing.assert_allclose(res.dq_primary, ref.x, atol=1e-6)


# -- singularities: a planar two-link arm (links 0.30 m and 0.25 m, reach 0.55 m) --------------
L1, L2 = 0.30, 0.25


def _tip(q):
    return np.array([L1 * np.cos(q[0]) + L2 * np.cos(q[0] + q[1]), L1 * np.sin(q[0]) + L2 * np.sin(q[0] + q[1])])


def _tip_jacobian(q):
    a, b = q[0], q[0] + q[1]
    return np.array([[-L1 * np.sin(a) - L2 * np.sin(b), -L2 * np.sin(b)],
                     [L1 * np.cos(a) + L2 * np.cos(b), L2 * np.cos(b)]])


class _ReachTask:
    """Tip position task r = K (p_target - p), like the feet and COM tasks."""

    def __init__(self, target, gain=0.3, lm_damping=1.0):
        self.target, self.gain, self.lm_damping, self.dim = np.asarray(target), gain, lm_damping, 2

    def compute(self, kin, q):
        return self.gain * (self.target - _tip(q)), _tip_jacobian(q)


class _DistanceTask:
    """The paper's Fig. 2: one mesh element, the base-tip distance, with the cost of eq. 5-6."""

    def __init__(self, prototype, gain=0.2, lm_damping=125.0):
        self.prototype, self.gain, self.lm_damping, self.dim = prototype, gain, lm_damping, 1

    def cost(self, q):
        return ((np.linalg.norm(_tip(q)) - self.prototype) / self.prototype) ** 2

    def compute(self, kin, q):
        p = _tip(q)
        d = np.linalg.norm(p)
        grad = 2 * (d - self.prototype) / self.prototype**2 * (p / d) @ _tip_jacobian(q)
        return np.array([-self.gain * self.cost(q)]), grad[None, :]


class _NoTask:
    dim = 1

    def compute(self, kin, q):
        return np.zeros(1), np.zeros((1, 2))


class _SpeedLimits:
    def __init__(self, max_step):
        self.max_step = max_step

    def compute_bounds(self, q):
        return np.full(2, -self.max_step), np.full(2, self.max_step)


def _run(primary, secondary, ticks, max_step=0.015, q0=(0.3, 0.01), settings=IKSettings()):
    ik = PrioritizedIK(2, 1 if isinstance(primary, _NoTask) else 2, 1, np.array([0, 1]), settings, clock=lockstep_clock)
    q = np.array(q0, dtype=float)
    steps, qs = [], []
    for _ in range(ticks):
        res = solve_ik(None, q, [primary], [secondary], _SpeedLimits(max_step), ik)
        assert res.ok, res.status
        q = q + res.dq
        steps.append(res.dq)
        qs.append(q.copy())
    return np.array(steps), np.array(qs)


@pytest.mark.parametrize("distance", [0.56, 1.0])
def test_primary_target_out_of_reach_at_a_straight_elbow_converges(distance):
    # elbow 0.01 rad from straight, target 1 cm (or 45 cm) beyond the reach
    direction = 0.5
    target = distance * np.array([np.cos(direction), np.sin(direction)])
    steps, qs = _run(_ReachTask(target), _NoTask(), 800)
    assert np.abs(steps).max() <= 0.015 + 1e-12  # bounded joint speeds
    # converges (does not wander): the arm points at the target, straight, and stops
    assert np.linalg.norm(steps[-1]) < 1e-6
    assert np.abs(qs[-1] - qs[-300]).max() < 1e-5
    assert qs[-1][0] == pytest.approx(direction, abs=1e-3)
    assert abs(qs[-1][1]) < 1e-3
    # without the speed bounds the damping alone bounds the steps, and it converges too
    unbounded, qs_free = _run(_ReachTask(target), _NoTask(), 800, max_step=1e30)
    r0 = 0.3 * (distance + L1 + L2)  # a bound on |r| along the run
    eps_floor = IKSettings().damping_primary + 1.0 * 0.3 * (distance - L1 - L2)  # residual never below
    assert np.linalg.norm(unbounded, axis=1).max() <= r0 / (2 * np.sqrt(eps_floor))
    assert np.linalg.norm(unbounded[-1]) < 1e-6


def test_mesh_element_out_of_reach_at_a_straight_elbow_converges():
    """Fig. 2: the mesh asks for a longer base-tip distance than the stretched arm has."""
    task = _DistanceTask(prototype=0.8)
    steps, qs = _run(_NoTask(), task, 1500, q0=(0.3, 0.05))
    costs = np.array([task.cost(q) for q in qs])
    assert np.abs(steps).max() <= 0.015
    assert np.all(np.diff(costs) <= 1e-12)  # a descent, no chattering
    assert np.all(qs[:, 1] > 0) and qs[-1, 1] < 0.05  # the elbow straightens without crossing
    np.testing.assert_array_equal(qs[:, 0], 0.3)  # the distance does not depend on the shoulder: no drift
    # with the residual damping off, the same step chatters at the speed limit
    steps0, qs0 = _run(_NoTask(), _DistanceTask(prototype=0.8, lm_damping=0.0), 300, q0=(0.3, 0.05))
    assert np.abs(steps0[-100:, 1]).max() == pytest.approx(0.015)
    assert np.any(qs0[-100:, 1] < 0) and np.any(qs0[-100:, 1] > 0)


def test_hard_inequalities_hold_against_a_secondary_that_pushes_through_them():
    """The velocity damper rows (G dq >= h) bind in both stages, whatever the secondary wants."""
    rng = np.random.default_rng(21)
    n, m1, m2, k = 8, 2, 3, 4
    solver = PrioritizedIK(n, m1, m2, np.arange(2, n), IKSettings(), n_inequalities=k, clock=lockstep_clock)
    for _ in range(30):
        J1, r1 = rng.normal(size=(m1, n)), 0.01 * rng.normal(size=m1)
        G = rng.normal(size=(k, n))
        h = -0.002 * rng.uniform(size=k)
        h[0] = -np.inf  # an inactive row
        # the secondary asks for a step straight against the active inequalities
        J2 = -G[1:]
        r2 = np.full(m2, 0.05)
        lb, ub = -0.1 * np.ones(n - 2), 0.1 * np.ones(n - 2)
        result = solver.solve(J1, r1, J2, r2, lb, ub, G=G, h=h)
        assert result.ok, result.status
        assert np.all(G[1:] @ result.dq >= h[1:] - 1e-6)
        # and without the inequality rows the same request would cross them
        free = PrioritizedIK(n, m1, m2, np.arange(2, n), IKSettings(), clock=lockstep_clock).solve(J1, r1, J2, r2, lb, ub)
        assert np.any(G[1:] @ free.dq < h[1:] - 1e-4)


@pytest.mark.parametrize("qp_solver", ["daqp", "osqp"])
def test_a_push_out_the_bounds_forbid_is_met_as_far_as_they_allow(qp_solver):
    """h > 0 (eq. 17's push-out in the inequality form): met when the bounds allow it; when they
    do not, the step still comes (never a frozen controller), as far out as the bounds allow
    (DAQP's soft rows) or at least not inwards (OSQP: the row relaxed to h <= 0), and the result
    says by how much it fell short."""
    n, m1, m2 = 4, 1, 2
    solver = PrioritizedIK(n, m1, m2, np.arange(n), IKSettings(qp_solver=qp_solver), n_inequalities=1, clock=lockstep_clock)
    J1, r1 = np.array([[0.0, 0.0, 0.0, 1.0]]), np.array([0.0])
    J2, r2 = np.eye(n)[:2], np.array([-0.05, 0.0])  # the secondary pulls dq[0] the wrong way
    G, h = np.array([[1.0, 0.0, 0.0, 0.0]]), np.array([0.02])  # dq[0] >= 0.02
    lb, ub = -0.1 * np.ones(n), 0.1 * np.ones(n)
    result = solver.solve(J1, r1, J2, r2, lb, ub, G=G, h=h)
    assert result.ok and result.outcome == "full", result.status
    assert result.dq[0] >= 0.02 - 1e-6 and result.shortfall_m == pytest.approx(0.0, abs=1e-6)
    blocked = solver.solve(J1, r1, J2, r2, lb, np.array([0.01, 0.1, 0.1, 0.1]), G=G, h=h)  # dq[0] <= 0.01
    assert blocked.ok and blocked.outcome == "full", blocked.status
    assert "relaxed" in blocked.status
    if qp_solver == "daqp":
        assert blocked.dq[0] == pytest.approx(0.01, abs=1e-6)  # out at the bound's pace
        assert blocked.shortfall_m == pytest.approx(0.01, abs=1e-6)
    else:
        assert 0.0 - 1e-6 <= blocked.dq[0] <= 0.01
        assert blocked.shortfall_m >= 0.01 - 1e-6
    # and once the bounds allow it again, the push-out is met in full
    again = solver.solve(J1, r1, J2, r2, lb, ub, G=G, h=h)
    assert again.outcome == "full" and again.dq[0] >= 0.02 - 1e-6


@pytest.mark.parametrize("qp_solver", ["daqp", "osqp"])
def test_in_lockstep_the_solvers_wall_clock_limits_are_lifted(qp_solver):
    """A lockstep run's result must not depend on the machine's load: the solvers get no
    budget-sized wall-clock limit there (a loaded machine once stopped OSQP's stage 2 at 2 ms),
    and do on the real clock."""
    import time

    from controller.solve_ik import LOCKSTEP_SOLVER_LIMIT_S

    n = 4
    limits = {}
    for name, clock in (("lockstep", lockstep_clock), ("real", time.perf_counter)):
        solver = PrioritizedIK(n, 1, 2, np.arange(n), IKSettings(qp_solver=qp_solver), clock=clock)
        for stage in ("stage1", "stage2", "stage2_rows"):
            if hasattr(solver.backend, stage):
                original = getattr(solver.backend, stage)

                def spy(*args, _original=original, _stage=stage, _name=name):
                    limits.setdefault(_name, []).append(args[-1])
                    return _original(*args)

                setattr(solver.backend, stage, spy)
        result = solver.solve(np.array([[0.0, 0.0, 0.0, 1.0]]), np.array([0.0]), np.eye(n)[:2], np.array([0.01, 0.0]),
                              -0.1 * np.ones(n), 0.1 * np.ones(n))
        # (on the real clock a descheduled solve may spend the budget and step on stage 1 alone)
        assert result.outcome == "full" if name == "lockstep" else result.outcome in ("full", "primary")
    assert limits["lockstep"] and set(limits["lockstep"]) == {LOCKSTEP_SOLVER_LIMIT_S}
    assert limits["real"] and max(limits["real"]) <= IKSettings().tick_budget_s
