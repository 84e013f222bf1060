"""Two-stage prioritized differential IK with hard bounds (paper eq. 9-10).

Per tick, with the stacked primary (J_1, r_1) and secondary (J_2, r_2) tasks of
:mod:`controller.tasks` and the step bounds lb <= dq_b <= ub of :mod:`controller.limits`
(dq = the tangent step of one tick, in the IK's variables):

    stage 1:  dq_1* = argmin ||J_1 dq - r_1||^2 + eps_1 ||dq||^2     s.t. bounds
    stage 2:  dq*   = argmin ||J_2 dq - r_2||^2 + eps_2 ||dq||^2     s.t. J_1 dq = J_1 dq_1*,
                                                                       bounds

Without an active bound this is eq. 10 with damped pseudoinverses (see :func:`solve_ik_pinv`,
the plain numpy reference); with active bounds it is the standard lexicographic QP form of
eq. 10 (the paper's "inequality constraints as described in [13]"), needed because the
pseudoinverse form cannot respect inequalities. The secondary never changes the primary's
result: J_1 dq* = J_1 dq_1* up to the solver tolerance.

Near singularities only damping regularises (no singular-robust additive term that pulls
the joints and makes them drift, paper sec. II-D): |dq| <= |r| / (2 sqrt(eps)) per stage. The
damping grows with the residual (eps = floor + mu |r|, see :func:`solve_ik`) so that at a
target out of reach the iteration converges instead of wandering.

The equality J_1 dq = J_1 dq_1* is imposed exactly by solving stage 2 in the primary's
null space: dq = dq_1* + B w with B the right singular vectors of J_1 whose singular values
are negligible (``IKSettings.rank_tolerance``; the other columns of B are zero), so that
only the bounds remain as constraints on w. This is robust when J_1 has redundant or zero
rows (inactive collision pairs; 18 feet rows of rank 12) and much better conditioned for
ADMM than equality rows.

Both stages are OSQP problems set up once with a fixed sparsity (dense upper-triangular P,
identity bound rows for stage 1, dense null-space bound rows for stage 2, explicit zeros
kept) and only updated per tick (``update(Px=..., Ax=..., q=..., l=..., u=...)``),
warm-started, polished.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.linalg
import scipy.sparse as sp

from controller.settings import IKSettings

_SOLVED = osqp.SolverStatus.OSQP_SOLVED
#: Stage-2 outcomes whose iterate is still a valid step if it respects the bounds (ADMM stalls
#: on degenerate faces when stage 1 saturates most bounds; the primary is kept regardless).
_USABLE = (
    osqp.SolverStatus.OSQP_SOLVED,
    osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
    osqp.SolverStatus.OSQP_MAX_ITER_REACHED,
    osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED,
)
#: OSQP's infinity (bounds beyond it are treated as none).
OSQP_INFINITY = 1e30
#: OSQP's proximal regularisation (default 1e-6): it must stay well below the smallest
#: damping, else polishing stops short of the exact solution (errors of a few % at eps = 1e-6).
OSQP_SIGMA = 1e-8
#: Bounds may be exceeded by the solver by this much (or by TIGHTENING x osqp_eps, if larger:
#: an ADMM iterate's accuracy) before the result is rejected, rad; the step is then clipped
#: onto them, so the bounds always hold exactly.
BOUND_TOLERANCE = 1e-6
#: The QPs see the inequalities G dq >= h tightened by this many times OSQP's tolerance (m or rad
#: per tick), so that an ADMM iterate within the tolerance still meets the true h (checked after
#: stage 2) when polishing cannot pin the active set (dampers sitting at their margin are
#: degenerate: ADMM needed up to ~1000 iterations for 1e-6 there).
TIGHTENING = 2.0


@dataclass
class IKResult:
    """One tick's solution.

    Attributes:
        dq: (n,) the step in the IK's variables (a fresh array); zeros when not ``ok``.
        dq_primary: (n,) stage 1's dq_1*.
        ok: stage 1 solved and the step is finite and within the bounds (stage 2 may have
            stopped early at a feasible iterate: the status then says so).
        status: ``"solved"``, ``"solved (stage 2: ..., feasible iterate kept)"`` or what
            failed (``"stage 1: <osqp status>"``, ...).
        solve_time_s: wall time of both QPs, s.
        iterations: ADMM iterations of (stage 1, stage 2).
    """

    dq: np.ndarray
    dq_primary: np.ndarray
    ok: bool
    status: str
    solve_time_s: float
    iterations: tuple[int, int]


def _dense_triu_csc(n: int):
    """CSC pattern of a dense n x n upper triangle and its entries' flat (row-major) indices."""
    rows = np.concatenate([np.arange(j + 1) for j in range(n)]).astype(np.int64)
    cols = np.concatenate([np.full(j + 1, j) for j in range(n)]).astype(np.int64)
    indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))]).astype(np.int64)
    return rows, indptr, rows * n + cols


def _stacked_csc(n: int, dense_rows: int, bounded: np.ndarray):
    """CSC pattern of [dense (dense_rows x n); identity rows on ``bounded``].

    Returns the matrix (dense block zero, identity ones) and the flat (row-major) index, in
    a (dense_rows + nb) x n work matrix, of every stored entry in CSC order.
    """
    nb = len(bounded)
    indices, indptr, flat, data = [], [0], [], []
    for j in range(n):
        col_rows = list(range(dense_rows)) + [dense_rows + k for k in np.flatnonzero(bounded == j)]
        indices += col_rows
        flat += [r * n + j for r in col_rows]
        data += [0.0] * dense_rows + [1.0] * (len(col_rows) - dense_rows)
        indptr.append(len(indices))
    matrix = sp.csc_matrix(
        (np.array(data), np.array(indices, dtype=np.int64), np.array(indptr, dtype=np.int64)),
        shape=(dense_rows + nb, n),
    )
    return matrix, np.array(flat, dtype=np.int64)


class PrioritizedIK:
    """The two OSQP problems, set up once for fixed sizes.

    Args:
        n: number of variables (the active columns of v).
        m1: rows of the primary task (fixed; inactive rows are zero).
        m2: rows of the secondary task.
        bounded: (nb,) indices of the variables with bounds (the joints).
        settings: damping, tolerances.

        n_inequalities: k, the rows of all hard inequalities together (fixed; several sources,
            e.g. self- and environment collision, are stacked row after row by :func:`solve_ik`).

    The buffers ``J1`` (m1, n), ``r1``, ``J2`` (m2, n), ``r2``, ``G`` (k, n), ``h`` (k,) may be
    filled in place and passed to :meth:`solve` (what :func:`solve_ik` does).

    Both QPs carry one extra decoupled variable z (cost z^2/2 - z, constraint z = 0) whose
    constraint is always active: OSQP 1.x prints "Polishing not needed - no active set
    detected" on every solve without an active constraint, whatever ``verbose`` says
    (osqp/osqp#785), which would flood a 200 Hz service's stdout.
    """

    def __init__(self, n: int, m1: int, m2: int, bounded: np.ndarray, settings: IKSettings = IKSettings(),
                 n_inequalities: int = 0):
        self.n, self.m1, self.m2 = int(n), int(m1), int(m2)
        self.n_ineq = k = int(n_inequalities)
        self.bounded = np.asarray(bounded, dtype=np.int64)
        self.settings = settings
        self._tighten = TIGHTENING * settings.osqp_eps
        n, nb = self.n, len(self.bounded)
        size = n + 1  # + the anchor variable z
        self.J1 = np.zeros((m1, n))
        self.r1 = np.zeros(m1)
        self.J2 = np.zeros((m2, n))
        self.r2 = np.zeros(m2)
        #: the stacked inequalities G dq >= h of every source (``solve_ik``), (k, n) and (k,)
        self.G = np.zeros((k, n))
        self.h = np.full(k, -np.inf)

        p_rows, p_indptr, self._p_flat = _dense_triu_csc(size)
        p_cols = np.concatenate([np.full(j + 1, j) for j in range(size)])
        p_matrix = sp.csc_matrix((np.where(p_rows == p_cols, 1.0, 0.0), p_rows, p_indptr), shape=(size, size))
        self._hessian = np.zeros((size, size))
        self._hessian[n, n] = 1.0
        self._px = np.zeros(len(p_rows))
        self._q = np.zeros(size)
        self._q[n] = -1.0
        rows_b = np.append(self.bounded, n)  # bound rows, then the anchor row z = 0
        # constraint rows of both stages: [inequalities G dq >= h (k); bounds (nb); anchor]
        self._lb = np.zeros(k + nb + 1)
        self._ub = np.zeros(k + nb + 1)
        self._ub[:k] = np.inf

        osqp_settings = dict(
            verbose=False,
            warm_starting=True,
            polishing=True,
            eps_abs=settings.osqp_eps,
            eps_rel=settings.osqp_eps,
            max_iter=settings.osqp_max_iter,
            polish_refine_iter=10,
            sigma=OSQP_SIGMA,
        )
        if settings.osqp_time_limit_s > 0:
            osqp_settings["time_limit"] = settings.osqp_time_limit_s
        a1, self._a1_flat = _stacked_csc(size, k, rows_b)
        self._a1_work = np.zeros((k + nb + 1, size))
        self._a1_work[np.arange(k, k + nb + 1), rows_b] = 1.0
        self._a1x = np.take(self._a1_work, self._a1_flat)
        self._stage1 = osqp.OSQP()
        self._stage1.setup(p_matrix.copy(), self._q.copy(), a1, -np.ones(k + nb + 1), np.ones(k + nb + 1),
                           **osqp_settings)

        # stage 2 in the primary's null space: dq = dq_1* + B w, B = the right singular vectors
        # of J_1 with negligible singular values (other columns zero); A = [B_bounded; anchor]
        a2, self._a2_flat = _stacked_csc(size, k + nb, np.array([n]))
        self._a2_work = np.zeros((k + nb + 1, size))
        self._a2_work[k + nb, n] = 1.0
        self._a2x = np.zeros(len(self._a2_flat))
        self._basis = np.zeros((n, n))
        self._gram = np.zeros((n, n))
        self._free = np.zeros(n, dtype=bool)
        self._h2 = np.zeros((n, n))
        self._g2 = np.zeros(n)
        self._a2_work[k:k + nb, :n] = np.eye(n)[self.bounded]
        a2.data[:] = np.take(self._a2_work, self._a2_flat)
        self._stage2 = osqp.OSQP()
        self._stage2.setup(p_matrix.copy(), self._q.copy(), a2, -np.ones(k + nb + 1), np.ones(k + nb + 1),
                           **osqp_settings)

    def _update_cost(self, jac: np.ndarray, command: np.ndarray, damping: float) -> np.ndarray:
        n = self.n
        np.matmul(jac.T, jac, out=self._hessian[:n, :n])
        self._hessian.flat[: n * (n + 2): n + 2] += damping  # diagonal of the n x n block
        np.matmul(command, jac, out=self._q[:n])
        np.negative(self._q[:n], out=self._q[:n])
        return np.take(self._hessian, self._p_flat, out=self._px)

    def solve(self, J1: np.ndarray, r1: np.ndarray, J2: np.ndarray, r2: np.ndarray,
              lb: np.ndarray, ub: np.ndarray, damping1: float | None = None,
              damping2: float | None = None, G: np.ndarray | None = None,
              h: np.ndarray | None = None) -> IKResult:
        """Both stages for one tick (see the module docstring).

        Args:
            J1, r1, J2, r2: the stacked tasks, (m1, n), (m1,), (m2, n), (m2,).
            lb, ub: bounds on dq[bounded].
            damping1, damping2: eps_1, eps_2 (default: the settings' floors).
            G, h: hard inequalities G dq >= h, (k, n) and (k,) (h = -inf: inactive), held in
                both stages. With h <= 0 (velocity dampers) dq = 0 satisfies them and stage 1 is
                always feasible; h > 0 (eq. 17's push-out in the inequality form) asks for a
                motion, and if the bounds forbid it stage 1 fails and the controller holds.
        """
        s = self.settings
        n = self.n
        eps1 = s.damping_primary if damping1 is None else float(damping1)
        eps2 = s.damping_secondary if damping2 is None else float(damping2)
        start = time.perf_counter()
        zeros = np.zeros(n)
        k, nb = self.n_ineq, len(self.bounded)
        if k:
            self._a1_work[:k, :n] = G
            np.take(self._a1_work, self._a1_flat, out=self._a1x)
            np.add(h, self._tighten, out=self._lb[:k])
        self._lb[k:k + nb] = lb
        self._ub[k:k + nb] = ub

        # -- stage 1: primary task under the bounds (and the inequalities)
        px = self._update_cost(J1, r1, eps1)
        if k:
            self._stage1.update(Px=px, Ax=self._a1x, q=self._q, l=self._lb, u=self._ub)
        else:
            self._stage1.update(Px=px, q=self._q, l=self._lb, u=self._ub)
        res1 = self._stage1.solve(raise_error=False)
        it1 = int(res1.info.iter)
        if res1.info.status_val != _SOLVED or not np.all(np.isfinite(res1.x)):
            return IKResult(zeros, zeros.copy(), False, f"stage 1: {res1.info.status}",
                            time.perf_counter() - start, (it1, 0))
        dq1 = np.array(res1.x[:n])
        dq1[self.bounded] = np.clip(dq1[self.bounded], lb, ub)  # exactly feasible for stage 2

        # -- stage 2: secondary task in the primary's null space, bounds
        basis = self._null_space_basis(J1)
        # cost ||J_2 (dq_1* + B w) - r_2||^2 + eps_2 ||dq_1* + B w||^2 (+ eps_2 on the unused w)
        np.matmul(J2.T, J2, out=self._h2)
        hb = self._h2 @ basis
        np.matmul(basis.T, hb, out=self._hessian[:n, :n])
        # eps_2 on the free directions; 1 on the unused w (zero columns of B: they move nothing)
        self._hessian.flat[: n * (n + 2): n + 2] += np.where(self._free, eps2, 1.0)
        np.take(self._hessian, self._p_flat, out=self._px)
        np.matmul(J2.T, J2 @ dq1 - r2, out=self._g2)
        self._g2 += eps2 * dq1
        np.matmul(self._g2, basis, out=self._q[:n])
        self._a2_work[k:k + nb, :n] = basis[self.bounded]
        if k:
            np.matmul(G, basis, out=self._a2_work[:k, :n])
            # dq_1* meets G dq >= h up to ADMM accuracy; w = 0 must stay feasible
            self._lb[:k] = np.minimum(h + self._tighten - G @ dq1, 0.0)
        np.take(self._a2_work, self._a2_flat, out=self._a2x)
        self._lb[k:k + nb] = lb - dq1[self.bounded]
        self._ub[k:k + nb] = ub - dq1[self.bounded]
        self._stage2.update(Px=self._px, Ax=self._a2x, q=self._q, l=self._lb, u=self._ub)
        res2 = self._stage2.solve(raise_error=False)
        it2 = int(res2.info.iter)
        elapsed = time.perf_counter() - start
        status2 = res2.info.status_val
        if status2 not in _USABLE or not np.all(np.isfinite(res2.x)):
            return IKResult(zeros, dq1, False, f"stage 2: {res2.info.status}", elapsed, (it1, it2))
        # whatever stage 2's accuracy, dq_1* + B w keeps the primary exactly; only the bounds
        # need checking (ADMM iterates may violate them slightly)
        dq = dq1 + basis @ res2.x[:n]
        step = dq[self.bounded]
        excess = max(float(np.max(lb - step, initial=0.0)), float(np.max(step - ub, initial=0.0)))
        if excess > max(BOUND_TOLERANCE, self._tighten):
            return IKResult(zeros, dq1, False, f"stage 2: {res2.info.status}, bounds exceeded by {excess:.1e}",
                            elapsed, (it1, it2))
        dq[self.bounded] = np.clip(dq[self.bounded], lb, ub)
        if k:
            shortfall = float(np.max(h - G @ dq, initial=0.0))
            if shortfall > BOUND_TOLERANCE:
                return IKResult(zeros, dq1, False, f"stage 2: inequalities violated by {shortfall:.1e}",
                                elapsed, (it1, it2))
        status = "solved" if status2 == _SOLVED else f"solved (stage 2: {res2.info.status}, feasible iterate kept)"
        return IKResult(dq, dq1, True, status, elapsed, (it1, it2))

    def _null_space_basis(self, J1: np.ndarray) -> np.ndarray:
        """B (n, n): J_1's right singular vectors with s <= tolerance, other columns zero.

        From the eigen-decomposition of J_1^T J_1 (eigenvalues s^2, accurate to ~1e-16 s_max^2,
        far below the tolerance's square).
        """
        np.matmul(J1.T, J1, out=self._gram)
        eigenvalues, vectors = scipy.linalg.eigh(self._gram, overwrite_a=True, check_finite=False)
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
             columns: np.ndarray | None = None, inequality=None) -> IKResult:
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

    Returns:
        The step in the variables; scatter it into v (zeros elsewhere) and integrate.
    """
    mu1 = stack_tasks(kin, q, primary, columns, solver.J1, solver.r1)
    mu2 = stack_tasks(kin, q, secondary, columns, solver.J2, solver.r2)
    lb, ub = limits.compute_bounds(q)
    s = solver.settings
    G = h = None
    if inequality is not None and solver.n_ineq:
        sources = inequality if isinstance(inequality, (list, tuple)) else (inequality,)
        stack_inequalities(sources, columns, solver.G, solver.h)
        G, h = solver.G, solver.h
    return solver.solve(solver.J1, solver.r1, solver.J2, solver.r2, lb, ub,
                        s.damping_primary + mu1, s.damping_secondary + mu2, G, h)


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
