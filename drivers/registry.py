"""Backends by name, imported only when asked for (python-can's ``BACKENDS`` pattern).

=========  ==========  ==================================  ===========================
device     name        class                               config dataclass
=========  ==========  ==================================  ===========================
fence      ``canopen``  drivers.cia402.fence.CanopenFenceAxis  CanopenFenceConfig
fence      ``sim``      drivers.simdev.SimFenceAxis          SimFenceConfig (+ plant)
curtain    ``serial``   drivers.curtain.serial_link.SerialCurtain SerialCurtainConfig
curtain    ``sim``      drivers.simdev.SimCurtain            SimCurtainConfig (+ plant)
belt       ``canopen``  drivers.cia402.belt.CanopenBelt     CanopenBeltConfig
belt       ``sim``      drivers.simdev.SimBelt               SimBeltConfig (+ plant)
=========  ==========  ==================================  ===========================

The ``create_*`` functions take the backend's frozen config (or its keywords, which
the config dataclass checks); station files are validated into those configs by the
daemon (``celld.config``, ``celld.devices``), not here::

    fence = create_fence("canopen", CanopenFenceConfig(channel="station1", node_id=1))
    curtain = create_curtain("sim", {"beams": 32}, plant=station)

``sim`` backends need a ``plant``; the others must not get one (their far side is a
drive on the bus or a device on the port; in simulation that is a
:class:`~drivers.cia402.emulator.Cia402Emulator`,
:class:`~drivers.cia402.emulator.Cia402BeltEmulator` or
:class:`~drivers.curtain.emulator.CurtainEmulator` holding the plant).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from drivers.belt import BeltConfig, BeltDrive
from drivers.curtain import CurtainConfig, LightCurtain
from drivers.fence import FenceAxis, FenceAxisConfig

__all__ = [
    "BELT_BACKENDS",
    "CURTAIN_BACKENDS",
    "FENCE_BACKENDS",
    "belt_backend",
    "create_belt",
    "create_curtain",
    "create_fence",
    "curtain_backend",
    "fence_backend",
]

#: name -> (module, class) of every fence backend.
FENCE_BACKENDS: dict[str, tuple[str, str]] = {
    "canopen": ("drivers.cia402.fence", "CanopenFenceAxis"),
    "sim": ("drivers.simdev", "SimFenceAxis"),
}
#: name -> (module, class) of every curtain backend.
CURTAIN_BACKENDS: dict[str, tuple[str, str]] = {
    "serial": ("drivers.curtain.serial_link", "SerialCurtain"),
    "sim": ("drivers.simdev", "SimCurtain"),
}
#: name -> (module, class) of every belt backend.
BELT_BACKENDS: dict[str, tuple[str, str]] = {
    "canopen": ("drivers.cia402.belt", "CanopenBelt"),
    "sim": ("drivers.simdev", "SimBelt"),
}
_NEEDS_PLANT = {"sim"}


def _load(kind: str, table: Mapping[str, tuple[str, str]], name: str) -> Any:
    try:
        module_name, class_name = table[name]
    except KeyError:
        raise ValueError(
            f"unknown {kind} backend {name!r}; expected one of {sorted(table)}"
        ) from None
    return getattr(importlib.import_module(module_name), class_name)


def fence_backend(name: str) -> type[FenceAxis]:
    """The fence backend class registered as ``name``."""
    cls: type[FenceAxis] = _load("fence", FENCE_BACKENDS, name)
    return cls


def curtain_backend(name: str) -> type[LightCurtain]:
    """The curtain backend class registered as ``name``."""
    cls: type[LightCurtain] = _load("curtain", CURTAIN_BACKENDS, name)
    return cls


def belt_backend(name: str) -> type[BeltDrive]:
    """The belt backend class registered as ``name``."""
    cls: type[BeltDrive] = _load("belt", BELT_BACKENDS, name)
    return cls


def _make(kind: str, cls: Any, settings: object, plant: object | None, where: str) -> Any:
    if isinstance(settings, cls.config_type):
        config = settings
    elif isinstance(settings, Mapping):
        # Keywords of the backend's config: the dataclass checks its own values.
        try:
            config = cls.config_type(**settings)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where or kind}: {exc}") from exc
    else:
        raise TypeError(f"{where or kind}: expected a {cls.config_type.__name__} or its "
                        f"keywords, got {type(settings).__name__}")
    if cls.backend in _NEEDS_PLANT:
        if plant is None:
            raise ValueError(f"{where or kind}: the {cls.backend!r} {kind} backend needs a plant")
        return cls(config, plant)
    if plant is not None:
        raise ValueError(
            f"{where or kind}: the {cls.backend!r} {kind} backend talks to a device, not a "
            "plant; to simulate it run the matching emulator with the plant"
        )
    return cls(config)


def create_fence(backend: str, settings: FenceAxisConfig | Mapping[str, object], *,
                 plant: object | None = None, where: str = "") -> FenceAxis:
    """A (not yet opened) fence axis of backend ``backend``."""
    axis: FenceAxis = _make("fence", fence_backend(backend), settings, plant, where)
    return axis


def create_curtain(backend: str, settings: CurtainConfig | Mapping[str, object], *,
                   plant: object | None = None, where: str = "") -> LightCurtain:
    """A (not yet opened) curtain of backend ``backend``."""
    curtain: LightCurtain = _make("curtain", curtain_backend(backend), settings, plant, where)
    return curtain


def create_belt(backend: str, settings: BeltConfig | Mapping[str, object], *,
                plant: object | None = None, where: str = "") -> BeltDrive:
    """A (not yet opened) belt of backend ``backend``."""
    belt: BeltDrive = _make("belt", belt_backend(backend), settings, plant, where)
    return belt
