"""Robot kinematics on pinocchio: mesh-point positions and Jacobians, soles, COM.

Generalised coordinates follow pinocchio's free-flyer convention: q = [base position (3),
base quaternion x, y, z, w (4), joints (n)] with nq = 7 + n, and velocities v = [base linear
velocity (3, base frame), base angular velocity (3, base frame), joint rates (n)], nv = 6 + n.
Joint angles are always exchanged in ``RobotDescription.joint_names`` order.

Per tick the tasks read every link they need from one snapshot (:meth:`RobotKinematics.update`):
the placements of the joints that carry their frames (fetched from pinocchio once, about
1 us each) and pinocchio's joint Jacobians ``data.J``, from which compiled loops give each
point's position and Jacobian (:func:`place_points`, :func:`point_jacobians`). Reading each
frame through pinocchio's Python accessors instead cost 77 us for the 24 mesh points alone
against 32 us for the snapshot and the loops (measured side by side), and the collision and
feet tasks read 40 more frames.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numba import njit

from motionmesh.robots.registry import RobotDescription, build_pinocchio_model

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class RobotKinematics:
    """A robot's pinocchio model with its mesh points as frames.

    Call :meth:`update` with a configuration, then read positions and Jacobians; nothing is
    recomputed between reads.
    """

    def __init__(self, robot: RobotDescription, point_names: Sequence[str]):
        self.robot = robot
        self.model = build_pinocchio_model(robot)
        self.data = self.model.createData()
        self.point_names = tuple(point_names)
        self.point_frame_ids = [self._frame_id(f"mm_{name}") for name in self.point_names]
        self.sole_frame_ids = tuple(self._frame_id(name) for name in robot.sole_frames)
        joint_ids = [self.model.getJointId(name) for name in robot.joint_names]
        missing = [n for n, jid in zip(robot.joint_names, joint_ids) if jid >= self.model.njoints]
        if missing:
            raise ValueError(f"{robot.name}: joints {missing} not in the pinocchio model")
        self.joint_q_index = np.array([self.model.idx_qs[j] for j in joint_ids])
        self.joint_v_index = np.array([self.model.idx_vs[j] for j in joint_ids])
        self.nq = self.model.nq
        self.nv = self.model.nv
        self.n_joints = len(robot.joint_names)
        model = self.model
        #: (nframes,) the pinocchio joint each frame rides on, and its placement in that joint
        self.frame_joint = np.array([f.parentJoint for f in model.frames], dtype=np.int64)
        self._frame_in_joint = [f.placement.copy() for f in model.frames]
        #: (njoints, nv) True where a column of v moves joint i (its supporting chain); joint 0,
        #: the universe, moves with none
        self.support = np.zeros((model.njoints, self.nv), dtype=np.bool_)
        for i in range(1, model.njoints):
            for s in model.supports[i]:
                if s:
                    self.support[i, model.idx_vs[s]:model.idx_vs[s] + model.nvs[s]] = True
        #: (njoints, 4, 4) world placements of the watched joints at the last update
        self.joint_placements = np.tile(np.eye(4), (model.njoints, 1, 1))
        self._watched: tuple[int, ...] = ()
        self._joint_buffers: list = []
        self.point_joints, self._point_local = self.anchor(self.point_frame_ids, np.zeros((len(self.point_frame_ids), 3)))
        self._point_jac = np.zeros((len(self.point_names), 3, self.nv))
        self._point_pos = np.zeros((len(self.point_names), 3))

    def anchor(self, frame_ids, points) -> tuple[np.ndarray, np.ndarray]:
        """Points fixed in frames, re-expressed in the frames' joints, whose placements each
        :meth:`update` then fetches.

        Args:
            frame_ids: (k,) pinocchio frame ids.
            points: (k, 3) each point in its frame, m.

        Returns:
            (k,) the joint of each point and (k, 3) the point in that joint's frame, m: the
            arguments of :func:`place_points` and :func:`point_jacobians`.
        """
        frame_ids = np.asarray(frame_ids, dtype=np.int64).reshape(-1)
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        joints = self.frame_joint[frame_ids]
        local = np.array([self._frame_in_joint[f].act(p) for f, p in zip(frame_ids, points)]).reshape(-1, 3)
        self._watched = tuple(sorted(set(self._watched) | {int(j) for j in joints}))
        self._joint_buffers = [self.joint_placements[j] for j in self._watched]
        return joints, local

    def _frame_id(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise ValueError(f"{self.robot.name}: frame {name!r} not in the model")
        return self.model.getFrameId(name)

    # -- configurations -------------------------------------------------------------------
    def configuration(self, base_position, base_quaternion_xyzw, joint_angles) -> np.ndarray:
        """Pinocchio q from a base pose (m, unit quaternion x y z w) and joint angles (rad)."""
        q = np.zeros(self.nq)
        q[0:3] = base_position
        q[3:7] = np.asarray(base_quaternion_xyzw, dtype=float) / np.linalg.norm(base_quaternion_xyzw)
        q[self.joint_q_index] = joint_angles
        return q

    def joint_angles(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (rad) in ``joint_names`` order."""
        return np.asarray(q)[..., self.joint_q_index]

    def integrate(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """q (+) v on the configuration manifold (the base quaternion stays unit)."""
        return pin.integrate(self.model, q, v)

    # -- kinematics -----------------------------------------------------------------------
    def update(self, q: np.ndarray, jacobians: bool = True) -> None:
        """Forward kinematics at q (and the joint Jacobians if ``jacobians``)."""
        if jacobians:
            pin.computeJointJacobians(self.model, self.data, q)
        else:
            pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        placements = self.data.oMi
        for buffer, joint in zip(self._joint_buffers, self._watched):
            buffer[...] = placements[joint].homogeneous
        place_points(self.joint_placements, self.point_joints, self._point_local, self._point_pos)

    @property
    def joint_jacobians(self) -> np.ndarray:
        """(6, nv) pinocchio's ``data.J`` after :meth:`update`: column v is the spatial velocity
        (linear, angular; world frame, at the world origin) of the joint that owns it, per unit
        of v; a point p on joint i moves with ``support[i]`` of them as v + w x p."""
        return self.data.J

    def point_positions(self) -> np.ndarray:
        """(n, 3) world positions of the mesh points, metres (a fresh array)."""
        return self._point_pos.copy()

    def point_jacobians(self) -> np.ndarray:
        """(n, 3, nv) translational Jacobians of the mesh points, world-aligned.

        The returned array is reused by the next call (no per-tick allocation).
        """
        point_jacobians(self.data.J, self.support, self.point_joints, self._point_pos, self._point_jac)
        return self._point_jac

    def frame_placement(self, frame_id: int) -> pin.SE3:
        return self.data.oMf[frame_id]

    def frame_jacobian(self, frame_id: int) -> np.ndarray:
        """(6, nv) Jacobian of a frame, linear rows first, world-aligned."""
        return pin.getFrameJacobian(self.model, self.data, int(frame_id), _WORLD_ALIGNED)

    def center_of_mass(self, q: np.ndarray) -> np.ndarray:
        return pin.centerOfMass(self.model, self.data, q).copy()

    # -- configuration sampling -------------------------------------------------------------
    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration with joints uniform within their limits and a random base pose."""
        joints = rng.uniform(self.robot.lower, self.robot.upper)
        quat = rng.normal(size=4)
        return self.configuration(rng.uniform(-1, 1, 3), quat, joints)


@njit(cache=True)
def place_points(joint_placements, joints, local, out):  # pragma: no cover - compiled
    """out[k] = oMi[joints[k]] * local[k]: world positions (k, 3), m, of points given in their
    joints' frames (``RobotKinematics.anchor``), from ``joint_placements`` (njoints, 4, 4)."""
    for k in range(len(joints)):
        h = joint_placements[joints[k]]
        for i in range(3):
            out[k, i] = h[i, 3] + h[i, 0] * local[k, 0] + h[i, 1] * local[k, 1] + h[i, 2] * local[k, 2]


@njit(cache=True)
def point_jacobians(J, support, joints, points, out):  # pragma: no cover - compiled
    """out[k] (3, nv): the world-aligned translational Jacobian of the point ``points[k]``
    (world, m) fixed on joint ``joints[k]``: column v is v_v + w_v x p where the column moves the
    joint (``support``), else 0; (v_v, w_v) = ``J[:, v]``, pinocchio's world-frame joint
    Jacobians (``RobotKinematics.joint_jacobians``)."""
    nv = J.shape[1]
    for k in range(len(joints)):
        j = joints[k]
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        for v in range(nv):
            if support[j, v]:
                out[k, 0, v] = J[0, v] + J[4, v] * pz - J[5, v] * py
                out[k, 1, v] = J[1, v] + J[5, v] * px - J[3, v] * pz
                out[k, 2, v] = J[2, v] + J[3, v] * py - J[4, v] * px
            else:
                out[k, 0, v] = 0.0
                out[k, 1, v] = 0.0
                out[k, 2, v] = 0.0


@njit(cache=True)
def frame_rows(J, support, joint, origin, out):  # pragma: no cover - compiled
    """out (6, nv): the world-aligned Jacobian of a frame at ``origin`` (world, m) on ``joint``,
    linear rows (v + w x o) first, then angular (w); zero where the column does not move it."""
    nv = J.shape[1]
    ox, oy, oz = origin[0], origin[1], origin[2]
    for v in range(nv):
        if support[joint, v]:
            out[0, v] = J[0, v] + J[4, v] * oz - J[5, v] * oy
            out[1, v] = J[1, v] + J[5, v] * ox - J[3, v] * oz
            out[2, v] = J[2, v] + J[3, v] * oy - J[4, v] * ox
            out[3, v] = J[3, v]
            out[4, v] = J[4, v]
            out[5, v] = J[5, v]
        else:
            for i in range(6):
                out[i, v] = 0.0


def rigid_edges(
    kinematics: RobotKinematics,
    edges: np.ndarray,
    n_robot_points: int,
    n_samples: int = 64,
    tolerance_m: float = 1e-7,
    seed: int = 0,
) -> np.ndarray:
    """Edges whose length the robot's geometry fixes (paper sec. II-B: left out of W_t).

    An edge between two robot points is rigid when its length does not change over
    ``n_samples`` random configurations within the joint limits (points on one link, or
    separated only by joints whose axes pass through both). Object points are never rigid
    with the robot.

    Returns:
        (E,) bool mask.
    """
    rng = np.random.default_rng(seed)
    robot_edge = (edges[:, 0] < n_robot_points) & (edges[:, 1] < n_robot_points)
    sub = edges[robot_edge]
    lengths = np.empty((n_samples, len(sub)))
    for k in range(n_samples):
        kinematics.update(kinematics.random_configuration(rng), jacobians=False)
        pts = kinematics.point_positions()[:n_robot_points]
        lengths[k] = np.linalg.norm(pts[sub[:, 0]] - pts[sub[:, 1]], axis=1)
    mask = np.zeros(len(edges), dtype=bool)
    mask[robot_edge] = np.ptp(lengths, axis=0) < tolerance_m
    return mask
