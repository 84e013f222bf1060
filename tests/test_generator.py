"""The demonstration generator (learning/demos/generate.py) and its BVH / TRC writers.

The files are checked with a small parser written here, not with the writers' code, and the
task is checked on the in-memory keypoints (world frame: metres, z up, facing +x, left +y).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from learning.demos import human_model as hm
from learning.demos.bvh_writer import BvhJoint, write_bvh
from learning.demos.generate import (
    BOX_CORNER_NAMES,
    BOX_SIZE_M,
    TABLE_HEIGHT_M,
    generate_demonstrations,
    generate_motion,
)
from learning.demos.trc_writer import write_trc
from motionmesh.errors import MotionMeshError

H = 1.75


# --- an independent little BVH / TRC parser -----------------------------------------------


def parse_bvh_text(text: str) -> dict:
    """Joints (name, parent, offset, channels), end sites, frames, frame time, motion rows."""
    tokens = text.split()
    assert tokens[0] == "HIERARCHY"
    joints, stack, i, end_sites = [], [], 1, {}
    current = None
    while tokens[i] != "MOTION":
        tok = tokens[i]
        if tok in ("ROOT", "JOINT"):
            joints.append({"name": tokens[i + 1], "parent": stack[-1] if stack else -1, "channels": []})
            current = len(joints) - 1
            i += 2
        elif tok == "End":
            assert tokens[i + 1] == "Site"
            current = ("end", stack[-1])
            i += 2
        elif tok == "{":
            stack.append(current)
            i += 1
        elif tok == "}":
            stack.pop()
            i += 1
        elif tok == "OFFSET":
            off = np.array([float(v) for v in tokens[i + 1 : i + 4]])
            if isinstance(stack[-1], tuple):
                end_sites[stack[-1][1]] = off
            else:
                joints[stack[-1]]["offset"] = off
            i += 4
        elif tok == "CHANNELS":
            n = int(tokens[i + 1])
            joints[stack[-1]]["channels"] = tokens[i + 2 : i + 2 + n]
            i += 2 + n
        else:
            raise AssertionError(f"unexpected token {tok!r}")
        # End-site braces push a tuple; never a joint index.
    assert not stack
    assert tokens[i + 1] == "Frames:"
    frames = int(tokens[i + 2])
    assert tokens[i + 3 : i + 5] == ["Frame", "Time:"]
    frame_time = float(tokens[i + 5])
    lines = text.split("Frame Time:")[1].strip().splitlines()[1:]
    rows = [[float(v) for v in ln.split()] for ln in lines if ln.strip()]
    return {"joints": joints, "end_sites": end_sites, "frames": frames, "frame_time": frame_time, "rows": rows}


def _elementary(axis: str, deg: np.ndarray) -> np.ndarray:
    c, s = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    one, zero = np.ones_like(c), np.zeros_like(c)
    if axis == "X":
        m = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == "Y":
        m = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        m = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return np.moveaxis(np.array(m), [0, 1], [-2, -1])


def bvh_fk(parsed: dict) -> dict[str, np.ndarray]:
    """Global joint positions (T, 3) per joint name, file units and axes (textbook BVH FK)."""
    motion = np.array(parsed["rows"])
    T = motion.shape[0]
    col, pos, rot = 0, {}, {}
    for j, joint in enumerate(parsed["joints"]):
        trans = np.tile(joint["offset"], (T, 1))
        local = np.tile(np.eye(3), (T, 1, 1))
        for ch in joint["channels"]:
            if ch.endswith("position"):
                trans[:, "XYZ".index(ch[0])] = motion[:, col]
            else:
                local = local @ _elementary(ch[0], motion[:, col])
            col += 1
        if joint["parent"] < 0:
            pos[j], rot[j] = trans, local
        else:
            p = joint["parent"]
            pos[j] = pos[p] + np.einsum("tij,tj->ti", rot[p], trans)
            rot[j] = rot[p] @ local
    return {parsed["joints"][j]["name"]: pos[j] for j in pos}


def parse_trc_text(text: str) -> dict:
    lines = text.split("\n")
    head = lines[0].split("\t")
    keys, values = lines[1].split("\t"), lines[2].split("\t")
    header = dict(zip(keys, values))
    names = [n for n in lines[3].split("\t")[2:] if n]
    coords = [c for c in lines[4].split("\t") if c]
    rows = [ln.split("\t") for ln in lines[5:] if ln.strip()]
    data = np.array([[float(v) for v in r] for r in rows])
    return {"path_line": head, "header": header, "names": names, "coords": coords, "data": data}


# --- the skeleton ---------------------------------------------------------------------------


def test_segment_lengths_match_the_anthropometric_fractions():
    sk = hm.build_human_skeleton(H)
    f = hm.FRACTIONS
    rest = sk.rest_positions()
    at = lambda name: rest[sk.index(name)]  # noqa: E731
    for side in ("Left", "Right"):
        assert sk.segment_length(f"{side}Leg") == pytest.approx(f["thigh"] * H)
        assert sk.segment_length(f"{side}Foot") == pytest.approx(f["shank"] * H)
        assert sk.segment_length(f"{side}ForeArm") == pytest.approx(f["upper_arm"] * H)
        assert sk.segment_length(f"{side}Hand") == pytest.approx(f["forearm"] * H)
        tip = at(f"{side}HandIndex1") + sk.end_sites[sk.index(f"{side}HandIndex1")]
        assert np.linalg.norm(tip - at(f"{side}Hand")) == pytest.approx(f["hand"] * H)
        assert at(f"{side}Arm")[2] == pytest.approx(f["shoulder_height"] * H)
        assert at(f"{side}UpLeg")[2] == pytest.approx(f["hip_height"] * H)
        assert at(f"{side}Leg")[2] == pytest.approx(f["knee_height"] * H)
        assert at(f"{side}Foot")[2] == pytest.approx(f["ankle_height"] * H)
    assert np.linalg.norm(at("LeftArm") - at("RightArm")) == pytest.approx(f["shoulder_breadth"] * H)
    assert np.linalg.norm(at("LeftUpLeg") - at("RightUpLeg")) == pytest.approx(f["hip_breadth"] * H)
    assert at("Neck1")[2] == pytest.approx(f["chin_height"] * H)
    assert at("Head")[2] == pytest.approx(f["eye_height"] * H)
    assert (at("Head") + sk.end_sites[sk.index("Head")])[2] == pytest.approx(H)
    # Foot length: heel (sole, behind the ankle) to toe tip, in the rest pose.
    positions, rotations = hm.forward_kinematics(sk, sk.rest_root_position[None], np.tile(np.eye(3), (1, sk.n_joints, 1, 1)))
    kp = hm.keypoints_from_fk(sk, positions, rotations)
    assert np.linalg.norm(kp["l_toe"][0] - kp["l_heel"][0]) == pytest.approx(f["foot_length"] * H)
    assert kp["l_toe"][0, 2] == pytest.approx(0.0) and kp["l_heel"][0, 2] == pytest.approx(0.0)
    # Proportions scale with height.
    tall = hm.build_human_skeleton(1.90)
    assert tall.segment_length("LeftLeg") == pytest.approx(f["thigh"] * 1.90)


def test_cmu_joint_names_and_channel_layout():
    sk = hm.build_human_skeleton(H)
    expected = {
        "Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
        "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
        "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
        "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LThumb",
        "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightFingerBase", "RThumb",
    }  # fmt: skip
    assert expected <= set(sk.names)
    assert sk.names[0] == "Hips" and sk.n_channels == 6 + 3 * (sk.n_joints - 1)


# --- files -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def box_files(tmp_path_factory):
    out = tmp_path_factory.mktemp("box")
    return out, generate_demonstrations("box", out, count=2, seed=3)


def test_box_files_have_the_right_layout_frames_and_rate(box_files):
    out, paths = box_files
    assert [p.name for p in paths] == ["box_001.bvh", "box_002.bvh"]
    assert sorted(p.name for p in out.iterdir()) == ["box_001.bvh", "box_001.trc", "box_002.bvh", "box_002.trc"]
    for k, path in enumerate(paths, start=1):
        parsed = parse_bvh_text(path.read_text())
        motion = generate_motion("box", seed=3, index=k)
        n_channels = sum(len(j["channels"]) for j in parsed["joints"])
        assert parsed["frames"] == len(parsed["rows"]) == motion.frames
        assert 4.0 * 200 <= parsed["frames"] <= 7.0 * 200  # a 4-7 s demonstration
        assert parsed["frame_time"] == pytest.approx(0.005)
        assert all(len(r) == n_channels for r in parsed["rows"])
        assert n_channels == motion.channels.shape[1]
        assert parsed["joints"][0]["name"] == "Hips" and len(parsed["joints"][0]["channels"]) == 6
        # Y up, centimetres: the head top is about 175 units above the floor along Y.
        sk_rest = {j["name"]: j for j in parsed["joints"]}
        assert sk_rest["LeftLeg"]["offset"] == pytest.approx([0.0, -hm.FRACTIONS["thigh"] * H * 100, 0.0], abs=1e-3)

        trc = parse_trc_text(path.with_suffix(".trc").read_text())
        assert trc["path_line"][:3] == ["PathFileType", "4", "(X/Y/Z)"]
        hdr = trc["header"]
        assert float(hdr["DataRate"]) == 200.0 and hdr["Units"] == "cm"
        assert int(hdr["NumFrames"]) == motion.frames == trc["data"].shape[0]
        assert int(hdr["NumMarkers"]) == 8 and trc["names"] == list(BOX_CORNER_NAMES)
        assert trc["coords"][:3] == ["X1", "Y1", "Z1"] and len(trc["coords"]) == 24
        assert trc["data"][:, 0].tolist() == list(range(1, motion.frames + 1))
        assert trc["data"][1, 1] == pytest.approx(0.005)


def test_bvh_file_reproduces_the_in_memory_keypoints(box_files):
    """Textbook FK of the written file, then (x, y, z) cm Y-up -> (z, x, y) m Z-up."""
    _, paths = box_files
    parsed = parse_bvh_text(paths[0].read_text())
    pos = bvh_fk(parsed)
    motion = generate_motion("box", seed=3, index=1)
    for key, joint in [("pelvis", "Hips"), ("l_wrist", "LeftHand"), ("r_elbow", "RightForeArm"), ("l_ankle", "LeftFoot"), ("head", "Head")]:
        world = pos[joint][:, [2, 0, 1]] * 0.01
        assert np.abs(world - motion.keypoint(key)).max() < 1e-3
    # The TRC corners convert the same way and match the in-memory box.
    trc = parse_trc_text(paths[0].with_suffix(".trc").read_text())
    corners = trc["data"][:, 2:].reshape(-1, 8, 3)[:, :, [2, 0, 1]] * 0.01
    assert np.abs(corners - motion.object_points).max() < 1e-5


def test_same_seed_same_bytes_other_seed_differs(tmp_path):
    a = generate_demonstrations("box", tmp_path / "a", count=1, seed=11)[0]
    b = generate_demonstrations("box", tmp_path / "b", count=1, seed=11)[0]
    c = generate_demonstrations("box", tmp_path / "c", count=1, seed=12)[0]
    assert a.read_bytes() == b.read_bytes()
    assert a.with_suffix(".trc").read_bytes() == b.with_suffix(".trc").read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_bad_arguments_are_one_line_errors(tmp_path):
    for kwargs in ({"scenario": "dance"}, {"count": 0}, {"seed": -1}, {"height_m": 0.5}):
        args = {"scenario": "clap", "out_dir": tmp_path, **kwargs}
        with pytest.raises(MotionMeshError) as exc:
            generate_demonstrations(**args)
        assert "\n" not in str(exc.value) and str(exc.value)
    assert list(tmp_path.iterdir()) == []


def test_writers_are_atomic_and_validate(tmp_path):
    joints = [
        BvhJoint("Root", -1, np.zeros(3), ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")),
        BvhJoint("Child", 0, np.array([0.0, 10.0, 0.0]), ("Zrotation", "Yrotation", "Xrotation"), np.array([0.0, 5.0, 0.0])),
    ]
    target = tmp_path / "x.bvh"
    write_bvh(target, joints, np.zeros((3, 9)), 0.005)
    before = target.read_bytes()
    parsed = parse_bvh_text(before.decode())
    assert parsed["frames"] == 3 and parsed["end_sites"][1] == pytest.approx([0.0, 5.0, 0.0])
    bad = np.zeros((3, 9))
    bad[1, 4] = np.nan
    with pytest.raises(MotionMeshError):
        write_bvh(target, joints, bad, 0.005)
    with pytest.raises(MotionMeshError):
        write_bvh(target, joints, np.zeros((3, 8)), 0.005)
    assert target.read_bytes() == before  # the old file is untouched
    trc = tmp_path / "m.trc"
    pts = np.zeros((4, 2, 3))
    pts[2, 1] = np.nan  # a lost marker is an empty field
    write_trc(trc, ["a", "b"], pts, 100.0, units="mm")
    rows = trc.read_text().split("\n")
    assert rows[8].split("\t")[5:8] == ["", "", ""]
    with pytest.raises(MotionMeshError):
        write_trc(trc, ["a"], pts, 100.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.trc", "x.bvh"]  # no temp files left


# --- the tasks --------------------------------------------------------------------------------


def _box_frame(corners: np.ndarray):
    centre = corners.mean(axis=1)
    axes = [corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0], corners[:, 4] - corners[:, 0]]
    return centre, [a / np.linalg.norm(a, axis=1, keepdims=True) for a in axes]


@pytest.fixture(scope="module")
def box_motions():
    return [generate_motion("box", seed=0, index=k) for k in range(1, 6)]


@pytest.fixture(scope="module")
def clap_motions():
    return [generate_motion("clap", seed=0, index=k) for k in range(1, 6)]


def test_box_task_palms_on_faces_box_moves_right_to_left_feet_planted(box_motions):
    table = TABLE_HEIGHT_M * H / 1.75
    for m in box_motions:
        t, ev = m.times, m.events
        held = (t >= ev["grasp"]) & (t <= ev["release"])
        carried = (t >= ev["lifted"]) & (t <= ev["placed"])
        assert carried.sum() > 200
        centre, (ux, uy, uz) = _box_frame(m.object_points)
        for side, sign in (("l", 1.0), ("r", -1.0)):
            rel = m.keypoint(f"{side}_hand") - centre
            outside = sign * np.sum(rel * uy, axis=1) - BOX_SIZE_M[1] / 2
            assert np.all(np.abs(outside[held]) < 0.03), "palm off its box face while held"
            assert np.all(np.abs(np.sum(rel * ux, axis=1)[held]) < BOX_SIZE_M[0] / 2)
            assert np.all(np.abs(np.sum(rel * uz, axis=1)[held]) < BOX_SIZE_M[2] / 2)
            # The left hand holds the left (+y) face: left is +y when facing +x.
            assert np.all(sign * np.sum(rel * uy, axis=1)[held] > 0)
        # Starts on the right of the table, ends on its left, resting on the top both times.
        assert centre[0, 1] < -0.15 and centre[-1, 1] > 0.15
        bottom = m.object_points[:, :4, 2]
        assert np.abs(bottom[~held] - table).max() < 0.003
        assert centre[carried, 2].max() > table + BOX_SIZE_M[2] / 2 + 0.08  # lifted clear
        # The box only moves while held.
        before = t < ev["grasp"]
        assert np.ptp(centre[before], axis=0).max() < 0.002
        for point in ("l_ankle", "r_ankle", "l_heel", "r_heel", "l_toe", "r_toe"):
            assert np.ptp(m.keypoint(point), axis=0).max() < 0.01, f"{point} moved"
        assert max(m.metadata["max_reach_ratio"].values()) < 0.999  # no limb over-stretched


def test_box_let_go_opens_the_palms_before_they_rise(box_motions):
    """Palms that rise while still on the faces lift and drag the box they are letting go of:
    in PyBullet one was pulled off the table's near edge (seed 2, box 10 cm along). Opening
    first, a palm rises at most 0.4 cm before it is clear (the trunk straightening); opening
    and rising together, 1.8 cm."""
    for m in box_motions:
        t, ev = m.times, m.events
        after = t >= ev["release"]
        centre, (_, uy, _) = _box_frame(m.object_points)
        for side, sign in (("l", 1.0), ("r", -1.0)):
            palm = m.keypoint(f"{side}_palm")
            outside = sign * np.sum((palm - centre) * uy, axis=1) - BOX_SIZE_M[1] / 2
            released = np.flatnonzero(after)[0]
            clear = released + np.argmax(outside[released:] > 0.03)  # first 3 cm off its face
            risen = palm[released:clear, 2] - palm[released, 2]
            assert risen.max() < 0.01, f"{side} palm rose {risen.max() * 100:.1f} cm before it was clear of its face"
            assert palm[clear:, 2].max() > palm[released, 2] + 0.03  # it does rise, once clear


def test_clap_task_palms_on_thighs_then_claps_above_head(clap_motions):
    for m in clap_motions:
        t, ev = m.times, m.events
        early = t < min(0.25, ev["start"])
        for side in ("l", "r"):
            hip, knee, hand = m.keypoint(f"{side}_hip"), m.keypoint(f"{side}_knee"), m.keypoint(f"{side}_hand")
            axis = (knee - hip) / np.linalg.norm(knee - hip, axis=1, keepdims=True)
            along = np.sum((hand - hip) * axis, axis=1)
            perp = (hand - hip) - along[:, None] * axis
            thigh_len = np.linalg.norm(knee - hip, axis=1)
            assert np.all((along[early] > 0) & (along[early] < 0.5 * thigh_len[early])), "hand not along the thigh"
            assert np.all(np.linalg.norm(perp, axis=1)[early] < 0.13), "hand not on the thigh"
            assert np.all(perp[early, 0] > 0.05), "hand not on the front of the thigh"
        gap = np.linalg.norm(m.keypoint("l_hand") - m.keypoint("r_hand"), axis=1)
        meets = gap < 0.03
        starts = np.flatnonzero(meets[1:] & ~meets[:-1])  # separate contacts
        assert len(starts) >= 2
        head = m.keypoint("head")
        assert np.all(m.keypoint("l_hand")[meets, 2] > head[meets, 2])  # hands risen up
        for point in ("l_ankle", "r_ankle", "l_toe", "r_heel"):
            assert np.ptp(m.keypoint(point), axis=0).max() < 0.01
        # Back on the thighs at the end.
        assert np.linalg.norm(m.keypoint("l_hand")[-1] - m.keypoint("l_hand")[0]) < 0.04


def test_repetitions_differ_in_timing_and_amplitude_but_are_smooth(clap_motions, box_motions):
    for motions, event in ((clap_motions, "clap_1"), (box_motions, "grasp")):
        times = [m.events[event] for m in motions]
        assert np.ptp(times) > 0.1  # different start and time warp
        assert len({m.frames for m in motions}) > 1
        for m in motions:
            events = sorted(m.events.values())
            assert all(b > a for a, b in zip(events, events[1:]))
            step = np.linalg.norm(np.diff(m.keypoints, axis=0), axis=2).max()
            assert step < 0.02  # < 4 m/s at 200 Hz: no jumps
            assert np.abs(np.diff(m.channels[:, 3:], axis=0)).max() < 5.0  # degrees per frame
    # Amplitude: how high the hands go during the claps varies by centimetres.
    peaks = [m.keypoint("l_hand")[:, 2].max() for m in clap_motions]
    assert np.ptp(peaks) > 0.02
    lifts = [m.box_pose[0][:, 2].max() for m in box_motions]
    assert np.ptp(lifts) > 0.005
    # Noise is smooth, not white: second differences are tiny compared to the motion.
    pelvis = clap_motions[0].keypoint("pelvis")
    assert np.abs(np.diff(pelvis, 2, axis=0)).max() < 2e-4


def test_to_demonstration_and_other_heights():
    m = generate_motion("box", seed=1, index=2, height_m=1.60)
    demo = m.to_demonstration()
    assert demo.frames == m.frames and demo.rate_hz == 200.0 and demo.scenario == "box"
    assert demo.object_point_names == BOX_CORNER_NAMES and demo.subject_height_m == pytest.approx(1.60)
    held = (m.times >= m.events["grasp"]) & (m.times <= m.events["release"])
    centre, (_, uy, _) = _box_frame(m.object_points)
    outside = np.sum((m.keypoint("l_palm") - centre) * uy, axis=1) - BOX_SIZE_M[1] / 2
    assert np.abs(outside[held]).max() < 0.005
    assert math.isclose(m.skeleton.height_m, 1.60)
    assert generate_motion("clap", seed=0, index=1).object_points.shape[1] == 0
