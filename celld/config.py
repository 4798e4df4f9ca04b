"""The one place celld reads TOML: part files, station files and the cell (daemon) file.

Every file is validated at start-up into frozen, typed objects. An error names the
file, the key path (``[fence].pivot_mm``) and what was expected; unknown keys are an
error, so a typo never silently falls back to a default. Nothing is merged from the
environment or the home directory: one explicit file is the whole configuration.

Error tree::

    ValueError
     └── ConfigError          .path (the file), .key (e.g. "[fence].pivot_mm" or None)

File formats (documented in the README, relied on outside the project)
---------------------------------------------------------------------

Part file::

    [part]
    name = "bracket"
    vertices = [[0, 0], [40, 0], [40, 10], [0, 30]]   # mm, any order
    com = [15, 10]                  # optional, default: area centroid
    goal_edge = [0, 1]              # optional, hull edge i -> j counter-clockwise
    [part.tolerance]                # optional (shape-uncertainty planner)
    vertex_mm = 0.2
    com_mm = 0.5                    # optional

Station file: ``[station]``, ``[sensor]``, ``[planner]``, ``[belt]``, ``[fence]``,
optional ``[onejoc]``, ``[fence_axis]``, ``[curtain_device]``, ``[belt_device]``,
``[sim]``; see :func:`load_station` and the README for every key.

Cell file (``celld run --config``): ``[cell]``, ``[zenoh]``, ``[rerun]``, ``[log]``;
see :func:`load_cell`.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from planning.errors import InvalidParameters, InvalidPart
from planning.part import Part, make_part
from planning.orienting.sensor import Curtain

__all__ = [
    "BeltConfig",
    "BeltDeviceConfig",
    "CellFile",
    "ConfigError",
    "CurtainDeviceConfig",
    "FenceAxisConfig",
    "FenceConfig",
    "LogConfig",
    "OneJocConfig",
    "PartFile",
    "PlannerConfig",
    "RerunConfig",
    "SimConfig",
    "StationFile",
    "StationInfo",
    "Table",
    "TwinConfig",
    "ZenohConfig",
    "default_cell_path",
    "endpoint_problem",
    "load_cell",
    "load_part",
    "load_parts",
    "load_station",
    "read_toml",
]

T = TypeVar("T")


# --------------------------------------------------------------------------- errors


class ConfigError(ValueError):
    """A configuration file that cannot be used.

    Attributes
    ----------
    path : str
        The file.
    key : str or None
        Key path such as ``"[fence].pivot_mm"``; None when the whole file is at fault
        (missing, unreadable, not TOML).
    """

    def __init__(self, path: str | os.PathLike[str], key: str | None, message: str) -> None:
        self.path = str(path)
        self.key = key
        self.message = message
        where = f"{self.path}: {key}" if key else self.path
        super().__init__(f"{where}: {message}")


# ------------------------------------------------------------------ validation toolkit


def _kind(value: object) -> str:
    """A TOML-flavoured name for a value's type, for error messages."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a float"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


class Table:
    """One TOML table being validated; remembers which keys were read.

    Every getter names the key path in its error. Call :meth:`finish` after reading
    every key the schema knows: any key left unread is unknown and an error.

    Parameters
    ----------
    data : mapping
        The parsed table.
    path : path-like
        The file the table came from (for errors).
    name : str
        Dotted table name without brackets, e.g. ``"part.tolerance"``; ``""`` for the
        file's top level.
    """

    __slots__ = ("_data", "_read", "name", "path")

    def __init__(self, data: Mapping[str, Any], path: str | os.PathLike[str], name: str) -> None:
        self._data = data
        self._read: set[str] = set()
        self.path = str(path)
        self.name = name

    # --- helpers
    def key(self, key: str) -> str:
        """The key path of ``key`` in this table, e.g. ``[fence].pivot_mm``."""
        if self.name:
            return f"[{self.name}].{key}"
        # Top level: tables (and missing ones, which are tables in every schema here)
        # are written as in the file, "[fence]"; a stray top-level value stays bare.
        value = self._data.get(key)
        return f"[{key}]" if value is None or isinstance(value, dict) else key

    def error(self, key: str | None, message: str) -> ConfigError:
        """A ConfigError for ``key`` of this table (None: the table itself)."""
        if key is None:
            return ConfigError(self.path, f"[{self.name}]" if self.name else None, message)
        return ConfigError(self.path, self.key(key), message)

    def has(self, key: str) -> bool:
        return key in self._data

    def keys(self) -> Iterator[str]:
        return iter(self._data)

    def raw(self, key: str, default: Any = ...) -> Any:
        """The value as parsed, marked read; missing and no default: an error."""
        self._read.add(key)
        if key in self._data:
            return self._data[key]
        if default is ...:
            raise self.error(key, "missing (required)")
        return default

    def finish(self) -> None:
        """Raise on the first key that no getter read (an unknown key)."""
        unknown = [k for k in self._data if k not in self._read]
        if unknown:
            known = sorted(self._read)
            hint = f"; known keys: {', '.join(known)}" if known else ""
            raise self.error(unknown[0], f"unknown key{hint}")

    # --- typed getters
    def table(self, key: str, *, required: bool = True) -> Table | None:
        """A sub-table; None when optional and absent."""
        value = self.raw(key, ... if required else None)
        if value is None:
            return None
        sub = f"{self.name}.{key}" if self.name else key
        if not isinstance(value, dict):
            raise ConfigError(self.path, f"[{sub}]", f"expected a table, got {_kind(value)}")
        return Table(value, self.path, sub)

    def string(
        self, key: str, default: Any = ..., *, choices: Sequence[str] | None = None
    ) -> Any:
        value = self.raw(key, default)
        if value is None and default is None:
            return None
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {_kind(value)} {value!r}")
        if choices is not None and value not in choices:
            raise self.error(key, f"expected one of {', '.join(map(repr, choices))}, got {value!r}")
        if choices is None and not value.strip():
            raise self.error(key, "expected a non-empty string")
        return value

    def boolean(self, key: str, default: Any = ...) -> Any:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {_kind(value)} {value!r}")
        return value

    def number(
        self,
        key: str,
        default: Any = ...,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
        unit: str = "",
    ) -> Any:
        """A finite number (int or float, not bool) as float, with optional bounds."""
        value = self.raw(key, default)
        if value is None and default is None:
            return None
        return _check_number(self, key, value, gt=gt, ge=ge, lt=lt, le=le, unit=unit)

    def integer(
        self, key: str, default: Any = ..., *, ge: int | None = None, le: int | None = None
    ) -> Any:
        value = self.raw(key, default)
        if value is None and default is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {_kind(value)} {value!r}")
        if ge is not None and value < ge:
            raise self.error(key, f"expected an integer >= {ge}, got {value}")
        if le is not None and value > le:
            raise self.error(key, f"expected an integer <= {le}, got {value}")
        return value

    def point(self, key: str, default: Any = ...) -> Any:
        """An ``[x, y]`` pair of finite numbers, as a tuple of floats.

        An absent key returns ``default`` as given (a tuple, or None): only values read
        from the file are checked.
        """
        if key not in self._data and default is not ...:
            self._read.add(key)
            return default
        value = self.raw(key)
        if (
            not isinstance(value, list)
            or len(value) != 2
            or not all(_is_number(v) for v in value)
        ):
            raise self.error(key, f"expected [x, y] (two numbers), got {value!r}")
        x, y = (float(v) for v in value)
        if not (math.isfinite(x) and math.isfinite(y)):
            raise self.error(key, f"expected finite numbers, got {value!r}")
        return (x, y)

    def strings(self, key: str, default: Any = ..., *, nonempty: bool = False) -> Any:
        """An array of non-empty strings, as a tuple."""
        if key not in self._data and default is not ...:
            self._read.add(key)
            return default
        value = self.raw(key)
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            raise self.error(key, f"expected an array of non-empty strings, got {value!r}")
        if nonempty and not value:
            raise self.error(key, "expected at least one entry")
        return tuple(value)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check_number(
    t: Table,
    key: str,
    value: object,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    unit: str = "",
) -> float:
    if not _is_number(value):
        raise t.error(key, f"expected a number{unit and ' in ' + unit}, got {_kind(value)} "
                      f"{value!r}")
    x = float(value)  # type: ignore[arg-type]  # checked by _is_number
    if not math.isfinite(x):
        raise t.error(key, f"expected a finite number, got {value!r}")
    checks = ((gt, x > (gt or 0.0), ">"), (ge, x >= (ge or 0.0), ">="),
              (lt, x < (lt or 0.0), "<"), (le, x <= (le or 0.0), "<="))
    for bound, ok, word in checks:
        if bound is not None and not ok:
            raise t.error(key, f"expected a number {word} {bound:g}{unit and ' ' + unit}, "
                          f"got {value!r}")
    return x


def read_toml(path: str | os.PathLike[str]) -> Table:
    """Parse a TOML file into a top-level :class:`Table`.

    Raises
    ------
    ConfigError
        The file is missing, unreadable or not valid TOML (with the parser's line).
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(p, None, "no such file") from None
    except IsADirectoryError:
        raise ConfigError(p, None, "is a directory, expected a TOML file") from None
    except OSError as exc:
        raise ConfigError(p, None, f"cannot read: {exc.strerror or exc}") from exc
    try:
        doc = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(p, None, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(p, None, f"invalid TOML: {exc}") from exc
    return Table(doc, p, "")


# ------------------------------------------------------------------------ part files


@dataclass(frozen=True, slots=True)
class PartFile:
    """A validated part file.

    Attributes
    ----------
    path : str
    part : planning.part.Part
    tolerance : (float, float or None) or None
        ``(vertex_mm, com_mm)`` from ``[part.tolerance]``; None when absent.
    """

    path: str
    part: Part
    tolerance: tuple[float, float | None] | None = None

    @property
    def name(self) -> str:
        return self.part.name


def _invalid_part_key(message: str) -> str:
    """The ``[part]`` key an InvalidPart message is about (its text names it)."""
    head = message.split(":", 1)[0]
    for key in ("goal_edge", "com", "vertices", "name"):
        if head == key or f"{key}:" in message or f"{key} [" in message:
            return f"[part].{key}"
    if "centre of mass" in message:
        return "[part].com"
    return "[part].vertices"


def load_part(path: str | os.PathLike[str]) -> PartFile:
    """Read and validate a part file.

    Raises
    ------
    ConfigError
        Naming the file and the key (``[part].vertices``, ``[part.tolerance].vertex_mm``...),
        including every :class:`planning.errors.InvalidPart` the part model raises.
    """
    top = read_toml(path)
    t = top.table("part")
    assert t is not None
    name = t.string("name")
    vertices = t.raw("vertices")
    if not isinstance(vertices, list) or not all(
        isinstance(v, list) and len(v) == 2 and all(_is_number(c) for c in v) for v in vertices
    ):
        raise t.error("vertices", "expected an array of [x, y] pairs of numbers (mm)")
    com = t.point("com", None)
    goal = t.raw("goal_edge", None)
    if goal is not None and (
        not isinstance(goal, list)
        or len(goal) != 2
        or not all(isinstance(g, int) and not isinstance(g, bool) for g in goal)
    ):
        raise t.error("goal_edge", f"expected [i, j] (two vertex indices), got {goal!r}")
    tol: tuple[float, float | None] | None = None
    tt = t.table("tolerance", required=False)
    if tt is not None:
        vertex_mm = tt.number("vertex_mm", ge=0.0, unit="mm")
        com_mm = tt.number("com_mm", None, ge=0.0, unit="mm")
        tt.finish()
        tol = (vertex_mm, com_mm)
    t.finish()
    top.finish()
    try:
        part = make_part(name, vertices, com=com, goal_edge=goal)
    except InvalidPart as exc:
        raise ConfigError(path, _invalid_part_key(str(exc)), str(exc)) from exc
    return PartFile(path=str(path), part=part, tolerance=tol)


# --------------------------------------------------------------------- station files


@dataclass(frozen=True, slots=True)
class StationInfo:
    """``[station]``: who the station is and what it feeds.

    Attributes
    ----------
    name : str
        Station name, a Zenoh key chunk (letters, digits, ``-``, ``_``).
    parts : tuple of PartFile
        The part library (``parts = ["parts/a.toml", ...]``, relative to the station file).
    part : str or None
        Part type selected at start; default: the first of the library.
    autostart : bool
        Start orienting as soon as the plans are ready (default true); otherwise wait
        in Idle for ``cmd/start``.
    changeover_every : int
        Demonstration mode: switch to the library's next part type after this many
        finished parts (0, the default: never; the line's control system switches).
    """

    name: str
    parts: tuple[PartFile, ...]
    part: str | None
    autostart: bool = True
    changeover_every: int = 0

    @property
    def part_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parts)


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """``[planner]``: planning parameters (part of the plan-cache key).

    Attributes
    ----------
    min_action_range_deg : float
        Narrowest overlap range a plan may use (thesis §4.3; default 5).
    algorithm : str
        Planner the daemon uses: ``andor``, ``bottom-up``, ``greedy`` (sensor-based) or
        ``bfs``, ``backchain`` (sensorless).
    goal : str
        ``any`` (orientation determined) or ``edge`` (end on the part's goal edge;
        parts without a goal edge fall back to ``any``).
    objective : str
        ``worst`` or ``expected``.
    """

    min_action_range_deg: float = 5.0
    algorithm: str = "andor"
    goal: str = "edge"
    objective: str = "worst"

    @property
    def sensorless(self) -> bool:
        return self.algorithm in ("bfs", "backchain")


@dataclass(frozen=True, slots=True)
class BeltConfig:
    """``[belt]``: speed (thesis 20 mm/s) and width of the belt."""

    speed_mm_s: float = 20.0
    width_mm: float = 200.0


@dataclass(frozen=True, slots=True)
class FenceConfig:
    """``[fence]``: fence geometry and angular speeds.

    Attributes
    ----------
    length_mm : float
    pivot_mm : (float, float)
        Pivot position in the station frame.
    push_speed_dps, tilt_speed_dps, drop_speed_dps : float
        Angular speeds of stable pushes (thesis 30), tilts (thesis 6) and drops.
    friction : float
        Fence-part Coulomb friction coefficient (>= 0; default 0, frictionless).
    pivot_along_mm : float or None
        Distance of the pivot from the left stop along the fence; None (default): the
        middle of the fence (the sensorless 1JOC of ch. 4); 0: the left end (ch. 3).
    home_deg : float
        Angle the fence returns to when stopping (default 0).
    max_action_deg : float
        Largest stable push the station can execute (default 150): the part must stay
        pressed against the stop and be re-caught after the drop. A plan with a larger
        action is refused for this station with that reason.
    """

    length_mm: float = 250.0
    pivot_mm: tuple[float, float] = (0.0, 0.0)
    push_speed_dps: float = 30.0
    tilt_speed_dps: float = 6.0
    drop_speed_dps: float = 30.0
    friction: float = 0.0
    pivot_along_mm: float | None = None
    home_deg: float = 0.0
    max_action_deg: float = 150.0


@dataclass(frozen=True, slots=True)
class OneJocConfig:
    """``[onejoc]``: minimum stable radius, one value or per edge ``"i,j"``."""

    min_stable_radius_mm: float | Mapping[tuple[int, int], float] | None = None


@dataclass(frozen=True, slots=True)
class FenceAxisConfig:
    """``[fence_axis]``: the fence servo.

    ``backend = "canopen"`` talks CiA 402 over python-can; on a simulated station the
    daemon also runs the simulated drive on the same (virtual) bus. ``"sim"`` drives
    the simulator directly.
    """

    backend: str = "canopen"
    interface: str = "virtual"
    channel: str = "celld"
    bitrate: int = 500_000
    node_id: int = 1
    counts_per_rev: int = 4096
    gear_ratio: float = 1.0
    heartbeat_ms: int = 100
    timeout_s: float = 2.0
    min_deg: float = -180.0
    max_deg: float = 180.0


@dataclass(frozen=True, slots=True)
class CurtainDeviceConfig:
    """``[curtain_device]``: the LED curtain's link.

    ``backend = "serial"`` reads the framed protocol from ``port`` (on a simulated
    station ``port = "emulated"`` opens a pty pair served by the firmware emulator);
    ``"sim"`` reads the simulator directly.
    """

    backend: str = "serial"
    port: str = "emulated"
    baudrate: int = 115_200
    timeout_s: float = 1.0
    #: Scan period of the simulated curtain (emulator or sim backend), wall ms.
    scan_interval_ms: float = 20.0


@dataclass(frozen=True, slots=True)
class BeltDeviceConfig:
    """``[belt_device]``: the belt drive.

    ``sim`` (simulated stations, the default there) or ``external``: the belt is run by
    the line, not by celld (the default on a hardware station).
    """

    backend: str = "sim"


@dataclass(frozen=True, slots=True)
class SimConfig:
    """``[sim]``: present when the station is simulated.

    Attributes
    ----------
    world : str
        ``kinematic`` (default): the push-function simulator of ``drivers.sim``;
        ``twin``: the MuJoCo contact simulation of ``drivers.twin`` (``[twin]`` table),
        behind the same devices (needs the ``twin`` extra, MuJoCo).
    supply_interval_s : float
        Simulated seconds between part arrivals.
    supply : tuple of str or None
        None: the supply follows the selected part type. Otherwise a mixed supply of
        these part types, oriented and recognised with one multi-part plan.
    seed : int
    time_scale : float
        Simulated seconds per wall second (``celld run --time-scale`` overrides).
    step_s : float
        Simulator time step, simulated seconds.
    fence_angle_error_deg, belt_ripple, curtain_flicker_rate, turn_away_rate, short_catch_rate
        Imperfection rates (thesis §4.3, §5.7.5); all zero is a perfect station.
    spawn_distance_mm, lateral_margin_mm, nearly_unstable_deg, short_catch_slowdown,
    belt_ripple_period_s, tick_wall_s
        The simulator's finer knobs (see ``drivers.sim.params.SimParams``).
    """

    world: str = "kinematic"
    supply_interval_s: float = 2.0
    supply: tuple[str, ...] | None = None
    seed: int = 0
    time_scale: float = 1.0
    step_s: float = 0.005
    spawn_distance_mm: float = 120.0
    lateral_margin_mm: float = 2.0
    nearly_unstable_deg: float = 10.0
    short_catch_slowdown: float = 4.0
    belt_ripple_period_s: float = 1.7
    tick_wall_s: float = 0.01
    fence_angle_error_deg: float = 0.0
    belt_ripple: float = 0.0
    curtain_flicker_rate: float = 0.0
    turn_away_rate: float = 0.0
    short_catch_rate: float = 0.0


@dataclass(frozen=True, slots=True)
class TwinConfig:
    """``[twin]``: the MuJoCo twin's physical extras (issue 7; ``drivers.twin.station``).

    Read by ``celld twin`` and by simulated stations with ``[sim] world = "twin"``;
    belt, fence and curtain come from their own tables. The defaults are those of
    ``drivers.twin.station.TwinStation`` (the thesis set-up, §4.3).

    Attributes
    ----------
    tilt_deg : float
        Tilt angle before pushes and at the end of a plan, in (0, 90).
    pivot_radius_mm : float
        Rolling pivot circle of §4.1 (0: the fixed pivot of §4.3).
    stop_height_mm : float
        How far each stop reaches out of the fence face.
    belt_friction, friction_spread : float
        Belt-part Coulomb friction (> 0) and its relative spread between supports.
    part_thickness_mm, part_density_kg_m3 : float
        Extrusion height and density of the parts (delrin: 1410).
    supports : int
        Support spheres under a part's footprint (3..2000).
    accel_dps2 : float
        Fence angular acceleration.
    timestep_s : float
        Physics step.
    """

    tilt_deg: float = 45.0
    pivot_radius_mm: float = 0.0
    stop_height_mm: float = 15.0
    belt_friction: float = 0.3
    friction_spread: float = 0.0
    part_thickness_mm: float = 5.0
    part_density_kg_m3: float = 1410.0
    supports: int = 50
    accel_dps2: float = 300.0
    timestep_s: float = 0.001

    def as_mapping(self) -> dict[str, float | int]:
        """The ``[twin]`` table, every key (for ``twin_station_from_mapping``)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _twin(t: Table) -> TwinConfig:
    twin = TwinConfig(
        tilt_deg=t.number("tilt_deg", 45.0, gt=0.0, lt=90.0, unit="deg"),
        pivot_radius_mm=t.number("pivot_radius_mm", 0.0, ge=0.0, unit="mm"),
        stop_height_mm=t.number("stop_height_mm", 15.0, gt=0.0, unit="mm"),
        belt_friction=t.number("belt_friction", 0.3, gt=0.0),
        friction_spread=t.number("friction_spread", 0.0, ge=0.0),
        part_thickness_mm=t.number("part_thickness_mm", 5.0, gt=0.0, unit="mm"),
        part_density_kg_m3=t.number("part_density_kg_m3", 1410.0, gt=0.0, unit="kg/m^3"),
        supports=t.integer("supports", 50, ge=3, le=2000),
        accel_dps2=t.number("accel_dps2", 300.0, gt=0.0, unit="deg/s^2"),
        timestep_s=t.number("timestep_s", 0.001, gt=0.0, le=0.01, unit="s"),
    )
    t.finish()
    return twin


@dataclass(frozen=True, slots=True)
class StationFile:
    """A validated station file (frozen typed sections)."""

    path: str
    station: StationInfo
    sensor: Curtain
    planner: PlannerConfig
    belt: BeltConfig
    fence: FenceConfig
    onejoc: OneJocConfig = field(default_factory=OneJocConfig)
    fence_axis: FenceAxisConfig = field(default_factory=FenceAxisConfig)
    curtain_device: CurtainDeviceConfig = field(default_factory=CurtainDeviceConfig)
    #: True when the file had a [curtain_device] table (a hardware station needs one).
    curtain_device_given: bool = False
    belt_device: BeltDeviceConfig = field(default_factory=BeltDeviceConfig)
    sim: SimConfig | None = None
    #: ``[twin]``; None when the file has none (the twin then uses its defaults).
    twin: TwinConfig | None = None

    @property
    def simulated(self) -> bool:
        return self.sim is not None

    def part_file(self, name: str) -> PartFile:
        for p in self.station.parts:
            if p.name == name:
                return p
        raise KeyError(name)


_KINEMATIC_IMPERFECTIONS = ("fence_angle_error_deg", "belt_ripple", "curtain_flicker_rate",
                            "turn_away_rate", "short_catch_rate")
_ALGORITHMS = ("andor", "bottom-up", "greedy", "bfs", "backchain")
_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_")


def _key_chunk(t: Table, key: str, value: str) -> str:
    if not set(value) <= _NAME_CHARS:
        raise t.error(key, f"expected letters, digits, '-' or '_' only (a Zenoh key chunk), "
                      f"got {value!r}")
    return value


def load_parts(
    paths: Sequence[str | os.PathLike[str]], *, relative_to: Path | None = None
) -> tuple[PartFile, ...]:
    """Load several part files; names must be unique."""
    out: list[PartFile] = []
    for p in paths:
        q = Path(p)
        if relative_to is not None and not q.is_absolute():
            q = relative_to / q
        out.append(load_part(q))
    return tuple(out)


def _station_info(t: Table, base: Path, *, with_parts: bool) -> StationInfo:
    name = _key_chunk(t, "name", t.string("name", "station-1"))
    paths = t.strings("parts", ())
    parts: list[PartFile] = []
    seen: dict[str, str] = {}
    if with_parts:
        for p in paths:
            q = Path(p) if Path(p).is_absolute() else base / p
            pf = load_part(q)
            if pf.name in seen:
                raise t.error("parts", f"part name {pf.name!r} appears twice ({seen[pf.name]} "
                              f"and {q}); part names must be unique")
            seen[pf.name] = str(q)
            parts.append(pf)
    part = t.string("part", None)
    if with_parts and part is not None and part not in seen:
        raise t.error("part", f"expected one of the library's parts "
                      f"({', '.join(seen) or 'none'}), got {part!r}")
    autostart = t.boolean("autostart", True)
    every = t.integer("changeover_every", 0, ge=0)
    t.finish()
    return StationInfo(name=name, parts=tuple(parts), part=part, autostart=autostart,
                       changeover_every=every)


def _min_stable_radius(t: Table) -> float | dict[tuple[int, int], float] | None:
    value = t.raw("min_stable_radius_mm", None)
    if value is None:
        return None
    if isinstance(value, dict):
        out: dict[tuple[int, int], float] = {}
        sub = Table(value, t.path, "onejoc.min_stable_radius_mm")
        for k in list(value):
            parts = k.split(",")
            try:
                i, j = (int(s.strip()) for s in parts)
                if len(parts) != 2 or i < 0 or j < 0:
                    raise ValueError
            except ValueError:
                raise sub.error(k, 'expected an edge key "i,j" (two vertex indices)') from None
            out[(i, j)] = sub.number(k, gt=0.0, unit="mm")
        return out
    return _check_number(t, "min_stable_radius_mm", value, gt=0.0, unit="mm")


def _fence(ft: Table) -> FenceConfig:
    fence = FenceConfig(
        length_mm=ft.number("length_mm", 250.0, gt=0.0, unit="mm"),
        pivot_mm=ft.point("pivot_mm", (0.0, 0.0)),
        push_speed_dps=ft.number("push_speed_dps", 30.0, gt=0.0, unit="deg/s"),
        tilt_speed_dps=ft.number("tilt_speed_dps", 6.0, gt=0.0, unit="deg/s"),
        drop_speed_dps=ft.number("drop_speed_dps", 30.0, gt=0.0, unit="deg/s"),
        friction=ft.number("friction", 0.0, ge=0.0),
        pivot_along_mm=ft.number("pivot_along_mm", None, ge=0.0, unit="mm"),
        home_deg=ft.number("home_deg", 0.0, gt=-90.0, lt=90.0, unit="deg"),
        max_action_deg=ft.number("max_action_deg", 150.0, gt=0.0, le=180.0, unit="deg"),
    )
    if fence.pivot_along_mm is not None and fence.pivot_along_mm > fence.length_mm:
        raise ft.error("pivot_along_mm", f"expected at most length_mm ({fence.length_mm:g} mm), "
                       f"got {fence.pivot_along_mm:g}")
    ft.finish()
    return fence


def load_station(path: str | os.PathLike[str], *, with_parts: bool = True) -> StationFile:
    """Read and validate a station file.

    Parameters
    ----------
    path : path-like
    with_parts : bool, keyword-only
        Also load the part files named in ``[station].parts`` (default). ``celld plan``,
        which takes part files on its command line, may pass False.

    Raises
    ------
    ConfigError
        Naming the file, the key path and what was expected; unknown tables and keys
        are errors.
    """
    p = Path(path)
    top = read_toml(p)
    base = p.parent

    st = top.table("station", required=False)
    station = (
        _station_info(st, base, with_parts=with_parts)
        if st is not None
        else StationInfo(name="station-1", parts=(), part=None)
    )

    s = top.table("sensor")
    assert s is not None
    pitch = s.number("pitch_mm", gt=0.0, unit="mm")
    first = s.number("first_beam_mm", ge=0.0, unit="mm")
    beams = s.integer("beams", ge=1, le=4096)
    noise = s.number("noise_mm", 0.0, ge=0.0, unit="mm")
    s.finish()
    try:
        sensor = Curtain(pitch_mm=pitch, first_beam_mm=first, beams=beams, noise_mm=noise)
    except InvalidParameters as exc:  # pragma: no cover - bounds are checked above
        raise s.error(str(exc).split(":", 1)[0], str(exc)) from exc

    pt = top.table("planner", required=False)
    if pt is None:
        planner = PlannerConfig()
    else:
        planner = PlannerConfig(
            min_action_range_deg=pt.number("min_action_range_deg", 5.0, ge=0.0, lt=360.0,
                                           unit="deg"),
            algorithm=pt.string("algorithm", "andor", choices=_ALGORITHMS),
            goal=pt.string("goal", "edge", choices=("any", "edge")),
            objective=pt.string("objective", "worst", choices=("worst", "expected")),
        )
        pt.finish()

    bt = top.table("belt", required=False)
    if bt is None:
        belt = BeltConfig()
    else:
        belt = BeltConfig(
            speed_mm_s=bt.number("speed_mm_s", 20.0, gt=0.0, unit="mm/s"),
            width_mm=bt.number("width_mm", 200.0, gt=0.0, unit="mm"),
        )
        bt.finish()

    ft = top.table("fence", required=False)
    fence = FenceConfig()
    if ft is not None:
        fence = _fence(ft)



    ot = top.table("onejoc", required=False)
    onejoc = OneJocConfig()
    if ot is not None:
        onejoc = OneJocConfig(min_stable_radius_mm=_min_stable_radius(ot))
        ot.finish()

    sim_t = top.table("sim", required=False)

    at = top.table("fence_axis", required=False)
    fence_axis = FenceAxisConfig()
    if at is not None:
        backend = at.string("backend", "canopen", choices=("canopen", "sim"))
        fence_axis = FenceAxisConfig(
            backend=backend,
            interface=at.string("interface", "virtual"),
            channel=at.string("channel", "celld"),
            bitrate=at.integer("bitrate", 500_000, ge=10_000, le=1_000_000),
            node_id=at.integer("node_id", 1, ge=1, le=127),
            counts_per_rev=at.integer("counts_per_rev", 4096, ge=1),
            gear_ratio=at.number("gear_ratio", 1.0, gt=0.0),
            heartbeat_ms=at.integer("heartbeat_ms", 100, ge=1, le=65535),
            timeout_s=at.number("timeout_s", 2.0, gt=0.0, unit="s"),
            min_deg=at.number("min_deg", -180.0, ge=-180.0, lt=180.0, unit="deg"),
            max_deg=at.number("max_deg", 180.0, gt=-180.0, le=180.0, unit="deg"),
        )
        if fence_axis.min_deg >= fence_axis.max_deg:
            raise at.error("max_deg", f"expected max_deg > min_deg ({fence_axis.min_deg:g}), "
                           f"got {fence_axis.max_deg:g}")
        if fence_axis.backend == "sim" and sim_t is None:
            raise at.error("backend", '"sim" needs a simulated station (a [sim] table)')
        if sim_t is not None and fence_axis.interface != "virtual":
            raise at.error("interface", 'a simulated station runs its drive on the "virtual" '
                           f"python-can interface, got {fence_axis.interface!r}")
        at.finish()

    ct = top.table("curtain_device", required=False)
    curtain_device = CurtainDeviceConfig()
    if ct is not None:
        curtain_device = CurtainDeviceConfig(
            backend=ct.string("backend", "serial", choices=("serial", "sim")),
            port=ct.string("port", "emulated"),
            baudrate=ct.integer("baudrate", 115_200, ge=1200),
            timeout_s=ct.number("timeout_s", 1.0, gt=0.0, unit="s"),
            scan_interval_ms=ct.number("scan_interval_ms", 20.0, gt=0.0, le=1000.0, unit="ms"),
        )
        if curtain_device.backend == "sim" and sim_t is None:
            raise ct.error("backend", '"sim" needs a simulated station (a [sim] table)')
        if curtain_device.port == "emulated" and sim_t is None:
            raise ct.error("port", 'the "emulated" port needs a simulated station (a [sim] '
                           "table); name the serial device, e.g. /dev/ttyUSB0")
        ct.finish()

    dt = top.table("belt_device", required=False)
    belt_device = BeltDeviceConfig(backend="sim" if sim_t is not None else "external")
    if dt is not None:
        belt_device = BeltDeviceConfig(backend=dt.string(
            "backend", belt_device.backend, choices=("sim", "external")))
        if belt_device.backend == "sim" and sim_t is None:
            raise dt.error("backend", '"sim" needs a simulated station (a [sim] table); a '
                           'belt run by the line is "external"')
        dt.finish()

    sim: SimConfig | None = None
    if sim_t is not None:
        supply = sim_t.strings("supply", None, nonempty=True)
        if supply is not None and with_parts:
            for n in supply:
                if n not in station.part_names:
                    raise sim_t.error("supply", f"{n!r} is not a part of the library "
                                      f"({', '.join(station.part_names) or 'none'})")
            if len(set(supply)) < len(supply):
                raise sim_t.error("supply", "part names must not repeat")
        sim = SimConfig(
            world=sim_t.string("world", "kinematic", choices=("kinematic", "twin")),
            supply_interval_s=sim_t.number("supply_interval_s", 2.0, gt=0.0, unit="s"),
            supply=supply,
            seed=sim_t.integer("seed", 0, ge=0),
            time_scale=sim_t.number("time_scale", 1.0, gt=0.0, le=1000.0),
            step_s=sim_t.number("step_s", 0.005, gt=0.0, le=0.1, unit="s"),
            spawn_distance_mm=sim_t.number("spawn_distance_mm", 120.0, gt=0.0, unit="mm"),
            lateral_margin_mm=sim_t.number("lateral_margin_mm", 2.0, ge=0.0, unit="mm"),
            nearly_unstable_deg=sim_t.number("nearly_unstable_deg", 10.0, ge=0.0, le=90.0,
                                             unit="deg"),
            short_catch_slowdown=sim_t.number("short_catch_slowdown", 4.0, ge=1.0),
            belt_ripple_period_s=sim_t.number("belt_ripple_period_s", 1.7, gt=0.0, unit="s"),
            tick_wall_s=sim_t.number("tick_wall_s", 0.01, gt=0.0, le=1.0, unit="s"),
            fence_angle_error_deg=sim_t.number("fence_angle_error_deg", 0.0, ge=0.0, le=10.0,
                                               unit="deg"),
            belt_ripple=sim_t.number("belt_ripple", 0.0, ge=0.0, le=0.5),
            curtain_flicker_rate=sim_t.number("curtain_flicker_rate", 0.0, ge=0.0, le=1.0),
            turn_away_rate=sim_t.number("turn_away_rate", 0.0, ge=0.0, le=1.0),
            short_catch_rate=sim_t.number("short_catch_rate", 0.0, ge=0.0, le=1.0),
        )
        if sim.world == "twin":
            for key in _KINEMATIC_IMPERFECTIONS:
                if getattr(sim, key) != 0.0:
                    raise sim_t.error(key, 'an imperfection of the kinematic world; with '
                                      'world = "twin" the contact physics decides (set it to '
                                      '0 or remove it)')
        sim_t.finish()

    tt = top.table("twin", required=False)
    twin = _twin(tt) if tt is not None else None

    top.finish()
    return StationFile(
        path=str(p),
        station=station,
        sensor=sensor,
        planner=planner,
        belt=belt,
        fence=fence,
        onejoc=onejoc,
        fence_axis=fence_axis,
        curtain_device=curtain_device,
        curtain_device_given=ct is not None,
        belt_device=belt_device,
        sim=sim,
        twin=twin,
    )


# ------------------------------------------------------------------------ cell files


@dataclass(frozen=True, slots=True)
class ZenohConfig:
    """``[zenoh]``: the session.

    Attributes
    ----------
    mode : str
        ``peer``, ``client`` or ``router``.
    listen : tuple of str
        Explicit listen endpoints (default ``tcp/127.0.0.1:7447``); ``celld run --listen``
        overrides. Multicast and gossip scouting are always off.
    connect : tuple of str
        Endpoints to connect to (e.g. the cell's router).
    config_file : str or None
        A Zenoh JSON5 file for advanced settings, applied first; ``mode``, the endpoints
        and scouting (always off) are set over it.
    """

    mode: str = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    config_file: str | None = None


@dataclass(frozen=True, slots=True)
class RerunConfig:
    """``[rerun]``: off unless ``file`` or ``connect`` is set.

    ``file`` writes an ``.rrd`` recording; ``connect`` streams to a viewer's gRPC
    address on loopback, e.g. ``rerun+http://127.0.0.1:9876/proxy``.
    """

    file: str | None = None
    connect: str | None = None

    @property
    def enabled(self) -> bool:
        return self.file is not None or self.connect is not None


@dataclass(frozen=True, slots=True)
class LogConfig:
    """``[log]``: ``level`` one of debug, info, warning, error."""

    level: str = "info"


@dataclass(frozen=True, slots=True)
class CellFile:
    """A validated cell (daemon) file.

    Attributes
    ----------
    path : str
    name : str
        Cell name, the ``<cell>`` chunk of every Zenoh key.
    state_dir : str
        Plan cache and persisted counters (relative paths are relative to the file).
    stations : tuple of StationFile
    watchdog_s : float
        Period of the loop's watchdog check (systemd's WatchdogSec is honoured too).
    """

    path: str
    name: str
    state_dir: str
    stations: tuple[StationFile, ...]
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    rerun: RerunConfig = field(default_factory=RerunConfig)
    log: LogConfig = field(default_factory=LogConfig)

    @property
    def simulated(self) -> bool:
        return all(s.simulated for s in self.stations)


_LOOPBACK_RERUN = ("rerun+http://127.0.0.1:", "rerun+http://localhost:", "rerun+http://[::1]:")


def _relative_file(t: Table, key: str, base: Path) -> str | None:
    value = t.string(key, None)
    if value is None:
        return None
    q = Path(value) if Path(value).is_absolute() else base / value
    if not q.is_file():
        raise t.error(key, f"expected an existing file, {q} is not one")
    return str(q)


#: Hosts that bind every interface: refused as listen endpoints (celld listens on
#: explicit addresses only; Zenoh's own default would listen everywhere).
_WILDCARD_HOSTS = frozenset({"", "0.0.0.0", "::", "[::]", "*", "[::0]", "0:0:0:0:0:0:0:0"})


def endpoint_problem(endpoint: str, *, listen: bool) -> str | None:
    """Why a Zenoh endpoint is unacceptable, or None.

    An endpoint is ``PROTO/HOST:PORT`` (e.g. ``tcp/127.0.0.1:7447``). Listen endpoints
    must name an explicit address: a wildcard host (``0.0.0.0``, ``[::]``) would listen
    on every interface.
    """
    if not isinstance(endpoint, str) or "/" not in endpoint:
        return f"expected an endpoint like tcp/127.0.0.1:7447, got {endpoint!r}"
    proto, _, locator = endpoint.partition("/")
    locator = locator.split("#", 1)[0]
    if not proto or not locator:
        return f"expected an endpoint like tcp/127.0.0.1:7447, got {endpoint!r}"
    if listen and proto in {"tcp", "udp", "tls", "quic", "ws"}:
        host = locator.rsplit(":", 1)[0] if ":" in locator else locator
        if host in _WILDCARD_HOSTS:
            return (f"{endpoint!r} listens on every interface; name one address "
                    "(e.g. tcp/127.0.0.1:7447, or the cell network's own address)")
    return None


def load_cell(path: str | os.PathLike[str]) -> CellFile:
    """Read and validate a cell file and every station and part file it names.

    Raises
    ------
    ConfigError
        From this file or any file it names (the error carries that file's path).
    """
    p = Path(path)
    top = read_toml(p)
    base = p.parent
    c = top.table("cell")
    assert c is not None
    name = _key_chunk(c, "name", c.string("name"))
    state_dir = c.string("state_dir", None)
    if state_dir is None:
        state_dir = os.environ.get("STATE_DIRECTORY") or str(Path.home() / ".local/state/celld")
    elif not Path(state_dir).is_absolute():
        state_dir = str(base / state_dir)
    files = c.strings("stations", nonempty=True)
    c.finish()
    stations: list[StationFile] = []
    names: dict[str, str] = {}
    for f in files:
        q = Path(f) if Path(f).is_absolute() else base / f
        sf = load_station(q)
        if not sf.simulated and not sf.curtain_device_given:
            raise ConfigError(q, "[curtain_device]", "missing: a hardware station must name "
                              "its curtain's serial port, e.g. port = \"/dev/ttyUSB0\" (or add "
                              "a [sim] table for a simulated station)")
        if not sf.station.parts:
            raise ConfigError(q, "[station].parts", "expected at least one part file for a "
                              "station the daemon runs")
        if sf.station.name in names:
            raise c.error("stations", f"station name {sf.station.name!r} is used by both "
                          f"{names[sf.station.name]} and {q}")
        names[sf.station.name] = str(q)
        stations.append(sf)
    channels = [(s.fence_axis.interface, s.fence_axis.channel, s.fence_axis.node_id)
                for s in stations if s.fence_axis.backend == "canopen"]
    if len(set(channels)) < len(channels):
        raise c.error("stations", "two stations use the same CAN channel and node id")

    zenoh = ZenohConfig()
    zt = top.table("zenoh", required=False)
    if zt is not None:
        zenoh = ZenohConfig(
            mode=zt.string("mode", "peer", choices=("peer", "client", "router")),
            listen=zt.strings("listen", ("tcp/127.0.0.1:7447",)),
            connect=zt.strings("connect", ()),
            config_file=_relative_file(zt, "config_file", base),
        )
        for key, eps in (("listen", zenoh.listen), ("connect", zenoh.connect)):
            for ep in eps:
                problem = endpoint_problem(ep, listen=key == "listen")
                if problem is not None:
                    raise zt.error(key, problem)
        if zenoh.mode == "client" and not zenoh.connect:
            raise zt.error("connect", "a client session needs at least one endpoint")
        zt.finish()

    rerun = RerunConfig()
    rt = top.table("rerun", required=False)
    if rt is not None:
        file = rt.string("file", None)
        if file is not None and not Path(file).is_absolute():
            file = str(base / file)
        connect = rt.string("connect", None)
        if connect is not None and not connect.startswith(_LOOPBACK_RERUN):
            raise rt.error("connect", "expected a loopback viewer address such as "
                           f"rerun+http://127.0.0.1:9876/proxy, got {connect!r}")
        rerun = RerunConfig(file=file, connect=connect)
        rt.finish()

    log = LogConfig()
    lt = top.table("log", required=False)
    if lt is not None:
        log = LogConfig(level=lt.string("level", "info",
                                        choices=("debug", "info", "warning", "error")))
        lt.finish()
    top.finish()
    return CellFile(path=str(p), name=name, state_dir=state_dir, stations=tuple(stations),
                    zenoh=zenoh, rerun=rerun, log=log)


def default_cell_path() -> Path:
    """The packaged embedded default cell file (one simulated station, four parts)."""
    return Path(str(resources.files("celld") / "data" / "cell.toml"))

