"""Benchmark: is the tick of this tree as fast as that of another commit, on the same model?

    python benchmarks/compare_tick.py [--against f7e17ab] [--rounds 6] [--ticks 2000]

Checks the other commit out in a git worktree (in a temporary folder, removed afterwards), saves
one box model (3 generated demonstrations), then times the controller service's tick
(``ControllerCore.tick``, the default options: the full mesh, every constraint, the box's object
points and guard) on it, in alternating processes: old, new, old, new, ... (``--rounds`` of
each), so that a change of the machine's load hits both alike. Each process answers states of a
robot standing in half-sitting (the core integrates its own reference), the motion restarted
when done, and times ``--ticks`` of the ticks that stepped, after 100 of warm-up, in the
real-time loop (one BLAS thread, the GC frozen). Prints each round's p50 and p99, the median of
the rounds' p50s and their ratio, new / old, and the median of each round's new / old.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: What each process runs, in the tree given as its working folder and first on sys.path.
TIMER = r"""
import json, sys, time
import numpy as np
from controller.core import ControllerConfig, ControllerCore
from controller.solve_ik import lockstep_clock
from motionmesh.kinematics import RobotKinematics
from motionmesh.model_artifact import load_model
from motionmesh.realtime import realtime_loop
from motionmesh.robots.registry import half_sitting_configuration, load_robot
from motionmesh.wire import StateMessage
from robot_bridge.scene import BOX_CORNER_OFFSETS, box_pose_from_corners

model = load_model(sys.argv[1])
ticks = int(sys.argv[2])
robot = load_robot(model.robot)
core = ControllerCore(ControllerConfig(settle_s=0.1), clock=lockstep_clock)
core.configure({"robot": robot.name, "joint_names": list(robot.joint_names),
                "objects": [{"name": "box", "points": BOX_CORNER_OFFSETS.tolist()}]})
core.activate()
core.offer(model)
kin = RobotKinematics(robot, ())
q = half_sitting_configuration(robot, kin.model)
centre, quat = box_pose_from_corners(model.object_trajectory[0], level=False)
box = np.concatenate([centre, quat])[None]
joints, zeros = kin.joint_angles(q), np.zeros(len(robot.joint_names))
durations, seq = [], 0
with realtime_loop():
    while len(durations) < ticks + 100:
        state = StateMessage(seq, seq * 0.005, joints, zeros, q[:3], q[3:7], box, False)
        seq += 1
        if core.phase in ("idle", "done"):
            core.request("restart")
        start = time.perf_counter()
        _, record = core.tick(state)
        elapsed = time.perf_counter() - start
        if record.outcome != "hold":
            durations.append(elapsed)
durations = durations[100:]
print(json.dumps({"p50_ms": float(np.median(durations) * 1e3), "p99_ms": float(np.percentile(durations, 99) * 1e3)}))
"""


def _run(tree: Path, model: Path, ticks: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", TIMER, str(model), str(ticks)], cwd=tree, env=env,
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--against", default="f7e17ab", help="the commit to compare with (default: main before "
                                                            "the one-controller issue)")
    parser.add_argument("--rounds", type=int, default=6, help="processes of each tree, alternating")
    parser.add_argument("--ticks", type=int, default=2000, help="timed ticks per process")
    args = parser.parse_args(argv)
    from learning.demos.generate import generate_demonstrations
    from learning.pipeline import learn
    from learning.settings import load_learn_settings
    from motionmesh.model_artifact import save_model

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old = tmp / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old), args.against],
                       check=True, capture_output=True)
        try:
            files = generate_demonstrations("box", tmp / "demos", count=3, seed=0)
            model = save_model(learn(files, "box", "hrp4", load_learn_settings()), tmp / "box.mmm")
            results = {"old": [], "new": []}
            for k in range(args.rounds):
                for name, tree in (("old", old), ("new", ROOT)):
                    results[name].append(_run(tree, model, args.ticks))
                    print(f"round {k + 1} {name}: p50 {results[name][-1]['p50_ms']:.3f} ms, "
                          f"p99 {results[name][-1]['p99_ms']:.3f} ms", flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], capture_output=True)
    medians = {name: statistics.median(r["p50_ms"] for r in rows) for name, rows in results.items()}
    paired = statistics.median(new["p50_ms"] / old["p50_ms"] for old, new in zip(results["old"], results["new"]))
    print(f"median p50: old ({args.against}) {medians['old']:.3f} ms, new {medians['new']:.3f} ms, "
          f"new / old {medians['new'] / medians['old']:.3f}; median of the rounds' new / old {paired:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
