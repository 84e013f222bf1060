"""Balance: keep the COM's ground projection at the support polygon's centre (eq. 15).

    e_com = p_com^ref - p_com            (m, R^2: world x, y of the centre of mass)
    r_com = K_com e_com                  (eq. 15; m per tick)
    J_com = first two rows of dp_com/dv  (m per unit of v; pinocchio's jacobianCenterOfMass)

Given sufficiently slow motion (the paper's assumption) a COM projection inside the support
polygon keeps the robot standing. p_com^ref is the midpoint of the two soles' centres, which
is also the centre of the convex hull of both sole rectangles (:func:`support_polygon`) for
two parallel, equally sized feet.
"""

from __future__ import annotations


import numpy as np
import pinocchio as pin

from controller.metrics import signed_distance_to_polygon, support_polygon  # noqa: F401  (re-exported)


def point_in_polygon(polygon: np.ndarray, point: np.ndarray) -> float:
    """Signed distance (m) from ``point`` (2,) to the boundary of a convex ``polygon``:
    positive inside, negative outside (the metrics' exact distance, so the controller's
    per-tick COM margin and ``com_margin_min`` agree)."""
    return signed_distance_to_polygon(point, polygon)


class SupportMargin:
    """``point_in_polygon`` for one fixed convex polygon, fast where it matters: inside a convex
    polygon the distance to its boundary is the smallest distance to its edges' lines, one
    matrix-vector product with half-planes set up once (a tick's COM margin costs ~5 us instead
    of ~200); outside (a robot about to fall) it falls back to the exact distance."""

    def __init__(self, polygon: np.ndarray):
        self.polygon = np.asarray(polygon, dtype=float)
        a, b = self.polygon, np.roll(self.polygon, -1, axis=0)
        edge = b - a
        area2 = np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])  # > 0 for counter-clockwise
        inward = np.sign(area2) * np.stack([-edge[:, 1], edge[:, 0]], axis=1)
        inward /= np.linalg.norm(inward, axis=1, keepdims=True)
        self._normals = inward
        self._offsets = np.einsum("ij,ij->i", inward, a)

    def __call__(self, point: np.ndarray) -> float:
        margin = float((self._normals @ point - self._offsets).min())
        return margin if margin >= 0 else point_in_polygon(self.polygon, point)


class ComTask:
    """The COM task of eq. 15 (2 rows).

    Args:
        kin: the robot's kinematics.
        gain: K_com (per tick).
        lm_damping: mu, m/rad^2: adds mu |r_com| to its stage's damping (``solve_ik``).
    """

    dim = 2

    def __init__(self, kin, gain: float, lm_damping: float = 0.0):
        self.gain = float(gain)
        self.lm_damping = float(lm_damping)
        self.reference = np.zeros(2)
        self._error = np.zeros(2)
        self._command = np.zeros(2)

    def set_reference(self, p_ref: np.ndarray) -> None:
        """p_com^ref (2,), m: world x, y."""
        self.reference[:] = p_ref

    def set_reference_from_soles(self, kin) -> np.ndarray:
        """p_com^ref = midpoint of the two sole centres at kin's current state; returned."""
        left, right = (kin.frame_placement(fid).translation for fid in kin.sole_frame_ids)
        self.reference[:] = (left[:2] + right[:2]) / 2
        return self.reference

    def com_position(self, kin) -> np.ndarray:
        """World COM (3,), m, at kin's current state (forward kinematics already run)."""
        return pin.centerOfMass(kin.model, kin.data, pin.KinematicLevel.POSITION, False)

    def compute_error(self, kin, q: np.ndarray) -> np.ndarray:
        """e_com = p_ref - p_com (2,), m."""
        np.subtract(self.reference, self.com_position(kin)[:2], out=self._error)
        return self._error

    def compute_jacobian(self, kin, q: np.ndarray) -> np.ndarray:
        """dp_com,xy/dv (2, nv); also leaves ``kin.data.com[0]`` at q."""
        return pin.jacobianCenterOfMass(kin.model, kin.data, False)[:2]

    #: rows of :meth:`row_space`
    row_space_dim = 2

    def compute(self, kin, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        jac = self.compute_jacobian(kin, q)
        self._last_jacobian = jac
        np.subtract(self.reference, kin.data.com[0][:2], out=self._error)
        np.multiply(self.gain, self._error, out=self._command)
        return self._command, jac

    def row_space(self) -> np.ndarray:
        """Rows spanning this task's Jacobian rows at the last ``compute`` (its own 2 rows)."""
        return self._last_jacobian
