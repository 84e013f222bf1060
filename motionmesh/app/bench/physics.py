"""The PyBullet HRP-4 box scene's real-time factor: simulated seconds per wall-clock second,
the robot holding half-sitting beside the table and box, at the backend's physics step."""

from __future__ import annotations

import time


def real_time_factor(model, physics_step_s: float, simulated_s: float = 2.0, solver_iterations: int | None = None,
                     period_s: float = 0.005) -> float:
    """Simulated time / wall time of ``simulated_s`` of the box scene at 200 Hz control, its
    physics stepped at ``physics_step_s`` (``solver_iterations``: the backend's default)."""
    from motionmesh.robots.registry import load_robot
    from robot_bridge.pybullet_backend import PyBulletBackend
    from robot_bridge.scene import Scene

    robot = load_robot(model.robot)
    scene = Scene.reproduction_box(model.object_trajectory[0], (0.0, 0.0, 0.0), end_corners=model.object_trajectory[-1])
    kw = {} if solver_iterations is None else {"solver_iterations": solver_iterations}
    backend = PyBulletBackend(robot, scene, period_s=period_s, physics_step_s=physics_step_s, **kw)
    backend.configure()
    backend.activate()
    try:
        steps = max(int(round(simulated_s / period_s)), 1)
        started = time.perf_counter()
        for _ in range(steps):
            backend.step()
        wall = time.perf_counter() - started
    finally:
        backend.shutdown()
    return steps * period_s / wall
