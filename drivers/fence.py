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

Stop sensors (optional, ``FenceAxisConfig.stop_sensors``): a photo-eye at each fence
stop, wired to the drive's digital inputs (CiA 402 object 0x60FD, bits
:class:`StopSensors` names). :meth:`FenceAxis.stop_sense` is the last reading of both
(no I/O), :meth:`FenceAxis.wait_stop` waits for one eye to see the part and raises
:class:`~drivers.errors.StopSignalMissed` at its deadline. The base class decodes the
input word and runs the wait; a backend only supplies the word (``_stop_inputs``) and
a way to wait for the next one (``_next_stop_inputs``).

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
from dataclasses import dataclass, field
from typing import ClassVar, TypeVar

from drivers.device import Device
from drivers.errors import (
    DeviceNotReady,
    DriverError,
    IllegalState,
    OutOfLimits,
    StopSignalMissed,
    TargetMissed,
)
from drivers.world import Stop

__all__ = [
    "DIGITAL_INPUTS",
    "AxisState",
    "FenceAxis",
    "FenceAxisConfig",
    "FenceStatus",
    "StopSense",
    "StopSensors",
    "StopSignalMissed",
    "TargetMissed",
]

#: CiA 402 object "digital inputs" (U32); bits 16..31 are manufacturer-specific inputs.
DIGITAL_INPUTS = 0x60FD
_FIRST_INPUT, _LAST_INPUT = 16, 31


def _input_bit(default: int) -> int:
    # The bounds as metadata, in the keys planning.mechanics.station.quantity uses, so
    # that celld.config's schema reads them off the field (declared once, here).
    bit: int = field(default=default, metadata={"unit": "", "ge": _FIRST_INPUT,
                                                "le": _LAST_INPUT})
    return bit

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
class StopSensors:
    """The photo-eyes at the fence stops and the drive inputs they are wired to.

    The ``[stop_sensors]`` table of a station file. Each eye is a digital input of the
    fence drive, a bit of CiA 402 object 0x60FD (:data:`DIGITAL_INPUTS`) in its
    manufacturer-specific half (bits 16..31); a set bit means "the eye sees a part".

    Attributes
    ----------
    left_input, right_input : int
        Bit of 0x60FD the eye at the left (right) stop is wired to, 16..31, distinct.
    """

    left_input: int = _input_bit(16)
    right_input: int = _input_bit(17)

    def __post_init__(self) -> None:
        for key in ("left_input", "right_input"):
            value = getattr(self, key)
            if (isinstance(value, bool) or not isinstance(value, int)
                    or not _FIRST_INPUT <= value <= _LAST_INPUT):
                raise ValueError(f"stop_sensors {key!r}: expected an integer "
                                 f"{_FIRST_INPUT}..{_LAST_INPUT} (a manufacturer-specific "
                                 f"bit of 0x60FD), got {value!r}")
        if self.left_input == self.right_input:
            raise ValueError(f"stop_sensors 'right_input': expected a bit other than "
                             f"left_input ({self.left_input}), got {self.right_input}")

    def bit(self, side: Stop) -> int:
        """The 0x60FD bit mask of the eye at ``side``."""
        return 1 << (self.left_input if side == "left" else self.right_input)

    def word(self, *, left: bool, right: bool) -> int:
        """The 0x60FD value the drive reports for these eyes (other inputs clear)."""
        return (self.bit("left") if left else 0) | (self.bit("right") if right else 0)

    def sees(self, word: int, side: Stop) -> bool:
        """Whether the 0x60FD value ``word`` says the eye at ``side`` sees a part."""
        return bool(word & self.bit(side))


@dataclass(frozen=True, slots=True)
class StopSense:
    """A reading of both stop sensors.

    Attributes
    ----------
    left, right : bool
        The eye at that stop sees a part.
    changed_s : float
        ``time.monotonic()`` when the backend received the reading in which either eye
        last changed (the drive's TPDO, the ``sim`` backend's sample), seconds; 0 before
        the first reading.
    """

    left: bool
    right: bool
    changed_s: float

    def sees(self, side: Stop) -> bool:
        """Whether the eye at ``side`` sees a part."""
        if side not in ("left", "right"):
            raise ValueError(f"side: expected 'left' or 'right', got {side!r}")
        return self.left if side == "left" else self.right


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
    stop_sensors : StopSensors or None
        The photo-eyes at the stops and their inputs; None (default): the fence has none
        and :meth:`FenceAxis.wait_stop` refuses.
    """

    name: str = "fence"
    min_deg: float = -90.0
    max_deg: float = 90.0
    max_velocity_dps: float = 90.0
    home_velocity_dps: float = 30.0
    position_tolerance_deg: float = 0.1
    require_homing: bool = True
    default_timeout_s: float = 2.0
    stop_sensors: StopSensors | None = None

    def __post_init__(self) -> None:
        if self.stop_sensors is not None and not isinstance(self.stop_sensors, StopSensors):
            raise ValueError(f"fence config 'stop_sensors': expected a StopSensors or None, "
                             f"got {self.stop_sensors!r}")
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
        self._sense = StopSense(left=False, right=False, changed_s=0.0)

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

    # -- stop sensors ------------------------------------------------------------------

    @property
    def has_stop_sensors(self) -> bool:
        """Whether the fence has a photo-eye at each stop (``config.stop_sensors``)."""
        return self.config.stop_sensors is not None

    def stop_sense(self) -> StopSense:
        """The last reading of both stop sensors (no I/O: the latest input word).

        Raises
        ------
        DeviceNotReady
            No stop sensors configured, or the axis is not open.
        """
        sensors = self._stop_sensors("stop_sense()")
        word, received_s = self._stop_inputs()
        left, right = sensors.sees(word, "left"), sensors.sees(word, "right")
        last = self._sense
        if (left, right) != (last.left, last.right):
            self._sense = StopSense(left=left, right=right, changed_s=received_s)
        return self._sense

    def stop_sensed(self, side: Stop) -> bool:
        """Whether the eye at ``side`` sees the part now (:meth:`stop_sense`)."""
        return self.stop_sense().sees(side)

    async def wait_stop(self, side: Stop, *, timeout: float) -> None:
        """Return as soon as the eye at stop ``side`` sees the part (at once if it does).

        Runs alongside commands (it sends nothing); event-driven on the ``canopen``
        backend (0x60FD arrives in a TPDO). Cancellable.

        Parameters
        ----------
        side : {"left", "right"}
        timeout : float
            Deadline, wall seconds.

        Raises
        ------
        StopSignalMissed
            The eye did not see the part by the deadline.
        DeviceNotReady
            No stop sensors configured, or the axis is not open (or was closed while
            waiting).
        DriverError
            The backend lost the drive while waiting (heartbeat, bus).
        """
        if side not in ("left", "right"):
            raise ValueError(f"side: expected 'left' or 'right', got {side!r}")
        operation = f"wait_stop({side})"
        self._stop_sensors(operation)
        limit = self._ready(operation, timeout)

        async def watch() -> None:
            # stop_sense() raises DeviceNotReady once the axis is closed (the backend's
            # _closing wakes the wait).
            while not self.stop_sense().sees(side):
                await self._next_stop_inputs()

        try:
            async with asyncio.timeout(limit):
                await watch()
        except TimeoutError as exc:
            if isinstance(exc, DriverError):
                raise
            raise StopSignalMissed(f"fence {self.config.name!r}", side, limit) from exc
        logger.debug("fence %s: %s stop sensor sees the part", self.config.name, side)

    def _stop_sensors(self, operation: str) -> StopSensors:
        sensors = self.config.stop_sensors
        if sensors is None:
            raise DeviceNotReady(f"fence {self.config.name!r} {operation}: the fence has no "
                                 "stop sensors (no [stop_sensors] configured)")
        if not self._is_open:
            raise DeviceNotReady(f"fence {self.config.name!r} {operation}: not open "
                                 "(use 'async with' or await open())")
        return sensors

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

    # Stop sensors are optional: a backend without digital inputs keeps these defaults.

    def _stop_inputs(self) -> tuple[int, float]:
        """The latest digital inputs word (0x60FD) and ``time.monotonic()`` when that
        value arrived (when it last changed); called only with stop sensors configured."""
        raise DeviceNotReady(f"fence {self.config.name!r}: the {self.backend!r} backend "
                             "reads no digital inputs (stop sensors unsupported)")

    async def _next_stop_inputs(self) -> None:
        """Return when a newer input word may be there; raise if the drive is lost."""
        raise DeviceNotReady(f"fence {self.config.name!r}: the {self.backend!r} backend "
                             "reads no digital inputs (stop sensors unsupported)")
