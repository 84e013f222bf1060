"""Joint position, velocity and acceleration limits as bilateral bounds on one tick's step dq.

For every joint coordinate k among the IK's variables (rad per tick), with the previous
commanded step p_k (0 from standstill and after a hold), c_k = a_k dt^2 the largest change of
the step in one tick (acceleration limit a_k) and the room D_k to each position limit:

    velocity:      -vmax_k dt <= dq_k <= vmax_k dt
    acceleration:  p_k - c_k  <= dq_k <= p_k + c_k
    position:      dq_k + dq_k^2 / (2 c_k) <= D_k^upper      (and mirrored for the lower limit)

The position bound keeps the braking distance: after a step dq the joint can still stop
(decelerating by c_k per tick, which covers dq^2 / (2 c) - dq / 2) before the limit, so the
three sets never become jointly infeasible on the way to a limit; solved for dq it is
dq <= c (sqrt(1 + 2 D / c) - 1) (about D near the limit, sqrt(2 c D) far from it). Where the
state leaves no room (a joint measured outside its range, or moving too fast towards it after
the robot was pushed) the acceleration bound wins: the joint brakes as hard as its limit allows
and is then driven back, instead of the QP becoming infeasible. Free-flyer base coordinates
are unbounded. The paper handles joint limits "through an underlying controller with
bilateral boundaries"; here they are hard constraints of both QP stages
(:mod:`controller.solve_ik`).
"""

from __future__ import annotations

import numpy as np

from controller.kernels import joint_step_bounds


class JointLimits:
    """Bounds on the joint part of the step, for the IK variables ``columns`` of v.

    Args:
        kin: the robot's kinematics (``robot.lower``, ``upper``, ``velocity_limit``,
            ``acceleration_limit``).
        dt: control period, s.
        columns: indices into v of the IK's variables (all of v, or a subset).

    Attributes:
        variable_index: positions, within the variables, of the bounded (joint) coordinates.
        previous_step: (nb,) the last commanded step of those joints, rad per tick
            (:meth:`record_step`, :meth:`stop`).
    """

    def __init__(self, kin, dt: float, columns: np.ndarray):
        robot = kin.robot
        columns = np.asarray(columns)
        v_to_joint = {int(v): k for k, v in enumerate(kin.joint_v_index)}
        self.variable_index = np.array([i for i, c in enumerate(columns) if int(c) in v_to_joint], dtype=np.int64)
        joints = np.array([v_to_joint[int(columns[i])] for i in self.variable_index], dtype=np.int64)
        self.joint_index = joints  # into robot.joint_names
        self.q_index = np.asarray(kin.joint_q_index)[joints]
        self.lower = np.asarray(robot.lower, dtype=float)[joints]
        self.upper = np.asarray(robot.upper, dtype=float)[joints]
        self.dt = float(dt)
        self.max_step = np.asarray(robot.velocity_limit, dtype=float)[joints] * self.dt
        #: the largest change of the step in one tick, a dt^2 (rad per tick)
        self.max_step_change = np.asarray(robot.acceleration_limit, dtype=float)[joints] * self.dt**2
        self.previous_step = np.zeros(len(joints))
        self._lb = np.zeros(len(joints))
        self._ub = np.zeros(len(joints))
        self._angles = np.zeros(len(joints))

    @property
    def dim(self) -> int:
        return len(self.variable_index)

    def record_step(self, step: np.ndarray) -> None:
        """The joints' part of the step just commanded (dq[variable_index], rad per tick)."""
        self.previous_step[:] = step

    def stop(self) -> None:
        """The robot was held (or starts): the next step ramps up from standstill."""
        self.previous_step[:] = 0.0

    def compute_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lb, ub) on dq[variable_index], rad per tick (reused buffers), lb <= ub always."""
        np.take(np.asarray(q), self.q_index, out=self._angles)
        joint_step_bounds(self._angles, self.lower, self.upper, self.previous_step, self.max_step,
                          self.max_step_change, self._lb, self._ub)
        return self._lb, self._ub
