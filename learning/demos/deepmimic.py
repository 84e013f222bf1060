"""DeepMimic motion clips (pybullet_data/data/motions/humanoid3d_*.txt): real human mocap.

A clip is JSON ``{"Loop": ..., "Frames": [[duration, root pos (3), root rot (w, x, y, z),
chest (4), neck (4), r_hip (4), r_knee (1), r_ankle (4), r_shoulder (4), r_elbow (1),
l_hip (4), l_knee (1), l_ankle (4), l_shoulder (4), l_elbow (1)], ...]}``: 44 numbers a
frame, Y up, quaternions w-first, each joint's rotation relative to its parent link, knees and
elbows one angle (rad) about their z axis. Positions come from forward kinematics of the
DeepMimic humanoid, ``pybullet_data/humanoid/humanoid.urdf`` (all joint origins have zero
rpy, so a link's frame is its parent's turned by the joint rotation).

Scale: the URDF is drawn 4x life size and pybullet's own DeepMimic environment loads it with
``globalScaling=0.25``; the clips' root translations are in that scaled metre (walking root
height 0.85 m, legs 0.83 m + 0.05 m foot). So the offsets below are the URDF's times 0.25,
which makes the subject 1.62 m tall (head top to sole, rest pose): an adult, and the only
scale consistent with the clips' own root motion.

Points read off the model (names are the URDF joint names plus points on links):
``thorax`` = chest-link centre, ``head`` = 0.1 m up the neck link (skull base), ``head_top``
= top of the head sphere, ``<side>_heel`` / ``<side>_toe`` = back and front of the foot box's
sole. Hands come from the generic rule (wrist extended along the forearm).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from learning.demonstration import Demonstration
from learning.demos.skeleton_map import (
    MappedKeypoints,
    PosedSkeleton,
    one_line,
    rate_from_period,
    read_text_file,
    resample_uniform,
    skeleton_to_keypoints,
    to_demonstration,
)
from motionmesh.errors import DemonstrationError

#: ``globalScaling`` of pybullet's DeepMimic environment: URDF units -> metres.
URDF_SCALE = 0.25
FRAME_WIDTH = 44

# Offsets in the parent link's frame, URDF units (humanoid.urdf joint origins and link shapes).
_CHEST_FROM_ROOT = (0.0, 0.944604, 0.0)
_NECK_FROM_CHEST = (0.0, 0.895576, 0.0)
_THORAX_IN_CHEST = (0.0, 0.48, 0.0)  # chest link's inertial/collision centre
_HEAD_IN_NECK = (0.0, 0.4, 0.0)  # ~0.1 m above the neck joint: base of the skull
_HEAD_TOP_IN_NECK = (0.0, 0.7 + 0.41, 0.0)  # head sphere centre + radius
_HIP_FROM_ROOT = {"right": (0.0, 0.0, 0.339548), "left": (0.0, 0.0, -0.339548)}
_KNEE_FROM_HIP = (0.0, -1.686184, 0.0)
_ANKLE_FROM_KNEE = (0.0, -1.63948, 0.0)
# Foot box: centre (0.18, -0.09, 0), size (0.708, 0.22, 0.36): sole at y = -0.2.
_HEEL_IN_ANKLE = (0.18 - 0.354, -0.2, 0.0)
_TOE_IN_ANKLE = (0.18 + 0.354, -0.2, 0.0)
_SHOULDER_FROM_CHEST = {"right": (-0.0962, 0.974, 0.73244), "left": (-0.0962, 0.974, -0.73244)}
_ELBOW_FROM_SHOULDER = (0.0, -1.099152, 0.0)
_WRIST_FROM_ELBOW = (0.0, -1.035788, 0.0)

# Column of each joint's data in a frame.
_COLUMNS = {
    "chest": 8, "neck": 12, "right_hip": 16, "right_knee": 20, "right_ankle": 21, "right_shoulder": 25,
    "right_elbow": 29, "left_hip": 30, "left_knee": 34, "left_ankle": 35, "left_shoulder": 39, "left_elbow": 43,
}


def _quat(frames: np.ndarray, col: int) -> np.ndarray:
    """(T, 3, 3) from w, x, y, z at ``col`` (scipy wants x, y, z, w)."""
    q = frames[:, col:col + 4]
    return Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()


def _rot_z(angle: np.ndarray) -> np.ndarray:
    return Rotation.from_euler("z", np.asarray(angle)[:, None]).as_matrix()


def _off(offset) -> np.ndarray:
    return np.asarray(offset, dtype=float) * URDF_SCALE


def _apply(rot: np.ndarray, offset) -> np.ndarray:
    return np.einsum("tij,j->ti", rot, _off(offset))


def parse_clip(path: str | Path) -> tuple[np.ndarray, dict]:
    """The (T, 44) frame array and the other JSON keys; rejects non-humanoid clips."""
    source = str(path)
    text = read_text_file(path, "DeepMimic motion (JSON)")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DemonstrationError(f"{source}: not a DeepMimic clip: invalid JSON ({one_line(exc)})") from None
    if not isinstance(data, dict) or not isinstance(data.get("Frames"), list):
        raise DemonstrationError(f"{source}: not a DeepMimic clip: no 'Frames' list")
    frames = data["Frames"]
    if not frames:
        raise DemonstrationError(f"{source}: DeepMimic clip has no frames")
    if not all(isinstance(f, list) for f in frames):
        raise DemonstrationError(f"{source}: not a DeepMimic humanoid clip: each frame must be a list of "
                                 f"{FRAME_WIDTH} numbers")
    widths = {len(f) for f in frames}
    if widths != {FRAME_WIDTH}:
        width = sorted(widths)[0]
        hint = (" (a laikago quadruped clip, not a human)" if "laikago" in Path(source).name.lower()
                or width == 20 else "")
        raise DemonstrationError(f"{source}: not a DeepMimic humanoid clip{hint}: frames have {width} values, "
                                 f"the humanoid needs {FRAME_WIDTH}")
    try:
        arr = np.array(frames, dtype=float)
    except (TypeError, ValueError):
        raise DemonstrationError(f"{source}: DeepMimic frames contain non-numbers") from None
    return arr, {k: v for k, v in data.items() if k != "Frames"}


def forward_kinematics(frames: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """Point names and (T, P, 3) positions (metres, Y up, DeepMimic's world) of the humanoid."""
    T = frames.shape[0]
    p_root = frames[:, 1:4]
    r_root = _quat(frames, 4)
    pts: dict[str, np.ndarray] = {"root": p_root}
    pts["chest"] = p_root + _apply(r_root, _CHEST_FROM_ROOT)
    r_chest = r_root @ _quat(frames, _COLUMNS["chest"])
    pts["thorax"] = pts["chest"] + _apply(r_chest, _THORAX_IN_CHEST)
    pts["neck"] = pts["chest"] + _apply(r_chest, _NECK_FROM_CHEST)
    r_neck = r_chest @ _quat(frames, _COLUMNS["neck"])
    pts["head"] = pts["neck"] + _apply(r_neck, _HEAD_IN_NECK)
    pts["head_top"] = pts["neck"] + _apply(r_neck, _HEAD_TOP_IN_NECK)
    for side in ("right", "left"):
        hip = p_root + _apply(r_root, _HIP_FROM_ROOT[side])
        r_hip = r_root @ _quat(frames, _COLUMNS[f"{side}_hip"])
        knee = hip + _apply(r_hip, _KNEE_FROM_HIP)
        r_knee = r_hip @ _rot_z(frames[:, _COLUMNS[f"{side}_knee"]])
        ankle = knee + _apply(r_knee, _ANKLE_FROM_KNEE)
        r_ankle = r_knee @ _quat(frames, _COLUMNS[f"{side}_ankle"])
        shoulder = pts["chest"] + _apply(r_chest, _SHOULDER_FROM_CHEST[side])
        r_shoulder = r_chest @ _quat(frames, _COLUMNS[f"{side}_shoulder"])
        elbow = shoulder + _apply(r_shoulder, _ELBOW_FROM_SHOULDER)
        r_elbow = r_shoulder @ _rot_z(frames[:, _COLUMNS[f"{side}_elbow"]])
        pts.update({
            f"{side}_hip": hip, f"{side}_knee": knee, f"{side}_ankle": ankle,
            f"{side}_heel": ankle + _apply(r_ankle, _HEEL_IN_ANKLE),
            f"{side}_toe": ankle + _apply(r_ankle, _TOE_IN_ANKLE),
            f"{side}_shoulder": shoulder, f"{side}_elbow": elbow,
            f"{side}_wrist": elbow + _apply(r_elbow, _WRIST_FROM_ELBOW),
        })
    names = tuple(pts)
    return names, np.stack([pts[n] for n in names], axis=1).reshape(T, len(names), 3)


def _identity_frame() -> np.ndarray:
    """A frame with every rotation zero and the root at the origin (the URDF's rest pose)."""
    quat = [1.0, 0.0, 0.0, 0.0]
    side = quat + [0.0] + quat + quat + [0.0]
    frame = np.array([0.0, 0.0, 0.0, 0.0] + quat + quat + quat + side + side)
    assert frame.size == FRAME_WIDTH
    return frame


def read_deepmimic(path: str | Path, *, rate_hz: float | None = None) -> tuple[PosedSkeleton, int]:
    """The posed humanoid of a clip, sampled uniformly (metres, Y up), and the file's frame count.

    The rate is 1 / the median frame duration (the last frame's duration is 0 in these
    files). Where a frame lasts longer than that (a dropped frame), the clip is resampled
    onto the uniform grid by linear interpolation of positions. ``rate_hz`` overrides the rate
    and treats the frames as uniformly spaced. Frames with non-numbers become gaps.
    """
    source = str(path)
    frames, _ = parse_clip(path)
    n_file = len(frames)
    bad = ~np.isfinite(frames[:, 1:]).all(axis=1)
    if bad.any():
        frames = frames.copy()
        frames[bad, 1:] = _identity_frame()[1:]
    try:
        names, positions = forward_kinematics(frames)
    except ValueError as exc:  # e.g. a zero quaternion
        raise DemonstrationError(f"{source}: invalid joint rotation in the clip ({one_line(exc)})") from None
    positions[bad] = np.nan
    rest = forward_kinematics(_identity_frame()[None])[1][0]
    durations = frames[:-1, 0] if n_file > 1 else frames[:, 0]
    if rate_hz is not None:
        rate = float(rate_hz)
        if not rate > 0:
            raise DemonstrationError(f"{source}: rate must be positive, got {rate_hz}")
    else:
        positive = durations[np.isfinite(durations) & (durations > 0)]
        if positive.size == 0:
            raise DemonstrationError(f"{source}: frame durations are all zero or missing")
        rate = rate_from_period(float(np.median(positive)), source, "frame duration")
        durations = np.where(np.isfinite(durations) & (durations > 0), durations, 1.0 / rate)
        if n_file > 1 and np.any(np.abs(durations - 1.0 / rate) > 0.05 / rate):
            times = np.concatenate([[0.0], np.cumsum(durations)])
            # Count the grid in the file's own period (the median duration): the files store
            # 1/30 s as 0.033332 and the rate is rounded to 30 Hz, so counting at the rounded
            # rate would lose the last frame. A grid point just past the end takes the last frame.
            n_new = int(np.floor(times[-1] / float(np.median(positive)) + 1e-6)) + 1
            positions = resample_uniform(times, positions, np.arange(n_new) / rate)
    return PosedSkeleton(names, positions, rest, rate, source), n_file


def load_deepmimic(
    path: str | Path,
    *,
    rate_hz: float | None = None,
    name_map=None,
) -> tuple[Demonstration, MappedKeypoints]:
    """A DeepMimic clip as a :class:`Demonstration` (metres, z up, ground z = 0, the clip's rate).

    Units and up axis are fixed by the format (metres after the 0.25 scale, Y up).
    ``original_frames`` is the file's frame count (it differs from ``frames`` only where a
    dropped frame was resampled).
    """
    skel, n_file = read_deepmimic(path, rate_hz=rate_hz)
    mapped = skeleton_to_keypoints(skel, units="m", up_axis="y", name_map=name_map or "deepmimic")
    demo = to_demonstration(mapped, skel, "deepmimic", original_frames=n_file, urdf_scale=URDF_SCALE)
    return demo, mapped
