"""Our controller's tick, from the state's arrays to the joint command (``step``), lockstep on
the kinematic robot: q_next is the next tick's measured state."""

from __future__ import annotations

import time
from collections import Counter

import numpy as np

from motionmesh.bench.box_scene import ping_pong
from motionmesh.realtime import percentiles_ms, realtime_loop


def make_controller(model, settings=None, weights=None, manipulability: bool = False, budget: bool = False):
    """A mesh controller (all constraints) reset at half-sitting, and that q.

    ``budget``: the tick's budget runs on the wall clock (as in the service: a late tick skips
    stage 2); otherwise every tick solves both stages (the method's own cost, what the
    figures compare)."""
    from controller.manipulability import ManipulabilityWeighting
    from controller.settings import IKSettings
    from controller.solve_ik import lockstep_clock
    from controller.whole_body import MeshIKController
    from motionmesh.robots.registry import half_sitting_configuration, load_robot

    robot = load_robot(model.robot)
    controller = MeshIKController(robot, model, settings or IKSettings(), weights_override=weights,
                                  clock=time.perf_counter if budget else lockstep_clock)
    if manipulability:
        from motionmesh.tools.reproduce import _manipulability_weights

        d_man = ManipulabilityWeighting(controller.kin, model.edges, len(controller.kin.point_names))
        controller.weighting = lambda kin, w, objects: _manipulability_weights(
            w, d_man(kin, objects if len(objects) else None), None)
    q = half_sitting_configuration(robot, controller.kin.model)
    controller.reset(q)
    return controller, q


def time_ticks(controller, q: np.ndarray, ticks: int, warmup: int = 50) -> tuple[dict, dict]:
    """Percentiles (ms) of ``ticks`` ticks after ``warmup`` ticks, and the ticks' outcomes."""
    frames = ping_pong(controller.model.n_frames, ticks + warmup)
    durations = np.zeros(ticks)
    before = Counter(controller.outcome_counts)
    with realtime_loop():
        for k, frame in enumerate(frames):
            started = time.perf_counter()
            q, _ = controller.step(q, int(frame))
            if k >= warmup:
                durations[k - warmup] = time.perf_counter() - started
    outcomes = Counter(controller.outcome_counts)
    outcomes.subtract(before)
    return percentiles_ms(durations), {f"{o}{': ' + r if r else ''}": n for (o, r), n in outcomes.items() if n}
