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
from dataclasses import dataclass, field
from pathlib import Path

from motionmesh.errors import ConfigError
from motionmesh.keypoints import CANONICAL_KEYPOINTS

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
    except RecursionError:
        raise ConfigError(f"{path}: not valid TOML (nested too deep)") from None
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
    return _build(config_class, raw[section], str(path), section)


def file_from_toml(path, file_class):
    """A whole TOML file as a dataclass whose fields are its tables (``learning.toml``) or keys
    (a scenario file), by the same rules and errors as :func:`section_from_toml`."""
    return _build(file_class, read_toml(Path(path)), str(path))


def file_from_text(text: str, where: str, file_class):
    """:func:`file_from_toml` of a file's ``text`` already read (hashed, or carried by a message);
    ``where`` names it in errors."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML ({exc})") from None
    except RecursionError:  # arrays nested hundreds deep (a hostile job's text)
        raise ConfigError(f"{where}: not valid TOML (nested too deep)") from None
    return _build(file_class, raw, where)


def sections_in_toml(path, known: tuple[str, ...]) -> tuple[str, ...]:
    """The service sections a TOML file holds, of ``known``; a :class:`ConfigError` for any
    other top-level key (a misspelt ``[controler]`` would pass silently as the defaults)."""
    raw = read_toml(Path(path))
    unknown = sorted(set(raw) - set(known))
    if unknown:
        raise ConfigError(f"{path}: unknown section [{unknown[0]}] (known: {', '.join(known)})")
    return tuple(name for name in known if name in raw)


def _build(config_class, table: dict, path: str, name: str = ""):
    """``config_class`` from the TOML ``table`` named ``name`` (dotted; "" for a file's top level)
    of the file at ``path``. The one error style of every settings file: ``<file>: [<table>]``,
    then the key and what is wrong with it."""
    where = f"{path}: [{name}]" if name else f"{path}:"
    hints = typing.get_type_hints(config_class)
    fields = {f.name: f for f in dataclasses.fields(config_class)}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        tables = not name and all(_table_class(hints[f]) is not None for f in fields)
        what = f"table [{unknown[0]}]" if tables else f"key {unknown[0]!r}"
        raise ConfigError(f"{where.rstrip(':')}: unknown {what} (known: {', '.join(fields)})")
    values = {}
    for key, value in table.items():
        if _table_class(hints[key]) is not None:
            dotted = f"{name}.{key}" if name else key
            if not isinstance(value, dict):
                raise ConfigError(f"{path}: [{dotted}] must be a table, got {value!r}")
            values[key] = _build(_table_class(hints[key]), value, path, dotted)
        elif _dict_of_tables_class(hints[key]) is not None:
            dotted = f"{name}.{key}" if name else key
            if not isinstance(value, dict) or not all(isinstance(v, dict) for v in value.values()):
                raise ConfigError(f"{path}: [{dotted}] must be a table of tables ([{dotted}.<name>]), "
                                  f"got {value!r:.80}")
            values[key] = {entry: _build(_dict_of_tables_class(hints[key]), v, path, f"{dotted}.{entry}")
                           for entry, v in value.items()}
        elif _array_of_tables_class(hints[key]) is not None:
            dotted = f"{name}.{key}" if name else key
            if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
                raise ConfigError(f"{path}: [[{dotted}]] must be an array of tables, got {value!r:.80}")
            values[key] = tuple(_build(_array_of_tables_class(hints[key]), v, path, f"{dotted}[{k}]")
                                for k, v in enumerate(value))
        else:
            values[key] = _value(hints[key], value, f"{where} {key}")
    try:
        return config_class(**values)
    except (ConfigError, ValueError) as exc:  # its own range checks, said with the file
        raise ConfigError(f"{where.rstrip(':')}: {exc}") from None


def _array_of_tables_class(hint):
    """The dataclass of an array of tables (``tuple[Dataclass, ...]``, TOML's ``[[name]]``), else None."""
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis and dataclasses.is_dataclass(args[0]):
            return args[0]
    return None


def _dict_of_tables_class(hint):
    """The dataclass of a table of tables (``dict[str, Dataclass]``, TOML's ``[name.<key>]``), else None."""
    if typing.get_origin(hint) is dict:
        args = typing.get_args(hint)
        if len(args) == 2 and args[0] is str and dataclasses.is_dataclass(args[1]):
            return args[1]
    return None


def _table_class(hint):
    """The dataclass a field's annotation names (alone, or with None), else None: a sub-table."""
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union \
        else (hint,)
    classes = [o for o in options if dataclasses.is_dataclass(o)]
    return classes[0] if classes else None


def _value(hint, value, where: str):
    """``value`` checked against the annotation ``hint`` (bool, int, float, str,
    ``tuple[str, ...]`` from an array of strings, :data:`Vector3`, :data:`Vector2`, an array of
    :data:`NamePair`, ``dict[str, str]`` / ``dict[str, float]`` from a table of strings / numbers,
    or one of them or None; TOML has no null, so None is only ever the default)."""
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union \
        else (hint,)
    options = tuple(o for o in options if o is not type(None))
    for option in options:
        if option == tuple[str, ...] and isinstance(value, list) and all(isinstance(v, str) for v in value):
            return tuple(value)
        if option == Vector3 and isinstance(value, list) and len(value) == 3 and all(map(_finite_number, value)):
            return tuple(float(v) for v in value)
        if option == Vector2 and isinstance(value, list) and len(value) == 2 and all(map(_finite_number, value)):
            return tuple(float(v) for v in value)
        if option == tuple[NamePair, ...] and isinstance(value, list) and all(
                isinstance(v, list) and len(v) == 2 and all(isinstance(s, str) for s in v) for v in value):
            return tuple((a, b) for a, b in value)
        if option == dict[str, str] and isinstance(value, dict) and all(isinstance(v, str) for v in value.values()):
            return dict(value)
        if option == dict[str, float] and isinstance(value, dict) and all(map(_finite_number, value.values())):
            return {k: float(v) for k, v in value.items()}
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


def _finite_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _type_name(option) -> str:
    if dataclasses.is_dataclass(option):
        return "a table"
    if option == tuple[str, ...]:
        return "an array of strings"
    if option == Vector3:
        return "[x, y, z] (three finite numbers)"
    if option == Vector2:
        return "[a, b] (two finite numbers)"
    if option == tuple[NamePair, ...]:
        return "an array of [name, name] pairs"
    if option == dict[str, str]:
        return "a table of strings"
    if option == dict[str, float]:
        return "a table of finite numbers"
    return option.__name__


#: A point or an extent in the world, m: ``[x, y, z]`` in a file.
Vector3 = tuple[float, float, float]
#: Two numbers: ``[a, b]`` in a file (a sole's length and width, m).
Vector2 = tuple[float, float]
#: Two names: ``[a, b]`` in a file (a pair of collision bodies).
NamePair = tuple[str, str]

#: The demonstration generator's families (:mod:`learning.demos.generate`): what a scenario's
#: demonstrations look like when they are generated rather than recorded.
SCENARIO_FAMILIES = ("clap", "box")
#: The object points each family's generated demonstrations carry, in their markers' order (the
#: box's corners: corner k at the signs of bits 0, 1, 2 of k along the box's x, y, z).
FAMILY_OBJECT_POINTS = {"clap": (), "box": tuple(f"box_c{k}" for k in range(8))}
#: Scenario files this process was given by path (``--scenario PATH``), by name: their text.
_SCENARIO_TEXTS: dict[str, str] = {}


#: The box family's box: extent along its own x (depth), y (between the palms) and z, m.
DEFAULT_BOX_SIZE_M = (0.20, 0.30, 0.20)


@dataclass(frozen=True)
class ObjectPlaces:
    """``[object]`` of a scenario file of the box family: where the box starts and where it is put
    down, each the centre of its bottom (x forward, y to the demonstrator's left, z up), m, for a
    1.75 m demonstrator (scaled with the demonstrator's height, as every place of the family),
    the box's size (x depth, y between the palms, z), m, and the simulated box's mass (kg) and
    lateral friction. Unset: the family's (a table's right and left side, 0.75 m high;
    :data:`DEFAULT_BOX_SIZE_M`; the scene's 0.5 kg and friction 1)."""

    start: Vector3 | None = None
    end: Vector3 | None = None
    size: Vector3 | None = None
    mass_kg: float | None = None
    friction: float | None = None

    def __post_init__(self):
        if self.size is not None and not (0.05 <= min(self.size) and max(self.size) <= 1.0):
            raise ConfigError(f"size must be three extents within 0.05 and 1 m (a box the hands can hold), "
                              f"got {list(self.size)}")
        if self.mass_kg is not None and not 0 < self.mass_kg <= 5.0:
            raise ConfigError(f"mass_kg must be within (0, 5] kg (what the simulated grasp holds), "
                              f"got {self.mass_kg}")
        if self.friction is not None and not 0 < self.friction <= 2.0:
            raise ConfigError(f"friction must be within (0, 2], got {self.friction}")

    @property
    def box_size(self) -> Vector3:
        """The box's size, m (:data:`DEFAULT_BOX_SIZE_M` unless set)."""
        return DEFAULT_BOX_SIZE_M if self.size is None else self.size


@dataclass(frozen=True)
class Furniture:
    """``[[furniture]]`` of a scenario file: a static box of the scene (a table, a shelf), m, in
    the world of the demonstrations (the robot stands where the demonstrator stood)."""

    name: str = ""
    centre: Vector3 = (0.0, 0.0, 0.0)
    size: Vector3 = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if not min(self.size) > 0:
            raise ConfigError(f"furniture {self.name!r}: size must be three extents > 0 (m), got {list(self.size)}")


@dataclass(frozen=True)
class SeatPlace:
    """``[seat]`` of a scenario file: the static box the robot sits on with ``--posture sitting``
    (its waist welded in the seated posture, the soles' midpoint at the world origin): its
    centre and size, m. Unset: fitted under the robot's thighs, whatever the robot (a seat of
    fixed place fits one robot's legs only)."""

    centre: Vector3 | None = None
    size: Vector3 | None = None

    def __post_init__(self):
        if (self.centre is None) != (self.size is None):
            raise ConfigError("needs both centre and size (or neither: the seat fitted under the thighs)")
        if self.size is not None and not min(self.size) > 0:
            raise ConfigError(f"size must be three extents > 0 (m), got {list(self.size)}")
        if self.centre is not None and self.centre[2] - self.size[2] / 2 < -1e-9:
            raise ConfigError(f"the seat reaches {-(self.centre[2] - self.size[2] / 2) * 100:.0f} cm below the floor: "
                              f"its centre's z must be at least half its height")

    @property
    def given(self) -> bool:
        """The file places the seat (else it is fitted under the thighs)."""
        return self.centre is not None


@dataclass(frozen=True)
class ScenarioFile:
    """The keys of a scenario file (``configs/scenarios/<name>.toml``, or any file given by path).

    Attributes:
        name: the task's name on the wire and in models (letters, digits, ``_``, ``-``); default:
            the file's stem.
        description: one line for people.
        family: the demonstration generator's family its demonstrations are generated as
            (``clap`` or ``box``); empty: a task whose demonstrations are recorded, not generated.
        robot_points: canonical keypoints that are mesh points on the robot (links).
        object_points: object point names, as the demonstrations' marker files name them (for
            example the box's corners ``box_c0`` .. ``box_c7``).
        object: the box family's places (:class:`ObjectPlaces`).
        furniture: the scene's static boxes (:class:`Furniture`); none: the family's scene (the
            box's table, derived from where the demonstrations put the box).
        seat: the seat of a seated run (:class:`SeatPlace`); unset: fitted under the thighs.
    """

    name: str = ""
    description: str = ""
    family: str = ""
    robot_points: tuple[str, ...] = ()
    object_points: tuple[str, ...] = ()
    object: ObjectPlaces = field(default_factory=ObjectPlaces)
    furniture: tuple[Furniture, ...] = ()
    seat: SeatPlace = field(default_factory=SeatPlace)


@dataclass(frozen=True)
class Scenario:
    """A task's distance-mesh point set (paper sec. II-A), from its scenario file.

    Attributes:
        name: the task's name (``clap``, ``box``, or a file's own).
        description: one line for people.
        robot_points: canonical keypoints that are mesh points on the robot (links).
        object_points: object point names (for example the box's corners).
        family: the demonstration generator's family (:data:`SCENARIO_FAMILIES`), or "".
        places: the box family's start and end places (:class:`ObjectPlaces`).
        furniture: the scene's static boxes (:class:`Furniture`), or () for the family's.
        seat: the seat of a seated run (:class:`SeatPlace`).
        source: the scenario file's text: a task given by path travels by content (in the
            learning job, in the model), never by path.
    """

    name: str
    description: str
    robot_points: tuple[str, ...]
    object_points: tuple[str, ...]
    family: str = ""
    source: str = ""
    places: ObjectPlaces = field(default_factory=ObjectPlaces)
    furniture: tuple[Furniture, ...] = ()
    seat: SeatPlace = field(default_factory=SeatPlace)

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


#: The longest task name: a key chunk on the wire and a folder in the model store.
MAX_TASK_NAME = 64


def check_task_name(name, what: str = "a task's name") -> str:
    """``name`` if it can be a key chunk on the wire (letters, digits, ``_``, ``-``); else a
    :class:`ConfigError` (models travel on ``motionmesh/models/<robot>/<task>``)."""
    if (not isinstance(name, str) or not name or len(name) > MAX_TASK_NAME
            or not all(c.isalnum() or c in "_-" for c in name)):
        raise ConfigError(f"{what} must be 1 to {MAX_TASK_NAME} letters, digits, '_' or '-', got {name!r:.80}")
    return name


def scenario_from_text(text: str, where: str, default_name: str = "") -> Scenario:
    """The scenario a scenario file's ``text`` describes (``where`` names it in errors)."""
    entry = file_from_text(text, where, ScenarioFile)
    name = check_task_name(entry.name or default_name, f"{where}: name")
    if not entry.robot_points:
        raise ConfigError(f"{where}: needs a list 'robot_points' (the keypoints that are mesh points)")
    unknown = [p for p in entry.robot_points if p not in CANONICAL_KEYPOINTS]
    if unknown:
        raise ConfigError(f"{where}: unknown keypoints {unknown} (known: {', '.join(CANONICAL_KEYPOINTS)})")
    names = entry.robot_points + entry.object_points
    if len(set(names)) != len(names):
        raise ConfigError(f"{where}: a point is listed twice")
    if entry.family and entry.family not in SCENARIO_FAMILIES:
        raise ConfigError(f"{where}: family must be one of {', '.join(SCENARIO_FAMILIES)} (or none), "
                          f"got {entry.family!r}")
    wanted = FAMILY_OBJECT_POINTS.get(entry.family)
    if wanted is not None and entry.object_points != wanted:
        raise ConfigError(f"{where}: the {entry.family} family's demonstrations carry the object points "
                          f"{list(wanted) or 'none'}, in that order; got {list(entry.object_points)}")
    if entry.object != ObjectPlaces() and entry.family != "box":
        raise ConfigError(f"{where}: [object] places the box family's box: it needs family = \"box\"")
    if entry.seat.given and entry.object_points:
        raise ConfigError(f"{where}: [seat] is for a task without objects: a seated robot has no table to find "
                          f"them on (sitting runs tasks such as clap)")
    return Scenario(name=name, description=entry.description, robot_points=entry.robot_points,
                    object_points=entry.object_points, family=entry.family, source=text, places=entry.object,
                    furniture=entry.furniture, seat=entry.seat)


def shipped_scenarios() -> dict[str, Path]:
    """The scenario files in ``configs/scenarios/``, by task name (their stems)."""
    return {path.stem: path for path in sorted((config_dir() / "scenarios").glob("*.toml"))}


def known_scenarios() -> tuple[str, ...]:
    """Every task name :func:`load_scenario` takes now: the files in ``configs/scenarios/`` and
    those given by path in this process."""
    return tuple(dict.fromkeys([*shipped_scenarios(), *_SCENARIO_TEXTS]))


def load_scenario(spec: str) -> Scenario:
    """The scenario ``spec`` names: a task's name (``configs/scenarios/<name>.toml``, or one given
    by path before in this process), or the path of a scenario file."""
    if spec in _SCENARIO_TEXTS:
        return scenario_from_text(_SCENARIO_TEXTS[spec], f"scenario {spec}", spec)
    path = Path(spec)
    if spec.endswith(".toml") or "/" in spec:
        text = _read_text(path)
        return scenario_from_text(text, str(path), path.stem)
    shipped = shipped_scenarios()
    if spec not in shipped:
        raise ConfigError(f"unknown scenario {spec!r} (known: {', '.join(known_scenarios())}; or the path of a "
                          f"scenario file)")
    scenario = scenario_from_text(_read_text(shipped[spec]), str(shipped[spec]), spec)
    if scenario.name != spec:
        raise ConfigError(f"{shipped[spec]}: name {scenario.name!r} must be the file's stem, {spec!r}: the folder's "
                          f"tasks are found by it")
    return scenario


def use_scenario(spec: str) -> str:
    """The task's name for ``spec`` (:func:`load_scenario`); a file given by path is known by its
    name from then on, in this process. One that takes a shipped task's name with other text is
    refused: two tasks of one name would mix their models."""
    scenario = load_scenario(spec)
    if scenario.source != _SCENARIO_TEXTS.get(scenario.name, scenario.source):
        raise ConfigError(f"{spec}: its task is named {scenario.name!r}, as another one given before: rename it")
    shipped = shipped_scenarios().get(scenario.name)
    if shipped is not None and _read_text(shipped) != scenario.source:
        raise ConfigError(f"{spec}: its task is named {scenario.name!r}, as the shipped {shipped}: give it "
                          f"another name")
    if shipped is None:
        _SCENARIO_TEXTS[scenario.name] = scenario.source
    return scenario.name


def model_task(model) -> Scenario | None:
    """The scenario a model carries (``metadata.scenario_toml``: learned since tasks are files),
    or None (an older model: its task is a shipped one's)."""
    text = model.metadata.get("scenario_toml") if isinstance(model.metadata, dict) else None
    if not isinstance(text, str) or not text:
        return None
    return scenario_from_text(text, f"the {model.scenario} model's scenario", model.scenario)


def model_box_size(model) -> Vector3:
    """The size of the box a model's task moves, m: its scenario's ``[object] size``, else the
    family's (:data:`DEFAULT_BOX_SIZE_M`)."""
    task = model_task(model)
    return DEFAULT_BOX_SIZE_M if task is None else task.places.box_size


def _read_text(path: Path) -> str:
    try:
        return path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"scenario file {path} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot be read ({exc})") from None
