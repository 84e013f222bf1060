"""Imitation: gradient descent on the distance-mesh cost c_cf (eq. 11-12, cost eq. 5-8).

    e_2 = -c_cf                 (dimensionless, eq. 6 at the current frame's d^_t, W_t)
    r_2 = K_cf e_2 = -K_cf c_cf (eq. 12: c_cf should drop by K_cf c_cf per tick)
    J_2 = J_cf = dc_cf/dv       (eq. 8 and 11; 1 x nv, per unit of v)

The mesh points are the robot's mesh points (``kin.point_names``) followed by the object
points of this tick (their Jacobian rows are zero: the controller does not move objects).
Because J_2 has one row, the minimum-norm step is a Newton step on c_cf along its gradient;
damping (``IKSettings.lm_damping_mesh``) bounds it where J_cf vanishes at c_cf > 0.
"""

from __future__ import annotations

import numpy as np

from controller.cost import MIN_PROTOTYPE_LENGTH, DistanceMeshCost
from controller.kernels import mesh_normal_equations, mesh_residual_rows


class MeshTask:
    """The secondary task of the paper's method (1 row).

    Args:
        kin: the robot's kinematics, its points = the model's robot points, in order.
        edges: (E, 2) point index pairs (robot points, then object points).
        n_object_points: O, the object points after the robot points.
        gain: K_cf (per tick).
        lm_damping: mu, 1/rad^2: adds mu |r_2| = mu K_cf c_cf to its stage's damping.
    """

    dim = 1

    def __init__(self, kin, edges: np.ndarray, n_object_points: int, gain: float, lm_damping: float = 0.0):
        self.gain = float(gain)
        self.lm_damping = float(lm_damping)
        self.n_robot_points = len(kin.point_names)
        self.n_object_points = int(n_object_points)
        n_points = self.n_robot_points + self.n_object_points
        edges = np.asarray(edges)
        if edges.size and (edges.min() < 0 or edges.max() >= n_points):
            raise ValueError(f"mesh edges index {n_points} points")
        self.cost = DistanceMeshCost(edges, kin.nv)
        self.prototype = np.zeros(len(edges))
        self.weights = np.zeros(len(edges))
        self._points = np.zeros((n_points, 3))
        self._point_jac = np.zeros((n_points, 3, kin.nv))  # object rows stay zero
        self._error = np.zeros(1)
        self._command = np.zeros(1)
        self._jacobian = np.zeros((1, kin.nv))
        self.value = np.nan  # c_cf at the last evaluation

    def set_target(self, prototype: np.ndarray, weights: np.ndarray, object_points: np.ndarray | None) -> None:
        """This tick's d^_t (E,) m, W_t diagonal (E,) and object point positions (O, 3) m."""
        self.prototype[:] = prototype
        self.weights[:] = weights
        if self.n_object_points:
            self._points[self.n_robot_points:] = object_points

    def _update_points(self, kin) -> np.ndarray:
        self._points[:self.n_robot_points] = kin.point_positions()
        return self._points

    def compute_error(self, kin, q: np.ndarray) -> np.ndarray:
        """e_2 = [-c_cf] (1,)."""
        self.value = self.cost.compute_cost(self._update_points(kin), self.prototype, self.weights)
        self._error[0] = -self.value
        return self._error

    def compute_jacobian(self, kin, q: np.ndarray) -> np.ndarray:
        """J_cf (1, nv)."""
        return self.compute(kin, q)[1]

    def compute(self, kin, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        points = self._update_points(kin)
        self._point_jac[:self.n_robot_points] = kin.point_jacobians()
        self.value, grad = self.cost.compute_cost_and_gradient(points, self._point_jac, self.prototype, self.weights)
        self._error[0] = -self.value
        self._command[0] = self.gain * self._error[0]
        self._jacobian[0] = grad
        return self._command, self._jacobian


class MeshResidualTask(MeshTask):
    """The same imitation cost in residual (Gauss-Newton) form: one row per edge.

        e_2 = -W_t^{1/2} d_rel          (E,)   so that ||e_2||^2 = c_cf (eq. 6)
        r_2 = K_cf e_2                   (E,)   each weighted relative error shrinks by K_cf per tick
        J_2 = W_t^{1/2} diag(1/d^_t) dd~/dv   (E x nv, eq. 8 before the chain rule's sum)

    Deviation from eq. 11-12, on purpose: the scalar form asks c_cf to fall by K_cf c_cf per
    tick even where its minimum is above zero (the human's mesh is never exactly reachable by
    the robot), so its step ~ c_cf / |J_cf| grows as J_cf vanishes and the joints chatter at
    their speed limits; this form has the same minimum and converges to it (Gauss-Newton).
    """

    def __init__(self, kin, edges: np.ndarray, n_object_points: int, gain: float, lm_damping: float = 0.0):
        super().__init__(kin, edges, n_object_points, gain, lm_damping)
        self.edges = self.cost.edges
        self.dim = len(self.edges)
        self._error = np.zeros(self.dim)
        self._command = np.zeros(self.dim)
        self._jacobian = np.zeros((self.dim, kin.nv))
        self._sqrt_w = np.zeros(self.dim)
        self._scale = np.zeros(self.dim)
        n_coords = 3 * self.n_robot_points
        self._laplacian = np.zeros((n_coords, n_coords))
        self._edge_gradient = np.zeros(n_coords)
        self._coords_by_v = np.zeros((n_coords, kin.nv))
        self._normal = np.zeros((kin.nv, kin.nv))
        self._normal_rhs = np.zeros(kin.nv)

    def set_target(self, prototype: np.ndarray, weights: np.ndarray, object_points: np.ndarray | None) -> None:
        super().set_target(prototype, weights, object_points)
        np.sqrt(self.weights, out=self._sqrt_w)

    def compute_error(self, kin, q: np.ndarray) -> np.ndarray:
        rel = self.cost.compute_error(self._update_points(kin), self.prototype)
        np.multiply(-self._sqrt_w, rel, out=self._error)
        self.value = float(self._error @ self._error)
        return self._error

    def compute(self, kin, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        points = self._update_points(kin)
        self._point_jac[:self.n_robot_points] = kin.point_jacobians()
        self.value = mesh_residual_rows(points, self._point_jac, self.n_robot_points, self.edges, self.prototype,
                                        self._sqrt_w, MIN_PROTOTYPE_LENGTH, self._error, self._jacobian,
                                        self.cost._diff, self.cost._length)
        np.multiply(self.gain, self._error, out=self._command)
        return self._command, self._jacobian

    def compute_normal_equations(self, kin, q: np.ndarray, columns: np.ndarray | None = None
                                 ) -> tuple[np.ndarray, np.ndarray, float]:
        """(J_2^T J_2, J_2^T r_2, |r_2|) over the ``columns`` of v (all if None), as from
        :meth:`compute`'s rows but without forming them: Jp^T L Jp with the weighted edge
        Laplacian (:func:`~controller.kernels.mesh_normal_equations`), 72 x 72 for 24 robot
        points instead of the E x nv rows (496 x 40 on the box). The arrays are reused."""
        points = self._update_points(kin)
        n_coords = 3 * self.n_robot_points
        self.value = mesh_normal_equations(points, self.n_robot_points, self.edges, self.prototype, self._sqrt_w,
                                           MIN_PROTOTYPE_LENGTH, self._error, self.cost._diff, self.cost._length,
                                           self._laplacian, self._edge_gradient)
        jp = kin.point_jacobians().reshape(n_coords, -1)
        if columns is not None:
            jp = jp[:, columns]
        n = jp.shape[1]
        by_v = self._coords_by_v[:, :n]
        normal, rhs = self._normal[:n, :n], self._normal_rhs[:n]
        np.matmul(self._laplacian, jp, out=by_v)
        np.matmul(jp.T, by_v, out=normal)
        np.matmul(self._edge_gradient, jp, out=rhs)
        rhs *= self.gain
        np.multiply(self.gain, self._error, out=self._command)
        return normal, rhs, self.gain * float(np.sqrt(self.value))
