"""The whole benchmark: every figure of ``motionmesh bench`` in one run (see the package)."""

from __future__ import annotations

import datetime
import os
import platform
from collections.abc import Callable

from motionmesh.errors import MotionMeshError

#: Ticks per measurement (full, --quick); the scaling points use a fifth of it each.
TICKS = {False: 20000, True: 5000}
SCALING_POINTS = (21, 32, 64, 128)
EDGE_FRACTIONS = (0.5, 0.2, 0.1, 0.05)
#: The issue's goals, as (figure, comparison) pairs, checked on every run.
GOALS = {
    "tick p50 <= 0.5 x pink-daqp p50": lambda r: r["controller_tick_ms"]["p50"] <= 0.5 * r["pink_daqp_ms"]["p50"],
    "tick p99 <= 1.2 x pink-daqp p50": lambda r: r["controller_tick_ms"]["p99"] <= 1.2 * r["pink_daqp_ms"]["p50"],
    "manipulability tick p50 <= pink-daqp p50":
        lambda r: r["manipulability_tick_ms"]["p50"] <= r["pink_daqp_ms"]["p50"],
    "10 % of the edges <= 0.6 x the full tick":
        lambda r: r["scaling"]["edges_fraction"]["0.1"]["p50"] <= 0.6 * r["scaling"]["points"]["32"]["p50"],
    "zenoh roundtrip p50 <= 1.5 x the bare floor's p50":
        lambda r: r["zenoh_roundtrip_ms"]["p50"] <= 1.5 * r["zenoh_floor_ms"]["p50"],
    "zenoh roundtrip p99 <= 1.5 ms": lambda r: r["zenoh_roundtrip_ms"]["p99"] <= 1.5,
    "pybullet real-time factor >= 2 at 1 kHz (the box scene)": lambda r: r["pybullet_rtf"]["period_1ms"] >= 2.0,
    "pybullet real-time factor >= 2 at the backend's physics step": lambda r: r["pybullet_rtf"]["period_5ms"] >= 2.0,
    "learn_s <= 1.3 x hmmlearn_s (box)": lambda r: r["learn"]["box"]["learn_s"] <= 1.3 * r["learn"]["box"]["hmmlearn_s"],
    "learn_s <= 1.3 x hmmlearn_s (clap)":
        lambda r: r["learn"]["clap"]["learn_s"] <= 1.3 * r["learn"]["clap"]["hmmlearn_s"],
    "a box run's rerun recording <= 500 MB per 10 minutes": lambda r: r["recording"]["mb_per_10_min"] <= 500.0,
    "wire: through the controller's own process, p99 <= its ticks' p99 + 0.5 ms": lambda r: (
        r["controller_process"]["roundtrip"]["p99"] <= r["controller_process"]["tick"]["p99"] + 0.5),
    "wire: through the controller's own process, max <= 4 ms":
        lambda r: r["controller_process"]["roundtrip"]["max"] <= 4.0,
    "loop: 0 missed states": lambda r: r["loop"]["bridge_missed"] == 0 and r["loop"]["controller_missed"] == 0,
    "loop: lateness p99 <= the bare loop's p99 + 0.1 ms":
        lambda r: r["loop"]["loop_lateness_ms"]["p99"] <= r["loop"]["bare_loop_lateness_ms"]["p99"] + 0.1,
    "loop: its rerun recording <= 500 MB per 10 minutes":
        lambda r: r["loop"]["recording_mb"] * 600.0 / r["loop"]["duration_s"] <= 500.0,
    "loop: every service's memory grows < 10 MB":
        lambda r: all(mb < 10.0 for mb in r["loop"]["memory_growth_mb"].values()),
    # a robot stopped by a trip (the bridge's watch: tilt, slip, COM) leaves the loop's figures
    # those of a held robot, not of the motion
    "loop: the robot ran the motion throughout (no trip)": lambda r: r["loop"]["tripped"] is None,
    "loop: the robot stood throughout (up's fall test, the feet's creep per motion)": lambda r: r["loop"]["stood"] is True,
}
#: the goals of the 10-minute loop, which --quick skips
LOOP_GOALS = ("loop: 0 missed states", "loop: lateness p99 <= the bare loop's p99 + 0.1 ms",
              "loop: its rerun recording <= 500 MB per 10 minutes", "loop: every service's memory grows < 10 MB",
              "loop: the robot ran the motion throughout (no trip)",
              "loop: the robot stood throughout (up's fall test, the feet's creep per motion)")


def run_bench(quick: bool = False, progress: Callable[[str], None] | None = None) -> dict:
    """Every figure, measured in this process one after the other (never in parallel)."""
    import numpy as np

    from controller.config import ControllerConfig
    from motionmesh.app.bench import learn_bench, physics, pink_peer, scaling, tick
    from motionmesh.app.bench.box_scene import learned_model

    if not pink_peer.pink_available():
        raise MotionMeshError("pink is not installed (the tick's peer): pip install 'motionmesh[bench]'")
    say = progress or (lambda label: None)
    ticks = TICKS[bool(quick)]
    say("box model")
    model = learned_model("box")
    results: dict = {"machine": _machine(), "quick": bool(quick), "ticks": ticks,
                     "model": {"points": model.n_points, "edges": model.n_edges, "frames": model.n_frames}}
    say(f"the service's tick (default, manipulability on, 10 % of the edges by springs) and pink (daqp, osqp), "
        f"interleaved ({ticks} ticks each)")
    runners = {"controller_tick_ms": tick.CoreRunner(model),
               "manipulability_tick_ms": tick.CoreRunner(model, ControllerConfig(manipulability=True)),
               "spring10_tick_ms": tick.CoreRunner(model, ControllerConfig(edges_fraction=0.1, selection="spring")),
               "pink_daqp_ms": pink_peer.PinkRunner(model, "daqp"), "pink_osqp_ms": pink_peer.PinkRunner(model, "osqp")}
    results.update(tick.interleaved(runners, ticks))
    say(f"the service's tick within its budget ({ticks // 4} ticks)")
    results["budgeted_tick_ms"], results["budgeted_tick_outcomes"] = tick.time_ticks(
        tick.CoreRunner(model, budget=True), ticks // 4)
    results["ratio_p50_vs_pink_daqp"] = results["controller_tick_ms"]["p50"] / results["pink_daqp_ms"]["p50"]
    say("scaling by points and edges, interleaved")
    runners = {}
    for n in SCALING_POINTS:
        sized = model if n == model.n_points else scaling.resized_model(model, n)
        runners["points", str(n), sized.n_edges] = tick.TickRunner(*tick.make_controller(sized))
    for fraction in EDGE_FRACTIONS:
        controller, q = tick.make_controller(model, ControllerConfig(edges_fraction=fraction, selection="simple"))
        runners["edges_fraction", str(fraction), controller.edges_in_cost] = tick.TickRunner(controller, q)
    timings = tick.interleaved(runners, ticks // 5)
    scaling_results: dict = {"points": {}, "edges_fraction": {}}
    for (kind, key, edges), timing in timings.items():
        scaling_results[kind][key] = {**timing, "edges": edges}
    # what an edge costs: the slope of the tick over the point sets' edge counts (21 to 128
    # points, 210 to 8128 edges), and the share of the full tick the box's edges take
    edges = np.array([d["edges"] for d in scaling_results["points"].values()], dtype=float)
    p50 = np.array([d["p50"] for d in scaling_results["points"].values()])
    slope_ms = float(np.polyfit(edges, p50, 1)[0])
    scaling_results["edge_cost_us"] = slope_ms * 1e3
    scaling_results["edges_share_of_tick"] = slope_ms * model.n_edges / results["controller_tick_ms"]["p50"]
    results["scaling"] = scaling_results
    results["learn"] = {}
    for scenario in ("box", "clap"):
        say(f"learning: {scenario}")
        results["learn"][scenario] = learn_bench.bench_learning(scenario, repeats=1 if quick else 3)
    say("the wire: state -> command on loopback Zenoh (floor, through the controller service, with its tick)")
    from motionmesh.app.bench import wire_bench

    round_trips = ticks // 4
    results["zenoh_floor_ms"] = wire_bench.floor(round_trips)
    results["zenoh_roundtrip_ms"] = wire_bench.through_controller(round_trips)
    results["zenoh_full_roundtrip_ms"] = wire_bench.through_controller(round_trips, model)
    say("the wire: through the controller in its own process, a state every 5 ms, leg by leg")
    results["controller_process"] = wire_bench.controller_process(round_trips, model)
    say("physics")
    # the backend's physics (5 ms steps, 100 solver iterations) beside 1 kHz with the 20 that
    # carry the box in a lockstep up (robot_bridge.pybullet_backend.PHYSICS_STEP_S)
    results["pybullet_rtf"] = {"period_5ms": physics.real_time_factor(model, 0.005),
                               "period_1ms": physics.real_time_factor(model, 0.001, solver_iterations=20)}
    from motionmesh.app.bench import recording_bench

    seconds = 60.0 if quick else recording_bench.DURATION_S
    say(f"the run's rerun recording: {seconds:g} s of the box replayed into the recorder")
    results["recording"] = recording_bench.recording_size(model, seconds)
    if not quick:
        from motionmesh.app.bench import loop_bench

        minutes = loop_bench.DURATION_S / 60
        say(f"the bridge's 200 Hz loop: {minutes:g} minutes of hardware-in-the-loop up (clap, replayed), "
            "beside a bare sleep loop")
        results["loop"] = loop_bench.loop(learned_model("clap"))
    results["goals"] = {name: bool(check(results)) for name, check in GOALS.items()
                        if name not in LOOP_GOALS or "loop" in results}
    return results


def _machine() -> dict:
    import numpy as np

    return {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "platform": platform.platform()}


def _stood_line(loop: dict) -> str:
    """How the robot stood over the loop's motions: its fall measures, the feet's creep per motion."""
    m = loop.get("fall_measures") or {}
    if m.get("feet_drift_max") is None:
        return f"stood {loop.get('stood')}"
    motions = max(loop.get("motions") or 1, 1)
    margin = m.get("com_margin_min")
    return (f"stood {loop.get('stood')} (feet crept {m['feet_drift_max'] * 1e3:.1f} mm over {motions} motions, "
            f"{m['feet_drift_max'] * 1e3 / motions:.2f} mm each; sole tilt max {m['sole_tilt_max_deg']:.2f} deg, "
            f"base tilt max {m['base_tilt_max_deg']:.1f} deg, COM margin min "
            f"{'n/a' if margin is None else f'{margin * 100:.1f} cm'})")


def format_table(results: dict) -> str:
    """The figures as a person reads them."""
    def ms(d):
        return f"p50 {d['p50']:.3f}  p99 {d['p99']:.3f}  max {d['max']:.3f} ms"

    lines = [f"motionmesh bench ({'quick, ' if results['quick'] else ''}{results['ticks']} ticks; box: "
             f"{results['model']['points']} points, {results['model']['edges']} edges)",
             f"  the service's tick      {ms(results['controller_tick_ms'])}  (ControllerCore.tick on the box, "
             "both stages, every tick)",
             f"  within its budget       {ms(results['budgeted_tick_ms'])}",
             "    outcomes              " + ", ".join(f"{k} {v}" for k, v in results["budgeted_tick_outcomes"].items()),
             f"  pink + daqp             {ms(results['pink_daqp_ms'])}",
             f"  pink + osqp             {ms(results['pink_osqp_ms'])}",
             f"  ratio p50 vs pink-daqp  {results['ratio_p50_vs_pink_daqp']:.2f}",
             f"  manipulability tick     {ms(results['manipulability_tick_ms'])}",
             f"  10 % of edges (spring)  {ms(results['spring10_tick_ms'])}",
             "  scaling (p50):"]
    for n, d in results["scaling"]["points"].items():
        lines.append(f"    {n:>4} points, {d['edges']:>5} edges   {d['p50']:.3f} ms")
    for f, d in results["scaling"]["edges_fraction"].items():
        lines.append(f"    {float(f):>4.0%} of the edges ({d['edges']:>3})  {d['p50']:.3f} ms")
    if "edge_cost_us" in results["scaling"]:
        lines.append(f"    an edge costs {results['scaling']['edge_cost_us'] * 1e3:.0f} ns: the box's "
                     f"{results['model']['edges']} edges are {results['scaling']['edges_share_of_tick']:.1%} of the tick")
    lines.append("  learning:")
    for scenario, d in results["learn"].items():
        lines.append(f"    {scenario:<5} pipeline {d['pipeline_s']:.2f} s (peak {d['learn_peak_mb']:.0f} MB), learning step "
                     f"{d['learn_s']:.2f} s vs bare hmmlearn {d['hmmlearn_s']:.2f} s ({d['n_states']} states, "
                     f"{d['frames']} frames x {d['edges']} edges)")
    if "zenoh_floor_ms" in results:
        lines.append(f"  zenoh, state -> command  floor {ms(results['zenoh_floor_ms'])}")
        lines.append(f"    through the controller  {ms(results['zenoh_roundtrip_ms'])} (its compute left out)")
        lines.append(f"    with its tick           {ms(results['zenoh_full_roundtrip_ms'])}")
    if "controller_process" in results:
        process = results["controller_process"]
        lines.append(f"    its own process, paced  {ms(process['roundtrip'])}; the same ticks {ms(process['tick'])}; "
                     f"{process['unanswered']} of {process['states']} unanswered within 5 ms")
        lines.append("      legs (p50 / p99 ms): " + ", ".join(f"{leg} {v['p50']:.3f} / {v['p99']:.3f}"
                                                        for leg, v in process["legs"].items()))
    rtf = results["pybullet_rtf"]
    lines.append(f"  pybullet real-time factor: {rtf['period_5ms']:.1f} at 5 ms steps (the backend's), "
                 f"{rtf['period_1ms']:.1f} at 1 ms steps with 20 solver iterations")
    recording = results["recording"]
    lines.append(f"  rerun recording (box, {recording['duration_s']:g} s replayed): {recording['mb']:.1f} MB, "
                 f"{recording['mb_per_10_min']:.0f} MB per 10 minutes, {recording['ms_per_state']:.2f} ms per state "
                 f"in the recorder ({recording['mesh_frames']} mesh frames)")
    if "loop" in results:
        loop = results["loop"]
        late, bare = loop["loop_lateness_ms"], loop["bare_loop_lateness_ms"]
        lines.append(f"  the bridge's loop, {loop['duration_s'] / 60:g} min of up ({loop['motions']} motions): lateness "
                     f"p50 {late['p50']:.3f}  p99 {late['p99']:.3f}  max {late['max']:.3f} ms; bare loop "
                     f"p50 {bare['p50']:.3f}  p99 {bare['p99']:.3f}  max {bare['max']:.3f} ms")
        lines.append(f"    missed: bridge {loop['bridge_missed']} of {loop['states_sent']}, controller "
                     f"{loop['controller_missed']}; {_stood_line(loop)}; "
                     f"tripped {loop.get('tripped')}; "
                     f"{loop.get('ticks_stepped')} ticks stepped; recording {loop['recording_mb']:.0f} MB")
        from motionmesh.app.bench.loop_bench import WARM_UP_S

        growth = ", ".join(f"{name} {mb:+.1f}" for name, mb in (loop.get("memory_growth_mb") or {}).items())
        lines.append(f"    soak: memory growth from {WARM_UP_S:g} s in (MB): {growth or 'not measured'}")
    lines.append("  goals:")
    lines += [f"    [{'met' if ok else 'NOT'}] {name}" for name, ok in results["goals"].items()]
    return "\n".join(lines)
