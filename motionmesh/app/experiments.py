"""The paper's experiments (sec. III, Fig. 4-7) on generated demonstrations, as a report.

    motionmesh experiments --out DIR

generates clap and box demonstrations, learns both models for HRP-4, runs every reproduction
the figures need (kinematic, at 200 Hz; the box also in PyBullet, on the robot bridge's physics
and scene), writes the figures as PNG and ``DIR/report.md``
with a table of metrics and, for each finding of the paper, whether it holds on our runs and
the numbers that say so. Nothing here is tuned to make a finding hold.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.settings import IKSettings
from motionmesh.atomic_file import write_atomic
from motionmesh.model_artifact import MeshModel
from motionmesh.app.reproduce import (MEASURED_LIMIT_TOL_RAD, ReproductionSettings, Recording, metrics,
                                      pybullet_backend_factory, reproduce)

#: Box shifts of Fig. 5 (m): as demonstrated, 10 cm along the table, 5 cm closer.
BOX_OFFSETS = {"as demonstrated": (0.0, 0.0, 0.0), "10 cm along the table": (0.0, 0.10, 0.0),
               "5 cm closer": (-0.05, 0.0, 0.0)}
#: Names of Fig. 6's extra runs beside the default (D_man as eq. 21 writes it): D_man over its
#: median, and the control applying only its global scale
#: (``ReproductionSettings.manipulability_scaling`` ``median`` and ``scale-only``).
MEDIAN_LABEL = "D_man over its median"
CONTROL_LABEL = "control: W x median D_man"
#: The paper's scalar secondary task (eq. 11-12), run beside the default residual form.
SCALAR_FORM = "paper's scalar eq. 11-12"
#: Rows of the findings that are our own checks, not the paper's findings (a table of their own).
CHECK_CONTROL = "constraints off: manipulability (eq. 21) lowers the peak more than its global scale alone " \
                "(control: W x median D_man)"
CHECK_MEDIAN = "constraints off: manipulability with D_man over its median lowers the joint-speed peak"
CHECK_SCALAR_CLAP = f"{SCALAR_FORM}: clap standing, mesh has lower c_cf than joint"
CHECK_SCALAR_BOX = f"{SCALAR_FORM}: box moved, mesh hand-box error stays <= 3 cm"
CHECK_PHYSICS = "in PyBullet (the robot bridge's physics and scene): the robot carries the box at every place"
OUR_CHECKS = (CHECK_CONTROL, CHECK_MEDIAN, CHECK_SCALAR_CLAP, CHECK_SCALAR_BOX, CHECK_PHYSICS)
#: The physics runs' label suffix, and what "carried" means there (the task as ``up`` judges
#: it: lifted this high, put down this near where the demonstrations put it, never dropped), m.
PHYSICS_LABEL, CARRIED_LIFT_M, CARRIED_REST_M = "in PyBullet", 0.08, 0.10
#: Edge fractions of Fig. 7.
FRACTIONS = (0.5, 0.2, 0.1, 0.05)
#: The mesh method's hand-box error must stay at or below this with the box moved, m.
HAND_BOX_TOLERANCE_M = 0.03


@dataclass
class Run:
    """One reproduction in the report."""

    name: str
    model: MeshModel
    settings: ReproductionSettings
    recording: Recording
    metrics: dict
    kept: np.ndarray | None = None  # (E,) bool: the edges the controller used (sec. II-E)


class Experiments:
    """Runs and records every reproduction of the report (``progress(label)`` per run)."""

    def __init__(self, models: dict[str, MeshModel], progress: Callable[[str], None] | None = None):
        self.models = models
        self.progress = progress or (lambda label: None)
        self.runs: list[Run] = []

    def run(self, name: str, scenario: str, reference: Run | None = None, ik: IKSettings | None = None,
            **settings) -> Run:
        """One reproduction; ``reference`` is the full-mesh run a reduced mesh is scored against.

        The spring selection's directions come from the model alone (the mean prototype's
        points, as the paper's "summed d^"), never from the run it is scored against.
        """
        self.progress(name)
        model = self.models[scenario]
        s = ReproductionSettings(**settings)
        rec = reproduce(model, s, ik_settings=ik, backend_factory=pybullet_backend_factory if s.physics else None)
        run = Run(name, model, s, rec, metrics(model, rec, reference.recording if reference else None), rec.edges_kept)
        self.runs.append(run)
        return run


#: A hand whose real shapes are closer than this to its thigh's rests on the lap, m (the
#: demonstrations put the palm on the thigh: gap 0 within the generator's ~6 mm noise).
ON_LAP_M = 0.01


def _carried_frames(model: MeshModel, lift_m: float) -> tuple[np.ndarray, list[int], list[int]]:
    """(frames where the planned box is lifted more than ``lift_m`` above its start, the two
    hand points' indices, the object points' indices)."""
    names = list(model.point_names)
    height = model.object_trajectory[:, :, 2].mean(axis=1)
    return (np.flatnonzero(height > height[0] + lift_m), [names.index("l_hand"), names.index("r_hand")],
            [i for i, k in enumerate(model.point_kinds) if k == "object"])


def hand_box_error_while_carried(model: MeshModel, rec: Recording, lift_m: float = 0.01) -> float:
    """Mean |d - d^| of the hand-box edges (m) over the frames where the planned box is lifted
    more than ``lift_m`` above its start: the phase where the hands hold it. In the approach and
    release phases the hands are free, retargeted by the robot's own proportions, and carry the
    human-robot modelling error of sec. III."""
    from controller.metrics import hand_object_error_mean, hand_object_prototype

    carried, hands, objects = _carried_frames(model, lift_m)
    return hand_object_error_mean(rec.points[carried][:, hands], rec.points[carried][:, objects],
                                  hand_object_prototype(model)[carried])


def hand_depth_while_carried(model: MeshModel, rec: Recording, lift_m: float = 0.01) -> float:
    """Mean position (m) of the two hands along the box's own x (its depth, away from the
    robot), relative to the box's centre, over the frames where the planned box is lifted more
    than ``lift_m``: negative = the hands hold it nearer the robot than its middle. Hand-corner
    distances hardly change when a box moves in depth under hands at its middle, so this is what
    a depth shift of the box meets."""
    from controller.tasks.environment_collision_task import box_from_corners

    carried, hands, objects = _carried_frames(model, lift_m)
    depth = []
    for t in carried:
        box = box_from_corners(rec.points[t, objects])
        depth.append(float(np.mean((rec.points[t, hands] - box.centre) @ box.rotation[:, 0])))
    return float(np.mean(depth))


def hand_edges_kept(model: MeshModel, kept: np.ndarray) -> int:
    """How many kept edges end at a hand or wrist point (Fig. 7: what the selection leaves the arms)."""
    names = list(model.point_names)
    arm = {names.index(n) for n in ("l_hand", "r_hand", "l_wrist", "r_wrist") if n in names}
    return int(sum(1 for e, (a, b) in enumerate(model.edges) if kept[e] and (int(a) in arm or int(b) in arm)))


def run_all(out: Path, count: int = 5, seed: int = 0, progress: Callable[[str], None] | None = None,
            note: str | None = None) -> dict:
    """Generate, learn, reproduce, plot and write the report; returns the findings. ``note``:
    why the metrics moved against the report this one replaces (its "What changed" section)."""
    from learning.demos.generate import generate_demonstrations
    from learning.pipeline import learn_to_file
    from learning.settings import load_learn_settings
    from motionmesh.model_artifact import load_model

    say = progress or (lambda label: None)
    out.mkdir(parents=True, exist_ok=True)
    previous = _previous_metrics(out / "metrics.json")
    models = {}
    for scenario in ("clap", "box"):
        say(f"demonstrations and model: {scenario}")
        demos = generate_demonstrations(scenario, out / "demos" / scenario, count=count, seed=seed)
        path = out / f"{scenario}.mmm"
        learn_to_file(path, demos, scenario, "hrp4", load_learn_settings())
        models[scenario] = load_model(path)
        if scenario == "box":
            # The same demonstrations on JVRC-1, a robot nearer the demonstrator's size: what is
            # left of the human-robot modelling error (sec. III) on a robot of another figure.
            say("model: box on JVRC-1")
            learn_to_file(out / "box_jvrc1.mmm", demos, scenario, "jvrc1", load_learn_settings())
            models["box on JVRC-1"] = load_model(out / "box_jvrc1.mmm")
    ex = Experiments(models, say)

    fig4 = {(posture, method): ex.run(f"clap {posture} {method}", "clap", method=method, posture=posture)
            for posture in ("standing", "sitting") for method in ("mesh", "joint")}
    fig5 = {(label, method): ex.run(f"box {label} {method}", "box", method=method, object_offset=offset)
            for label, offset in BOX_OFFSETS.items() for method in ("mesh", "joint")}
    for label, offset in BOX_OFFSETS.items():
        for method in ("mesh", "joint"):
            ex.run(f"JVRC-1 box {label} {method}", "box on JVRC-1", method=method, object_offset=offset)
    # the same task on the simulated robot the services drive: the box a real body, carried
    for label, offset in BOX_OFFSETS.items():
        ex.run(f"box {label} mesh, {PHYSICS_LABEL}", "box", object_offset=offset, physics=True)
    fig6 = {(constraints, manip): ex.run(f"box constraints {'on' if constraints else 'off'} manipulability "
                                         f"{'on' if manip else 'off'}", "box", constraints=constraints,
                                         manipulability=manip)
            for constraints in (False, True) for manip in (False, True)}
    # D_man over its median, and the control that applies only its global scale (see
    # ReproductionSettings.manipulability_scaling): the table under Fig. 6 shows both.
    for constraints in (False, True):
        for scaling, label in (("median", MEDIAN_LABEL), ("scale-only", CONTROL_LABEL)):
            ex.run(f"box constraints {'on' if constraints else 'off'} manipulability on, {label}", "box",
                   constraints=constraints, manipulability=True, manipulability_scaling=scaling)
    scalar = IKSettings(mesh_form="gradient")
    ex.run(f"clap standing mesh, {SCALAR_FORM}", "clap", ik=scalar)
    for label, offset in BOX_OFFSETS.items():
        ex.run(f"box {label} mesh, {SCALAR_FORM}", "box", ik=scalar, object_offset=offset)
    fig7 = {}
    for scenario in ("clap", "box"):
        reference = fig4[("standing", "mesh")] if scenario == "clap" else fig5[("as demonstrated", "mesh")]
        for fraction in FRACTIONS:
            for selection in ("simple", "spring"):
                fig7[(scenario, fraction, selection)] = ex.run(
                    f"{scenario} {int(fraction * 100)} % {selection}", scenario, reference=reference,
                    edges_fraction=fraction, selection=selection)

    say("figures")
    figures = {
        "fig4": _plot_fig4(fig4, out / "fig4_clap_mesh_vs_joint.png"),
        "fig5": _render_fig5(fig5, out / "fig5_box_positions.png"),
        "fig6": _plot_fig6(fig6, out / "fig6_joint_speed.png"),
        "fig7": _plot_fig7(fig7, out / "fig7_edge_fraction.png"),
    }
    laps = {k: r.metrics["lap_gap_mean"] for k, r in fig4.items() if k[0] == "sitting"}
    findings = _findings(fig4, laps, fig5, fig6, fig7, ex.runs)
    metrics = {r.name: r.metrics for r in ex.runs}
    changes = metric_changes(previous, json.loads(json.dumps(metrics))) if previous is not None else None
    write_atomic(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    write_atomic(out / "report.md", _report(findings, figures, ex.runs, laps, count, seed, changes, note))
    return findings


#: Relative change of a metric below which the "what changed" section leaves it out (and an
#: absolute floor for values near zero, in the metric's own unit).
CHANGE_TOLERANCE, CHANGE_FLOOR = 0.02, 1e-3
#: Metrics that measure the machine, not the method: never listed as changes.
MACHINE_METRICS = ("step_time_median_ms",)


def _previous_metrics(path: Path) -> dict | None:
    """The metrics of the report this run replaces (None if there is none or it is unreadable)."""
    try:
        previous = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return previous if isinstance(previous, dict) else None


def metric_changes(previous: dict, current: dict) -> list[tuple[str, str, object, object]]:
    """(run, metric, before, after) for every metric that moved by more than CHANGE_TOLERANCE
    (relative; CHANGE_FLOOR absolute near zero) or changed value (flags, counts, None), and
    for runs that appeared or went (metric ``"(run)"``); step times and settings are left out. A
    nested metric (``task``) is compared field by field, named ``task.object_lifted_m``."""
    changes = []
    for name in sorted(set(previous) | set(current)):
        old, new = previous.get(name), current.get(name)
        if old is None or new is None:
            changes.append((name, "(run)", "absent" if old is None else "present", "absent" if new is None else "present"))
            continue
        old, new = _flat(old), _flat(new)
        for key in sorted(set(old) | set(new)):
            if key == "settings" or key in MACHINE_METRICS:
                continue
            a, b = old.get(key), new.get(key)
            if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool) \
                    and not isinstance(b, bool):
                if abs(b - a) > max(CHANGE_TOLERANCE * max(abs(a), abs(b)), CHANGE_FLOOR):
                    changes.append((name, key, a, b))
            elif a != b:
                changes.append((name, key, a, b))
    return changes


def _flat(metrics: dict) -> dict:
    """``metrics`` with each nested dict (but ``settings``) spread into dotted keys."""
    out = {}
    for key, value in metrics.items():
        if isinstance(value, dict) and key != "settings":
            out.update({f"{key}.{inner}": v for inner, v in _flat(value).items()})
        else:
            out[key] = value
    return out


# -- findings -------------------------------------------------------------------------------------
def _findings(fig4, laps, fig5, fig6, fig7, runs) -> dict:
    f = {}
    for posture in ("standing", "sitting"):
        mesh, joint = fig4[(posture, "mesh")].metrics, fig4[(posture, "joint")].metrics
        f[f"clap {posture}: mesh has lower c_cf than joint"] = (
            mesh["c_cf_mean"] < joint["c_cf_mean"], f"{mesh['c_cf_mean']:.3g} vs {joint['c_cf_mean']:.3g}")
        f[f"clap {posture}: mesh has higher cumulative joint error than joint"] = (
            mesh["joint_error_cumulative"] > joint["joint_error_cumulative"],
            f"{mesh['joint_error_cumulative']:.0f} vs {joint['joint_error_cumulative']:.0f} rad")
    lap_mesh, lap_joint = laps[("sitting", "mesh")], laps[("sitting", "joint")]
    f["clap sitting: only mesh puts the hands on the lap"] = (
        lap_mesh < ON_LAP_M <= lap_joint,
        f"hand-thigh gap mesh {lap_mesh * 100:.1f} cm vs joint {lap_joint * 100:.1f} cm "
        f"(on the lap: < {ON_LAP_M * 100:g} cm)")
    mesh_err = [fig5[(label, "mesh")].metrics["hand_object_error_mean"] for label in BOX_OFFSETS]
    joint_err = [fig5[(label, "joint")].metrics["hand_object_error_mean"] for label in BOX_OFFSETS]
    moved = list(BOX_OFFSETS)[1:]
    carried = [hand_box_error_while_carried(fig5[(label, "mesh")].model, fig5[(label, "mesh")].recording)
               for label in BOX_OFFSETS]
    f["box moved: mesh hand-box error stays <= 3 cm"] = (
        all(fig5[(label, "mesh")].metrics["hand_object_error_mean"] <= HAND_BOX_TOLERANCE_M for label in moved),
        ", ".join(f"{label}: {e * 100:.1f} cm" for label, e in zip(BOX_OFFSETS, mesh_err))
        + " (while the box is carried: " + ", ".join(f"{e * 100:.1f}" for e in carried) + " cm)")
    f["box moved: joint baseline's hand-box error grows with the shift"] = (
        all(e > joint_err[0] for e in joint_err[1:]),
        ", ".join(f"{label}: {e * 100:.1f} cm" for label, e in zip(BOX_OFFSETS, joint_err)))
    off, off_m = fig6[(False, False)].metrics["peak_joint_speed"], fig6[(False, True)].metrics["peak_joint_speed"]
    on, on_m = fig6[(True, False)].metrics["peak_joint_speed"], fig6[(True, True)].metrics["peak_joint_speed"]
    f["constraints off: manipulability (eq. 21) lowers the joint-speed peak"] = (
        off_m < off, f"peak {off:.2f} -> {off_m:.2f} rad/s (constraints on: {on:.2f} -> {on_m:.2f})")
    by_run = {r.name: r.metrics for r in runs}

    def peaks(label):  # {constraints: peak} of an extra Fig. 6 run, or None if it did not run
        found = {c: by_run.get(f"box constraints {c} manipulability on, {label}") for c in ("off", "on")}
        return None if None in found.values() else {c: m["peak_joint_speed"] for c, m in found.items()}

    control, median = peaks(CONTROL_LABEL), peaks(MEDIAN_LABEL)
    if control is not None:
        f[CHECK_CONTROL] = (
            off_m < control["off"], f"{off_m:.2f} vs control {control['off']:.2f} rad/s "
                                    f"(constraints on: {on_m:.2f} vs {control['on']:.2f})")
    if median is not None:
        f[CHECK_MEDIAN] = (
            median["off"] < off, f"peak {off:.2f} -> {median['off']:.2f} rad/s "
                                 f"(constraints on: {on:.2f} -> {median['on']:.2f})")
    for scenario in ("clap", "box"):
        errs = {s: [fig7[(scenario, fr, s)].metrics["point_error_mean"] for fr in FRACTIONS] for s in ("simple", "spring")}
        for method, v in errs.items():
            f[f"{scenario}, {method}: point error falls as the fraction grows"] = (
                bool(np.all(np.diff(v[::-1]) <= 1e-4)),  # FRACTIONS descend: reversed, the error must not rise
                ", ".join(f"{int(fr * 100)}% {e * 100:.1f} cm" for fr, e in zip(FRACTIONS, v)))
        low = [(fr, errs["spring"][FRACTIONS.index(fr)], errs["simple"][FRACTIONS.index(fr)]) for fr in (0.1, 0.05)]
        f[f"{scenario}: spring at least as good as simple at 10 % and 5 %"] = (
            all(sp <= si + 1e-4 for _, sp, si in low),
            ", ".join(f"{int(fr * 100)}%: spring {sp * 100:.1f} vs simple {si * 100:.1f} cm" for fr, sp, si in low))
    clap_scalar = by_run.get(f"clap standing mesh, {SCALAR_FORM}")
    if clap_scalar is not None:
        joint = fig4[("standing", "joint")].metrics["c_cf_mean"]
        f[CHECK_SCALAR_CLAP] = (clap_scalar["c_cf_mean"] < joint, f"{clap_scalar['c_cf_mean']:.3g} vs {joint:.3g} "
                                f"(residual form {fig4[('standing', 'mesh')].metrics['c_cf_mean']:.3g})")
    box_scalar = [by_run.get(f"box {label} mesh, {SCALAR_FORM}") for label in BOX_OFFSETS]
    if None not in box_scalar:
        f[CHECK_SCALAR_BOX] = (
            all(m["hand_object_error_mean"] <= HAND_BOX_TOLERANCE_M for m in box_scalar[1:]),
            ", ".join(f"{label}: {m['hand_object_error_mean'] * 100:.1f} cm" for label, m in zip(BOX_OFFSETS, box_scalar)))
    physics = [(r.name, r.metrics["task"]) for r in runs if r.name.endswith(PHYSICS_LABEL) and "task" in r.metrics]
    if physics:
        f[CHECK_PHYSICS] = (
            all(t["object_lifted_m"] > CARRIED_LIFT_M and not t["object_dropped"]
                and t["object_final_error_m"] < CARRIED_REST_M for _, t in physics),
            ", ".join(f"{name.removeprefix('box ').removesuffix(' mesh, ' + PHYSICS_LABEL)}: lifted "
                      f"{t['object_lifted_m'] * 100:.1f} cm, rests {t['object_final_error_m'] * 100:.1f} cm off"
                      f"{', dropped' if t['object_dropped'] else ''}" for name, t in physics))
    bad = [r.name for r in runs if r.metrics["fell"] or r.metrics["limit_violations"] or r.metrics["self_collisions"]
           or r.metrics["self_collisions_urdf"]]
    f["no reproduction falls, violates a limit or self-collides"] = (not bad, "all clean" if not bad else ", ".join(bad))
    return f


# -- figures ------------------------------------------------------------------------------------
def _plt():
    from motionmesh.plots import _figure_module

    return _figure_module()


def _save(fig, path: Path, plt) -> str:
    from motionmesh.plots import _save as save_png

    return save_png(fig, path, plt).name


def _plot_fig4(fig4, path: Path) -> str:
    from controller.metrics import joint_error_curve
    from motionmesh.robots.registry import load_robot

    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), constrained_layout=True)
    for row, posture in enumerate(("standing", "sitting")):
        for method in ("mesh", "joint"):
            run = fig4[(posture, method)]
            robot = load_robot(run.model.robot)
            jb = run.model.joint_baseline
            order = [jb.joint_names.index(n) for n in robot.joint_names]
            t = run.recording.times_s
            axes[row, 0].plot(t, run.recording.c_cf, label=method)
            axes[row, 1].plot(t, joint_error_curve(jb.prototype[:, order], run.recording.joint_angles), label=method)
        axes[row, 0].set(title=f"clap, {posture}: c_cf (eq. 6)", xlabel="time (s)", ylabel="c_cf")
        axes[row, 1].set(title=f"clap, {posture}: cumulative joint error", xlabel="time (s)", ylabel="rad")
        axes[row, 0].legend()
        axes[row, 1].legend()
    fig.suptitle("Fig. 4: distance mesh (mesh) vs joint-angle baseline (joint)")
    return _save(fig, path, plt)


def _plot_fig6(fig6, path: Path) -> str:
    from controller.metrics import joint_speed_curve

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True, sharey=True)
    for col, constraints in enumerate((False, True)):
        for manip in (False, True):
            run = fig6[(constraints, manip)]
            speed = joint_speed_curve(run.recording.joint_angles, 1.0 / run.model.rate_hz)
            axes[col].plot(run.recording.times_s[1:], speed, label=f"manipulability {'on' if manip else 'off'}")
        axes[col].set(title=f"box, constraints {'on' if constraints else 'off (COM, feet)'}",
                      xlabel="time (s)", ylabel="fastest joint speed (rad/s)")
        axes[col].legend()
    fig.suptitle("Fig. 6: speed of the fastest joint, with and without manipulability weighting (eq. 21)")
    return _save(fig, path, plt)


def _plot_fig7(fig7, path: Path) -> str:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    x = np.arange(len(FRACTIONS))
    for col, scenario in enumerate(("clap", "box")):
        for k, selection in enumerate(("simple", "spring")):
            errs = [fig7[(scenario, fr, selection)].metrics["point_error_mean"] * 100 for fr in FRACTIONS]
            axes[col].bar(x + (k - 0.5) * 0.38, errs, width=0.38, label=selection,
                          color="tab:blue" if selection == "simple" else "tab:red")
        axes[col].set_xticks(x, [f"{int(fr * 100)} %" for fr in FRACTIONS])
        axes[col].set(title=f"{scenario}", xlabel="fraction of edges", ylabel="mean point error (cm)")
        axes[col].legend()
    fig.suptitle("Fig. 7: point error against the full-mesh reproduction, simple vs spring selection")
    return _save(fig, path, plt)


def _render_fig5(fig5, path: Path, times=(0.05, 0.35, 0.6, 0.9)) -> str:
    """Frames of the mesh reproductions at three box positions, rendered with PyBullet."""
    plt = _plt()
    labels = list(BOX_OFFSETS)
    fig, axes = plt.subplots(len(labels), len(times), figsize=(3.2 * len(times), 3.0 * len(labels)),
                             constrained_layout=True)
    renderer = _Renderer(fig5[(labels[0], "mesh")].model.robot)
    try:
        for row, label in enumerate(labels):
            run = fig5[(label, "mesh")]
            n_robot = sum(k == "robot" for k in run.model.point_kinds)
            renderer.place_table(run.recording.points[0, n_robot:])
            for col, frac in enumerate(times):
                k = int(frac * (len(run.recording.q) - 1))
                image = renderer.render(run.recording.q[k], run.recording.points[k, n_robot:])
                ax = axes[row, col]
                ax.imshow(image)
                ax.set_xticks([])
                ax.set_yticks([])
                ax.set_title(f"{label}, t = {run.recording.times_s[k]:.1f} s", fontsize=8)
    finally:
        renderer.close()
    fig.suptitle("Fig. 5: box reproduction (distance mesh) at three box positions")
    return _save(fig, path, plt)


class _Renderer:
    """PyBullet's CPU renderer (TinyRenderer) in its own DIRECT client."""

    def __init__(self, robot_name: str, width: int = 320, height: int = 300):
        import pybullet as p
        import pybullet_data

        from motionmesh.kinematics import RobotKinematics
        from motionmesh.robots.registry import load_in_pybullet, load_robot, pybullet_joint_indices

        self.p = p
        self.cid = p.connect(p.DIRECT)
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.cid)
        p.loadURDF("plane.urdf", physicsClientId=self.cid)
        self.robot = load_robot(robot_name)
        self.body = load_in_pybullet(self.robot, self.cid)
        self.joints = pybullet_joint_indices(self.robot, self.body, self.cid)
        self.kin = RobotKinematics(self.robot, ())
        inertial = p.getDynamicsInfo(self.body, -1, physicsClientId=self.cid)[3:5]
        self.inertial = inertial
        half = [0.10, 0.15, 0.10]
        shape = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.8, 0.5, 0.2, 1],
                                    physicsClientId=self.cid)
        self.box = p.createMultiBody(baseMass=0, baseVisualShapeIndex=shape, basePosition=[0, 0, -5],
                                     physicsClientId=self.cid)
        self.size = (width, height)
        self.view = p.computeViewMatrix([1.7, -1.6, 1.6], [0.15, 0.0, 0.8], [0, 0, 1])
        self.proj = p.computeProjectionMatrixFOV(45, width / height, 0.05, 10)

    def place_table(self, corners: np.ndarray) -> None:
        """The table of the box scene (robot_bridge.scene), its top under the box's start."""
        from robot_bridge.scene import Scene

        p, cid = self.p, self.cid
        if getattr(self, "table", None) is not None:
            p.removeBody(self.table, physicsClientId=cid)
        centre, half = Scene.box_from_corners(corners).table_geometry()
        shape = p.createVisualShape(p.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=[0.55, 0.4, 0.3, 1],
                                    physicsClientId=cid)
        self.table = p.createMultiBody(baseMass=0, baseVisualShapeIndex=shape, basePosition=centre.tolist(),
                                       physicsClientId=cid)

    def render(self, q: np.ndarray, corners: np.ndarray) -> np.ndarray:
        from robot_bridge.scene import box_pose_from_corners

        p, cid = self.p, self.cid
        pos, orn = p.multiplyTransforms(q[:3].tolist(), q[3:7].tolist(), *self.inertial)
        p.resetBasePositionAndOrientation(self.body, pos, orn, physicsClientId=cid)
        for j, angle in zip(self.joints, self.kin.joint_angles(q)):
            p.resetJointState(self.body, int(j), float(angle), physicsClientId=cid)
        if len(corners) == 8:
            centre, quat = box_pose_from_corners(corners, level=False)
            p.resetBasePositionAndOrientation(self.box, centre.tolist(), quat.tolist(), physicsClientId=cid)
        w, h = self.size
        image = p.getCameraImage(w, h, self.view, self.proj, renderer=p.ER_TINY_RENDERER, physicsClientId=cid)[2]
        return np.reshape(np.asarray(image, dtype=np.uint8), (h, w, 4))[:, :, :3]

    def close(self) -> None:
        self.p.disconnect(self.cid)


# -- report ---------------------------------------------------------------------------------------
def _hand_box_row(runs: list[Run], label: str) -> str:
    """A row of the HRP-4 / JVRC-1 hand-box comparison under Fig. 5 (blank where a run is missing):
    the hand-box error and, in brackets, the hands' depth in the box while carrying (cm)."""
    by_name = {r.name: r for r in runs}

    def cell(name):
        run = by_name.get(name)
        if run is None:
            return ""
        depth = hand_depth_while_carried(run.model, run.recording)
        return f"{run.metrics['hand_object_error_mean'] * 100:.1f} ({depth * 100:+.1f})"

    cells = [cell(name) for name in (f"box {label} mesh", f"box {label} joint",
                                     f"JVRC-1 box {label} mesh", f"JVRC-1 box {label} joint")]
    return f"| {label} | " + " | ".join(cells) + " |"

def _fastest_joint_row(run: Run) -> str:
    """A Fig. 6 table row: which joint peaks, when, and the typical fastest-joint speed."""
    from motionmesh.robots.registry import load_robot

    names = load_robot(run.model.robot).joint_names
    speeds = np.abs(np.diff(run.recording.joint_angles, axis=0)) * run.model.rate_hz
    t, j = np.unravel_index(int(np.argmax(speeds)), speeds.shape)
    return (f"| {run.name} | {speeds[t, j]:.2f} | {names[j]} | {run.recording.times_s[t + 1]:.2f} | "
            f"{np.median(speeds.max(axis=1)):.2f} |")


def _physics_line() -> str:
    from robot_bridge.pybullet_backend import PHYSICS_STEP_S, SOLVER_ITERATIONS

    step = 0.005 if PHYSICS_STEP_S is None else PHYSICS_STEP_S
    return (f"{step * 1e3:g} ms steps, {SOLVER_ITERATIONS} solver iterations, friction anchors on the soles "
            "(`pybullet_backend.anchor_soles`)")


def paper_findings(findings: dict) -> dict:
    """The rows that are the paper's findings (and the issue's no-fall row), without :data:`OUR_CHECKS`."""
    return {claim: verdict for claim, verdict in findings.items() if claim not in OUR_CHECKS}


def _findings_tables(findings: dict) -> list[str]:
    """Markdown lines: the paper's findings (and the issue's no-fall row), then our own checks."""
    def row(claim, holds, numbers):
        return f"| {claim} | {'yes' if holds else '**no**'} | {numbers} |"

    paper = paper_findings(findings)
    lines = ["| finding (paper) | holds here | numbers |", "|---|---|---|"]
    lines += [row(c, h, n) for c, (h, n) in paper.items()]
    ours = [row(c, h, n) for c, (h, n) in findings.items() if c not in paper]
    if ours:
        lines += ["", "Further checks (ours, not the paper's findings):", "",
                  "| check | holds here | numbers |", "|---|---|---|", *ours]
    return lines


def _most_hand_edges(runs: list[Run], selection: str, max_fraction: float) -> int | str:
    """The most edges at a hand or wrist that ``selection`` keeps at fractions up to ``max_fraction``."""
    counts = [hand_edges_kept(r.model, r.kept) for r in runs
              if r.kept is not None and r.settings.selection == selection and r.settings.edges_fraction <= max_fraction]
    return max(counts) if counts else "n/a"


def _change_lines(changes, note: str | None = None) -> list[str]:
    """The report's section on what moved against the report it replaced, and ``note``, why."""
    lines = ["## What changed since the previous report", ""] + ([note, ""] if note else [])
    if not changes:
        return lines + [f"No metric moved by more than {CHANGE_TOLERANCE:.0%} (step times aside).", ""]
    why = "the note above says why" if note else "the commit that regenerated the report says why"
    lines += [f"Metrics that moved by more than {CHANGE_TOLERANCE:.0%} against the `metrics.json` this run "
              f"replaced (step times aside; {why}):", "",
              "| run | metric | before | after |", "|---|---|---|---|"]

    def show(value):
        return f"{value:.4g}" if isinstance(value, float) else str(value)

    lines += [f"| {run} | {key} | {show(a)} | {show(b)} |" for run, key, a, b in changes]
    return lines + [""]


def report_header(count: int, seed: int) -> list[str]:
    """The report's title and its paragraphs on how the runs were made (gains, physics, deviations)."""
    ik = IKSettings()
    return ["# motionmesh: the paper's experiments on generated demonstrations", "",
            f"Generated by `motionmesh experiments --count {count} --seed {seed}`: {count} generated "
            "demonstrations per task by a 1.75 m human, models learned for HRP-4, kinematic reproductions at "
            f"{1 / ik.dt:g} Hz (and the box in PyBullet, the robot bridge's physics and scene: "
            f"{_physics_line()}; there a measured joint counts past a position limit only beyond "
            f"{MEASURED_LIMIT_TOL_RAD * 1e3:g} mrad, the allowance added after the first physics report counted a "
            "finger pressed 1.1 mrad past its limit by the box, `reproduce.MEASURED_LIMIT_TOL_RAD`) with gains "
            f"K_cf = {ik.k_cf}, K_com = {ik.k_com}, K_f = {ik.k_feet}, "
            f"K_ca = {ik.k_ca}, K_theta = {ik.k_theta} (per {ik.dt * 1e3:g} ms tick). Every number below "
            "comes from these runs; none was tuned to make a finding hold.", "",
            "Two deviations from the paper's eq. 10-17 run in the reproductions below (each in "
            "`controller/settings.py`, with what was measured): the secondary task minimises c_cf (eq. 6) in "
            "its residual form, one Gauss-Newton row per edge (`IKSettings.mesh_form`; the paper's scalar "
            "gradient task of eq. 11-12 chattered at a joint's speed limit, and runs below as a check, named so), and "
            "self-collision avoidance (eq. 17) is a hard inequality in both stages rather than equality rows "
             "in the primary task (`IKSettings.collision_form`).", ""]


def _report(findings: dict, figures: dict, runs: list[Run], laps: dict, count: int, seed: int,
            changes=None, note: str | None = None) -> str:
    lines = [*report_header(count, seed), "## Findings", "", *_findings_tables(findings)]
    if changes is not None:
        lines += ["", *_change_lines(changes, note)]
    lines += ["", "## Fig. 4: clap, standing and sitting", "", f"![Fig. 4]({figures['fig4']})", "",
              "Gap between the hands' and the thighs' real shapes while the demonstrations had the hands on "
              "the lap: "
              + ", ".join(f"{posture} {method} {d * 100:.1f} cm" for (posture, method), d in laps.items()), "",
              "## Fig. 5: box at three positions", "", f"![Fig. 5]({figures['fig5']})", "",
              "The same box demonstrations learned for JVRC-1 (taller than HRP-4, nearer the 1.75 m "
              "demonstrator) instead of HRP-4, hand-box error (cm). The link-object distances are the "
              "human's on both robots; the retargeting puts each robot's hands where the human's were "
              "while they are on the box, so its link-link distances agree with them there. In brackets: where "
              "the hands hold the box along its depth while carrying it (cm from its middle, negative = "
              "nearer the robot). The joint baseline's balance task (eq. 15, the COM at the support "
              "polygon's centre, where the retargeted demonstrations lean 5-7 cm ahead of it) holds its "
              "hands back, and a box moved closer meets them:", "",
              "| box | HRP-4 mesh | HRP-4 joint | JVRC-1 mesh | JVRC-1 joint |", "|---|---|---|---|---|",
              *[_hand_box_row(runs, label) for label in BOX_OFFSETS], "",
              "## Fig. 6: fastest joint, with and without manipulability weighting", "",
              "Constraints off = no balance (COM) and feet tasks, base held; self-collision avoidance stays on "
              "(a deviation from the paper's left plot: no reproduction here may self-collide).", "",
              f"![Fig. 6]({figures['fig6']})", "",
              "Manipulability on = W_t = D_man S_t^-1 as eq. 21 writes it. D_man (~0.1-0.2 m/s per rad/s on "
              "HRP-4) then also shrinks the whole cost; the IK is invariant to a global weight scale except "
              "through its damping, so this acts like a lower gain where the damping matters, near singular "
              "configurations. The control run applies "
              "only that global scale, with no edge weighted by its own manipulability, and the median run "
              "divides D_man by its median over the active edges, so only its distribution acts.", "",
              "| run | peak (rad/s) | joint | at (s) | median of the fastest joint's speed (rad/s) |",
              "|---|---|---|---|---|",
              *[_fastest_joint_row(r) for r in runs if r.name.startswith("box constraints")], "",
              "## Fig. 7: point error against the full mesh", "", f"![Fig. 7]({figures['fig7']})", "",
              "The simple method keeps the edges of largest summed weight: mostly the distances the "
              "demonstrations held nearly constant, between the head, torso, legs and feet, which the balance "
              "and feet tasks hold anyway. At 20 % and below it keeps at most "
              f"{_most_hand_edges(runs, 'simple', 0.2)} edges at the hands and wrists, so the arms follow the "
              "few elbow and shoulder edges it keeps, and can end farther from the "
              "full-mesh run with more of those than with fewer (when almost nothing moves them). The spring "
              "method keeps every point held (eq. 27). "
              "Edges each selection keeps at the hands and wrists (the paper: with few elements the limbs "
              "left out of c_cf move in the null space):", "",
              "| run | edges kept | of them at a hand or wrist |", "|---|---|---|",
              *[f"| {r.name} | {int(r.kept.sum())} | {hand_edges_kept(r.model, r.kept)} |"
                for r in runs if r.kept is not None and r.settings.edges_fraction < 1.0], "",
              "## All runs", "",
              "Joint error: |theta^_t - theta_t| summed over the joints and the frames (rad). Feet drift: how far "
              "a sole's sampling points moved from where they started (with constraints off, nothing holds the "
              "feet: eq. 16 is part of the primary task that Fig. 6's left side leaves out). The COM margin is "
              "against the starting support polygon.", "",
              "| run | c_cf mean | joint error (rad) | hand-box error (cm) | peak joint speed (rad/s) | point error (cm) "
              "| COM margin min (cm) | feet drift max (mm) | fell | limit violations | self-collisions (capsules / real shapes) |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for run in runs:
        m = run.metrics
        hand = "" if m["hand_object_error_mean"] is None else f"{m['hand_object_error_mean'] * 100:.1f}"
        com = "" if m["com_margin_min"] is None else f"{m['com_margin_min'] * 100:.1f}"
        joint = "" if m["joint_error_cumulative"] is None else f"{m['joint_error_cumulative']:.0f}"
        lines.append(f"| {run.name} | {m['c_cf_mean']:.3g} | {joint} | {hand} | "
                     f"{m['peak_joint_speed']:.2f} | {m['point_error_mean'] * 100:.2f} | {com} | "
                     f"{m['feet_drift_max'] * 1e3:.1f} | {m['fell']} | "
                     f"{m['limit_violations']} | {m['self_collisions']} / {m['self_collisions_urdf']} |")
    return "\n".join(lines) + "\n"
