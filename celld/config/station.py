"""Station files: every table validated into the typed object its consumer uses.

=================  =================================================================
table              typed object (declared in)
=================  =================================================================
``[station]``      :class:`StationInfo` (here)
``[sensor]``       :class:`planning.orienting.sensor.Curtain`
``[planner]``      :class:`PlannerConfig` (here)
``[belt]``         :class:`planning.mechanics.station.Belt`
``[fence]``        :class:`planning.mechanics.station.Fence` (with ``[twin]``
                   ``stop_height_mm``, ``pivot_radius_mm``)
``[onejoc]``       :class:`OneJocConfig` (here)
``[fence_axis]``   :class:`FenceAxisSettings` (here; the daemon builds the fence
                   backend's own config from it and ``[fence]``)
``[curtain_device]`` :class:`CurtainDeviceConfig` (here)
``[belt_device]``  :class:`BeltDeviceConfig` (here)
``[sim]``          :class:`drivers.sim.params.SimParams` with its
                   :class:`~drivers.sim.params.Imperfections`
``[twin]``         :class:`drivers.twin.station.TwinStation` (belt and fence included)
``[qualify]``      :class:`QualifyConfig` (here; used by :mod:`celld.qualify`)
``[stop_sensors]`` :class:`drivers.fence.StopSensors` (the photo-eyes at the fence
                   stops and the drive inputs they are wired to; optional)
``[alarms]``       :class:`AlarmsConfig` (here; used by :mod:`celld.station.alarms`)
=================  =================================================================

Every key's type, default, bounds and unit are those of the field it lands in; see the
README and ``configs/README.md`` for every key.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from celld.config.parts import PartFile, load_part
from celld.config.schema import Key, Schema, default_of, keys_of, shown, sub_table
from celld.config.toml import path_problem, read_toml
from drivers.fence import StopSensors
from drivers.sim.params import KINEMATIC_IMPERFECTIONS, Imperfections, SimParams
from drivers.twin.station import TwinStation
from planning.errors import InvalidParameters
from planning.mechanics.station import Belt, Fence, StationGeometry, quantity
from planning.orienting.plan import EjectMode
from planning.orienting.sensor import Curtain

__all__ = [
    "AlarmsConfig",
    "BeltDeviceConfig",
    "CurtainDeviceConfig",
    "FenceAxisSettings",
    "OneJocConfig",
    "PlannerConfig",
    "QualifyConfig",
    "StationFile",
    "StationInfo",
    "key_chunk",
    "load_station",
]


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
    eject : {"stop", "release"}
        How a part leaves at its goal, and a rejected part
        (:data:`planning.orienting.plan.EJECT_MODES`): ``stop`` (default) slides it to a
        stop before the fence swings away (its place along the fence known);
        ``release`` lets it go with the belt (orientation known, place not). Part of
        the plan-cache key: a plan is made and checked for one mode.
    """

    name: str = "station-1"
    parts: tuple[PartFile, ...] = ()
    part: str | None = None
    autostart: bool = True
    changeover_every: int = quantity(0, ge=0)
    eject: EjectMode = "stop"

    @property
    def part_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parts)


Algorithm = Literal["andor", "bottom-up", "greedy", "bfs", "backchain"]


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
        ``worst`` or ``expected`` (number of actions), or ``time``: the least expected
        cycle time on the station under the cycle model
        (:mod:`planning.orienting.timeplan`; nominal shapes only).
    """

    min_action_range_deg: float = quantity(5.0, ge=0.0, lt=360.0, unit="deg")
    algorithm: Algorithm = "andor"
    goal: Literal["any", "edge"] = "edge"
    objective: Literal["worst", "expected", "time"] = "worst"

    @property
    def sensorless(self) -> bool:
        return self.algorithm in ("bfs", "backchain")


@dataclass(frozen=True, slots=True)
class OneJocConfig:
    """``[onejoc]``: minimum stable radius, one value or per edge ``"i,j"``."""

    min_stable_radius_mm: float | Mapping[tuple[int, int], float] | None = None


@dataclass(frozen=True, slots=True)
class FenceAxisSettings:
    """``[fence_axis]``: the fence servo as the station file names it.

    ``backend = "canopen"`` talks CiA 402 over python-can; on a simulated station the
    daemon also runs the simulated drive on the same (virtual) bus. ``"sim"`` drives
    the simulator directly. ``celld.devices`` turns these, with ``[fence]``'s speeds
    and home angle, into the backend's own config
    (:class:`drivers.cia402.fence.CanopenFenceConfig`, :class:`drivers.simdev.SimFenceConfig`).
    """

    backend: Literal["canopen", "sim"] = "canopen"
    interface: str = "virtual"
    channel: str = "celld"
    bitrate: int = quantity(500_000, ge=10_000, le=1_000_000)
    node_id: int = quantity(1, ge=1, le=127)
    counts_per_rev: int = quantity(4096, ge=1)
    gear_ratio: float = quantity(1.0, gt=0.0)
    heartbeat_ms: int = quantity(100, ge=1, le=65535)
    timeout_s: float = quantity(2.0, gt=0.0, unit="s")
    min_deg: float = quantity(-180.0, ge=-180.0, lt=180.0, unit="deg")
    max_deg: float = quantity(180.0, gt=-180.0, le=180.0, unit="deg")


@dataclass(frozen=True, slots=True)
class CurtainDeviceConfig:
    """``[curtain_device]``: the LED curtain's link.

    ``backend = "serial"`` reads the framed protocol from ``port`` (on a simulated
    station ``port = "emulated"`` opens a pty pair served by the firmware emulator);
    ``"sim"`` reads the simulator directly.
    """

    backend: Literal["serial", "sim"] = "serial"
    port: str = "emulated"
    baudrate: int = quantity(115_200, ge=1200)
    timeout_s: float = quantity(1.0, gt=0.0, unit="s")
    #: Scan period of the simulated curtain (emulator or sim backend), station ms (at
    #: ``time_scale`` s the emulator streams s times faster, at most one scan per 2 wall ms).
    scan_interval_ms: float = quantity(20.0, gt=0.0, le=1000.0, unit="ms")


@dataclass(frozen=True, slots=True)
class BeltDeviceConfig:
    """``[belt_device]``: the belt drive.

    ``sim`` (simulated stations, the default there) or ``external``: the belt is run by
    the line, not by celld (the default on a hardware station).
    """

    backend: Literal["sim", "external"] = "sim"


@dataclass(frozen=True, slots=True)
class QualifyConfig:
    """``[qualify]``: try each part type's plan in the physics twin when it is planned
    (:mod:`celld.qualify`).

    Attributes
    ----------
    trials : int
        Twin trials per part type (0, the default: no qualification). Each costs
        2-5 s of CPU in a worker process.
    min_success : float
        A part type whose success rate lies below this, in [0, 1], is not run unless
        overridden.
    seed : int
        Seed of the trials' initial poses.
    override : tuple of str
        Part types run whatever their qualification says.
    """

    trials: int = quantity(0, ge=0, le=1000)
    min_success: float = quantity(0.95, ge=0.0, le=1.0)
    seed: int = quantity(0, ge=0)
    override: tuple[str, ...] = ()

    @property
    def enabled(self) -> bool:
        return self.trials > 0


@dataclass(frozen=True, slots=True)
class AlarmsConfig:
    """``[alarms]``: the station's alarm list (:mod:`celld.station.alarms`).

    Attributes
    ----------
    reject_rate_max : int
        A ``reject_rate`` alarm is raised when more than this many of the last
        ``reject_rate_window`` finished parts were rejected (default 3).
    reject_rate_window : int
        Finished parts the reject rate is counted over (default 10).
    history : int
        Alarms kept in the persisted history, newest first (default 100, at most 200:
        the ``alarms`` reply, every alarm kept, stays under the 1 MiB a celld session
        receives whatever the messages hold); the oldest acknowledged ones are dropped
        beyond it (an active alarm is never dropped).
    """

    reject_rate_max: int = quantity(3, ge=0, le=10_000)
    reject_rate_window: int = quantity(10, ge=1, le=10_000)
    history: int = quantity(100, ge=1, le=200)


@dataclass(frozen=True, slots=True)
class StationFile:
    """A validated station file (frozen typed sections)."""

    path: str
    station: StationInfo
    sensor: Curtain
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    belt: Belt = field(default_factory=Belt)
    fence: Fence = field(default_factory=Fence)
    onejoc: OneJocConfig = field(default_factory=OneJocConfig)
    fence_axis: FenceAxisSettings = field(default_factory=FenceAxisSettings)
    curtain_device: CurtainDeviceConfig = field(default_factory=CurtainDeviceConfig)
    #: True when the file had a [curtain_device] table (a hardware station needs one).
    curtain_device_given: bool = False
    belt_device: BeltDeviceConfig = field(default_factory=BeltDeviceConfig)
    #: ``[sim]``; None on a hardware station.
    sim: SimParams | None = None
    #: ``[twin]`` (with this file's belt and fence); None when the file has none, the
    #: twin then uses ``TwinStation(belt=belt, fence=fence)``.
    twin: TwinStation | None = None
    #: True when the file had a [fence] table (see :attr:`action_limit_deg`).
    fence_given: bool = True
    #: ``[qualify]``: the plans' qualification in the twin (off by default).
    qualify: QualifyConfig = field(default_factory=QualifyConfig)
    #: ``[stop_sensors]``: a photo-eye at each fence stop on the fence drive's digital
    #: inputs; None (no table): the station has none and behaves as without.
    stop_sensors: StopSensors | None = None
    #: ``[alarms]``: the reject-rate rule and the history's bound.
    alarms: AlarmsConfig = field(default_factory=AlarmsConfig)

    @property
    def action_limit_deg(self) -> float:
        """The largest action a plan for this station may take: ``[fence].max_action_deg``
        when the file has a ``[fence]`` table; without one (a file that only describes
        the curtain, for planning) the plan contract's own range, 180 deg."""
        return float(self.fence.max_action_deg) if self.fence_given else 180.0

    @property
    def simulated(self) -> bool:
        return self.sim is not None

    @property
    def geometry(self) -> StationGeometry:
        """The belt and fence as the mechanics see them."""
        return StationGeometry(self.belt, self.fence)

    def part_file(self, name: str) -> PartFile:
        for p in self.station.parts:
            if p.name == name:
                return p
        raise KeyError(name)


# --------------------------------------------------------------------------- schemas

#: [fence] keys; the stops' extras are [twin] keys (the TOML contract) of the same Fence.
_FENCE_IN_TWIN = ("stop_height_mm", "pivot_radius_mm")

_TABLES = ("station", "sensor", "planner", "belt", "fence", "onejoc", "fence_axis",
           "curtain_device", "belt_device", "sim", "twin", "qualify", "stop_sensors",
           "alarms")
_TOP = Schema("", [Key(name, "raw") for name in _TABLES])
_STATION = Schema("station", [
    Key("name", "string"), Key("parts", "strings"), Key("part", "string"),
    Key("autostart", "boolean"), *keys_of(StationInfo, only=("changeover_every", "eject")),
])
_SENSOR = Schema("sensor", keys_of(Curtain))
_PLANNER = Schema("planner", keys_of(PlannerConfig))
_BELT = Schema("belt", keys_of(Belt))
_FENCE = Schema("fence", keys_of(Fence, exclude=_FENCE_IN_TWIN))
_ONEJOC = Schema("onejoc", [Key("min_stable_radius_mm", "raw")])
_QUALIFY = Schema("qualify", keys_of(QualifyConfig))
_FENCE_AXIS = Schema("fence_axis", keys_of(FenceAxisSettings))
_CURTAIN_DEVICE = Schema("curtain_device", keys_of(CurtainDeviceConfig))
_STOP_SENSORS = Schema("stop_sensors", keys_of(StopSensors))
_BELT_DEVICE = Schema("belt_device", keys_of(BeltDeviceConfig))
_ALARMS = Schema("alarms", keys_of(AlarmsConfig))
#: [sim]: SimParams and its Imperfections in one table; fence_limit_deg comes from
#: [fence_axis], curtain_jitter_mm is not a station-file key. A station file asks for a
#: positive supply interval (the documented contract); the simulator itself also takes
#: 0 (a part as soon as the station is clear), which tests and benchmarks use.
_SIM = Schema("sim", [
    *keys_of(SimParams, exclude=("imperfections", "fence_limit_deg"),
             supply={"min_items": 1}, supply_interval_s={"bounds": {"gt": 0.0}}),
    *keys_of(Imperfections, exclude=("curtain_jitter_mm",)),
])
_IMPERFECTION_KEYS = frozenset(k.name for k in keys_of(Imperfections))
_TWIN = Schema("twin", [
    *keys_of(TwinStation, exclude=("belt", "fence")),
    *keys_of(Fence, only=_FENCE_IN_TWIN),
])

_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_")


def key_chunk(schema: Schema, path: str | os.PathLike[str], key: str, value: str) -> str:
    """``value`` if it is a Zenoh key chunk (letters, digits, ``-``, ``_``)."""
    if not set(value) <= _NAME_CHARS:
        raise schema.error(path, key, "expected letters, digits, '-' or '_' only (a Zenoh key "
                           f"chunk), got {shown(value)}")
    return value


# --------------------------------------------------------------------------- loaders


def _station_info(path: Path, t: dict[str, Any], *, with_parts: bool) -> StationInfo:
    v = _STATION.validate(path, t)
    if "name" in v:
        key_chunk(_STATION, path, "name", v["name"])
    parts: list[PartFile] = []
    seen: dict[str, str] = {}
    if with_parts:
        for p in v.get("parts", ()):
            q = _STATION.named_file(path, "parts", p)
            pf = load_part(q)
            if pf.name in seen:
                raise _STATION.error(path, "parts", f"part name {shown(pf.name)} appears twice "
                                     f"({seen[pf.name]} and {q}); part names must be unique")
            seen[pf.name] = str(q)
            parts.append(pf)
    part = v.get("part")
    if with_parts and part is not None and part not in seen:
        raise _STATION.error(path, "part", f"expected one of the library's parts "
                             f"({', '.join(seen) or 'none'}), got {shown(part)}")
    v["parts"] = tuple(parts)
    return StationInfo(**v)


def _min_stable_radius(path: Path, value: object) -> float | dict[tuple[int, int], float]:
    number = Key("min_stable_radius_mm", "number", bounds={"gt": 0.0}, unit="mm")
    if not isinstance(value, dict):
        got: float = Schema("onejoc", [number]).validate(path, {number.name: value})[number.name]
        return got
    out: dict[tuple[int, int], float] = {}
    for k in value:
        parts = k.split(",")
        edge = Schema("onejoc.min_stable_radius_mm", [])
        try:
            i, j = (int(s.strip()) for s in parts)
            if len(parts) != 2 or i < 0 or j < 0:
                raise ValueError
        except ValueError:
            raise edge.error(path, k, 'expected an edge key "i,j" (two vertex indices)') from None
        radius = Schema("onejoc.min_stable_radius_mm",
                        [Key(k, "number", bounds={"gt": 0.0}, unit="mm")])
        out[(i, j)] = radius.validate(path, {k: value[k]})[k]
    return out


def _fence_axis(path: Path, t: dict[str, Any], *, simulated: bool) -> FenceAxisSettings:
    axis = FenceAxisSettings(**_FENCE_AXIS.validate(path, t))
    if axis.min_deg >= axis.max_deg:
        raise _FENCE_AXIS.error(path, "max_deg", f"expected max_deg > min_deg "
                                f"({axis.min_deg:g}), got {axis.max_deg:g}")
    if axis.backend == "sim" and not simulated:
        raise _FENCE_AXIS.error(path, "backend", '"sim" needs a simulated station (a [sim] '
                                "table)")
    if simulated and axis.interface != "virtual":
        raise _FENCE_AXIS.error(path, "interface", 'a simulated station runs its drive on the '
                                f'"virtual" python-can interface, got {shown(axis.interface)}')
    return axis


def _curtain_device(path: Path, t: dict[str, Any], *, simulated: bool) -> CurtainDeviceConfig:
    device = CurtainDeviceConfig(**_CURTAIN_DEVICE.validate(path, t))
    if device.backend == "sim" and not simulated:
        raise _CURTAIN_DEVICE.error(path, "backend", '"sim" needs a simulated station (a [sim] '
                                    "table)")
    if device.port == "emulated" and not simulated:
        raise _CURTAIN_DEVICE.error(path, "port", 'the "emulated" port needs a simulated '
                                    "station (a [sim] table); name the serial device, e.g. "
                                    "/dev/ttyUSB0")
    problem = path_problem(device.port) if device.port != "emulated" else None
    if problem is not None:
        raise _CURTAIN_DEVICE.error(path, "port", f"{problem}: {shown(device.port)}")
    return device


def _belt_device(path: Path, t: dict[str, Any] | None, *, simulated: bool) -> BeltDeviceConfig:
    # The default depends on the file: a simulated belt, or one run by the line.
    v = _BELT_DEVICE.validate(path, t) if t is not None else {}
    device = BeltDeviceConfig(backend=v.get("backend", "sim" if simulated else "external"))
    if device.backend == "sim" and not simulated:
        raise _BELT_DEVICE.error(path, "backend", '"sim" needs a simulated station (a [sim] '
                                 'table); a belt run by the line is "external"')
    return device


def _sim(path: Path, t: dict[str, Any], station: StationInfo, axis: FenceAxisSettings, *,
         with_parts: bool) -> SimParams:
    v = _SIM.validate(path, t)
    supply = v.get("supply")
    if supply is not None and with_parts:
        _of_the_library(_SIM, path, "supply", supply, station)
        if len(set(supply)) < len(supply):
            raise _SIM.error(path, "supply", "part names must not repeat")
    if v.get("world") == "twin":
        for key in KINEMATIC_IMPERFECTIONS:
            if v.get(key, 0.0) != 0.0:
                raise _SIM.error(path, key, "an imperfection of the kinematic world; with "
                                 'world = "twin" the contact physics decides (set it to 0 or '
                                 "remove it)")
    imperfections = Imperfections(**{k: v.pop(k) for k in list(v) if k in _IMPERFECTION_KEYS})
    return SimParams(**v, imperfections=imperfections,
                     fence_limit_deg=max(abs(axis.min_deg), abs(axis.max_deg)))


def _stop_sensors(path: Path, t: dict[str, Any]) -> StopSensors:
    v = _STOP_SENSORS.validate(path, t)
    left = v.get("left_input", default_of(StopSensors, "left_input"))
    right = v.get("right_input", default_of(StopSensors, "right_input"))
    if left == right:
        raise _STOP_SENSORS.error(path, "right_input", f"expected an input other than "
                                  f"left_input ({left}): each eye has its own bit of 0x60FD, "
                                  f"got {right}")
    return StopSensors(left_input=left, right_input=right)


def _qualify(path: Path, t: dict[str, Any], station: StationInfo, *,
             with_parts: bool) -> QualifyConfig:
    v = _QUALIFY.validate(path, t)
    override = tuple(v.pop("override", ()))
    if with_parts:
        _of_the_library(_QUALIFY, path, "override", override, station)
    return QualifyConfig(**v, override=override)


def _of_the_library(schema: Schema, path: Path, key: str, names: Sequence[str],
                    station: StationInfo) -> None:
    """Every one of ``names`` (the value of ``key``) is a part type of the library."""
    for n in names:
        if n not in station.part_names:
            raise schema.error(path, key, f"{shown(n)} is not a part of the library "
                               f"({', '.join(station.part_names) or 'none'})")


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
    doc = read_toml(p)

    def table(name: str, *, required: bool = False) -> dict[str, Any] | None:
        return sub_table(doc, name, p, name, required=required)

    st = table("station")
    station = _station_info(p, st, with_parts=with_parts) if st is not None else StationInfo()

    s = table("sensor", required=True)
    assert s is not None
    sv = _SENSOR.validate(p, s)
    try:
        sensor = Curtain(**sv)
    except InvalidParameters as exc:  # pragma: no cover - bounds are checked above
        raise _SENSOR.error(p, str(exc).split(":", 1)[0].rpartition(".")[2], str(exc)) from exc

    pt = table("planner")
    planner = PlannerConfig(**_PLANNER.validate(p, pt)) if pt is not None else PlannerConfig()
    bt = table("belt")
    belt_values = _BELT.validate(p, bt) if bt is not None else {}
    ft = table("fence")
    fence_values = _FENCE.validate(p, ft) if ft is not None else {}
    along = fence_values.get("pivot_along_mm")
    length = fence_values.get("length_mm", default_of(Fence, "length_mm"))
    if along is not None and along > length:
        raise _FENCE.error(p, "pivot_along_mm", f"expected at most length_mm ({length:g} mm), "
                           f"got {along:g}")

    ot = table("onejoc")
    onejoc = OneJocConfig()
    if ot is not None:
        v = _ONEJOC.validate(p, ot)
        if "min_stable_radius_mm" in v:
            onejoc = OneJocConfig(_min_stable_radius(p, v["min_stable_radius_mm"]))

    sim_t = table("sim")
    simulated = sim_t is not None
    at = table("fence_axis")
    axis = _fence_axis(p, at, simulated=simulated) if at is not None else FenceAxisSettings()
    ct = table("curtain_device")
    curtain_device = (_curtain_device(p, ct, simulated=simulated) if ct is not None
                      else CurtainDeviceConfig())
    belt_device = _belt_device(p, table("belt_device"), simulated=simulated)
    sim = (_sim(p, sim_t, station, axis, with_parts=with_parts) if sim_t is not None
           else None)

    tt = table("twin")
    twin_values = _TWIN.validate(p, tt) if tt is not None else {}
    for key in _FENCE_IN_TWIN:
        if key in twin_values:
            fence_values[key] = twin_values.pop(key)
    belt, fence = Belt(**belt_values), Fence(**fence_values)
    twin = TwinStation(belt=belt, fence=fence, **twin_values) if tt is not None else None

    qt = table("qualify")
    qualify = _qualify(p, qt, station, with_parts=with_parts) if qt is not None else None
    eyes_t = table("stop_sensors")
    stop_sensors = _stop_sensors(p, eyes_t) if eyes_t is not None else None
    al_t = table("alarms")
    alarms = AlarmsConfig(**_ALARMS.validate(p, al_t)) if al_t is not None else AlarmsConfig()

    _TOP.validate(p, doc)
    return StationFile(
        path=str(p), station=station, sensor=sensor, planner=planner, belt=belt, fence=fence,
        onejoc=onejoc, fence_axis=axis, curtain_device=curtain_device,
        curtain_device_given=ct is not None, belt_device=belt_device, sim=sim, twin=twin,
        fence_given=ft is not None, qualify=qualify or QualifyConfig(),
        stop_sensors=stop_sensors, alarms=alarms,
    )
