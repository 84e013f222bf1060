"""The ``motionmesh`` command line.

The CLI is the one place that composes the services' libraries (learning, controller, bridge);
it imports each lazily so that ``motionmesh --help`` stays fast. Every user error is one line
``motionmesh: error: ...`` and exit code 2; nothing half-written is left behind.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from pathlib import Path

from motionmesh import __version__
from motionmesh.errors import MotionMeshError

EXIT_USAGE = 2


def _progress_factory(enabled: bool):
    """A ``progress(label, total) -> tick(n)`` callback drawing tqdm bars on stderr."""
    from tqdm import tqdm

    bars = []

    def progress(label: str, total: int):
        for bar in bars:
            bar.close()
        bar = tqdm(total=total, desc=label, unit="frame" if total > 10 else "step",
                   disable=None if enabled else True, file=sys.stderr, leave=False)
        bars.append(bar)
        return bar.update

    progress.close = lambda: [bar.close() for bar in bars]  # type: ignore[attr-defined]
    return progress


def _cmd_demos_generate(args) -> int:
    from learning.demos.generate import generate_demonstrations

    paths = generate_demonstrations(args.scenario, Path(args.out), count=args.count, seed=args.seed,
                                    height_m=args.height, progress=not args.quiet)
    print(f"wrote {len(paths)} {args.scenario} demonstrations to {args.out}")
    return 0


def _cmd_demos_info(args) -> int:
    from learning.demos.loader import describe, find_demonstration_files, load_demonstration

    rows = []
    files = find_demonstration_files(args.paths)
    if not files:
        raise MotionMeshError(f"no demonstration files in {', '.join(args.paths)}")
    for path in files:
        rows.append(describe(load_demonstration(path, rate_hz=args.rate, units=args.units,
                                                up_axis=args.up_axis, name_map=args.name_map)))
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for row in rows:
        height = row.get("subject_height_m")
        print(f"{row['path']}: {row['format']}, {row['frames']} frames at {row['rate_hz']:g} Hz "
              f"({row['duration_s']:.2f} s), {row['keypoints']} keypoints, {row.get('object_points', 0)} object points, "
              f"subject {'?' if height is None else f'{height:.2f} m'}")
    return 0


def _cmd_demos_view(args) -> int:
    from tqdm import tqdm

    from motionmesh.app.demos_view import write_demos_recording

    options = dict(rate_hz=args.rate, units=args.units, up_axis=args.up_axis, name_map=args.name_map)
    with tqdm(desc="retargeting", unit="frame", disable=args.quiet, leave=False) as bar:
        result = write_demos_recording(args.paths, args.robot, args.out, progress=bar.update, import_options=options)
    rows = result["demonstrations"]
    print(f"wrote {result['out']}: {len(rows)} demonstration{'s' if len(rows) != 1 else ''} "
          f"({sum(r['frames'] for r in rows)} frames) beside {args.robot} (open it with `motionmesh view {result['out']}`)")
    return 0


def _states(text: str):
    if text == "auto":
        return "auto"
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a whole number or auto, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"at least 1 state, got {value}")
    return value


def _cmd_learn(args) -> int:
    from learning.pipeline import learn_to_file
    from learning.settings import load_learn_settings

    settings = load_learn_settings(Path(args.config) if args.config else None, n_states=args.states)
    out = Path(args.out)
    if out.exists() and out.is_dir():
        raise MotionMeshError(f"--out {out} is a folder; give a file name such as {out / 'model.mmm'}")
    if not out.parent.exists():
        raise MotionMeshError(f"--out: folder {out.parent} does not exist")
    from motionmesh.signing import load_signer, signature_file, write_signature

    signer = load_signer(args.sign_key) if args.sign_key else None  # a bad key: before the learning
    progress = _progress_factory(not args.quiet)
    options = {"rate_hz": args.rate, "units": args.units, "up_axis": args.up_axis, "name_map": args.name_map}
    try:
        model = learn_to_file(out, args.demos, args.scenario, args.robot, settings, progress=progress,
                              import_options=options)
    finally:
        progress.close()
    if signer is not None:
        write_signature(out, signer.sign(model.model_id))
    else:
        signature_file(out).unlink(missing_ok=True)  # an old model's signature must not pass for this one's
    info = model.summary()
    print(f"wrote {out}: {info['n_points']} points, {info['n_edges']} edges ({info['n_edges_fixed']} fixed), "
          f"{info['n_frames']} frames, {info['n_states']} states, from {info['n_demonstrations']} demonstrations "
          f"in {model.metadata['learn_seconds']:.1f} s" + (f"; signed ({signature_file(out)})" if signer else ""))
    return 0


def _cmd_keys_init(args) -> int:
    from motionmesh.signing import generate_keys

    private, public = generate_keys(args.dir, args.name)
    print(f"wrote {private} (private: the learning service's --sign-key, `learn --sign-key`; mode 0600) and "
          f"{public} (public: a controller's --trusted-key)")
    return 0


def _cmd_model_info(args) -> int:
    from motionmesh.model_artifact import load_model

    from motionmesh.signing import read_signature, signature_file

    model = load_model(Path(args.model))
    info = model.summary()
    signature = read_signature(args.model)
    if signature is None:
        info["signed_by"] = "none"  # no MODEL.sig beside it
    else:
        from motionmesh.signing import check_signature

        signer = str(signature.get("signer", ""))
        why = check_signature(model.model_id, signature, frozenset([signer]))
        info["signed_by"] = signer if why is None else f"{signer or '?'}: NOT VALID, {why} ({signature_file(args.model)})"
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    selection = info.pop("state_selection", None)
    width = max(len(k) for k in info)
    for key, value in info.items():
        print(f"{key:<{width}}  {value}")
    if selection:
        print(f"states chosen by {selection['criterion']}:")
        for k, score in zip(selection["candidates"], selection["scores"]):
            print(f"  K = {k:3d}  {score:9.3f}{'  <- chosen' if k == selection['chosen'] else ''}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (and exit code 2) instead of usage + error."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _cmd_model_plot(args) -> int:
    from motionmesh.model_artifact import load_model
    from motionmesh.plots import plot_model

    out = Path(args.out)
    if not out.parent.is_dir():
        raise MotionMeshError(f"--out: folder {out.parent} does not exist")
    if out.is_dir():
        raise MotionMeshError(f"--out {out} is a folder; give a PNG file name")
    plot_model(load_model(Path(args.model)), out)
    print(f"wrote {out}")
    return 0


def _cmd_model_view(args) -> int:
    from tqdm import tqdm

    from motionmesh.app.model_view import edge_index, write_model_recording
    from motionmesh.model_artifact import load_model

    model = load_model(Path(args.model))
    for name in args.edge or ():
        edge_index(model, name)  # a bad name is refused before any work
    frames = -(-model.n_frames // max(int(round(model.rate_hz / args.rate)), 1)) if args.rate > 0 else 0
    with tqdm(total=frames, desc="frames", unit="frame", disable=args.quiet, leave=False) as bar:
        result = write_model_recording(model, args.out, args.edge or (), args.rate, progress=bar.update)
    print(f"wrote {result['out']}: {result['frames']} frames of the prototype mesh, series of "
          f"{', '.join(result['edges'])} (open it with `motionmesh view {result['out']}`)")
    return 0


def _cmd_view(args) -> int:
    """Open a recording in rerun's viewer (the ``rerun`` binary rerun-sdk installs)."""
    import subprocess

    path = Path(args.path)
    if not path.is_file():
        raise MotionMeshError(f"{path}: no such file")
    with open(path, "rb") as handle:
        if handle.read(4) != b"RRF2":
            raise MotionMeshError(f"{path}: not a rerun recording (.rrd)")
    from motionmesh.recording import display_missing

    if display_missing():
        raise MotionMeshError(f"no display here (DISPLAY and WAYLAND_DISPLAY are unset): copy {path} to a machine with "
                              f"one and run `rerun {path.name}` there")
    viewer = Path(sys.executable).parent / "rerun"
    return subprocess.call([str(viewer if viewer.exists() else "rerun"), str(path)])


def _parse_offset(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise MotionMeshError(f"--object-offset must be DX,DY,DZ in metres (e.g. 0,0.1,0), got {text!r}")
    return values


def _reproduction_settings(args):
    """The command line's options as (:class:`ReproductionSettings`, the controller's
    :class:`~controller.settings.IKSettings`): ``--config``'s ``[controller]`` table, then the
    flags (which the settings check); an option given that would have no effect is an error."""
    from motionmesh.app.reproduce import ReproductionSettings
    from motionmesh.app.services import controller_config

    config = controller_config(args)
    if config.start_at_s is not None:
        raise MotionMeshError("[controller] start_at_s is the controller service's: a reproduction starts the motion "
                              "at robot time 0.5 s, as `up` does")
    return ReproductionSettings.of(config, _parse_offset(args.object_offset), args.physics == "on"), config.ik


def _cmd_reproduce(args) -> int:
    from motionmesh.model_artifact import load_model
    from motionmesh.app.plots import plot_reproduction
    from motionmesh.app.reproduce import metrics, run_with_reference

    model = load_model(Path(args.model))
    if args.robot and args.robot != model.robot:
        raise MotionMeshError(f"the model was learned for {model.robot!r}, not {args.robot!r}: "
                              f"learn it again with --robot {args.robot}")
    settings, ik = _reproduction_settings(args)  # reproduce() checks it fits the model before it runs
    out = Path(args.out)
    _check_out_folder(out)
    from tqdm import tqdm

    runs = 2 if settings.edges_fraction < 1.0 else 1  # a reduced mesh is scored against the full one
    with tqdm(total=runs * model.n_frames, desc="reproducing", unit="frame", disable=None if not args.quiet else True,
              file=sys.stderr, leave=False) as bar:
        rec, reference = run_with_reference(model, settings, progress=bar.update, ik_settings=ik)
    result = metrics(model, rec, reference)
    from motionmesh.atomic_file import write_atomic

    try:
        text = json.dumps(result, indent=2, allow_nan=False) + "\n"
    except ValueError:
        bad = sorted(k for k, v in result.items() if isinstance(v, float) and not math.isfinite(v))
        raise MotionMeshError(f"the run gave non-finite metrics ({', '.join(bad)}); nothing written") from None
    # Only a finished run creates the folder, so a failed one leaves nothing behind.
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "metrics.json", text)
    plot_reproduction(model, rec, out / "reproduction.png",
                      title=f"{model.scenario} on {model.robot}: {settings.method}, {settings.posture}")
    from motionmesh.app.reproduce import record_reproduction

    record_reproduction(model, rec, out / "run.rrd")
    print(f"wrote {out / 'metrics.json'}, {out / 'reproduction.png'} and {out / 'run.rrd'}: c_cf mean {result['c_cf_mean']:.3g}, "
          f"hand-object error {_fmt_m(result['hand_object_error_mean'])}, peak joint speed "
          f"{result['peak_joint_speed']:.2f} rad/s, fell: {result['fell']}")
    return 0


def _check_out_folder(out: Path) -> None:
    """Fail before a long run, not after it: ``out`` must be a folder, or creatable in the
    nearest existing folder above it, and writable."""
    if out.exists() and not out.is_dir():
        raise MotionMeshError(f"--out {out} exists and is not a folder")
    parent = out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise MotionMeshError(f"--out {out}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise MotionMeshError(f"--out {out}: {parent} is not writable")


def _fmt_m(value) -> str:
    return "n/a" if value is None else f"{value * 100:.1f} cm"


def _cmd_experiments(args) -> int:
    from tqdm import tqdm

    from motionmesh.app.experiments import run_all

    out = Path(args.out)
    if args.count < 1:
        raise MotionMeshError(f"--count must be at least 1, got {args.count}")
    if out.exists() and not out.is_dir():
        raise MotionMeshError(f"--out {out} exists and is not a folder")
    with tqdm(total=None, desc="experiments", unit="run", disable=None if not args.quiet else True,
              file=sys.stderr, leave=False) as bar:
        def step(label: str) -> None:
            bar.set_postfix_str(label)
            bar.update(1)

        note = None
        if args.note is not None:
            try:
                note = Path(args.note).read_text().strip()
            except (OSError, UnicodeDecodeError) as exc:
                raise MotionMeshError(f"--note {args.note}: cannot be read ({exc})") from None
        findings = run_all(out, count=args.count, seed=args.seed, progress=step, note=note)
    from motionmesh.app.experiments import OUR_CHECKS, paper_findings

    paper = paper_findings(findings)
    held = sum(1 for holds, _ in paper.values() if holds)
    print(f"wrote {out / 'report.md'}: {held} of {len(paper)} findings of the paper hold on these runs")
    for claim, (holds, numbers) in findings.items():
        mark = "yes" if holds else "NO "
        print(f"  [{mark}] {'(our check) ' if claim in OUR_CHECKS else ''}{claim}: {numbers}")
    return 0


def _cmd_bench(args) -> int:
    from tqdm import tqdm

    from motionmesh.atomic_file import write_atomic
    from motionmesh.app.bench import format_table, run_bench

    out = Path(args.out)
    if out.exists() and out.is_dir():
        raise MotionMeshError(f"--out {out} is a folder; give a file name such as {out / 'bench.json'}")
    if not out.parent.is_dir():
        raise MotionMeshError(f"--out {out}: folder {out.parent} does not exist")
    with tqdm(total=None, desc="bench", unit="step", disable=None, file=sys.stderr, leave=False) as bar:
        def step(label: str) -> None:
            bar.set_postfix_str(label)
            bar.update(1)

        results = run_bench(quick=args.quick, progress=step)
    print(format_table(results))
    write_atomic(out, json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


def _cmd_up(args) -> int:
    from motionmesh.app.services import check_method_flags, method_flags
    from motionmesh.app.up import UpSettings, run_up

    if args.model and args.demos:
        raise MotionMeshError("give --demos or --model, not both (--model skips learning)")
    settings = UpSettings(scenario=args.scenario, robot=args.robot, object_offset=_parse_offset(args.object_offset),
                          demos=args.demos, model=args.model, duration_s=args.duration, lockstep=args.lockstep,
                          out=args.out, endpoint=args.endpoint, quiet=args.quiet, physics_step_s=args.physics_step,
                          solver_iterations=args.solver_iterations, config=args.config, live=args.live,
                          zenoh_config=args.zenoh_config, backend=args.backend or "pybullet", ros2_mode=args.ros2_mode,
                          ros2_connect=args.ros2_connect, dry_run=args.dry_run, method=method_flags(args))
    check_method_flags(args, settings.controller_config())
    path = run_up(settings)
    summary = json.loads(path.read_text())
    controller, bridge, task = summary["controller"], summary["bridge"], summary.get("task")
    print(f"ticks {controller['ticks']}, missed {controller['missed']}, tick p99 {controller['tick_ms_p99']:.2f} ms; "
          f"commands applied {bridge['commands_applied']}, rejected {bridge['commands_rejected']}, "
          f"watchdog holds {bridge['watchdog_holds']}")
    if task:
        print(f"box lifted {task['object_lifted_m'] * 100:.1f} cm, comes to rest {task['object_final_error_m'] * 100:.1f} cm "
              f"from where the demonstrations put it{', dropped' if task['object_dropped'] else ''}")
    for name in summary.get("recordings", []):
        print(f"recording: {path.parent / name} (open it with `rerun {path.parent / name}`)")
    if "recorder" in summary.get("killed_at_stop", []):
        print("warning: the recorder was killed before it finished writing: the recording is cut short "
              "(its file ends where it stopped writing; a less loaded machine records the whole run)", file=sys.stderr)
    print(f"summary: {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from motionmesh.app.services import ROBOT_HELP, SCENARIO_HELP, robot_argument, scenario_argument

    parser = _Parser(
        prog="motionmesh",
        description="Teach a humanoid a whole-body task from a few human demonstrations "
                    "(task-space distance meshes, Nierhoff et al.).",
        epilog="Typical use: motionmesh demos generate --scenario box --out demos/ ; "
               "motionmesh learn --demos demos/ --scenario box --robot hrp4 --out box.mmm ; "
               "motionmesh model info box.mmm",
    )
    parser.add_argument("--version", action="version", version=f"motionmesh {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=_Parser)

    demos = sub.add_parser("demos", help="make and inspect demonstrations")
    demos_sub = demos.add_subparsers(dest="demos_command", metavar="ACTION", required=True,
                                     parser_class=_Parser)
    gen = demos_sub.add_parser("generate", help="generate human demonstrations of a scenario (BVH + TRC)",
                               description="Generate N demonstrations by a human of adult proportions, with "
                                           "human-like variation, written as BVH (+ a TRC object-marker file "
                                           "for box) at 200 Hz.")
    gen.add_argument("--scenario", type=scenario_argument, required=True, metavar="NAME|PATH", help=SCENARIO_HELP)
    gen.add_argument("--count", type=int, default=5, help="number of demonstrations (default 5, as in the paper)")
    gen.add_argument("--seed", type=int, default=0, help="random seed; the same seed writes the same files")
    gen.add_argument("--height", type=float, default=1.75, help="demonstrator height in m (default 1.75)")
    gen.add_argument("--out", required=True, help="output folder (created if missing)")
    gen.add_argument("--quiet", action="store_true", help="no progress bar")
    gen.set_defaults(handler=_cmd_demos_generate)

    info = demos_sub.add_parser("info", help="describe demonstration files as read (before resampling)",
                                description="Describe demonstrations: frames, rate, duration, keypoints, "
                                            "subject height, as read from each file. An ASF/AMC pair counts once.")
    info.add_argument("paths", nargs="+", metavar="PATH", help="files or folders")
    info.add_argument("--json", action="store_true", help="print a JSON list")
    _add_import_options(info)
    info.set_defaults(handler=_cmd_demos_info)
    dview = demos_sub.add_parser(
        "view", help="write demonstrations as a rerun recording: the human beside the retargeted robot",
        description="Read and retarget demonstrations as `motionmesh learn` does, and record them one after the other: "
                    "the human's keypoints and bones beside the retargeted robot (its URDF, joint angles by limb, COM "
                    "margin) and the object, so that you see what the retargeting did to the motion.",
        formatter_class=_DefaultsHelpFormatter)
    dview.add_argument("paths", nargs="+", metavar="PATH", help="files or folders")
    dview.add_argument("--robot", type=robot_argument, default="hrp4", help=ROBOT_HELP + ", to retarget onto")
    dview.add_argument("--out", required=True, metavar="FILE.rrd", help="the recording to write")
    dview.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_import_options(dview)
    dview.set_defaults(handler=_cmd_demos_view)

    learn = sub.add_parser("learn", help="learn a distance-mesh model from demonstrations",
                           description="Import, retarget onto the robot, build the distance mesh and learn "
                                       "its prototype, variance and weights with a left-right HMM + GMR "
                                       "(paper sec. II-A/B), plus the joint-angle baseline. Writes one model file.")
    learn.add_argument("--demos", nargs="+", required=True, metavar="PATH", help="demonstration files or folders")
    learn.add_argument("--scenario", type=scenario_argument, required=True, metavar="NAME|PATH", help=SCENARIO_HELP)
    learn.add_argument("--robot", type=robot_argument, default="hrp4", help=ROBOT_HELP + ", to learn for")
    learn.add_argument("--out", required=True, metavar="MODEL", help="model file to write")
    learn.add_argument("--states", type=_states, default=None, metavar="K|auto",
                       help="HMM states (default: the config's n_states; as shipped, about one per 0.4 s of "
                            "motion); auto chooses, among counts around that, the one whose model best predicts a "
                            "demonstration left out (model info shows the curve; about 6 s more for the box)")
    learn.add_argument("--config", default=None, help="learning settings TOML (default configs/learning.toml)")
    learn.add_argument("--sign-key", default=None, metavar="FILE.key",
                       help="sign the model with this private key (`motionmesh keys init`): its signature goes to "
                            "MODEL.sig, which `learning-service --add MODEL` serves with it")
    learn.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_import_options(learn)
    learn.set_defaults(handler=_cmd_learn)

    model = sub.add_parser("model", help="inspect model files")
    model_sub = model.add_subparsers(dest="model_command", metavar="ACTION", required=True,
                                     parser_class=_Parser)
    keys_parser = sub.add_parser("keys", help="key pairs that sign models (the learning service) and that a "
                                               "controller trusts")
    keys_sub = keys_parser.add_subparsers(dest="keys_command", required=True, parser_class=_Parser)
    keys_init = keys_sub.add_parser("init", help="make a key pair: DIR/NAME.key (private) and DIR/NAME.pub",
                                    description="Make an ed25519 key pair: DIR/NAME.key (private, mode 0600) signs "
                                                "models (`learning-service --sign-key`, `learn --sign-key`), "
                                                "DIR/NAME.pub is what a controller trusts (`--trusted-key`). An "
                                                "existing pair is never overwritten.")
    keys_init.add_argument("dir", metavar="DIR")
    keys_init.add_argument("--name", default="motionmesh", help="the files' name (default: motionmesh)")
    keys_init.set_defaults(handler=_cmd_keys_init)
    minfo = model_sub.add_parser("info", help="summarise a model file")
    minfo.add_argument("model", metavar="MODEL")
    minfo.add_argument("--json", action="store_true", help="print JSON")
    minfo.set_defaults(handler=_cmd_model_info)
    mplot = model_sub.add_parser("plot", help="plot a model's prototype, variance and weights to PNG")
    mplot.add_argument("model", metavar="MODEL")
    mplot.add_argument("--out", required=True, help="PNG file to write")
    mplot.set_defaults(handler=_cmd_model_plot)
    mview = model_sub.add_parser(
        "view", help="write a model as a rerun recording: the prototype mesh over time, chosen edges' series",
        description="The prototype distance mesh d^_t animated over the motion, its points placed by "
                    "multidimensional scaling of each frame's distances (a model keeps distances, not points) and "
                    "turned onto the object's trajectory, every edge coloured by its weight W_t; beside it the weight, "
                    "variance and d^_t of the edges named with --edge (default: the five heaviest).",
        formatter_class=_DefaultsHelpFormatter)
    mview.add_argument("model", metavar="MODEL")
    mview.add_argument("--out", required=True, metavar="FILE.rrd", help="the recording to write")
    mview.add_argument("--edge", action="append", metavar="A:B",
                       help="an edge to plot, by its two points' names (e.g. r_hand:box_c3); repeat for more")
    mview.add_argument("--rate", type=float, default=20.0, metavar="HZ", help="mesh frames per second of motion")
    mview.add_argument("--quiet", action="store_true", help="no progress bar")
    mview.set_defaults(handler=_cmd_model_view)
    robot = sub.add_parser("robot", help="check a robot folder before learning and running on it")
    robot_sub = robot.add_subparsers(dest="robot_command", metavar="ACTION", required=True, parser_class=_Parser)
    rcheck = robot_sub.add_parser(
        "check", help="check a robot folder (robot.toml and its URDF)",
        description="Load a robot folder as motionmesh/robots/<name>/ are (robot.toml: the URDF, mesh points, "
                    "enclosing capsules, limits, the start posture, the soles) and check it: it loads in pinocchio, "
                    "the start posture stands on the floor with level soles, the points and capsules sit on their "
                    "links, no capsule pair collides at the start, and PyBullet holds it standing for 2 s. Exit 0 "
                    "when every check passes, 2 otherwise.",
        formatter_class=_DefaultsHelpFormatter)
    rcheck.add_argument("folder", metavar="DIR", help="the robot's folder, e.g. motionmesh/robots/jvrc1")
    rcheck.add_argument("--no-physics", action="store_true", help="skip the PyBullet standing check")
    from motionmesh.app.robot_check import cmd_robot_check

    rcheck.set_defaults(handler=cmd_robot_check)
    view = sub.add_parser("view", help="open a rerun recording (.rrd) in rerun's viewer",
                          description="Open a recording (a run's run.rrd, a model's or demonstrations' view) in the "
                                      "rerun viewer that rerun-sdk installs. Needs a display; without one, copy the "
                                      "file to a machine with one.",
                          formatter_class=_DefaultsHelpFormatter)
    view.add_argument("path", metavar="FILE.rrd")
    view.set_defaults(handler=_cmd_view)

    rep = sub.add_parser(
        "reproduce", help="reproduce a learned task on the robot and score it",
        description="Run a reproduction (kinematic, or in PyBullet with --physics on) and write DIR/metrics.json "
                    "and DIR/reproduction.png (paper sec. II-C..E, III). The robot is the model's: a model is "
                    "learned for one robot.",
        formatter_class=_DefaultsHelpFormatter)
    rep.add_argument("--model", required=True, metavar="MODEL", help="model file from motionmesh learn")
    rep.add_argument("--object-offset", default="0,0,0", metavar="DX,DY,DZ",
                     help="shift the box from its demonstrated place, m, in the robot's start frame: x forward, "
                          "y to the robot's left, z up (e.g. 0,0.1,0 = 10 cm along the table; -0.05,0,0 = 5 cm "
                          "closer)")
    rep.add_argument("--config", default=None, metavar="FILE.toml",
                     help="the controller's settings from the [controller] table of a TOML file (the method's "
                          "options and [controller.ik]'s gains; configs/services.toml lists them all); flags given "
                          "here win over it")
    rep.add_argument("--physics", choices=("on", "off"), default="off",
                     help="run in PyBullet's physics through the robot bridge's position-control interface, the "
                          "box a real body held by sponge-like pads while both palms touch it; off: kinematic")
    rep.add_argument("--robot", type=robot_argument, default=None,
                     help="the robot you expect the model to be for (an error if it is not); default: the model's")
    rep.add_argument("--out", required=True, metavar="DIR", help="output folder (made when the run has finished)")
    rep.add_argument("--quiet", action="store_true", help="no progress bar")
    from motionmesh.app.services import method_options

    method_options(rep)
    rep.set_defaults(handler=_cmd_reproduce)

    exp = sub.add_parser("experiments", help="run the paper's experiments (Fig. 4-7) and write a report",
                         description="Generate clap and box demonstrations, learn both models for HRP-4, run "
                                     "every reproduction of the paper's Fig. 4-7 and write DIR/report.md with "
                                     "PNG figures and DIR/metrics.json (about 4 minutes on 2 cores).")
    exp.add_argument("--out", required=True, metavar="DIR", help="output folder")
    exp.add_argument("--count", type=int, default=5, help="demonstrations per task (default 5)")
    exp.add_argument("--seed", type=int, default=0, help="seed of the generated demonstrations")
    exp.add_argument("--note", default=None, metavar="FILE.md",
                     help="why the metrics moved against the report this one replaces: the file's text, under "
                          "the report's 'What changed' table")
    exp.add_argument("--quiet", action="store_true", help="no progress bar")
    exp.set_defaults(handler=_cmd_experiments)

    bench = sub.add_parser(
        "bench", help="measure the controller tick (against pink), learning and the physics",
        description="Time, side by side in one run: our controller tick on the box (32 points, 496 edges, all "
                    "constraints) over 20,000 ticks, pink's solve_ik with daqp and osqp on the same robot and "
                    "motion, the tick with manipulability weighting, its scaling with points and edges, learning "
                    "against a bare hmmlearn fit, the wire's round trip through the controller service, PyBullet's "
                    "real-time factor, and the robot bridge's 200 Hz loop over 10 minutes of hardware-in-the-loop "
                    "`up` beside a bare sleep loop. Prints a table and writes JSON. Needs the bench extra (pip "
                    "install 'motionmesh[bench]'). About 17 minutes (2 with --quick) on 2 cores; run it on a "
                    "quiet machine.")
    bench.add_argument("--quick", action="store_true",
                       help="5,000 ticks per measurement instead of 20,000, and no 10-minute loop")
    bench.add_argument("--out", default="bench.json", metavar="FILE.json",
                       help="where to write the JSON (default: bench.json in the current folder)")
    bench.set_defaults(handler=_cmd_bench)

    from motionmesh.wire.session import DEFAULT_ENDPOINT

    up = sub.add_parser(
        "up", help="run the whole system: learning service, controller and simulated robot over Zenoh",
        description="The main job: starts the learning service, the recorder, the robot bridge (PyBullet) and the "
                    "controller as separate processes on loopback Zenoh, learns the scenario from generated "
                    "demonstrations (or --demos; --model skips learning), runs the motion on the simulated robot in "
                    "real time, restarts a service that dies, and writes DIR/summary.json (metrics, tick and bridge "
                    "counters, whether the task succeeded), the rerun recording DIR/run.rrd and each service's log "
                    "in DIR/logs/.",
        formatter_class=_DefaultsHelpFormatter)
    up.add_argument("--scenario", type=scenario_argument, default="box", metavar="NAME|PATH", help=SCENARIO_HELP)
    up.add_argument("--robot", type=robot_argument, default="hrp4", help=ROBOT_HELP)
    up.add_argument("--object-offset", default="0,0,0", metavar="DX,DY,DZ", help="move the box by this much, m")
    up.add_argument("--demos", default=None, metavar="PATH", help="learn from these demonstrations instead of generated ones")
    up.add_argument("--model", default=None, metavar="MODEL.mmm", help="run this model (skips learning)")
    up.add_argument("--duration", type=float, default=None, metavar="S",
                    help="robot time to run (default: the motion, plus 0.5 s before and 1 s after)")
    up.add_argument("--lockstep", action="store_true",
                    help="the simulation waits for each command instead of running in real time")
    up.add_argument("--out", default=None, metavar="DIR", help="output folder (default: runs/<date-time>/)")
    up.add_argument("--endpoint", default=DEFAULT_ENDPOINT, metavar="ENDPOINT",
                    help="where the services meet (and any other Zenoh peer may join)")
    up.add_argument("--zenoh-config", default=None, metavar="FILE.json5|DIR",
                    help="meet through a Zenoh router instead of holding --endpoint: every service and up "
                         "itself open their sessions on this file (configs/zenoh/client.json5), or each on "
                         "DIR/<name>.json5 (up, learning, recorder, bridge, controller: `motionmesh acl init DIR`, "
                         "one user each under access control)")
    up.add_argument("--quiet", action="store_true", help="no progress lines")
    up.add_argument("--live", nargs="?", const="spawn", default=None, metavar="URL",
                    help="also stream the recording to a rerun viewer while the run goes: one opened here (no URL), "
                         "or one at URL (rerun+http://HOST:9876/proxy)")
    up.add_argument("--config", default=None, metavar="FILE.toml",
                    help="the services' settings: each service reads its own table ([learning], [recorder], "
                         "[bridge], [controller]; configs/services.toml lists every key); what up sets itself "
                         "wins over it: the robot, task and controller name, lockstep, duration, physics, the "
                         "settle and start times, the wait for the controller and the model store")
    from motionmesh.app.services import add_parsers, method_options, physics_options, ros2_options

    method_options(up)
    physics_options(up)
    ros2_options(up)
    up.set_defaults(handler=_cmd_up)

    add_parsers(sub, _DefaultsHelpFormatter)
    return parser


def _add_import_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("import options (override what the file says)")
    group.add_argument("--rate", type=float, default=None, help="frame rate in Hz (ASF/AMC default: 120)")
    group.add_argument("--units", choices=("auto", "m", "cm", "mm", "in"), default="auto", help="length unit")
    group.add_argument("--up-axis", choices=("auto", "y", "z"), default="auto", help="up axis of the file")
    group.add_argument("--name-map", default=None,
                       help="skeleton name map from configs/skeleton_maps.toml (default: best match)")


def _one_line_warnings(message, category, filename, lineno, file=None, line=None):
    print(f"motionmesh: warning: {message}", file=sys.stderr)


class _DefaultsHelpFormatter(argparse.HelpFormatter):
    """Appends "(default: X)" to an option's help where it has a default worth stating."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.option_strings and action.default not in (None, False, argparse.SUPPRESS) \
                and "%(default)" not in text:
            text += " (default: %(default)s)"
        return text


def _attach_negative_values(argv: list[str], option: str = "--object-offset", shortest: str = "--ob") -> list[str]:
    """``--object-offset -0.05,0,0`` -> ``--object-offset=-0.05,0,0``: argparse would take a value
    starting with '-' (other than a plain number) for an option. Its unambiguous abbreviations
    (from ``shortest`` on) too, as argparse accepts them."""
    out = []
    i = 0
    while i < len(argv):
        value = argv[i + 1] if i + 1 < len(argv) else ""
        named = argv[i].startswith(shortest) and option.startswith(argv[i])
        if named and value[:1] == "-" and value[1:2] in tuple("0123456789."):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def die_with_parent() -> None:
    """A service ``up`` started (``MOTIONMESH_DIE_WITH`` names up's pid) gets SIGTERM when up dies,
    even by SIGKILL (Linux's parent-death signal), and ends at once if up is gone already."""
    parent = os.environ.pop("MOTIONMESH_DIE_WITH", None)
    if not parent or not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM))
    if str(os.getppid()) != parent:  # up died before the signal was set
        os.kill(os.getpid(), signal.SIGTERM)
        return
    import threading
    import time

    def watch_parent():  # and should the signal go astray, up's pid no longer being the parent's
        while str(os.getppid()) == parent:
            time.sleep(1.0)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch_parent, name="parent-watch", daemon=True).start()


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        die_with_parent()
    parser = build_parser()
    args = parser.parse_args(_attach_negative_values(sys.argv[1:] if argv is None else list(argv)))
    warnings.showwarning = _one_line_warnings
    try:
        return int(args.handler(args) or 0)
    except MotionMeshError as exc:
        print(f"motionmesh: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a path the user gave that cannot be written or read
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"motionmesh: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("motionmesh: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - a user never sees a traceback
        if os.environ.get("MOTIONMESH_DEBUG"):
            raise
        print(f"motionmesh: internal error: {type(exc).__name__}: {exc} "
              f"(run with MOTIONMESH_DEBUG=1 for details)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
