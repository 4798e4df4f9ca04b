"""The conveyor belt: start, stop, speed.

:class:`BeltDrive` is the interface; the public methods are template methods that
check the speed against the configured limits and enforce deadlines; backends
implement ``_start``, ``_stop`` and ``_status``. A real belt is usually a drive
(velocity mode over a fieldbus) or a contactor on a digital output: the latter has
one fixed speed, which ``variable_speed = False`` expresses (then any other speed is
refused with :class:`~drivers.errors.OutOfLimits`).

Backends (see :mod:`drivers.registry`): ``canopen`` (a CiA 402 drive in profile
velocity mode, :mod:`drivers.cia402.belt`) and ``sim`` (:mod:`drivers.simdev`).
"""

from __future__ import annotations

import abc
import logging
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import ClassVar, TypeVar

from drivers.device import Device
from drivers.errors import OutOfLimits

__all__ = ["BeltConfig", "BeltDrive", "BeltStatus"]

logger = logging.getLogger(__name__)

_T = TypeVar("_T")


@dataclass(frozen=True, slots=True)
class BeltStatus:
    """A snapshot of the belt.

    Attributes
    ----------
    running : bool
        Whether the belt was told to run.
    set_speed_mm_s : float
        Commanded speed, mm/s.
    actual_speed_mm_s : float
        Measured speed (0 when stopped), mm/s.
    timestamp_s : float
        ``time.monotonic()`` of the snapshot, seconds.
    """

    running: bool
    set_speed_mm_s: float
    actual_speed_mm_s: float
    timestamp_s: float


@dataclass(frozen=True, slots=True)
class BeltConfig:
    """Settings every belt backend shares.

    Attributes
    ----------
    name : str
        Device name used in logs and error messages.
    speed_mm_s : float
        Speed used by ``start()`` without an argument, mm/s (thesis: 20 mm/s).
    max_speed_mm_s : float
        Largest accepted speed, mm/s.
    variable_speed : bool
        False for a fixed-speed belt (contactor on a digital output).
    default_timeout_s : float
        Deadline of calls made without ``timeout``, seconds.
    """

    name: str = "belt"
    speed_mm_s: float = 20.0
    max_speed_mm_s: float = 200.0
    variable_speed: bool = True
    default_timeout_s: float = 1.0

    def __post_init__(self) -> None:
        for key in ("speed_mm_s", "max_speed_mm_s", "default_timeout_s"):
            value = getattr(self, key)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"belt config {key!r}: expected a number > 0, got {value!r}")
        if self.speed_mm_s > self.max_speed_mm_s:
            raise ValueError(
                f"belt config 'speed_mm_s': {self.speed_mm_s} exceeds max_speed_mm_s "
                f"{self.max_speed_mm_s}"
            )


class BeltDrive(Device):
    """A conveyor belt (async context manager).

    Parameters
    ----------
    config : BeltConfig
        The backend's configuration (a subclass of :class:`BeltConfig`).
    """

    kind: ClassVar[str] = "belt"
    config_type: ClassVar[type[BeltConfig]]
    config: BeltConfig

    def __init__(self, config: BeltConfig) -> None:
        super().__init__(config)
        self._set_speed_mm_s = float(config.speed_mm_s)

    # open() / aclose() / the context manager / the bounded call: drivers.device.Device
    # (the belt stays as it is on open and close).

    async def start(
        self, speed_mm_s: float | None = None, *, timeout: float | None = None
    ) -> None:
        """Run the belt at ``speed_mm_s`` (``None``: the current set speed), mm/s."""
        speed = self._set_speed_mm_s if speed_mm_s is None else self._check_speed(speed_mm_s)
        await self._call(f"start({speed:.2f} mm/s)", lambda: self._start(speed), timeout)
        self._set_speed_mm_s = speed

    async def set_speed(self, speed_mm_s: float, *, timeout: float | None = None) -> None:
        """Change the set speed, mm/s; applied at once when running."""
        speed = self._check_speed(speed_mm_s)
        running = (await self.status(timeout=timeout)).running
        if running:
            await self._call(f"set_speed({speed:.2f} mm/s)", lambda: self._start(speed), timeout)
        self._set_speed_mm_s = speed

    async def stop(self, *, timeout: float | None = None) -> None:
        """Stop the belt."""
        await self._call("stop()", self._stop, timeout)

    async def fault_reset(self, *, timeout: float | None = None) -> None:
        """Clear a drive fault and latched errors; the belt ends stopped."""
        await self._call("fault_reset()", self._fault_reset, timeout)

    async def status(self, *, timeout: float | None = None) -> BeltStatus:
        """Running flag, set and actual speed."""
        return await self._call("status()", self._status, timeout)

    async def speed_mm_s(self, *, timeout: float | None = None) -> float:
        """Actual belt speed, mm/s."""
        return (await self.status(timeout=timeout)).actual_speed_mm_s

    def _check_speed(self, speed_mm_s: float) -> float:
        cfg = self.config
        if not math.isfinite(speed_mm_s) or not 0 < speed_mm_s <= cfg.max_speed_mm_s:
            raise OutOfLimits(
                f"belt {cfg.name!r}: speed {speed_mm_s!r} mm/s outside (0, "
                f"{cfg.max_speed_mm_s}] mm/s"
            )
        if not cfg.variable_speed and speed_mm_s != cfg.speed_mm_s:
            raise OutOfLimits(
                f"belt {cfg.name!r} has a fixed speed of {cfg.speed_mm_s} mm/s "
                f"(variable_speed = false), got {speed_mm_s} mm/s"
            )
        return float(speed_mm_s)

    async def _call(
        self, operation: str, fn: Callable[[], Awaitable[_T]], timeout: float | None
    ) -> _T:
        limit = self._ready(operation, timeout)
        logger.debug("belt %s: %s", self.config.name, operation)
        return await self._within(operation, fn, limit)

    @abc.abstractmethod
    async def _open(self) -> None:
        """Connect."""

    @abc.abstractmethod
    async def _close(self) -> None:
        """Disconnect; must not raise."""

    @abc.abstractmethod
    async def _start(self, speed_mm_s: float) -> None:
        """Run at ``speed_mm_s``."""

    @abc.abstractmethod
    async def _stop(self) -> None:
        """Stop."""

    @abc.abstractmethod
    async def _status(self) -> BeltStatus:
        """Snapshot."""

    async def _fault_reset(self) -> None:
        """Clear faults (a belt without fault handling: stop)."""
        await self._stop()
