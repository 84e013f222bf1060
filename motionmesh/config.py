"""Configuration files (TOML) and the scenarios' point sets.

The TOML files live in the repository's top-level ``configs/`` folder; ``MOTIONMESH_CONFIG_DIR``
points elsewhere (a deployment's own folder, a test's temporary one).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path

from motionmesh.errors import ConfigError
from motionmesh.keypoints import CANONICAL_KEYPOINTS

KNOWN_SCENARIOS = ("clap", "box")
#: How a robot runs a task: on its feet, or with its waist welded on a seat and its legs locked.
POSTURES = ("standing", "sitting")


def config_dir() -> Path:
    """The folder holding ``learning.toml``, ``scenarios/`` and ``skeleton_maps.toml``.

    ``MOTIONMESH_CONFIG_DIR`` if set, else the checkout's ``configs/`` (editable installs,
    docker), else the copy a wheel installs under ``<prefix>/share/motionmesh/configs``.
    """
    override = os.environ.get("MOTIONMESH_CONFIG_DIR")
    if override:
        folder = Path(override)
        if not folder.is_dir():
            raise ConfigError(f"MOTIONMESH_CONFIG_DIR={folder} is not a folder")
        return folder
    candidates = [Path(__file__).resolve().parent.parent / "configs",
                  Path(sys.prefix) / "share" / "motionmesh" / "configs"]
    for folder in candidates:
        if (folder / "learning.toml").is_file():
            return folder
    raise ConfigError(f"configuration folder not found (looked in {', '.join(map(str, candidates))}; "
                      f"set MOTIONMESH_CONFIG_DIR)")


def read_toml(path: Path) -> dict:
    """Parse a TOML file, turning every failure into one clear :class:`ConfigError`."""
    try:
        with open(path, "rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError(f"config file {path} not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read ({exc.strerror})") from None


def section_from_toml(path, section: str, config_class):
    """A service's config object (a dataclass) from the ``[section]`` table of a TOML file.

    Every key is optional (the dataclass's default stands); a nested dataclass field is a
    sub-table (``[bridge.trips]``). An unknown key, a value of the wrong type or a missing
    section is one :class:`ConfigError` naming the file and the key: a typo in a safety
    threshold must not pass as the default.
    """
    raw = read_toml(Path(path))
    if section not in raw or not isinstance(raw[section], dict):
        raise ConfigError(f"{path}: no [{section}] section (found: {', '.join(sorted(raw)) or 'none'})")
    return _build(config_class, raw[section], f"{path}: [{section}]")


def sections_in_toml(path, known: tuple[str, ...]) -> tuple[str, ...]:
    """The service sections a TOML file holds, of ``known``; a :class:`ConfigError` for any
    other top-level key (a misspelt ``[controler]`` would pass silently as the defaults)."""
    raw = read_toml(Path(path))
    unknown = sorted(set(raw) - set(known))
    if unknown:
        raise ConfigError(f"{path}: unknown section [{unknown[0]}] (known: {', '.join(known)})")
    return tuple(name for name in known if name in raw)


def _build(config_class, table: dict, where: str):
    hints = typing.get_type_hints(config_class)
    fields = {f.name: f for f in dataclasses.fields(config_class)}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(fields)})")
    values = {}
    for name, value in table.items():
        values[name] = _value(hints[name], value, f"{where} {name}")
    try:
        return config_class(**values)
    except (ConfigError, ValueError) as exc:  # its own range checks, said with the file
        raise ConfigError(f"{where}: {exc}") from None


def _value(hint, value, where: str):
    """``value`` checked against the annotation ``hint`` (bool, int, float, str, a dataclass,
    ``tuple[str, ...]`` from an array of strings, ``dict[str, str]`` from a table of strings, or
    one of them or None; TOML has no null, so None is only ever the default)."""
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union \
        else (hint,)
    options = tuple(o for o in options if o is not type(None))
    for option in options:
        if dataclasses.is_dataclass(option) and isinstance(value, dict):
            return _build(option, value, where)
        if option == tuple[str, ...] and isinstance(value, list) and all(isinstance(v, str) for v in value):
            return tuple(value)
        if option == dict[str, str] and isinstance(value, dict) and all(isinstance(v, str) for v in value.values()):
            return dict(value)
        if option is bool and isinstance(value, bool):
            return value
        if option is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        if option is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):  # TOML's inf would silently switch a threshold off
                raise ConfigError(f"{where} must be finite, got {value!r}")
            return float(value)
        if option is str and isinstance(value, str):
            return value
    names = " or ".join(_type_name(o) for o in options)
    raise ConfigError(f"{where} must be {names}, got {value!r}")


def _type_name(option) -> str:
    if dataclasses.is_dataclass(option):
        return "a table"
    if option == tuple[str, ...]:
        return "an array of strings"
    if option == dict[str, str]:
        return "a table of strings"
    return option.__name__


@dataclass(frozen=True)
class Scenario:
    """A task's distance-mesh point set (paper sec. II-A).

    Attributes:
        name: ``clap`` or ``box``.
        robot_points: canonical keypoints that are mesh points on the robot (links).
        object_points: object point names (for example the box's corners).
    """

    name: str
    description: str
    robot_points: tuple[str, ...]
    object_points: tuple[str, ...]

    @property
    def point_names(self) -> tuple[str, ...]:
        """All mesh points: robot points first, then object points (paper: n = l + o)."""
        return self.robot_points + self.object_points

    @property
    def n_points(self) -> int:
        return len(self.point_names)

    @property
    def n_edges(self) -> int:
        return self.n_points * (self.n_points - 1) // 2


def load_scenario(name: str) -> Scenario:
    """The scenario ``name`` from ``configs/scenarios/<name>.toml``."""
    if name not in KNOWN_SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r} (known: {', '.join(KNOWN_SCENARIOS)})")
    path = config_dir() / "scenarios" / f"{name}.toml"
    raw = read_toml(path)
    try:
        robot_points = tuple(str(p) for p in raw["robot_points"])
        object_points = tuple(str(p) for p in raw.get("object_points", []))
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"{path}: needs a list 'robot_points' ({exc})") from None
    unknown = [p for p in robot_points if p not in CANONICAL_KEYPOINTS]
    if unknown:
        raise ConfigError(f"{path}: unknown keypoints {unknown} (known: {', '.join(CANONICAL_KEYPOINTS)})")
    names = robot_points + object_points
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: a point is listed twice")
    return Scenario(
        name=str(raw.get("name", name)),
        description=str(raw.get("description", "")),
        robot_points=robot_points,
        object_points=object_points,
    )
