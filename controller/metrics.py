"""Reproduction metrics: pure functions over recorded trajectories (the paper's sec. III plots).

Arrays in, floats (or curves) out; time runs along axis 0 at a fixed sample period ``dt``
(s). Units: metres, radians, seconds. World frame: x forward, y left, z up, ground z = 0.

What each metric measures, and which figure it stands for:

* :func:`c_cf_mean` — mean of the distance-mesh cost c_cf (eq. 6) over time (Fig. 4 left).
* :func:`joint_error_cumulative` / :func:`joint_error_curve` — the cumulative positional
  joint error sum_t ||theta^_t - theta_t||_1 (Fig. 4 right).
* :func:`hand_object_error_mean` — how well the hand-to-box distances follow the prototype.
* :func:`peak_joint_speed` / :func:`joint_speed_curve` — the fastest joint's speed (Fig. 6).
* :func:`point_error_mean` — mean Euclidean error of the mesh points against a reference
  reproduction (Fig. 7).
* :func:`com_margin_min` with :func:`support_polygon` — balance: how far inside the support
  polygon the COM's ground projection stays.
* :func:`feet_drift_max` — how far the soles slid.
* :func:`self_collisions` with :func:`capsule_distance` — frames with penetrating capsules.
* :func:`urdf_self_collisions` — frames in which the URDF's real collision shapes (boxes,
  cylinders) interpenetrate: the referee for the capsules, which may touch where a task asks.
* :func:`hand_thigh_gap` — how far each palm is from its thigh's surface (hands on the lap).
* :func:`limit_violations` — samples beyond joint position or velocity limits.
* :func:`fell` — did the base drop below a height.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from motionmesh.geometry import segment_distance  # noqa: F401  (re-exported)


def _as(a, ndim: int, name: str, last: tuple = ()) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != ndim or (last and a.shape[ndim - len(last):] != last):
        ending = f" ending in {last}" if last else ""
        raise ValueError(f"{name}: expected a {ndim}-d array{ending}, got shape {a.shape}")
    if a.shape[0] == 0:
        raise ValueError(f"{name}: empty trajectory")
    return a


def _same_shape(a: np.ndarray, b: np.ndarray, names: str) -> None:
    if a.shape != b.shape:
        raise ValueError(f"{names}: shapes differ, {a.shape} vs {b.shape}")


# -- imitation quality ------------------------------------------------------------------------
def c_cf_mean(costs) -> float:
    """Mean over time of the per-frame costs c_cf (eq. 6, dimensionless); NaN propagates."""
    return float(np.mean(_as(costs, 1, "costs")))


def joint_error_curve(theta_hat, theta, dt: float | None = None) -> np.ndarray:
    """(T,) running sum of the per-frame L1 joint error: curve[t] = sum_{s<=t} sum_j |theta^_sj - theta_sj|.

    ``theta_hat`` is the prototype joint trajectory (e.g. the HMM joint baseline, eq. 29),
    ``theta`` the reproduced one, both (T, n) rad. In rad; in rad s if ``dt`` (s) is given
    (each frame weighted by dt: a time integral, independent of the sample rate).
    """
    a, b = _as(theta_hat, 2, "theta_hat"), _as(theta, 2, "theta")
    _same_shape(a, b, "theta_hat, theta")
    curve = np.cumsum(np.abs(a - b).sum(axis=1))
    return curve * dt if dt is not None else curve


def joint_error_cumulative(theta_hat, theta, dt: float | None = None) -> float:
    """Cumulative positional joint error sum_t ||theta^_t - theta_t||_1 (rad; rad s with ``dt``).

    The L1 norm over joints summed over frames: the last value of :func:`joint_error_curve`.
    """
    return float(joint_error_curve(theta_hat, theta, dt)[-1])


def hand_object_error_mean(hand_points, object_points, prototype) -> float:
    """Mean |d(t) - d^(t)| over time and hand-object pairs, m.

    Args:
        hand_points: (T, H, 3) reproduced hand point positions (e.g. l_hand, r_hand), m.
        object_points: (T, O, 3) reproduced object points (the box corners), m.
        prototype: (T, H, O) prototype distances d^_t of the same (hand, object point)
            edges (see :func:`hand_object_prototype`), m.
    """
    h = _as(hand_points, 3, "hand_points", (3,))
    o = _as(object_points, 3, "object_points", (3,))
    d_hat = _as(prototype, 3, "prototype")
    if h.shape[0] != o.shape[0] or d_hat.shape != (h.shape[0], h.shape[1], o.shape[1]):
        raise ValueError(f"shapes do not match: hands {h.shape}, objects {o.shape}, prototype {d_hat.shape}")
    d = np.linalg.norm(h[:, :, None, :] - o[:, None, :, :], axis=-1)
    return float(np.mean(np.abs(d - d_hat)))


def hand_object_prototype(model, hands: Sequence[str] = ("l_hand", "r_hand"), objects: Sequence[str] | None = None) -> np.ndarray:
    """(T, H, O) prototype distances of the hand -> object-point edges of a ``MeshModel``, m.

    ``objects`` defaults to the model's points of kind ``"object"`` (box_c0 ... box_c7).
    Raises ValueError if a needed edge is not in the model.
    """
    names = list(model.point_names)
    if objects is None:
        objects = [n for n, k in zip(names, model.point_kinds) if k == "object"]
    index = {(int(a), int(b)): e for e, (a, b) in enumerate(model.edges)}
    out = np.empty((model.prototype.shape[0], len(hands), len(objects)))
    for i, hname in enumerate(hands):
        for k, oname in enumerate(objects):
            a, b = names.index(hname), names.index(oname)
            e = index.get((a, b), index.get((b, a)))
            if e is None:
                raise ValueError(f"model has no edge {hname} - {oname}")
            out[:, i, k] = model.prototype[:, e]
    return out


def point_error_mean(points, reference_points) -> float:
    """Mean over points and time of ||p_it - p^ref_it||_2, m (Fig. 7).

    Both (T, n, 3), m: e.g. a reproduction with a fraction of the mesh against the one with
    all edges.
    """
    a, b = _as(points, 3, "points", (3,)), _as(reference_points, 3, "reference_points", (3,))
    _same_shape(a, b, "points, reference_points")
    return float(np.mean(np.linalg.norm(a - b, axis=-1)))


# -- speed and limits -------------------------------------------------------------------------------
def joint_speed_curve(theta, dt: float) -> np.ndarray:
    """(T - 1,) speed of the fastest joint, rad/s: max_j |theta_{t+1,j} - theta_{t,j}| / dt.

    Entry k belongs to time (k + 1) dt (backward differences); Fig. 6 plots it over time.
    """
    th = _as(theta, 2, "theta")
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    if th.shape[0] < 2:
        return np.zeros(0)
    return np.abs(np.diff(th, axis=0)).max(axis=1) / dt


def peak_joint_speed(theta, dt: float, adjacent=None) -> float:
    """Largest joint speed over the whole trajectory, rad/s (0 for a single frame).
    ``adjacent`` (T - 1,) bool: the steps between samples ``dt`` apart (the others, a gap in
    what was heard, have no speed); None: every step."""
    curve = joint_speed_curve(theta, dt)
    if adjacent is not None:
        curve = curve[np.asarray(adjacent, dtype=bool)]
    return float(curve.max()) if curve.size else 0.0


def limit_violations(theta, lower, upper, velocity_limit, dt: float, tol: float = 1e-9,
                     position_tol: float | None = None, adjacent=None) -> int:
    """Number of samples beyond the joint limits.

    Counts (frame, joint) entries with theta < lower - p or theta > upper + p (T x n position
    samples; p = ``position_tol``, default ``tol``) plus (step, joint) entries whose
    finite-difference speed exceeds velocity_limit + tol/dt ((T - 1) x n velocity samples).
    theta (T, n) rad; lower, upper (n,) rad; velocity_limit (n,) rad/s; dt s. A measured joint
    pressed by contact sits within the simulator's limit-constraint error past its limit:
    ``position_tol`` leaves that out of the count. ``adjacent`` (T - 1,) bool: the steps whose
    samples are ``dt`` apart (the others, a gap in what was heard, have no speed); None: all.
    """
    th = _as(theta, 2, "theta")
    lower, upper, vmax = (np.asarray(x, dtype=float) for x in (lower, upper, velocity_limit))
    n = th.shape[1]
    if lower.shape != (n,) or upper.shape != (n,) or vmax.shape != (n,):
        raise ValueError(f"limits must have shape ({n},)")
    slack = tol if position_tol is None else float(position_tol)
    position = int(np.count_nonzero((th < lower - slack) | (th > upper + slack)))
    if th.shape[0] < 2:
        return position
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    speed = np.abs(np.diff(th, axis=0)) / dt
    if adjacent is not None:
        speed = speed[np.asarray(adjacent, dtype=bool)]
    velocity = int(np.count_nonzero(speed > vmax + tol / dt))
    return position + velocity


# -- balance ----------------------------------------------------------------------------------------
from motionmesh.support import convex_hull_2d, signed_distance_to_polygon, support_polygon  # noqa: E402,F401


def com_margin_min(com_xy, support_polygons) -> float:
    """Smallest signed distance over time of the COM's ground projection inside the support polygon, m.

    Positive: the COM stayed inside with at least that margin; negative: it left the polygon
    by that much. ``com_xy`` (T, 2) m; ``support_polygons`` one (k, 2) polygon for all frames
    (feet planted) or a list of T polygons (see :func:`support_polygon`).
    """
    com = _as(com_xy, 2, "com_xy", (2,))
    if isinstance(support_polygons, np.ndarray) and support_polygons.ndim == 2:
        polys = [support_polygons] * len(com)
    elif len(support_polygons) and np.asarray(support_polygons[0]).ndim == 1:
        polys = [np.asarray(support_polygons)] * len(com)
    else:
        polys = list(support_polygons)
        if len(polys) != len(com):
            raise ValueError(f"{len(polys)} polygons for {len(com)} frames")
    return float(min(signed_distance_to_polygon(c, poly) for c, poly in zip(com, polys)))


def feet_drift_max(sole_positions) -> float:
    """Largest displacement of any sole from its position in the first frame, m.

    ``sole_positions`` (T, 2, 3): the sole frames' world positions (left, right), m.
    """
    s = _as(sole_positions, 3, "sole_positions", (3,))
    return float(np.linalg.norm(s - s[0], axis=-1).max())


def sole_tilt_max_deg(sole_normals) -> float:
    """Largest angle any sole's normal turned from the first frame's, degrees: a sole standing
    on the floor stays near 0; one rocking over its edge (a robot toppling) tilts. (Against
    the first frame, not the vertical: HRP-4's sole frames stand 0.3 degrees off it at
    half-sitting, and a real robot's IMU has its bias.)

    ``sole_normals`` (T, n_soles, 3): the sole frames' z axes in the world.
    """
    n = _as(sole_normals, 3, "sole_normals", (3,))
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    cos = np.einsum("tsk,sk->ts", n, n[0])
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max())


def base_tilt_deg(q) -> np.ndarray:
    """(T,) angle of the base's z axis from the vertical, degrees, from pinocchio configurations
    (T, nq) (the quaternion x y z w at q[3:7])."""
    quat = _as(q, 2, "q")[:, 3:7]
    quat = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    zz = 1.0 - 2.0 * (quat[:, 0] ** 2 + quat[:, 1] ** 2)
    return np.degrees(np.arccos(np.clip(zz, -1.0, 1.0)))


#: Below this height, m, the box lies on the floor: dropped (the tables' tops stand at 0.7 m).
BOX_DROPPED_BELOW_M = 0.15


def box_task(box_centres, planned_end) -> dict:
    """Did the box task succeed, as a user judges it: ``object_lifted_m`` how high the box rose
    above where it started, ``object_final_error_m`` how far from ``planned_end`` (where the
    demonstrations put it, shifted by the object offset) it came to rest, m, and
    ``object_dropped`` whether it touched the floor. ``box_centres``: (T, 3) m, the run's."""
    box = _as(box_centres, 2, "box_centres", (3,))
    return {"object_lifted_m": float(box[:, 2].max() - box[0, 2]),
            "object_final_error_m": float(np.linalg.norm(box[-1] - np.asarray(planned_end, dtype=float))),
            "object_dropped": bool(box[:, 2].min() < BOX_DROPPED_BELOW_M)}


def fell(base_heights, threshold: float) -> bool:
    """True if the base (root link) height ever dropped below ``threshold`` (m).

    A standing HRP-4's waist is at ~0.75 m; e.g. threshold = 0.5 x the initial height.
    """
    return bool(np.min(_as(base_heights, 1, "base_heights")) < threshold)


# -- self-collision --------------------------------------------------------------------------------
def capsule_distance(a0, a1, radius_a, b0, b1, radius_b) -> np.ndarray:
    """Surface distance (m) between capsules (segment a0-a1, radius_a) and (b0-b1, radius_b);
    negative when they penetrate. World-space end points, (..., 3) arrays broadcast."""
    return segment_distance(a0, a1, b0, b1) - np.asarray(radius_a) - np.asarray(radius_b)


def capsule_segments(robot, kinematics, q) -> np.ndarray:
    """(C, 2, 3) world end points of ``robot.cylinders`` (treated as capsules) at configuration q.

    ``kinematics`` is a :class:`motionmesh.kinematics.RobotKinematics` of ``robot`` (updated
    here at q); q its pinocchio configuration.
    """
    import pinocchio as pin

    kinematics.update(q, jacobians=False)
    out = np.empty((len(robot.cylinders), 2, 3))
    for k, cyl in enumerate(robot.cylinders):
        m = kinematics.data.oMf[kinematics.model.getFrameId(cyl.link, pin.FrameType.BODY)]
        out[k, 0], out[k, 1] = m.act(np.asarray(cyl.p0)), m.act(np.asarray(cyl.p1))
    return out


def self_collisions(segments, radii, pairs, margin: float = 0.0) -> int:
    """Number of frames in which any checked capsule pair penetrates.

    Args:
        segments: (T, C, 2, 3) capsule axis end points per frame, world, m (see
            :func:`capsule_segments`).
        radii: (C,) capsule radii, m (``[c.radius for c in robot.cylinders]``).
        pairs: (P, 2) index pairs into the capsules (``robot.collision_pairs``).
        margin: a pair counts as colliding when its surface distance is < -margin (m);
            0 = any penetration.
    """
    seg = np.asarray(segments, dtype=float)
    if seg.ndim != 4 or seg.shape[2:] != (2, 3):
        raise ValueError(f"segments: expected (T, C, 2, 3), got {seg.shape}")
    radii = np.asarray(radii, dtype=float)
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    if len(pairs) == 0:
        return 0
    i, k = pairs[:, 0], pairs[:, 1]
    colliding = 0
    # a block of frames at a time: all at once, a 10-minute run's 120,000 frames of HRP-4's pairs
    # took 7 GB in temporaries at the end of up's soak
    for start in range(0, len(seg), FRAMES_PER_BLOCK):
        block = seg[start:start + FRAMES_PER_BLOCK]
        dist = capsule_distance(block[:, i, 0], block[:, i, 1], radii[i], block[:, k, 0], block[:, k, 1], radii[k])
        colliding += int(np.count_nonzero((dist < -margin).any(axis=1)))
    return colliding


#: Frames whose capsule pairs are measured at once by :func:`self_collisions` (a few MB each).
FRAMES_PER_BLOCK = 1000


# -- the URDF's real collision shapes (exact distances via coal) ------------------------------------
#: Pairs of URDF shapes at most this many joints apart on the kinematic tree are not checked
#: (they meet at the joints between them by construction): PyBullet's rule, so the metric
#: judges what the physics simulation would.
URDF_MIN_JOINTS_APART = 4
#: Pairs closer than this (m) at half-sitting are not checked (built overlapping), like PyBullet.
URDF_TOUCHING_AT_HALF_SITTING = 1e-3


def _tree_joints_apart(model, joint_a: int, joint_b: int) -> int:
    def chain(j):
        out = set()
        while j > 1:  # joint 1 is the free flyer
            out.add(j)
            j = model.parents[j]
        return out

    return len(chain(joint_a) ^ chain(joint_b))


class UrdfShapes:
    """The robot's URDF collision shapes (pinocchio GeometryModel, coal) and exact signed
    distances between them (m, negative = penetration depth).

    ``pairs`` (names of links with a URDF collision shape) default to every pair at least
    :data:`URDF_MIN_JOINTS_APART` joints apart that does not touch at half-sitting.
    """

    def __init__(self, robot, pairs: Sequence[tuple[str, str]] | None = None):
        import pinocchio as pin

        from motionmesh.robots.registry import build_pinocchio_model, half_sitting_configuration

        self.model = build_pinocchio_model(robot)
        self.data = self.model.createData()
        self.geometry = pin.buildGeomFromUrdf(self.model, str(robot.urdf_path), pin.GeometryType.COLLISION)
        objects = list(self.geometry.geometryObjects)
        #: link name of each geometry object
        self.links = [self.model.frames[g.parentFrame].name for g in objects]
        if pairs is None:
            candidates = [(a, b) for a in range(len(objects)) for b in range(a + 1, len(objects))
                          if _tree_joints_apart(self.model, objects[a].parentJoint, objects[b].parentJoint)
                          >= URDF_MIN_JOINTS_APART]
            self._set_pairs(candidates)
            d0 = self.distances(half_sitting_configuration(robot, self.model))
            candidates = [c for c, d in zip(candidates, d0) if d >= URDF_TOUCHING_AT_HALF_SITTING]
        else:
            candidates = []
            for la, lb in pairs:
                ia = [k for k, n in enumerate(self.links) if n == la]
                ib = [k for k, n in enumerate(self.links) if n == lb]
                if not ia or not ib:
                    raise ValueError(f"{robot.name}: no URDF collision shape on {la if not ia else lb!r}")
                candidates += [(a, b) for a in ia for b in ib]
        self._set_pairs(candidates)

    @property
    def has_meshes(self) -> bool:
        """Some collision shape is a triangle mesh (JVRC-1: ~60 ms per configuration, against
        ~60 us for HRP-4's boxes and cylinders)."""
        import coal

        return any(isinstance(g.geometry, coal.BVHModelBase) for g in self.geometry.geometryObjects)

    def _set_pairs(self, index_pairs) -> None:
        import pinocchio as pin

        self.geometry.removeAllCollisionPairs()
        for a, b in index_pairs:
            self.geometry.addCollisionPair(pin.CollisionPair(int(a), int(b)))
        self.geom_data = pin.GeometryData(self.geometry)
        #: (P, 2) link names of the checked pairs
        self.pair_links = [(self.links[a], self.links[b]) for a, b in index_pairs]

    def distances(self, q) -> np.ndarray:
        """(P,) signed surface distance of every checked pair at pinocchio configuration q, m."""
        import pinocchio as pin

        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        pin.updateGeometryPlacements(self.model, self.data, self.geometry, self.geom_data)
        pin.computeDistances(self.geometry, self.geom_data)
        return np.array([r.min_distance for r in self.geom_data.distanceResults])

    def trajectory(self, q, stride: int = 1) -> np.ndarray:
        """(ceil(T / stride), P) distances at every ``stride``-th configuration of q (T, nq)."""
        q = _as(q, 2, "q")
        return np.array([self.distances(x) for x in q[::stride]]).reshape(-1, len(self.pair_links))


#: Frames between exact self-collision checks on a robot with mesh collision shapes (every 20th
#: frame = every 0.1 s at 200 Hz: ~4 s for a 6 s JVRC-1 run instead of ~70 s).
MESH_CHECK_STRIDE = 20


def urdf_self_collisions(robot, q, stride: int | None = None, tolerance: float = 0.0) -> int:
    """Number of checked frames in which any two of the URDF's collision shapes interpenetrate.

    Exact (coal's GJK/EPA on the URDF's boxes and cylinders), so unlike :func:`self_collisions`
    on the enclosing capsules it does not count a palm resting on a thigh, but does count any
    real interpenetration. Pairs: :class:`UrdfShapes`' default (the ones PyBullet checks).

    Args:
        robot: a :class:`motionmesh.robots.registry.RobotDescription` with primitive
            collision shapes (HRP-4).
        q: (T, nq) pinocchio configurations (``Recording.q``).
        stride: check every ``stride``-th frame (1 = all; ~60 us per HRP-4 frame); None = every
            frame for primitive shapes, every :data:`MESH_CHECK_STRIDE`-th for mesh shapes.
        tolerance: a pair counts when its signed distance is < -tolerance (m); 0 = any
            penetration.
    """
    shapes = UrdfShapes(robot)
    if stride is None:
        stride = MESH_CHECK_STRIDE if shapes.has_meshes else 1
    d = shapes.trajectory(q, stride)
    return int(np.count_nonzero((d < -tolerance).any(axis=1)))  # no pairs: (T, 0), no frame counts


def shape_links_below(shapes: UrdfShapes, link: str) -> list[str]:
    """The links with a URDF collision shape on ``link`` and on every link below it (sorted)."""
    model = shapes.model
    below = {model.frames[model.getFrameId(link)].parentJoint}
    for j in range(1, model.njoints):  # pinocchio numbers a joint after its parent
        if model.parents[j] in below:
            below.add(j)
    return sorted({shapes.links[k] for k, g in enumerate(shapes.geometry.geometryObjects) if g.parentJoint in below})


def hand_thigh_gap(robot, q) -> np.ndarray:
    """(T, 2) exact gap (m) between each hand and its own thigh, [left, right]; < 0 penetrating.

    The hand is the URDF collision shapes of the link carrying the ``{l,r}_hand`` mesh point
    and of the links below it (HRP-4: palm box, gripper and thumb boxes); the thigh is the
    shape of the ``{l,r}_hip`` point's link (HRP-4: the HIP_P cylinder). A palm resting on the
    thigh has gap ~0 (the demonstrations put the palm on the thigh's front: gap 0 within the
    ~6 mm noise of the generator), so this measures "hands on the lap" directly, unlike a
    score of keypoint distances, whose value on contact depends on the thigh's radius and
    where along it the hand rests.
    """
    base = UrdfShapes(robot, pairs=[])
    pairs = {}
    for side in ("l", "r"):
        thigh = robot.points[f"{side}_hip"][0]
        pairs[side] = [(hand, thigh) for hand in shape_links_below(base, robot.points[f"{side}_hand"][0])]
    shapes = UrdfShapes(robot, pairs=pairs["l"] + pairs["r"])
    left_pairs = set(pairs["l"])
    left = np.array([pair in left_pairs for pair in shapes.pair_links])
    d = shapes.trajectory(q)
    return np.stack([d[:, left].min(axis=1), d[:, ~left].min(axis=1)], axis=1)
