"""One config object per service, from its own TOML table (``--config FILE``): the shipped
file is the defaults, bad files are one line before anything starts, flags win over the file."""

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from controller.core import ControllerConfig
from controller.settings import IKSettings
from learning.service import LearningConfig
from motionmesh.app.services import service_config
from motionmesh.app.up import SERVICE_SECTIONS, UpSettings, check_services_config, run_up
from motionmesh.config import section_from_toml
from motionmesh.errors import ConfigError
from recorder.service import RecorderConfig
from robot_bridge.safety import TripLimits
from robot_bridge.service import BridgeConfig

SHIPPED = Path(__file__).resolve().parent.parent / "configs" / "services.toml"
CLASSES = {"learning": LearningConfig, "recorder": RecorderConfig, "bridge": BridgeConfig,
           "controller": ControllerConfig}


def write(tmp_path, text: str) -> Path:
    path = tmp_path / "services.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("section", SERVICE_SECTIONS)
def test_the_shipped_file_holds_every_service_and_says_its_defaults(section):
    # configs/services.toml documents the defaults: it must build exactly the default object
    assert section_from_toml(SHIPPED, section, CLASSES[section]) == CLASSES[section]()
    assert check_services_config(SHIPPED)[section] == ["--config", str(SHIPPED)]  # the file has the section


def test_a_table_sets_what_it_names_and_nested_tables_set_nested_configs(tmp_path):
    path = write(tmp_path, '[bridge]\nrobot = "jvrc1"\nphysics_step_s = 0.001\nsolver_iterations = 20\n'
                           '[bridge.trips]\ntilt_deg = 20\n')
    config = section_from_toml(path, "bridge", BridgeConfig)
    assert config.robot == "jvrc1" and config.physics_step_s == 0.001 and config.solver_iterations == 20
    assert config.trips == TripLimits(tilt_deg=20.0)
    assert isinstance(config.trips.tilt_deg, float)
    assert config.lockstep is False and config.duration_s is None  # the rest: defaults


@pytest.mark.parametrize("text, words", [
    ('[bridge]\nrobt = "jvrc1"\n', ["[bridge]", "unknown key 'robt'", "known: robot"]),
    ('[bridge]\nlockstep = 1\n', ["lockstep must be bool", "got 1"]),
    ('[bridge]\nsolver_iterations = 2.5\n', ["solver_iterations must be int"]),
    ('[bridge.trips]\ntilt = 10\n', ["[bridge.trips]: unknown key 'tilt'"]),
    ('[bridge.trips]\nsole_slip_m = -0.01\n', ["sole_slip_m must be > 0"]),
    ('[bridge]\ntrips = 3\n', ["[bridge.trips] must be a table"]),
    ('[controller.ik]\ntick_budget_s = 0.01\n', ["tick budget (0.01 s) must be shorter than its period"]),
    ('[controller.ik]\nk_cf = 2\n', ["[controller.ik]", "k_cf is a gain", "got 2"]),
    ('[controller]\nmethod = "joints"\n', ["method must be one of mesh, joint", "'joints'"]),
    ('[controller]\ntick_budget_s = 0.002\n', ["unknown key 'tick_budget_s'"]),
    ('[recorder]\nmeta_timeout_s = 0\n', ["meta_timeout_s must be > 0"]),
    ('[controler]\nname = "a"\n', ["unknown section [controler]"]),
    ('[bridge\nrobot = 1\n', ["not valid TOML"]),
    ('[bridge.trips]\ntilt_deg = inf\n', ["tilt_deg must be finite"]),
    ('[bridge]\nphysics_step_s = 0.003\n', ["[bridge]", "must divide the 5 ms period"]),
])
def test_bad_files_name_the_file_and_the_key(tmp_path, text, words):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as error:
        check_services_config(path)
    message = str(error.value)
    assert str(path) in message and "\n" not in message
    for word in words:
        assert word in message


def test_a_service_pointed_at_a_file_without_its_table_is_told_so(tmp_path):
    path = write(tmp_path, '[learning]\nstore = "elsewhere"\n')
    with pytest.raises(ConfigError, match=r"no \[controller\] section \(found: learning\)"):
        section_from_toml(path, "controller", ControllerConfig)


def test_flags_given_on_the_command_line_win_over_the_file(tmp_path):
    path = write(tmp_path, '[controller]\nname = "left"\nsettle_s = 2.5\n[controller.ik]\ntick_budget_s = 0.002\n')
    args = argparse.Namespace(config=str(path))
    config = service_config(args, "controller", ControllerConfig, name="right", settle_s=None, task=None)
    assert config == ControllerConfig(name="right", settle_s=2.5, ik=IKSettings(tick_budget_s=0.002))
    assert service_config(argparse.Namespace(config=None), "controller", ControllerConfig, name=None) == ControllerConfig()


def run_cli(*args):
    proc = subprocess.run([sys.executable, "-m", "motionmesh", *map(str, args)], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "MOTIONMESH_DEBUG": ""})
    return proc.returncode, proc.stdout, proc.stderr


def test_each_service_refuses_a_bad_file_with_one_line_before_it_starts(tmp_path):
    path = write(tmp_path, '[bridge]\nlockstep = "yes"\n[controller]\nsettle_s = -1\n[recorder]\nrobt = 1\n'
                           '[learning]\nstore = 3\n')
    for argv, words in ((["bridge", "--scene-model", tmp_path / "missing.mmm"], "lockstep must be bool"),
                        (["controller"], "settle_s must be >= 0"),
                        (["recorder", "--out", tmp_path / "r.rrd"], "unknown key 'robt'"),
                        (["learning-service", "--store", tmp_path / "store"], "store must be str")):
        code, out, err = run_cli(*argv, "--config", path, "--connect", "tcp/127.0.0.1:1")
        assert code == 2, (argv, out, err)
        lines = [line for line in err.splitlines() if "pybullet build time" not in line]
        assert len(lines) == 1 and words in lines[0] and "Traceback" not in err, (argv, err)
    assert not (tmp_path / "r.rrd").exists() and not (tmp_path / "store").exists()


def test_up_refuses_a_bad_file_before_anything_starts(tmp_path):
    path = write(tmp_path, '[bridge.trips]\ntilt_deg = "steep"\n')
    out = tmp_path / "run"
    with pytest.raises(ConfigError, match="tilt_deg must be float"):
        run_up(UpSettings(out=str(out), config=str(path), model=str(tmp_path / "missing.mmm"), quiet=True))
    assert not out.exists()


def test_up_live_refuses_a_bad_address_or_no_display_before_anything_starts(tmp_path, monkeypatch):
    from motionmesh.errors import MotionMeshError

    out = tmp_path / "run"
    with pytest.raises(ConfigError, match="live_url must be a rerun gRPC address"):
        run_up(UpSettings(out=str(out), live="http://127.0.0.1:9876", model=str(tmp_path / "missing.mmm"), quiet=True))
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(MotionMeshError, match="--live: no display here"):
        run_up(UpSettings(out=str(out), live="spawn", model=str(tmp_path / "missing.mmm"), quiet=True))
    assert not out.exists()


def _table_keys(text: str) -> dict[str, set[str]]:
    """The keys each table of a TOML file's text lists: set, or shown in a comment (``# key =``,
    a default TOML cannot write, such as None)."""
    import re

    tables, table = {}, None
    for line in text.splitlines():
        header = re.match(r"^#?\s*\[\[?([\w.]+)\]\]?\s*$", line)  # a table, an array of tables, or one shown
        if header:
            table = header.group(1)
            tables[table] = set()
            continue
        key = re.match(r"^#?\s*(\w+)\s*=", line)
        if table is not None and key:
            tables[table].add(key.group(1))
    return tables


def _fields(config_class, table: str):
    """(table, field) of every field of a settings dataclass, a nested dataclass as its sub-table."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(config_class)
    for f in dataclasses.fields(config_class):
        hint = hints[f.name]
        element = typing.get_args(hint)[0] if typing.get_origin(hint) is tuple and typing.get_args(hint)[-1:] == (
            Ellipsis,) else None
        if dataclasses.is_dataclass(hint):
            yield from _fields(hint, f"{table}.{f.name}")
        elif dataclasses.is_dataclass(element):  # an array of tables, [[name]]
            yield from _fields(element, f"{table}.{f.name}")
        else:
            yield table, f.name


@pytest.mark.parametrize("section", SERVICE_SECTIONS)
def test_the_shipped_file_lists_every_key_of_every_table_so_every_field_is_reachable_from_a_file(section):
    listed = _table_keys(SHIPPED.read_text())
    missing = [f"[{table}] {name}" for table, name in _fields(CLASSES[section], section)
               if name not in listed.get(table, set())]
    assert not missing, f"configs/services.toml does not list {missing}"
