"""The motionmesh command line: the four commands, their JSON, and bad input (one line, exit 2)."""

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import pybullet_data
import pytest

from motionmesh.app.cli import main
from tests.golden import GOLDEN_V1, golden_v1_summary

MOTIONS = Path(pybullet_data.getDataPath()) / "data" / "motions"
DATA = Path(__file__).parent / "data"


def run(*args):
    """The real console entry point in a subprocess: exit code, stdout, stderr."""
    proc = subprocess.run([sys.executable, "-m", "motionmesh.app.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=300, env={**os.environ, "MOTIONMESH_DEBUG": ""})
    return proc.returncode, proc.stdout, proc.stderr


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    assert main(["demos", "generate", "--scenario", "box", "--count", "2", "--seed", "3", "--out", str(out),
                 "--quiet"]) == 0
    return out


def test_generate_info_learn_model_info(demos, tmp_path, capsys):
    assert sorted(p.name for p in demos.iterdir()) == ["box_001.bvh", "box_001.trc", "box_002.bvh", "box_002.trc"]
    capsys.readouterr()
    assert main(["demos", "info", str(demos), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 2
    for row in rows:
        assert {"path", "frames", "rate_hz", "duration_s", "keypoints", "subject_height_m"} <= set(row)
        assert row["rate_hz"] == 200.0
        assert row["frames"] > 500
        assert row["duration_s"] == pytest.approx((row["frames"] - 1) / 200.0)
        assert row["subject_height_m"] == pytest.approx(1.75, abs=0.03)
        assert row["object_points"] == 8

    model = tmp_path / "box.mmm"
    assert main(["learn", "--demos", str(demos), "--scenario", "box", "--robot", "hrp4", "--out", str(model),
                 "--states", "6", "--quiet"]) == 0
    assert "496 edges" in capsys.readouterr().out
    assert main(["model", "info", str(model), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["schema_version"] == 1 and info["robot"] == "hrp4" and info["scenario"] == "box"
    assert (info["n_points"], info["n_edges"], info["n_states"]) == (32, 496, 6)
    assert info["n_frames"] > 500
    assert 0 < info["variance_min"] <= info["variance_max"]
    assert 0 < info["weight_min"] <= info["weight_max"]


def test_asf_amc_pair_counts_as_one_demonstration(capsys):
    assert main(["demos", "info", str(DATA / "cmu_pose.asf"), str(DATA / "cmu_pose.amc"), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 1
    assert rows[0]["rate_hz"] == 120.0


def test_deepmimic_info_reads_the_clip_as_it_is(capsys):
    assert main(["demos", "info", str(MOTIONS / "humanoid3d_walk.txt"), "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["frames"] == 39 and row["rate_hz"] == pytest.approx(30.0, abs=0.5)


def test_help_explains_every_command():
    code, out, _ = run("--help")
    assert code == 0 and "learn" in out and "demos" in out and "model" in out
    code, out, _ = run("learn", "--help")
    assert code == 0 and "--states" in out and "HMM" in out


def _assert_one_line_error(code, out, err, *fragments):
    assert code == 2, err
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


@pytest.mark.parametrize("make_input, fragments", [
    (lambda d: d / "missing.bvh", ("no such file",)),
    (lambda d: _write(d / "garbage.bvh", b"\x00\xff\x13 definitely not mocap"), ("garbage.bvh",)),
    (lambda d: _write(d / "empty.bvh", b""), ("empty.bvh",)),
    (lambda d: _write(d / "cut.bvh", (DATA / "pose_cm_yup.bvh").read_bytes()[:-40]), ("cut.bvh",)),
    (lambda d: DATA / "unmappable.bvh", ("name-map",)),
])
def test_bad_demonstrations_give_one_line_and_no_model(tmp_path, make_input, fragments):
    path = make_input(tmp_path)
    model = tmp_path / "out.mmm"
    code, out, err = run("learn", "--demos", path, "--scenario", "clap", "--robot", "hrp4", "--out", model)
    _assert_one_line_error(code, out, err, *fragments)
    assert not model.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("out.mmm")]


def test_unknown_robot_and_scenario(tmp_path):
    code, out, err = run("learn", "--demos", tmp_path, "--scenario", "box", "--robot", "asimo", "--out", tmp_path / "m")
    _assert_one_line_error(code, out, err, "asimo")
    code, out, err = run("demos", "generate", "--scenario", "dance", "--out", tmp_path)
    _assert_one_line_error(code, out, err, "dance")


def test_demonstrations_of_different_tasks(demos, tmp_path):
    main(["demos", "generate", "--scenario", "clap", "--count", "1", "--out", str(tmp_path), "--quiet"])
    model = tmp_path / "mixed.mmm"
    code, out, err = run("learn", "--demos", demos, tmp_path / "clap_001.bvh", "--scenario", "box", "--out", model)
    _assert_one_line_error(code, out, err, "clap_001.bvh", "not a 'box' demonstration")
    assert not model.exists()


def test_model_info_of_the_golden_file(capsys):
    expected = {**golden_v1_summary(), "signed_by": "none"}  # no .sig beside it
    assert main(["model", "info", str(GOLDEN_V1), "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out) == expected and err == ""
    assert main(["model", "info", str(GOLDEN_V1)]) == 0
    out, err = capsys.readouterr()
    assert [line.split() for line in out.splitlines()] == [[k, str(v)] for k, v in expected.items()]
    assert err == ""


def _golden_with(version=None, flip=None, keep=None) -> bytes:
    data = bytearray(GOLDEN_V1.read_bytes())
    if version is not None:
        struct.pack_into("<H", data, 8, version)
    if flip is not None:
        data[flip] ^= 0x01
    return bytes(data if keep is None else data[:keep])


# (make the file in tmp_path, the message after "motionmesh: error: <path>: "). The golden file
# is 2171 bytes: 18 + 1230 (header) + 891 (payload) + 32 (sha256).
@pytest.mark.parametrize("make_input, reason", [
    (lambda d: _write(d / "m.mmm", _golden_with(keep=2170)),
     "truncated model file: expected 2171 bytes, file has 2170"),
    (lambda d: _write(d / "m.mmm", _golden_with(keep=17)), "truncated model file (17 bytes)"),
    (lambda d: _write(d / "m.mmm", _golden_with(flip=1500)),
     "checksum mismatch: the model file is corrupted or was modified"),
    (lambda d: _write(d / "m.mmm", b"PK\x03\x04 not a model at all"), "not a motionmesh model file (bad magic)"),
    (lambda d: _write(d / "m.mmm", b""), "empty file, not a motionmesh model"),
    (lambda d: _write(d / "m.mmm", _golden_with(version=7)), "unsupported model schema version 7 (supported: 1)"),
    (lambda d: d / "m.mmm", "model file not found"),
    (lambda d: _mkdir(d / "m.mmm"), "is a directory, not a model file"),
], ids=["truncated", "truncated-prefix", "tampered", "garbage", "empty", "version", "missing", "directory"])
def test_bad_model_files(tmp_path, make_input, reason):
    model = make_input(tmp_path)
    code, out, err = run("model", "info", model)
    _assert_one_line_error(code, out, err)
    assert out == ""
    # The whole line: the path, then the reason (a reason dropped or reworded shows here, and
    # no word of pytest's tmp path can stand in for it).
    assert err.strip() == f"motionmesh: error: {model}: {reason}"


def _mkdir(path: Path) -> Path:
    path.mkdir()
    return path


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_model_plot_draws_the_models_curves(tmp_path, monkeypatch):
    """`model plot` of the golden model: edge 0 is fixed (not drawn), edges 1 and 2 are in the
    cost with mean weights 2/3 and 13/12, so the left panel draws edge 2 (most weighted) then
    edge 1, each prototype with a +-2 sigma band; the right panel is log10 W of edges 2, 1."""
    from motionmesh import plots
    from motionmesh.model_artifact import load_model

    figures = []
    save = plots._save
    monkeypatch.setattr(plots, "_save", lambda fig, out, plt: (figures.append(fig), save(fig, out, plt))[1])
    png = tmp_path / "m.png"
    assert main(["model", "plot", str(GOLDEN_V1), "--out", str(png)]) == 0
    model = load_model(GOLDEN_V1)
    left, right = figures[0].axes[:2]
    lines = left.get_lines()
    assert [line.get_label() for line in lines] == ["hand_r-box_c0 (w~1.1)", "hand_l-box_c0 (w~0.67)"]
    for line, e in zip(lines, (2, 1)):
        np.testing.assert_allclose(line.get_xdata(), model.times_s)
        np.testing.assert_allclose(line.get_ydata(), model.prototype[:, e])
    for band, e in zip(left.collections, (2, 1)):
        sigma = np.sqrt(model.variance[:, e])
        ys = band.get_paths()[0].vertices[:, 1]
        assert np.isclose(ys.min(), (model.prototype[:, e] - 2 * sigma).min())
        assert np.isclose(ys.max(), (model.prototype[:, e] + 2 * sigma).max())
    np.testing.assert_allclose(right.get_images()[0].get_array(), np.log10(model.weights[:, [2, 1]].T))
    assert "2 edges in the cost, 1 fixed" in right.get_title()
    image = matplotlib.image.imread(png)
    assert image.shape[:2] == (round(5.5 * 110), 14 * 110)  # the figure's 14 x 5.5 in at 110 dpi


def test_bench_rejects_arguments_it_does_not_take_and_explains_itself():
    code, out, err = run("bench", "no-such-benchmark")
    assert code == 2 and "unrecognized arguments: no-such-benchmark" in err and "Traceback" not in err
    code, out, err = run("bench", "--help")
    assert code == 0 and "--quick" in out and "--out FILE.json" in out and "pink" in out


def test_output_paths_that_cannot_be_written(demos, tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    code, out, err = run("demos", "info", tmp_path / "empty_dir_does_not_exist")
    _assert_one_line_error(code, out, err, "empty_dir_does_not_exist")
    (tmp_path / "empty").mkdir()
    code, out, err = run("demos", "info", tmp_path / "empty")
    _assert_one_line_error(code, out, err, "no demonstration files")
    code, out, err = run("experiments", "--out", a_file)
    _assert_one_line_error(code, out, err, "not a folder")
    code, out, err = run("demos", "generate", "--scenario", "clap", "--count", "1", "--out", a_file / "sub")
    _assert_one_line_error(code, out, err)
