"""``loop``: the robot bridge's 200 Hz loop in a hardware-in-the-loop ``up`` (real time, the
three services, the box motion replayed for the whole run, the box put back where the scene
placed it before each replay), beside a bare sleep loop on the
same :class:`~motionmesh.realtime.PeriodicClock` running at the same time in its own process,
so that both see the same machine load.

Figures: the bridge's wake-up lateness p50 / p99 (``loop_lateness_ms``), its missed states
(a state its command did not answer before the next boundary), the controller's missed ticks,
and the bare loop's lateness. Goal: 0 missed, lateness p99 <= the bare loop's p99 + 0.1 ms.

The soak: each service's resident memory from :data:`WARM_UP_S` of robot time in (its model
loaded, its code compiled, a motion run: each service's first ten seconds took 70 to 290 MB) to
the end (``memory_growth_mb``; goal < 10 MB each over the 10 minutes), and every counter of the
run's ``summary.json`` (``counters``: the bridge's, the controller's faults, the restarts).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

#: The hardware-in-the-loop run's length (the issue's figure: 10 minutes).
DURATION_S = 600.0
#: Robot time after which the soak's memory baseline is taken, s (a quarter of a shorter run).
WARM_UP_S = 30.0

_BARE_LOOP = ("import json, sys\nfrom motionmesh.realtime import bare_loop_lateness\n"
              "print(json.dumps(bare_loop_lateness(0.005, float(sys.argv[1]))))\n")



def loop(model, duration_s: float = DURATION_S, progress=None) -> dict:
    """Run ``up`` in real time for ``duration_s`` of robot time with ``model`` (restarting the
    motion each time it ends) and the bare loop beside it; the figures (module docstring)."""
    from motionmesh.app.services import request_motion, request_objects_back
    from motionmesh.app.up import UpSettings, run_up
    from motionmesh.errors import MotionMeshError
    from motionmesh.model_artifact import save_model
    from motionmesh.wire.session import free_endpoint

    with tempfile.TemporaryDirectory() as tmp:
        model_file = save_model(model, Path(tmp) / "model.mmm")
        endpoint = free_endpoint()
        settings = UpSettings(scenario=model.scenario, robot=model.robot, model=str(model_file),
                              duration_s=duration_s, out=str(Path(tmp) / "run"), endpoint=endpoint, quiet=True)
        bare: dict = {}
        motions = {"started": 0, "restarted": 0, "objects_back": 0}
        memory: dict = {}  # service -> [pid, first RSS, last RSS] (MB)

        warm_up_s = min(WARM_UP_S, duration_s / 4)

        def watch(supervisor, recorder):
            if recorder.states and recorder.states[-1].time_s >= warm_up_s:
                for name, service in supervisor.services.items():
                    rss = _rss_mb(service.process.pid)
                    if rss is not None:
                        seen = memory.get(name)
                        if seen is None or seen[0] != service.process.pid:  # first, or restarted: anew
                            memory[name] = [service.process.pid, rss, rss]
                        else:
                            seen[2] = rss
            if "process" not in bare:  # the motion's system is up: the floor runs beside it from now
                motions["started"] = 1
                left = max(duration_s - (recorder.states[-1].time_s if recorder.states else 0.0) - 1.0, 1.0)
                bare["process"] = subprocess.Popen([sys.executable, "-c", _BARE_LOOP, f"{left:.1f}"],
                                                   stdout=subprocess.PIPE, text=True)
            telemetry = recorder.telemetry or {}
            if telemetry.get("phase") == "done" and bare.get("restarting") != telemetry.get("ticks"):
                bare["restarting"] = telemetry.get("ticks")
                try:
                    # the box back first: the motion run again from where the last one left it
                    # reaches further each time (on main the fifth reached 48 cm out and tripped)
                    motions["objects_back"] += bool(request_objects_back(endpoint, model.robot).get("ok"))
                    motions["restarted"] += bool(request_motion(endpoint, "restart").get("ok"))
                except MotionMeshError:
                    pass  # a controller restarting: asked again at the next watch it reports done
            if progress is not None and recorder.states:
                progress(recorder.states[-1].time_s)

        summary_path = run_up(settings, on_watch=watch)
        summary = json.loads(summary_path.read_text())
        # the run's recordings (the budget: a 10-minute run under 500 MB)
        recording_mb = sum((summary_path.parent / name).stat().st_size for name in summary.get("recordings", [])) / 1e6
        process = bare.get("process")
        floor = json.loads(process.communicate(timeout=duration_s + 60)[0]) if process is not None else None
    bridge, controller = summary["bridge"], summary["controller"]
    n_motions = 1 + motions["restarted"] if motions["started"] else 0
    measures = {k: summary.get(k) for k in ("feet_drift_max", "com_margin_min", "sole_tilt_max_deg", "base_tilt_max_deg",
                                            "base_height_min_ratio")}
    return {"duration_s": duration_s, "loop_lateness_ms": bridge.get("loop_lateness_ms"),
            "bare_loop_lateness_ms": None if floor is None else floor["lateness_ms"],
            "bare_loop_priority": None if floor is None else floor["priority"],
            "bridge_missed": bridge.get("missed"), "bridge_overruns": bridge.get("overruns"),
            "states_sent": bridge.get("states_sent"), "command_latency_ms": bridge.get("command_latency_ms"),
            "controller_missed": controller.get("missed"), "controller_tick_ms_p99": controller.get("tick_ms_p99"),
            "motions": n_motions, "objects_put_back": motions["objects_back"],
            "ticks_stepped": sum((controller.get("outcomes") or {}).get(k, 0) for k in ("full", "primary")),
            "loop_worst": bridge.get("loop_worst"), "missed_seqs": bridge.get("missed_seqs"),
            "step_ms": bridge.get("step_ms"), "publish_ms": bridge.get("publish_ms"),
            "tripped": bridge.get("tripped"), "fell": summary.get("fell"),
            # what up's after-the-fact fall test read, over all the motions of the run
            "fall_measures": measures, "stood": _stood(measures, n_motions),
            "recording_mb": round(recording_mb, 1),
            "memory_growth_mb": {name: round(last - first, 1) for name, (_, first, last) in sorted(memory.items())},
            "counters": {"bridge": bridge, "controller_faults": controller.get("faults"),
                         "restarts": summary.get("restarts"), "ended": summary.get("ended")}}


def _stood(measures: dict, motions: int) -> bool | None:
    """up's fall test (:func:`motionmesh.app.reproduce.fallen`) with the feet's drift taken per
    motion: it allows a motion 2 cm of slide from the first frame, and the loop's motions follow
    on from each other (a 10-minute box loop crept 21 mm over 74 motions, 0.3 mm each, and up's
    whole-run test said it fell). None without the measures."""
    from motionmesh.app.reproduce import fallen

    if measures.get("base_height_min_ratio") is None or measures.get("feet_drift_max") is None or not motions:
        return None
    # the test's heights as ratios of the first: it sank below 0.6 of [1.0, the lowest]
    return not fallen([1.0, measures["base_height_min_ratio"]], measures["sole_tilt_max_deg"],
                      measures["com_margin_min"], measures["feet_drift_max"] / motions)


def _rss_mb(pid: int) -> float | None:
    """A process's resident memory, MB (Linux's /proc), or None if it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        return None
    return None
