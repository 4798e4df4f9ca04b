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

A config table (e.g. parsed TOML) becomes a frozen config with
:func:`config_from_mapping`, which names unknown keys and wrong types; the
``create_*`` functions do both steps::

    fence = create_fence("canopen", {"channel": "station1", "node_id": 1})
    curtain = create_curtain("sim", {"beams": 32}, plant=station)

``sim`` backends need a ``plant``; the others must not get one (their far side is a
drive on the bus or a device on the port; in simulation that is a
:class:`~drivers.cia402.emulator.Cia402Emulator`,
:class:`~drivers.cia402.emulator.Cia402BeltEmulator` or
:class:`~drivers.curtain.emulator.CurtainEmulator` holding the plant).
"""

from __future__ import annotations

import dataclasses
import importlib
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from drivers.belt import BeltConfig, BeltDrive
from drivers.curtain import CurtainConfig, LightCurtain
from drivers.fence import FenceAxis, FenceAxisConfig

__all__ = [
    "BELT_BACKENDS",
    "CURTAIN_BACKENDS",
    "FENCE_BACKENDS",
    "belt_backend",
    "config_from_mapping",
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

_C = TypeVar("_C")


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


def _accepts(hint: Any, value: object) -> tuple[bool, object]:
    """Whether ``value`` fits the annotation ``hint``; returns the coerced value."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(hint):
            ok, coerced = _accepts(option, value)
            if ok:
                return True, coerced
        return False, value
    if hint is type(None):
        return value is None, value
    if hint is bool:
        return isinstance(value, bool), value
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if hint is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return True, float(value)
        return False, value
    if hint is str:
        return isinstance(value, str), value
    return True, value


def _describe(hint: Any) -> str:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return " or ".join(_describe(h) for h in typing.get_args(hint) if h is not type(None))
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}.get(
        hint, str(hint)
    )


def config_from_mapping(config_type: type[_C], mapping: Mapping[str, object], *,
                        where: str = "") -> _C:
    """Build a frozen config dataclass from a table, naming what is wrong.

    Parameters
    ----------
    config_type : type
        A config dataclass (e.g. ``CanopenFenceConfig``).
    mapping : Mapping
        Keys and values, e.g. a parsed TOML table; missing keys take the defaults.
    where : str
        Prefix for messages, e.g. ``"station.toml [fence]"``.

    Raises
    ------
    ValueError
        An unknown key, a value of the wrong type, or a value the config rejects;
        the message names the key and what was expected.
    """
    prefix = f"{where}: " if where else ""
    if not dataclasses.is_dataclass(config_type):
        raise TypeError(f"{config_type!r} is not a config dataclass")
    hints = typing.get_type_hints(config_type)
    names = [f.name for f in dataclasses.fields(config_type) if f.init]
    kwargs: dict[str, object] = {}
    for key, value in mapping.items():
        if key not in names:
            raise ValueError(
                f"{prefix}unknown key {key!r} for {config_type.__name__}; "
                f"expected one of {sorted(names)}"
            )
        ok, coerced = _accepts(hints[key], value)
        if not ok:
            raise ValueError(
                f"{prefix}key {key!r}: expected {_describe(hints[key])}, got {value!r}"
            )
        kwargs[key] = coerced
    try:
        return config_type(**kwargs)
    except ValueError as exc:
        raise ValueError(f"{prefix}{exc}") from exc


def _make(kind: str, cls: Any, settings: object, plant: object | None, where: str) -> Any:
    config = settings if isinstance(settings, cls.config_type) else config_from_mapping(
        cls.config_type, typing.cast(Mapping[str, object], settings), where=where
    )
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
