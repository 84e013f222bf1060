"""Demonstration importers: BVH, ASF/AMC, DeepMimic, TRC objects, name maps, loader, errors.

Expected positions in the fixture tests are worked out by hand from the fixture files (see
the comments), not with the readers' code.
"""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pybullet_data
import pytest

from learning.demonstration import CANONICAL_KEYPOINTS
from learning.demos.bvh import read_bvh
from learning.demos.deepmimic import forward_kinematics as deepmimic_fk
from learning.demos.deepmimic import parse_clip
from learning.demos.loader import describe, find_demonstration_files, load_demonstration
from learning.demos.skeleton_map import (
    PosedSkeleton,
    load_skeleton_maps,
    skeleton_to_keypoints,
    up_rotation,
)
from motionmesh.errors import DemonstrationError

DATA = Path(__file__).parent / "data"
MOTIONS = Path(pybullet_data.getDataPath()) / "data" / "motions"
HUMAN_CLIPS = sorted(MOTIONS.glob("humanoid3d_*.txt"))
UPRIGHT_START = {"backflip", "cartwheel", "dance_a", "dance_b", "jump", "kick", "punch", "roll", "run",
                 "spin", "spinkick", "walk"}


def _yup_cm_to_zup_m(p_cm, ground_cm):
    """Hand mapping of a Y-up point in cm to Z-up metres: (x, y, z) -> (z, x, y - ground)."""
    x, y, z = p_cm
    return np.array([z, x, y - ground_cm]) / 100.0


# pose_cm_yup.bvh by hand, file cm (Y up). The posed frames (indices 1 and 2, the file's
# second and third rows): worked out in test_bvh_known_pose_cm_yup's docstring.
POSE_CM = {
    "pelvis": (10, 95, 20), "spine": (10, 115, 20), "chest": (10, 135, 20), "neck": (10, 150, 20),
    "head": (10, 160, 20), "l_shoulder": (10, 145, 2), "l_elbow": (10, 117, 2), "l_wrist": (10, 117, -23),
    "r_shoulder": (10, 145, 38), "r_elbow": (10, 145, 66), "r_wrist": (10, 145, 91),
    "l_hip": (10, 95, 10), "l_knee": (10, 50, 10), "l_ankle": (10, 5, 10), "l_toe": (30, -2, 10),
    "r_hip": (10, 95, 30), "r_knee": (10, 50, 30), "r_ankle": (10, 5, 30), "r_toe": (30, -2, 30),
}
# Index 0: the rest pose (the OFFSETs summed) with the root at (0, 100, 0).
REST_CM = {
    "pelvis": (0, 100, 0), "spine": (0, 120, 0), "chest": (0, 140, 0), "neck": (0, 155, 0), "head": (0, 165, 0),
    "l_shoulder": (18, 150, 0), "l_elbow": (46, 150, 0), "l_wrist": (71, 150, 0),
    "r_shoulder": (-18, 150, 0), "r_elbow": (-46, 150, 0), "r_wrist": (-71, 150, 0),
    "l_hip": (10, 100, 0), "l_knee": (10, 55, 0), "l_ankle": (10, 10, 0), "l_toe": (10, 3, 20),
    "r_hip": (-10, 100, 0), "r_knee": (-10, 55, 0), "r_ankle": (-10, 10, 0), "r_toe": (-10, 3, 20),
}
POSE_GROUND_CM = -2.0  # the toe tips of the posed frames: the lowest foot point of the clip


def _bvh_lines(name="pose_cm_yup.bvh"):
    return (DATA / name).read_text().splitlines()


def _motion_rows(name="pose_cm_yup.bvh"):
    lines = _bvh_lines(name)
    return lines[lines.index("MOTION") + 3:]


REST_ROW, POSE_ROW = _motion_rows()[:2]  # pose_cm_yup's rest frame at (0, 100, 0) and posed frame


def _with_root(row, x):
    """``row`` with the root's Xposition (first channel) replaced."""
    values = row.split()
    return " ".join([str(x)] + values[1:])


def _bvh_text(rows, frame_time="0.0333333"):
    """pose_cm_yup.bvh's HIERARCHY with other MOTION rows."""
    lines = _bvh_lines()
    head = lines[:lines.index("MOTION") + 1]
    return "\n".join(head + [f"Frames: {len(rows)}", f"Frame Time: {frame_time}"] + list(rows)) + "\n"


def _check_keypoints(demo, frame, table_cm, ground_cm=POSE_GROUND_CM, what=""):
    for name, p_cm in table_cm.items():
        np.testing.assert_allclose(demo.keypoint(name)[frame], _yup_cm_to_zup_m(p_cm, ground_cm), atol=1e-9,
                                   err_msg=f"{what} frame {frame} {name}")


def _lerp(a, b, w):
    return {k: tuple(np.add(a[k], w * np.subtract(b[k], a[k]))) for k in a}


def _shifted(table, dx):
    return {k: (p[0] + dx, p[1], p[2]) for k, p in table.items()}


# ------------------------------------------------------------------------------------ DeepMimic


def test_all_deepmimic_human_clips_import_with_plausible_bodies():
    assert len(HUMAN_CLIPS) == 15
    for clip in HUMAN_CLIPS:
        demo = load_demonstration(clip)
        name = clip.stem.replace("humanoid3d_", "")
        assert demo.source_format == "deepmimic"
        assert demo.keypoint_names == CANONICAL_KEYPOINTS
        assert np.isfinite(demo.keypoints).all()
        assert 1.5 <= demo.subject_height_m <= 1.9, name
        assert demo.rate_hz in (16.0, 24.0, 30.0, 60.0), (name, demo.rate_hz)
        assert demo.frames == demo.original_frames >= 20
        thigh = np.linalg.norm(demo.keypoint("l_knee") - demo.keypoint("l_hip"), axis=1)
        shank = np.linalg.norm(demo.keypoint("r_ankle") - demo.keypoint("r_knee"), axis=1)
        upper_arm = np.linalg.norm(demo.keypoint("l_elbow") - demo.keypoint("l_shoulder"), axis=1)
        assert np.all((thigh > 0.35) & (thigh < 0.5)), name
        assert np.all((shank > 0.35) & (shank < 0.5)), name
        assert np.all((upper_arm > 0.22) & (upper_arm < 0.35)), name
        feet = demo.keypoints[:, [demo.keypoint_names.index(k) for k in
                                  ("l_toe", "l_heel", "l_ankle", "r_toe", "r_heel", "r_ankle")], 2]
        assert feet.min() == pytest.approx(0.0, abs=1e-9), name  # lowest foot point of the clip on the ground
        head_over_pelvis = demo.keypoint("head")[:, 2] - demo.keypoint("pelvis")[:, 2]
        assert head_over_pelvis.max() > 0.1, name  # even crawling
        if name in UPRIGHT_START:
            assert head_over_pelvis[0] > 0.4, name
            assert feet[0].min() < 0.1, name  # on (or just above) the ground at the start
            assert demo.keypoint("head")[0, 2] > 1.2, name


def test_deepmimic_walk_details():
    demo = load_demonstration(MOTIONS / "humanoid3d_walk.txt")
    info = describe(demo)
    assert info["frames"] == 39 and info["rate_hz"] == 30.0 and info["format"] == "deepmimic"
    # Rest-pose height from the humanoid's offsets (deepmimic.py, URDF units x 0.25): the head
    # top is chest 0.944604 + neck 0.895576 + head-sphere top 0.7 + 0.41 above the root; the
    # sole is knee 1.686184 + ankle 1.63948 + foot-box sole 0.2 below the hips, which sit level
    # with the root. 0.25 x 6.47584 = 1.618961 m; describe() rounds to the millimetre.
    height = 0.25 * ((0.944604 + 0.895576 + 0.7 + 0.41) + (1.686184 + 1.63948 + 0.2))
    assert demo.subject_height_m == pytest.approx(height, abs=1e-9)
    assert info["subject_height_m"] == 1.619
    # 1 / the median frame duration (0.033332 s), rounded to a whole rate; 38 intervals.
    assert info["duration_s"] == pytest.approx(38 / 30.0)
    # Walking: the pelvis advances horizontally, the feet alternate.
    travel = np.linalg.norm(demo.keypoint("pelvis")[-1, :2] - demo.keypoint("pelvis")[0, :2])
    assert travel > 0.5
    # The left hip is on the subject's left: (left - right) x forward points up.
    left = demo.keypoint("l_hip")[0] - demo.keypoint("r_hip")[0]
    forward = demo.keypoint("l_toe")[0] - demo.keypoint("l_heel")[0]
    assert np.cross(forward, left)[2] > 0
    resampled = demo.resampled(200.0)
    assert resampled.frames == int(np.floor((demo.frames - 1) / 30.0 * 200 + 1e-9)) + 1
    # Units and axes are fixed by the format (metres after the 0.25 scale, Y up): asking for
    # others only warns.
    ignoring = r"humanoid3d_walk\.txt: DeepMimic clips are metres and Y up; ignoring units, up_axis"
    with pytest.warns(UserWarning, match=ignoring):
        forced = load_demonstration(MOTIONS / "humanoid3d_walk.txt", units="cm", up_axis="z")
    np.testing.assert_allclose(forced.keypoints, demo.keypoints)
    assert forced.metadata["units"] == "m" and forced.metadata["up_axis"] == "y"


def test_deepmimic_fk_matches_pybullet():
    pb = pytest.importorskip("pybullet")
    frames, _ = parse_clip(MOTIONS / "humanoid3d_cartwheel.txt")
    names, pos = deepmimic_fk(frames)
    client = pb.connect(pb.DIRECT)
    try:
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
        body = pb.loadURDF("humanoid/humanoid.urdf", globalScaling=0.25, useFixedBase=True,
                           flags=pb.URDF_MAINTAIN_LINK_ORDER, physicsClientId=client)
        joints = [pb.getJointInfo(body, j, physicsClientId=client)[1].decode()
                  for j in range(pb.getNumJoints(body, physicsClientId=client))]
        column = {"chest": 8, "neck": 12, "right_hip": 16, "right_knee": 20, "right_ankle": 21,
                  "right_shoulder": 25, "right_elbow": 29, "left_hip": 30, "left_knee": 34, "left_ankle": 35,
                  "left_shoulder": 39, "left_elbow": 43}
        for t in range(0, len(frames), 20):
            f = frames[t]
            pb.resetBasePositionAndOrientation(body, f[1:4], [f[5], f[6], f[7], f[4]], physicsClientId=client)
            for j, name in enumerate(joints):
                if name in column:
                    k = column[name]
                    value = [f[k]] if name.endswith(("knee", "elbow")) else [f[k + 1], f[k + 2], f[k + 3], f[k]]
                    pb.resetJointStateMultiDof(body, j, value, physicsClientId=client)
            for j, name in enumerate(joints):
                state = pb.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=client)
                if name in names:
                    np.testing.assert_allclose(pos[t, names.index(name)], state[4], atol=1e-5)
                if name.endswith("ankle"):  # toe: front of the foot box's sole, in the ankle frame
                    rot = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
                    toe = np.array(state[4]) + rot @ (0.25 * np.array([0.534, -0.2, 0.0]))
                    np.testing.assert_allclose(pos[t, names.index(name.replace("ankle", "toe"))], toe, atol=1e-5)
    finally:
        pb.disconnect(client)


def test_laikago_clip_is_rejected():
    with pytest.raises(DemonstrationError, match=r"laikago_walk\.txt.*laikago.*not a human"):
        load_demonstration(MOTIONS / "laikago_walk.txt")


def test_motions_folder_skips_laikago():
    with pytest.warns(UserWarning, match=r"laikago_walk\.txt: not a humanoid DeepMimic clip"):
        files = find_demonstration_files([MOTIONS])
    assert [f.name for f in files] == [c.name for c in HUMAN_CLIPS]


# ------------------------------------------------------------------------------------------ BVH


def test_bvh_known_pose_cm_yup():
    """pose_cm_yup.bvh, frame 2: root at (10, 95, 20) cm turned Yrotation 90; LeftArm Zrotation -90;
    LeftForeArm Zrotation 90 then Xrotation 90 (order matters: Rz Rx). By hand, in the file's
    Y-up cm (Ry(90): x -> -z, z -> x):
      LeftArm     = chest (10, 135, 20) + Ry90 (18, 10, 0)               = (10, 145, 2)
      LeftForeArm = + Ry90 Rz(-90) (28, 0, 0) = Ry90 (0, -28, 0)           = (10, 117, 2)
      LeftHand    = + Ry90 Rz(-90) Rz90 Rx90 (25, 0, 0) = Ry90 (25, 0, 0)  = (10, 117, -23)
      RightHand   = (10, 145, 20) + Ry90 (-18-28-25, 0, 0)... = (10, 145, 91)
      LeftToeBase end = (10, 95, 10) + Ry90 (0, -90-7, 15+5)               = (30, -2, 10)
    The lowest foot point over the clip is that toe, y = -2 cm -> ground."""
    demo = load_demonstration(DATA / "pose_cm_yup.bvh")
    assert demo.rate_hz == 30.0 and demo.frames == 3
    assert demo.metadata["units"] == "cm" and demo.metadata["up_axis"] == "y"
    assert demo.subject_height_m == pytest.approx(1.77)  # head top 180 cm - toe tip 3 cm
    _check_keypoints(demo, 1, POSE_CM)
    _check_keypoints(demo, 2, POSE_CM)
    # The file's first frame (index 0) is the rest pose at (0, 100, 0): the left wrist is out
    # along +x (the subject's left).
    _check_keypoints(demo, 0, REST_CM)
    # No finger joints: the palm centre is the wrist pushed 0.05 H along the forearm.
    np.testing.assert_allclose(demo.keypoint("l_hand")[1],
                               _yup_cm_to_zup_m((10, 117, -23 - 0.05 * 177), -2.0), atol=1e-9)
    # Heel: on the sole (the toe's height when standing), behind the ankle.
    heel0, toe0, ankle0 = (demo.keypoint(k)[0] for k in ("l_heel", "l_toe", "l_ankle"))
    assert heel0[0] < ankle0[0] < toe0[0]
    assert heel0[2] == pytest.approx(toe0[2], abs=0.01)


def test_bvh_explicit_units_and_axis_agree_with_auto():
    auto = load_demonstration(DATA / "pose_cm_yup.bvh")
    forced = load_demonstration(DATA / "pose_cm_yup.bvh", units="cm", up_axis="y")
    np.testing.assert_allclose(auto.keypoints, forced.keypoints)
    # Explicit units scale every length: the 177 cm figure read as mm, inches, CMU units, metres.
    for units, metres in (("mm", 0.001), ("in", 0.0254), ("cmu", 0.0254 / 0.45), ("m", 1.0)):
        demo = load_demonstration(DATA / "pose_cm_yup.bvh", units=units, up_axis="y")
        assert demo.metadata["units"] == units and demo.metadata["scale_m"] == metres
        assert demo.subject_height_m == pytest.approx(177 * metres), units
        # pelvis of frame 1: (10, 95, 20) file units, 97 above the ground (toe tip at -2)
        np.testing.assert_allclose(demo.keypoint("pelvis")[1], np.array([20, 10, 97]) * metres, atol=1e-12)
    with pytest.raises(DemonstrationError, match=r"pose_cm_yup\.bvh: unknown units 'furlong'"):
        load_demonstration(DATA / "pose_cm_yup.bvh", units="furlong")


def _scaled_bvh_text(factor):
    """pose_cm_yup.bvh with every length (OFFSETs, root positions) multiplied by ``factor``."""
    out = []
    lines = _bvh_lines()
    motion = lines.index("MOTION")
    for line in lines[:motion]:
        if line.strip().startswith("OFFSET"):
            indent = line[:len(line) - len(line.lstrip())]
            line = indent + "OFFSET " + " ".join(repr(float(v) * factor) for v in line.split()[1:])
        out.append(line)
    out += lines[motion:motion + 3]
    for row in lines[motion + 3:]:
        values = row.split()
        out.append(" ".join([repr(float(v) * factor) for v in values[:3]] + values[3:]))
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("units, per_cm", [("mm", 10.0), ("m", 0.01), ("in", 1 / 2.54), ("cm", 1.0)])
def test_bvh_auto_units_from_the_height(tmp_path, units, per_cm):
    """The same 177 cm skeleton written in mm, m, inches: auto units picks the unit that makes
    it 1.77 m tall and the keypoints are the hand-computed ones."""
    path = tmp_path / f"pose_{units}.bvh"
    path.write_text(_scaled_bvh_text(per_cm))
    demo = load_demonstration(path)
    assert demo.metadata["units"] == units
    assert demo.subject_height_m == pytest.approx(1.77)
    _check_keypoints(demo, 0, REST_CM, what=units)
    _check_keypoints(demo, 1, POSE_CM, what=units)


def test_bvh_frame_time_sets_the_rate(tmp_path):
    """Rate = 1 / Frame Time, rounded only when within 0.1 % of a whole rate (0.0333333 -> 30)."""
    for frame_time, rate in (("0.0333333", 30.0), ("0.03", 100.0 / 3.0), ("0.008", 125.0), ("0.5", 2.0)):
        path = tmp_path / "timed.bvh"
        path.write_text(_bvh_text([REST_ROW, POSE_ROW, POSE_ROW], frame_time))
        demo = load_demonstration(path)
        assert demo.rate_hz == pytest.approx(rate, rel=1e-12), frame_time
        assert demo.original_rate_hz == pytest.approx(rate, rel=1e-12)
        assert describe(demo)["duration_s"] == pytest.approx(2.0 / rate), frame_time
    assert load_demonstration(DATA / "pose_cm_yup.bvh").rate_hz == 30.0  # exactly: rounded
    overridden = load_demonstration(DATA / "pose_cm_yup.bvh", rate_hz=25.0)
    assert overridden.rate_hz == 25.0 and describe(overridden)["duration_s"] == pytest.approx(0.08)
    path.write_text(_bvh_text([REST_ROW], "0"))
    with pytest.raises(DemonstrationError, match=r"timed\.bvh: Frame Time must be a positive number of seconds, got 0"):
        load_demonstration(path)


def test_z_up_skeleton_gives_the_same_keypoints():
    """The same skeleton expressed Z-up (cyclic axis map) is detected and gives identical output."""
    yup = read_bvh(DATA / "pose_cm_yup.bvh")
    rot = up_rotation(1)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_allclose(rot @ [0, 1, 0], [0, 0, 1])
    zup = PosedSkeleton(yup.joint_names, yup.positions @ rot.T, yup.rest @ rot.T, yup.rate_hz, "zup")
    a = skeleton_to_keypoints(yup)
    b = skeleton_to_keypoints(zup)
    assert b.conversion.up_axis == "z"
    np.testing.assert_allclose(a.keypoints, b.keypoints, atol=1e-9)
    c = skeleton_to_keypoints(zup, up_axis="z")
    np.testing.assert_allclose(a.keypoints, c.keypoints, atol=1e-9)


def test_negative_y_up_bvh_is_turned_upright():
    """pose_cm_negy.bvh is pose_cm_yup.bvh turned upside down by a half turn about z: x and y
    of every OFFSET and root position negated, X and Y rotation channels negated (a half turn
    about z conjugates Rx(a) to Rx(-a), Ry(a) to Ry(-a), keeps Rz). In frame 0 the head top is
    at y = -180 cm and the ankles at y = -10: the file's up is -y. Up axis -y maps
    (x, y, z) -> (z, -x, -y) (Y up's (z, x, y) plus a half turn about the new x axis), which
    undoes the half turn exactly: the keypoints must be pose_cm_yup's, computed by hand
    (head 165 + 2 = 1.67 m above the ground in frame 0, feet on the ground in frame 1)."""
    for up in ("-y", " -Y ", "auto"):
        demo = load_demonstration(DATA / "pose_cm_negy.bvh", up_axis=up)
        assert demo.metadata["up_axis"] == "-y" and demo.metadata["units"] == "cm"
        assert demo.subject_height_m == pytest.approx(1.77)
        _check_keypoints(demo, 0, REST_CM, what=up)
        _check_keypoints(demo, 1, POSE_CM, what=up)
        assert demo.keypoint("head")[0, 2] == pytest.approx(1.67)
        assert demo.keypoint("l_toe")[1, 2] == pytest.approx(0.0, abs=1e-12)
    # Taken as +y it is upside down: the head is below the feet.
    with pytest.raises(DemonstrationError, match=r"pose_cm_negy\.bvh: the head is not above the feet"):
        load_demonstration(DATA / "pose_cm_negy.bvh", up_axis="y")


# A proper turn taking the Y-up skeleton's +y to the negative axis, and where the turned
# skeleton's keypoints end up relative to the Y-up ones (ref = (X, Y, Z)), by hand:
#   -x: Rz(90), (x, y, z) -> (-y, x, z). Up -x maps (a, b, c) -> (b, -c, -a), so a Y-up point
#       (x, y, z) lands on (x, -z, y), where Y up puts it on (z, x, y): (X, Y, Z) -> (Y, -X, Z).
#   -z: Rx(-90), (x, y, z) -> (x, z, -y). Up -z maps (a, b, c) -> (a, -b, -c): again (x, -z, y).
#   -y: Rz(180), (x, y, z) -> (-x, -y, z). Up -y maps (a, b, c) -> (c, -a, -b): (z, x, y) itself.
@pytest.mark.parametrize("up, turn, horizontal", [
    ("-x", [[0, -1, 0], [1, 0, 0], [0, 0, 1]], lambda X, Y: (Y, -X)),
    ("-z", [[1, 0, 0], [0, 0, 1], [0, -1, 0]], lambda X, Y: (Y, -X)),
    ("-y", [[-1, 0, 0], [0, -1, 0], [0, 0, 1]], lambda X, Y: (X, Y)),
])
def test_negative_up_axes_turn_the_skeleton_upright(up, turn, horizontal):
    yup = read_bvh(DATA / "pose_cm_yup.bvh")
    turn = np.array(turn, dtype=float)
    assert np.linalg.det(turn) == pytest.approx(1.0)
    np.testing.assert_allclose(turn @ [0, 1, 0], -np.eye(3)["xyz".index(up[1])])
    turned = PosedSkeleton(yup.joint_names, yup.positions @ turn.T, yup.rest @ turn.T, yup.rate_hz, "turned")
    ref = skeleton_to_keypoints(yup, up_axis="y").keypoints
    X, Y = horizontal(ref[..., 0], ref[..., 1])
    expected = np.stack([X, Y, ref[..., 2]], axis=-1)
    for forced in (up, "auto"):
        got = skeleton_to_keypoints(turned, up_axis=forced)
        assert got.conversion.up_axis == up
        assert np.linalg.det(got.conversion.rotation) == pytest.approx(1.0)
        assert got.height_m == pytest.approx(1.77)
        np.testing.assert_allclose(got.keypoints, expected, atol=1e-9)
        head = CANONICAL_KEYPOINTS.index("head")
        assert got.keypoints[0, head, 2] == pytest.approx(1.67)  # (165 + 2) cm above the toe tips


def test_cmu_and_mixamo_bvh_map():
    """By hand from the OFFSETs (frame 0 has every rotation zero, so it is the rest pose):
    cmu_names.bvh: head top (Head/end) 2.1 + 2.1 + 1.7 + 1.6 + 1.7 = 9.2 above the hips, toe tip
    (LeftToeBase/end) 1.8 + 6.6 + 6.9 + 0.5 = 15.8 below: 25 CMU units of 0.0254 / 0.45 m;
    thigh = |(2.4, -6.6, 0)|. mixamo_names.bvh (cm): head top 9 + 11 + 12 + 15 + 9 + 19 = 75
    above the hips, LeftToe_End 6 + 42 + 41 + 7 = 96 below: 1.71 m; thigh 42 cm."""
    cmu_unit = 0.0254 / 0.45
    cmu = load_demonstration(DATA / "cmu_names.bvh")
    assert cmu.metadata["skeleton_map"] == "cmu_bvh"
    assert cmu.metadata["units"] == "cmu"  # cgspeed's 1/0.45-inch unit
    assert cmu.subject_height_m == pytest.approx(25.0 * cmu_unit)
    assert cmu.rate_hz == 120.0  # Frame Time 0.0083333
    mixamo = load_demonstration(DATA / "mixamo_names.bvh")
    assert mixamo.metadata["skeleton_map"] == "mixamo"
    assert mixamo.metadata["units"] == "cm"
    assert mixamo.subject_height_m == pytest.approx(1.71)
    for demo, thigh in ((cmu, np.hypot(2.4, 6.6) * cmu_unit), (mixamo, 0.42)):
        assert demo.keypoint_names == CANONICAL_KEYPOINTS
        assert demo.keypoint("head")[0, 2] > demo.keypoint("chest")[0, 2] > demo.keypoint("pelvis")[0, 2]
        assert demo.keypoint("l_hip")[0, 1] > demo.keypoint("r_hip")[0, 1]  # left at +y
        assert np.linalg.norm(demo.keypoint("l_knee")[0] - demo.keypoint("l_hip")[0]) == pytest.approx(thigh)
    # Mixamo has finger joints: the palm centre is halfway between the wrist (LeftHand) and the
    # middle knuckle, LeftHandMiddle1 at OFFSET (9, 0, 0.5) cm: hand - wrist = (4.5, 0, 0.25) cm
    # in the file's Y-up axes, (0.25, 4.5, 0) cm Z up ((x, y, z) -> (z, x, y)); mirrored on the right.
    # The thumb is mapped (LeftHandThumb1, OFFSET (3, -1, 2.5) -> (2.5, 3, -1) cm).
    for side, sign in (("l", 1), ("r", -1)):
        wrist = mixamo.keypoint(f"{side}_wrist")[0]
        np.testing.assert_allclose(mixamo.keypoint(f"{side}_hand")[0] - wrist, [0.0025, sign * 0.045, 0.0], atol=1e-12)
        np.testing.assert_allclose(mixamo.keypoint(f"{side}_thumb")[0] - wrist, [0.025, sign * 0.03, -0.01],
                                   atol=1e-12)
    assert "l_thumb" not in mixamo.metadata["derived_keypoints"]
    assert "l_hand" in mixamo.metadata["derived_keypoints"]
    # cgspeed: knuckles = LeftHandIndex1, 0.7 along x from LeftHand (LeftFingerBase is on the
    # wrist): palm centre 0.35 units out along +y (Z up); LThumb sits on the wrist, so the thumb
    # is derived halfway between wrist and palm centre.
    wrist = cmu.keypoint("l_wrist")[0]
    np.testing.assert_allclose(cmu.keypoint("l_hand")[0] - wrist, [0.0, 0.35 * cmu_unit, 0.0], atol=1e-12)
    np.testing.assert_allclose(cmu.keypoint("l_thumb")[0] - wrist, [0.0, 0.175 * cmu_unit, 0.0], atol=1e-12)
    assert "l_thumb" in cmu.metadata["derived_keypoints"]


def test_name_map_by_name_and_by_dict():
    maps = load_skeleton_maps()
    assert {"cmu_bvh", "mixamo", "bvh_generic", "cmu_asf", "deepmimic"} <= set(maps)
    demo = load_demonstration(DATA / "pose_cm_yup.bvh", name_map="cmu_bvh")
    assert demo.metadata["skeleton_map"] == "cmu_bvh"
    custom = {"pelvis": "Bone_0", "head": "Bone_2/end", "l_hip": "Bone_3", "r_hip": "Bone_3"}
    with pytest.raises(DemonstrationError, match="missing l_shoulder"):
        load_demonstration(DATA / "unmappable.bvh", name_map=custom)
    with pytest.raises(DemonstrationError, match="unknown skeleton map 'nope'"):
        load_demonstration(DATA / "pose_cm_yup.bvh", name_map="nope")


def test_bvh_short_nan_gap_is_interpolated(tmp_path):
    """Six frames at 30 Hz: rest pose at root x 0, rest pose at root x 3, two frames whose root x
    is lost (NaN: every joint is lost), the known pose (root (10, 95, 20)), the known pose at
    root x 16. The two lost frames (0.067 s) are filled by straight lines, joint by joint, from
    frame 1 to frame 4: frame 1 + k/3 (frame 4 - frame 1), k = 1, 2."""
    nan_row = _with_root(POSE_ROW, "nan")
    rows = [REST_ROW, _with_root(REST_ROW, 3), nan_row, nan_row, POSE_ROW, _with_root(POSE_ROW, 16)]
    path = tmp_path / "gap.bvh"
    path.write_text(_bvh_text(rows))
    with pytest.warns(UserWarning, match=r"gap\.bvh: interpolated mocap gaps in Hips \(2 frames\)"):
        demo = load_demonstration(path)
    assert demo.frames == 6 and np.isfinite(demo.keypoints).all()
    before, after = _shifted(REST_CM, 3), POSE_CM
    expected = [REST_CM, before, _lerp(before, after, 1 / 3), _lerp(before, after, 2 / 3), after, _shifted(POSE_CM, 6)]
    for frame, table in enumerate(expected):
        _check_keypoints(demo, frame, table)
    # e.g. the pelvis: (0, 100, 0) + 3 x; frame 2 = (3, 100, 0) + (7, -5, 20) / 3.
    np.testing.assert_allclose(demo.keypoint("pelvis")[2], [20 / 3 / 100, (3 + 7 / 3) / 100, (100 - 5 / 3 + 2) / 100])
    # A lost stretch longer than 0.1 s (4 frames at 30 Hz) is an error, not a guess.
    path.write_text(_bvh_text([REST_ROW] + [nan_row] * 4 + [POSE_ROW]))
    with pytest.raises(DemonstrationError, match=r"gap\.bvh: trajectory 'Hips' has a gap of 4 frames \(0\.133 s\)"):
        load_demonstration(path)


# -------------------------------------------------------------------------------------- ASF/AMC


def test_asf_amc_known_pose():
    """cmu_pose.asf: lengths are inches * 0.45 (``:units length 0.45``), angles in degrees.
    Frame 2 of cmu_pose.amc: root at (2, 34, 3) in; ltibia rx = -90; lradius rx = 90 about its
    axis (0 0 90 XYZ), i.e. a turn of 90 deg about the world y axis. By hand (inches, Y up):
      knee = root + (4, 0, 0) + 16 (0, -1, 0)                   = (6, 18, 3)
      ankle = knee + 16 Rx(-90) (0, -1, 0) = knee + (0, 0, 16)   = (6, 18, 19)
      toe tip = ankle + 5 Rx(-90)(0, -.6, .8) + 2 Rx(-90)(0, 0, 1) = (6, 24, 22)
      shoulder = root + 18 up + 7 left = (9, 52, 3); elbow = (21, 52, 3)
      wrist = elbow + 10 Ry(90) (1, 0, 0) = (21, 52, -7); knuckles (21, 52, -11) -> palm (21, 52, -9)
    Lowest foot point: the right toe tip in frame 2, y = -1 in -> ground."""
    demo = load_demonstration(DATA / "cmu_pose.amc")
    assert demo.source_format == "asf-amc"
    assert demo.rate_hz == 120.0 and demo.frames == 2
    assert demo.metadata["skeleton_map"] == "cmu_asf" and demo.metadata["units"] == "in"
    assert demo.subject_height_m == pytest.approx(66 * 0.0254)  # head top 67 in, toe tip 1 in

    def m(p_in):
        x, y, z = p_in
        return np.array([z, x, y + 1.0]) * 0.0254

    expected = {"pelvis": (2, 34, 3), "l_hip": (6, 34, 3), "l_knee": (6, 18, 3), "l_ankle": (6, 18, 19),
                "l_toe": (6, 24, 22), "l_shoulder": (9, 52, 3), "l_elbow": (21, 52, 3), "l_wrist": (21, 52, -7),
                "l_hand": (21, 52, -9), "l_thumb": (21, 52, -8), "spine": (2, 40, 3), "chest": (2, 46, 3),
                "neck": (2, 52, 3), "head": (2, 58, 3), "r_toe": (-2, -1, 9), "r_wrist": (-27, 52, 3)}
    for name, p in expected.items():
        np.testing.assert_allclose(demo.keypoint(name)[1], m(p), atol=1e-9, err_msg=name)
    # Frame 1: the rest pose with the root at (0, 16.2 / 0.45, 0) = (0, 36, 0) in.
    rest = {"pelvis": (0, 36, 0), "l_knee": (4, 20, 0), "l_ankle": (4, 4, 0), "l_toe": (4, 1, 6),
            "l_shoulder": (7, 54, 0), "l_wrist": (29, 54, 0), "head": (0, 60, 0)}
    for name, p in rest.items():
        np.testing.assert_allclose(demo.keypoint(name)[0], m(p), atol=1e-9, err_msg=name)


def test_asf_explicit_units():
    """Lengths / ``:units length`` are in the unit named: cm makes the 66-unit figure 0.66 m."""
    for units, metres in (("in", 0.0254), ("cm", 0.01), ("mm", 0.001), ("m", 1.0)):
        demo = load_demonstration(DATA / "cmu_pose.amc", units=units)
        assert demo.metadata["units"] == units
        assert demo.subject_height_m == pytest.approx(66 * metres), units
        np.testing.assert_allclose(demo.keypoint("pelvis")[1], np.array([3, 2, 35]) * metres, atol=1e-12)
    # The CMU BVH unit (1/0.45 in) is already undone by ``:units length 0.45``.
    with pytest.raises(DemonstrationError, match=r"cmu_pose\.amc: unknown units 'cmu'; use one of auto, m, cm, mm, in"):
        load_demonstration(DATA / "cmu_pose.amc", units="cmu")


def test_asf_amc_pairing_and_rate_override(tmp_path):
    via_asf = load_demonstration(DATA / "cmu_pose.asf", rate_hz=60.0)
    assert via_asf.rate_hz == 60.0 and via_asf.source.endswith("cmu_pose.amc")
    shutil.copy(DATA / "cmu_pose.asf", tmp_path / "07.asf")  # CMU naming: subject.asf + subject_trial.amc
    shutil.copy(DATA / "cmu_pose.amc", tmp_path / "07_01.amc")
    shutil.copy(DATA / "cmu_pose.amc", tmp_path / "07_02.amc")
    assert load_demonstration(tmp_path / "07_02.amc").metadata["skeleton_file"].endswith("07.asf")
    files = find_demonstration_files([tmp_path, tmp_path / "07_01.amc"])
    assert [f.name for f in files] == ["07_01.amc", "07_02.amc"]
    with pytest.raises(DemonstrationError, match=r"07\.asf: 2 \.amc clips use this skeleton"):
        load_demonstration(tmp_path / "07.asf")


def test_truncated_amc(tmp_path):
    text = (DATA / "cmu_pose.amc").read_text().rstrip("\n")
    (tmp_path / "cmu_pose.asf").write_text((DATA / "cmu_pose.asf").read_text())
    (tmp_path / "cmu_pose.amc").write_text(text.rsplit(" ", 1)[0] + "\n")  # last bone line cut short
    with pytest.raises(DemonstrationError) as info:
        load_demonstration(tmp_path / "cmu_pose.amc")
    # (the tmp folder is named after this test: check the text after the path)
    assert str(info.value) == (f"{tmp_path / 'cmu_pose.amc'}: truncated AMC: frame 2 ends mid-line "
                               f"(rthumb has 1 of 2 values)")


# ------------------------------------------------------------------------------------ TRC objects


# box_short_gap.trc, Z-up metres at 100 Hz: eight corners moving +0.01 m a frame in x.
BOX_CORNERS_M = np.array([[0.4, -0.2, 0.8], [0.4, -0.2, 1.0], [0.4, 0.2, 0.8], [0.4, 0.2, 1.0],
                          [0.7, -0.2, 0.8], [0.7, -0.2, 1.0], [0.7, 0.2, 0.8], [0.7, 0.2, 1.0]])


def _box_at(t_s, speed=1.0, ground_cm=POSE_GROUND_CM):
    """The corners at times ``t_s`` (T,) -> (T, 8, 3), shifted like the body (its ground)."""
    t = np.asarray(t_s, dtype=float)[:, None, None]
    return BOX_CORNERS_M[None] + t * np.array([speed, 0.0, 0.0]) - np.array([0.0, 0.0, ground_cm / 100.0])


def _trc_lines():
    return (DATA / "box_short_gap.trc").read_text().splitlines()


def _write_trc(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def _trc_data_map(lines, fn):
    """``lines`` with ``fn(triple) -> triple`` applied to every marker's (x, y, z) cells."""
    out = lines[:6]
    for line in lines[6:]:
        cells = line.split("\t")
        for k in range(2, len(cells), 3):
            if cells[k].strip():
                cells[k:k + 3] = [repr(v) for v in fn([float(c) for c in cells[k:k + 3]])]
        out.append("\t".join(cells))
    return out


def _set_header(lines, **values):
    keys = lines[1].split("\t")
    cells = lines[2].split("\t")
    for key, value in values.items():
        cells[keys.index(key)] = str(value)
    return lines[:2] + ["\t".join(cells)] + lines[3:]


def _body_100hz(tmp_path, frames=30):
    """The known pose (ground -2 cm) held for ``frames`` frames at 100 Hz: one body sample per TRC frame."""
    path = tmp_path / "body100.bvh"
    path.write_text(_bvh_text([POSE_ROW] * frames, "0.01"))
    return path


def test_trc_objects_short_gap_interpolated(tmp_path):
    """box_short_gap.trc: box_c3 (0.4, 0.2, 1.0) + (0.01 f, 0, 0) loses frames 10-14 (0.05 s)."""
    with pytest.warns(UserWarning, match=r"box_short_gap\.trc: interpolated mocap gaps in box_c3 \(5 frames\)"):
        demo = load_demonstration(DATA / "pose_cm_yup.bvh", objects_path=DATA / "box_short_gap.trc")
    assert demo.object_point_names == tuple(f"box_c{i}" for i in range(8))
    assert demo.object_points.shape == (3, 8, 3)
    # Body samples at 0, 1/30, 2/30 s; the body's ground shift (+0.02 m) applies to the box too.
    t = np.arange(3) / 30.0
    expected = np.stack([0.4 + t, np.full(3, 0.2), np.full(3, 1.02)], axis=1)
    np.testing.assert_allclose(demo.object_points[:, 3], expected, atol=1e-9)
    np.testing.assert_allclose(demo.object_points, _box_at(t), atol=1e-9)
    info = describe(demo)
    assert info["object_points"] == 8 and info["frames"] == 3
    # A body sampled at every TRC frame sees the filled frames themselves: the straight line
    # from frame 9 (x 0.49) to frame 15 (x 0.55), 0.01 m a frame, and the frames after it.
    with pytest.warns(UserWarning, match=r"interpolated mocap gaps in box_c3 \(5 frames\)"):
        demo = load_demonstration(_body_100hz(tmp_path), objects_path=DATA / "box_short_gap.trc")
    np.testing.assert_allclose(demo.object_points[10:15, 3, 0], [0.50, 0.51, 0.52, 0.53, 0.54], atol=1e-9)
    np.testing.assert_allclose(demo.object_points, _box_at(np.arange(30) / 100.0), atol=1e-9)


def test_trc_skipped_frame_numbers_are_a_gap(tmp_path):
    """Rows Frame# 11-15 left out (NumFrames still 30, the Frame# span): rows are placed by
    their Frame#, the five missing ones filled for every marker."""
    lines = [ln for ln in _trc_lines() if not (ln.split("\t")[0] in {str(n) for n in range(11, 16)})]
    assert len(lines) == len(_trc_lines()) - 5
    trc = _write_trc(tmp_path / "skipped.trc", lines)
    with pytest.warns(UserWarning, match=r"skipped\.trc: interpolated mocap gaps in box_c0 \(5 frames\)"):
        demo = load_demonstration(_body_100hz(tmp_path), objects_path=trc)
    assert demo.metadata["objects_frames"] == 30
    np.testing.assert_allclose(demo.object_points, _box_at(np.arange(30) / 100.0), atol=1e-9)


@pytest.mark.parametrize("units, per_m", [("mm", 1000.0), ("cm", 100.0), ("in", 1 / 0.0254), ("inches", 1 / 0.0254),
                                          ("m", 1.0)])
def test_trc_units(tmp_path, units, per_m):
    """The same box written in mm, cm, inches: the same metres."""
    lines = _set_header(_trc_data_map(_trc_lines(), lambda p: [v * per_m for v in p]), Units=units)
    trc = _write_trc(tmp_path / f"box_{units}.trc", lines)
    with pytest.warns(UserWarning, match="box_c3"):
        demo = load_demonstration(DATA / "pose_cm_yup.bvh", objects_path=trc)
    assert demo.metadata["objects_units"] == units
    np.testing.assert_allclose(demo.object_points, _box_at(np.arange(3) / 30.0), atol=1e-9)


def test_trc_without_up_axis_shares_the_body_axes(tmp_path):
    """No UpAxis column: the markers are in the body file's axes (here Y up, cm), so the body's
    rotation (x, y, z) -> (z, x, y) applies. The box written Y up: a Z-up (X, Y, Z) m is (Y, Z, X) x 100."""
    lines = _trc_lines()
    lines = [lines[0], "\t".join(lines[1].split("\t")[:-1]), "\t".join(lines[2].split("\t")[:-1])] + lines[3:]
    lines = _set_header(_trc_data_map(lines, lambda p: [100 * p[1], 100 * p[2], 100 * p[0]]), Units="cm")
    trc = _write_trc(tmp_path / "yup.trc", lines)
    with pytest.warns(UserWarning, match="box_c3"):
        demo = load_demonstration(DATA / "pose_cm_yup.bvh", objects_path=trc)
    assert demo.metadata["objects_up_axis"] == "y"
    np.testing.assert_allclose(demo.object_points, _box_at(np.arange(3) / 30.0), atol=1e-9)
    # Beside the upside-down (-y) copy of the body, the same markers turned the same way
    # ((x, y, z) -> (-x, -y, z)) land on the same spots.
    lines = _trc_data_map(lines, lambda p: [-p[0], -p[1], p[2]])
    trc = _write_trc(tmp_path / "negy.trc", lines)
    with pytest.warns(UserWarning, match="box_c3"):
        demo = load_demonstration(DATA / "pose_cm_negy.bvh", objects_path=trc, up_axis="-y")
    assert demo.metadata["objects_up_axis"] == "-y"
    np.testing.assert_allclose(demo.object_points, _box_at(np.arange(3) / 30.0), atol=1e-9)


def test_trc_data_rate_sets_the_marker_times(tmp_path):
    """DataRate 50 (CameraRate left at 100): marker frame f is at f / 50 s, so the box moves
    0.01 m per 0.02 s = 0.5 m/s; the body samples (k / 30 s) see x = 0.4 + 0.5 k / 30."""
    trc = _write_trc(tmp_path / "slow.trc", _set_header(_trc_lines(), DataRate="50.00", OrigDataRate="50.00"))
    with pytest.warns(UserWarning, match="box_c3"):
        demo = load_demonstration(DATA / "pose_cm_yup.bvh", objects_path=trc)
    assert demo.metadata["objects_rate_hz"] == 50.0
    np.testing.assert_allclose(demo.object_points, _box_at(np.arange(3) / 30.0, speed=0.5), atol=1e-9)
    # The body may not outrun the markers by more than half a marker frame (0.01 s): 30 frames
    # at 50 Hz cover 0.58 s; 61 body frames at 100 Hz run 0.60 s.
    with pytest.raises(DemonstrationError, match=r"slow\.trc: covers 0\.580 s but its body file runs 0\.600 s"):
        with pytest.warns(UserWarning):
            load_demonstration(_body_100hz(tmp_path, 61), objects_path=trc)


def test_trc_objects_long_gap_is_an_error():
    with pytest.raises(DemonstrationError,
                       match=r"box_long_gap\.trc: trajectory 'box_c3' has a gap of 20 frames \(0\.200 s\)"):
        load_demonstration(DATA / "pose_cm_yup.bvh", objects_path=DATA / "box_long_gap.trc")


def test_trc_beside_body_file_is_found(tmp_path):
    shutil.copy(DATA / "pose_cm_yup.bvh", tmp_path / "box_000.bvh")
    shutil.copy(DATA / "box_short_gap.trc", tmp_path / "box_000.trc")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        demo = load_demonstration(tmp_path / "box_000.bvh")
    assert len(demo.object_point_names) == 8
    assert find_demonstration_files([tmp_path]) == [tmp_path / "box_000.bvh"]


# ------------------------------------------------------------------------------------ bad inputs


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("empty.bvh", b"", "is empty"),
        ("garbage.bvh", bytes(range(256)) * 8, "binary or garbage"),
        ("words.bvh", b"hello world\n", "not a BVH file"),
        ("truncated.bvh", "\n".join(_bvh_lines()[:-1] + [_bvh_lines()[-1][:40]]).encode(), "truncated BVH: frame 3"),
        ("mismatch.bvh", "\n".join(_bvh_lines()[:-1]).encode(), "frame count mismatch: 'Frames: 3' but 2"),
        ("nomotion.bvh", "\n".join(_bvh_lines()[:60]).encode(), "truncated BVH: no MOTION"),
        ("garbage.amc", bytes(range(256)) * 8, "binary or garbage"),
        ("empty.txt", b"  \n", "is empty"),
        ("notjson.txt", b"{Frames: [", "invalid JSON"),
        ("shortframes.txt", b'{"Frames": [[0.1, 0, 1, 0]]}', "not a DeepMimic humanoid clip"),
        ("data.xyz", b"1 2 3", "unknown demonstration format"),
        ("markers.trc", b"PathFileType\t4\n", "object markers, not a demonstration"),
    ],
)
def test_bad_inputs_raise_one_line_errors(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    if name.endswith(".amc"):
        shutil.copy(DATA / "cmu_pose.asf", tmp_path / "garbage.asf")
    with pytest.raises(DemonstrationError) as info:
        load_demonstration(path)
    text = str(info.value)
    # The message names the file first; what it says must come after the path (the tmp folder
    # is named after this test).
    assert text.startswith(f"{path}: ") and "\n" not in text
    assert message in text[len(str(path)):]


def test_missing_file_and_folder():
    with pytest.raises(DemonstrationError, match="nope.bvh: no such file"):
        load_demonstration(DATA / "nope.bvh")
    with pytest.raises(DemonstrationError, match=r"missing_folder: no such file or folder"):
        find_demonstration_files([DATA / "missing_folder"])


def test_unmappable_skeleton_lists_missing_and_seen_joints():
    with pytest.raises(DemonstrationError) as info:
        load_demonstration(DATA / "unmappable.bvh")
    text = str(info.value)
    assert "missing pelvis" in text and "l_shoulder" in text and "head or neck" in text
    assert "Bone_0" in text and "--name-map" in text


def test_trc_frame_count_mismatch(tmp_path):
    lines = (DATA / "box_short_gap.trc").read_text().splitlines()
    (tmp_path / "objects.trc").write_text("\n".join(lines[:-3]) + "\n")
    with pytest.raises(DemonstrationError,
                       match=r"objects\.trc: frame count mismatch: header says NumFrames 30 but the file has 27 rows"):
        load_demonstration(DATA / "pose_cm_yup.bvh", objects_path=tmp_path / "objects.trc")


def test_find_files_in_fixture_folder():
    files = find_demonstration_files([DATA])
    names = [f.name for f in files]
    assert names == sorted(names)
    assert {"cmu_pose.amc", "cmu_gap.amc", "pose_cm_yup.bvh", "pose_cm_negy.bvh"} <= set(names)
    assert "cmu_pose.asf" not in names
    assert not any(n.endswith(".trc") for n in names)


# --------------------------------------------------------------------------- more gap sources


# cmu_gap.amc on cmu_pose.asf (the only .asf in tests/data, so the loader pairs them): frames
# numbered 11, 12, 14, 15 (13 is missing), each different. By hand, inches (file / 0.45), Y up:
#   root: 11 (0, 36, 0); 12 (2, 36, 0); 14 (8, 36, 4); 15 (4, 36, 2)
#   left hip = root + (4, 0, 0); knee = hip + 16 down; ankle = knee + 16 down, or, with ltibia
#   rx -90 (frames 14, 15), knee + 16 Rx(-90)(0, -1, 0) = knee + (0, 0, 16)
#   right toe tip 35 below the root in every frame: y = 1, the ground.
GAP_AMC_IN = {
    11: {"pelvis": (0, 36, 0), "l_hip": (4, 36, 0), "l_knee": (4, 20, 0), "l_ankle": (4, 4, 0), "r_toe": (-4, 1, 6)},
    12: {"pelvis": (2, 36, 0), "l_hip": (6, 36, 0), "l_knee": (6, 20, 0), "l_ankle": (6, 4, 0), "r_toe": (-2, 1, 6)},
    14: {"pelvis": (8, 36, 4), "l_hip": (12, 36, 4), "l_knee": (12, 20, 4), "l_ankle": (12, 20, 20),
         "r_toe": (4, 1, 10)},
    15: {"pelvis": (4, 36, 2), "l_hip": (8, 36, 2), "l_knee": (8, 20, 2), "l_ankle": (8, 20, 18), "r_toe": (0, 1, 8)},
}


def _amc_in_to_m(p_in):
    x, y, z = p_in
    return np.array([z, x, y - 1.0]) * 0.0254


def _load_gap_amc(**options):
    with pytest.warns(UserWarning, match=r"cmu_gap\.amc: interpolated mocap gaps in root \(1 frames\)"):
        return load_demonstration(DATA / "cmu_gap.amc", **options)


def test_amc_frames_are_placed_by_their_numbers():
    """Frame k of the clip is the file's frame number first + k: 11, 12, -, 14, 15 (not the
    order in the file, which would put frame 14 in slot 13)."""
    demo = _load_gap_amc()
    assert demo.frames == demo.original_frames == 5
    assert demo.rate_hz == 120.0 and demo.metadata["rate_assumed"] is True
    assert describe(demo)["duration_s"] == pytest.approx(4 / 120.0)
    for number, table in GAP_AMC_IN.items():
        for name, p in table.items():
            np.testing.assert_allclose(demo.keypoint(name)[number - 11], _amc_in_to_m(p), atol=1e-9,
                                       err_msg=f"frame {number} {name}")


def test_amc_missing_frame_is_interpolated():
    """Frame 13 of cmu_gap.amc is missing: a 1/120 s gap, filled (with a warning) halfway between
    frames 12 and 14, point by point (positions, not angles: the ankle cuts the corner)."""
    demo = _load_gap_amc()
    halfway = {"pelvis": (5, 36, 2), "l_hip": (9, 36, 2), "l_knee": (9, 20, 2), "l_ankle": (9, 12, 10),
               "r_toe": (1, 1, 8)}
    for name, p in halfway.items():
        np.testing.assert_allclose(demo.keypoint(name)[2], _amc_in_to_m(p), atol=1e-9, err_msg=name)
    # The frames after the gap stay where they are.
    np.testing.assert_allclose(demo.keypoint("l_ankle")[3:], [_amc_in_to_m(GAP_AMC_IN[n]["l_ankle"]) for n in (14, 15)],
                               atol=1e-9)
    # The gap limit (0.1 s) is in seconds, at the clip's rate: at 5 Hz one frame is 0.2 s.
    with pytest.raises(DemonstrationError, match=r"cmu_gap\.amc: trajectory 'root' has a gap of 1 frames \(0\.200 s\)"):
        load_demonstration(DATA / "cmu_gap.amc", rate_hz=5.0)
    slow = _load_gap_amc(rate_hz=10.0)  # 0.1 s: still allowed
    assert slow.rate_hz == 10.0 and describe(slow)["duration_s"] == pytest.approx(0.4)
    np.testing.assert_allclose(slow.keypoints, demo.keypoints)


def _walk():
    return json.loads((MOTIONS / "humanoid3d_walk.txt").read_text())


def _mapped_columns(demo):
    """Keypoints read off the model (not derived): linear in the model's points."""
    return [i for i, k in enumerate(demo.keypoint_names) if k not in demo.metadata["derived_keypoints"]]


def test_deepmimic_json_extension_and_nan_frame(tmp_path):
    data = _walk()
    data["Frames"][10][2] = float("nan")  # json.dumps writes NaN, which Python's json reads back
    (tmp_path / "walk.json").write_text(json.dumps(data))
    with pytest.warns(UserWarning, match=r"walk\.json: interpolated mocap gaps in root \(1 frames\)"):
        demo = load_demonstration(tmp_path / "walk.json")
    ref = load_demonstration(MOTIONS / "humanoid3d_walk.txt")
    assert demo.frames == ref.frames == 39 and demo.rate_hz == 30.0
    # Every other frame, before and after the lost one, is the clip's own (the lowest foot
    # point, which sets the ground, is in frame 1).
    others = [t for t in range(ref.frames) if t != 10]
    np.testing.assert_allclose(demo.keypoints[others], ref.keypoints[others], atol=1e-12)
    # The lost frame: halfway between its neighbours, point by point.
    cols = _mapped_columns(ref)
    np.testing.assert_allclose(demo.keypoints[10, cols], 0.5 * (ref.keypoints[9, cols] + ref.keypoints[11, cols]),
                               atol=1e-12)
    assert np.abs(demo.keypoints[10, cols] - ref.keypoints[10, cols]).max() > 0.005  # (a real change)


def test_deepmimic_dropped_frame_is_resampled(tmp_path):
    """Frame durations (column 0) give the time base: a frame lasting two periods is a dropped
    frame; the clip is resampled onto the uniform 30 Hz grid (linear in the points)."""
    data = _walk()
    for frame in data["Frames"][:-1]:
        frame[0] = 1.0 / 30.0  # exact periods: the grid falls on the file's frames
    (tmp_path / "uniform.txt").write_text(json.dumps(data))
    del data["Frames"][10]
    data["Frames"][9][0] = 2.0 / 30.0
    (tmp_path / "dropped.txt").write_text(json.dumps(data))
    ref = load_demonstration(tmp_path / "uniform.txt")
    demo = load_demonstration(tmp_path / "dropped.txt")
    assert demo.rate_hz == 30.0 and demo.frames == 39 and demo.original_frames == 38
    assert describe(demo)["frames"] == 38  # as in the file
    others = [t for t in range(39) if t != 10]
    np.testing.assert_allclose(demo.keypoints[others], ref.keypoints[others], atol=1e-9)
    cols = _mapped_columns(ref)
    np.testing.assert_allclose(demo.keypoints[10, cols], 0.5 * (ref.keypoints[9, cols] + ref.keypoints[11, cols]),
                               atol=1e-9)
    # The same with the file's own rounded periods (0.033332 s for 1/30): the clip still spans
    # 38 periods, 39 samples, ending on the file's last frame.
    data = _walk()
    data["Frames"][9][0] += data["Frames"][10][0]
    del data["Frames"][10]
    (tmp_path / "dropped_real.txt").write_text(json.dumps(data))
    real = load_demonstration(tmp_path / "dropped_real.txt")
    walk = load_demonstration(MOTIONS / "humanoid3d_walk.txt")
    assert real.frames == 39 and real.original_frames == 38
    # (the ground moves by 1.5e-7 m: the resampled frame 1, the lowest, is 1e-6 s off the file's)
    np.testing.assert_allclose(real.keypoints[-1], walk.keypoints[-1], atol=1e-6)
    # rate_hz overrides the durations: frames taken as uniformly spaced, nothing resampled.
    fixed = load_demonstration(tmp_path / "dropped.txt", rate_hz=60.0)
    assert fixed.rate_hz == 60.0 and fixed.frames == 38
    assert describe(fixed)["duration_s"] == pytest.approx(37 / 60.0)


# ------------------------------------------------------------------- generator round trip


def test_generated_files_round_trip(tmp_path):
    """The generator's BVH (CMU names, cm, Y up) + TRC (same axes) import back to its keypoints."""
    generate = pytest.importorskip("learning.demos.generate")
    motion = generate.generate_motion("box", seed=2, index=1)
    path = generate.write_motion(motion, tmp_path / "box_001.bvh")
    demo = load_demonstration(path)
    ref = motion.to_demonstration()
    assert demo.metadata["skeleton_map"] == "cmu_bvh" and demo.metadata["units"] == "cm"
    assert demo.rate_hz == ref.rate_hz and demo.frames == ref.frames
    assert demo.subject_height_m == pytest.approx(ref.subject_height_m, abs=1e-3)
    for name in demo.keypoint_names:
        assert np.abs(demo.keypoint(name) - ref.keypoint(name)).max() < 3e-3, name
    assert demo.object_point_names == ref.object_point_names
    assert np.abs(demo.object_points - ref.object_points).max() < 1e-4


# ------------------------------------------------------------------------ TRC reader, in detail

_TRC_KEYS = ("DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate", "OrigDataStartFrame",
             "OrigNumFrames", "UpAxis")


def _trc_file(path, rows, *, markers=("a",), header=None, keys=_TRC_KEYS, line4=None, blank=False):
    """A small TRC: ``header`` overrides the values of ``keys`` (default 100 Hz, metres, Z up,
    NumFrames = the rows); ``rows`` are the data lines as written (tab separated). Data start
    on line 6 (line 7 with ``blank``)."""
    values = {"DataRate": "100", "CameraRate": "100", "NumFrames": str(len(rows)), "NumMarkers": str(len(markers)),
              "Units": "m", "OrigDataRate": "100", "OrigDataStartFrame": "1", "OrigNumFrames": str(len(rows)),
              "UpAxis": "Z", **(header or {})}
    names = "\t".join(["Frame#", "Time"] + [f"{m}\t\t" for m in markers]) if line4 is None else line4
    axes = "\t".join(["", ""] + [f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(len(markers))])
    lines = [f"PathFileType\t4\t(X/Y/Z)\t{Path(path).name}", "\t".join(keys),
             "\t".join(values[k] for k in keys if k in values), names, axes] + ([""] if blank else []) + list(rows)
    Path(path).write_text("\n".join(lines) + "\n")
    return path


def test_read_trc_header_rows_and_gaps(tmp_path):
    """Data from line 6 (no blank line): Frame# 5, 6, 8 (7 skipped), the row of frame 6 cut
    after x, frame 8 with an empty y cell and trailing empty tab cells. NumFrames 4 = the span."""
    from learning.demos.trc import read_trc

    rows = ["5\t0.00\t1.0\t2.0\t3.0", "6\t0.01\t1.5", "8\t0.03\t4.0\t\t6.0\t\t\t"]
    trc = read_trc(_trc_file(tmp_path / "m.trc", rows, header={"NumFrames": "4"}))
    assert trc.first_frame == 5 and trc.frames == 4 and trc.marker_names == ("a",)
    assert trc.rate_hz == 100.0 and trc.units == "m" and trc.scale_m == 1.0 and trc.up_axis == "z"
    assert trc.header == {"DataRate": "100", "CameraRate": "100", "NumFrames": "4", "NumMarkers": "1", "Units": "m",
                          "OrigDataRate": "100", "OrigDataStartFrame": "1", "OrigNumFrames": "3", "UpAxis": "Z"}
    assert trc.positions.dtype == float and trc.positions.shape == (4, 1, 3)
    expected = [[1.0, 2.0, 3.0], [1.5, np.nan, np.nan], [np.nan] * 3, [4.0, np.nan, 6.0]]
    np.testing.assert_array_equal(trc.positions[:, 0], expected)


def test_read_trc_header_variants(tmp_path):
    from learning.demos.trc import read_trc

    # A key without a value (the values line is one cell short): no up axis.
    short = _trc_file(tmp_path / "short.trc", ["1\t0\t1\t2\t3"])
    lines = short.read_text().splitlines()
    lines[2] = lines[2].rsplit("\t", 1)[0]
    short.write_text("\n".join(lines) + "\n")
    trc = read_trc(short)
    assert trc.up_axis is None and trc.header["UpAxis"] == ""
    # The up axis may be called UpAxis, Up_Axis or VerticalAxis; it is kept lower case.
    for key in ("UpAxis", "Up_Axis", "VerticalAxis"):
        keys = _TRC_KEYS[:-1] + (key,)
        trc = read_trc(_trc_file(tmp_path / f"{key}.trc", ["1\t0\t1\t2\t3"], keys=keys, header={key: "Y"}))
        assert trc.up_axis == "y", key
    # "Frame" for "Frame#"; a DataRate under 1 Hz is still a rate.
    trc = read_trc(_trc_file(tmp_path / "frame.trc", ["1\t0\t1\t2\t3", "2\t2\t1\t2\t3"], header={"DataRate": "0.5"},
                             line4="Frame\tTime\ta\t\t"))
    assert trc.rate_hz == 0.5 and trc.frames == 2
    # No markers at all: line 4 is just "Frame#  Time".
    trc = read_trc(_trc_file(tmp_path / "none.trc", ["1\t0", "2\t0.01"], markers=()))
    assert trc.positions.shape == (2, 0, 3) and trc.marker_names == ()


@pytest.mark.parametrize("case, message", [
    ("empty", "is empty, expected a TRC marker file"),
    ("header_only", "TRC has no data rows"),
    ("rate_text", "TRC header lacks a valid DataRate (got 'abc')"),
    ("frames_text", "TRC header lacks a valid NumFrames (got 'x')"),
    ("markers_text", "TRC header lacks a valid NumMarkers (got 'y')"),
    ("rate_zero", "DataRate must be positive, got 0.0"),
    ("no_units", "unknown TRC Units ''; use mm, cm, m or in"),
    ("bad_up", "up axis must be 'x', 'y', 'z' (optionally signed) or 'auto', got 'W'"),
    ("line4_short", "TRC line 4 must start with 'Frame#  Time', found 'Frame#'"),
    ("not_numbers", "line 8: not numbers: '2\\t0.01\\tabc\\t2\\t3'"),
    ("repeated", "Frame# values are not increasing"),
    ("swapped", "Frame# values are not increasing"),
])
def test_read_trc_errors(tmp_path, case, message):
    """Exact messages, after the path; line numbers count from 1 (here a blank line 6)."""
    from learning.demos.trc import read_trc

    path = tmp_path / "bad.trc"
    row = "1\t0\t1\t2\t3"
    if case == "empty":
        path.write_text("")
    elif case == "header_only":
        _trc_file(path, [])  # exactly the five header lines
        assert len(path.read_text().splitlines()) == 5
    elif case == "no_units":
        _trc_file(path, [row], keys=tuple(k for k in _TRC_KEYS if k != "Units"))
    elif case == "line4_short":
        _trc_file(path, [row], line4="Frame#")
    else:
        header = {"rate_text": {"DataRate": "abc"}, "frames_text": {"NumFrames": "x"},
                  "markers_text": {"NumMarkers": "y"}, "rate_zero": {"DataRate": "0"},
                  "bad_up": {"UpAxis": "W"}}.get(case, {})
        rows = {"not_numbers": [row, "2\t0.01\tabc\t2\t3"], "repeated": [row, row, "2\t0.01\t1\t2\t3"],
                "swapped": [row, "3\t0.02\t1\t2\t3", "2\t0.01\t1\t2\t3", "4\t0.03\t1\t2\t3"]}.get(case, [row])
        _trc_file(path, rows, header=header, blank=True)
    with pytest.raises(DemonstrationError) as info:
        read_trc(path)
    assert str(info.value) == f"{path}: {message}"


def _trc_data(positions, *, rate=100.0, up_axis="z", scale=1.0, source="t.trc"):
    from learning.demos.trc import TrcData

    positions = np.asarray(positions, dtype=float)
    names = tuple(f"m{i}" for i in range(positions.shape[1]))
    return TrcData(names, positions, rate, "m", scale, up_axis, {}, 1, source)


def _body_conversion(z_offset=0.5):
    from learning.demos.skeleton_map import FrameConversion

    return FrameConversion(0.01, up_rotation(1), z_offset, "cm", "y")  # a Y-up body in cm


def test_objects_on_body_time_axes_and_times():
    from learning.demos.trc import objects_on_body_time

    # UpAxis -z: a half turn about x, (x, y, z) -> (x, -y, -z); then the body's ground shift.
    trc = _trc_data([[[1.0, 2.0, -3.0]], [[1.0, 2.0, -3.0]]], up_axis="-z")
    np.testing.assert_allclose(objects_on_body_time(trc, _body_conversion(), 100.0, 2), [[[1.0, -2.0, 2.5]]] * 2)
    # Without an up axis the body's rotation applies, (x, y, z) -> (z, x, y), with the TRC's own scale.
    trc = _trc_data([[[1.0, 2.0, 3.0]]], up_axis=None, scale=0.001)
    np.testing.assert_allclose(objects_on_body_time(trc, _body_conversion(), 30.0, 1), [[[0.003, 0.001, -0.498]]])
    # Two marker frames at 2 Hz (x 0 then 1 m), a 4 Hz body of 3 frames: x 0, 0.5, 1.
    trc = _trc_data([[[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]]], rate=2.0)
    got = objects_on_body_time(trc, _body_conversion(0.0), 4.0, 3)
    np.testing.assert_allclose(got[:, 0], [[0.0, 0, 0], [0.5, 0, 0], [1.0, 0, 0]])
    # One marker frame: held for every body frame.
    trc = _trc_data([[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]], rate=100.0)
    got = objects_on_body_time(trc, _body_conversion(0.0), 1000.0, 4)
    np.testing.assert_allclose(got, np.broadcast_to([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], (4, 2, 3)))
    # The body may run half a marker frame past the markers, not more: 3 frames at 2 Hz cover
    # 1.0 s; a 4 Hz body of 6 frames runs exactly 1.25 s (allowed), 7 frames 1.5 s (not).
    trc = _trc_data(np.zeros((3, 1, 3)), rate=2.0)
    assert objects_on_body_time(trc, _body_conversion(0.0), 4.0, 6).shape == (6, 1, 3)
    with pytest.raises(DemonstrationError, match=r"^t\.trc: covers 1\.000 s but its body file runs 1\.500 s$"):
        objects_on_body_time(trc, _body_conversion(0.0), 4.0, 7)
    # A bad up axis names the marker file.
    with pytest.raises(DemonstrationError, match=r"^t\.trc: up axis must be"):
        objects_on_body_time(_trc_data(np.zeros((2, 1, 3)), up_axis="w"), _body_conversion(), 100.0, 2)


# --------------------------------------------------------------------- skeleton_map, in detail


def test_rate_from_period_rounding_and_message():
    from learning.demos.skeleton_map import rate_from_period

    assert rate_from_period(1.0005, "s") == 1.0  # 0.9995 Hz: within 0.1 % of 1
    assert rate_from_period(1.003, "s") == pytest.approx(1 / 1.003, rel=1e-15)  # 0.3 % off: kept
    assert rate_from_period(1 / 60.0024, "s") == 60.0
    with pytest.raises(DemonstrationError) as info:
        rate_from_period(0.0, "clip.bvh")
    assert str(info.value) == "clip.bvh: frame time must be a positive number of seconds, got 0.0"


def test_up_rotation_dominant_axis_and_conversion():
    from learning.demos.skeleton_map import FrameConversion, _dominant_axis

    for axis in range(3):  # only the sign of ``sign`` counts
        for sign in (0.5, 1.0, 3.0):
            np.testing.assert_allclose(up_rotation(axis, sign) @ np.eye(3)[axis], [0, 0, 1])
        np.testing.assert_allclose(up_rotation(axis, -0.5) @ np.eye(3)[axis], [0, 0, -1])
    assert _dominant_axis(np.array([0.2, 0.5, -0.1])) == (1, 1.0)
    assert _dominant_axis(np.array([0.2, -0.5, 0.1])) == (1, -1.0)
    assert _dominant_axis(np.array([0.0, 0.0, 0.0])) == (0, 1.0)  # no direction: +x, not -x
    # p_new = R (scale p) - (0, 0, z_offset); Y up: (x, y, z) -> (z, x, y).
    conv = FrameConversion(0.01, up_rotation(1), 0.5, "cm", "y")
    np.testing.assert_allclose(conv.apply([[100, 200, 300]]), [[3.0, 1.0, 1.5]])
    np.testing.assert_allclose(conv.apply([[100, 200, 300]], scale_m=0.001), [[0.3, 0.1, -0.3]])


def _sh(**z):
    """Points on the z axis at the given heights."""
    return {k: np.array([0.0, 0.0, v]) for k, v in z.items()}


@pytest.mark.parametrize("lowest", ["l_toe", "r_toe", "l_heel", "r_heel"])
def test_standing_height_lowest_sole_point(lowest):
    from learning.demos.skeleton_map import standing_height

    pts = _sh(l_ankle=0.10, r_ankle=0.12, head_top=1.80, l_toe=0.05, r_toe=0.05, l_heel=0.05, r_heel=0.05)
    pts[lowest] = np.array([0.0, 0.0, 0.02])
    assert standing_height(pts, np.array([0.0, 0.0, 1.0])) == pytest.approx(1.78, abs=1e-12)


def test_standing_height_extrapolations():
    """Without a head top: the head joint is 1 / 1.06 of the height above the sole, the neck
    0.82; without toes or heels the sole is 0.039 H below the lowest ankle (H = span / 0.961)."""
    from learning.demos.skeleton_map import standing_height

    up = np.array([0.0, 0.0, 1.0])
    assert standing_height(_sh(l_ankle=0.10, r_ankle=0.12, head_top=1.80), up) == pytest.approx(1.70 / 0.961)
    assert standing_height(_sh(l_ankle=0.10, r_ankle=0.12, l_toe=0.02, head=1.60), up) == pytest.approx(1.58 * 1.06)
    assert standing_height(_sh(l_ankle=0.10, r_ankle=0.12, l_toe=0.02, neck=1.40), up) == pytest.approx(1.38 / 0.82)
    assert standing_height(_sh(l_ankle=0.10, r_ankle=0.12, head=1.60), up) == pytest.approx(1.50 * 1.06 / 0.961)
    # Along another axis: heights are the points' components along ``up``.
    pts = {k: np.array([v[2], 7.0, -3.0]) for k, v in _sh(l_ankle=0.10, r_ankle=0.12, head_top=1.80).items()}
    assert standing_height(pts, np.array([1.0, 0.0, 0.0])) == pytest.approx(1.70 / 0.961)


# A stick figure by hand, Y up (left at +x), the joints named after their keypoints; the
# lowest points are the toe tips at y = 0, the head top at y = H.
_STICK_MAP = {k: k for k in ("pelvis", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle", "l_toe", "r_toe",
                              "neck", "head", "head_top", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
                              "l_wrist", "r_wrist", "spine")}


def _stick(H=1.7, scale=1.0, spine=None):
    p = {"pelvis": (0, 0.9, 0), "l_hip": (0.1, 0.9, 0), "r_hip": (-0.1, 0.9, 0), "l_knee": (0.1, 0.5, 0),
         "r_knee": (-0.1, 0.5, 0), "l_ankle": (0.1, 0.1, 0), "r_ankle": (-0.1, 0.1, 0), "l_toe": (0.1, 0.0, 0.15),
         "r_toe": (-0.1, 0.0, 0.15), "neck": (0, 1.25, 0), "head": (0, 1.35, 0), "head_top": (0, H, 0),
         "l_shoulder": (0.2, 1.25, 0), "r_shoulder": (-0.2, 1.25, 0), "l_elbow": (0.45, 1.25, 0),
         "r_elbow": (-0.45, 1.25, 0), "l_wrist": (0.7, 1.25, 0), "r_wrist": (-0.7, 1.25, 0),
         "spine": spine or (0, 1.05, 0)}
    return {k: np.array(v, dtype=float) * scale for k, v in p.items()}


def _stick_skel(frames, rest=None, source="stick"):
    names = tuple(_STICK_MAP)
    positions = np.array([[f[k] for k in names] for f in frames])
    rest = None if rest is None else np.array([rest[k] for k in names])
    return PosedSkeleton(names, positions, rest, 30.0, source)


def _turn(pts, rot):
    return {k: np.asarray(rot, dtype=float) @ v for k, v in pts.items()}


def _scaled(pts, s):
    return {k: v * s for k, v in pts.items()}


def test_adult_height_band_is_inclusive():
    """Auto units warn outside 1.4-2.1 m, not at the ends (metres: head top - toe tip = H exactly)."""
    for H in (1.4, 2.1, 1.77):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            got = skeleton_to_keypoints(_stick_skel([_stick(H)]), name_map=_STICK_MAP)
        assert got.height_m == H and got.conversion.units == "m"
    with pytest.warns(UserWarning, match=r"stick: no unit gives an adult height \(1\.4-2\.1 m\); taking 'm'"):
        skeleton_to_keypoints(_stick_skel([_stick(1.3)]), name_map=_STICK_MAP)
    with warnings.catch_warnings():  # the BVH fixture, 177 cm: no warning either
        warnings.simplefilter("error")
        assert skeleton_to_keypoints(read_bvh(DATA / "pose_cm_yup.bvh")).conversion.units == "cm"


def test_height_from_frame_0_without_a_rest_pose():
    """No rest pose: the height is frame 0's (1.4 m), not a later frame's (a crouch, 0.8 x)."""
    frame0 = _stick(1.4)
    got = skeleton_to_keypoints(_stick_skel([frame0, _scaled(frame0, 0.8)]), name_map=_STICK_MAP)
    assert got.height_m == pytest.approx(1.4, abs=1e-12)
    assert got.conversion.up_axis == "y"


def test_height_from_the_rest_pose():
    """With a rest pose its height counts, not frame 0's (scaled 0.9 here), whatever the rest
    pose's size, position and axes."""
    def height(rest, frame0, **options):
        return skeleton_to_keypoints(_stick_skel([frame0], rest), name_map=_STICK_MAP, **options).height_m

    rest = _stick(1.7)
    assert height(rest, _scaled(rest, 0.9), units="m") == pytest.approx(1.7)
    # A small figure in metres (0.85 m; head over the feet by less than one unit).
    small = _stick(1.7, scale=0.5)
    assert height(small, _scaled(small, 0.9), units="m") == pytest.approx(0.85)
    # The rest pose centred on head top + feet = 0 (cm: head top at +80, ankles at -80).
    centred = {k: (v * 100 - [0, 90, 0]) for k, v in rest.items()}
    assert centred["head_top"][1] + centred["l_ankle"][1] == 0
    assert height(centred, _scaled(centred, 0.9), units="cm") == pytest.approx(1.7)
    # Frame 0 lying along +x ((x, y) -> (y, -x)), the rest pose upright: each has its own up.
    lying = _turn(_scaled(rest, 0.9), [[0, 1, 0], [-1, 0, 0], [0, 0, 1]])
    assert height(rest, lying, units="m") == pytest.approx(1.7)
    # A rest pose with the head on the feet says nothing: frame 0's height (1.53 m).
    flat = dict(rest, head_top=np.array([0.0, 0.1, 0.0]))
    assert height(flat, _scaled(rest, 0.9), units="m") == pytest.approx(1.53)
    # A rest pose with no height along the forced up axis (z): frame 0's, here the stick turned Z up.
    zup = _turn(rest, up_rotation(1))  # (x, y, z) -> (z, x, y)
    assert height(rest, zup, units="m", up_axis="z") == pytest.approx(1.7)
    # No height along the forced axis anywhere: an error, even with the units given.
    with pytest.raises(DemonstrationError, match=r"^stick: the head is not above the feet in the first frame "
                                                 r"\(up axis 'z'\); set the up axis explicitly$"):
        height(None, rest, units="m", up_axis="z")


def test_coincident_keypoints_are_judged_in_the_rest_pose():
    """spine 0.5 cm above the pelvis in the rest pose (under 0.5 % of 170 cm): derived, halfway
    between the pelvis and the chest (2/3 of pelvis -> neck), although frame 0 has it apart."""
    rest = _scaled(_stick(1.7, spine=(0, 0.905, 0)), 100.0)
    frame0 = _scaled(_stick(1.7), 100.0)
    got = skeleton_to_keypoints(_stick_skel([frame0], rest), name_map=_STICK_MAP, units="cm")
    assert "spine" in got.derived
    # Z up (x, y, z) -> (z, x, y) metres, ground at the toe tips (y = 0): pelvis 0.9, neck 1.25.
    spine = got.keypoints[0, CANONICAL_KEYPOINTS.index("spine")]
    np.testing.assert_allclose(spine, [0.0, 0.0, 0.5 * (0.9 + 0.9 + 2 / 3 * 0.35)], atol=1e-12)
    kept = skeleton_to_keypoints(_stick_skel([frame0], frame0), name_map=_STICK_MAP, units="cm")
    assert "spine" not in kept.derived
    # "On the same spot" is closer than 0.5 %: exactly 0.5 % (0.85 cm of 170) apart is kept.
    # (The rest pose moved down 90 cm: the pelvis at y = 0, so the distance is exact.)
    rest = {k: v - [0.0, 90.0, 0.0] for k, v in _scaled(_stick(1.7), 100.0).items()}
    rest["spine"] = np.array([0.0, 0.85, 0.0])
    assert rest["head_top"][1] - rest["l_toe"][1] == 170.0 and np.linalg.norm(rest["spine"] - rest["pelvis"]) == 0.85
    edge = skeleton_to_keypoints(_stick_skel([frame0], rest), name_map=_STICK_MAP, units="cm")
    assert edge.height_m == 1.7 and "spine" not in edge.derived


def test_auto_up_axis_does_not_depend_on_where_the_subject_stands():
    """The pose_cm_yup skeleton moved 5 m along x (Y up: Z-up y): the same keypoints, moved."""
    yup = read_bvh(DATA / "pose_cm_yup.bvh")
    shift = np.array([500.0, 0.0, 0.0])
    far = PosedSkeleton(yup.joint_names, yup.positions + shift, yup.rest + shift, yup.rate_hz, "far")
    a, b = skeleton_to_keypoints(yup), skeleton_to_keypoints(far)
    assert b.conversion.up_axis == "y"
    np.testing.assert_allclose(b.keypoints, a.keypoints + [0.0, 5.0, 0.0], atol=1e-9)


def test_skeleton_errors_name_the_source():
    yup = read_bvh(DATA / "pose_cm_yup.bvh")
    named = PosedSkeleton(yup.joint_names, yup.positions, yup.rest, yup.rate_hz, "named.bvh")
    with pytest.raises(DemonstrationError, match=r"^named\.bvh: up axis must be 'x', 'y', 'z'"):
        skeleton_to_keypoints(named, up_axis="w")
    bones = PosedSkeleton(("Bone_0", "Bone_1"), np.zeros((1, 2, 3)), None, 30.0, "bones.bvh")
    with pytest.raises(DemonstrationError, match=r"^bones\.bvh: cannot map the skeleton"):
        skeleton_to_keypoints(bones)


# ------------------------------------------------------------------------- DeepMimic, in detail


def _dm_frame(duration, root_x=0.0):
    """A DeepMimic frame with every rotation zero (w-first unit quaternions, knee/elbow 0)."""
    q = [1.0, 0.0, 0.0, 0.0]
    side = q + [0.0] + q + q + [0.0]  # hip, knee, ankle, shoulder, elbow
    frame = [duration, root_x, 0.0, 0.0] + q + q + q + side + side
    assert len(frame) == 44
    return frame


def _dm_clip(path, durations, xs=None, **extra):
    xs = range(len(durations)) if xs is None else xs
    path.write_text(json.dumps({"Loop": "none", **extra, "Frames": [_dm_frame(d, x) for d, x in zip(durations, xs)]}))
    return path


def test_deepmimic_fk_rest_pose_by_hand():
    """All rotations zero, root at the origin: the trunk points straight up y, URDF units x 0.25."""
    names, pos = deepmimic_fk(np.array([_dm_frame(0.0)]))
    at = {n: pos[0, i] for i, n in enumerate(names)}
    chest = 0.25 * 0.944604
    neck = chest + 0.25 * 0.895576
    for name, y in (("chest", chest), ("thorax", chest + 0.25 * 0.48), ("neck", neck),
                    ("head", neck + 0.25 * 0.4), ("head_top", neck + 0.25 * 1.11)):
        np.testing.assert_allclose(at[name], [0.0, y, 0.0], atol=1e-12, err_msg=name)


def test_parse_clip_keeps_the_other_keys(tmp_path):
    frames, meta = parse_clip(_dm_clip(tmp_path / "c.txt", [0.05, 0.0], Extra=3))
    assert meta == {"Loop": "none", "Extra": 3}
    assert frames.shape == (2, 44) and frames.dtype == float


@pytest.mark.parametrize("name, content, message", [
    ("empty.txt", "", "is empty, expected a DeepMimic motion (JSON) file"),
    ("list.txt", "[1, 2]", "not a DeepMimic clip: no 'Frames' list"),
    ("noframes.txt", '{"Loop": "none"}', "not a DeepMimic clip: no 'Frames' list"),
    ("numbers.txt", '{"Frames": [1, 2]}',
     "not a DeepMimic humanoid clip: each frame must be a list of 44 numbers"),
    ("mixed.txt", json.dumps({"Frames": [[0.1] * 44, 3]}),
     "not a DeepMimic humanoid clip: each frame must be a list of 44 numbers"),
    ("short.txt", '{"Frames": [[0.1, 0, 1, 0]]}',
     "not a DeepMimic humanoid clip: frames have 4 values, the humanoid needs 44"),
    ("quad.txt", json.dumps({"Frames": [[0.1] * 20]}),
     "not a DeepMimic humanoid clip (a laikago quadruped clip, not a human): frames have 20 values, "
     "the humanoid needs 44"),
    ("Laikago_run.txt", '{"Frames": [[0.1, 0, 1, 0]]}',
     "not a DeepMimic humanoid clip (a laikago quadruped clip, not a human): frames have 4 values, "
     "the humanoid needs 44"),
    ("text.txt", json.dumps({"Frames": [["x"] + _dm_frame(0.1)[1:]]}), "DeepMimic frames contain non-numbers"),
])
def test_parse_clip_errors(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(DemonstrationError) as info:
        parse_clip(path)
    assert str(info.value) == f"{path}: {message}"


def test_read_deepmimic_frame_times(tmp_path):
    """Root x = the frame index, so any resampling or lost frame shows; 0.05 s frames: 20 Hz."""
    from learning.demos.deepmimic import read_deepmimic

    def read(durations, **options):
        skel, n_file = read_deepmimic(_dm_clip(tmp_path / "c.txt", durations), **options)
        return skel.rate_hz, skel.positions[:, skel.joint_names.index("root"), 0], n_file

    def check(durations, rate, **options):
        got_rate, x, n_file = read(durations, **options)
        assert got_rate == rate and n_file == len(durations), durations
        np.testing.assert_array_equal(x, np.arange(len(durations)), err_msg=str(durations))

    check([0.05], 20.0)  # one frame: its own duration
    check([0.05, 0.0], 20.0)  # the last frame's duration (0) does not count
    check([0.05, 0.1], 20.0)  # ... whatever it is
    check([0.0, 0.05, 0.0], 20.0)  # a zero duration is no period ...
    check([0.05, 0.0, 0.05, 0.0], 20.0)  # ... and taken as one period: nothing resampled
    check([0.05, -1.0, 0.05, 0.0], 20.0)  # a negative duration too
    # A frame up to 5 % longer than the period is on time: 20 s frames (0.05 Hz), one of 21 s.
    check([20.0, 21.0, 20.0, 0.0], 0.05)
    check([0.05, 0.0, 0.05], 0.5, rate_hz=0.5)  # an explicit rate, even under 1 Hz
    with pytest.raises(DemonstrationError, match=r"c\.txt: rate must be positive, got 0"):
        read([0.05, 0.0], rate_hz=0)
    with pytest.raises(DemonstrationError, match=r"c\.txt: frame durations are all zero or missing"):
        read([0.0, 0.0])


def test_read_deepmimic_frame_with_a_lost_root_x_is_a_gap(tmp_path):
    from learning.demos.deepmimic import read_deepmimic

    path = _dm_clip(tmp_path / "c.txt", [0.05] * 3, xs=[0.0, float("nan"), 2.0])
    skel, _ = read_deepmimic(path)
    assert np.isnan(skel.positions[1]).all()
    assert np.isfinite(skel.positions[[0, 2]]).all()


# ------------------------------------------------------------------------- BVH MOTION, in detail


def _motion_text(header_lines, rows):
    """pose_cm_yup.bvh's HIERARCHY and MOTION line (line 117), then these lines (from line 118)."""
    lines = _bvh_lines()
    return "\n".join(lines[:lines.index("MOTION") + 1] + list(header_lines) + list(rows)) + "\n"


N_CHANNELS = len(REST_ROW.split())


@pytest.mark.parametrize("header, rows, message", [
    (["Frames: 3", "Frame Rate: 30"], [REST_ROW] * 3,
     "line 119: expected 'Frames:' and 'Frame Time:' after MOTION, found 'Frame Rate: 30'"),
    (["Frames: 3:4", "Frame Time: 0.03"], [REST_ROW] * 3, "bad MOTION header (Frames: '3:4', Frame Time: '0.03')"),
    (["Frames: 0", "Frame Time: 0.03"], [], "MOTION has 0 frames"),
    (["Frames: 3"], [], "truncated BVH: MOTION lacks 'Frames:' or 'Frame Time:'"),
    (["Frames: 3", "Frame Time: 0.03"], [REST_ROW, REST_ROW + " 1", REST_ROW],
     f"line 121: frame 2 has {N_CHANNELS + 1} values, the HIERARCHY declares {N_CHANNELS} channels"),
    (["Frames: 3", "Frame Time: 0.03", ""], [REST_ROW, REST_ROW.rsplit(" ", 1)[0], REST_ROW],
     f"line 122: frame 2 has {N_CHANNELS - 1} values, the HIERARCHY declares {N_CHANNELS} channels"),
    (["Frames: 3", "Frame Time: 0.03"], [REST_ROW, "abc " + REST_ROW.split(" ", 1)[1], REST_ROW],
     "line 121: 'abc' is not a number"),
])
def test_bvh_motion_errors(tmp_path, header, rows, message):
    path = tmp_path / "m.bvh"
    path.write_text(_motion_text(header, rows))
    with pytest.raises(DemonstrationError) as info:
        read_bvh(path)
    assert str(info.value) == f"{path}: {message}"


def test_bvh_blank_lines_in_the_motion_header(tmp_path):
    path = tmp_path / "m.bvh"
    path.write_text(_motion_text(["", "Frames: 2", "", "Frame Time: 0.05", ""], [REST_ROW, POSE_ROW]))
    skel = read_bvh(path)
    assert skel.rate_hz == 20.0 and skel.positions.shape[0] == 2
