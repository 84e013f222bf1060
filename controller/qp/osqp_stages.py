"""Both IK stages as sparse QPs for OSQP (ADMM), the project's first solver, kept as an option.

Set up once with a fixed sparsity (dense upper-triangular P, the rows [inequalities; bound
rows; anchor], explicit zeros kept) and only updated per tick (``update(Px=, Ax=, q=, l=,
u=)``), warm-started, polished. ADMM iterates are accurate to ``osqp_eps``, so the inequality
rows are tightened by ``TIGHTENING`` x eps for the QP and an iterate within the tolerance
still meets the true h.

Both QPs carry one extra decoupled variable z (cost z^2/2 - z, constraint z = 0) whose
constraint is always active: OSQP 1.x prints "Polishing not needed - no active set detected"
on every solve without an active constraint, whatever ``verbose`` says (osqp/osqp#785),
which would flood a 200 Hz service's stdout.

Stage 1 is strict (only OSQP_SOLVED counts: its result is the primary everything keeps, and
an inaccurate balance step can slide a foot); stage 2 is lenient (an inaccurate or capped
iterate is ``STOPPED``: the caller keeps it if it meets the bounds, since it only changes how
well the secondary is met). A push-out row (h > 0) the bounds forbid makes stage 1 infeasible;
it is then solved once more with those rows relaxed to h <= 0 (``RELAXED``).
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from controller.qp import RELAXED, SOLVED, STOPPED, StageSolution

_STATUS = osqp.SolverStatus
#: OSQP's infinity (bounds beyond it are treated as none).
OSQP_INFINITY = 1e30
#: OSQP's proximal regularisation (default 1e-6): it must stay well below the smallest
#: damping, else polishing stops short of the exact solution (errors of a few % at eps = 1e-6).
OSQP_SIGMA = 1e-8
#: The QPs see the inequalities G dq >= h tightened by this many times OSQP's tolerance (m or rad
#: per tick), so that an ADMM iterate within the tolerance still meets the true h when
#: polishing cannot pin the active set (dampers sitting at their margin are degenerate: ADMM
#: needed up to ~1000 iterations for 1e-6 there).
TIGHTENING = 2.0
_FAILURES = {
    _STATUS.OSQP_MAX_ITER_REACHED: "iteration cap",
    _STATUS.OSQP_TIME_LIMIT_REACHED: "time limit",
    _STATUS.OSQP_PRIMAL_INFEASIBLE: "infeasible",
    _STATUS.OSQP_PRIMAL_INFEASIBLE_INACCURATE: "infeasible",
}
_USABLE_ITERATES = (_STATUS.OSQP_SOLVED_INACCURATE, _STATUS.OSQP_MAX_ITER_REACHED, _STATUS.OSQP_TIME_LIMIT_REACHED)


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


class OsqpStages:
    """Two OSQP problems, set up once for (n variables, ``bounded`` joints, k inequality rows)."""

    def __init__(self, n: int, bounded: np.ndarray, n_inequalities: int, settings):
        self.n, self.k = int(n), int(n_inequalities)
        self.bounded = np.asarray(bounded, dtype=np.int64)
        self._tighten = TIGHTENING * settings.osqp_eps
        #: how far an iterate may pass a bound before it is rejected: ADMM's accuracy
        self.tolerance = max(1e-6, self._tighten)
        n, k, nb = self.n, self.k, len(self.bounded)
        size = n + 1  # + the anchor variable z
        p_rows, p_indptr, self._p_flat = _dense_triu_csc(size)
        p_cols = np.concatenate([np.full(j + 1, j) for j in range(size)])
        p_matrix = sp.csc_matrix((np.where(p_rows == p_cols, 1.0, 0.0), p_rows, p_indptr), shape=(size, size))
        self._hessian = np.zeros((size, size))
        self._hessian[n, n] = 1.0
        self._px = np.zeros(len(p_rows))
        self._q = np.zeros(size)
        self._q[n] = -1.0
        rows_b = np.append(self.bounded, n)  # bound rows, then the anchor row z = 0
        # constraint rows of both stages: [inequalities (k); bounds (nb); anchor]
        self._lb = np.zeros(k + nb + 1)
        self._ub = np.zeros(k + nb + 1)
        self._ub[:k] = np.inf
        self._relaxed = np.zeros(k)
        osqp_settings = dict(verbose=False, warm_starting=True, polishing=True, eps_abs=settings.osqp_eps,
                             eps_rel=settings.osqp_eps, max_iter=settings.osqp_max_iter, polish_refine_iter=10,
                             sigma=OSQP_SIGMA, time_limit=1.0)
        a1, self._a1_flat = _stacked_csc(size, k, rows_b)
        self._a1_work = np.zeros((k + nb + 1, size))
        self._a1_work[np.arange(k, k + nb + 1), rows_b] = 1.0
        self._a1x = np.take(self._a1_work, self._a1_flat)
        self._stage1 = osqp.OSQP()
        self._stage1.setup(p_matrix.copy(), self._q.copy(), a1, -np.ones(k + nb + 1), np.ones(k + nb + 1),
                           **osqp_settings)
        a2, self._a2_flat = _stacked_csc(size, k + nb, np.array([n]))
        self._a2_work = np.zeros((k + nb + 1, size))
        self._a2_work[k + nb, n] = 1.0
        self._a2_work[k:k + nb, :n] = np.eye(n)[self.bounded]
        self._a2x = np.zeros(len(self._a2_flat))
        a2.data[:] = np.take(self._a2_work, self._a2_flat)
        self._stage2 = osqp.OSQP()
        self._stage2.setup(p_matrix.copy(), self._q.copy(), a2, -np.ones(k + nb + 1), np.ones(k + nb + 1),
                           **osqp_settings)

    def set_iteration_cap(self, iterations: int) -> None:
        """OSQP's iteration cap of both stages (``IKSettings.osqp_max_iter`` at construction)."""
        self._stage1.update_settings(max_iter=int(iterations))
        self._stage2.update_settings(max_iter=int(iterations))

    def _cost(self, H, f) -> np.ndarray:
        n = self.n
        self._hessian[:n, :n] = H
        self._q[:n] = f
        return np.take(self._hessian, self._p_flat, out=self._px)

    def _run(self, problem, time_limit: float):
        problem.update_settings(time_limit=max(float(time_limit), 1e-6))
        result = problem.solve(raise_error=False)
        return result, result.info.status_val, int(result.info.iter)

    def stage1(self, H, f, lb, ub, G, h, time_limit: float) -> StageSolution:
        """min 1/2 dq^T H dq + f^T dq, lb <= dq[bounded] <= ub, G dq >= h (h > 0 rows relaxed if
        they make the problem infeasible)."""
        k, nb = self.k, len(self.bounded)
        px = self._cost(H, f)
        self._lb[k:k + nb] = lb
        self._ub[k:k + nb] = ub
        if k:
            self._a1_work[:k, :self.n] = G
            np.take(self._a1_work, self._a1_flat, out=self._a1x)
            np.add(h, self._tighten, out=self._lb[:k])
            self._stage1.update(Px=px, Ax=self._a1x, q=self._q, l=self._lb, u=self._ub)
        else:
            self._stage1.update(Px=px, q=self._q, l=self._lb, u=self._ub)
        result, status, iterations = self._run(self._stage1, time_limit)
        relaxed = False
        if _FAILURES.get(status) == "infeasible" and k and np.any(h > 0):
            np.minimum(h, 0.0, out=self._relaxed)
            np.add(self._relaxed, self._tighten, out=self._lb[:k])
            self._stage1.update(l=self._lb)
            result, status, more = self._run(self._stage1, time_limit)
            iterations += more
            relaxed = True
        x = np.array(result.x[:self.n])
        if status == _STATUS.OSQP_SOLVED and np.all(np.isfinite(x)):
            return StageSolution(x, RELAXED if relaxed else SOLVED, result.info.status, iterations)
        return StageSolution(x, _FAILURES.get(status, "failed"), result.info.status, iterations)

    def stage2(self, H, f, basis_bounded, lb, ub, GB, h, time_limit: float) -> StageSolution:
        """min 1/2 w^T H w + f^T w, lb <= B[bounded] w <= ub, G B w >= h (hard; h <= 0)."""
        k, nb, n = self.k, len(self.bounded), self.n
        self._cost(H, f)
        self._a2_work[k:k + nb, :n] = basis_bounded
        if k:
            self._a2_work[:k, :n] = GB
            np.add(h, self._tighten, out=self._lb[:k])
            np.minimum(self._lb[:k], 0.0, out=self._lb[:k])  # w = 0 stays feasible
        np.take(self._a2_work, self._a2_flat, out=self._a2x)
        self._lb[k:k + nb] = lb
        self._ub[k:k + nb] = ub
        self._stage2.update(Px=self._px, Ax=self._a2x, q=self._q, l=self._lb, u=self._ub)
        result, status, iterations = self._run(self._stage2, time_limit)
        x = np.array(result.x[:n])
        if not np.all(np.isfinite(x)):
            return StageSolution(x, "non-finite solution", result.info.status, iterations)
        if status == _STATUS.OSQP_SOLVED:
            return StageSolution(x, SOLVED, result.info.status, iterations)
        if status in _USABLE_ITERATES:
            return StageSolution(x, STOPPED, result.info.status, iterations)
        return StageSolution(x, _FAILURES.get(status, "failed"), result.info.status, iterations)
