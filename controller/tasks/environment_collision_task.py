"""Collision avoidance between robot capsules and static boxes of the environment (cf. eq. 17).

Deviation from the paper (an extension): the paper's primary task only avoids self-collisions;
its experiments have no table in the robot's model. Run against a real table (physics), the
distance mesh has no table points and HRP-4's hands, which hang below the demonstrated table
top, sink into it, so the controller also keeps given robot bodies off known static boxes
(mc_rtc's robot-environment collision constraints: the controller knows the static geometry,
the robot's bridge/scene provides it).

A robot body is a union of capsules (``robot.cylinders`` with that ``body``: the segment
p0-p1 in its link's frame swept by its radius, enclosing the cylinder) and an obstacle is a
box (centre c, half extents a, rotation R, world frame; static). The task has one row per
(body, obstacle) pair, following at each tick the body's capsule closest to the box. For it,
with the closest points p on the capsule and b on the box (world, m; negative = penetration)
and the unit normal n pointing from the box to the robot (n = (p - b) / |p - b| when apart),
from :func:`controller.kernels.capsule_box_distances` (the box's signed distance is convex
along the capsule's axis, so a golden-section search finds its minimum: exact while the axis
is outside the box, the depth of its deepest point inside; coal's GJK/EPA, called pair by pair
from Python, made the box scene's tick 0.3 ms slower: best of three, 1.17 against 0.86 ms):

    d_i    = signed surface distance capsule-box          (m)
    e_i    = d^min - d_i     if d_i < d^min, else 0       (m)
    r_i    = K_ca e_i                                     (eq. 17's form; m per tick)
    J_i    = n^T J_x(p)      if active, else 0            (1 x nv; the box does not move)

with J_x(p) = J_v(link x) - [p - o_x]_x J_w(link x) the translational Jacobian of p rigidly
attached to the capsule's link x (origin o_x); since p, b minimise the distance its derivative
is the one of the fixed points (envelope theorem), and p on the capsule's surface or on its
axis gives the same row (they differ by r n, and (r n) x n = 0). As in
:class:`~controller.tasks.self_collision_task.SelfCollisionTask`, inactive rows are zero so
the task has a fixed size for the QP's fixed sparsity.

Below the influence distance d^inf every row also gives a hard inequality (velocity damper,
Faverjon & Tournassoud 1987):

    J_i dq >= -xi (d_i - d^safe)      (xi per tick; h = 0 once d_i <= d^safe)

so no secondary motion drives a hand through the table within a tick; eq. 17's row pushes it
back out of the d^min band.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from controller.kernels import capsule_box_distances, normal_rows
from controller.tasks.distance_rows import DistanceRowsTask

#: Bodies checked by default (HRP-4's names; :func:`keypoint_bodies` finds any robot's): the
#: hands and forearms are what reaches tables and shelves in front of the robot (the feet
#: stand on the ground, the trunk stays behind the hands).
DEFAULT_BODIES = ("L_HAND", "R_HAND", "L_ELBOW_P_LINK", "R_ELBOW_P_LINK")
#: Keypoints whose links carry the bodies of :data:`DEFAULT_BODIES` on any robot.
HAND_KEYPOINTS = ("l_hand", "r_hand")
FOREARM_KEYPOINTS = ("l_elbow", "r_elbow")


def keypoint_bodies(robot, keypoints: Sequence[str]) -> tuple[str, ...]:
    """The collision bodies (``Cylinder.body``) of the capsules on the links that carry the
    given mesh keypoints (``robot.points``), in keypoint order: the robot's own names for, e.g.,
    its hands (HRP-4 ``L_HAND``, JVRC-1 ``L_WRIST_Y_S``)."""
    out = []
    for name in keypoints:
        if name in robot.points:
            link = robot.points[name][0]
            out += [c.body or c.link for c in robot.cylinders if c.link == link]
    return tuple(dict.fromkeys(out))

_EPS = 1e-12


class BoxObstacle(NamedTuple):
    """A static box: centre (3,) m, half extents (3,) m, rotation (3, 3) box-to-world (world frame)."""

    centre: np.ndarray
    half_extents: np.ndarray
    rotation: np.ndarray = np.eye(3)


def as_box(obstacle) -> BoxObstacle:
    """A :class:`BoxObstacle` from one, or from a plain (centre, half extents[, rotation]) tuple."""
    centre, half, *rest = obstacle
    rotation = np.asarray(rest[0], dtype=float) if rest else np.eye(3)
    centre, half = np.asarray(centre, dtype=float).reshape(3), np.asarray(half, dtype=float).reshape(3)
    if rotation.shape != (3, 3) or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6):
        raise ValueError("an obstacle's rotation must be a (3, 3) rotation matrix")
    if not np.all(half > 0) or not np.all(np.isfinite(centre)):
        raise ValueError("an obstacle needs a finite centre and positive half extents")
    return BoxObstacle(centre, half, rotation)


#: For each box axis i, the 4 (corner with +a_i, corner with -a_i) index pairs of ``box_c{k}``.
_AXIS_PAIRS = np.array([[(k, k ^ (1 << bit)) for k in range(8) if (k >> bit) & 1] for bit in range(3)])


def box_from_corners(corners) -> BoxObstacle:
    """The box whose 8 corners (8, 3) are given in the models' ``box_c{k}`` order (corner k
    at centre + R (+-a_x, +-a_y, +-a_z), the sign of axis i from bit i of k), world frame, m.

    Each axis is the mean of the box's four edges along it (so averaged or noisy corners
    give a sensible box); the rotation is made orthonormal (SVD). Mirrored corners (a
    left-handed frame) describe the same box with one axis reversed: its third axis is flipped.
    """
    corners = np.asarray(corners, dtype=float)
    if corners.shape != (8, 3) or not np.all(np.isfinite(corners)):
        raise ValueError(f"box corners must be a finite (8, 3) array, got shape {corners.shape}")
    edges = (corners[_AXIS_PAIRS[:, :, 0]] - corners[_AXIS_PAIRS[:, :, 1]]).mean(axis=1).T  # column i: axis i
    half = np.linalg.norm(edges, axis=0) / 2
    u, _, vt = np.linalg.svd(edges / np.maximum(2 * half, _EPS))
    rotation = u @ vt
    if np.linalg.det(rotation) < 0:
        rotation[:, 2] *= -1.0  # a box is symmetric about each of its axes
    return BoxObstacle(corners.mean(axis=0), np.maximum(half, 1e-6), rotation)


class EnvironmentCollisionTask(DistanceRowsTask):
    """Eq. 17's form for every (robot body, static box) pair (one row per pair).

    Args:
        kin: the robot's kinematics.
        cylinders: ``robot.cylinders`` (link, p0, p1 in the link frame, radius, body).
        obstacles: static boxes (:class:`BoxObstacle` or (centre, half extents[, rotation])
            tuples, world frame, m).
        gain: K_ca (per tick).
        d_min: d^min, m (beyond the capsules' radii).
        bodies: the ``Cylinder.body`` names to check (default :data:`DEFAULT_BODIES`; names
            the robot lacks are ignored).
        lm_damping: mu, m/rad^2: adds mu |r| to its stage's damping (``solve_ik``).
        influence: d^inf, m: rows closer than this get the velocity damper.
        damper_gain: xi (per tick).
        d_safe: d^safe of the damper, m (0: the damper forbids contact, as self-collision's;
            equality form only).
        form: how eq. 17 enters the IK, ``"equality"`` or ``"inequality"``
            (:mod:`controller.tasks.distance_rows`).
    """

    def __init__(self, kin, cylinders: Sequence, obstacles: Sequence, gain: float, d_min: float,
                 bodies: Sequence[str] = DEFAULT_BODIES, lm_damping: float = 0.0, influence: float = 0.1,
                 damper_gain: float = 0.2, d_safe: float = 0.0, form: str = "equality"):
        self.gain = float(gain)
        self.d_min = float(d_min)
        self.influence = max(float(influence), self.d_min)
        self.damper_gain = float(damper_gain)
        self.d_safe = float(d_safe)
        self.lm_damping = float(lm_damping)
        self.obstacles = tuple(as_box(o) for o in obstacles)
        body_of = [getattr(c, "body", "") or c.link for c in cylinders]
        self.bodies = tuple(b for b in dict.fromkeys(bodies) if b in body_of)
        self.cylinders = tuple(c for c, b in zip(cylinders, body_of) if b in self.bodies)
        cyl_body = np.array([self.bodies.index(b) for b, c in zip(body_of, cylinders) if b in self.bodies],
                            dtype=np.int64)
        n_cyl, n_obs = len(self.cylinders), len(self.obstacles)
        #: (R,) (body name, obstacle index) of each row, body-major
        self.body_obstacle_pairs = tuple((b, o) for b in self.bodies for o in range(n_obs))
        n_rows = len(self.body_obstacle_pairs)
        # capsule-obstacle pairs, and the row each belongs to
        self._pair_cyl = np.repeat(np.arange(n_cyl), n_obs)
        self._pair_obs = np.tile(np.arange(n_obs), n_cyl)
        self._row_of = cyl_body[self._pair_cyl] * n_obs + self._pair_obs

        # the links carrying the capsules, and each capsule's axis ends in its joint's frame
        links = list(dict.fromkeys(c.link for c in self.cylinders))
        self._link_of = np.array([links.index(c.link) for c in self.cylinders], dtype=np.int64)
        self.frame_ids = np.array([kin.model.getFrameId(name) for name in links], dtype=np.int64)
        capsule_frames = self.frame_ids[self._link_of]
        self._joint_of, self._p0 = kin.anchor(capsule_frames, [c.p0 for c in self.cylinders])
        self._p1 = kin.anchor(capsule_frames, [c.p1 for c in self.cylinders])[1]
        self._radius = np.array([c.radius for c in self.cylinders], dtype=float)
        self._box_centre = np.array([np.asarray(o.centre, dtype=float) for o in self.obstacles]).reshape(n_obs, 3)
        self._box_rot = np.array([np.asarray(o.rotation, dtype=float) for o in self.obstacles]).reshape(n_obs, 3, 3)
        self._box_half = np.array([np.asarray(o.half_extents, dtype=float) for o in self.obstacles]).reshape(n_obs, 3)
        #: False: no rows and no bounds (every distance reads inf), e.g. once the object is held
        self.enabled = True

        #: (R,) the capsule (index into ``cylinders``) closest to its obstacle at the last evaluation
        self.closest_capsule = np.zeros(n_rows, dtype=np.int64)
        self.closest_robot = np.zeros((n_rows, 3))
        self.closest_obstacle = np.zeros((n_rows, 3))
        self.normals = np.zeros((n_rows, 3))  # box -> robot
        self._row_normals = np.zeros((n_rows, 3))  # the rows' normals, a fallback where none came
        self._init_rows(n_rows, kin.nv, self.d_min, form)

    def move_obstacle(self, index: int, centre, rotation) -> None:
        """Place obstacle ``index`` (same extents) at a new pose for the next evaluations; its
        motion is not in the rows (it is measured, not commanded)."""
        self._box_centre[index] = centre
        self._box_rot[index] = rotation
        obstacles = list(self.obstacles)
        obstacles[index] = BoxObstacle(self._box_centre[index].copy(), obstacles[index].half_extents,
                                       np.array(rotation, dtype=float))
        self.obstacles = tuple(obstacles)

    def _measure(self, kin) -> None:
        """d_i (R,), m (inf for rows whose capsules are all farther than the influence distance
        by a bounding-sphere test, and for every row while not ``enabled``), closest points and
        normals."""
        self.distances[:] = np.inf
        if not self.dim or not self.enabled:
            return
        capsule_box_distances(kin.joint_placements, self._joint_of, self._p0, self._p1, self._radius,
                              self._box_centre, self._box_rot, self._box_half, self._pair_cyl, self._pair_obs,
                              self._row_of, self.influence, self.distances, self.closest_capsule,
                              self.closest_robot, self.closest_obstacle, self.normals)

    def _fill_near_rows(self, kin, rows: np.ndarray) -> None:
        """n^T J_x(p) for the given rows (within the influence distance; the box does not move)."""
        normal = self._row_normals
        normal[rows] = self.normals[rows]
        missing = ~(np.einsum("kj,kj->k", normal[rows], normal[rows]) > 0.5)
        for k in np.flatnonzero(missing):
            normal[rows[k]] = self._fallback_normal(int(rows[k]))
        joints = self._joint_of[self.closest_capsule[rows]]
        # joint 0 (the universe) for the obstacle's point: the box does not move with v
        normal_rows(rows, kin.joint_jacobians, kin.support, joints, np.zeros_like(joints), self.closest_robot,
                    self.closest_obstacle, normal, self._near_jacobian)

    def _fallback_normal(self, row: int) -> np.ndarray:
        """A unit normal for a row whose distance came without one (coal 3.0 gave one in every
        case we built, deep penetration and touching included, but a zero row with eq. 17's
        push-out h > 0 could never be met): from the box's centre towards the robot's closest
        point, or the box's up axis if they coincide."""
        obstacle = row % len(self.obstacles)
        away = self.closest_robot[row] - self._box_centre[obstacle]
        length = float(np.linalg.norm(away))
        if length > 1e-9:
            return away / length
        return np.asarray(self.obstacles[obstacle].rotation, dtype=float)[:, 2].copy()
