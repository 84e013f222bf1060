"""The tick's peer: pink's ``solve_ik`` (stephane-caron/pink, package ``pin-pink``) on our own
HRP-4 model, with a frame-position task at each of the box model's robot points (the 8 box
corners are no robot frames), a CoM task and a posture task, tracking the same motion: the
points', CoM's and joints' positions along the model's joint-angle prototype (eq. 29's
theta^_t) at half-sitting's base. One tick = set the targets, ``solve_ik``, integrate the
velocity over dt, update the configuration (FK and Jacobians, which our tick also does).
"""

from __future__ import annotations

import logging
import time
import warnings

import numpy as np

from motionmesh.app.bench.box_scene import ping_pong


def pink_available() -> bool:
    try:
        import pink  # noqa: F401
    except ImportError:
        return False
    return True


def _references(kin, model, q0):
    """Per model frame: the points' (P, 3) and CoM's (3,) positions and q along the prototype."""
    import pinocchio as pin

    order = [model.joint_baseline.joint_names.index(n) for n in kin.robot.joint_names]
    angles = model.joint_baseline.prototype[:, order]
    qs = np.repeat(q0[None], len(angles), axis=0)
    qs[:, kin.joint_q_index] = np.clip(angles, kin.robot.lower, kin.robot.upper)
    points, coms = [], []
    for q in qs:
        pin.forwardKinematics(kin.model, kin.data, q)
        pin.updateFramePlacements(kin.model, kin.data)
        points.append(np.array([kin.data.oMf[f].translation for f in kin.point_frame_ids]))
        coms.append(pin.centerOfMass(kin.model, kin.data, q).copy())
    return np.array(points), np.array(coms), qs


class PinkRunner:
    """pink ticking along the same motion; ``run(n)`` adds n timed ticks (see ``tick.interleaved``)."""

    def __init__(self, model, solver: str, dt: float = 0.005, warmup: int = 50):
        import pinocchio as pin
        from pink import Configuration
        from pink.tasks import ComTask, FrameTask, PostureTask

        from motionmesh.kinematics import RobotKinematics
        from motionmesh.robots.registry import half_sitting_configuration, load_robot

        robot = load_robot(model.robot)
        n_robot = list(model.point_kinds).count("robot")
        kin = RobotKinematics(robot, model.point_names[:n_robot])
        q0 = half_sitting_configuration(robot, kin.model)
        self.points, self.coms, self.qs = _references(kin, model, q0)
        names = [kin.model.frames[int(f)].name for f in kin.point_frame_ids]
        self.frame_tasks = [FrameTask(name, position_cost=1.0, orientation_cost=0.0) for name in names]
        self.com_task = ComTask(cost=1.0)
        self.posture = PostureTask(cost=1e-3)
        self.tasks = [*self.frame_tasks, self.com_task, self.posture]
        self.configuration = Configuration(kin.model, kin.data, q0.copy())
        self.solver, self.dt = solver, dt
        self.durations: list[float] = []
        self._tick = 0
        self._target = pin.SE3.Identity()
        self.run(warmup, timed=False)

    def run(self, ticks: int, timed: bool = True) -> None:
        from pink import solve_ik

        frames = ping_pong(len(self.qs), ticks, self._tick)
        durations = np.zeros(ticks)
        target, configuration = self._target, self.configuration
        # pink logs a warning through the root logger whenever q grazes a limit (a gripper sits
        # on its limit in half-sitting): not part of its tick, and noise in the table
        logging.disable(logging.WARNING)
        try:
            with warnings.catch_warnings():
                # qpsolvers warns that it converts pink's dense matrices for OSQP (every tick)
                warnings.simplefilter("ignore")
                for k, frame in enumerate(frames):
                    started = time.perf_counter()
                    for task, position in zip(self.frame_tasks, self.points[frame]):
                        target.translation = position
                        task.set_target(target)
                    self.com_task.set_target(self.coms[frame])
                    self.posture.set_target(self.qs[frame])
                    velocity = solve_ik(configuration, self.tasks, self.dt, solver=self.solver, safety_break=False)
                    configuration.integrate_inplace(velocity, self.dt)
                    durations[k] = time.perf_counter() - started
        finally:
            logging.disable(logging.NOTSET)
        self._tick += ticks
        if timed:
            self.durations.extend(durations.tolist())


def time_pink(model, solver: str, ticks: int, dt: float = 0.005, warmup: int = 50) -> dict:
    """Percentiles (ms) of pink ticks with the QP solver ``solver`` (``daqp`` or ``osqp``)."""
    from motionmesh.app.bench.tick import interleaved

    return interleaved({"pink": PinkRunner(model, solver, dt, warmup)}, ticks, rounds=1)["pink"]
