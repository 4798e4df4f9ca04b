"""The fence axis: one revolute joint, position controlled.

:class:`FenceAxis` is the interface every fence backend implements. Its public
methods are template methods (python-can's ``BusABC.recv`` -> ``_recv_internal``):
the base class checks arguments against the configured limits, logs, serialises
commands, enforces the deadline of every call and translates a missed deadline into
:class:`~drivers.errors.DriverTimeout`; a backend implements the ``_``-prefixed
hooks only.

Backends (see :mod:`drivers.registry`): ``canopen`` (a CiA 402 drive over CAN,
:mod:`drivers.cia402.fence`) and ``sim`` (straight to a
:class:`~drivers.world.FencePlant`, :mod:`drivers.simdev`).

Units: degrees, degrees per second, seconds. Angles are joint angles after homing:
counter-clockwise positive, 0 = fence along +x.

Usage::

    async with create_fence("canopen", config) as fence:
        await fence.enable()
        await fence.home()
        await fence.move_to(30.0, 30.0, timeout=3.0)
"""

from __future__ import annotations

import abc
import asyncio
import enum
import logging
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import ClassVar, TypeVar

from drivers.device import Device
from drivers.errors import (
    DeviceNotReady,
    DriverError,
    IllegalState,
    OutOfLimits,
    TargetMissed,
)

__all__ = [
    "AxisState",
    "FenceAxis",
    "FenceAxisConfig",
    "FenceStatus",
    "TargetMissed",
]

logger = logging.getLogger(__name__)

_T = TypeVar("_T")


class AxisState(enum.Enum):
    """CiA 402 power states (statusword 0x6041); the ``sim`` backend uses the same."""

    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"


@dataclass(frozen=True, slots=True)
class FenceStatus:
    """A snapshot of the axis.

    Attributes
    ----------
    state : AxisState
        Power state.
    position_deg : float
        Actual joint angle, degrees.
    homed : bool
        Whether homing completed since the axis was opened.
    moving : bool
        True while a move has not reached its target.
    fault_code : int or None
        EMCY error code of the active fault, ``None`` without a fault.
    timestamp_s : float
        ``time.monotonic()`` when the snapshot was taken, seconds.
    """

    state: AxisState
    position_deg: float
    homed: bool
    moving: bool
    fault_code: int | None
    timestamp_s: float

    @property
    def enabled(self) -> bool:
        """True in OPERATION ENABLED."""
        return self.state is AxisState.OPERATION_ENABLED


@dataclass(frozen=True, slots=True)
class FenceAxisConfig:
    """Settings every fence backend shares.

    Attributes
    ----------
    name : str
        Device name used in logs and error messages.
    min_deg, max_deg : float
        Soft limits of the joint, degrees; ``move_to`` refuses targets outside.
    max_velocity_dps : float
        Largest accepted profile velocity, degrees per second.
    home_velocity_dps : float
        Speed of the homing move, degrees per second.
    position_tolerance_deg : float
        How far from the target a finished move may end, degrees.
    require_homing : bool
        Refuse ``move_to`` until ``home`` succeeded.
    default_timeout_s : float
        Deadline of calls made without ``timeout``, seconds.
    """

    name: str = "fence"
    min_deg: float = -90.0
    max_deg: float = 90.0
    max_velocity_dps: float = 90.0
    home_velocity_dps: float = 30.0
    position_tolerance_deg: float = 0.1
    require_homing: bool = True
    default_timeout_s: float = 2.0

    def __post_init__(self) -> None:
        for key in ("min_deg", "max_deg", "max_velocity_dps", "home_velocity_dps",
                    "position_tolerance_deg", "default_timeout_s"):
            value = getattr(self, key)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"fence config {key!r}: expected a finite number, got {value!r}")
        if not self.min_deg < self.max_deg:
            raise ValueError(
                f"fence config: expected min_deg < max_deg, got {self.min_deg} >= {self.max_deg}"
            )
        for key in ("max_velocity_dps", "home_velocity_dps", "position_tolerance_deg",
                    "default_timeout_s"):
            if getattr(self, key) <= 0:
                raise ValueError(f"fence config {key!r}: expected > 0, got {getattr(self, key)}")


class FenceAxis(Device):
    """A position-controlled revolute fence joint (async context manager).

    Parameters
    ----------
    config : FenceAxisConfig
        The backend's configuration (a subclass of :class:`FenceAxisConfig`).

    Notes
    -----
    Every public coroutine takes a keyword-only ``timeout`` in seconds (``None``:
    ``config.default_timeout_s``) and raises :class:`~drivers.errors.DriverTimeout`
    when it is missed. Commands are serialised; :meth:`status`, :meth:`position_deg`
    and :meth:`quick_stop` run alongside a command in progress, and
    :meth:`quick_stop` interrupts a running :meth:`move_to` or :meth:`home`
    (which then raise :class:`~drivers.errors.IllegalState`).
    """

    kind: ClassVar[str] = "fence"
    config_type: ClassVar[type[FenceAxisConfig]]
    config: FenceAxisConfig

    def __init__(self, config: FenceAxisConfig) -> None:
        super().__init__(config)
        self._lock = asyncio.Lock()
        self._abort = asyncio.Event()
        self._homed = False

    # -- lifecycle (open / aclose / context manager / bounded call: drivers.device.Device)

    def _closing(self) -> None:
        self._abort.set()  # wake a command waiting on the drive

    # -- commands ----------------------------------------------------------------------

    async def enable(self, *, timeout: float | None = None) -> None:
        """Power the axis: CiA 402 OPERATION ENABLED, holding position."""
        await self._command("enable()", self._enable, timeout)

    async def disable(self, *, timeout: float | None = None) -> None:
        """Remove power from the motor (SWITCH ON DISABLED)."""
        await self._command("disable()", self._disable, timeout)

    async def home(self, *, timeout: float | None = None) -> None:
        """Find the reference position; afterwards angles are joint angles."""
        self._homed = False
        await self._command("home()", self._home, timeout, interruptible=True)
        self._homed = True

    async def move_to(
        self, angle_deg: float, velocity_dps: float, *, timeout: float | None = None
    ) -> float:
        """Move to ``angle_deg`` at ``velocity_dps`` and wait until the axis is there.

        Parameters
        ----------
        angle_deg : float
            Target joint angle, degrees, within ``[min_deg, max_deg]``.
        velocity_dps : float
            Profile velocity, degrees per second, in ``(0, max_velocity_dps]``.
        timeout : float, optional
            Deadline, seconds. On a missed deadline, or if the calling task is
            cancelled, the axis is halted.

        Returns
        -------
        float
            The actual angle at the end of the move, degrees.

        Raises
        ------
        OutOfLimits
            Target or velocity outside the configured limits (nothing is sent).
        DeviceNotReady
            Not enabled, or not homed while ``require_homing``.
        DriverTimeout
            The target was not reached in time.
        TargetMissed
            The drive finished away from the target.
        """
        cfg = self.config
        if not math.isfinite(angle_deg) or not cfg.min_deg <= angle_deg <= cfg.max_deg:
            raise OutOfLimits(
                f"fence {cfg.name!r}: target {angle_deg!r} deg outside the limits "
                f"[{cfg.min_deg}, {cfg.max_deg}] deg"
            )
        if not math.isfinite(velocity_dps) or not 0.0 < velocity_dps <= cfg.max_velocity_dps:
            raise OutOfLimits(
                f"fence {cfg.name!r}: velocity {velocity_dps!r} deg/s outside "
                f"(0, {cfg.max_velocity_dps}] deg/s"
            )
        if cfg.require_homing and not self._homed:
            raise DeviceNotReady(f"fence {cfg.name!r} is not homed: call home() before move_to()")

        async def run() -> float:
            await self._move_to(angle_deg, velocity_dps)
            return await self._position_deg()

        actual = await self._command(
            f"move_to({angle_deg:.3f} deg, {velocity_dps:.3f} deg/s)",
            run,
            timeout,
            interruptible=True,
            halt_on_timeout=True,
        )
        if abs(actual - angle_deg) > cfg.position_tolerance_deg:
            raise TargetMissed(
                f"fence {cfg.name!r}: move to {angle_deg:.3f} deg ended at {actual:.3f} deg "
                f"(tolerance {cfg.position_tolerance_deg} deg)"
            )
        return actual

    async def quick_stop(self, *, timeout: float | None = None) -> None:
        """Stop now (CiA 402 quick stop); interrupts a move. ``enable`` to resume."""
        self._abort.set()
        await self._call("quick_stop()", self._quick_stop, timeout)

    async def fault_reset(self, *, timeout: float | None = None) -> None:
        """Clear faults and latched errors; the axis always ends SWITCH ON DISABLED.

        Also clears latched communication errors (bus error, a heartbeat that is back).
        The motor is disabled even if it was enabled: call ``enable`` next.
        """
        await self._command("fault_reset()", self._fault_reset, timeout)

    async def position_deg(self, *, timeout: float | None = None) -> float:
        """Actual joint angle, degrees."""
        return await self._call("position_deg()", self._position_deg, timeout)

    async def status(self, *, timeout: float | None = None) -> FenceStatus:
        """A snapshot of state, position and fault."""
        return await self._call("status()", self._status, timeout)

    @property
    def homed(self) -> bool:
        """Whether homing completed since the axis was opened."""
        return self._homed

    # -- machinery ---------------------------------------------------------------------

    async def _command(
        self,
        operation: str,
        fn: Callable[[], Awaitable[_T]],
        timeout: float | None,
        *,
        interruptible: bool = False,
        halt_on_timeout: bool = False,
    ) -> _T:
        limit = self._ready(operation, timeout)
        logger.info("fence %s: %s", self.config.name, operation)
        started = time.monotonic()

        async def serialised() -> _T:
            async with self._lock:
                if not interruptible:
                    return await fn()
                self._abort.clear()
                return await self._interruptible(operation, fn)

        try:
            return await self._within(
                operation, serialised, limit,
                on_timeout=self._halt_quietly if halt_on_timeout else None,
            )
        except asyncio.CancelledError:
            # The caller gave up (e.g. its task was cancelled): never leave the axis
            # moving unattended.
            if halt_on_timeout:
                await asyncio.shield(self._halt_quietly())
            raise
        finally:
            logger.debug(
                "fence %s: %s took %.3f s", self.config.name, operation,
                time.monotonic() - started,
            )

    async def _interruptible(self, operation: str, fn: Callable[[], Awaitable[_T]]) -> _T:
        work = asyncio.ensure_future(fn())
        abort = asyncio.ensure_future(self._abort.wait())
        try:
            await asyncio.wait({work, abort}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in (work, abort):
                task.cancel()
            await asyncio.gather(work, abort, return_exceptions=True)
        if work.done() and not work.cancelled() and not self._abort.is_set():
            return work.result()
        raise IllegalState(
            f"fence {self.config.name!r} {operation} interrupted by quick stop or close"
        )

    async def _halt_quietly(self) -> None:
        try:
            async with asyncio.timeout(0.5):
                await self._halt()
        except (DriverError, TimeoutError, OSError) as exc:
            logger.warning("fence %s: halt after timeout failed: %s", self.config.name, exc)

    # -- backend hooks -----------------------------------------------------------------

    @abc.abstractmethod
    async def _open(self) -> None:
        """Connect; leave the axis disabled or as found, never moving."""

    @abc.abstractmethod
    async def _close(self) -> None:
        """Disconnect; must not raise and must be safe after a failed ``_open``."""

    @abc.abstractmethod
    async def _enable(self) -> None:
        """Reach OPERATION ENABLED."""

    @abc.abstractmethod
    async def _disable(self) -> None:
        """Reach SWITCH ON DISABLED."""

    @abc.abstractmethod
    async def _home(self) -> None:
        """Run homing to completion."""

    @abc.abstractmethod
    async def _move_to(self, angle_deg: float, velocity_dps: float) -> None:
        """Start the move and return once the drive reports the target reached."""

    @abc.abstractmethod
    async def _halt(self) -> None:
        """Stop the motion in progress, staying enabled."""

    @abc.abstractmethod
    async def _quick_stop(self) -> None:
        """CiA 402 quick stop."""

    @abc.abstractmethod
    async def _fault_reset(self) -> None:
        """Clear the fault; end in SWITCH ON DISABLED."""

    @abc.abstractmethod
    async def _position_deg(self) -> float:
        """Actual angle, degrees."""

    @abc.abstractmethod
    async def _status(self) -> FenceStatus:
        """Current snapshot."""
