"""Self-collision avoidance between enclosing cylinders (eq. 17).

Each cylinder is treated as a capsule: the segment p0-p1 (in its link's frame) swept by its
radius, which encloses the cylinder (conservative). Capsules are grouped into bodies
(``Cylinder.body``; HRP-4's hand is six capsules on three links) and the task has one row per
checked body pair: the distance between two unions of capsules is the smallest of their
capsule-pair distances, so each row follows the closest capsule pair (a, b) at this tick. A
body pair of several capsule pairs has a second row for the runner-up pair: with one row, the
clapping hands' closest pair (3.72 mm) was held off while the runner-up (3.96 mm, unbounded)
closed to -0.03 mm in one tick. Only the ``contact_pairs`` need it, whose d^min is 5 mm:
elsewhere d_min's 3 cm keeps every capsule pair 3 cm from touching, 6 m/s in one tick. 66 + 3
rows on HRP-4, at no measurable cost (the box tick's p50 without / with them, 3 alternating runs
of 4000 ticks: 0.60 / 0.61, 0.63 / 0.59, 0.33 / 0.34 ms); second rows for all 25 multi-capsule
body pairs cost 0.53 -> 0.59 ms (medians of 5 runs), a row per capsule pair (221) 0.60 -> 0.82.
For it, with closest points c_a, c_b on the two axes (world, m) and unit normal
n = (c_a - c_b) / |c_a - c_b|:

    d_i    = |c_a - c_b| - r_a - r_b                      (m, surface distance)
    e_i    = d^min - d_i     if d_i < d^min, else 0       (m)
    r_i    = K_ca e_i                                     (eq. 17; m per tick)
    J_i    = n^T (J_a(c_a) - J_b(c_b))  if active, else 0 (1 x nv)

where J_x(c) = J_v(link x) - [c - o_x]_x J_w(link x) is the translational Jacobian of the
point c rigidly attached to link x (origin o_x); since c_a, c_b minimise the distance, the
distance's derivative is the one of the fixed points (envelope theorem; where two capsule
pairs tie, the min switches between their gradients, as any non-convex body's distance does).
Where the two axes intersect (c_a = c_b) n is the axes' common perpendicular instead
(:meth:`SelfCollisionTask._crossing_normals`): a zero row there would leave eq. 17's push-out
unmeetable.
Inactive pairs are zero rows, so the task has a fixed size (one row per body pair, plus the
runner-up rows) for the fixed QP sparsity.

d^min is per pair: ``d_min`` for most, the smaller ``d_min_contact`` for the robot's
``contact_pairs`` (a palm on its thigh, palm on palm), whose contact the demonstration shows.
Deviation from the paper (one d^min): with one margin a hand could never rest on the lap.

As in the paper the task only acts below d^min. Below the influence distance d^inf every pair
also gives a hard inequality for the IK (a velocity damper, Faverjon & Tournassoud 1987):

    J_i dq >= -xi d_i     (xi per tick: at most that fraction of the gap closes in one tick)

so no secondary motion, however fast, drives two capsules into each other; eq. 17 stays the
task that pushes them back apart.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controller.kernels import capsule_distances, normal_rows, unit_normals
from controller.tasks.distance_rows import DistanceRowsTask
from motionmesh.geometry import segment_closest_points  # noqa: F401  (re-exported)

_EPS = 1e-12


class SelfCollisionTask(DistanceRowsTask):
    """Eq. 17 for every checked body pair (one row per pair of capsule bodies, and a runner-up
    row where a body pair has several capsule pairs).

    Args:
        kin: the robot's kinematics.
        cylinders: ``robot.cylinders`` (link, p0, p1 in the link frame, radius, body).
        pairs: ``robot.collision_pairs`` (index pairs into ``cylinders``); grouped into rows
            by the bodies of their two capsules (``body_pairs``, in first-seen order).
        gain: K_ca (per tick).
        d_min: d^min, m (beyond the radii).
        contact_pairs: the pairs (index pairs, a subset of ``pairs``) that get
            ``d_min_contact`` instead; None = ``kin.robot.contact_pairs``.
        d_min_contact: their d^min, m; None = ``IKSettings().d_min_contact`` (capped at d_min).
        lm_damping: mu, m/rad^2: adds mu |r_ca| to its stage's damping (``solve_ik``).
        form: how eq. 17 enters the IK, ``"equality"`` or ``"inequality"``
            (:mod:`controller.tasks.distance_rows`).
    """

    def __init__(self, kin, cylinders: Sequence, pairs: Sequence[tuple[int, int]], gain: float, d_min: float,
                 lm_damping: float = 0.0, influence: float = 0.1, damper_gain: float = 0.2,
                 contact_pairs: Sequence[tuple[int, int]] | None = None, d_min_contact: float | None = None,
                 form: str = "equality"):
        self.gain = float(gain)
        self.influence = max(float(influence), float(d_min))
        self.damper_gain = float(damper_gain)
        self.lm_damping = float(lm_damping)
        self.d_min = float(d_min)
        self.cylinders = tuple(cylinders)
        capsule_pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        body = [getattr(c, "body", "") or c.link for c in self.cylinders]
        rows: dict[tuple[str, str], int] = {}
        row_of = np.empty(len(capsule_pairs), dtype=np.int64)
        for k, (a, b) in enumerate(capsule_pairs.tolist()):
            key = (body[a], body[b]) if body[a] <= body[b] else (body[b], body[a])
            row_of[k] = rows.setdefault(key, len(rows))
        n_body = len(rows)
        if contact_pairs is None:
            contact_pairs = getattr(getattr(kin, "robot", None), "contact_pairs", ())
        if d_min_contact is None:
            from controller.settings import IKSettings

            d_min_contact = IKSettings().d_min_contact
        self.d_min_contact = min(float(d_min_contact), self.d_min)
        contact = {(min(int(a), int(b)), max(int(a), int(b))) for a, b in contact_pairs}
        is_contact = np.array([(min(a, b), max(a, b)) in contact for a, b in capsule_pairs.tolist()], dtype=bool)
        body_contact = np.zeros(n_body, dtype=bool)
        np.logical_or.at(body_contact, row_of, is_contact)
        # A contact body pair of several capsule pairs gets a second row, for its runner-up pair:
        # elsewhere d_min keeps the closest pair, and so every other, 3 cm from touching.
        multi = np.flatnonzero((np.bincount(row_of, minlength=n_body) > 1) & body_contact)
        n_rows = n_body + len(multi)
        #: (R,) per row its runner-up row, or -1
        self._second = np.full(n_rows, -1, dtype=np.int64)
        self._second[multi] = n_body + np.arange(len(multi))
        names = tuple(rows)
        #: (R,) the (body, body) name pair of each row (a runner-up row repeats its body pair's)
        self.body_pairs = names + tuple(names[r] for r in multi)
        #: (C, 2) every checked capsule pair, and the (first) row it belongs to
        self.capsule_pairs = capsule_pairs
        self._row_of = row_of
        #: (R,) True for rows of contact pairs (all their capsule pairs are), which get d_min_contact
        self.contact = np.concatenate([body_contact, body_contact[multi]])
        # where each body row's capsule pairs start once sorted by row
        order = np.argsort(row_of, kind="stable")
        starts = np.searchsorted(row_of[order], np.arange(n_body))
        #: (R, 2) per row, the capsule pair (indices into ``cylinders``) closest (runner-up rows:
        #: second closest) at the last evaluation (before one: the row's first, second)
        self.pairs = np.concatenate([capsule_pairs[order[starts]], capsule_pairs[order[starts[multi] + 1]]])
        self.frame_ids = np.array([kin.model.getFrameId(c.link) for c in self.cylinders])
        # each capsule's axis ends in the frame of the joint that carries it (kin.update fetches
        # those joints' placements once per tick, shared by every task)
        self._joint_of, self._p0 = kin.anchor(self.frame_ids, [c.p0 for c in self.cylinders])
        self._p1 = kin.anchor(self.frame_ids, [c.p1 for c in self.cylinders])[1]
        self._radius = np.array([c.radius for c in self.cylinders], dtype=float)
        self._radius_sum = self._radius[capsule_pairs[:, 0]] + self._radius[capsule_pairs[:, 1]]
        n_cyl = len(self.cylinders)
        self._w0 = np.zeros((n_cyl, 3))
        self._w1 = np.zeros((n_cyl, 3))
        self.closest_a = np.zeros((n_rows, 3))
        self.closest_b = np.zeros((n_rows, 3))
        self._best = np.zeros(n_rows, dtype=np.int64)  # per row, its closest capsule pair
        self._normals = np.zeros((n_rows, 3))
        self._crossing = np.zeros(n_rows, dtype=np.bool_)
        self._init_rows(n_rows, kin.nv, np.where(self.contact, self.d_min_contact, self.d_min), form)

    def _measure(self, kin) -> None:
        """d_i (R,), m, per row from its closest capsule pair (whose indices go to ``pairs``)."""
        capsule_distances(kin.joint_placements, self._joint_of, self._p0, self._p1, self._radius,
                          self.capsule_pairs, self._row_of, self._second, self._w0, self._w1, self.distances, self._best,
                          self.closest_a, self.closest_b)
        np.take(self.capsule_pairs, self._best, axis=0, out=self.pairs)

    def _crossing_normals(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Unit normals for capsule pairs whose axes intersect (closest points coincide, so
        (c_a - c_b) / |c_a - c_b| is undefined): the common perpendicular of the two axes, the
        direction that separates them fastest, pointing from b's centre towards a's; for
        parallel axes the part of the centres' offset across the axes, else any direction
        across a's axis. A zero row there would make eq. 17's push-out (h > 0) unreachable by
        construction and the pair could never be separated."""
        da, db = self._w1[a] - self._w0[a], self._w1[b] - self._w0[b]
        offset = 0.5 * (self._w0[a] + self._w1[a] - self._w0[b] - self._w1[b])
        out = np.cross(da, db)
        for k in range(len(a)):
            n = out[k]
            if np.linalg.norm(n) < _EPS * max(1.0, np.linalg.norm(da[k]) * np.linalg.norm(db[k])):
                axis = da[k] / max(np.linalg.norm(da[k]), _EPS)
                n = offset[k] - (offset[k] @ axis) * axis
                if np.linalg.norm(n) < _EPS:
                    n = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
            if n @ offset[k] < 0:
                n = -n
            out[k] = n / np.linalg.norm(n)
        return out

    def _fill_near_rows(self, kin, rows: np.ndarray) -> None:
        """n^T (J_a(c_a) - J_b(c_b)) for the given rows (within the influence distance)."""
        a, b = self.pairs[rows, 0], self.pairs[rows, 1]
        crossing = self._crossing[:len(rows)]
        if unit_normals(rows, self.closest_a, self.closest_b, _EPS, self._normals, crossing):
            self._normals[rows[crossing]] = self._crossing_normals(a[crossing], b[crossing])
        normal_rows(rows, kin.joint_jacobians, kin.support, self._joint_of[a], self._joint_of[b], self.closest_a,
                    self.closest_b, self._normals, self._near_jacobian)
