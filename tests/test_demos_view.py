"""``motionmesh demos view``: demonstrations recorded beside the robot they were retargeted onto,
read back with rerun's own reader."""

import os
import subprocess
import sys

import numpy as np
import pytest

from learning.demos.generate import generate_demonstrations
from motionmesh.app.demos_view import HUMAN_SHIFT_M, write_demos_recording
from tests.test_recording import blueprint_view_names, read_recording


@pytest.fixture(scope="module")
def demos_view(tmp_path_factory):
    folder = tmp_path_factory.mktemp("demos")
    files = generate_demonstrations("box", folder, count=2, seed=4)
    out = tmp_path_factory.mktemp("view") / "demos.rrd"
    return files, write_demos_recording([folder], "hrp4", out), read_recording(out), out


def test_each_demonstration_follows_the_last_with_the_human_beside_the_robot(demos_view):
    from learning.demonstration import LEARNING_RATE_HZ
    from learning.demos.loader import load_demonstration

    files, result, data, out = demos_view
    frames = [row["frames"] for row in result["demonstrations"]]
    assert len(frames) == 2 and all(f > 500 for f in frames)
    # the robot: one state per frame of each, its joints by limb, its COM margin
    assert len(data["/transforms/base"]["Transform3D:translation"]) == sum(frames)
    assert len(data["/joints/right_arm/measured"]["Scalars:scalars"]) == sum(frames)
    assert len(data["/balance/com_margin"]["Scalars:scalars"]) == sum(frames)
    # the human's keypoints, as read from the file, shifted beside the robot
    keypoints = data["/human/keypoints"]["Points3D:positions"]
    assert len(keypoints) == sum(frames)
    labels = data["/human/keypoints"]["Points3D:labels"][0]
    demo = load_demonstration(sorted(files)[0]).resampled(LEARNING_RATE_HZ)
    head = labels.index("head")
    first = np.asarray(keypoints[0], dtype=float)
    assert first[head, 2] == pytest.approx(demo.keypoints[0, list(demo.keypoint_names).index("head"), 2], abs=0.02)
    pelvis = first[labels.index("pelvis")]
    robot_base = np.asarray(data["/transforms/base"]["Transform3D:translation"][0], dtype=float).ravel()
    assert pelvis[1] - robot_base[1] == pytest.approx(HUMAN_SHIFT_M[1], abs=0.15)
    # bones join keypoints: each segment's ends are two of the frame's keypoints
    bones = np.asarray(data["/human/bones"]["LineStrips3D:strips"][0], dtype=float)
    assert len(bones) >= 15
    for segment in bones:
        assert max(np.linalg.norm(first - end, axis=1).min() for end in segment) < 1e-5  # both ends
    # the box's 12 edges beside each
    assert all(len(s) == 12 for s in data["/human/object"]["LineStrips3D:strips"][:5])
    assert len(data["/robot_object"]["LineStrips3D:strips"]) == sum(frames)
    events = [t[0] if isinstance(t, list) else t for t in data["/events"]["TextLog:text"]]
    assert [e.split(":")[0] for e in events] == ["box_001.bvh", "box_002.bvh"] and "retargeting rms" in events[0]
    assert "retargeted robot, and the human at its left" in blueprint_view_names(out)


def test_bad_input_is_one_line_and_no_file(tmp_path):
    env = {**os.environ, "MOTIONMESH_DEBUG": ""}
    for args, words in (([tmp_path, "--out", tmp_path / "d.rrd"], "no demonstration files"),
                        ([tmp_path, "--out", tmp_path / "d.png"], "ends in .rrd"),
                        ([tmp_path, "--out", tmp_path / "none" / "d.rrd"], "does not exist")):
        proc = subprocess.run([sys.executable, "-m", "motionmesh", "demos", "view", *map(str, args), "--quiet"],
                              capture_output=True, text=True, timeout=120, env=env)
        lines = [line for line in proc.stderr.splitlines() if line.strip() and "pybullet build time" not in line]
        assert proc.returncode == 2 and len(lines) == 1 and words in lines[0], proc.stderr
    assert not list(tmp_path.rglob("d.*"))
