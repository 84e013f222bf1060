"""The model artifact (motionmesh.model_artifact) and the eq.-4 weighting (learning.weighting)."""

from __future__ import annotations

import ast
import datetime
import hashlib
import json
import os
import re
import struct
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from learning.weighting import precision_to_weight
from motionmesh import model_artifact as ma
from motionmesh.errors import ModelFileError, MotionMeshError
from motionmesh.model_artifact import (
    MAGIC,
    SCHEMA_VERSION,
    HMMParams,
    JointBaseline,
    MeshModel,
    artifact_id,
    load_model,
    save_model,
    training_metadata,
)
from tests import model_file_reader
from tests.golden import golden_v1_summary
from tests.model_file_reader import read_model_file


def error_after(source, reason: str) -> str:
    """A ``match=`` pattern for the message ``"<source>: <reason>"`` (``reason`` a regex).

    Anchored at the start and after the source, so a word in the file's path can never
    satisfy it (conftest's tmp_path no longer holds the test's name; this holds for any path).
    """
    return rf"\A{re.escape(f'{source}: ')}{reason}"


def _hmm(rng, k: int, d: int, duration: float = 2.0) -> HMMParams:
    trans = np.zeros((k, k))
    idx = np.arange(k - 1)
    trans[idx, idx] = 0.9
    trans[idx, idx + 1] = 0.1
    trans[-1, -1] = 1.0
    return HMMParams(
        startprob=np.eye(k)[0],
        transmat=trans,
        means=rng.uniform(0.1, 1.5, (k, d)),
        covars=rng.uniform(1e-6, 1e-2, (k, d)),
        time_means=np.linspace(0.0, duration, k),
        time_vars=rng.uniform(0.01, 0.05, k),
        cross_covars=rng.normal(scale=1e-4, size=(k, d)),
        weights=np.full(k, 1.0 / k),
        time_base="normalized",
        duration_s=duration,
    )


def make_model(seed: int = 0, n_points: int = 6, frames: int = 40, k: int = 4, joints: bool = True) -> MeshModel:
    rng = np.random.default_rng(seed)
    i, j = np.triu_indices(n_points, k=1)
    edges = np.column_stack([i, j])
    e = len(edges)
    fixed = np.zeros(e, dtype=bool)
    fixed[[0, min(3, e - 1)]] = True
    variance = rng.uniform(1e-6, 1e-2, (frames, e))
    weights = precision_to_weight(variance, mask=fixed)
    joint = None
    if joints:
        names = [f"J{n}" for n in range(5)]
        joint = JointBaseline(
            joint_names=names,
            prototype=rng.normal(size=(frames, 5)),
            variance=rng.uniform(1e-4, 1e-2, (frames, 5)),
            hmm=_hmm(rng, 3, 5),
        )
    return MeshModel(
        robot="hrp4",
        scenario="box",
        point_names=[f"p{n}" for n in range(n_points - 2)] + ["box_c0", "box_c1"],
        point_kinds=["robot"] * (n_points - 2) + ["object"] * 2,
        edges=edges,
        edge_fixed=fixed,
        rate_hz=200.0,
        times_s=np.arange(frames) / 200.0,
        prototype=rng.uniform(0.05, 2.0, (frames, e)),
        variance=variance,
        weights=weights,
        hmm=_hmm(rng, k, e),
        joint_baseline=joint,
        object_trajectory=rng.normal(size=(frames, 2, 3)) if joints else None,
        mean_points=rng.normal(size=(n_points, 3)) if joints else None,
        metadata=training_metadata(
            ["demos/box_1.bvh", "demos/box_2.bvh"], [812, 790], seeds={"hmm": 0},
            settings={"n_states": k, "exponent": 0.5}, note="ünïcode ok",
            created=datetime.datetime(2026, 1, 2, 3, 4, 5, tzinfo=datetime.timezone.utc),
        ),
    )


def _arrays(m: MeshModel) -> dict[str, np.ndarray]:
    return dict(m._arrays())


def _assert_same(a: MeshModel, b: MeshModel) -> None:
    aa, bb = _arrays(a), _arrays(b)
    assert aa.keys() == bb.keys()
    for name in aa:
        assert aa[name].dtype == bb[name].dtype, name
        assert aa[name].shape == bb[name].shape, name
        assert aa[name].tobytes() == bb[name].tobytes(), name  # bitwise
    for attr in ("robot", "scenario", "point_names", "point_kinds", "rate_hz", "metadata", "schema_version"):
        assert getattr(a, attr) == getattr(b, attr), attr
    assert a.hmm.time_base == b.hmm.time_base and a.hmm.duration_s == b.hmm.duration_s
    if a.joint_baseline is None:
        assert b.joint_baseline is None
    else:
        assert a.joint_baseline.joint_names == b.joint_baseline.joint_names


# ---------------------------------------------------------------------- golden files
# One golden file per schema version, in tests/data/golden/model_v<N>.mmm, each the encoding
# of a small model whose every value is hand-chosen below (exact binary fractions, so they
# compare with ==). The files are written once and committed; to create a missing one:
#
#     MOTIONMESH_WRITE_GOLDEN=1 .venv/bin/python -m pytest -q tests/test_model_artifact.py -k golden
#
# That only writes golden files that do not exist yet: a committed one is never rewritten
# (a released format must keep loading byte for byte). A later schema version N adds
# GOLDEN_V<N>_* tables, an entry in GOLDEN and data/golden/model_v<N>.mmm, and keeps the
# version-1 entry: every test below is parametrized over GOLDEN, so version-1 files go on
# being loaded (and read by the independent reader) by the newer code. (If the encoder
# stops writing version 1, only test_golden_file_is_exactly_our_encoding skips it.)
GOLDEN_DIR = Path(__file__).parent / "data" / "golden"

# Schema version 1: 3 points (2 robot, 1 object), 3 edges (edge 0 fixed), 3 frames at 4 Hz,
# a 2-state mesh HMM, a 2-joint baseline with a 2-state HMM, an object trajectory.
# name -> (dtype, values), in the payload order the module docstring gives.
GOLDEN_V1_ARRAYS = {
    "edges": ("<i8", [[0, 1], [0, 2], [1, 2]]),
    "edge_fixed": ("|b1", [True, False, False]),
    "times_s": ("<f8", [0.0, 0.25, 0.5]),
    "prototype": ("<f8", [[0.5, 0.75, 1.0], [0.5, 0.625, 0.875], [0.5, 0.5, 0.75]]),
    "variance": ("<f8", [[0.5, 0.125, 0.0625], [0.00390625, 0.0625, 0.03125], [0.5, 0.125, 0.25]]),
    "weights": ("<f8", [[0.0, 0.5, 1.0], [0.0, 1.0, 2.0], [0.0, 0.5, 0.25]]),
    "hmm.startprob": ("<f8", [1.0, 0.0]),
    "hmm.transmat": ("<f8", [[0.75, 0.25], [0.0, 1.0]]),
    "hmm.means": ("<f8", [[0.5, 0.75, 1.0], [0.5, 0.5, 0.75]]),
    "hmm.covars": ("<f8", [[0.25, 0.125, 0.0625], [0.25, 0.0625, 0.125]]),
    "hmm.time_means": ("<f8", [0.125, 0.375]),
    "hmm.time_vars": ("<f8", [0.015625, 0.03125]),
    "hmm.cross_covars": ("<f8", [[0.0, -0.0625, -0.03125], [0.0, -0.015625, 0.0078125]]),
    "hmm.weights": ("<f8", [0.625, 0.375]),
    "joint.prototype": ("<f8", [[0.5, -0.5], [1.0, -1.0], [1.5, -1.5]]),
    "joint.variance": ("<f8", [[0.0625, 0.0625], [0.125, 0.125], [0.0625, 0.25]]),
    "joint.hmm.startprob": ("<f8", [1.0, 0.0]),
    "joint.hmm.transmat": ("<f8", [[0.5, 0.5], [0.0, 1.0]]),
    "joint.hmm.means": ("<f8", [[0.75, -0.75], [1.25, -1.25]]),
    "joint.hmm.covars": ("<f8", [[0.125, 0.125], [0.0625, 0.25]]),
    "joint.hmm.time_means": ("<f8", [0.0625, 0.4375]),
    "joint.hmm.time_vars": ("<f8", [0.0078125, 0.046875]),
    "joint.hmm.cross_covars": ("<f8", [[0.03125, -0.03125], [0.015625, -0.015625]]),
    "joint.hmm.weights": ("<f8", [0.4375, 0.5625]),
    "object_trajectory": ("<f8", [[[0.5, 0.0, 0.75]], [[0.5, 0.125, 0.75]], [[0.5, 0.25, 0.75]]]),
}
# Everything in the JSON header but "arrays" (which the test derives from the table above).
GOLDEN_V1_HEADER = {
    "format": "motionmesh-model",
    "robot": "hrp4",
    "scenario": "box",
    "point_names": ["hand_l", "hand_r", "box_c0"],
    "point_kinds": ["robot", "robot", "object"],
    "rate_hz": 4.0,
    "hmm": {"time_base": "normalized", "duration_s": 0.5},
    "joint_baseline": {"joint_names": ["elbow_l", "elbow_r"], "hmm": {"time_base": "absolute", "duration_s": 0.5}},
    "metadata": {
        "demonstrations": [{"path": "demos/box_1.bvh", "frames": 3}, {"path": "demos/box_2.bvh", "frames": 3}],
        "note": "golden model, schema v1: ünïcode stays UTF-8",
    },
}
# Payload bytes by hand: 6 int64 edges (48) + 3 bools (3) + 3 times (24) + 3 x 9 mesh values
# (216) + mesh HMM 2+4+6+6+2+2+6+2 = 30 doubles (240) + joint 2 x 6 (96) + joint HMM
# 2+4+4+4+2+2+4+2 = 24 doubles (192) + object 9 doubles (72) = 891.
GOLDEN_V1_PAYLOAD = 48 + 3 + 24 + 216 + 240 + 96 + 192 + 72
GOLDEN_V1_HEADER_LENGTH = 1230  # the JSON header's bytes (file: 18 + 1230 + 891 + 32 = 2171 bytes)
GOLDEN_V1_SHA256 = "ffc2c6d8e4eaff01798158211def092682c97f125d33e33a8e56a7046344f670"  # of the whole file


def _golden_hmm(arrays: dict, prefix: str, meta: dict) -> HMMParams:
    return HMMParams(**{n: np.array(arrays[prefix + n][1]) for n in ma._HMM_ARRAYS}, **meta)


def golden_model_v1() -> MeshModel:
    a, h = GOLDEN_V1_ARRAYS, GOLDEN_V1_HEADER
    jb = h["joint_baseline"]
    return MeshModel(
        robot=h["robot"],
        scenario=h["scenario"],
        point_names=h["point_names"],
        point_kinds=h["point_kinds"],
        edges=np.array(a["edges"][1]),
        edge_fixed=np.array(a["edge_fixed"][1]),
        rate_hz=h["rate_hz"],
        times_s=np.array(a["times_s"][1]),
        prototype=np.array(a["prototype"][1]),
        variance=np.array(a["variance"][1]),
        weights=np.array(a["weights"][1]),
        hmm=_golden_hmm(a, "hmm.", h["hmm"]),
        joint_baseline=JointBaseline(
            joint_names=jb["joint_names"],
            prototype=np.array(a["joint.prototype"][1]),
            variance=np.array(a["joint.variance"][1]),
            hmm=_golden_hmm(a, "joint.hmm.", jb["hmm"]),
        ),
        object_trajectory=np.array(a["object_trajectory"][1]),
        metadata=h["metadata"],
        schema_version=1,
    )


# schema version -> (builder, arrays table, header table, payload bytes, header length, file sha256)
GOLDEN = {
    1: (golden_model_v1, GOLDEN_V1_ARRAYS, GOLDEN_V1_HEADER, GOLDEN_V1_PAYLOAD, GOLDEN_V1_HEADER_LENGTH,
        GOLDEN_V1_SHA256),
}


def golden_path(version: int) -> Path:
    return GOLDEN_DIR / f"model_v{version}.mmm"


def golden_bytes(version: int) -> bytes:
    path = golden_path(version)
    if not path.exists():
        if os.environ.get("MOTIONMESH_WRITE_GOLDEN") == "1":
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(GOLDEN[version][0]().to_bytes())  # once; committed afterwards
        else:
            pytest.fail(f"{path} is missing; create it once with MOTIONMESH_WRITE_GOLDEN=1 (see GOLDEN_DIR)")
    return path.read_bytes()


def _model_array(m: MeshModel, name: str) -> np.ndarray:
    """The attribute a payload array name stands for: "joint.hmm.means" -> m.joint_baseline.hmm.means."""
    obj = m
    for part in name.replace("joint.", "joint_baseline.", 1).split("."):
        obj = getattr(obj, part)
    return obj


def _expected(table: dict, name: str) -> np.ndarray:
    dtype, values = table[name]
    return np.array(values, dtype=np.dtype(dtype))


@pytest.mark.parametrize("version", sorted(GOLDEN))
def test_golden_file_is_what_the_layout_says(version):
    # The independent reader (struct/json/hashlib/numpy only, from the module docstring) finds
    # the hand-chosen numbers in the committed file, not whatever our decoder would return.
    _, arrays, header, payload, header_length, sha = GOLDEN[version]
    data = golden_bytes(version)
    f = read_model_file(data)
    assert data[:8] == b"MMESHMDL"
    assert f.version == version
    assert f.header_length == header_length
    assert f.payload_length == payload
    assert len(data) == 18 + f.header_length + payload + 32
    assert hashlib.sha256(data).hexdigest() == sha  # the committed file was not regenerated
    assert f.header == {**header, "arrays": [[n, d, list(np.shape(v))] for n, (d, v) in arrays.items()]}
    # sorted keys, no spaces, UTF-8 (not \uXXXX escapes)
    assert f.header_bytes == json.dumps(f.header, sort_keys=True, separators=(",", ":"),
                                        ensure_ascii=False).encode("utf-8")
    assert "ünïcode".encode("utf-8") in f.header_bytes
    assert list(f.arrays) == list(arrays)
    for name in arrays:
        got, want = f.arrays[name], _expected(arrays, name)
        assert got.dtype == want.dtype and got.shape == want.shape, name
        assert (got == want).all(), name
    # The first payload bytes spelled out: edges [[0, 1], [0, 2], [1, 2]] as little-endian int64,
    # then edge_fixed as the bytes 1, 0, 0, then times_s 0, 0.25, 0.5 as little-endian doubles.
    p0 = f.payload_offset
    assert data[p0:p0 + 48] == bytes.fromhex("00" * 8 + "01" + "00" * 7 + "00" * 8 + "02" + "00" * 7
                                             + "01" + "00" * 7 + "02" + "00" * 7)
    assert data[p0 + 48:p0 + 51] == b"\x01\x00\x00"
    assert data[p0 + 51:p0 + 75] == bytes.fromhex("0000000000000000" "000000000000d03f" "000000000000e03f")


@pytest.mark.parametrize("version", sorted(GOLDEN))
def test_golden_file_is_exactly_our_encoding(version):
    if version not in ma.SUPPORTED_SCHEMA_VERSIONS:
        pytest.skip(f"the encoder no longer writes schema version {version}")
    assert GOLDEN[version][0]().to_bytes() == golden_bytes(version)


@pytest.mark.parametrize("version", sorted(GOLDEN))
def test_golden_file_loads_to_the_hand_chosen_values(version):
    _, arrays, header, _, _, _ = GOLDEN[version]
    data = golden_bytes(version)
    m = load_model(golden_path(version))
    assert m.schema_version == version
    assert (m.robot, m.scenario, m.rate_hz) == (header["robot"], header["scenario"], header["rate_hz"])
    assert m.point_names == header["point_names"] and m.point_kinds == header["point_kinds"]
    assert m.metadata == header["metadata"]
    assert (m.hmm.time_base, m.hmm.duration_s) == (header["hmm"]["time_base"], header["hmm"]["duration_s"])
    jb = header["joint_baseline"]
    assert m.joint_baseline.joint_names == jb["joint_names"]
    assert (m.joint_baseline.hmm.time_base, m.joint_baseline.hmm.duration_s) == (
        jb["hmm"]["time_base"], jb["hmm"]["duration_s"])
    for name in arrays:
        got, want = _model_array(m, name), _expected(arrays, name)
        assert got.dtype == want.dtype and got.shape == want.shape, name
        assert (got == want).all(), name
    # The id is the file's trailing sha256, and artifact_id reads it from the bytes.
    assert m.model_id == data[-32:].hex() == hashlib.sha256(data[:-32]).hexdigest() == artifact_id(data)


def test_independent_reader_reads_our_encoding():
    # Not only the golden model: a random one's bytes, read without our decoder, hold its arrays.
    m = make_model()
    f = read_model_file(m.to_bytes())
    assert f.version == SCHEMA_VERSION
    for name in ("edges", "edge_fixed", "times_s", "prototype", "variance", "weights", "object_trajectory",
                 "mean_points"):
        np.testing.assert_array_equal(f.arrays[name], getattr(m, name), err_msg=name)
    for name in ma._HMM_ARRAYS:
        np.testing.assert_array_equal(f.arrays[f"hmm.{name}"], getattr(m.hmm, name), err_msg=name)
        np.testing.assert_array_equal(f.arrays[f"joint.hmm.{name}"], getattr(m.joint_baseline.hmm, name))
    assert f.header["metadata"]["note"] == "ünïcode ok"


def test_independent_reader_imports_nothing_from_motionmesh():
    tree = ast.parse(Path(model_file_reader.__file__).read_text(encoding="utf-8"))
    modules = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            modules.add((node.module or "").split(".")[0] if node.level == 0 else ".")
    assert modules <= {"__future__", "dataclasses", "hashlib", "json", "math", "pathlib", "struct", "numpy"}, modules


# ---------------------------------------------------------------------- round trip
def test_round_trip_file_is_exact(tmp_path):
    m = make_model()
    path = save_model(m, tmp_path / "box.mmodel")
    back = load_model(path)
    _assert_same(m, back)
    assert back.model_id == m.model_id
    assert len(m.model_id) == 64


def test_round_trip_bytes_is_exact_and_deterministic():
    m = make_model(joints=False)
    data = m.to_bytes()
    assert data[:8] == MAGIC
    assert data == make_model(joints=False).to_bytes()
    back = MeshModel.from_bytes(memoryview(data))
    _assert_same(m, back)
    assert back.joint_baseline is None
    assert back.to_bytes() == data
    # The id is the trailing sha256 of the content.
    assert m.model_id == hashlib.sha256(data[:-32]).hexdigest()


def test_object_trajectory_round_trips_and_is_checked():
    m = make_model()
    back = MeshModel.from_bytes(m.to_bytes())
    assert back.object_trajectory.tobytes() == m.object_trajectory.tobytes()
    with pytest.raises(ModelFileError, match=r"\Ainconsistent model: object_trajectory has shape \(3, 2, 3\), "
                                             r"expected \(40, 2, 3\)\Z"):
        MeshModel(**{**{f: getattr(m, f) for f in m.__dataclass_fields__}, "object_trajectory": np.zeros((3, 2, 3))})


def test_mean_points_round_trip_and_are_checked():
    m = make_model()
    back = MeshModel.from_bytes(m.to_bytes())
    assert back.mean_points.tobytes() == m.mean_points.tobytes()
    assert MeshModel.from_bytes(make_model(joints=False).to_bytes()).mean_points is None  # older models: none
    fields = {f: getattr(m, f) for f in m.__dataclass_fields__}
    with pytest.raises(ModelFileError, match=r"\Ainconsistent model: mean_points has shape \(3, 3\), "
                                             r"expected \(%d, 3\)\Z" % m.n_points):
        MeshModel(**{**fields, "mean_points": np.zeros((3, 3))})
    with pytest.raises(ModelFileError, match=r"\Ainconsistent model: mean_points contains NaN or inf\Z"):
        MeshModel(**{**fields, "mean_points": np.full((m.n_points, 3), np.nan)})


def test_model_id_changes_with_content():
    a = make_model()
    b = make_model()
    b.prototype[3, 2] = np.nextafter(b.prototype[3, 2], 10.0)
    assert a.model_id != b.model_id


def test_hmm_params_from_estimator():
    from learning.hmm_gmr import SpatioTemporalHMM

    rng = np.random.default_rng(0)
    seqs = [np.sin(np.linspace(0, 3, n))[:, None] + rng.normal(scale=0.01, size=(n, 3)) for n in (50, 60)]
    est = SpatioTemporalHMM(n_states=4).fit(seqs, 50.0)
    p = HMMParams.from_estimator(est)
    assert p.n_states == 4
    # Every one of the eight arrays comes from its own estimator attribute (the real class's names).
    for name in ma._HMM_ARRAYS:
        np.testing.assert_array_equal(getattr(p, name), getattr(est, name + "_"), err_msg=name)
    assert p.duration_s == est.duration_s_ and p.time_base == est.time_base == "aligned"  # the estimator's default


def test_hmm_params_from_estimator_maps_each_attribute():
    # A duck-typed estimator whose eight arrays all differ (means and covars share a shape, as do
    # time_means, time_vars, startprob and weights), so any two swapped show.
    est = SimpleNamespace(
        startprob_=[1.0, 0.0], transmat_=[[0.5, 0.5], [0.0, 1.0]],
        means_=[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], covars_=[[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]],
        time_means_=[0.25, 0.75], time_vars_=[0.01, 0.02],
        cross_covars_=[[-1.0, -2.0, -3.0], [-4.0, -5.0, -6.0]], weights_=[0.3, 0.7],
        time_base="absolute", duration_s_=1.5,
    )
    p = HMMParams.from_estimator(est)
    assert p.startprob.tolist() == [1.0, 0.0]
    assert p.transmat.tolist() == [[0.5, 0.5], [0.0, 1.0]]
    assert p.means.tolist() == [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    assert p.covars.tolist() == [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]]
    assert p.time_means.tolist() == [0.25, 0.75]
    assert p.time_vars.tolist() == [0.01, 0.02]
    assert p.cross_covars.tolist() == [[-1.0, -2.0, -3.0], [-4.0, -5.0, -6.0]]
    assert p.weights.tolist() == [0.3, 0.7]
    assert (p.time_base, p.duration_s) == ("absolute", 1.5)
    assert all(getattr(p, n).dtype == np.float64 for n in ma._HMM_ARRAYS)


# ---------------------------------------------------------------------- bad files
def test_missing_file(tmp_path):
    with pytest.raises(ModelFileError) as exc:
        load_model(tmp_path / "nope.mmodel")
    assert str(exc.value) == f"{tmp_path / 'nope.mmodel'}: model file not found"


def test_empty_file(tmp_path):
    p = tmp_path / "empty.mmodel"
    p.write_bytes(b"")
    with pytest.raises(ModelFileError) as exc:
        load_model(p)
    assert str(exc.value) == f"{p}: empty file, not a motionmesh model"


def test_directory_is_not_a_model(tmp_path):
    with pytest.raises(ModelFileError) as exc:
        load_model(tmp_path)
    assert str(exc.value) == f"{tmp_path}: is a directory, not a model file"


def test_saving_over_a_directory_is_refused(tmp_path):
    target = tmp_path / "m.mmodel"
    target.mkdir()
    with pytest.raises(ModelFileError) as exc:
        save_model(golden_model_v1(), target)
    assert str(exc.value) == f"{target}: cannot write model file: it is a directory"
    assert list(target.iterdir()) == [] and [p.name for p in tmp_path.iterdir()] == ["m.mmodel"]


@pytest.mark.parametrize("content", [b"PK\x03\x04 a zip file, not ours", b"{\"json\": 1}", b"hello"])
def test_wrong_magic(tmp_path, content):
    p = tmp_path / "other.bin"
    p.write_bytes(content)
    with pytest.raises(ModelFileError) as exc:
        load_model(p)
    assert str(exc.value) == f"{p}: not a motionmesh model file (bad magic)"


def test_unsupported_version():
    data = bytearray(make_model().to_bytes())
    struct.pack_into("<H", data, 8, 7)
    with pytest.raises(ModelFileError, match=error_after("model bytes", r"unsupported model schema version 7 "
                                                                     r"\(supported: 1\)\Z")):
        MeshModel.from_bytes(bytes(data))


@pytest.mark.parametrize("keep", [3, 8, 12, 18, 100, "half", -1, -32])
def test_truncated(tmp_path, keep):
    data = make_model().to_bytes()
    n = len(data) // 2 if keep == "half" else (len(data) + keep if keep < 0 else keep)
    p = tmp_path / "cut.mmodel"
    p.write_bytes(data[:n])
    # Anchored after the path: only the message's own words can match.
    with pytest.raises(ModelFileError, match=error_after(p, r"truncated model file\b")) as exc:
        load_model(p)
    assert "\n" not in str(exc.value)


# (bytes kept, message after the path) for the golden v1 file: H = 1230, so the header ends
# at 18 + 1230 = 1248 and the whole file is 1248 + 891 + 32 = 2171 bytes.
@pytest.mark.parametrize("keep, reason", [
    (3, "truncated model file (3 bytes)"),       # a prefix of the magic
    (8, "truncated model file (8 bytes)"),       # magic, no version / header length
    (17, "truncated model file (17 bytes)"),
    (18, "truncated model file: header alone needs 1280 bytes, file has 18"),  # 1248 + 32
    (1247, "truncated model file: header alone needs 1280 bytes, file has 1247"),
    (1248, "truncated model file: header alone needs 1280 bytes, file has 1248"),
    (1279, "truncated model file: header alone needs 1280 bytes, file has 1279"),
    (1280, "truncated model file: expected 2171 bytes, file has 1280"),
    (2171 - 32, "truncated model file: expected 2171 bytes, file has 2139"),  # the digest cut off
    (2171 - 1, "truncated model file: expected 2171 bytes, file has 2170"),
])
def test_truncated_golden_file_says_how_much_is_missing(tmp_path, keep, reason):
    data = golden_bytes(1)
    assert len(data) == 2171
    p = tmp_path / "cut.mmm"
    p.write_bytes(data[:keep])
    with pytest.raises(ModelFileError) as exc:
        load_model(p)
    assert str(exc.value) == f"{p}: {reason}"


def test_one_flipped_byte_is_a_checksum_mismatch():
    data = make_model().to_bytes()
    header_len = struct.unpack_from("<Q", data, 10)[0]
    positions = [18 + header_len + 5, len(data) // 2, len(data) - 40, len(data) - 1, 18 + header_len // 2]
    for pos in positions:
        bad = bytearray(data)
        bad[pos] ^= 0x01
        with pytest.raises(ModelFileError, match=error_after("model bytes", "checksum mismatch: the model file is "
                                                                         r"corrupted or was modified\Z")):
            MeshModel.from_bytes(bytes(bad))


def test_every_single_byte_flip_is_rejected():
    data = make_model(n_points=3, frames=2, k=1, joints=False).to_bytes()
    for pos in range(len(data)):
        bad = bytearray(data)
        bad[pos] ^= 0x80
        with pytest.raises(ModelFileError):
            MeshModel.from_bytes(bytes(bad))


def _reseal(body: bytes) -> bytes:
    return body + hashlib.sha256(body).digest()


def test_inconsistent_shapes_with_valid_checksum():
    m = make_model(joints=False)
    m.prototype = m.prototype[:, :-1]  # bypasses validation in the constructor
    data = ma._encode(m)
    with pytest.raises(ModelFileError, match=error_after("model bytes", r"inconsistent model: prototype has shape "
                                                                     r"\(40, 14\), expected \(40, 15\)\Z")):
        MeshModel.from_bytes(data)


def test_header_and_payload_size_disagree():
    data = make_model(joints=False).to_bytes()
    body = data[:-32] + b"\x00" * 8  # extra payload bytes, resealed
    n = len(data) + 8
    with pytest.raises(ModelFileError, match=error_after("model bytes", f"inconsistent model file: header describes "
                                                                     f"{n - 8} bytes, file has {n}\\Z")):
        MeshModel.from_bytes(_reseal(body))


def test_malformed_header_with_valid_checksum():
    header = json.dumps({"arrays": "nope"}).encode()
    body = struct.pack("<8sHQ", MAGIC, SCHEMA_VERSION, len(header)) + header
    with pytest.raises(ModelFileError,
                       match=error_after("model bytes", r"inconsistent model file: malformed header\Z")):
        MeshModel.from_bytes(_reseal(body))


# ---------------------------------------------------------------------- validation on build
def test_constructor_rejects_inconsistent_models():
    m = make_model(joints=False)
    with pytest.raises(ModelFileError, match=r"\Ainconsistent model: weights has shape"):
        replace(m, weights=m.weights[:-1])
    with pytest.raises(ModelFileError, match=r"\Ainconsistent model: 5 point kinds for 6 points\Z"):
        replace(m, point_kinds=m.point_kinds[:-1])
    with pytest.raises(ModelFileError, match=r"\Ainconsistent model: unknown point kind\(s\) \['table'\]"):
        replace(m, point_kinds=["robot"] * (m.n_points - 1) + ["table"])
    with pytest.raises(ModelFileError, match=r"\Ainconsistent model: edge point index outside \[0, 6\)\Z"):
        replace(m, edges=m.edges + 10)
    with pytest.raises(ModelFileError, match=r"\Ainconsistent model: edges left out of the cost \(edge_fixed\)"):
        replace(m, weights=np.ones_like(m.weights))
    with pytest.raises(ModelFileError, match=r"\Ainconsistent distance-mesh HMM: means has shape \(4, 2\)"):
        replace(m, hmm=replace(m.hmm, means=m.hmm.means[:, :2]))
    with pytest.raises(ModelFileError, match=r"\Ainconsistent model: variance contains NaN or inf\Z"):
        bad = m.variance.copy()
        bad[0, 0] = np.nan
        replace(m, variance=bad)
    # probabilities and variances GMR divides by or takes the log of
    hmm = m.hmm
    leaky = hmm.transmat.copy()
    leaky[0] *= 0.9
    for bad_hmm, words in ((replace(hmm, transmat=leaky), "transmat is not a probability distribution"),
                           (replace(hmm, transmat=np.abs(hmm.transmat) * 0 + np.eye(hmm.n_states) * 2 - 1 / hmm.n_states),
                            "transmat is not a probability distribution"),
                           (replace(hmm, startprob=hmm.startprob * 0.5), "startprob is not a probability distribution"),
                           (replace(hmm, time_vars=hmm.time_vars * 0), "time_vars must be > 0"),
                           (replace(hmm, covars=-hmm.covars), "covars must be > 0"),
                           (replace(hmm, weights=hmm.weights * 0), "weights must be >= 0, not all 0"),
                           (replace(hmm, weights=-hmm.weights), "weights must be >= 0, not all 0")):
        with pytest.raises(ModelFileError, match=rf"\Ainconsistent distance-mesh HMM: {words}"):
            replace(m, hmm=bad_hmm)
    replace(m, hmm=replace(hmm, weights=hmm.weights * 3))  # GMR's priors need not sum to 1
    with pytest.raises(ModelFileError, match=r"\Amodel metadata is not JSON-serialisable: "):
        replace(m, metadata={"when": object()}).to_bytes()
    with pytest.raises(ModelFileError, match=r"\Acannot write schema version 9 \(supported: 1\)\Z"):
        replace(m, schema_version=9).to_bytes()


# ---------------------------------------------------------------------- atomic writes
def test_failed_write_leaves_no_partial_file(tmp_path, monkeypatch):
    target = tmp_path / "model.mmodel"

    def boom(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ma.os, "fsync", boom)
    with pytest.raises(ModelFileError,
                       match=error_after(target, r"cannot write model file: No space left on device\Z")):
        save_model(make_model(), target)
    assert list(tmp_path.iterdir()) == []


def test_failed_replace_keeps_old_model(tmp_path, monkeypatch):
    target = tmp_path / "model.mmodel"
    old = make_model(seed=1)
    save_model(old, target)
    old_bytes = target.read_bytes()

    def boom(src, dst):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(ma.os, "replace", boom)
    with pytest.raises(ModelFileError, match=error_after(target, r"cannot write model file: Input/output error\Z")):
        save_model(make_model(seed=2), target)
    assert target.read_bytes() == old_bytes
    assert [p.name for p in tmp_path.iterdir()] == ["model.mmodel"]


def test_interrupted_write_cleans_up(tmp_path, monkeypatch):
    def interrupt(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(ma.os, "replace", interrupt)
    with pytest.raises(KeyboardInterrupt):
        save_model(make_model(), tmp_path / "m.mmodel")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root ignores directory permissions")
def test_read_only_directory(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(ModelFileError, match=error_after(ro / "m.mmodel", "cannot write model file: ")):
            save_model(make_model(), ro / "m.mmodel")
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


def test_missing_directory(tmp_path):
    target = tmp_path / "no" / "such" / "m.mmodel"
    with pytest.raises(ModelFileError) as exc:
        save_model(make_model(), target)
    assert str(exc.value) == f"{target}: cannot write model file: directory {target.parent} does not exist"


def test_overwrite_and_permissions(tmp_path):
    target = tmp_path / "m.mmodel"
    save_model(make_model(seed=1), target)
    m2 = make_model(seed=2)
    save_model(m2, target)
    assert load_model(target).model_id == m2.model_id
    assert (target.stat().st_mode & 0o777) == 0o644


# ---------------------------------------------------------------------- precision_to_weight (eq. 4)
def _spread_variances(rng, shape=(50, 30)):
    # 6 orders of magnitude, as eq. 3's raw precisions would be.
    return 10.0 ** rng.uniform(-8, -2, shape)


def test_weights_positive_finite_within_range():
    rng = np.random.default_rng(0)
    var = _spread_variances(rng)
    w = precision_to_weight(var, exponent=0.5, dynamic_range=100.0)
    assert np.isfinite(w).all() and (w > 0).all()
    assert w.min() >= 1 / 100.0 and w.max() <= 100.0
    assert np.median(w) == pytest.approx(1.0, rel=0.05)
    # The raw spread of 1e6 is compressed.
    assert w.max() / w.min() <= 1e4


def test_weights_masked_edges_are_zero_and_ignored():
    rng = np.random.default_rng(1)
    var = _spread_variances(rng)
    mask = np.zeros(var.shape[1], dtype=bool)
    mask[[2, 5]] = True
    var_bad = var.copy()
    var_bad[:, mask] = 0.0  # fixed edges may have any variance, even 0
    w = precision_to_weight(var_bad, mask=mask)
    assert (w[:, mask] == 0).all()
    assert (w[:, ~mask] > 0).all()
    # Masked edges do not enter the median.
    np.testing.assert_array_equal(w[:, ~mask], precision_to_weight(var[:, ~mask]))
    # (T, E) masks work too.
    w2 = precision_to_weight(var, mask=np.broadcast_to(mask, var.shape))
    np.testing.assert_array_equal(w2, w)


def test_weights_monotone_in_precision():
    var = np.logspace(-9, -1, 400)
    w = precision_to_weight(var, exponent=0.5, dynamic_range=1e3)
    # Larger variance -> lower precision -> weight never increases.
    assert (np.diff(w) <= 0).all()
    assert w[0] > w[-1]
    w1 = precision_to_weight(var, exponent=1.0, dynamic_range=np.inf)
    np.testing.assert_allclose(w1, np.median(var) / var)  # eq. 3 up to a constant


def test_weights_bad_inputs():
    var = np.full((3, 4), 1e-4)
    with pytest.raises(MotionMeshError, match=r"\A1 variances of edges in the cost are not positive and finite\Z"):
        precision_to_weight(np.array([1e-4, -1.0]))
    with pytest.raises(MotionMeshError, match=r"\A1 variances of edges in the cost are not positive and finite\Z"):
        precision_to_weight(np.array([1e-4, np.nan]))
    with pytest.raises(MotionMeshError, match=r"\Aevery edge is masked; no weights to compute\Z"):
        precision_to_weight(var, mask=np.ones(4, dtype=bool))
    with pytest.raises(MotionMeshError, match=r"\Amask of shape \(5,\) does not match variance of shape \(3, 4\)\Z"):
        precision_to_weight(var, mask=np.zeros(5, dtype=bool))
    with pytest.raises(MotionMeshError, match=r"\Amask must be a bool array, got dtype float64\Z"):
        precision_to_weight(var, mask=np.zeros(4))
    with pytest.raises(MotionMeshError, match=r"\Aexponent must be positive, got 0.0\Z"):
        precision_to_weight(var, exponent=0.0)
    with pytest.raises(MotionMeshError, match=r"\Adynamic_range must be >= 1, got 0.5\Z"):
        precision_to_weight(var, dynamic_range=0.5)


def test_unwritable_directory_simulated(tmp_path, monkeypatch):
    # The read-only-directory case for runs as root (which ignores permissions).
    def denied(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr("motionmesh.atomic_file.tempfile.mkstemp", denied)
    with pytest.raises(ModelFileError,
                       match=error_after(tmp_path / "m.mmodel", r"cannot write model file: Permission denied\Z")):
        save_model(make_model(), tmp_path / "m.mmodel")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- summary (`motionmesh model info`)
def test_summary_of_the_golden_model():
    assert golden_model_v1().summary() == golden_v1_summary()
    assert golden_v1_summary()["model_id"] == golden_bytes(1)[-32:].hex()


def test_summary_edge_cases():
    g = golden_model_v1()
    # A time axis that does not start at 0: the duration is last minus first, 1.5 - 1.0.
    assert replace(g, times_s=g.times_s + 1.0).summary()["duration_s"] == 0.5
    # Every edge fixed (all weights 0): no edge is in the cost, so the ranges are over all edges.
    s = replace(g, edge_fixed=np.ones(3, dtype=bool), weights=np.zeros((3, 3)), joint_baseline=None,
                metadata={}).summary()
    assert (s["variance_min"], s["variance_max"], s["weight_min"], s["weight_max"]) == (0.00390625, 0.5, 0.0, 0.0)
    assert (s["n_edges_fixed"], s["has_joint_baseline"]) == (3, False)
    assert s["n_demonstrations"] == 0  # no "demonstrations" in the metadata: none recorded
    # A "demonstrations" entry that is not a list cannot be counted.
    assert replace(g, metadata={"demonstrations": "two"}).summary()["n_demonstrations"] is None


# ---------------------------------------------------------------------- training_metadata
@pytest.fixture
def local_time_utc_minus_5(monkeypatch):
    """The process's local time zone set to UTC-5 (a POSIX TZ string: no tz database needed),
    so that local time and UTC differ and a timestamp taken in local time shows."""
    import time

    monkeypatch.setenv("TZ", "EST+05")
    time.tzset()
    assert time.timezone == 5 * 3600
    yield
    monkeypatch.undo()
    time.tzset()


def test_training_metadata_keys_and_values(local_time_utc_minus_5):
    from motionmesh import __version__

    plus_2 = datetime.timezone(datetime.timedelta(hours=2))
    meta = training_metadata(
        ["demos/a.bvh", Path("demos/b.bvh")], [812, np.int64(790)], seeds={"hmm": 0},
        settings={"n_states": 4}, created=datetime.datetime(2026, 1, 2, 5, 4, 5, tzinfo=plus_2), note="x",
    )
    assert meta == {
        "demo_paths": ["demos/a.bvh", "demos/b.bvh"],
        "demo_count": 2,
        "demo_frames": [812, 790],
        "seeds": {"hmm": 0},
        "settings": {"n_states": 4},
        "created": "2026-01-02T03:04:05+00:00",  # 05:04:05 at UTC+2, written in UTC
        "software": f"motionmesh {__version__}",
        "note": "x",
    }
    assert [type(v) for v in meta["demo_paths"] + meta["demo_frames"]] == [str, str, int, int]


def test_training_metadata_naive_and_default_times_are_utc(local_time_utc_minus_5):
    # A naive datetime is taken as UTC (not as local time, which is 5 h behind here).
    meta = training_metadata([], [], created=datetime.datetime(2026, 1, 2, 3, 4, 5))
    assert meta["created"] == "2026-01-02T03:04:05+00:00"
    assert (meta["settings"], meta["seeds"], meta["demo_count"]) == ({}, None, 0)
    # No time given: now, in UTC.
    before = datetime.datetime.now(datetime.timezone.utc)
    when = datetime.datetime.fromisoformat(training_metadata([], [])["created"])
    after = datetime.datetime.now(datetime.timezone.utc)
    assert when.utcoffset() == datetime.timedelta(0)
    assert before <= when <= after


# ---------------------------------------------------------------------- validation, case by case
def _flat_hmm(k: int, d: int, duration: float = 0.0) -> HMMParams:
    trans = np.eye(k)
    trans[np.arange(k - 1), np.arange(k - 1)] = 0.5
    trans[np.arange(k - 1), np.arange(1, k)] = 0.5
    return HMMParams(startprob=np.eye(k)[0], transmat=trans, means=np.full((k, d), 0.5),
                     covars=np.full((k, d), 0.25), time_means=np.linspace(0.0, 1.0, k),
                     time_vars=np.full(k, 0.125), cross_covars=np.zeros((k, d)), weights=np.full(k, 1.0 / k),
                     duration_s=duration)


def small_model(n_points: int = 3, pairs=((0, 1), (0, 2), (1, 2)), frames: int = 3, k: int = 2,
                joints: int | None = None, **override) -> MeshModel:
    """A consistent model of these sizes (E = len(pairs)); ``override`` replaces any field."""
    e, t = len(pairs), frames
    fields = dict(
        robot="hrp4", scenario="box", point_names=[f"p{i}" for i in range(n_points)],
        point_kinds=["robot"] * n_points, edges=np.array(pairs, dtype=np.int64).reshape(e, 2),
        edge_fixed=np.zeros(e, dtype=bool), rate_hz=4.0, times_s=np.arange(t) / 4.0,
        prototype=np.full((t, e), 0.5), variance=np.full((t, e), 0.25), weights=np.ones((t, e)),
        hmm=_flat_hmm(k, e),
        joint_baseline=None if joints is None else JointBaseline(
            joint_names=[f"j{i}" for i in range(joints)], prototype=np.zeros((t, joints)),
            variance=np.full((t, joints), 0.5), hmm=_flat_hmm(2, joints)),
    )
    fields.update(override)
    return MeshModel(**fields)


def _joint(t: int, names, variance=None, hmm=None) -> JointBaseline:
    j = len(names)
    return JointBaseline(joint_names=names, prototype=np.zeros((t, j)),
                         variance=np.full((t, j), 0.5) if variance is None else variance,
                         hmm=_flat_hmm(2, j) if hmm is None else hmm)


@pytest.mark.parametrize("build, message", [
    (lambda: small_model(robot=""), "inconsistent model: robot name must be a non-empty string"),
    (lambda: small_model(scenario=""), "inconsistent model: scenario must be a non-empty string"),
    (lambda: small_model(n_points=1, pairs=((0, 0),)),
     "inconsistent model: a distance mesh needs at least 2 points, got 1"),
    # one edge of three indices, everything else sized for E = 1
    (lambda: small_model(pairs=((0, 1),), edges=np.array([[0, 1, 2]])),
     r"inconsistent model: edges must be \(E, 2\) with E >= 1, got \(1, 3\)"),
    (lambda: small_model(pairs=()), r"inconsistent model: edges must be \(E, 2\) with E >= 1, got \(0, 2\)"),
    (lambda: small_model(pairs=((0, 1), (1, 2)), edges=np.array([[0, 1], [1, 3]])),  # 3 is one past the end
     r"inconsistent model: edge point index outside \[0, 3\)"),
    (lambda: small_model(rate_hz=0.0), "inconsistent model: rate_hz must be positive, got 0.0"),
    (lambda: small_model(rate_hz=-4.0), "inconsistent model: rate_hz must be positive, got -4.0"),
    (lambda: small_model(rate_hz=np.inf), "inconsistent model: rate_hz must be positive, got inf"),
    (lambda: small_model(times_s=np.array([[0.0], [0.25], [0.5]])),
     r"inconsistent model: times_s must be \(T,\) with T >= 1, got \(3, 1\)"),
    (lambda: small_model(times_s=np.array([0.0, 0.25, 0.25])),
     "inconsistent model: times_s must be finite and strictly increasing"),
    (lambda: small_model(times_s=np.array([0.0, np.nan, 0.5])),
     "inconsistent model: times_s must be finite and strictly increasing"),
    (lambda: small_model(variance=np.array([[0.25] * 3, [0.25, 0.0, 0.25], [0.25] * 3])),
     "inconsistent model: variance must be positive"),
    (lambda: small_model(hmm=replace(_flat_hmm(2, 3), startprob=np.array([[1.0], [0.0]]))),
     r"inconsistent distance-mesh HMM: startprob must be \(K,\) with K >= 1, got \(2, 1\)"),
    (lambda: small_model(hmm=_flat_hmm(2, 3, duration=-1.0)),
     "inconsistent distance-mesh HMM: duration_s must be >= 0, got -1.0"),
    (lambda: small_model(hmm=_flat_hmm(2, 3, duration=np.inf)),
     "inconsistent distance-mesh HMM: duration_s must be >= 0, got inf"),
    (lambda: small_model(joint_baseline=_joint(3, [])), "inconsistent joint baseline: no joint names"),
    (lambda: small_model(joint_baseline=_joint(3, ["a", "b"], variance=np.array([[0.5, 0.5], [0.5, 0.0],
                                                                                 [0.5, 0.5]]))),
     "inconsistent joint baseline: variance must be positive"),
    (lambda: small_model(joint_baseline=_joint(3, ["a", "b"], hmm=_flat_hmm(2, 1))),
     r"inconsistent joint baseline HMM: means has shape \(2, 1\), expected \(2, 2\)"),
])
def test_validation_rejects(build, message):
    with pytest.raises(ModelFileError, match=rf"\A{message}\Z"):
        build()


@pytest.mark.parametrize("build", [
    lambda: small_model(n_points=2, pairs=((0, 1),)),  # the smallest mesh: 2 points, 1 edge
    lambda: small_model(frames=1),  # a single frame
    lambda: small_model(rate_hz=0.5),  # below 1 Hz
    lambda: small_model(hmm=_flat_hmm(2, 3, duration=0.0)),  # duration 0 (the default)
    lambda: small_model(joints=1),  # a one-joint baseline
    # no object points and an empty (T, 0, 3) object trajectory: a zero dimension in the file
    lambda: small_model(object_trajectory=np.zeros((3, 0, 3))),
], ids=["2-points", "1-frame", "0.5-Hz", "duration-0", "1-joint", "0-object-points"])
def test_smallest_valid_models_build_and_round_trip(build):
    m = build()
    _assert_same(m, MeshModel.from_bytes(m.to_bytes()))


def test_constructor_coerces_dtypes():
    # Integers in, float64 / int64 out, as the class docstring promises.
    m = small_model(edges=np.array([[0, 1], [0, 2], [1, 2]], dtype=np.int32), times_s=[0, 1, 2],
                    prototype=np.ones((3, 3), dtype=np.int64), hmm=HMMParams(
                        startprob=[1, 0], transmat=[[1, 0], [0, 1]], means=np.ones((2, 3), dtype=int),
                        covars=np.ones((2, 3), dtype=int), time_means=[0, 1], time_vars=[1, 1],
                        cross_covars=np.zeros((2, 3), dtype=int), weights=[1, 1], duration_s=2))
    assert m.edges.dtype == np.dtype("<i8")
    assert m.times_s.dtype == m.prototype.dtype == np.dtype("<f8")
    assert all(getattr(m.hmm, n).dtype == np.dtype("<f8") for n in ma._HMM_ARRAYS)
    assert type(m.hmm.duration_s) is float


# ---------------------------------------------------------------------- encoding of other dtypes
def test_arrays_set_after_construction_are_written_in_the_file_dtypes():
    # Attributes replaced after construction are not coerced; the encoder still writes them as
    # <i8 / <f8: int32 and unsigned edges, float32 and big-endian values (all exact here) give
    # the committed golden file byte for byte.
    for edges_dtype, float_dtype in ((np.int32, np.float32), (np.uint16, ">f8")):
        m = golden_model_v1()
        m.edges = m.edges.astype(edges_dtype)
        m.prototype = m.prototype.astype(float_dtype)
        m.hmm.means = m.hmm.means.astype(float_dtype)
        assert m.to_bytes() == golden_bytes(1), (edges_dtype, float_dtype)


def test_nan_in_metadata_is_refused():
    # The header is strict JSON: NaN would be written as a bare NaN token other readers reject.
    with pytest.raises(ModelFileError, match=r"\Amodel metadata is not JSON-serialisable: Out of range float"):
        replace(golden_model_v1(), metadata={"score": float("nan")}).to_bytes()


@pytest.mark.parametrize("shape", [[-1], [2, -1], [1.5]])
def test_header_with_a_bad_shape_is_malformed(shape):
    # A resealed file whose header gives an array a negative or fractional dimension: no byte
    # count fits it, so the header is malformed (not "truncated" or "describes N bytes").
    header = json.dumps({**GOLDEN_V1_HEADER, "arrays": [["edges", "<i8", shape]]}).encode()
    body = struct.pack("<8sHQ", MAGIC, SCHEMA_VERSION, len(header)) + header
    with pytest.raises(ModelFileError,
                       match=error_after("model bytes", r"inconsistent model file: malformed header\Z")):
        MeshModel.from_bytes(_reseal(body))


# ---------------------------------------------------------------------- a second schema version
def test_a_newer_supported_version_is_written_read_and_named(monkeypatch):
    # As if version 2 were supported: the version travels from the model into bytes 8-9 and back
    # out of the file, and the messages list every supported version.
    monkeypatch.setattr(ma, "SUPPORTED_SCHEMA_VERSIONS", (1, 2))
    data = replace(golden_model_v1(), schema_version=2).to_bytes()
    assert data[8:10] == b"\x02\x00"
    assert read_model_file(data).version == 2
    assert MeshModel.from_bytes(data).schema_version == 2
    with pytest.raises(ModelFileError, match=r"\Acannot write schema version 9 \(supported: 1, 2\)\Z"):
        replace(golden_model_v1(), schema_version=9).to_bytes()
    bad = bytearray(data)
    struct.pack_into("<H", bad, 8, 7)
    with pytest.raises(ModelFileError, match=error_after("model bytes", r"unsupported model schema version 7 "
                                                                     r"\(supported: 1, 2\)\Z")):
        MeshModel.from_bytes(bytes(bad))


def test_save_to_a_bare_file_name_writes_in_the_current_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert save_model(golden_model_v1(), "m.mmm") == Path("m.mmm")
    assert (tmp_path / "m.mmm").read_bytes() == golden_bytes(1)


def _resealed(header_text: str, payload: bytes = b"") -> bytes:
    """A model file of ``header_text`` and ``payload`` with a valid checksum: what anyone can
    make (the sha256 detects corruption, not intent)."""
    import struct

    header = header_text.encode()
    body = struct.pack("<8sHQ", b"MMESHMDL", 1, len(header)) + header + payload
    return body + hashlib.sha256(body).digest()


@pytest.mark.parametrize("header, payload", [
    ("[" * 100_000 + "]" * 100_000, b""),  # nested past Python's recursion limit
    ('{"arrays": [["edges", "<i8", [' + "9" * 30 + ", 2]]]}", b""),  # a shape that overflows
    ('{"arrays": [["edges", "<i8", [4611686018427387904, 0]]]}', b""),  # too big to reshape
    ('{"arrays": [["edges", "<i8", [1, 2]]], "robot": 1}', bytes(16)),  # fields of the wrong type
    ('{"arrays": [["edges", "<i8", [1, 2]]]}', bytes(16)),  # fields missing
    ('{"arrays": "x"}', b""),
    ("[]", b""),
    ('{"arrays": [["edges", "<i8", [1, 2]]], "metadata": ' + "[" * 40 + "]" * 40 + "}", bytes(16)),  # too deep
])
def test_a_resealed_hostile_model_is_a_model_file_error(header, payload):
    with pytest.raises(ModelFileError) as error:
        MeshModel.from_bytes(_resealed(header, payload), "a published model")
    assert str(error.value).startswith("a published model: ") and "\n" not in str(error.value)


def test_a_model_larger_than_any_model_or_with_a_huge_header_is_refused_before_it_is_parsed():
    import struct

    from motionmesh.model_artifact import MAX_HEADER_BYTES

    data = struct.pack("<8sHQ", b"MMESHMDL", 1, MAX_HEADER_BYTES + 1) + bytes(MAX_HEADER_BYTES + 64)
    with pytest.raises(ModelFileError, match="header"):
        MeshModel.from_bytes(data)
