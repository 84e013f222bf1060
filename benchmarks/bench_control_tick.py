"""Benchmark: one 200 Hz control tick of the whole-body controllers on the box model.

    python benchmarks/bench_control_tick.py [--ticks 600]

Learns a box model from 3 generated demonstrations, then times ``step`` of the distance-mesh
controller (496 edges, two OSQP stages, self-collision bounds) and of the joint baseline, with
collision avoidance in both forms of :mod:`controller.tasks.distance_rows` (the default
inequality, the paper's equality rows), side by side in one run. Prints the median, 95th
percentile and worst tick, and the OSQP iterations of stage 2 (95th percentile, worst), with
Python's garbage collector on (as a plain loop runs) and the worst tick with it frozen (as a
real-time loop should run). The budget is 5 ms. Last, with ``tracemalloc``, the memory one
tick allocates (its peak above what was live before it: the temporaries numpy and OSQP make)
and what each of three windows of 200 ticks leaves behind (a leak grows in every window).
"""

from __future__ import annotations

import argparse
import gc
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from controller.settings import IKSettings
from controller.whole_body import JointIKController, MeshIKController
from learning.demos.generate import generate_demonstrations
from learning.pipeline import learn
from learning.settings import load_learn_settings
from motionmesh.robots.registry import half_sitting_configuration, load_robot


def _started(cls, robot, model, settings: IKSettings):
    """A controller reset at half-sitting, and that configuration."""
    controller = cls(robot, model, settings)
    q = half_sitting_configuration(robot, controller.kin.model)
    controller.reset(q)
    return controller, q


def _run(cls, robot, model, settings: IKSettings, ticks: int, gc_frozen: bool) -> tuple[np.ndarray, np.ndarray]:
    controller, q = _started(cls, robot, model, settings)
    times, iterations = [], []
    if gc_frozen:
        gc.collect()
        gc.freeze()
        gc.disable()
    try:
        for tick in range(ticks):
            started = time.perf_counter()
            q, info = controller.step(q, min(tick, model.n_frames - 1))
            times.append(time.perf_counter() - started)
            iterations.append(info.iterations[1])
    finally:
        if gc_frozen:
            gc.enable()
            gc.unfreeze()
    return np.array(times[20:]) * 1e3, np.array(iterations[20:])  # the first ticks warm OSQP up


def _allocations(cls, robot, model, settings: IKSettings, ticks: int = 200,
                 windows: int = 3) -> tuple[np.ndarray, list[int]]:
    """Per-tick allocation peaks (bytes) over the first window, and the net growth of traced
    memory over each of ``windows`` windows of ``ticks`` ticks (bytes): a leak grows in every
    window, a cache filling up only in the first."""
    controller, q = _started(cls, robot, model, settings)
    for tick in range(20):  # warm up: OSQP's workspace and the caches exist before measuring
        q, _ = controller.step(q, tick)
    peaks = np.zeros(ticks)  # allocated before tracing, so it is not counted as growth
    growth = []
    gc.collect()
    tracemalloc.start()
    try:
        tick = 20
        for window in range(windows):
            gc.collect()
            start, _ = tracemalloc.get_traced_memory()
            for k in range(ticks):
                before, _ = tracemalloc.get_traced_memory()
                tracemalloc.reset_peak()
                q, _ = controller.step(q, min(tick, model.n_frames - 1))
                if window == 0:
                    peaks[k] = tracemalloc.get_traced_memory()[1] - before
                tick += 1
            gc.collect()
            growth.append(tracemalloc.get_traced_memory()[0] - start)
    finally:
        tracemalloc.stop()
    return peaks, growth


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=600)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        demos = generate_demonstrations("box", Path(tmp), count=3, seed=0)
        model = learn(demos, "box", "hrp4", load_learn_settings(n_states=10))
    robot = load_robot("hrp4")
    print(f"control tick on {model.n_edges} edges, {args.ticks} ticks (budget 5 ms):")
    medians = {}
    for form in ("inequality", "equality"):
        for name, cls in (("mesh", MeshIKController), ("joint", JointIKController)):
            settings = IKSettings(collision_form=form)
            t, it = _run(cls, robot, model, settings, args.ticks, gc_frozen=False)
            t_frozen, _ = _run(cls, robot, model, settings, args.ticks, gc_frozen=True)
            medians[form, name] = np.median(t)
            print(f"  {form:<10} {name:<5} median {np.median(t):.2f} ms  p95 {np.percentile(t, 95):.2f} ms  "
                  f"worst {t.max():.2f} ms (gc frozen: {t_frozen.max():.2f} ms)  stage-2 iterations "
                  f"p95 {np.percentile(it, 95):.0f}, worst {it.max()}")
    print(f"  mesh / joint median ratio (inequality form) "
          f"{medians['inequality', 'mesh'] / medians['inequality', 'joint']:.2f}")
    print("memory per tick (tracemalloc, inequality form):")
    for name, cls in (("mesh", MeshIKController), ("joint", JointIKController)):
        peaks, growth = _allocations(cls, robot, model, IKSettings())
        print(f"  {name:<5} allocated per tick median {np.median(peaks) / 1024:.0f} KiB, worst "
              f"{peaks.max() / 1024:.0f} KiB; left behind by each {len(peaks)} ticks: "
              + ", ".join(f"{g / 1024:.1f}" for g in growth) + " KiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
