"""Acclaim ASF (skeleton) + AMC (motion) reader, as written by Vicon and the CMU mocap database.

An ``.amc`` and its ``.asf`` are one demonstration. Conventions used (Acclaim spec, read the
way CMU's own viewer does):

* ``:units length L``: every length in both files (bone ``length``, root ``position``, AMC
  root translations) is a file value v standing for ``v / L`` length units. CMU writes
  ``length 0.45`` and means inches: 1 file unit = 1/0.45 inch = 5.64 cm. ``units="auto"``
  then picks the length unit (m, cm, mm, in) that gives an adult height, which is inches for
  CMU files; an explicit ``units`` names the unit of ``v / L``.
* ``:units angle deg|rad`` sets the unit of ``axis``/``orientation``; the AMC's ``:DEGREES`` or
  ``:RADIANS`` line, when present, sets the unit of the motion values (else the ASF's).
* ``axis ax ay az XYZ``: the bone's local frame C, rotations about the fixed axes in the order
  written (``XYZ``: x first, ``C = Rz Ry Rx`` for column vectors). A bone's AMC values rotate
  about C's axes in the ``dof`` order, also x first for ``rx ry rz``: ``M = Rz Ry Rx``.
* Global rotation of a bone: ``R = R_parent C M C^-1`` (root: ``C M C^-1`` with C from
  ``orientation`` and M from the AMC in ``order``); its far end is
  ``start + length * R @ direction``, its start is its parent's end (the root's position).
* Point names: ``root``; a bone's name is its start (the joint it turns about), ``<bone>/end``
  its far end (``head/end`` = head top, ``ltoes/end`` = toe tip).
* AMC carries no rate: 120 Hz (the CMU capture rate) unless ``rate_hz`` is given.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from learning.demonstration import Demonstration
from learning.demos.skeleton_map import (
    UNIT_SCALES_M,
    MappedKeypoints,
    PosedSkeleton,
    read_text_file,
    skeleton_to_keypoints,
    to_demonstration,
)
from motionmesh.errors import DemonstrationError

#: CMU captured at 120 Hz; AMC files do not say.
DEFAULT_AMC_RATE_HZ = 120.0
#: Lengths after ``/ L`` are in a plain unit; CMU's 1/0.45 inch is already undone by ``L``.
ASF_UNIT_SCALES_M = {k: v for k, v in UNIT_SCALES_M.items() if k != "cmu"}

_ROT_DOFS = ("rx", "ry", "rz")


@dataclass
class AsfBone:
    """One ``:bonedata`` entry (lengths already divided by ``:units length``)."""

    name: str
    direction: np.ndarray
    length: float
    axis: np.ndarray  # angles, in the ASF's angle unit
    axis_order: str
    dof: list[str] = field(default_factory=list)
    parent: str = ""


@dataclass(frozen=True)
class AsfSkeleton:
    """A parsed ASF: bones in parent-before-child order, root data, units."""

    bones: list[AsfBone]
    root_order: list[str]
    root_axis_order: str
    root_position: np.ndarray
    root_orientation: np.ndarray
    length_unit: float
    angle_deg: bool
    source: str


def _sections(text: str) -> list[tuple[str, list[tuple[int, str]]]]:
    sections: list[tuple[str, list[tuple[int, str]]]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith(":"):
            word, _, rest = line.partition(" ")
            sections.append((word[1:].lower(), [(lineno, rest.strip())] if rest.strip() else []))
        elif sections:
            sections[-1][1].append((lineno, line))
        else:
            return []
    return sections


def _floats(values: list[str], n: int, where: str, what: str) -> np.ndarray:
    try:
        out = np.array([float(v) for v in values[:n]])
    except ValueError:
        out = np.array([])
    if len(out) != n:
        raise DemonstrationError(f"{where}: {what} needs {n} numbers, got {' '.join(values)!r}")
    return out


def parse_asf(path: str | Path) -> AsfSkeleton:
    """Parse an ASF file; problems are :class:`DemonstrationError` naming file and line."""
    source = str(path)
    text = read_text_file(path, "ASF skeleton")
    sections = _sections(text)
    names = {name for name, _ in sections}
    if not sections or not {"root", "bonedata", "hierarchy"} <= names:
        missing = sorted({"root", "bonedata", "hierarchy"} - names)
        raise DemonstrationError(f"{source}: not an ASF skeleton (no :{', :'.join(missing) or 'sections'})")
    body = {name: lines for name, lines in sections}

    length_unit, angle_deg = 1.0, True
    for lineno, line in body.get("units", []):
        key, *vals = line.split()
        if key.lower() == "length" and vals:
            try:
                length_unit = float(vals[0])
            except ValueError:
                raise DemonstrationError(f"{source}: line {lineno}: bad :units length {vals[0]!r}") from None
            if not length_unit > 0:
                raise DemonstrationError(f"{source}: line {lineno}: :units length must be positive")
        elif key.lower() == "angle" and vals:
            if vals[0].lower() not in ("deg", "rad"):
                raise DemonstrationError(f"{source}: line {lineno}: :units angle must be deg or rad, got {vals[0]!r}")
            angle_deg = vals[0].lower() == "deg"

    root = {}
    for lineno, line in body["root"]:
        key, *vals = line.split()
        root[key.lower()] = (lineno, vals)
    root_order = [v.lower() for v in root.get("order", (0, ["tx", "ty", "tz", "rx", "ry", "rz"]))[1]]
    bad = [t for t in root_order if t not in ("tx", "ty", "tz", "rx", "ry", "rz")]
    if bad:
        raise DemonstrationError(f"{source}: :root order has unknown token {bad[0]!r}")
    root_axis = root.get("axis", (0, ["XYZ"]))[1]
    root_axis_order = (root_axis[0] if root_axis else "XYZ").lower()
    pos_line, pos_vals = root.get("position", (0, ["0", "0", "0"]))
    ori_line, ori_vals = root.get("orientation", (0, ["0", "0", "0"]))
    root_position = _floats(pos_vals, 3, f"{source}: line {pos_line}", ":root position") / length_unit
    root_orientation = _floats(ori_vals, 3, f"{source}: line {ori_line}", ":root orientation")

    bones: dict[str, AsfBone] = {}
    current: dict | None = None
    for lineno, line in body["bonedata"]:
        word, *vals = line.split()
        key = word.lower()
        where = f"{source}: line {lineno}"
        if key == "begin":
            current = {"line": lineno}
        elif key == "end":
            if current is None:
                raise DemonstrationError(f"{where}: 'end' without 'begin' in :bonedata")
            for needed in ("name", "direction", "length"):
                if needed not in current:
                    raise DemonstrationError(f"{source}: bone at line {current['line']} has no {needed}")
            axis, order = current.get("axis", (np.zeros(3), "xyz"))
            bones[current["name"]] = AsfBone(current["name"], current["direction"], current["length"] / length_unit,
                                             axis, order, current.get("dof", []))
            current = None
        elif current is None:
            if key.startswith("("):
                continue
            raise DemonstrationError(f"{where}: {word!r} outside a begin/end bone block")
        elif key == "name" and vals:  # a bare ``name`` line names nothing: "has no name" below
            current["name"] = vals[0]
        elif key == "direction":
            d = _floats(vals, 3, where, "direction")
            n = np.linalg.norm(d)
            current["direction"] = d / n if n > 0 else d
        elif key == "length":
            current["length"] = float(_floats(vals, 1, where, "length")[0])
        elif key == "axis":
            order = vals[3].lower() if len(vals) > 3 else "xyz"
            if sorted(order) != ["x", "y", "z"]:
                raise DemonstrationError(f"{where}: axis order must be a permutation of XYZ, got {vals[3]!r}")
            current["axis"] = (_floats(vals, 3, where, "axis"), order)
        elif key == "dof":
            dof = [v.lower() for v in vals]
            unknown = [d for d in dof if d not in ("rx", "ry", "rz", "tx", "ty", "tz", "l")]
            if unknown:
                raise DemonstrationError(f"{where}: unknown dof {unknown[0]!r}")
            current["dof"] = dof
        # id, limits, bodymass, cofmass: not needed for positions
    if current is not None:
        raise DemonstrationError(f"{source}: truncated ASF: bone at line {current['line']} has no 'end'")

    children: dict[str, list[str]] = {}
    for lineno, line in body["hierarchy"]:
        parts = line.split()
        parent, kids = parts[0], parts[1:]  # ``begin`` / ``end`` lines have no kids: they attach nothing
        for kid in kids:
            if kid not in bones:
                raise DemonstrationError(f"{source}: line {lineno}: :hierarchy names bone {kid!r}, not in :bonedata")
            if parent != "root" and parent not in bones:
                raise DemonstrationError(f"{source}: line {lineno}: :hierarchy names bone {parent!r}, not in :bonedata")
            bones[kid].parent = parent
        children.setdefault(parent, []).extend(kids)
    ordered: list[AsfBone] = []
    todo = list(children.get("root", []))
    while todo:
        name = todo.pop(0)
        ordered.append(bones[name])
        todo.extend(children.get(name, []))
    if not ordered:
        raise DemonstrationError(f"{source}: :hierarchy attaches no bone to the root")
    return AsfSkeleton(ordered, root_order, root_axis_order, root_position, root_orientation,
                       length_unit, angle_deg, source)


def parse_amc(path: str | Path, skeleton: AsfSkeleton) -> tuple[dict[str, np.ndarray], int]:
    """Per-bone AMC values (T, n_dof) (NaN for frames the file skips) and the frame count.

    Angles are returned in radians, translations divided by the length unit.
    """
    source = str(path)
    text = read_text_file(path, "AMC motion")
    dof_count = {b.name: len(b.dof) for b in skeleton.bones}
    dof_count["root"] = len(skeleton.root_order)
    angle_deg = skeleton.angle_deg
    frames: list[tuple[int, int, dict[str, list[float]]]] = []
    lines = text.splitlines()
    last_lineno = max((i for i, ln in enumerate(lines, 1) if ln.strip()), default=0)
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith(":"):
            word = line.split()[0].upper()
            if word == ":DEGREES":
                angle_deg = True
            elif word == ":RADIANS":
                angle_deg = False
            continue
        parts = line.split()
        if len(parts) == 1 and parts[0].isdigit():
            frames.append((int(parts[0]), lineno, {}))
            continue
        if not frames:
            raise DemonstrationError(f"{source}: line {lineno}: not an AMC file (expected a frame number, "
                                     f"found {line[:40]!r})")
        bone, values = parts[0], parts[1:]
        if bone not in dof_count:
            raise DemonstrationError(f"{source}: line {lineno}: bone {bone!r} is not in {skeleton.source} "
                                     f"(wrong .asf for this .amc?)")
        if len(values) != dof_count[bone]:
            if lineno == last_lineno and len(values) < dof_count[bone]:
                raise DemonstrationError(f"{source}: truncated AMC: frame {frames[-1][0]} ends mid-line "
                                         f"({bone} has {len(values)} of {dof_count[bone]} values)")
            raise DemonstrationError(f"{source}: line {lineno}: {bone} has {len(values)} values, "
                                     f"{skeleton.source} gives it {dof_count[bone]} dof")
        try:
            frames[-1][2][bone] = [float(v) for v in values]
        except ValueError:
            raise DemonstrationError(f"{source}: line {lineno}: {bone} values are not numbers") from None
    if not frames:
        raise DemonstrationError(f"{source}: no frames (not an AMC file?)")
    expected = {b for b, n in dof_count.items() if n > 0}
    # Bones with dof may be left out of an AMC altogether (held at zero), but not from some frames.
    first_bones = set().union(*(data for _, _, data in frames))
    for number, lineno, data in frames:
        lacking = first_bones - set(data)
        if lacking:
            if (number, lineno) == frames[-1][:2]:
                raise DemonstrationError(f"{source}: truncated AMC: last frame {number} lacks {', '.join(sorted(lacking))}")
            raise DemonstrationError(f"{source}: line {lineno}: frame {number} lacks {', '.join(sorted(lacking))}")
    if "root" not in first_bones and "root" in expected:
        raise DemonstrationError(f"{source}: frames carry no root values")
    numbers = [f[0] for f in frames]
    if any(b <= a for a, b in zip(numbers, numbers[1:])):
        raise DemonstrationError(f"{source}: frame numbers are not increasing")
    n_frames = numbers[-1] - numbers[0] + 1
    values = {b: np.full((n_frames, dof_count[b]), np.nan) for b in first_bones}
    for number, _, data in frames:
        for bone, vals in data.items():
            values[bone][number - numbers[0]] = vals
    angle = math.pi / 180.0 if angle_deg else 1.0
    for bone, arr in values.items():
        dofs = skeleton.root_order if bone == "root" else next(b.dof for b in skeleton.bones if b.name == bone)
        for k, d in enumerate(dofs):
            arr[:, k] *= angle if d.startswith("r") else 1.0 / skeleton.length_unit
    return values, n_frames


def _rotation(order: str, angles: np.ndarray) -> np.ndarray:
    """Rotations about fixed axes in ``order`` (lower case, first applied first), radians."""
    return Rotation.from_euler(order, angles).as_matrix()


def forward_kinematics(skeleton: AsfSkeleton, values: dict[str, np.ndarray], n_frames: int):
    """Joint names, positions (T, J, 3) and rest pose (J, 3), length units, file axes."""
    T = n_frames
    angle = math.pi / 180.0 if skeleton.angle_deg else 1.0
    root_vals = values.get("root", np.zeros((T, len(skeleton.root_order))))
    trans = np.zeros((T, 3))
    rot_axes, rot_cols = "", []
    for k, token in enumerate(skeleton.root_order):
        if token.startswith("t"):
            trans[:, "xyz".index(token[1])] = root_vals[:, k]
        else:
            rot_axes += token[1]
            rot_cols.append(k)
    c_root = _rotation(skeleton.root_axis_order, skeleton.root_orientation * angle)
    m_root = _rotation(rot_axes, root_vals[:, rot_cols]) if rot_axes else np.broadcast_to(np.eye(3), (T, 3, 3))
    rot = {"root": c_root @ m_root @ c_root.T}
    end = {"root": skeleton.root_position + trans}
    rest_end = {"root": skeleton.root_position.copy()}
    names, pos, rest = ["root"], [end["root"]], [rest_end["root"]]
    for bone in skeleton.bones:
        c = _rotation(bone.axis_order, bone.axis * angle)
        vals = values.get(bone.name)
        rot_dofs = [(k, d) for k, d in enumerate(bone.dof) if d in _ROT_DOFS]
        if vals is not None and rot_dofs:
            m = _rotation("".join(d[1] for _, d in rot_dofs), vals[:, [k for k, _ in rot_dofs]])
            local = c @ m @ c.T
        else:
            local = np.broadcast_to(np.eye(3), (T, 3, 3))
        rot[bone.name] = rot[bone.parent] @ local
        start = end[bone.parent]
        end[bone.name] = start + bone.length * np.einsum("tij,j->ti", rot[bone.name], bone.direction)
        rest_end[bone.name] = rest_end[bone.parent] + bone.length * bone.direction
        names += [bone.name, f"{bone.name}/end"]
        pos += [start, end[bone.name]]
        rest += [rest_end[bone.parent], rest_end[bone.name]]
    return tuple(names), np.stack(pos, axis=1), np.stack(rest, axis=0)


def read_asf_amc(amc_path: str | Path, asf_path: str | Path, *, rate_hz: float | None = None) -> PosedSkeleton:
    """The posed skeleton of an AMC clip on its ASF skeleton (length units of the ASF, file axes)."""
    skeleton = parse_asf(asf_path)
    values, n_frames = parse_amc(amc_path, skeleton)
    ignored = sorted({d for b in skeleton.bones for d in b.dof if d not in _ROT_DOFS})
    if ignored:
        warnings.warn(f"{asf_path}: translation/length dof ({', '.join(ignored)}) are ignored", stacklevel=2)
    names, positions, rest = forward_kinematics(skeleton, values, n_frames)
    rate = float(rate_hz) if rate_hz is not None else DEFAULT_AMC_RATE_HZ
    if not rate > 0:
        raise DemonstrationError(f"{amc_path}: rate must be positive, got {rate_hz}")
    return PosedSkeleton(names, positions, rest, rate, str(amc_path))


def load_asf_amc(
    amc_path: str | Path,
    asf_path: str | Path,
    *,
    rate_hz: float | None = None,
    units: str = "auto",
    up_axis: str = "auto",
    name_map=None,
) -> tuple[Demonstration, MappedKeypoints]:
    """An ASF/AMC pair as a :class:`Demonstration` (metres, z up, ground z = 0, 120 Hz unless told)."""
    skel = read_asf_amc(amc_path, asf_path, rate_hz=rate_hz)
    mapped = skeleton_to_keypoints(skel, units=units, up_axis=up_axis, name_map=name_map,
                                   unit_scales=ASF_UNIT_SCALES_M)
    demo = to_demonstration(mapped, skel, "asf-amc", skeleton_file=str(asf_path),
                            rate_assumed=rate_hz is None)
    return demo, mapped
