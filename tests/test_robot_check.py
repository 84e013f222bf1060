"""``motionmesh robot check DIR``: our two robots pass, and a broken robot folder is a clear
error (one line where it does not load, a failed check where it loads but is wrong)."""

import shutil
from pathlib import Path

import pytest

from motionmesh.app.cli import main
from motionmesh.app.robot_check import check_robot

ROBOTS = Path(__file__).resolve().parents[1] / "motionmesh" / "robots"


@pytest.mark.parametrize("name", ["hrp4", "jvrc1"])
def test_our_robots_pass_every_check(name, capsys):
    assert main(["robot", "check", str(ROBOTS / name)]) == 0
    out = capsys.readouterr().out
    assert out.count("[ok]") == 5 and "[FAIL]" not in out and out.strip().endswith("robot check: all passed")


def _broken(tmp_path, edit) -> Path:
    """A copy of HRP-4's folder with ``edit`` applied to its robot.toml."""
    folder = tmp_path / "myrobot"
    folder.mkdir()
    shutil.copy(ROBOTS / "hrp4" / "hrp4.urdf", folder)
    folder.joinpath("robot.toml").write_text(edit((ROBOTS / "hrp4" / "robot.toml").read_text()))
    return folder


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace('link = "WAIST_LINK"', 'link = "WAIST"', 1), "robot.toml: [points.pelvis] link: unknown link 'WAIST'"),
    (lambda t: t.replace("[soles]", "[soles", 1), "robot.toml:"),
    (lambda t: t.replace('size = [0.22, 0.13]', '', 1), "robot.toml: [soles]: size is missing"),
    (lambda t: t.replace('radius = 0.161', 'radius = "wide"', 1), "robot.toml: [collision.cylinders[0]] radius must be float"),
    (lambda t: t.replace('name = "hrp4"', 'name = "hrp4"\nsole_count = 2', 1), "robot.toml: unknown key 'sole_count'"),
    (lambda t: t.replace('["L_HAND", "R_HAND"],', '["L_HAND"],', 1), "robot.toml: [collision] contact_pairs must be an array of [name, name] pairs"),
    (lambda t: t.replace('["L_HAND", "R_HAND"],', '["L_HAND", "NOSE"],', 1), "robot.toml: [collision] contact_pairs: ('L_HAND', 'NOSE') does not name two collision bodies"),
    (lambda t: t.replace('unit = "deg"', 'unit = "grad"', 1), "robot.toml: [configurations.half_sitting]: unit must be 'rad' or 'deg'"),
    (lambda t: t.replace('urdf = "hrp4.urdf"', 'urdf = "missing.urdf"', 1), "missing.urdf not found"),
])
def test_a_folder_that_does_not_load_is_one_line(tmp_path, capsys, edit, message):
    folder = _broken(tmp_path, edit)
    assert main(["robot", "check", str(folder), "--no-physics"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("motionmesh: error: ") and message in err and "\n" not in err, err


def test_a_folder_without_a_robot_is_one_line(tmp_path, capsys):
    assert main(["robot", "check", str(tmp_path), "--no-physics"]) == 2
    assert "no robot.toml" in capsys.readouterr().err


def test_a_point_given_in_millimetres_fails_its_check(tmp_path):
    folder = _broken(tmp_path, lambda t: t.replace("[points.head]\n", "[points.head]\n# in mm by mistake\n", 1)
                     .replace('offset = [0.0, 0.0, 0.0]          # waist origin', 'offset = [0.0, 0.0, 80.0]  # waist', 1))
    name, checks = check_robot(folder, physics=False)
    failed = [c for c in checks if not c.ok]
    assert name == "hrp4" and [c.name for c in failed] == ["points and capsules on their links"]  # its robot.toml names it
    assert "point pelvis at 80.00 m" in failed[0].detail


def test_sole_frames_off_the_real_soles_fail_the_standing_check(tmp_path):
    """Sole frames named on the ankles (93 mm above the real soles): the robot is placed with its
    feet in the floor."""
    folder = _broken(tmp_path, lambda t: t.replace('frames = ["L_SOLE", "R_SOLE"]', 'frames = ["L_ANKLE_R_LINK", "R_ANKLE_R_LINK"]', 1))
    _, checks = check_robot(folder)
    failed = [c for c in checks if not c.ok]
    assert [c.name for c in failed] == ["stands in PyBullet"] and "mm from it" in failed[0].detail
