"""``motionmesh model view`` (a model as a rerun recording) and ``motionmesh view``, read back
with rerun's own reader."""

import os
import subprocess
import sys

import numpy as np
import pytest

from motionmesh.app.model_view import edge_index, heaviest_edges, write_model_recording
from motionmesh.errors import MotionMeshError
from motionmesh.model_artifact import save_model
from tests.test_recording import blueprint_view_names, read_recording


@pytest.fixture(scope="module")
def model_view(box_model, tmp_path_factory):
    out = tmp_path_factory.mktemp("view") / "model.rrd"
    result = write_model_recording(box_model, out, ["r_hand:box_c3", "box_c0:l_hand"])
    return out, result, read_recording(out)


def test_the_prototype_mesh_is_drawn_at_20_hz_on_points_whose_distances_are_the_prototype(box_model, model_view):
    out, result, data = model_view
    frames = list(range(0, box_model.n_frames, 10))
    assert result["frames"] == len(frames)
    strips = data["/mesh/edges"]["LineStrips3D:strips"]
    assert len(strips) == len(frames) and all(len(s) == box_model.n_edges for s in strips)
    times = [t.total_seconds() for t in data["/mesh/edges"]["model_time"]]
    np.testing.assert_allclose(times, box_model.times_s[frames])
    # the points honour the distances: each drawn edge is about as long as d^_t says, and the
    # object's points sit on the model's object trajectory
    k = len(frames) // 2
    segments = np.asarray(strips[k], dtype=float)
    lengths = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1)
    misfit = lengths - box_model.prototype[frames[k]]
    assert np.sqrt(np.mean(misfit**2)) < 0.03 and np.abs(misfit).max() < 0.1
    points = np.asarray(data["/mesh/points"]["Points3D:positions"][k], dtype=float)
    objects = [i for i, kind in enumerate(box_model.point_kinds) if kind == "object"]
    assert np.linalg.norm(points[objects] - box_model.object_trajectory[frames[k]], axis=1).max() < 0.05
    assert data["/mesh/points"]["Points3D:labels"][k] == box_model.point_names


def test_the_named_edges_series_are_the_models_own_columns(box_model, model_view):
    _, result, data = model_view
    assert result["edges"] == ["r_hand:box_c3", "l_hand:box_c0"]  # named as the model orders them
    k = edge_index(box_model, "r_hand:box_c3")
    for series, values in (("weight", box_model.weights[:, k]), ("variance", box_model.variance[:, k]),
                           ("prototype", box_model.prototype[:, k])):
        column = np.asarray(data[f"/edges/{series}/r_hand-box_c3"]["Scalars:scalars"], dtype=float).ravel()
        np.testing.assert_array_equal(column, values)
    assert "/edges/weight/l_hand-box_c0" in data and not any(e.startswith("/edges/weight/l_toe") for e in data)
    assert {"weight W_t (eq. 4)", "variance S_t (eq. 2), m^2", "prototype d^_t, m"} <= set(blueprint_view_names(
        model_view[0]))


def test_without_names_the_heaviest_edges_are_plotted(box_model, tmp_path):
    result = write_model_recording(box_model, tmp_path / "m.rrd", rate_hz=5.0)
    heaviest = heaviest_edges(box_model)
    free = ~np.asarray(box_model.edge_fixed, dtype=bool)
    mean = box_model.weights.mean(axis=0)
    assert len(heaviest) == 5 and mean[heaviest].min() >= np.sort(mean[free])[-5]
    assert result["frames"] == len(range(0, box_model.n_frames, 40))


def cli(*args):
    proc = subprocess.run([sys.executable, "-m", "motionmesh", *map(str, args)], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "MOTIONMESH_DEBUG": "", "DISPLAY": "", "WAYLAND_DISPLAY": ""})
    return proc.returncode, proc.stdout, proc.stderr


def test_bad_input_is_one_line_and_no_file(box_model, tmp_path):
    model = save_model(box_model, tmp_path / "box.mmm")
    for args, words in (([model, "--out", tmp_path / "a.rrd", "--edge", "r_hand:nose"], "nose not among"),
                        ([model, "--out", tmp_path / "a.rrd", "--edge", "r_hand"], "give two of the model's points"),
                        ([model, "--out", tmp_path / "a.rrd", "--rate", "0"], "--rate must be within"),
                        ([model, "--out", tmp_path / "a.png"], "ends in .rrd"),
                        ([tmp_path / "none.mmm", "--out", tmp_path / "a.rrd"], "none.mmm")):
        code, out, err = cli("model", "view", *args, "--quiet")
        lines = [line for line in err.splitlines() if line.strip() and "pybullet build time" not in line]
        assert code == 2 and len(lines) == 1 and words in lines[0] and "Traceback" not in err, (args, err)
    assert not list(tmp_path.glob("a.*"))
    with pytest.raises(MotionMeshError, match="not an edge"):
        edge_index(box_model, "r_hand:r_hand")


def test_view_refuses_what_it_cannot_open_in_one_line(tmp_path, model_view):
    (tmp_path / "notes.rrd").write_text("not a recording")
    for path, words in ((tmp_path / "missing.rrd", "no such file"), (tmp_path / "notes.rrd", "not a rerun recording"),
                        (model_view[0], "no display here")):
        code, _, err = cli("view", path)
        assert code == 2 and words in err and len(err.strip().splitlines()) == 1, err
