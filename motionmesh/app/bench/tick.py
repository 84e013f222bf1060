"""Our controller's tick, from the state's arrays to the joint command (``step``), lockstep on
the kinematic robot: q_next is the next tick's measured state."""

from __future__ import annotations

import time
from collections import Counter

import numpy as np

from motionmesh.app.bench.box_scene import ping_pong
from motionmesh.realtime import percentiles_ms, realtime_loop


def make_controller(model, config=None, budget: bool = False):
    """The controller of ``config`` (:class:`~controller.config.ControllerConfig`; default: the
    mesh with all constraints) built as the service builds it, reset at half-sitting, and that q.

    ``budget``: the tick's budget runs on the wall clock (as in the service: a late tick skips
    stage 2); otherwise every tick solves both stages (the method's own cost, what the
    figures compare)."""
    from controller.build import build_controller
    from controller.config import ControllerConfig
    from controller.solve_ik import lockstep_clock
    from motionmesh.robots.registry import half_sitting_configuration, load_robot

    robot = load_robot(model.robot)
    controller = build_controller(robot, model, config or ControllerConfig(),
                                  clock=time.perf_counter if budget else lockstep_clock)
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


def time_ticks(controller, q: np.ndarray, ticks: int, warmup: int = 50) -> tuple[dict, dict]:
    """Percentiles (ms) of ``ticks`` ticks after ``warmup`` ticks, and the ticks' outcomes."""
    runner = TickRunner(controller, q, warmup)
    timing = interleaved({"tick": runner}, ticks, rounds=1)["tick"]
    return timing, runner.outcomes()
