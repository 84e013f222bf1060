"""Our controller's tick: the service's (:class:`CoreRunner`: ``ControllerCore.tick``, a state in,
a command out, with the box's object points and guard), and the controller's ``step`` alone
(:class:`TickRunner`, lockstep on the kinematic robot: q_next is the next tick's measured state),
for the scaling sweep."""

from __future__ import annotations

import time
from collections import Counter

import numpy as np

from motionmesh.app.bench.box_scene import ping_pong
from motionmesh.realtime import percentiles_ms, realtime_loop


def make_controller(model, config=None):
    """The controller of ``config`` (:class:`~controller.config.ControllerConfig`; default: the
    mesh with all constraints) built as the service builds it, reset at half-sitting, and that
    q; every tick solves both stages (the method's own cost, what the figures compare)."""
    from controller.build import build_controller
    from controller.config import ControllerConfig
    from controller.solve_ik import lockstep_clock
    from motionmesh.robots.registry import half_sitting_configuration, load_robot

    robot = load_robot(model.robot)
    controller = build_controller(robot, model, config or ControllerConfig(), clock=lockstep_clock)
    q = half_sitting_configuration(robot, controller.kin.model)
    controller.reset(q)
    return controller, q


class TickRunner:
    """Our controller, ticking lockstep along the model played back and forth; ``run(n)`` adds n
    timed ticks (callable in rounds, interleaved with other runners: see ``interleaved``)."""

    def __init__(self, controller, q: np.ndarray, warmup: int = 50):
        self.controller, self.q = controller, q
        self.durations: list[float] = []
        self._tick = 0
        self._start = Counter(controller.outcome_counts)
        self.run(warmup, timed=False)

    def run(self, ticks: int, timed: bool = True) -> None:
        frames = ping_pong(self.controller.model.n_frames, ticks, self._tick)
        durations = np.zeros(ticks)
        controller, q = self.controller, self.q
        for k, frame in enumerate(frames):
            started = time.perf_counter()
            q, _ = controller.step(q, int(frame))
            durations[k] = time.perf_counter() - started
        self.q = q
        self._tick += ticks
        if timed:
            self.durations.extend(durations.tolist())

    def outcomes(self) -> dict:
        """The ticks' outcomes since construction (warm-up included), e.g. {"full": 5050}."""
        counts = Counter(self.controller.outcome_counts)
        counts.subtract(self._start)
        return {f"{o}{': ' + r if r else ''}": n for (o, r), n in counts.items() if n}


class CoreRunner:
    """The controller service's tick, :meth:`controller.core.ControllerCore.tick`, built from
    ``config`` (:class:`~controller.config.ControllerConfig`, default options) as the service
    builds it, answering the states of a robot standing in half-sitting with the box where the
    model's first frame has it (the core integrates its own reference: nothing needs to move;
    the box is never held, so the object guard is on throughout, the service's heavier case);
    the motion restarts when done. ``run(n)`` adds n timed ticks that stepped (the start's tick,
    which only resets, is not one); same interface as :class:`TickRunner`.

    ``budget``: the tick's budget runs on the wall clock (as in the service: a late tick skips
    stage 2); otherwise every tick solves both stages.
    """

    def __init__(self, model, config=None, budget: bool = False, warmup: int = 50):
        from dataclasses import replace

        from controller.config import ControllerConfig
        from controller.core import ControllerCore
        from controller.solve_ik import lockstep_clock
        from motionmesh.kinematics import RobotKinematics
        from motionmesh.robots.registry import half_sitting_configuration, load_robot
        from motionmesh.wire import StateMessage
        from robot_bridge.scene import BOX_CORNER_OFFSETS, box_pose_from_corners

        robot = load_robot(model.robot)
        config = replace(config or ControllerConfig(), robot=model.robot, task=model.scenario, settle_s=0.1)
        self.core = ControllerCore(config, clock=time.perf_counter if budget else lockstep_clock)
        box = model.object_trajectory is not None
        self.core.configure({"robot": robot.name, "joint_names": list(robot.joint_names),
                             "objects": [{"name": "box", "points": BOX_CORNER_OFFSETS.tolist()}] if box else []})
        self.core.activate()
        self.core.offer(model)
        kin = RobotKinematics(robot, ())
        q = half_sitting_configuration(robot, kin.model)
        poses = np.zeros((0, 7))
        if box:
            poses = np.concatenate(box_pose_from_corners(model.object_trajectory[0], level=False))[None]
        joints, still = kin.joint_angles(q), np.zeros(len(robot.joint_names))
        self._state = lambda seq: StateMessage(seq, seq * 0.005, joints, still, q[:3], q[3:7], poses, False)
        self._seq = 0
        self.durations: list[float] = []
        self.counts: Counter = Counter()
        self.run(warmup, timed=False)

    def run(self, ticks: int, timed: bool = True) -> None:
        from controller.core import DONE, IDLE, PHASE_HOLDS

        core, durations, done = self.core, [], 0
        while done < ticks:
            state = self._state(self._seq)
            self._seq += 1
            if core.phase in (IDLE, DONE):
                core.request("restart")
            started = time.perf_counter()
            _, record = core.tick(state)
            elapsed = time.perf_counter() - started
            if record.outcome == "hold" and record.reason in PHASE_HOLDS:
                continue  # the start's tick: it only resets
            self.counts[record.outcome, record.reason] += 1
            durations.append(elapsed)
            done += 1
        if timed:
            self.durations.extend(durations)

    def outcomes(self) -> dict:
        """The ticks' outcomes since construction (warm-up included), e.g. {"full": 5050}."""
        return {f"{o}{': ' + r if r else ''}": n for (o, r), n in self.counts.items() if n}


def interleaved(runners: dict, ticks: int, rounds: int = 10) -> dict:
    """Percentiles (ms) of ``ticks`` ticks of each runner, run in ``rounds`` round-robin blocks
    inside one realtime loop, so that a change of the machine's load hits every runner alike
    (the ratios between them are what the figures compare)."""
    block = max(ticks // rounds, 1)
    with realtime_loop():
        for _ in range(rounds):
            for runner in runners.values():
                runner.run(block)
    return {name: percentiles_ms(runner.durations) for name, runner in runners.items()}


def time_ticks(runner, ticks: int) -> tuple[dict, dict]:
    """Percentiles (ms) of ``ticks`` ticks of ``runner`` (after its warm-up), and the ticks' outcomes."""
    timing = interleaved({"tick": runner}, ticks, rounds=1)["tick"]
    return timing, runner.outcomes()
