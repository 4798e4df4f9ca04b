"""Cell (daemon) files: ``[cell]``, ``[zenoh]``, ``[rerun]``, ``[log]``, ``[router]``, and
every station and part file they name.

``celld run`` reads the whole file (:func:`load_cell`); ``celld router --config`` reads
only ``[router]``, ``[zenoh].allow_listen`` and ``[log]`` (:func:`load_router`), so one
file can describe a cell and its router, and a router machine's file needs no stations.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from celld.config.errors import ConfigError
from celld.config.schema import Key, Schema, keys_of, shown, sub_table
from celld.config.station import StationFile, key_chunk, load_station
from celld.config.toml import path_problem, read_toml
from celld.endpoints import allow_problem, endpoint_problem, viewer_url_problem
from celld.logs import LogFormat

__all__ = [
    "CellFile",
    "LogConfig",
    "RerunConfig",
    "RouterConfig",
    "RouterFile",
    "ZenohConfig",
    "default_cell_path",
    "endpoint_problem",
    "load_cell",
    "load_router",
    "rerun_targets",
]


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
    allow_listen : tuple of str
        Interface addresses ``listen`` (and ``celld run --listen``) may name besides
        loopback, for a multi-machine cell (:func:`celld.endpoints.endpoint_problem`).
    """

    mode: Literal["peer", "client", "router"] = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    config_file: str | None = None
    allow_listen: tuple[str, ...] = ()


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
    """``[log]``: ``level`` one of debug, info, warning, error; ``format`` one of
    ``auto`` (console lines on a terminal, JSON lines otherwise), ``json``, ``console``
    (:mod:`celld.logs`; ``celld run --log-format`` overrides)."""

    level: Literal["debug", "info", "warning", "error"] = "info"
    format: LogFormat = "auto"


@dataclass(frozen=True, slots=True)
class RouterConfig:
    """``[router]``: the cell's Zenoh router (``celld router --config``).

    Attributes
    ----------
    listen : tuple of str
        Listen endpoints (default ``tcp/127.0.0.1:7447``); ``celld router --listen``
        overrides. Checked like ``[zenoh].listen``: loopback, or an address listed in
        ``[zenoh].allow_listen``; ``tls/...`` endpoints need certificates in
        ``config_file``.
    config_file : str or None
        A Zenoh JSON5 file applied first (TLS certificates, access control, transport
        settings); mode (router), the endpoints and scouting (off) are set over it.
    """

    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    config_file: str | None = None


@dataclass(frozen=True, slots=True)
class RouterFile:
    """What ``celld router --config FILE`` reads of a cell file."""

    path: str
    router: RouterConfig = field(default_factory=RouterConfig)
    allow_listen: tuple[str, ...] = ()
    log: LogConfig = field(default_factory=LogConfig)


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
    """

    path: str
    name: str
    state_dir: str
    stations: tuple[StationFile, ...]
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    rerun: RerunConfig = field(default_factory=RerunConfig)
    log: LogConfig = field(default_factory=LogConfig)
    router: RouterConfig = field(default_factory=RouterConfig)

    @property
    def simulated(self) -> bool:
        return all(s.simulated for s in self.stations)


_TOP = Schema("", [Key(name, "raw") for name in ("cell", "zenoh", "rerun", "log", "router")])
_CELL = Schema("cell", [Key("name", "string", required=True), Key("state_dir", "string"),
                        Key("stations", "strings", required=True, min_items=1)])
_ZENOH = Schema("zenoh", keys_of(ZenohConfig))
_RERUN = Schema("rerun", keys_of(RerunConfig))
_LOG = Schema("log", keys_of(LogConfig))
_ROUTER = Schema("router", keys_of(RouterConfig))

def _zenoh_file_problem(q: Path) -> str | None:
    """What Zenoh says of the JSON5 file ``q`` (the first line), None when it reads it;
    checked here so that the daemon never meets a file Zenoh refuses at start."""
    import zenoh

    try:
        zenoh.Config.from_file(str(q))
    except zenoh.ZError as exc:
        first = str(exc).strip().splitlines()
        return shown(first[0] if first else "unreadable")[1:-1]
    return None


def _zenoh_file(schema: Schema, path: Path, v: dict[str, Any]) -> None:
    """Resolve and check ``v["config_file"]`` (if given) in place."""
    if "config_file" in v:
        q = schema.file_path(path, "config_file", v["config_file"])
        if not q.is_file():
            raise schema.error(path, "config_file", f"expected an existing file, {q} is not one")
        problem = _zenoh_file_problem(q)
        if problem is not None:
            raise schema.error(path, "config_file", f"{q}: not a Zenoh configuration: {problem}")
        v["config_file"] = str(q)


def _zenoh(path: Path, t: dict[str, Any], connect: Sequence[str] | None = None
           ) -> ZenohConfig:
    v = _ZENOH.validate(path, t)
    _zenoh_file(_ZENOH, path, v)
    if connect is not None:
        v["connect"] = tuple(connect)
    zenoh = ZenohConfig(**v)
    for address in zenoh.allow_listen:
        problem = allow_problem(address)
        if problem is not None:
            raise _ZENOH.error(path, "allow_listen", problem)
    for key, eps in (("listen", zenoh.listen), ("connect", zenoh.connect)):
        for ep in eps:
            problem = endpoint_problem(ep, listen=key == "listen", allow=zenoh.allow_listen)
            if problem is not None:
                raise _ZENOH.error(path, key, problem)
    if zenoh.mode == "client" and not zenoh.connect:
        raise _ZENOH.error(path, "connect", "a client session needs at least one endpoint "
                           "(here or with celld run --connect)")
    return zenoh


def _router(path: Path, t: dict[str, Any], allow: tuple[str, ...]) -> RouterConfig:
    v = _ROUTER.validate(path, t)
    _zenoh_file(_ROUTER, path, v)
    router = RouterConfig(**v)
    if not router.listen:
        raise _ROUTER.error(path, "listen", "a router needs at least one listen endpoint")
    for ep in router.listen:
        problem = endpoint_problem(ep, listen=True, allow=allow)
        if problem is not None:
            raise _ROUTER.error(path, "listen", problem)
    return router


def _rerun(path: Path, t: dict[str, Any]) -> RerunConfig:
    v = _RERUN.validate(path, t)
    if "file" in v:
        v["file"] = str(_RERUN.file_path(path, "file", v["file"]))
    connect = v.get("connect")
    problem = viewer_url_problem(connect) if connect is not None else None
    if problem is not None:
        raise _RERUN.error(path, "connect", problem)
    return RerunConfig(**v)


def rerun_targets(targets: Sequence[str]) -> RerunConfig:
    """The ``[rerun]`` table ``celld run --rerun TARGET...`` stands for: each target a
    recording ``FILE.rrd`` (relative to the working directory, in an existing folder) or
    a viewer's loopback address ``rerun+http://127.0.0.1:PORT/proxy``, at most one of each.

    Raises
    ------
    ValueError
        A target that is neither, a viewer address off loopback (the message says why),
        a file in a folder that does not exist, or two targets of one kind.
    """
    file: str | None = None
    connect: str | None = None
    for t in targets:
        if "://" in t:
            problem = viewer_url_problem(t)
            if problem is not None:
                raise ValueError(problem)
            if connect is not None:
                raise ValueError(f"one viewer address at most, got {connect!r} and {t!r}")
            connect = t
            continue
        problem = path_problem(t)
        if problem is not None:
            raise ValueError(f"{problem}: {shown(t)}")
        if not t.endswith(".rrd"):
            raise ValueError(f"expected a recording FILE.rrd or a viewer address "
                             f"rerun+http://127.0.0.1:PORT/proxy, got {shown(t)}")
        folder = Path(t).absolute().parent
        if not folder.is_dir():
            raise ValueError(f"{shown(t)}: the folder {folder} does not exist")
        if file is not None:
            raise ValueError(f"one recording file at most, got {shown(file)} and {shown(t)}")
        file = str(Path(t).absolute())
    return RerunConfig(file=file, connect=connect)


def load_cell(path: str | os.PathLike[str], *,
              connect: Sequence[str] | None = None) -> CellFile:
    """Read and validate a cell file and every station and part file it names.

    ``connect`` (``celld run --connect``) replaces ``[zenoh].connect`` before the
    file's rules are checked (a client-mode file may leave its endpoints to it).

    Raises
    ------
    ConfigError
        From this file or any file it names (the error carries that file's path).
    """
    p = Path(path)
    doc = read_toml(p)
    c = sub_table(doc, "cell", p, "cell", required=True)
    assert c is not None
    cv = _CELL.validate(p, c)
    name = key_chunk(_CELL, p, "name", cv["name"])
    state_dir = cv.get("state_dir")
    if state_dir is None:
        state_dir = os.environ.get("STATE_DIRECTORY") or str(Path.home() / ".local/state/celld")
    else:
        state_dir = str(_CELL.file_path(p, "state_dir", state_dir))
    stations: list[StationFile] = []
    names: dict[str, str] = {}
    for f in cv["stations"]:
        q = _CELL.named_file(p, "stations", f)
        sf = load_station(q)
        if not sf.simulated and not sf.curtain_device_given:
            raise ConfigError(q, "[curtain_device]", "missing: a hardware station must name "
                              "its curtain's serial port, e.g. port = \"/dev/ttyUSB0\" (or add "
                              "a [sim] table for a simulated station)")
        if not sf.station.parts:
            raise ConfigError(q, "[station].parts", "expected at least one part file for a "
                              "station the daemon runs")
        if sf.station.name in names:
            raise _CELL.error(p, "stations", f"station name {shown(sf.station.name)} is used by "
                              f"both {names[sf.station.name]} and {q}")
        names[sf.station.name] = str(q)
        stations.append(sf)
    channels = [(s.fence_axis.interface, s.fence_axis.channel, s.fence_axis.node_id)
                for s in stations if s.fence_axis.backend == "canopen"]
    if len(set(channels)) < len(channels):
        raise _CELL.error(p, "stations", "two stations use the same CAN channel and node id")

    zt = sub_table(doc, "zenoh", p, "zenoh")
    zenoh = _zenoh(p, zt if zt is not None else {}, connect)
    rt = sub_table(doc, "rerun", p, "rerun")
    rerun = _rerun(p, rt) if rt is not None else RerunConfig()
    log = _log_of(p, doc)
    router = _router_of(p, doc, zenoh)
    _TOP.validate(p, doc)
    return CellFile(path=str(p), name=name, state_dir=state_dir, stations=tuple(stations),
                    zenoh=zenoh, rerun=rerun, log=log, router=router)


def _log_of(p: Path, doc: dict[str, Any]) -> LogConfig:
    lt = sub_table(doc, "log", p, "log")
    return LogConfig(**_LOG.validate(p, lt)) if lt is not None else LogConfig()


def _router_of(p: Path, doc: dict[str, Any], zenoh: ZenohConfig) -> RouterConfig:
    rt = sub_table(doc, "router", p, "router")
    return _router(p, rt, zenoh.allow_listen) if rt is not None else RouterConfig()


def load_router(path: str | os.PathLike[str]) -> RouterFile:
    """Read what the cell's router needs of a cell file: ``[router]``, ``[zenoh]`` (its
    ``allow_listen``; the table is validated whole) and ``[log]``. ``[cell]`` (and the
    station files it names) is left to ``celld run``: a router machine's file may
    hold only ``[router]``.

    Raises
    ------
    ConfigError
        Naming the file and the key.
    """
    p = Path(path)
    doc = read_toml(p)
    zt = sub_table(doc, "zenoh", p, "zenoh")
    zenoh = _zenoh(p, zt) if zt is not None else ZenohConfig()
    log = _log_of(p, doc)
    router = _router_of(p, doc, zenoh)
    _TOP.validate(p, doc)
    return RouterFile(path=str(p), router=router, allow_listen=zenoh.allow_listen, log=log)


def default_cell_path() -> Path:
    """The packaged embedded default cell file (one simulated station, four parts)."""
    return Path(str(resources.files("celld") / "data" / "cell.toml"))
