"""The learning job end to end: files -> import -> retarget -> distance mesh -> HMM/GMR -> model."""

from pathlib import Path

import numpy as np
import pybullet_data
import pytest

from learning import pipeline
from learning.demonstration import LEARNING_RATE_HZ
from learning.demos.generate import generate_demonstrations
from learning.demos.loader import load_demonstration
from learning.retarget import Retargeter
from learning.settings import load_learn_settings
from motionmesh.config import load_scenario
from motionmesh.errors import DemonstrationError
from motionmesh.model_artifact import load_model
from motionmesh.robots.registry import load_robot

MOTIONS = Path(pybullet_data.getDataPath()) / "data" / "motions"
HUMAN_CLIPS = sorted(p for p in MOTIONS.glob("humanoid3d_*.txt"))


@pytest.fixture(scope="module")
def box_files(tmp_path_factory):
    return generate_demonstrations("box", tmp_path_factory.mktemp("box"), count=5, seed=0)


@pytest.fixture(scope="module")
def box_model(box_files, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "box.mmm"
    pipeline.learn_to_file(out, box_files, "box", "hrp4", load_learn_settings())
    return load_model(out)


def test_box_model_has_the_papers_mesh(box_model):
    assert box_model.n_points == 32
    assert box_model.n_edges == 496
    assert sum(k == "object" for k in box_model.point_kinds) == 8
    assert box_model.robot == "hrp4" and box_model.scenario == "box"
    used = ~box_model.edge_fixed
    assert np.all(np.isfinite(box_model.variance)) and np.all(box_model.variance > 0)
    assert np.all(box_model.weights[:, used] > 0)
    assert np.all(box_model.weights[:, box_model.edge_fixed] == 0)
    # the 28 corner-corner edges of the rigid box are left out, link-object edges never are
    names = box_model.point_names
    kinds = np.array(box_model.point_kinds)
    obj_obj = (kinds[box_model.edges[:, 0]] == "object") & (kinds[box_model.edges[:, 1]] == "object")
    link_obj = (kinds[box_model.edges[:, 0]] == "object") ^ (kinds[box_model.edges[:, 1]] == "object")
    assert obj_obj.sum() == 28 and np.all(box_model.edge_fixed[obj_obj])
    assert not np.any(box_model.edge_fixed[link_obj])
    assert "r_hand" in names and "box_c0" in names
    assert box_model.joint_baseline is not None
    assert box_model.joint_baseline.prototype.shape == (box_model.n_frames, 34)


def _demo_meshes(files, scenario_name, n_frames):
    """Each demonstration's distance mesh on the model's (normalised) time axis."""
    scenario = load_scenario(scenario_name)
    retargeter = Retargeter(load_robot("hrp4"))
    out = []
    for path in files:
        demo = load_demonstration(path).resampled(LEARNING_RATE_HZ)
        mesh = pipeline.mesh_sequence(retargeter.retarget(demo), scenario, demo.object_point_names)
        src = np.linspace(0, 1, len(mesh))
        dst = np.linspace(0, 1, n_frames)
        out.append(np.stack([np.interp(dst, src, mesh[:, e]) for e in range(mesh.shape[1])], axis=1))
    return np.stack(out)


def test_prototype_lies_within_the_demonstrations_spread(box_model, box_files):
    demos = _demo_meshes(box_files, "box", box_model.n_frames)
    used = ~box_model.edge_fixed
    low, high = demos.min(axis=0)[:, used], demos.max(axis=0)[:, used]
    proto = box_model.prototype[:, used]
    margin = 0.01  # m: time alignment by the HMM differs from plain time normalisation
    inside = (proto >= low - margin) & (proto <= high + margin)
    assert inside.mean() > 0.97, f"only {inside.mean():.1%} of prototype samples within the demonstrations"
    # and it is close to their mean, not merely inside a wide band
    assert np.median(np.abs(proto - demos.mean(axis=0)[:, used])) < 0.01
    # link-object distances of the hands get small at the grasp: the prototype keeps that
    names = box_model.point_names
    hand_box = [e for e, (i, j) in enumerate(box_model.edges) if names[i] == "r_hand" and names[j].startswith("box_")]
    assert box_model.prototype[:, hand_box].min() < 0.2


def test_variance_is_smallest_where_the_task_is_strict(box_model):
    """Hand-box distances while holding vary less than the free elbow-to-box ones (eq. 2 semantics)."""
    names = box_model.point_names
    edges = box_model.edges
    mid = slice(box_model.n_frames * 2 // 5, box_model.n_frames * 3 // 5)

    def var(a, b_prefix):
        idx = [e for e, (i, j) in enumerate(edges) if names[i] == a and names[j].startswith(b_prefix)]
        return float(np.median(box_model.variance[mid][:, idx]))

    assert var("r_hand", "box_") < var("r_elbow", "box_")


def test_clap_model_from_fewer_demonstrations(tmp_path):
    files = generate_demonstrations("clap", tmp_path, count=3, seed=4)
    model = pipeline.learn(files, "clap", "hrp4", load_learn_settings(n_states=8))
    assert model.n_points == 21 and model.n_edges == 210
    assert model.hmm.n_states == 8
    used = ~model.edge_fixed
    assert np.all(model.weights[:, used] > 0)
    demos = _demo_meshes(files, "clap", model.n_frames)
    proto = model.prototype[:, used]
    inside = (proto >= demos.min(axis=0)[:, used] - 0.01) & (proto <= demos.max(axis=0)[:, used] + 0.01)
    assert inside.mean() > 0.95
    assert model.times_s[-1] <= model.hmm.duration_s + 1e-9


def test_single_demonstration_learns_with_a_warning(tmp_path):
    files = generate_demonstrations("clap", tmp_path, count=1, seed=1)
    with pytest.warns(UserWarning, match="one demonstration"):
        model = pipeline.learn(files, "clap", "hrp4", load_learn_settings())
    assert np.all(model.variance > 0)
    # with one repetition the prototype is that repetition's mesh, smoothed by the HMM
    demo = _demo_meshes(files, "clap", model.n_frames)[0]
    used = ~model.edge_fixed
    assert np.median(np.abs(model.prototype[:, used] - demo[:, used])) < 0.01


def test_demonstrations_of_another_task_are_rejected(tmp_path, box_files):
    clap = generate_demonstrations("clap", tmp_path, count=1, seed=0)
    with pytest.raises(DemonstrationError, match="not a 'box' demonstration"):
        pipeline.learn(clap + box_files[:1], "box", "hrp4", load_learn_settings())
    with pytest.raises(DemonstrationError, match="not a 'clap' demonstration"):
        pipeline.learn(box_files[:1], "clap", "hrp4", load_learn_settings())


def test_every_deepmimic_clip_retargets_within_joint_limits():
    robot = load_robot("hrp4")
    retargeter = Retargeter(robot)
    assert len(HUMAN_CLIPS) >= 10
    for clip in HUMAN_CLIPS:
        demo = load_demonstration(clip).resampled(LEARNING_RATE_HZ)
        result = retargeter.retarget(demo)
        assert np.all(result.joint_angles >= robot.lower), clip.name
        assert np.all(result.joint_angles <= robot.upper), clip.name
        assert np.all(np.isfinite(result.robot_points)), clip.name


def test_deepmimic_clips_learn(tmp_path):
    clips = [MOTIONS / f"humanoid3d_{name}.txt" for name in ("walk", "run", "punch", "kick")]
    out = tmp_path / "dm.mmm"
    pipeline.learn_to_file(out, clips, "clap", "hrp4", load_learn_settings())
    model = load_model(out)
    assert model.n_edges == 210
    assert np.all(np.isfinite(model.prototype)) and np.all(model.variance > 0)
    assert [d["format"] for d in model.metadata["demonstrations"]] == ["deepmimic"] * 4
    # real human motion on a 1.5 m robot: distances between touching and a body's length apart,
    # the motion as long as the clips are on average, the feet moving apart and together (walk,
    # run and kick) by far more than the hands' fixed links
    rows = model.metadata["demonstrations"]
    mean_s = np.mean([(row["frames"] - 1) / row["rate_hz"] for row in rows])
    assert abs(model.n_frames / model.rate_hz - mean_s) < 0.05, (model.n_frames, mean_s)
    assert 0.0 < model.prototype.min() and model.prototype.max() < 1.6

    def swing(a, b):
        i, j = sorted((model.point_names.index(a), model.point_names.index(b)))
        k = np.flatnonzero((model.edges[:, 0] == i) & (model.edges[:, 1] == j))[0]
        return np.ptp(model.prototype[:, k])

    assert swing("l_ankle", "r_ankle") > 0.2 and swing("l_wrist", "l_hand") < 0.01
