"""What self- and environment-collision avoidance share: rows of surface distances (eq. 17).

A distance task has one row per checked pair (two robot bodies, or a robot body and a static
obstacle) holding the pair's current surface distance d_i (m, negative = penetration), its
closest points and the unit normal n_i between them. From these:

    e_i = d^min_i - d_i     if d_i < d^min_i, else 0        (m)
    r_i = K_ca e_i                                          (eq. 17; m per tick)
    J_i = dd_i/dv           if active, else 0               (1 x nv)

and, for every pair closer than the influence distance d^inf, a hard velocity damper
(Faverjon & Tournassoud 1987) for the IK. How eq. 17 enters eq. 10 is the ``form``:

* ``"equality"`` (the paper): the rows above are equalities of the primary task, and the
  damper only forbids contact:  J_i dq >= -xi max(d_i - d^safe, 0).
* ``"inequality"``: eq. 17 becomes the inequality's lower bound inside d^min, and the damper
  approaches d^min instead of contact, one bound continuous in d_i:

      J_i dq >= K_ca (d^min_i - d_i)   if d_i < d^min_i    (eq. 17: move out at least that fast)
      J_i dq >= -xi (d_i - d^min_i)    if d_i < d^inf      (approach d^min geometrically)

  and the task's equality rows stay zero. Equality rows that switch on and off at d^min take
  the direction away from the secondary one tick and give it back the next: on the clap the
  arms' joints reversed at more than 1 rad/s 172 times (99th-percentile acceleration 1105
  rad/s^2); with the inequality not once (166 rad/s^2), at the same c_cf.

Inactive rows are zero (and h = -inf), so a task has a fixed size for the QP's fixed sparsity.

The row of a pair is built by :func:`controller.kernels.normal_rows`: the distance's derivative is the one of
its closest points held fixed on their links (envelope theorem), n^T J(p) for each point p.
"""

from __future__ import annotations

import numpy as np

#: How eq. 17 enters the prioritized IK (module docstring).
FORMS = ("equality", "inequality")


class DistanceRowsTask:
    """Base of the distance-row tasks (the module docstring's maths).

    A subclass calls :meth:`_init_rows` in its constructor (after setting ``gain``,
    ``lm_damping``, ``damper_gain``, ``influence`` and ``d_safe``), and implements
    ``_measure(kin)`` (fill ``distances`` (R,), m, and its closest points) and
    ``_fill_near_rows(kin, rows)`` (write dd_i/dv into ``_near_jacobian`` for the given
    rows, all within the influence distance; leave a row zero where no normal is defined).
    """

    dim: int
    gain: float
    lm_damping: float
    damper_gain: float
    influence: float
    d_safe: float = 0.0

    def _init_rows(self, dim: int, nv: int, d_min, form: str = "equality") -> None:
        if form not in FORMS:
            raise ValueError(f"form must be one of {FORMS}, got {form!r}")
        self.form = form
        self.dim = int(dim)
        #: (R,) d^min per row, m
        self.d_min_rows = np.broadcast_to(np.asarray(d_min, dtype=float), (self.dim,)).copy()
        self.distances = np.full(self.dim, np.inf)
        self.active = np.zeros(self.dim, dtype=bool)
        self.near = np.zeros(self.dim, dtype=bool)
        self._error = np.zeros(self.dim)
        self._command = np.zeros(self.dim)
        self._jacobian = np.zeros((self.dim, nv))
        self._near_jacobian = np.zeros((self.dim, nv))
        self._no_rows = np.zeros((self.dim, nv))  # the equality rows of the inequality form
        self._lower = np.zeros(self.dim)

    def compute_distances(self, kin) -> np.ndarray:
        """d_i (R,), m, at kin's current state; also sets closest points, ``active`` and ``near``."""
        self._measure(kin)
        np.less(self.distances, self.d_min_rows, out=self.active)
        np.less(self.distances, self.influence, out=self.near)
        return self.distances

    @property
    def active_pairs(self) -> np.ndarray:
        """Rows closer than their d^min at the last evaluation."""
        return np.flatnonzero(self.active)

    def compute_error(self, kin, q: np.ndarray) -> np.ndarray:
        """e = d^min - d for active rows, 0 otherwise (R,), m."""
        d = self.compute_distances(kin)
        self._error[:] = 0.0
        np.subtract(self.d_min_rows, d, out=self._error, where=self.active)
        return self._error

    def compute_jacobian(self, kin, q: np.ndarray) -> np.ndarray:
        """(R, nv): dd_i/dv for active rows, zero rows otherwise."""
        self.compute_distances(kin)
        return self._fill_jacobian(kin)

    def _fill_jacobian(self, kin) -> np.ndarray:
        """dd_i/dv for the rows within the influence distance (zero rows otherwise); the task's
        Jacobian keeps only the active (d < d^min) rows of it."""
        self._near_jacobian[:] = 0.0
        rows = np.flatnonzero(self.near)
        if len(rows):
            self._fill_near_rows(kin, rows)
        np.multiply(self._near_jacobian, self.active[:, None], out=self._jacobian)
        return self._jacobian

    def compute_inequality(self) -> tuple[np.ndarray, np.ndarray]:
        """(G, h) of the velocity damper G dq >= h, after :meth:`compute` at this tick.

        Rows beyond the influence distance get a zero row and h = -inf (no constraint). Equality
        form: a row at or inside d^safe gets h = 0 (it may not get any closer; eq. 17 pushes it
        out). Inequality form: h = K_ca (d^min - d) inside d^min, -xi (d - d^min) outside.
        """
        if self.form == "inequality":
            gap = self.distances - self.d_min_rows
            np.multiply(-self.damper_gain, gap, out=self._lower)
            inside = gap < 0
            self._lower[inside] = -self.gain * gap[inside]
        else:
            np.multiply(-self.damper_gain, np.maximum(self.distances - self.d_safe, 0.0), out=self._lower)
        self._lower[~self.near] = -np.inf
        return self._near_jacobian, self._lower

    @property
    def row_space_dim(self) -> int | None:
        """Rows of :meth:`row_space`: none in the inequality form (the equality rows are zero);
        unknown (None) in the equality form, whose active rows may depend on the others."""
        return 0 if self.form == "inequality" else None

    def row_space(self) -> np.ndarray:
        return self._no_rows[:0]

    def compute(self, kin, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r, J) of the task's equality rows (eq. 17); in the inequality form they are zero and
        only the distances and the damper's rows are updated."""
        self.compute_error(kin, q)
        jacobian = self._fill_jacobian(kin)
        if self.form == "inequality":
            self._command[:] = 0.0
            return self._command, self._no_rows
        np.multiply(self.gain, self._error, out=self._command)
        return self._command, jacobian
