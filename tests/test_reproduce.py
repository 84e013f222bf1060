"""Reproduction (issue parts 7-8): whole runs on a learned box model, metrics.json, the CLI."""

import json
import os
import subprocess
import sys

import matplotlib.image
import numpy as np
import pytest

from controller.metrics import signed_distance_to_polygon
from learning.demos.generate import generate_demonstrations
from learning.pipeline import learn_to_file
from learning.settings import load_learn_settings
from motionmesh.model_artifact import load_model
from motionmesh.robots.registry import load_robot
from motionmesh.app.reproduce import ReproductionSettings, metrics, reproduce, run_with_reference

METRIC_KEYS = {"c_cf_mean", "joint_error_cumulative", "hand_object_error_mean", "peak_joint_speed",
               "point_error_mean", "com_margin_min", "feet_drift_max", "self_collisions", "self_collisions_urdf", "limit_violations",
               "fell", "settings"}


@pytest.fixture(scope="module")
def box_model_path(tmp_path_factory):
    folder = tmp_path_factory.mktemp("box")
    demos = generate_demonstrations("box", folder / "demos", count=3, seed=2)
    path = folder / "box.mmm"
    learn_to_file(path, demos, "box", "hrp4", load_learn_settings(n_states=8))
    return path


@pytest.fixture(scope="module")
def box_model(box_model_path):
    return load_model(box_model_path)


@pytest.fixture(scope="module")
def mesh_run(box_model):
    return reproduce(box_model, ReproductionSettings())


def test_com_stays_inside_the_support_polygon_over_the_whole_reproduction(mesh_run):
    margins = [signed_distance_to_polygon(c, mesh_run.support) for c in mesh_run.com_xy]
    assert min(margins) > 0.0
    assert len(margins) == len(mesh_run.times_s)


def test_limits_hold_and_feet_stay(box_model, mesh_run):
    robot = load_robot("hrp4")
    assert np.all(mesh_run.joint_angles >= robot.lower - 1e-9)
    assert np.all(mesh_run.joint_angles <= robot.upper + 1e-9)
    speeds = np.abs(np.diff(mesh_run.joint_angles, axis=0)) / 0.005
    assert np.all(speeds <= robot.velocity_limit * (1 + 1e-6))
    result = metrics(box_model, mesh_run)
    assert METRIC_KEYS <= set(result)
    assert result["feet_drift_max"] < 1e-3
    assert result["limit_violations"] == 0 and not result["fell"]


def _hrp4_pose(robot, kin, base_z=0.8, **degrees):
    """q at zero joint angles but ``degrees`` (arms hanging straight, legs straight)."""
    angles = np.zeros(len(robot.joint_names))
    for name, value in degrees.items():
        angles[robot.joint_names.index(name)] = np.radians(value)
    return kin.configuration([0.0, 0.0, base_z], [0.0, 0.0, 0.0, 1.0], angles)


def _faulty(mesh_run):
    """The box run's recording with every scored signal replaced by one built with known faults
    (metrics() reads limits from joint_angles, collisions from q, balance from com_xy and
    support, drift from soles, the fall from base_height; the rest stays the run's).

    Returns the recording and what metrics() must say about it, counted by hand below.
    """
    from dataclasses import replace

    from motionmesh.kinematics import RobotKinematics
    from motionmesh.robots.registry import half_sitting_configuration

    robot = load_robot("hrp4")
    kin = RobotKinematics(robot, ["l_hand"])
    T = len(mesh_run.times_s)
    names = list(robot.joint_names)
    half = half_sitting_configuration(robot, kin.model)
    # Joint angles: half-sitting held still (inside every limit), but L_ELBOW_P held 2 mrad
    # under its upper limit and R_KNEE_P 2 mrad over its lower one, so that crossing them takes
    # a 4 mrad step (0.8 rad/s, under both joints' velocity limits of ~2.6 rad/s).
    angles = np.tile(kin.joint_angles(half), (T, 1))
    assert np.all((angles >= robot.lower) & (angles <= robot.upper))
    elbow, knee, chest = names.index("L_ELBOW_P"), names.index("R_KNEE_P"), names.index("CHEST_Y")
    angles[:, elbow] = robot.upper[elbow] - 0.002
    angles[100:105, elbow] = robot.upper[elbow] + 0.002  # 5 samples above the upper limit
    angles[:, knee] = robot.lower[knee] + 0.002
    angles[102:105, knee] = robot.lower[knee] - 0.002  # 3 below the lower, in frames the elbow is out too
    # CHEST_Y (limits +-0.61 rad, 5.9 rad/s) turns 0.05 rad in one 5 ms tick (10 rad/s) at frame
    # 300 and back at 310: 2 velocity samples, no position one.
    assert robot.velocity_limit[chest] < 0.05 / 0.005 and robot.upper[chest] > 0.05
    angles[300:310, chest] = 0.05
    # Configurations: half-sitting (no capsule or URDF shape touches, test_metrics), the left
    # palm pressed into its thigh on frames 400-402 (capsules and URDF shapes both), and the
    # arms hanging straight on 410-411 (inside the waist's capsule, 5 mm off its URDF box).
    q = np.tile(half, (T, 1))
    q[400:403] = _hrp4_pose(robot, kin, L_SHOULDER_R=-3.0)
    q[410:412] = _hrp4_pose(robot, kin)
    # Balance: a 0.2 x 0.3 m support rectangle, the COM at its centre but at frame 500
    # (0.16, 0.19), 0.06 and 0.04 m past its corner (0.1, 0.15), and frame 501 0.03 m past an edge.
    support = np.array([[-0.1, -0.15], [0.1, -0.15], [0.1, 0.15], [-0.1, 0.15]])
    com = np.zeros((T, 2))
    com[500] = [0.16, 0.19]
    com[501] = [0.0, -0.18]
    # Soles: the run's first frame held, but the left sole slides 3 cm forward and 4 cm out from
    # frame 600 (|(0.03, 0.04)| = 5 cm) and then back to 2 cm forward; the right one 1 cm.
    soles = np.tile(mesh_run.soles[0], (T, 1, 1))
    soles[600:700, 0] += [0.03, 0.04, 0.0]
    soles[700:, 0] += [0.02, 0.0, 0.0]
    soles[650:, 1] += [0.0, -0.01, 0.0]
    # Base: at its starting height, but 0.58 of it for one frame (the fall line is 0.6).
    height = np.full(T, mesh_run.base_height[0])
    height[800] = 0.58 * height[0]
    rec = replace(mesh_run, joint_angles=angles, q=q, com_xy=com, support=support, soles=soles, base_height=height)
    expected = {"limit_violations": 5 + 3 + 2, "self_collisions": 3 + 2, "self_collisions_urdf": 3,
                "com_margin_min": -np.hypot(0.06, 0.04), "feet_drift_max": 0.05, "fell": True}
    return rec, expected


def test_metrics_of_a_recording_with_known_faults(box_model, mesh_run):
    rec, expected = _faulty(mesh_run)
    result = metrics(box_model, rec)
    assert {k: result[k] for k in expected} == pytest.approx(expected)
    assert result["fell"] is True
    from dataclasses import replace

    still = rec.joint_angles[:1].repeat(len(rec.times_s), axis=0)  # frame 0: every joint inside its limits
    assert metrics(box_model, replace(rec, joint_angles=still))["limit_violations"] == 0
    height = rec.base_height.copy()
    height[800] = 0.62 * height[0]  # above the fall line
    assert metrics(box_model, replace(rec, base_height=height))["fell"] is False
    # with physics, a COM out of the polygon (frame 500 of the faulty recording) is a fall too
    physical = replace(rec, base_height=height, settings=replace(rec.settings, physics=True))
    assert metrics(box_model, physical)["fell"] is True
    steady = replace(physical, com_xy=mesh_run.com_xy, soles=mesh_run.soles, support=mesh_run.support)
    assert metrics(box_model, steady)["fell"] is False
    # ... and so is a sole rocking over its edge, however the base leans
    from scipy.spatial.transform import Rotation

    rocking = steady.sole_normals.copy()
    rocking[900, 0] = Rotation.from_euler("y", 4.0, degrees=True).apply(rocking[0, 0])  # over its toes
    result = metrics(box_model, replace(steady, sole_normals=rocking))
    assert result["fell"] is True and result["sole_tilt_max_deg"] == pytest.approx(4.0, abs=1e-6)


@pytest.mark.parametrize("shift", [(0.0, 0.10, 0.0), (-0.05, 0.0, 0.0)], ids=["10cm-along", "5cm-closer"])
def test_a_moved_box_moves_the_hands(box_model, mesh_run, shift):
    """Environment adaption: object points come from the box's pose each tick (part 7)."""
    shift = np.array(shift)
    moved = reproduce(box_model, ReproductionSettings(object_offset=tuple(shift)))
    names = list(box_model.point_names)
    hands = [names.index("l_hand"), names.index("r_hand")]
    # while the box is held (middle of the motion) both hands follow it, most of the way
    mid = slice(len(moved.times_s) * 2 // 5, len(moved.times_s) * 3 // 5)
    displacement = (moved.points[mid][:, hands] - mesh_run.points[mid][:, hands]).mean(axis=0)
    along = displacement @ shift / np.linalg.norm(shift)
    assert np.all(along > 0.7 * np.linalg.norm(shift)), displacement
    # and both still reach it: the hand-box distances stay near the prototype's (done when: <= 3 cm)
    base, after = metrics(box_model, mesh_run), metrics(box_model, moved)
    assert after["hand_object_error_mean"] <= 0.03
    assert after["hand_object_error_mean"] < base["hand_object_error_mean"] + 0.01


def test_joint_baseline_does_not_follow_the_box(box_model):
    still = reproduce(box_model, ReproductionSettings(method="joint"))
    moved = reproduce(box_model, ReproductionSettings(method="joint", object_offset=(0.0, 0.1, 0.0)))
    np.testing.assert_allclose(still.joint_angles, moved.joint_angles, atol=1e-9)
    assert metrics(box_model, moved)["hand_object_error_mean"] > metrics(box_model, still)["hand_object_error_mean"]


def test_reduced_mesh_is_scored_against_the_full_mesh(box_model, mesh_run):
    rec, reference = run_with_reference(box_model, ReproductionSettings(edges_fraction=0.2, selection="spring"))
    assert reference is not None and reference.settings.edges_fraction == 1.0
    # the reference is the full-mesh run itself (deterministic)
    np.testing.assert_allclose(reference.points, mesh_run.points, atol=1e-9)
    error = metrics(box_model, rec, reference)["point_error_mean"]
    # the mean distance between the two runs' robot points, frame by frame; the box's points
    # (scripted, the same in both runs) are not scored: with them the mean would be lower
    n_robot = sum(k == "robot" for k in box_model.point_kinds)
    assert 0 < n_robot < rec.points.shape[1]
    np.testing.assert_allclose(rec.points[:, n_robot:], reference.points[:, n_robot:], atol=1e-12)
    gaps = np.sqrt(((rec.points - reference.points) ** 2).sum(axis=2))
    assert error == pytest.approx(gaps[:, :n_robot].mean(), rel=1e-12)
    assert error > gaps.mean() > 0
    assert metrics(box_model, rec)["point_error_mean"] == 0.0  # no reference: nothing to score against
    half, _ = run_with_reference(box_model, ReproductionSettings(edges_fraction=0.5, selection="spring"))
    assert metrics(box_model, half, reference)["point_error_mean"] < error


@pytest.mark.parametrize("variant", [
    {"constraints": False},
    {"manipulability": True},
    {"constraints": False, "manipulability": True},
])
def test_variants_of_fig6_run_clean(box_model, variant):
    rec = reproduce(box_model, ReproductionSettings(**variant))
    result = metrics(box_model, rec)
    assert rec.solver_failures == 0
    assert result["limit_violations"] == 0 and result["self_collisions"] == 0 == result["self_collisions_urdf"]
    assert result["hand_object_error_mean"] < 0.06
    if not variant.get("constraints", True):
        assert np.ptp(rec.q[:, :7], axis=0).max() < 1e-12  # the base is held


def test_the_papers_scalar_mesh_task_also_reproduces(box_model, mesh_run):
    from controller.settings import IKSettings

    rec = reproduce(box_model, ReproductionSettings(), ik_settings=IKSettings(mesh_form="gradient"))
    result = metrics(box_model, rec)
    assert rec.solver_failures == 0 and result["limit_violations"] == 0
    # the same task, within a factor of the residual form's cost
    assert result["c_cf_mean"] < 2.0 * metrics(box_model, mesh_run)["c_cf_mean"]


def test_sitting_keeps_base_and_legs(box_model):
    rec = reproduce(box_model, ReproductionSettings(posture="sitting"))
    assert np.ptp(rec.q[:, :7], axis=0).max() < 1e-12
    robot = load_robot("hrp4")
    legs = [k for k, n in enumerate(robot.joint_names) if n[2:5] in ("HIP", "KNE", "ANK")]
    assert np.ptp(rec.joint_angles[:, legs], axis=0).max() < 1e-12


def _run(*args):
    proc = subprocess.run([sys.executable, "-m", "motionmesh.app.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=600, env={**os.environ, "MOTIONMESH_DEBUG": ""})
    return proc.returncode, proc.stdout, proc.stderr


def test_cli_writes_metrics_and_plot(box_model_path, tmp_path):
    code, out, err = _run("reproduce", "--model", box_model_path, "--object-offset", "0,0.1,0", "--out", tmp_path,
                          "--quiet")
    assert code == 0, err
    result = json.loads((tmp_path / "metrics.json").read_text())
    assert METRIC_KEYS <= set(result)
    assert result["settings"]["object_offset"] == [0.0, 0.1, 0.0]
    # the paper's gains (sec. III) are the defaults, and the file says what ran
    assert result["settings"]["ik"] == {"k_cf": 0.2, "k_com": 0.3, "k_feet": 0.3, "k_ca": 0.5, "k_theta": 0.3,
                                        "mesh_form": "residual", "collision_form": "inequality", "tick_s": 0.005}
    # the PNG is the 12 x 7 in figure at the 110 dpi motionmesh.plots._save writes, with something drawn on it
    image = matplotlib.image.imread(tmp_path / "reproduction.png")
    assert image.shape[:2] == (7 * 110, 12 * 110)
    assert np.mean(image[..., :3].min(axis=-1) < 0.5) > 0.01  # dark pixels: axes, text, curves
    # the same rerun recording a running system's recorder writes, read back with rerun's reader
    from tests.test_recording import read_recording

    recording = read_recording(tmp_path / "run.rrd")
    c_cf = np.array(recording["/controller/c_cf"]["Scalars:scalars"], dtype=float).ravel()
    assert np.mean(c_cf) == pytest.approx(result["c_cf_mean"], rel=1e-9)
    box = np.array(recording["/transforms/objects/box"]["Transform3D:translation"]).reshape(-1, 3)
    assert len(box) == len(c_cf) and f"and {tmp_path / 'run.rrd'}" in out
    assert len(recording["/world/mesh/weight"]["sim_time"]) == -(-len(c_cf) // 10)  # every 10th frame: 20 Hz
    # the IK's targets beside the measured joints: kinematically the robot is its commands
    commanded = np.array(recording["/joints/right_arm/commanded"]["Scalars:scalars"], dtype=float)
    measured = np.array(recording["/joints/right_arm/measured"]["Scalars:scalars"], dtype=float)
    assert commanded.shape == measured.shape == (len(c_cf), measured.shape[1])
    np.testing.assert_allclose(commanded, measured, atol=1e-12)


def test_reproduction_plot_draws_the_recordings_curves(box_model, mesh_run, tmp_path, monkeypatch):
    """plot_reproduction on a recording with known curves: what each panel draws, and the PNG."""
    from dataclasses import replace

    from motionmesh import plots
    from motionmesh.app.plots import plot_reproduction

    figures = []
    save = plots._save

    def keep(fig, out, plt):
        figures.append(fig)
        return save(fig, out, plt)

    monkeypatch.setattr(plots, "_save", keep)
    robot = load_robot("hrp4")
    T = len(mesh_run.times_s)
    chest = list(robot.joint_names).index("CHEST_Y")
    angles = np.tile(mesh_run.joint_angles[0], (T, 1))
    angles[300:, chest] += 0.05  # one 0.05 rad step in one 5 ms tick: 10 rad/s at t[300], else still
    square = np.array([[-0.1, -0.15], [0.1, -0.15], [0.1, 0.15], [-0.1, 0.15]])
    rec = replace(mesh_run, joint_angles=angles, com_xy=np.zeros((T, 2)), support=square)
    path = plot_reproduction(box_model, rec, tmp_path / "r.png")
    (fig,) = figures
    cost, error, speed, margin = fig.axes
    t = mesh_run.times_s
    np.testing.assert_array_equal(cost.lines[0].get_xdata(), t)
    np.testing.assert_array_equal(cost.lines[0].get_ydata(), rec.c_cf)
    baseline = box_model.joint_baseline
    prototype = baseline.prototype[:, [baseline.joint_names.index(n) for n in robot.joint_names]]
    np.testing.assert_allclose(error.lines[0].get_ydata(), np.cumsum(np.abs(prototype - angles).sum(axis=1)))
    expected_speed = np.zeros(T - 1)
    expected_speed[299] = 10.0  # the step from frame 299 to 300, drawn at t[300]
    np.testing.assert_array_equal(speed.lines[0].get_xdata(), t[1:])
    np.testing.assert_allclose(speed.lines[0].get_ydata(), expected_speed, atol=1e-9)
    # COM at the centre of the 0.2 m deep rectangle: 10 cm inside all along, and the zero line
    np.testing.assert_allclose(margin.lines[0].get_ydata(), np.full(T, 10.0))
    assert list(margin.lines[1].get_ydata()) == [0, 0]
    assert fig._suptitle.get_text() == "box on hrp4"
    image = matplotlib.image.imread(path)
    width, height = fig.get_size_inches() * 110  # _save's dpi
    assert image.shape[:2] == (round(height), round(width))
    assert np.mean(image[..., :3].min(axis=-1) < 0.5) > 0.01


@pytest.mark.parametrize("args, fragment", [
    (["--object-offset", "0,1"], "DX,DY,DZ"),
    (["--object-offset", "1e308,0,0"], "within +-1 m"),
    (["--edges-fraction", "0"], "fraction"),
    (["--robot", "jvrc1"], "learned for 'hrp4'"),
    (["--method", "dance"], "invalid choice"),
    (["--method", "joint", "--manipulability", "on"], "needs method mesh"),
    (["--physics", "on", "--constraints", "off"], "only a kinematic robot can do"),
    (["--manipulability-scaling", "median"], "applies with --manipulability on"),
    (["--selection", "simple"], "--edges-fraction below 1"),
])
def test_cli_bad_options_give_one_line(box_model_path, tmp_path, args, fragment):
    code, out, err = _run("reproduce", "--model", box_model_path, "--out", tmp_path / "o", *args)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and fragment in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_cli_options_map_onto_the_settings():
    from motionmesh.app.cli import _attach_negative_values, _reproduction_settings, build_parser

    argv = ["reproduce", "--model", "m.mmm", "--out", "o", "--method", "joint", "--posture", "sitting",
            "--object-offset", "-0.05,0,0.01", "--edges-fraction", "0.1", "--selection", "simple",
            "--physics", "on"]
    s, _ = _reproduction_settings(build_parser().parse_args(_attach_negative_values(argv)))
    assert s == ReproductionSettings(method="joint", posture="sitting", object_offset=(-0.05, 0.0, 0.01),
                                     edges_fraction=0.1, selection="simple", physics=True)
    argv = ["reproduce", "--model", "m.mmm", "--out", "o", "--constraints", "off"]
    assert _reproduction_settings(build_parser().parse_args(argv))[0] == ReproductionSettings(constraints=False)
    argv = ["reproduce", "--model", "m.mmm", "--out", "o", "--manipulability", "on",
            "--manipulability-scaling", "median"]
    s, _ = _reproduction_settings(build_parser().parse_args(argv))
    assert s == ReproductionSettings(manipulability=True, manipulability_scaling="median")
    assert _reproduction_settings(build_parser().parse_args(argv[:5]))[0] == ReproductionSettings()
    assert _attach_negative_values(["--object-offset", "-.1,0,0", "--x", "-1"]) == ["--object-offset=-.1,0,0", "--x", "-1"]
    assert _attach_negative_values(["--obj", "-0.05,0,0", "--o", "-1"]) == ["--obj=-0.05,0,0", "--o", "-1"]


def test_cli_checks_the_output_folder_before_the_run(box_model_path, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    for out, fragment in ((blocker / "o", "is not a folder"), (blocker, "is not a folder")):
        code, _, err = _run("reproduce", "--model", box_model_path, "--out", out)
        assert code == 2 and fragment in err and len(err.strip().splitlines()) == 1, err


def test_what_the_model_cannot_do_is_a_user_error(box_model):
    from dataclasses import replace

    from motionmesh.errors import MotionMeshError
    from motionmesh.app.reproduce import check_model_fits

    check_model_fits(box_model, ReproductionSettings(method="joint"))
    with pytest.raises(MotionMeshError, match="100 Hz"):
        check_model_fits(replace(box_model, rate_hz=100.0), ReproductionSettings())
    with pytest.raises(MotionMeshError, match="no joint-angle baseline"):
        check_model_fits(replace(box_model, joint_baseline=None), ReproductionSettings(method="joint"))
    with pytest.raises(MotionMeshError, match="no object to move"):
        check_model_fits(replace(box_model, object_trajectory=None), ReproductionSettings(object_offset=(0, 0.1, 0)))


def test_hand_box_error_while_carried_scores_only_the_lifted_frames(box_model, mesh_run):
    from dataclasses import replace

    from motionmesh.app.experiments import hand_box_error_while_carried

    names = list(box_model.point_names)
    hands = [names.index("l_hand"), names.index("r_hand")]
    height = box_model.object_trajectory[:, :, 2].mean(axis=1)
    lifted = height > height[0] + 0.01
    assert 0 < lifted.sum() < len(lifted)  # the box is carried for part of the task
    base = hand_box_error_while_carried(box_model, mesh_run)
    assert 0 < base < 0.1
    moved_free = mesh_run.points.copy()
    moved_free[np.ix_(~lifted, hands)] += 0.5  # hands far off while the box stands: not scored
    assert hand_box_error_while_carried(box_model, replace(mesh_run, points=moved_free)) == pytest.approx(base)
    moved_carried = mesh_run.points.copy()
    moved_carried[np.ix_(lifted, hands)] += 0.5
    assert hand_box_error_while_carried(box_model, replace(mesh_run, points=moved_carried)) > base + 0.1


def test_hand_edges_kept_counts_edges_at_hands_and_wrists(box_model):
    from motionmesh.app.experiments import hand_edges_kept

    names = list(box_model.point_names)
    arm = [names.index(n) for n in ("l_hand", "r_hand", "l_wrist", "r_wrist")]
    at_arm = np.isin(box_model.edges, arm).any(axis=1)
    everything = np.ones(box_model.n_edges, dtype=bool)
    assert hand_edges_kept(box_model, everything) == at_arm.sum() > 0
    assert hand_edges_kept(box_model, ~at_arm) == 0
    assert hand_edges_kept(box_model, at_arm) == at_arm.sum()


def test_findings_say_yes_and_no_from_the_numbers(box_model, mesh_run):
    """The report's verdicts follow the metrics (fabricated here), never the other way round."""
    from motionmesh.app.experiments import BOX_OFFSETS, FRACTIONS, Run, _findings

    clean = dict(fell=False, limit_violations=0, self_collisions=0, self_collisions_urdf=0)

    def run(name, **m):
        return Run(name, box_model, mesh_run.settings, mesh_run, {**clean, **m})

    fig4 = {("standing", "mesh"): run("a", c_cf_mean=1.0, joint_error_cumulative=900.0),
            ("standing", "joint"): run("b", c_cf_mean=2.0, joint_error_cumulative=400.0),
            ("sitting", "mesh"): run("c", c_cf_mean=9.0, joint_error_cumulative=900.0),  # worse c_cf: "no"
            ("sitting", "joint"): run("d", c_cf_mean=8.0, joint_error_cumulative=400.0)}
    laps = {("standing", "mesh"): 0.07, ("standing", "joint"): 0.08, ("sitting", "mesh"): 0.005,
            ("sitting", "joint"): 0.06}
    fig5 = {}
    for k, label in enumerate(BOX_OFFSETS):
        fig5[(label, "mesh")] = run(f"m{k}", hand_object_error_mean=0.02 + 0.001 * k)
        fig5[(label, "joint")] = run(f"j{k}", hand_object_error_mean=0.05 + 0.01 * k)
    fig6 = {(c, m): run(f"f{c}{m}", peak_joint_speed=3.0 - m) for c in (False, True) for m in (False, True)}
    fig7 = {(s, fr, sel): run(f"{s}{fr}{sel}", point_error_mean=(0.005 / fr if sel == "spring" else 0.1 + fr))
            for s in ("clap", "box") for fr in FRACTIONS for sel in ("simple", "spring")}
    runs = [*fig4.values(), *fig5.values(), *fig6.values(), *fig7.values()]
    f = _findings(fig4, laps, fig5, fig6, fig7, runs)
    assert not any("control" in k or "median" in k for k in f)  # without the extra Fig. 6 runs, no such rows
    from motionmesh.app.experiments import (CHECK_CONTROL, CHECK_MEDIAN, CHECK_SCALAR_BOX, CHECK_SCALAR_CLAP,
                                              CONTROL_LABEL, MEDIAN_LABEL, SCALAR_FORM)

    extra = [run(f"box constraints {c} manipulability on, {MEDIAN_LABEL}", peak_joint_speed=3.5) for c in ("off", "on")]
    extra += [run(f"box constraints {c} manipulability on, {CONTROL_LABEL}", peak_joint_speed=1.2) for c in ("off", "on")]
    runs += extra
    f = _findings(fig4, laps, fig5, fig6, fig7, runs)
    verdict = {k: v[0] for k, v in f.items()}
    assert not verdict[CHECK_MEDIAN]  # 3.0 -> 3.5
    assert not verdict[CHECK_CONTROL]  # 2.0 vs 1.2
    assert CHECK_SCALAR_CLAP not in f  # without the scalar-form runs, no such rows
    runs += [run(f"clap standing mesh, {SCALAR_FORM}", c_cf_mean=1.5)]
    runs += [run(f"box {label} mesh, {SCALAR_FORM}", hand_object_error_mean=e)
             for label, e in zip(BOX_OFFSETS, (0.02, 0.025, 0.031))]
    verdict = {k: v[0] for k, v in _findings(fig4, laps, fig5, fig6, fig7, runs).items()}
    assert verdict[CHECK_SCALAR_CLAP]  # 1.5 vs the joint baseline's 2.0
    assert not verdict[CHECK_SCALAR_BOX]  # 3.1 cm for the box 5 cm closer
    # ... and each of our checks turns with its numbers
    for r in extra:
        r.metrics["peak_joint_speed"] = 2.5 if MEDIAN_LABEL in r.name else 2.2  # median 2.5 < 3.0; control 2.2 > 2.0
    runs[-4].metrics["c_cf_mean"] = 2.5  # scalar clap: worse than the baseline's 2.0
    runs[-1].metrics["hand_object_error_mean"] = 0.029
    verdict = {k: v[0] for k, v in _findings(fig4, laps, fig5, fig6, fig7, runs).items()}
    assert verdict[CHECK_MEDIAN] and verdict[CHECK_CONTROL] and verdict[CHECK_SCALAR_BOX]
    assert not verdict[CHECK_SCALAR_CLAP]
    assert verdict["clap standing: mesh has lower c_cf than joint"]
    assert not verdict["clap sitting: mesh has lower c_cf than joint"]
    assert verdict["clap sitting: only mesh puts the hands on the lap"]
    assert verdict["box moved: mesh hand-box error stays <= 3 cm"]
    assert verdict["box moved: joint baseline's hand-box error grows with the shift"]
    assert verdict["constraints off: manipulability (eq. 21) lowers the joint-speed peak"]  # 3.0 -> 2.0
    assert verdict["clap, spring: point error falls as the fraction grows"]
    assert not verdict["clap, simple: point error falls as the fraction grows"]  # 0.1 + fr rises with fr
    assert verdict["box: spring at least as good as simple at 10 % and 5 %"]
    assert verdict["no reproduction falls, violates a limit or self-collides"]
    fig7[("box", 0.05, "spring")].metrics["self_collisions_urdf"] = 1
    f = _findings(fig4, laps, fig5, fig6, fig7, runs)
    assert f["no reproduction falls, violates a limit or self-collides"] == (False, "box0.05spring")
    # the physics runs: carried means lifted > 8 cm, put down within 10 cm, never dropped
    from motionmesh.app.experiments import CHECK_PHYSICS, PHYSICS_LABEL

    assert CHECK_PHYSICS not in f  # without the physics runs, no such row
    fig7[("box", 0.05, "spring")].metrics["self_collisions_urdf"] = 0
    task = {"object_lifted_m": 0.14, "object_final_error_m": 0.05, "object_dropped": False}
    physics = [run(f"box {label} mesh, {PHYSICS_LABEL}", task=dict(task)) for label in BOX_OFFSETS]
    runs += physics
    f = _findings(fig4, laps, fig5, fig6, fig7, runs)
    assert f[CHECK_PHYSICS][0] and "10 cm along the table: lifted 14.0 cm, rests 5.0 cm off" in f[CHECK_PHYSICS][1]
    for key, value in (("object_dropped", True), ("object_final_error_m", 0.12), ("object_lifted_m", 0.05)):
        physics[1].metrics["task"] = {**task, key: value}
        assert not _findings(fig4, laps, fig5, fig6, fig7, runs)[CHECK_PHYSICS][0], key
    physics[1].metrics.update(task=dict(task), fell=True)  # a physics run that falls is not clean
    assert _findings(fig4, laps, fig5, fig6, fig7, runs)["no reproduction falls, violates a limit or self-collides"] \
        == (False, f"box 10 cm along the table mesh, {PHYSICS_LABEL}")


def test_findings_tables_keep_our_checks_apart_from_the_papers():
    from motionmesh.app.experiments import CHECK_MEDIAN, _findings_tables

    lines = _findings_tables({"clap standing: mesh has lower c_cf than joint": (True, "1 vs 2"),
                              CHECK_MEDIAN: (False, "2.6 -> 2.9")})
    split = lines.index("Further checks (ours, not the paper's findings):")
    assert lines[2] == "| clap standing: mesh has lower c_cf than joint | yes | 1 vs 2 |"
    assert lines[split + 4] == f"| {CHECK_MEDIAN} | **no** | 2.6 -> 2.9 |"
    assert not any(CHECK_MEDIAN in line for line in lines[:split])
    assert "Further checks" not in "\n".join(_findings_tables({"x": (True, "y")}))


def test_fastest_joint_row_names_the_peak(box_model, mesh_run):
    from dataclasses import replace

    from motionmesh.app.experiments import Run, _fastest_joint_row

    angles = mesh_run.joint_angles.copy()
    k = list(load_robot("hrp4").joint_names).index("R_ELBOW_P")
    angles[100:, k] += 0.05  # a 0.05 rad jump in one 5 ms tick: 10 rad/s at t[100]
    run = Run("box constraints off manipulability off", box_model, mesh_run.settings,
              replace(mesh_run, joint_angles=angles), {})
    cells = [c.strip() for c in _fastest_joint_row(run).strip("|").split("|")]
    assert cells[2] == "R_ELBOW_P" and float(cells[3]) == pytest.approx(mesh_run.times_s[100], abs=0.006)
    assert float(cells[1]) > 9.0


def test_manipulability_scalings():
    from motionmesh.errors import MotionMeshError
    from controller.manipulability import reweight

    w = np.array([1.0, 2.0, 0.0, 4.0])  # edge 2 left out
    d = np.array([0.1, 0.2, 9.0, 0.4])
    np.testing.assert_allclose(reweight(w, d, "none"), w * d)
    np.testing.assert_allclose(reweight(w, d, "median"), w * d / 0.2)  # median over active edges
    np.testing.assert_allclose(reweight(w, d, "scale-only"), w * 0.2)  # same scale, no per-edge D_man
    with pytest.raises(MotionMeshError):
        ReproductionSettings(manipulability=True, manipulability_scaling="max")


def test_hand_box_row_compares_the_two_robots(box_model, mesh_run):
    from motionmesh.app.experiments import Run, _hand_box_row

    from dataclasses import replace

    # Each run's hands put at a known depth in the box (as in the depth test below), so the
    # row shows each run's own depth: -4, +2 and -1 cm.
    names = list(box_model.point_names)
    hands = [names.index("l_hand"), names.index("r_hand")]
    objects = [i for i, k in enumerate(box_model.point_kinds) if k == "object"]
    centre = mesh_run.points[:, objects].mean(axis=1)
    x_axis = mesh_run.points[:, objects[1]] - mesh_run.points[:, objects[0]]
    x_axis /= np.linalg.norm(x_axis, axis=1, keepdims=True)

    def at_depth(depth):
        points = mesh_run.points.copy()
        points[:, hands[0]] = centre + depth * x_axis + [0.0, 0.16, 0.0]
        points[:, hands[1]] = centre + depth * x_axis - [0.0, 0.16, 0.0]
        return replace(mesh_run, points=points)

    runs = [Run(name, box_model, mesh_run.settings, at_depth(depth), {"hand_object_error_mean": e})
            for name, e, depth in (("box as demonstrated mesh", 0.031, -0.04), ("box as demonstrated joint", 0.055, 0.02),
                                   ("JVRC-1 box as demonstrated mesh", 0.017, -0.01))]
    assert _hand_box_row(runs, "as demonstrated") == "| as demonstrated | 3.1 (-4.0) | 5.5 (+2.0) | 1.7 (-1.0) |  |"
    assert _hand_box_row(runs, "moved") == "| moved |  |  |  |  |"


def test_hand_depth_while_carried_is_the_hands_offset_along_the_box_depth(box_model, mesh_run):
    """Hands put at a known depth in the carried box read that depth (negative = nearer the
    robot, along the box's own x, which faces away from the robot)."""
    from dataclasses import replace

    from controller.tasks.environment_collision_task import box_from_corners
    from motionmesh.app.experiments import hand_depth_while_carried

    names = list(box_model.point_names)
    hands = [names.index("l_hand"), names.index("r_hand")]
    objects = [i for i, k in enumerate(box_model.point_kinds) if k == "object"]
    points = mesh_run.points.copy()
    centre = points[:, objects].mean(axis=1)
    x_axis = points[:, objects[1]] - points[:, objects[0]]  # box_c1 - box_c0: the box's +x edge
    x_axis /= np.linalg.norm(x_axis, axis=1, keepdims=True)
    assert np.all(x_axis[:, 0] > 0.9)  # the box's depth axis points away from the robot (+x)
    for depth in (-0.04, 0.02):
        placed = points.copy()
        placed[:, hands[0]] = centre + depth * x_axis + [0.0, 0.16, 0.0]
        placed[:, hands[1]] = centre + depth * x_axis - [0.0, 0.16, 0.0]
        assert hand_depth_while_carried(box_model, replace(mesh_run, points=placed)) == pytest.approx(depth, abs=1e-3)
    assert box_from_corners(points[0, objects]).rotation[0, 0] > 0.9


def test_a_simulated_robot_has_fallen_when_it_sinks_tilts_a_sole_leaves_its_support_or_slides():
    from controller.metrics import sole_tilt_max_deg
    from motionmesh.app.reproduce import fallen

    heights = np.full(10, 0.75)
    assert not fallen(heights, 1.3, 0.05, 0.005)  # standing soles, however deep the bow
    assert fallen(heights * np.linspace(1.0, 0.5, 10), 0.0, 0.05, 0.0)
    assert fallen(heights, 3.5, 0.05, 0.0)  # a sole rocking over its edge
    rocking = np.tile([0.0, np.sin(np.radians(0.3)), np.cos(np.radians(0.3))], (10, 2, 1))  # HRP-4's stance
    assert sole_tilt_max_deg(rocking) == pytest.approx(0.0, abs=1e-6)  # how they stood is no tilt
    rocking[-1, 1] = [np.sin(np.radians(4.0)), 0.0, np.cos(np.radians(4.0))]
    assert sole_tilt_max_deg(rocking) == pytest.approx(4.0, abs=0.05)
    assert fallen(heights, 0.0, -0.001, 0.0)
    assert fallen(heights, 0.0, 0.05, 0.021)
    assert not fallen(heights, 0.0, None, 0.0)  # no support polygon (sitting): not judged


def test_an_experiment_runs_the_box_on_the_simulated_robot(box_model):
    """The report's physics runs go through the robot bridge's backend (a run without one is refused)."""
    from motionmesh.app.experiments import PHYSICS_LABEL, Experiments

    run = Experiments({"box": box_model}).run(f"box as demonstrated mesh, {PHYSICS_LABEL}", "box", physics=True)
    task = run.metrics["task"]
    assert task["object_lifted_m"] > 0.08 and task["object_dropped"] is False and run.metrics["fell"] is False


def test_the_report_header_states_the_settings_it_ran_with():
    """Every setting in the header is a number from the code (no unformatted placeholder)."""
    from controller.settings import IKSettings
    from motionmesh.app.experiments import report_header

    header = "\n".join(report_header(5, 0))
    ik = IKSettings()
    assert "{" not in header and "}" not in header
    assert f"K_cf = {ik.k_cf}," in header and f"K_theta = {ik.k_theta} " in header
    assert "5 ms steps, 100 solver iterations, friction anchors on the soles" in header


def test_the_report_names_what_moved_field_by_field():
    """A nested metric (the physics runs' ``task``) moves by its fields, each against the 2 %
    tolerance; flags and runs that came or went are named too."""
    from motionmesh.app.experiments import metric_changes

    before = {"box": {"fell": False, "peak_joint_speed": 3.0, "task": {"object_lifted_m": 0.150, "object_final_error_m": 0.020,
                                                                       "object_dropped": False}},
              "gone": {"fell": False}}
    after = {"box": {"fell": True, "peak_joint_speed": 3.01, "task": {"object_lifted_m": 0.151, "object_final_error_m": 0.018,
                                                                      "object_dropped": False}},
             "new": {"fell": False}}
    assert metric_changes(before, after) == [("box", "fell", False, True),
                                             ("box", "task.object_final_error_m", 0.020, 0.018),
                                             ("gone", "(run)", "present", "absent"), ("new", "(run)", "absent", "present")]


def test_clapping_hands_do_not_meet_through_a_capsule_pair_the_closest_one_hid(tmp_path):
    """The clap joint baseline learned from seed 1's demonstrations: when the hand-hand body pair
    had one row, following its closest capsule pair (3.72 mm), the runner-up (3.96 mm, no row of
    its own) closed to -0.03 mm in one tick. Each contact body pair of several capsule pairs now
    also bounds its second closest."""
    from learning.pipeline import learn

    files = generate_demonstrations("clap", tmp_path, count=5, seed=1)
    model = learn(files, "clap", "hrp4", load_learn_settings())
    out = metrics(model, reproduce(model, ReproductionSettings(method="joint")))
    assert out["self_collisions"] == 0 and out["self_collisions_urdf"] == 0
