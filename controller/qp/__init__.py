"""The QP solvers behind the two stages of :class:`controller.solve_ik.PrioritizedIK`.

Each backend solves, per tick, the two problems the prioritized IK poses (both
``min 1/2 x^T H x + f^T x``):

- stage 1 over dq: ``lb <= dq[bounded] <= ub``, ``G dq >= h`` (rows with h = -inf inactive);
- stage 2 over w (dq = dq_1* + B w): ``lb <= B[bounded] w <= ub``, ``G B w >= h``.

and answers with a :class:`StageSolution`. ``daqp`` (default) is a dense dual active-set
solver: exact, warm started by the working set (the same bound and collision rows from tick to
tick, whatever the null-space basis), a few iterations per tick. ``osqp`` is the ADMM solver
the project started with, kept as an option.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: Statuses a backend reports: the stage's solution is exact (``solved``), meets the hard rows
#: only as nearly as the hard bounds allow (``relaxed``, stage 1's soft inequality rows), or is
#: an iterate that may be used only after the caller's own bound checks (``stopped``: OSQP's
#: inaccurate / capped iterates in stage 2); anything else is a failure.
SOLVED, RELAXED, STOPPED = "solved", "relaxed", "stopped"


class StageSolution(NamedTuple):
    """What one stage returned: ``x`` (n,) (valid unless the status is a failure), the status
    (``SOLVED``, ``RELAXED``, ``STOPPED`` or a failure such as ``"iteration cap"``) with the
    solver's own word for it in ``detail``, and the solver's iterations."""

    x: np.ndarray
    status: str
    detail: str
    iterations: int


def make_backend(name: str, n: int, bounded: np.ndarray, n_inequalities: int, settings):
    """The backend called ``name`` (``IKSettings.qp_solver``) sized for these problems."""
    if name == "daqp":
        from controller.qp.daqp_stages import DaqpStages

        return DaqpStages(n, bounded, n_inequalities, settings)
    if name == "osqp":
        from controller.qp.osqp_stages import OsqpStages

        return OsqpStages(n, bounded, n_inequalities, settings)
    raise ValueError(f"unknown QP solver {name!r} (known: daqp, osqp)")


def as_slice(indices: np.ndarray):
    """A slice selecting the same elements as ``indices`` where they are consecutive (a view,
    no copy), else the indices themselves."""
    indices = np.asarray(indices, dtype=np.int64)
    if len(indices) and np.array_equal(indices, np.arange(indices[0], indices[0] + len(indices))):
        return slice(int(indices[0]), int(indices[0]) + len(indices))
    return indices
