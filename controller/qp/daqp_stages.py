"""Both IK stages as dense QPs for DAQP (a dual active-set solver, Arnstrom et al. 2022).

Stage 1 (variables dq, n): the joints' step bounds are DAQP's simple bounds (the base's are
infinite), the inequality rows ``G dq >= h`` are soft constraints with an exact penalty:

    min 1/2 dq^T H dq + f^T dq + w sum_i s_i + 1/(2 rho) sum_i s_i^2
    s.t. lb <= dq[bounded] <= ub,  G dq + s >= h,  s >= 0

With w far above any multiplier the rows can have (|J_1^T r_1| / |G_i| ~ 1e-2 per tick for
our tasks; ``SOFT_WEIGHT`` = 1) the slack is exactly zero whenever the hard problem is
feasible (exact-penalty theorem), so the solution is the hard one; when the bounds forbid it
(a push-out eq. 17 asks for that the speed or acceleration limits do not allow), DAQP
returns the step that meets the rows as nearly as they allow instead of failing, and stage 1
never becomes infeasible (the controller never freezes on it). Stage 2 (variables w, dq =
dq_1* + B w) keeps the rows hard at what stage 1 reached: w = 0 is always feasible.

The workspace is set up once; each tick only updates H, f, A and the bounds, and DAQP keeps
the previous working set as warm start: the same joint bounds and collision rows stay
active from one tick to the next whatever the null-space basis B is, so a tick takes a few
iterations. DAQP's iteration cap and time limit bound each stage.
"""

from __future__ import annotations

import daqp
import numpy as np

from controller.qp import RELAXED, SOLVED, StageSolution, as_slice

#: DAQP's infinity.
INFINITY = 1e30
#: DAQP's constraint type bits (``sense``): a soft row.
_SOFT = 8
#: Exact-penalty weight w of the slack of stage 1's inequality rows (see the module docstring).
SOFT_WEIGHT = 1.0
#: rho of the slack's quadratic penalty 1/(2 rho) s^2 (DAQP's default): keeps the relaxed
#: problem strictly convex in s.
SOFT_RHO = 1e-6
#: DAQP's constraint type bits: an equality row.
_EQUALITY = 5
_EXIT = {1: SOLVED, 2: RELAXED, -1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration cap",
         -5: "non-convex", -6: "overdetermined initial active set", -7: "time limit"}


class DaqpStages:
    """Two DAQP workspaces, set up once for (n variables, ``bounded`` joints, k inequality rows)."""

    def __init__(self, n: int, bounded: np.ndarray, n_inequalities: int, settings):
        self.n, self.k = int(n), int(n_inequalities)
        self.bounded = np.asarray(bounded, dtype=np.int64)
        self._b = as_slice(self.bounded)
        self.max_iterations = int(settings.daqp_max_iter)
        #: how far a solution may pass a bound or row before it is rejected (DAQP's primal tolerance)
        self.tolerance = 1e-6
        n, k, nb = self.n, self.k, len(self.bounded)
        # stage 1: n simple bounds, then the k rows
        self._upper1 = np.full(n + k, INFINITY)
        self._lower1 = np.full(n + k, -INFINITY)
        sense1 = np.zeros(n + k, dtype=np.int32)
        sense1[n:] = _SOFT
        self._stage1 = daqp.Model()
        self._stage1.setup(np.eye(n), np.zeros(n), np.zeros((k, n)), self._upper1, self._lower1, sense1)
        self._stage1.settings = {"w_soft": SOFT_WEIGHT, "rho_soft": SOFT_RHO, "iter_limit": self.max_iterations}
        # stage 2: no simple bounds; rows [B[bounded] (nb); G B (k)]
        self._a2 = np.zeros((nb + k, n))
        self._upper2 = np.full(nb + k, INFINITY)
        self._lower2 = np.full(nb + k, -INFINITY)
        self._stage2 = daqp.Model()
        self._stage2.setup(np.eye(n), np.zeros(n), self._a2, self._upper2, self._lower2,
                           np.zeros(nb + k, dtype=np.int32))
        self._stage2.settings = {"iter_limit": self.max_iterations}
        self._rows_model = None  # stage2_rows' workspace, set up on its first call

    def stage2_rows(self, H, f, E, e, lb, ub, G, h, time_limit: float) -> StageSolution:
        """Stage 2 over dq itself: min 1/2 dq^T H dq + f^T dq, E dq = e (E: independent rows
        spanning J_1's, so that J_1 dq = J_1 dq_1*), lb <= dq[bounded] <= ub, G dq >= h (hard).

        No null-space basis to compute, and the warm start's working set (bounds, rows) is
        the one of the last tick. The workspace is set up on the first call (E's row count is
        the controller's, fixed)."""
        n, k, m = self.n, self.k, E.shape[0]
        if self._rows_model is None:
            self._upper3 = np.full(n + m + k, INFINITY)
            self._lower3 = np.full(n + m + k, -INFINITY)
            self._a3 = np.zeros((m + k, n))
            sense = np.zeros(n + m + k, dtype=np.int32)
            sense[n:n + m] = _EQUALITY
            self._rows_model = daqp.Model()
            self._rows_model.setup(np.eye(n), np.zeros(n), self._a3, self._upper3, self._lower3, sense)
            self._rows_model.settings = {"iter_limit": self.max_iterations}
        self._lower3[self._b] = lb
        self._upper3[self._b] = ub
        self._a3[:m] = E
        self._upper3[n:n + m] = e
        self._lower3[n:n + m] = e
        if k:
            self._a3[m:] = G
            np.maximum(h, -INFINITY, out=self._lower3[n + m:])
        self._rows_model.settings = {"time_limit": max(float(time_limit), 0.0)}
        self._rows_model.update(H=H, f=f, A=self._a3, bupper=self._upper3, blower=self._lower3)
        x, _, flag, info = self._rows_model.solve()
        return self._answer(x, flag, info)

    def set_iteration_cap(self, iterations: int) -> None:
        """DAQP's iteration cap of both stages (``IKSettings.daqp_max_iter`` at construction)."""
        self.max_iterations = int(iterations)
        self._stage1.settings = {"iter_limit": self.max_iterations}
        self._stage2.settings = {"iter_limit": self.max_iterations}
        if self._rows_model is not None:
            self._rows_model.settings = {"iter_limit": self.max_iterations}

    @staticmethod
    def _answer(x, flag: int, info: dict) -> StageSolution:
        status = _EXIT.get(int(flag), f"exit flag {flag}")
        if status in (SOLVED, RELAXED) and not np.isfinite(x).all():
            status = "non-finite solution"
        return StageSolution(x, status, f"daqp exit flag {flag}", int(info["iterations"]))

    def stage1(self, H, f, lb, ub, G, h, time_limit: float) -> StageSolution:
        """min 1/2 dq^T H dq + f^T dq, lb <= dq[bounded] <= ub, G dq >= h (soft)."""
        n = self.n
        self._lower1[self._b] = lb
        self._upper1[self._b] = ub
        if self.k:
            np.maximum(h, -INFINITY, out=self._lower1[n:])
        self._stage1.settings = {"time_limit": max(float(time_limit), 0.0)}
        self._stage1.update(H=H, f=f, A=G, bupper=self._upper1, blower=self._lower1)
        x, _, flag, info = self._stage1.solve()
        return self._answer(x, flag, info)

    def stage2(self, H, f, basis_bounded, lb, ub, GB, h, time_limit: float) -> StageSolution:
        """min 1/2 w^T H w + f^T w, lb <= B[bounded] w <= ub, G B w >= h (hard)."""
        nb = len(self.bounded)
        self._a2[:nb] = basis_bounded
        self._lower2[:nb] = lb
        self._upper2[:nb] = ub
        if self.k:
            self._a2[nb:] = GB
            np.maximum(h, -INFINITY, out=self._lower2[nb:])
        self._stage2.settings = {"time_limit": max(float(time_limit), 0.0)}
        self._stage2.update(H=H, f=f, A=self._a2, bupper=self._upper2, blower=self._lower2)
        x, _, flag, info = self._stage2.solve()
        return self._answer(x, flag, info)
