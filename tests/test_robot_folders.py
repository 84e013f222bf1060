"""Robots are folders: ``--robot NAME|PATH`` everywhere, a copied folder runs without code edits,
an installed package adds robots by entry point, and services that disagree on a robot refuse."""

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from motionmesh.errors import ConfigError, MotionMeshError
from motionmesh.robots import registry
from motionmesh.robots.registry import known_robots, load_robot, robot_folder, use_robot

ROBOTS = Path(registry.__file__).resolve().parent


def copy_robot(source: str, folder: Path, name: str | None) -> Path:
    """A copy of one of our robot folders (its robot.toml and URDF), its name set to ``name``
    (None: the line dropped, so the folder names it)."""
    folder.mkdir(parents=True)
    for path in (ROBOTS / source).iterdir():
        if path.suffix in (".toml", ".urdf"):
            shutil.copy(path, folder / path.name)
    toml = folder / "robot.toml"
    lines = [line for line in toml.read_text().splitlines() if not line.startswith("name = ")]
    toml.write_text("\n".join(([f'name = "{name}"'] if name else []) + lines) + "\n")
    return folder


def test_a_copied_folder_is_known_by_its_name_and_described_by_its_own_files(tmp_path, forget_given_files):
    folder = copy_robot("hrp4", tmp_path / "lab_hrp4", None)
    assert use_robot(str(folder)) == "lab_hrp4" and "lab_hrp4" in known_robots()
    copy, ours = load_robot("lab_hrp4"), load_robot("hrp4")
    assert copy.name == "lab_hrp4" and copy.joint_names == ours.joint_names and copy.urdf_path.parent == folder
    assert copy.description_id != ours.description_id  # another robot.toml: another description
    named = copy_robot("jvrc1", tmp_path / "folder", "lab_jvrc1")
    assert use_robot(str(named)) == "lab_jvrc1" and robot_folder("lab_jvrc1") == named.resolve()


@pytest.mark.parametrize("make, said", [
    (lambda tmp: copy_robot("hrp4", tmp / "copy", "hrp4"), "its robot is named 'hrp4', as the robot in"),
    (lambda tmp: tmp, "no robot.toml"),
    (lambda tmp: tmp / "missing/", "robot folder"),
    (lambda tmp: copy_robot("hrp4", tmp / "bad", "a b"), "name must be letters, digits"),
])
def test_a_folder_that_is_no_robot_or_takes_anothers_name_is_one_line(tmp_path, forget_given_files, make, said):
    with pytest.raises(ConfigError) as error:
        use_robot(str(make(tmp_path)))
    assert said in str(error.value) and "\n" not in str(error.value)


def test_a_known_name_wins_over_a_folder_of_that_name_where_the_command_runs(tmp_path, monkeypatch):
    (tmp_path / "jvrc1").mkdir()  # an output folder, say
    monkeypatch.chdir(tmp_path)
    assert use_robot("jvrc1") == "jvrc1" and robot_folder("jvrc1") == ROBOTS / "jvrc1"
    with pytest.raises(ConfigError, match="no robot.toml"):
        use_robot("./jvrc1")  # a path is a path


def test_an_unknown_name_says_which_are_known_and_the_cli_says_it_in_one_line(capsys):
    from motionmesh.app.cli import main

    with pytest.raises(ConfigError, match=r"unknown robot 'asimo' \(known: hrp4, jvrc1"):
        use_robot("asimo")
    with pytest.raises(SystemExit) as exited:
        main(["learn", "--demos", "x", "--scenario", "box", "--robot", "asimo", "--out", "m.mmm"])
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert "argument --robot: unknown robot 'asimo'" in err and err.count("\n") == 1


def test_an_installed_package_adds_robots_through_an_entry_point(tmp_path, forget_given_files, monkeypatch):
    folder = copy_robot("hrp4", tmp_path / "plugin_robot", None)
    info = tmp_path / "site" / "robotpack-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: robotpack\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[motionmesh.robots]\nplugged = {__name__}:PLUGGED\n")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    monkeypatch.setattr(sys.modules[__name__], "PLUGGED", str(folder), raising=False)
    # known by its robot's name (its folder's here), whatever the entry point calls it
    assert "plugin_robot" in known_robots() and use_robot("plugin_robot") == "plugin_robot"
    assert robot_folder("plugin_robot") == folder and load_robot("plugin_robot").name == "plugin_robot"
    assert load_robot("plugin_robot").joint_names == load_robot("hrp4").joint_names


def test_a_controller_refuses_a_bridge_or_a_model_of_a_robot_described_otherwise(robot, box_model, tmp_path,
                                                                                   forget_given_files):
    from dataclasses import replace

    from controller.core import ControllerConfig, ControllerCore

    meta = {"robot": "hrp4", "joint_names": list(robot.joint_names), "robot_id": "0" * 64, "objects": []}
    with pytest.raises(MotionMeshError, match="the bridge's hrp4 is described otherwise"):
        ControllerCore().configure(meta)
    core = ControllerCore()
    core.configure({**meta, "robot_id": robot.description_id})
    assert box_model.metadata["robot_id"] == robot.description_id  # learning records it
    with pytest.raises(MotionMeshError, match="learned for a hrp4 described otherwise"):
        core.prepare(replace(box_model, metadata={**box_model.metadata, "robot_id": "1" * 64}))


def test_copies_of_hrp4_and_jvrc1_run_with_robot_path(tmp_path, forget_given_files):
    """Copies of our two robots' folders, under other names, learn and run: HRP-4's (a plain
    URDF) through every service of ``up``, JVRC-1's (its URDF from a package) through ``reproduce``."""
    from learning.demos.generate import generate_demonstrations
    from learning.pipeline import learn
    from learning.settings import load_learn_settings
    from motionmesh.app.cli import main
    from motionmesh.model_artifact import save_model
    from tests.test_services import _free_endpoint

    demos = generate_demonstrations("box", tmp_path / "demos", count=3, seed=0)
    hrp4 = copy_robot("hrp4", tmp_path / "lab_hrp4", None)
    use_robot(str(hrp4))
    model = save_model(learn(demos, "box", "lab_hrp4", load_learn_settings()), tmp_path / "lab_hrp4.mmm")
    out = tmp_path / "run"
    assert main(["up", "--robot", str(hrp4), "--model", str(model), "--lockstep", "--duration", "2.0",
                 "--out", str(out), "--endpoint", _free_endpoint(), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["robot"] == "lab_hrp4" and summary["controller"]["outcomes"].get("full", 0) > 200
    assert summary["bridge"]["commands_applied"] == 400 and summary["restarts"]["controller"] == 0
    jvrc1 = copy_robot("jvrc1", tmp_path / "lab_jvrc1", None)
    use_robot(str(jvrc1))
    model = save_model(learn(demos, "box", "lab_jvrc1", load_learn_settings()), tmp_path / "lab_jvrc1.mmm")
    assert main(["reproduce", "--model", str(model), "--robot", str(jvrc1), "--out", str(tmp_path / "rep"),
                 "--quiet"]) == 0
    metrics = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert metrics["settings"]["robot"] == "lab_jvrc1" and not metrics["fell"]
    assert np.isfinite(metrics["hand_object_error_mean"])


def test_every_key_of_robot_toml_is_set_by_a_shipped_robot_so_every_field_is_reachable_from_a_file():
    """Each field of :class:`RobotFile` (tables of tables by any of their entries) is a key one of
    our robot.toml files sets: the loader reads it, or the file would be refused."""
    import dataclasses
    import tomllib
    import typing

    from motionmesh.robots.robot_file import RobotFile

    def keys(table, prefix=""):  # the dotted key paths a parsed file sets, entries of a table of tables as "*"
        for key, value in table.items():
            path = f"{prefix}{key}"
            yield path
            if isinstance(value, dict):
                entries = value.values() if value and all(isinstance(v, dict) for v in value.values()) else ()
                yield from keys(value, f"{path}.")
                for entry in entries:
                    yield from keys(entry, f"{path}.*.")
            elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
                for entry in value:
                    yield from keys(entry, f"{path}.*.")

    def fields(cls, prefix=""):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            path, hint = f"{prefix}{f.name}", hints[f.name]
            yield path
            inner = [a for a in typing.get_args(hint) if dataclasses.is_dataclass(a)]
            if dataclasses.is_dataclass(hint) or (inner and typing.get_origin(hint) not in (tuple, dict)):
                yield from fields(hint if dataclasses.is_dataclass(hint) else inner[0], f"{path}.")
            elif inner:  # an array of tables or a table of tables
                yield from fields(inner[0], f"{path}.*.")

    set_somewhere = set()
    for name in ("hrp4", "jvrc1"):
        set_somewhere |= set(keys(tomllib.loads((ROBOTS / name / "robot.toml").read_text())))
    missing = [path for path in fields(RobotFile) if path not in set_somewhere]
    assert not missing, f"no shipped robot.toml sets {missing}"
    assert "collision.cylinders.*.body" in set_somewhere and "soles.add.*.offset" in set_somewhere  # the walk looks deep


def test_a_robot_file_is_refused_in_the_loaders_one_error_style(tmp_path):
    """Errors in robot.toml read as in any other settings file: ``<file>: [<table>] key ...``."""
    folder = copy_robot("hrp4", tmp_path / "mine", "mine")
    toml = folder / "robot.toml"
    text = toml.read_text()
    cases = {
        text.replace('offset = [-0.04, 0.0, 0.285]', 'offset = [-0.04, 0.285]', 1):
            f"{toml}: [points.chest] offset must be [x, y, z] (three finite numbers), got [-0.04, 0.285]",
        text.replace('[points.neck]\nlink = "NECK_Y_LINK"', '[points.neck]\nlnk = "NECK_Y_LINK"', 1):
            f"{toml}: [points.neck]: unknown key 'lnk' (known: link, offset)",
        text.replace('passive_joints = []', 'passive_joints = ["NOSE"]', 1):
            f"{toml}: passive_joints: ['NOSE'] not in the URDF",
    }
    for edited, message in cases.items():
        assert edited != text
        toml.write_text(edited)
        with pytest.raises(ConfigError) as error:
            registry.load_robot_folder(folder)
        assert str(error.value) == message
