"""The one place celld reads TOML: part files, station files and the cell (daemon) file.

Every file is validated at start-up into frozen, typed objects, and those are the
objects their consumers use: ``[belt]`` and ``[fence]`` become
:class:`planning.mechanics.station.Belt` / ``Fence``, ``[sensor]`` the planners'
:class:`~planning.orienting.sensor.Curtain`, ``[sim]``
:class:`drivers.sim.params.SimParams`, ``[twin]`` :class:`drivers.twin.station.TwinStation`.
Each key is declared once, on the field it lands in (type, default, bounds, unit); the
schema (pydantic, :mod:`celld.config.schema`) is read off those fields. An error names
the file, the key path (``[fence].pivot_mm``) and what was expected; unknown keys are an
error, so a typo never silently falls back to a default. Nothing is merged from the
environment or the home directory: one explicit file is the whole configuration.

Modules, one concept each:

* :mod:`celld.config.errors`  -- :class:`ConfigError` (the error tree)
* :mod:`celld.config.toml`    -- :func:`read_toml`, the only file reader
* :mod:`celld.config.schema`  -- keys read off dataclasses, pydantic errors in celld's words
* :mod:`celld.config.parts`   -- part files
* :mod:`celld.config.station` -- station files
* :mod:`celld.config.cell`    -- cell files

Error tree::

    ValueError
     └── ConfigError          .path (the file), .key (e.g. "[fence].pivot_mm" or None)
"""

from celld.config.cell import (
    CellFile,
    LogConfig,
    RerunConfig,
    RouterConfig,
    RouterFile,
    ZenohConfig,
    default_cell_path,
    endpoint_problem,
    load_cell,
    load_router,
    rerun_targets,
)
from celld.config.errors import ConfigError
from celld.config.parts import PartFile, load_part, load_parts, repeated_part_name
from celld.config.station import (
    AlarmsConfig,
    BeltDeviceConfig,
    CurtainDeviceConfig,
    FenceAxisSettings,
    OneJocConfig,
    PlannerConfig,
    QualifyConfig,
    StationFile,
    StationInfo,
    load_station,
)
from celld.config.toml import path_problem, read_toml

__all__ = [
    "AlarmsConfig",
    "BeltDeviceConfig",
    "CellFile",
    "ConfigError",
    "CurtainDeviceConfig",
    "FenceAxisSettings",
    "LogConfig",
    "OneJocConfig",
    "PartFile",
    "PlannerConfig",
    "QualifyConfig",
    "RerunConfig",
    "RouterConfig",
    "RouterFile",
    "StationFile",
    "StationInfo",
    "ZenohConfig",
    "default_cell_path",
    "endpoint_problem",
    "load_cell",
    "load_part",
    "load_parts",
    "load_router",
    "load_station",
    "path_problem",
    "read_toml",
    "repeated_part_name",
    "rerun_targets",
]
