"""Fixed feet: three sampling points per sole held at their start positions (eq. 16).

Sampling points (the paper's trihedron), in each sole frame: the origin, 0.1 m along its x
and 0.1 m along its z, so position and orientation errors of a foot both show up as point
errors. With p_ij = T_i o_j (world, m) and p_ij^ref their positions at :meth:`FeetTask.set_reference`:

    c_f   = sum_ij |p_ij^ref - p_ij|^2                     (eq. 16, m^2)
    e_f   = [p_ij^ref - p_ij]_ij                          (18,) m, stacked
    r_f   = K_f e_f                                       (m per tick)
    J_f   = [J_v(sole_i) - [R_i o_j]_x J_w(sole_i)]_ij    (18, nv), world-aligned

DEVIATION: the paper uses the scalar task r_f = -K_f c_f, J_f = dc_f/dtheta, whose Jacobian
is zero at c_f = 0 and so cannot hold the feet; the 18 residuals are stacked instead (same
minimum, Gauss-Newton form of the same cost).
"""

from __future__ import annotations

import numpy as np

from motionmesh.kinematics import frame_rows, place_points, point_jacobians

#: Sampling points in each sole frame (m): origin, +0.1 m along x, +0.1 m along z.
SAMPLING_POINTS = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.1]])


class FeetTask:
    """The feet task of eq. 16 as 18 stacked residuals (2 soles x 3 points x 3 coordinates).

    Args:
        kin: the robot's kinematics (its ``sole_frame_ids`` are the feet).
        gain: K_f (per tick).
        points: (3, 3) sampling points in the sole frame, m.
        lm_damping: mu, m/rad^2: adds mu |r_f| to its stage's damping (``solve_ik``).
    """

    def __init__(self, kin, gain: float, points: np.ndarray = SAMPLING_POINTS, lm_damping: float = 0.0):
        self.gain = float(gain)
        self.lm_damping = float(lm_damping)
        self.frame_ids = tuple(kin.sole_frame_ids)
        self.points = np.asarray(points, dtype=float)
        self.dim = 3 * len(self.points) * len(self.frame_ids)
        self.reference = np.zeros((len(self.frame_ids) * len(self.points), 3))
        self._positions = np.zeros_like(self.reference)
        self._error = np.zeros(self.dim)
        self._command = np.zeros(self.dim)
        self._jacobian = np.zeros((self.dim, kin.nv))
        self._sole_jacobians = np.zeros((6 * len(self.frame_ids), kin.nv))
        n_soles, n_points = len(self.frame_ids), len(self.points)
        sole_of_point = np.repeat(np.asarray(self.frame_ids, dtype=np.int64), n_points)
        # the sampling points and the sole origins in the frames of the joints carrying the soles
        self._point_joint, self._point_local = kin.anchor(sole_of_point, np.tile(self.points, (n_soles, 1)))
        self._sole_joint, self._sole_local = kin.anchor(self.frame_ids, np.zeros((n_soles, 3)))
        self._sole_origin = np.zeros((n_soles, 3))
        self._point_jac = np.zeros((n_soles * n_points, 3, kin.nv))

    def point_positions(self, kin) -> np.ndarray:
        """(6, 3) world positions of the sampling points, m (a reused buffer)."""
        place_points(kin.joint_placements, self._point_joint, self._point_local, self._positions)
        return self._positions

    @property
    def last_error(self) -> np.ndarray:
        """e_f (18,) of the last ``compute_error`` / ``compute``, m."""
        return self._error

    def set_reference(self, kin) -> None:
        """Hold the sampling points where they are at kin's current state."""
        self.reference[:] = self.point_positions(kin)

    def compute_error(self, kin, q: np.ndarray) -> np.ndarray:
        """e_f = p^ref - p (18,), m."""
        np.subtract(self.reference, self.point_positions(kin), out=self._error.reshape(-1, 3))
        return self._error

    def cost(self, kin, q: np.ndarray) -> float:
        """c_f of eq. 16, m^2."""
        e = self.compute_error(kin, q)
        return float(e @ e)

    def compute_jacobian(self, kin, q: np.ndarray) -> np.ndarray:
        """(18, nv) translational Jacobians of the sampling points, world-aligned."""
        J, support = kin.joint_jacobians, kin.support
        point_jacobians(J, support, self._point_joint, self.point_positions(kin), self._point_jac)
        self._jacobian.reshape(-1, 3, self._jacobian.shape[1])[:] = self._point_jac
        place_points(kin.joint_placements, self._sole_joint, self._sole_local, self._sole_origin)
        for k in range(len(self.frame_ids)):
            frame_rows(J, support, self._sole_joint[k], self._sole_origin[k], self._sole_jacobians[6 * k:6 * k + 6])
        return self._jacobian

    @property
    def row_space_dim(self) -> int:
        return 6 * len(self.frame_ids)

    def row_space(self) -> np.ndarray:
        """Rows spanning the 18 sampling-point rows at the last ``compute``: each sole's 6 x nv
        frame Jacobian (three non-collinear points on a rigid sole move exactly as its frame),
        12 independent rows where the 18 have rank 12."""
        return self._sole_jacobians

    def compute(self, kin, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        jac = self.compute_jacobian(kin, q)
        np.multiply(self.gain, self.compute_error(kin, q), out=self._command)
        return self._command, jac
