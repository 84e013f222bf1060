"""Two-stage prioritized differential IK with hard bounds (paper eq. 9-10), bounded in time.

Per tick, with the stacked primary (J_1, r_1) and secondary (J_2, r_2) tasks of
:mod:`controller.tasks` and the step bounds lb <= dq_b <= ub of :mod:`controller.limits`
(dq = the tangent step of one tick, in the IK's variables):

    stage 1:  dq_1* = argmin ||J_1 dq - r_1||^2 + eps_1 ||dq||^2     s.t. bounds, G dq >= h
    stage 2:  dq*   = argmin ||J_2 dq - r_2||^2 + eps_2 ||dq||^2     s.t. J_1 dq = J_1 dq_1*,
                                                                       bounds, G dq >= h

Without an active bound this is eq. 10 with damped pseudoinverses (see :func:`solve_ik_pinv`,
the plain numpy reference); with active bounds it is the standard lexicographic QP form of
eq. 10 (the paper's "inequality constraints as described in [13]"), needed because the
pseudoinverse form cannot respect inequalities. The secondary never changes the primary's
result: J_1 dq* = J_1 dq_1* up to the solver tolerance.

Near singularities only damping regularises (no singular-robust additive term that pulls
the joints and makes them drift, paper sec. II-D): |dq| <= |r| / (2 sqrt(eps)) per stage. The
damping grows with the residual (eps = floor + mu |r|, see :func:`solve_ik`) so that at a
target out of reach the iteration converges instead of wandering.

The equality J_1 dq = J_1 dq_1* is kept as equality rows E dq = E dq_1*, E independent rows
spanning J_1's (the COM's rows, each sole's frame Jacobian; ``primary_rows``), when every
primary task has them and the backend takes them (DAQP). Otherwise, and whenever that solve
fails, it is imposed exactly by solving stage 2 in the primary's null space: dq = dq_1* + B w with B the right singular vectors of J_1 whose singular values
are negligible (``IKSettings.rank_tolerance``; the other columns of B are zero), so that
only the bounds remain as constraints on w. This is robust when J_1 has redundant or zero
rows (inactive collision pairs; 18 feet rows of rank 12), where equality rows make an
active-set solver's working set degenerate.

Never stuck, and bounded in time. The inequality rows G dq >= h (velocity dampers, eq. 17's
push-out) may ask for more than the bounds allow; stage 1 then meets them as nearly as it can
(:mod:`controller.qp`: DAQP's soft rows with an exact penalty) instead of failing, and the
result says by how much it fell short. Each tick has a budget (``IKSettings.tick_budget_s``)
and each stage an iteration cap and a time limit; the result is the first of:

1. ``full``: both stages solved within the budget;
2. ``primary``: stage 1's step alone, when stage 2 failed, hit a cap, or no budget was left
   for it (the primary task and every bound still hold; only the imitation pauses);
3. ``hold``: dq = 0, when stage 1 itself failed (the caller holds the robot),

with the reason in ``IKResult.status``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from controller.qp import RELAXED, SOLVED, STOPPED, as_slice, make_backend
from controller.settings import IKSettings

_SYEVD = scipy.linalg.get_lapack_funcs("syevd", dtype=np.float64)

#: Outcomes of a tick, best first (module docstring).
FULL, PRIMARY, HOLD = "full", "primary", "hold"
#: Bounds may be exceeded by a solver by this much (or by the OSQP backend's tightening, if
#: larger) before its result is rejected, rad; the step is then clipped onto them, so the
#: bounds always hold exactly.
BOUND_TOLERANCE = 1e-6
#: Stage 1's time limit is the budget left, but never less than this fraction of the budget: a
#: tick that spent its budget stacking the tasks still gets its primary (its iteration cap
#: bounds it).
STAGE1_MIN_SHARE = 0.5


def lockstep_clock() -> float:
    """A budget clock for lockstep runs (a simulation that waits for the controller, tests):
    time stands still while the controller thinks, so every tick has its whole budget and a
    run's result never depends on the machine's load (the solvers' own wall-clock limits are
    lifted too: :data:`LOCKSTEP_SOLVER_LIMIT_S`)."""
    return 0.0


#: The QP solvers' own time limit in a lockstep run, s: their iteration caps bound them instead
#: (a wall-clock limit of the tick's budget let a loaded machine stop OSQP's stage 2 in a test
#: that passes on a quiet one).
LOCKSTEP_SOLVER_LIMIT_S = 1.0


@dataclass
class IKResult:
    """One tick's solution.

    Attributes:
        dq: (n,) the step in the IK's variables (a fresh array); zeros on ``hold``.
        dq_primary: (n,) stage 1's dq_1* (zeros on ``hold``).
        ok: a step was found (outcome ``full`` or ``primary``).
        status: ``"solved"`` or why the tick fell back (``"stage 2: iteration cap"``, ...).
        solve_time_s: wall time of both stages, s.
        iterations: the solver's iterations of (stage 1, stage 2).
        outcome: ``FULL``, ``PRIMARY`` or ``HOLD`` (module docstring).
        shortfall_m: how far stage 1 fell short of the inequality rows (m or rad per tick;
            0 when they all hold).
        reason: why the tick fell back, without numbers (``""`` for ``full``; e.g.
            ``"stage 2: iteration cap"``, ``"budget"``), for counting.
    """

    dq: np.ndarray
    dq_primary: np.ndarray
    ok: bool
    status: str
    solve_time_s: float
    iterations: tuple[int, int]
    outcome: str = FULL
    shortfall_m: float = 0.0
    reason: str = ""


class PrioritizedIK:
    """The two stages for fixed sizes, on the QP backend ``settings.qp_solver``.

    Args:
        n: number of variables (the active columns of v).
        m1: rows of the primary task (fixed; inactive rows are zero).
        m2: rows of the secondary task.
        bounded: (nb,) indices of the variables with bounds (the joints).
        settings: damping, solver, budget.
        n_inequalities: k, the rows of all hard inequalities together (fixed; several sources,
            e.g. self- and environment collision, are stacked row after row by :func:`solve_ik`).
        clock: the budget's clock, s, monotonic (``time.perf_counter``; a lockstep simulation
            or a test injects its own). ``solve_time_s`` is always wall time.
        n_primary_rows: rows of the primary tasks' row spaces (:func:`primary_row_count`), for
            stage 2's equality-row form; None: always the null-space basis.

    The buffers ``J1`` (m1, n), ``r1``, ``J2`` (m2, n), ``r2``, ``G`` (k, n), ``h`` (k,) may be
    filled in place and passed to :meth:`solve` (what :func:`solve_ik` does).
    """

    def __init__(self, n: int, m1: int, m2: int, bounded: np.ndarray, settings: IKSettings = IKSettings(),
                 n_inequalities: int = 0, clock: Callable[[], float] = time.perf_counter,
                 n_primary_rows: int | None = None):
        self.n, self.m1, self.m2 = int(n), int(m1), int(m2)
        self.n_ineq = k = int(n_inequalities)
        self.bounded = np.asarray(bounded, dtype=np.int64)
        self._b = as_slice(self.bounded)  # dq[self._b]: a view where the joints are contiguous
        self.settings = settings
        self.clock = clock
        self.backend = make_backend(settings.qp_solver, self.n, self.bounded, k, settings)
        self._bound_tolerance = max(BOUND_TOLERANCE, self.backend.tolerance)
        n = self.n
        self.J1 = np.zeros((m1, n))
        self.r1 = np.zeros(m1)
        self.J2 = np.zeros((m2, n))
        self.r2 = np.zeros(m2)
        #: the stacked inequalities G dq >= h of every source (``solve_ik``), (k, n) and (k,)
        self.G = np.zeros((k, n))
        self.h = np.full(k, -np.inf)
        self._hessian = np.zeros((n, n))
        self._gradient = np.zeros(n)
        self._basis = np.zeros((n, n))
        self._gram = np.zeros((n, n))
        self._free = np.zeros(n, dtype=bool)
        self._h2 = np.zeros((n, n))
        self._jtr2 = np.zeros(n)
        self._g2 = np.zeros(n)
        self._gb = np.zeros((k, n))
        self._h_reached = np.zeros(k)
        self._h2_low = np.zeros(k)
        #: (m_e, n) independent rows spanning J_1's (``solve_ik`` fills them), or None
        self.primary_rows = None if n_primary_rows is None else np.zeros((int(n_primary_rows), n))

    def _result(self, outcome: str, reason: str, status: str, start: float, iterations, dq=None, dq1=None,
                shortfall: float = 0.0) -> IKResult:
        zeros = np.zeros(self.n)
        return IKResult(zeros if dq is None else dq, zeros.copy() if dq1 is None else dq1, outcome != HOLD, status,
                        time.perf_counter() - start, iterations, outcome, shortfall, reason)

    def _solver_limit(self, seconds: float) -> float:
        """A solver's wall-clock limit: ``seconds`` of the budget, or none to speak of in lockstep."""
        return LOCKSTEP_SOLVER_LIMIT_S if self.clock is lockstep_clock else seconds

    def solve(self, J1: np.ndarray, r1: np.ndarray, J2: np.ndarray, r2: np.ndarray,
              lb: np.ndarray, ub: np.ndarray, damping1: float | None = None,
              damping2: float | None = None, G: np.ndarray | None = None,
              h: np.ndarray | None = None, deadline: float | None = None,
              primary_rows: np.ndarray | None = None, normal2: tuple | None = None) -> IKResult:
        """Both stages for one tick (see the module docstring).

        Args:
            J1, r1, J2, r2: the stacked tasks, (m1, n), (m1,), (m2, n), (m2,).
            lb, ub: bounds on dq[bounded] (lb <= ub).
            damping1, damping2: eps_1, eps_2 (default: the settings' floors).
            G, h: inequalities G dq >= h, (k, n) and (k,) (h = -inf: inactive), held in both
                stages as far as the bounds allow (module docstring).
            deadline: ``clock()`` time by which the tick must be done (default: now + the
                settings' ``tick_budget_s``).
            primary_rows: independent rows spanning J_1's row space (COM rows, the soles' frame
                Jacobians; :func:`solve_ik` stacks them when every primary task has them). With a
                backend that takes them (DAQP), stage 2 keeps J_1 dq = J_1 dq_1* as equality rows
                instead of moving in a null-space basis: the same problem without the eigen-
                decomposition (the basis remains the fallback if that solve fails).
            normal2: (J_2^T J_2 (n, n), J_2^T r_2 (n,)) given directly (the mesh task forms them
                without its rows); then J2 and r2 are not read and may be None.
        """
        s = self.settings
        n, k = self.n, self.n_ineq
        start = time.perf_counter()
        if deadline is None:
            deadline = self.clock() + s.tick_budget_s
        eps1 = s.damping_primary if damping1 is None else float(damping1)
        eps2 = s.damping_secondary if damping2 is None else float(damping2)
        if k and (G is None or h is None):
            G, h = self.G, np.full(k, -np.inf)

        # -- stage 1: the primary task under the bounds and the inequality rows
        np.matmul(J1.T, J1, out=self._gram)  # J_1^T J_1, also the null space's (stage 2)
        np.copyto(self._hessian, self._gram)
        self._hessian.flat[:: n + 1] += eps1
        np.matmul(r1, J1, out=self._gradient)
        np.negative(self._gradient, out=self._gradient)
        left = max(deadline - self.clock(), STAGE1_MIN_SHARE * s.tick_budget_s)
        first = self.backend.stage1(self._hessian, self._gradient, lb, ub, G, h, self._solver_limit(left))
        if first.status not in (SOLVED, RELAXED):
            return self._result(HOLD, f"stage 1: {first.status}", f"stage 1: {first.status} ({first.detail})", start,
                                (first.iterations, 0))
        dq1 = first.x
        dq1[self._b] = np.clip(dq1[self._b], lb, ub)  # exactly feasible for stage 2
        shortfall = 0.0
        if k:
            np.matmul(G, dq1, out=self._h_reached)
            shortfall = float((h - self._h_reached).max(initial=0.0))
            shortfall = shortfall if shortfall > BOUND_TOLERANCE else 0.0  # within the solver's tolerance
            np.minimum(h, self._h_reached, out=self._h_reached)  # what stage 2 must keep

        def primary_only(reason: str, status: str, iterations) -> IKResult:
            return self._result(PRIMARY, reason, status, start, iterations, dq1.copy(), dq1, shortfall)

        now = self.clock()
        if now >= deadline:
            spent = (now - deadline + s.tick_budget_s) * 1e3
            return primary_only("budget", f"stage 2 skipped: {spent:.2f} ms of the {s.tick_budget_s * 1e3:.2f} ms "
                                "budget spent", (first.iterations, 0))

        if normal2 is None:
            np.matmul(J2.T, J2, out=self._h2)
            np.matmul(r2, J2, out=self._jtr2)
            normal2 = (self._h2, self._jtr2)
        jtj2, jtr2 = normal2
        if primary_rows is not None and hasattr(self.backend, "stage2_rows"):
            result = self._stage2_rows(jtj2, jtr2, lb, ub, G, primary_rows, eps2, dq1, deadline, first, shortfall,
                                       start, J1)
            if result is not None:
                return result

        # -- stage 2: the secondary task in the primary's null space, bounds, inequality rows
        basis = self._null_space_basis()
        # cost ||J_2 (dq_1* + B w) - r_2||^2 + eps_2 ||dq_1* + B w||^2 (+ 1 on the unused w)
        np.matmul(basis.T, jtj2 @ basis, out=self._hessian)
        self._hessian.flat[:: n + 1] += np.where(self._free, eps2, 1.0)
        np.matmul(jtj2, dq1, out=self._g2)
        self._g2 -= jtr2
        self._g2 += eps2 * dq1
        np.matmul(self._g2, basis, out=self._gradient)
        h2 = None
        if k:
            np.matmul(G, basis, out=self._gb)
            h2 = self._h2_low  # G B w >= h_reached - G dq_1* (<= 0: w = 0 is feasible)
            np.subtract(self._h_reached, G @ dq1, out=h2)
            np.minimum(h2, 0.0, out=h2)
        second = self.backend.stage2(self._hessian, self._gradient, basis[self.bounded], lb - dq1[self._b],
                                     ub - dq1[self._b], self._gb, h2, self._solver_limit(deadline - self.clock()))
        iterations = (first.iterations, second.iterations)
        if second.status not in (SOLVED, STOPPED):
            return primary_only(f"stage 2: {second.status}", f"stage 2: {second.status} ({second.detail})", iterations)
        # dq_1* + B w keeps the primary exactly whatever stage 2's accuracy; only the bounds
        # and the rows need checking (an ADMM iterate may violate them slightly)
        dq = dq1 + basis @ second.x
        excess = self._bound_excess(dq, lb, ub)
        if excess > self._bound_tolerance:
            return primary_only("stage 2: bounds exceeded",
                                f"stage 2: bounds exceeded by {excess:.1e} ({second.detail})", iterations)
        dq[self._b] = np.clip(dq[self._b], lb, ub)
        below = self._row_shortfall(dq, G)
        if below > BOUND_TOLERANCE:
            return primary_only("stage 2: inequalities violated",
                                f"stage 2: inequalities violated by {below:.1e} ({second.detail})", iterations)
        status = SOLVED if second.status == SOLVED else f"solved (stage 2: {second.detail}, feasible iterate kept)"
        if shortfall:
            status += f"; inequalities relaxed by {shortfall:.1e}"
        return self._result(FULL, "", status, start, iterations, dq, dq1, shortfall)

    def _stage2_rows(self, jtj2, jtr2, lb, ub, G, E, eps2, dq1, deadline, first, shortfall, start, J1):
        """Stage 2 with E dq = E dq_1* as equality rows (see :meth:`solve`); None if it failed
        (the caller then solves in the null-space basis)."""
        n, k = self.n, self.n_ineq
        np.copyto(self._hessian, jtj2)
        self._hessian.flat[:: n + 1] += eps2
        np.negative(jtr2, out=self._gradient)
        second = self.backend.stage2_rows(self._hessian, self._gradient, E, E @ dq1, lb, ub, G,
                                          self._h_reached if k else None, self._solver_limit(deadline - self.clock()))
        if second.status != SOLVED:
            return None
        dq = second.x
        excess, below = self._bound_excess(dq, lb, ub), self._row_shortfall(dq, G)
        drift = float(np.abs(J1 @ (dq - dq1)).max(initial=0.0))  # the primary, kept?
        if excess > self._bound_tolerance or drift > BOUND_TOLERANCE or below > BOUND_TOLERANCE:
            return None
        dq[self._b] = np.clip(dq[self._b], lb, ub)
        status = SOLVED if not shortfall else f"{SOLVED}; inequalities relaxed by {shortfall:.1e}"
        return self._result(FULL, "", status, start, (first.iterations, second.iterations), dq, dq1, shortfall)

    def _bound_excess(self, dq, lb, ub) -> float:
        """How far a stage-2 step passes its bounds (rad per tick)."""
        step = dq[self._b]
        return max(float((lb - step).max(initial=0.0)), float((step - ub).max(initial=0.0)))

    def _row_shortfall(self, dq, G) -> float:
        """How far a stage-2 step falls below the inequality rows stage 1 reached (``_h_reached``)."""
        return float((self._h_reached - G @ dq).max(initial=0.0)) if self.n_ineq else 0.0

    def _null_space_basis(self) -> np.ndarray:
        """B (n, n): J_1's right singular vectors with s <= tolerance, other columns zero
        (from ``_gram`` = J_1^T J_1, which stage 1 computed; it is overwritten).

        From the eigen-decomposition of J_1^T J_1 (eigenvalues s^2, accurate to ~1e-16 s_max^2,
        far below the tolerance's square), by LAPACK's dsyevd called directly: scipy's ``eigh``
        wrapper doubled its cost on these 40 x 40 matrices (123 vs 214 us, measured side by side).
        """
        eigenvalues, vectors, info = _SYEVD(self._gram, compute_v=1, lower=1, overwrite_a=1)
        if info != 0:  # LAPACK did not converge: no direction is trusted free (stage 2 keeps stage 1)
            self._free[:] = False
            self._basis[:] = 0.0
            return self._basis
        cutoff = self.settings.rank_tolerance * max(1.0, float(np.sqrt(max(eigenvalues[-1], 0.0))))
        np.less_equal(eigenvalues, cutoff * cutoff, out=self._free)
        np.multiply(vectors, self._free, out=self._basis)
        return self._basis


def _put_columns(matrix: np.ndarray, columns: np.ndarray | None, out: np.ndarray) -> None:
    """out[:] = matrix restricted to ``columns`` of v (all of them if None)."""
    if columns is None:
        out[:] = matrix
    else:
        np.take(matrix, columns, axis=1, out=out)


def stack_tasks(kin, q: np.ndarray, tasks: Sequence, columns: np.ndarray | None,
                jacobian_out: np.ndarray, command_out: np.ndarray) -> float:
    """Write the tasks' commands and Jacobians (restricted to ``columns`` of v) row after row.

    Returns:
        The residual-proportional damping sum_t mu_t |r_t| of these tasks (``task.lm_damping``).
    """
    row = 0
    damping = 0.0
    for task in tasks:
        command, jac = task.compute(kin, q)
        dim = len(command)
        command_out[row:row + dim] = command
        _put_columns(jac, columns, jacobian_out[row:row + dim])
        mu = getattr(task, "lm_damping", 0.0)
        if mu:
            damping += mu * float(np.sqrt(command @ command))
        row += dim
    if row != len(command_out):
        raise ValueError(f"tasks have {row} rows, the solver expects {len(command_out)}")
    return damping


def stack_inequalities(sources: Sequence, columns: np.ndarray | None, G_out: np.ndarray,
                       h_out: np.ndarray) -> None:
    """Write the sources' velocity-damper rows ``compute_inequality() -> (G, h)`` (restricted to
    ``columns`` of v) row after row into the fixed-size G_out, h_out (the QP keeps its sparsity:
    inactive rows are zero with h = -inf)."""
    row = 0
    for source in sources:
        G, h = source.compute_inequality()
        dim = len(h)
        h_out[row:row + dim] = h
        _put_columns(G, columns, G_out[row:row + dim])
        row += dim
    if row != len(h_out):
        raise ValueError(f"inequality sources have {row} rows, the solver expects {len(h_out)}")


def solve_ik(kin, q: np.ndarray, primary: Sequence, secondary: Sequence, limits, solver: PrioritizedIK,
             columns: np.ndarray | None = None, inequality=None, deadline: float | None = None) -> IKResult:
    """Assemble the stacked primary/secondary tasks and the bounds at q, and solve.

    Each stage's damping is eps_k = floor_k + sum_t mu_t |r_t| over its tasks (``lm_damping``
    mu_t, the settings' floors ``damping_primary`` / ``damping_secondary``): a target that
    cannot be reached leaves a residual r, and the fixed point there is stable only if
    eps > |r| x (the task's curvature) / 2, so the damping grows with the residual
    (Levenberg-Marquardt style, cf. Sugihara 2011) and vanishes when the task is met.

    Args:
        kin: kinematics already updated at q (``kin.update(q)``).
        q: the configuration (pinocchio q).
        primary, secondary: tasks (:mod:`controller.tasks`); eq. 13-14 stack the primary.
        limits: :class:`controller.limits.JointLimits` for the same ``columns``.
        solver: the :class:`PrioritizedIK` sized for these tasks.
        columns: indices into v of the variables (None: all of v).
        inequality: one task with ``compute_inequality() -> (G, h)`` (the self-collision
            velocity damper) or a sequence of them (self- and environment collision), stacked
            in order into ``solver.n_ineq`` rows; evaluated after the primary tasks at this tick.
        deadline: ``solver.clock()`` time by which the tick must be done (default: the
            settings' budget from the start of the solve).

    Returns:
        The step in the variables; scatter it into v (zeros elsewhere) and integrate.
    """
    mu1 = stack_tasks(kin, q, primary, columns, solver.J1, solver.r1)
    normal2 = None
    if len(secondary) == 1 and hasattr(secondary[0], "compute_normal_equations"):
        # the mesh's E rows are never formed: the QP only needs J_2^T J_2 and J_2^T r_2
        jtj2, jtr2, residual = secondary[0].compute_normal_equations(kin, q, columns)
        normal2 = (jtj2, jtr2)
        mu2 = getattr(secondary[0], "lm_damping", 0.0) * residual
    else:
        mu2 = stack_tasks(kin, q, secondary, columns, solver.J2, solver.r2)
    lb, ub = limits.compute_bounds(q)
    s = solver.settings
    G = h = None
    if inequality is not None and solver.n_ineq:
        sources = inequality if isinstance(inequality, (list, tuple)) else (inequality,)
        stack_inequalities(sources, columns, solver.G, solver.h)
        G, h = solver.G, solver.h
    rows = None
    if solver.primary_rows is not None:
        _stack_row_spaces(primary, columns, solver.primary_rows)
        rows = solver.primary_rows
    return solver.solve(solver.J1, solver.r1, solver.J2, solver.r2, lb, ub,
                        s.damping_primary + mu1, s.damping_secondary + mu2, G, h, deadline, rows, normal2)


def primary_row_count(primary: Sequence) -> int | None:
    """Rows of the primary tasks' ``row_space()`` together, or None if a task has none."""
    dims = [getattr(task, "row_space_dim", None) for task in primary]
    return None if any(d is None for d in dims) else int(sum(dims))


def _stack_row_spaces(primary: Sequence, columns: np.ndarray | None, out: np.ndarray) -> None:
    row = 0
    for task in primary:
        rows = task.row_space()
        _put_columns(rows, columns, out[row:row + len(rows)])
        row += len(rows)


def damped_pinv(jac: np.ndarray, damping: float, rank_tolerance: float = 1e-6) -> np.ndarray:
    """J# = J^T (J J^T + eps E)^-1, or the rank-truncated pseudoinverse when eps = 0."""
    u, sv, vt = np.linalg.svd(jac, full_matrices=False)
    if damping > 0:
        inv = sv / (sv**2 + damping)
    else:
        cutoff = rank_tolerance * max(1.0, sv[0] if len(sv) else 0.0)
        inv = np.where(sv > cutoff, 1.0 / np.where(sv > cutoff, sv, 1.0), 0.0)
    return (vt.T * inv) @ u.T


def solve_ik_pinv(J1: np.ndarray, r1: np.ndarray, J2: np.ndarray, r2: np.ndarray,
                  damping_primary: float = 0.0, damping_secondary: float = 0.0,
                  rank_tolerance: float = 1e-6) -> np.ndarray:
    """Eq. 10 in plain numpy, no inequalities: the reference for :class:`PrioritizedIK`.

        dq = J_1# r_1 + (J_2 (E - J_1+ J_1))# (r_2 - J_2 J_1# r_1)

    J_1# and (J_2 N_1)# are damped (eps = the stages' damping, 0 = exact); the projector uses
    the exact rank-truncated J_1+ so that N_1 = E - J_1+ J_1 is a true null-space projector.
    """
    dq1 = damped_pinv(J1, damping_primary, rank_tolerance) @ r1
    null = np.eye(J1.shape[1]) - damped_pinv(J1, 0.0, rank_tolerance) @ J1
    j2n = J2 @ null
    return dq1 + damped_pinv(j2n, damping_secondary, rank_tolerance) @ (r2 - J2 @ dq1)
