"""The model artifact: one versioned, checksummed file per learned task.

A :class:`MeshModel` holds everything the controller needs to reproduce a task (paper sec.
II-B): the distance-mesh definition (points, edges, which edges are left out of the cost),
the prototype d^_t (GMR mean), its variance S_t (eq. 2), the weights W_t = f(S_t^-1) (eq. 4),
the HMM / eq.-1 parameters it came from, the joint-angle baseline of sec. III (eq. 29), and
training metadata. The same bytes are written to disk and sent over the network.

File layout (all integers little-endian)::

    offset  size  what
    0       8     magic b"MMESHMDL"
    8       2     u16 schema version
    10      8     u64 header length H
    18      H     UTF-8 JSON header: names, metadata, and for every array its name, dtype
                  ("<f8", "<i8" or "|b1") and shape, in payload order
    18+H    P     the arrays' raw C-order bytes, back to back (P = sum of their sizes)
    18+H+P  32    sha256 of bytes [0, 18+H+P)

The JSON header is one object, written with sorted keys, separators ``","`` and ``":"`` (no
spaces), non-ASCII characters as UTF-8 (not ``\\uXXXX`` escapes) and no NaN/inf, so encoding is
deterministic. Its keys::

    "format"          "motionmesh-model"
    "robot", "scenario"          strings
    "point_names", "point_kinds" lists of n strings (a kind is "robot" or "object")
    "rate_hz"         number
    "hmm"             {"time_base": "normalized" | "absolute" | "aligned", "duration_s": number}
    "joint_baseline"  null, or {"joint_names": [J strings], "hmm": {like "hmm"}}
    "metadata"        the training metadata object
    "arrays"          list of [name, dtype, shape] triples (shape a list of ints), one per
                      array, in payload order

The arrays, in payload order (E edges, T frames, K states, J joints, O object points):
``edges`` <i8 (E, 2), ``edge_fixed`` |b1 (E,) (one byte, 0 or 1), ``times_s`` (T,),
``prototype``, ``variance``, ``weights`` (T, E), then the HMM's ``hmm.startprob`` (K,),
``hmm.transmat`` (K, K), ``hmm.means``, ``hmm.covars`` (K, E), ``hmm.time_means``,
``hmm.time_vars`` (K,), ``hmm.cross_covars`` (K, E), ``hmm.weights`` (K,); if there is a
joint baseline, ``joint.prototype``, ``joint.variance`` (T, J) and the same eight
``joint.hmm.*`` arrays (D = J; K is the joint HMM's own); if there is an object trajectory,
``object_trajectory`` (T, O, 3); if there are mean point positions, ``mean_points`` (n, 3).
All but ``edges`` and ``edge_fixed`` are <f8.

The trailing sha256 is also the :attr:`MeshModel.model_id`, so two models with the same id
are byte-identical. Nothing is unpickled: loading a file never runs code.

Errors are :class:`~motionmesh.errors.ModelFileError` with a one-line message: missing file,
not a model file, unsupported schema version, truncated, checksum mismatch, inconsistent.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from motionmesh.atomic_file import write_atomic
from motionmesh.errors import ModelFileError

__all__ = [
    "MAGIC",
    "SCHEMA_VERSION",
    "SUPPORTED_SCHEMA_VERSIONS",
    "HMMParams",
    "JointBaseline",
    "MeshModel",
    "save_model",
    "load_model",
    "training_metadata",
]

MAGIC = b"MMESHMDL"
SCHEMA_VERSION = 1
SUPPORTED_SCHEMA_VERSIONS: tuple[int, ...] = (1,)
POINT_KINDS = ("robot", "object")

_PREFIX = struct.Struct("<8sHQ")
_DIGEST_SIZE = 32
_F8, _I8, _B1 = "<f8", "<i8", "|b1"
_DTYPES = {_F8: np.dtype(_F8), _I8: np.dtype(_I8), _B1: np.dtype(_B1)}

# HMMParams' arrays (all float64), in payload order.
_HMM_ARRAYS = (
    "startprob",
    "transmat",
    "means",
    "covars",
    "time_means",
    "time_vars",
    "cross_covars",
    "weights",
)


def _f8(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=_DTYPES[_F8])


#: How far a stored probability vector may sum from 1 (float64 round-off over K terms, stored as text-free f8).
PROBABILITY_TOLERANCE = 1e-6


@dataclass(eq=False, kw_only=True)
class HMMParams:
    """A left-right HMM and its per-state spatio-temporal Gaussians (eq. 1), K states, D dims.

    Mirrors the learned attributes of ``learning.hmm_gmr.SpatioTemporalHMM``: startprob (K,),
    transmat (K, K), means / covars / cross_covars (K, D) (mu_s,g, Sigma_s,g, Sigma_ts,g),
    time_means / time_vars (K,) (mu_t,g, Sigma_t,g), weights (K,) (GMR priors w_g), plus the
    time base (``"normalized"`` or ``"absolute"``) and its length in seconds, so GMR can be
    rerun from the artifact.
    """

    startprob: np.ndarray
    transmat: np.ndarray
    means: np.ndarray
    covars: np.ndarray
    time_means: np.ndarray
    time_vars: np.ndarray
    cross_covars: np.ndarray
    weights: np.ndarray
    time_base: str = "normalized"
    duration_s: float = 0.0

    def __post_init__(self):
        for name in _HMM_ARRAYS:
            setattr(self, name, _f8(getattr(self, name)))
        self.duration_s = float(self.duration_s)

    @property
    def n_states(self) -> int:
        return int(self.startprob.shape[0])

    @classmethod
    def from_estimator(cls, est: Any) -> "HMMParams":
        """From a fitted ``SpatioTemporalHMM`` (duck-typed: the kernel does not import learning)."""
        return cls(
            startprob=est.startprob_,
            transmat=est.transmat_,
            means=est.means_,
            covars=est.covars_,
            time_means=est.time_means_,
            time_vars=est.time_vars_,
            cross_covars=est.cross_covars_,
            weights=est.weights_,
            time_base=str(est.time_base),
            duration_s=float(est.duration_s_),
        )

    def _validate(self, n_features: int, what: str) -> None:
        k = self.n_states
        if self.startprob.ndim != 1 or k < 1:
            raise ModelFileError(
                f"inconsistent {what} HMM: startprob must be (K,) with K >= 1, got {self.startprob.shape}"
            )
        expected = {
            "transmat": (k, k),
            "means": (k, n_features),
            "covars": (k, n_features),
            "cross_covars": (k, n_features),
            "time_means": (k,),
            "time_vars": (k,),
            "weights": (k,),
        }
        for name, shape in expected.items():
            got = getattr(self, name).shape
            if got != shape:
                raise ModelFileError(f"inconsistent {what} HMM: {name} has shape {got}, expected {shape}")
        for name in _HMM_ARRAYS:
            if not np.isfinite(getattr(self, name)).all():
                raise ModelFileError(f"inconsistent {what} HMM: {name} contains NaN or inf")
        # probabilities and variances GMR divides by or takes the log of (eq. 2)
        for name, rows in (("startprob", self.startprob[None]), ("transmat", self.transmat)):
            if (rows < 0).any() or not np.allclose(rows.sum(axis=-1), 1.0, atol=PROBABILITY_TOLERANCE):
                raise ModelFileError(f"inconsistent {what} HMM: {name} is not a probability distribution "
                                     f"(entries >= 0, {'each row summing' if rows.shape[0] > 1 else 'summing'} to 1)")
        if (self.weights < 0).any() or not self.weights.sum() > 0:  # GMR's priors: normalised where used
            raise ModelFileError(f"inconsistent {what} HMM: weights must be >= 0, not all 0")
        for name in ("covars", "time_vars"):
            if not (getattr(self, name) > 0).all():
                raise ModelFileError(f"inconsistent {what} HMM: {name} must be > 0 (GMR divides by them)")
        if self.time_base not in ("normalized", "absolute", "aligned"):
            raise ModelFileError(f"inconsistent {what} HMM: unknown time base {self.time_base!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s >= 0):
            raise ModelFileError(f"inconsistent {what} HMM: duration_s must be >= 0, got {self.duration_s}")

    def _header(self) -> dict:
        return {"time_base": self.time_base, "duration_s": self.duration_s}


@dataclass(eq=False, kw_only=True)
class JointBaseline:
    """The joint-angle baseline of sec. III (eq. 29): HMM/GMR over the robot's joint angles.

    joint_names (J,), prototype theta^_t (T, J) in radians, variance (T, J) in rad^2, on the
    model's ``times_s``; ``hmm`` has D = J.
    """

    joint_names: list[str]
    prototype: np.ndarray
    variance: np.ndarray
    hmm: HMMParams

    def __post_init__(self):
        self.joint_names = [str(n) for n in self.joint_names]
        self.prototype = _f8(self.prototype)
        self.variance = _f8(self.variance)

    def _validate(self, n_frames: int) -> None:
        j = len(self.joint_names)
        if j == 0:
            raise ModelFileError("inconsistent joint baseline: no joint names")
        if len(set(self.joint_names)) != j:
            raise ModelFileError("inconsistent joint baseline: duplicate joint names")
        for name in ("prototype", "variance"):
            got = getattr(self, name).shape
            if got != (n_frames, j):
                raise ModelFileError(f"inconsistent joint baseline: {name} has shape {got}, expected {(n_frames, j)}")
            if not np.isfinite(getattr(self, name)).all():
                raise ModelFileError(f"inconsistent joint baseline: {name} contains NaN or inf")
        if not (self.variance > 0).all():
            raise ModelFileError("inconsistent joint baseline: variance must be positive")
        self.hmm._validate(j, "joint baseline")


@dataclass(eq=False, kw_only=True)
class MeshModel:
    """A learned task: distance-mesh prototype, variance and weights over time (eq. 1-4).

    n points, E edges, T frames, K HMM states. Attributes:
        robot: robot model name (e.g. ``"hrp4"``).
        scenario: task name (e.g. ``"box"``, ``"clap"``).
        point_names (n,): the mesh points (robot links / human keypoints, object points).
        point_kinds (n,): ``"robot"`` or ``"object"`` per point.
        edges (E, 2) int64: point index pairs, one per distance-mesh element.
        edge_fixed (E,) bool: True for edges left out of the cost c_cf (distances the
            robot's geometry holds constant); their weight is 0.
        rate_hz: sample rate of the time axis.
        times_s (T,): time stamps of the rows below (s, from 0, increasing).
        prototype (T, E): d^_t, metres.
        variance (T, E): the diagonal of S_t (eq. 2), m^2.
        weights (T, E): W_t = f(S_t^-1) (eq. 4), dimensionless, >= 0.
        hmm: :class:`HMMParams` of the distance-mesh model (D = E).
        joint_baseline: :class:`JointBaseline` or None.
        object_trajectory (T, O, 3) or None: the object points' prototype trajectory (GMR
            mean over the demonstrations, m, in the heading-normalised frame: the human faced
            +x with the feet's midpoint at the origin), where a reproduction puts the objects
            when they are not moved.
        mean_points (n, 3) or None: each point's mean position over the demonstrations (m,
            same frame; the robot's points where the retargeting put them), whose differences
            give the spring selection its edge directions (eq. 23-28). None in older models:
            the selection then rebuilds them from the prototype by multidimensional scaling.
        metadata: JSON-serialisable training metadata (see :func:`training_metadata`).
        schema_version: format version (written as given; must be supported).

    Arrays are coerced to float64 / int64 / bool on construction, and the whole model is
    validated (:class:`ModelFileError` on inconsistency).
    """

    robot: str
    scenario: str
    point_names: list[str]
    point_kinds: list[str]
    edges: np.ndarray
    edge_fixed: np.ndarray
    rate_hz: float
    times_s: np.ndarray
    prototype: np.ndarray
    variance: np.ndarray
    weights: np.ndarray
    hmm: HMMParams
    joint_baseline: JointBaseline | None = None
    object_trajectory: np.ndarray | None = None
    mean_points: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION

    def __post_init__(self):
        self.point_names = [str(n) for n in self.point_names]
        self.point_kinds = [str(k) for k in self.point_kinds]
        edges = np.asarray(self.edges)
        if edges.size and not np.issubdtype(edges.dtype, np.integer):
            raise ModelFileError(f"inconsistent model: edges must be integers, got dtype {edges.dtype}")
        self.edges = np.ascontiguousarray(edges, dtype=_DTYPES[_I8])
        fixed = np.asarray(self.edge_fixed)
        if fixed.dtype != bool:
            raise ModelFileError(f"inconsistent model: edge_fixed must be bool, got dtype {fixed.dtype}")
        self.edge_fixed = np.ascontiguousarray(fixed, dtype=_DTYPES[_B1])
        self.rate_hz = float(self.rate_hz)
        self.times_s = _f8(self.times_s)
        self.prototype = _f8(self.prototype)
        self.variance = _f8(self.variance)
        self.weights = _f8(self.weights)
        if self.object_trajectory is not None:
            self.object_trajectory = _f8(self.object_trajectory)
        if self.mean_points is not None:
            self.mean_points = _f8(self.mean_points)
        self.schema_version = int(self.schema_version)
        self.validate()

    # ------------------------------------------------------------------ shape helpers
    @property
    def n_points(self) -> int:
        return len(self.point_names)

    @property
    def n_edges(self) -> int:
        return int(self.edges.shape[0])

    @property
    def n_frames(self) -> int:
        return int(self.times_s.shape[0])

    def summary(self) -> dict:
        """What ``motionmesh model info`` prints; ranges are over the edges in the cost."""
        used = ~self.edge_fixed
        var = self.variance[:, used] if used.any() else self.variance
        w = self.weights[:, used] if used.any() else self.weights
        demos = self.metadata.get("demonstrations", [])
        return {
            "schema_version": self.schema_version,
            "model_id": self.model_id,
            "robot": self.robot,
            "scenario": self.scenario,
            "n_points": self.n_points,
            "n_object_points": sum(k == "object" for k in self.point_kinds),
            "n_edges": self.n_edges,
            "n_edges_fixed": int(self.edge_fixed.sum()),
            "n_frames": self.n_frames,
            "rate_hz": self.rate_hz,
            "duration_s": float(self.times_s[-1] - self.times_s[0]),
            "n_states": self.hmm.n_states,
            "n_demonstrations": len(demos) if isinstance(demos, list) else None,
            "variance_min": float(var.min()),
            "variance_max": float(var.max()),
            "weight_min": float(w.min()),
            "weight_max": float(w.max()),
            "has_joint_baseline": self.joint_baseline is not None,
            **({"state_selection": self.metadata["state_selection"]} if "state_selection" in self.metadata else {}),
        }

    @property
    def model_id(self) -> str:
        """sha256 (hex) of the encoded model: equal ids mean byte-identical artifacts.

        Computed on demand from :meth:`to_bytes` (tens of ms for a full 496-edge model).
        """
        return self.to_bytes()[-_DIGEST_SIZE:].hex()

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        """Raise :class:`ModelFileError` unless names, shapes and values are consistent."""
        if not isinstance(self.robot, str) or not self.robot:
            raise ModelFileError("inconsistent model: robot name must be a non-empty string")
        if not isinstance(self.scenario, str) or not self.scenario:
            raise ModelFileError("inconsistent model: scenario must be a non-empty string")
        n = self.n_points
        if n < 2:
            raise ModelFileError(f"inconsistent model: a distance mesh needs at least 2 points, got {n}")
        if len(set(self.point_names)) != n:
            raise ModelFileError("inconsistent model: duplicate point names")
        if len(self.point_kinds) != n:
            raise ModelFileError(f"inconsistent model: {len(self.point_kinds)} point kinds for {n} points")
        bad_kinds = sorted(set(self.point_kinds) - set(POINT_KINDS))
        if bad_kinds:
            raise ModelFileError(f"inconsistent model: unknown point kind(s) {bad_kinds}, expected {POINT_KINDS}")
        if self.edges.ndim != 2 or self.edges.shape[1] != 2 or self.edges.shape[0] < 1:
            raise ModelFileError(f"inconsistent model: edges must be (E, 2) with E >= 1, got {self.edges.shape}")
        if (self.edges < 0).any() or (self.edges >= n).any():
            raise ModelFileError(f"inconsistent model: edge point index outside [0, {n})")
        if (self.edges[:, 0] == self.edges[:, 1]).any():
            raise ModelFileError("inconsistent model: an edge joins a point to itself")
        e = self.n_edges
        if self.edge_fixed.shape != (e,):
            raise ModelFileError(f"inconsistent model: edge_fixed has shape {self.edge_fixed.shape}, expected {(e,)}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ModelFileError(f"inconsistent model: rate_hz must be positive, got {self.rate_hz}")
        if self.times_s.ndim != 1 or self.times_s.shape[0] < 1:
            raise ModelFileError(f"inconsistent model: times_s must be (T,) with T >= 1, got {self.times_s.shape}")
        if not np.isfinite(self.times_s).all() or (np.diff(self.times_s) <= 0).any():
            raise ModelFileError("inconsistent model: times_s must be finite and strictly increasing")
        t = self.n_frames
        for name in ("prototype", "variance", "weights"):
            arr = getattr(self, name)
            if arr.shape != (t, e):
                raise ModelFileError(f"inconsistent model: {name} has shape {arr.shape}, expected {(t, e)}")
            if not np.isfinite(arr).all():
                raise ModelFileError(f"inconsistent model: {name} contains NaN or inf")
        if not (self.variance > 0).all():
            raise ModelFileError("inconsistent model: variance must be positive")
        if (self.weights < 0).any():
            raise ModelFileError("inconsistent model: weights must be non-negative")
        if (self.weights[:, self.edge_fixed] != 0).any():
            raise ModelFileError("inconsistent model: edges left out of the cost (edge_fixed) must have weight 0")
        if not isinstance(self.hmm, HMMParams):
            raise ModelFileError("inconsistent model: hmm must be HMMParams")
        self.hmm._validate(e, "distance-mesh")
        if self.joint_baseline is not None:
            if not isinstance(self.joint_baseline, JointBaseline):
                raise ModelFileError("inconsistent model: joint_baseline must be JointBaseline or None")
            self.joint_baseline._validate(t)
        if self.object_trajectory is not None:
            shape = (t, sum(k == "object" for k in self.point_kinds), 3)
            if self.object_trajectory.shape != shape:
                raise ModelFileError(
                    f"inconsistent model: object_trajectory has shape {self.object_trajectory.shape}, expected {shape}")
            if not np.isfinite(self.object_trajectory).all():
                raise ModelFileError("inconsistent model: object_trajectory contains NaN or inf")
        if self.mean_points is not None:
            if self.mean_points.shape != (n, 3):
                raise ModelFileError(
                    f"inconsistent model: mean_points has shape {self.mean_points.shape}, expected {(n, 3)}")
            if not np.isfinite(self.mean_points).all():
                raise ModelFileError("inconsistent model: mean_points contains NaN or inf")
        if not isinstance(self.metadata, dict):
            raise ModelFileError("inconsistent model: metadata must be a dict")

    # ------------------------------------------------------------------ encoding
    def _arrays(self) -> list[tuple[str, np.ndarray]]:
        out = [
            ("edges", self.edges),
            ("edge_fixed", self.edge_fixed),
            ("times_s", self.times_s),
            ("prototype", self.prototype),
            ("variance", self.variance),
            ("weights", self.weights),
        ]
        out += [(f"hmm.{n}", getattr(self.hmm, n)) for n in _HMM_ARRAYS]
        jb = self.joint_baseline
        if jb is not None:
            out += [("joint.prototype", jb.prototype), ("joint.variance", jb.variance)]
            out += [(f"joint.hmm.{n}", getattr(jb.hmm, n)) for n in _HMM_ARRAYS]
        if self.object_trajectory is not None:
            out.append(("object_trajectory", self.object_trajectory))
        if self.mean_points is not None:
            out.append(("mean_points", self.mean_points))
        return out

    def to_bytes(self) -> bytes:
        """The artifact's bytes (the file content, also what goes over the network)."""
        self.validate()
        if self.schema_version not in SUPPORTED_SCHEMA_VERSIONS:
            raise ModelFileError(
                f"cannot write schema version {self.schema_version} (supported: {_supported()})"
            )
        return _encode(self)

    @classmethod
    def from_bytes(cls, data: bytes | bytearray | memoryview, source: str = "model bytes") -> "MeshModel":
        """Decode :meth:`to_bytes` output; ``source`` names the origin in error messages."""
        return _decode(bytes(data), source)


def artifact_id(data: bytes) -> str:
    """The :attr:`MeshModel.model_id` of an artifact's bytes, read from its trailing sha256
    (:meth:`MeshModel.from_bytes` checks it) instead of encoding the model again (tens of ms,
    much of it holding the GIL)."""
    return bytes(data[-_DIGEST_SIZE:]).hex()


def _encode(model: MeshModel) -> bytes:
    """Encode without validating (tests use it to craft inconsistent but checksummed files)."""
    arrays = model._arrays()
    specs = []
    blobs = []
    for name, arr in arrays:
        arr = np.asarray(arr)
        dtype = {"f": _F8, "i": _I8, "u": _I8, "b": _B1}.get(arr.dtype.kind)
        if dtype is None:
            raise ModelFileError(f"inconsistent model: {name} has unsupported dtype {arr.dtype}")
        a = np.ascontiguousarray(arr, dtype=_DTYPES[dtype])
        specs.append([name, dtype, list(a.shape)])
        blobs.append(a.tobytes(order="C"))
    jb = model.joint_baseline
    header = {
        "format": "motionmesh-model",
        "robot": model.robot,
        "scenario": model.scenario,
        "point_names": list(model.point_names),
        "point_kinds": list(model.point_kinds),
        "rate_hz": model.rate_hz,
        "hmm": model.hmm._header(),
        "joint_baseline": None if jb is None else {"joint_names": list(jb.joint_names), "hmm": jb.hmm._header()},
        "metadata": model.metadata,
        "arrays": specs,
    }
    try:
        header_bytes = json.dumps(
            header, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=False
        ).encode("utf-8")
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"model metadata is not JSON-serialisable: {exc}") from None
    body = b"".join([_PREFIX.pack(MAGIC, model.schema_version, len(header_bytes)), header_bytes, *blobs])
    return body + hashlib.sha256(body).digest()


def _supported() -> str:
    return ", ".join(str(v) for v in SUPPORTED_SCHEMA_VERSIONS)


def _payload_size(header: Any) -> int | None:
    """Payload bytes the header describes, or None if it is not a well-formed header."""
    try:
        total = 0
        for name, dtype, shape in header["arrays"]:
            if dtype not in _DTYPES or not all(isinstance(s, int) and s >= 0 for s in shape):
                return None
            total += _DTYPES[dtype].itemsize * math.prod(shape)
        return total
    except (KeyError, TypeError, ValueError):
        return None


#: The largest model a decoder takes, bytes (the box model is 15 MB; a 10-minute task at 200 Hz
#: with 500 edges about 1.5 GB would be no task this tool learns from a few demonstrations).
MAX_MODEL_BYTES = 512 * 2**20
#: The largest JSON header, bytes (names, metadata, a scenario file of at most 64 kB).
MAX_HEADER_BYTES = 4 * 2**20
#: The deepest nesting of the header's JSON (ours is 4 deep; Python's parser recurses per level).
MAX_HEADER_DEPTH = 32


def _depth(text: str) -> int:
    """How deep ``text``'s JSON nests, counted on its brackets outside strings (before parsing:
    a deeply nested header must not reach the recursive parser)."""
    depth = deepest = 0
    in_string = escaped = False
    for char in text:
        if in_string:
            if escaped:
                escaped = False
            elif char == "\\":
                escaped = True
            elif char == '"':
                in_string = False
        elif char == '"':
            in_string = True
        elif char in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif char in "]}":
            depth -= 1
    return deepest


def _decode(data: bytes, source: str) -> MeshModel:
    """The model in ``data``; every failure, whatever the bytes, a :class:`ModelFileError`."""
    try:
        return _decode_checked(data, source)
    except ModelFileError:
        raise
    except Exception as exc:  # noqa: BLE001 - hostile bytes must not raise anything else
        raise ModelFileError(f"{source}: inconsistent model file ({type(exc).__name__}: {str(exc)[:200]})") from None


def _decode_checked(data: bytes, source: str) -> MeshModel:
    n = len(data)
    if n > MAX_MODEL_BYTES:
        raise ModelFileError(f"{source}: {n} bytes, more than a model may have ({MAX_MODEL_BYTES} bytes)")
    if n == 0:
        raise ModelFileError(f"{source}: empty file, not a motionmesh model")
    if n < len(MAGIC):
        if MAGIC.startswith(data):
            raise ModelFileError(f"{source}: truncated model file ({n} bytes)")
        raise ModelFileError(f"{source}: not a motionmesh model file (bad magic)")
    if data[: len(MAGIC)] != MAGIC:
        raise ModelFileError(f"{source}: not a motionmesh model file (bad magic)")
    if n < _PREFIX.size:
        raise ModelFileError(f"{source}: truncated model file ({n} bytes)")
    _, version, header_len = _PREFIX.unpack_from(data)
    if version not in SUPPORTED_SCHEMA_VERSIONS:
        raise ModelFileError(
            f"{source}: unsupported model schema version {version} (supported: {_supported()})"
        )
    if header_len > MAX_HEADER_BYTES:
        raise ModelFileError(f"{source}: inconsistent model file: a {header_len}-byte header (at most "
                             f"{MAX_HEADER_BYTES})")
    header_end = _PREFIX.size + header_len
    if header_end + _DIGEST_SIZE > n:
        raise ModelFileError(
            f"{source}: truncated model file: header alone needs {header_end + _DIGEST_SIZE} bytes, file has {n}"
        )
    # The header is parsed before the checksum is checked only to tell truncation (size
    # short of what the header describes) from tampering; nothing is used unless it passes.
    try:
        text = data[_PREFIX.size : header_end].decode("utf-8")
        header = json.loads(text) if _depth(text) <= MAX_HEADER_DEPTH else None
    except (UnicodeDecodeError, ValueError, RecursionError):
        header = None
    payload = _payload_size(header) if isinstance(header, dict) else None
    expected = None if payload is None else header_end + payload + _DIGEST_SIZE
    if expected is not None and n < expected:
        raise ModelFileError(f"{source}: truncated model file: expected {expected} bytes, file has {n}")
    # a view, not a 14 MB copy: hashlib hashes it without the GIL, a copy would hold it
    if hashlib.sha256(memoryview(data)[:-_DIGEST_SIZE]).digest() != data[-_DIGEST_SIZE:]:
        raise ModelFileError(f"{source}: checksum mismatch: the model file is corrupted or was modified")
    if expected is None:
        raise ModelFileError(f"{source}: inconsistent model file: malformed header")
    if n != expected:
        raise ModelFileError(
            f"{source}: inconsistent model file: header describes {expected} bytes, file has {n}"
        )

    arrays: dict[str, np.ndarray] = {}
    offset = header_end
    for name, dtype, shape in header["arrays"]:
        dt = _DTYPES[dtype]
        size = dt.itemsize * math.prod(shape)
        arrays[name] = np.frombuffer(data, dtype=dt, count=math.prod(shape), offset=offset).reshape(shape).copy()
        offset += size

    try:
        return _build(header, arrays, version)
    except ModelFileError as exc:
        raise ModelFileError(f"{source}: {exc}") from None
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError) as exc:
        raise ModelFileError(f"{source}: inconsistent model file: missing or malformed field {exc}") from None


def _build(header: dict, arrays: dict[str, np.ndarray], version: int) -> MeshModel:
    def hmm(prefix: str, meta: dict) -> HMMParams:
        return HMMParams(
            **{n: arrays[f"{prefix}{n}"] for n in _HMM_ARRAYS},
            time_base=meta["time_base"],
            duration_s=meta["duration_s"],
        )

    jb_meta = header["joint_baseline"]
    joint = None
    if jb_meta is not None:
        joint = JointBaseline(
            joint_names=jb_meta["joint_names"],
            prototype=arrays["joint.prototype"],
            variance=arrays["joint.variance"],
            hmm=hmm("joint.hmm.", jb_meta["hmm"]),
        )
    return MeshModel(
        robot=header["robot"],
        scenario=header["scenario"],
        point_names=header["point_names"],
        point_kinds=header["point_kinds"],
        edges=arrays["edges"],
        edge_fixed=arrays["edge_fixed"],
        rate_hz=header["rate_hz"],
        times_s=arrays["times_s"],
        prototype=arrays["prototype"],
        variance=arrays["variance"],
        weights=arrays["weights"],
        hmm=hmm("hmm.", header["hmm"]),
        joint_baseline=joint,
        object_trajectory=arrays.get("object_trajectory"),
        mean_points=arrays.get("mean_points"),
        metadata=header["metadata"],
        schema_version=version,
    )


# ---------------------------------------------------------------------- files
def save_model(model: MeshModel, path: str | os.PathLike) -> Path:
    """Write ``model`` to ``path`` atomically and return the path.

    The bytes go to a temporary file in the same directory, are fsynced, and the temporary
    file is renamed over ``path`` (``os.replace``): readers see either the old file or the
    complete new one, never a half-written model. On any failure the temporary file is
    removed and an existing ``path`` is left untouched.
    """
    target = Path(path)
    data = model.to_bytes()
    parent = target.parent  # Path("m.mmodel").parent is Path("."): never empty
    if not parent.is_dir():
        raise ModelFileError(f"{target}: cannot write model file: directory {parent} does not exist")
    if target.is_dir():
        raise ModelFileError(f"{target}: cannot write model file: it is a directory")
    try:
        write_atomic(target, data)
    except OSError as exc:
        raise ModelFileError(f"{target}: cannot write model file: {exc.strerror or exc}") from None
    return target


def load_model(path: str | os.PathLike) -> MeshModel:
    """Read and verify a model file written by :func:`save_model`."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise ModelFileError(f"{p}: model file not found") from None
    except IsADirectoryError:
        raise ModelFileError(f"{p}: is a directory, not a model file") from None
    except OSError as exc:
        raise ModelFileError(f"{p}: cannot read model file: {exc.strerror or exc}") from None
    return _decode(data, str(p))


def training_metadata(
    demo_paths: list[str],
    frames: list[int],
    seeds: dict | int | None = None,
    settings: dict | None = None,
    created: _dt.datetime | None = None,
    **extra: Any,
) -> dict:
    """The training metadata dict for :attr:`MeshModel.metadata`.

    Keys: ``demo_paths``, ``demo_count``, ``demo_frames``, ``seeds``, ``settings``,
    ``created`` (ISO 8601 UTC), ``software`` (``motionmesh <version>``), plus ``extra``.
    Values must be JSON-serialisable.
    """
    from motionmesh import __version__

    when = created or _dt.datetime.now(_dt.timezone.utc)
    if when.tzinfo is None:
        when = when.replace(tzinfo=_dt.timezone.utc)
    meta = {
        "demo_paths": [str(p) for p in demo_paths],
        "demo_count": len(demo_paths),
        "demo_frames": [int(f) for f in frames],
        "seeds": seeds,
        "settings": settings or {},
        "created": when.astimezone(_dt.timezone.utc).isoformat(),
        "software": f"motionmesh {__version__}",
    }
    meta.update(extra)
    return meta
