"""The ``serial`` curtain backend: the framed protocol of :mod:`drivers.curtain.protocol`.

pyserial opens the port (a USB/RS-485 adapter on a cell, a pty in tests) and
pyserial-asyncio-fast's transport feeds bytes to a :class:`FrameDecoder` on the event
loop, so nothing blocks. Each good SCAN frame completes every pending
:meth:`~drivers.curtain.LightCurtain.read`.

Faults:

- corrupted frames and garbage are skipped by the decoder (it resynchronises on the
  next start byte); more than ``max_bad_frames`` consecutive bad frames or garbage
  runs without a good frame in between fail the pending reads with
  :class:`~drivers.errors.FrameError`;
- the port vanishing (EIO, unplugged adapter) fails pending reads with
  :class:`~drivers.errors.PortLost`, and so does every read until the port is back;
  a background task reopens it every ``reconnect_interval_s``;
- silence: :class:`~drivers.errors.DriverTimeout` at the read's deadline;
- a device reporting another beam count than configured:
  :class:`~drivers.errors.DeviceNotReady`;
- identity after a reconnect: the port must be the same device node when it is not a
  link (``st_rdev``), and must stream a valid scan of the configured beam count within
  ``verify_s``; anything else (another process's pty, a device of another beam count,
  garbage) is :class:`~drivers.errors.ForeignDevice`: closed again, and the
  reconnecting goes on. Until verified the port does not count as connected.

Counters (:attr:`SerialCurtain.stats`) keep frames, CRC and length errors, garbage
bytes, frames lost (sequence gaps) and reconnects for telemetry.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import time
from dataclasses import dataclass

import serial
import serial_asyncio_fast

from drivers.curtain import CurtainConfig, CurtainReading, LightCurtain
from drivers.curtain.protocol import BadFrame, FrameDecoder, Garbage, ScanFrame
from drivers.errors import CurtainError, DeviceNotReady, ForeignDevice, FrameError, PortLost

__all__ = ["CurtainLinkStats", "PortIdentity", "SerialCurtain", "SerialCurtainConfig"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class SerialCurtainConfig(CurtainConfig):
    """The ``serial`` curtain backend.

    Attributes
    ----------
    port : str
        Serial device path (e.g. ``/dev/serial/by-id/...``, or the emulator's link).
    baudrate : int
        Line speed, bit/s (ignored by a pty).
    max_bad_frames : int
        Consecutive corrupted frames / garbage runs tolerated before reads fail.
    reconnect_interval_s : float
        Pause between attempts to reopen a vanished port, seconds.
    verify_s : float
        After a reconnect, the port must stream a valid scan of ``beams`` within this
        long, seconds, or it is refused as a foreign device.
    """

    port: str = "/dev/ttyUSB0"
    baudrate: int = 115200
    max_bad_frames: int = 2
    reconnect_interval_s: float = 0.1
    verify_s: float = 0.5

    def __post_init__(self) -> None:
        CurtainConfig.__post_init__(self)
        if not isinstance(self.port, str) or not self.port:
            raise ValueError(f"curtain config 'port': expected a device path, got {self.port!r}")
        if not isinstance(self.baudrate, int) or self.baudrate <= 0:
            raise ValueError(f"curtain config 'baudrate': expected > 0, got {self.baudrate!r}")
        if not isinstance(self.max_bad_frames, int) or self.max_bad_frames < 0:
            raise ValueError(
                f"curtain config 'max_bad_frames': expected an integer >= 0, "
                f"got {self.max_bad_frames!r}"
            )
        if not isinstance(self.verify_s, int | float) or not self.verify_s > 0:
            raise ValueError(f"curtain config 'verify_s': expected > 0, got {self.verify_s!r}")
        if not self.reconnect_interval_s > 0:
            raise ValueError(
                f"curtain config 'reconnect_interval_s': expected > 0, "
                f"got {self.reconnect_interval_s!r}"
            )


@dataclass(frozen=True, slots=True)
class PortIdentity:
    """The device first opened at the configured port.

    Attributes
    ----------
    via_link : bool
        The port is a symlink (udev's by-id, the emulator's link): it follows the
        device, so only the frame stream identifies it after a reconnect.
    rdev : int
        ``st_rdev`` of the device node first opened.
    """

    via_link: bool
    rdev: int


@dataclass(frozen=True, slots=True)
class CurtainLinkStats:
    """Link counters since the backend was opened."""

    frames: int
    crc_errors: int
    length_errors: int
    garbage_bytes: int
    lost_frames: int
    reconnects: int


class _Link(asyncio.Protocol):
    """asyncio protocol: bytes -> decoder -> the backend."""

    def __init__(self, owner: SerialCurtain) -> None:
        self._owner = owner

    def data_received(self, data: bytes) -> None:
        self._owner._on_bytes(data)

    def connection_lost(self, exc: Exception | None) -> None:
        self._owner._on_lost(self, exc)


class SerialCurtain(LightCurtain):
    """LED curtain over a serial line.

    Parameters
    ----------
    config : SerialCurtainConfig
        Port, beams, tolerances.
    """

    backend = "serial"
    config_type = SerialCurtainConfig
    config: SerialCurtainConfig

    def __init__(self, config: SerialCurtainConfig) -> None:
        super().__init__(config)
        self._decoder = FrameDecoder()
        self._transport: asyncio.Transport | None = None
        self._link: _Link | None = None
        self._waiters: list[asyncio.Future[CurtainReading]] = []
        self._lost_since: float | None = None
        self._lost_reason = ""
        self._reconnector: asyncio.Task[None] | None = None
        self._bad_run = 0
        self._last_seq: int | None = None
        self._lost_frames = 0
        self._reconnects = 0
        self._beams_error: str | None = None
        self.identity: PortIdentity | None = None
        self._verified = False  # a valid scan of the configured beams on this connection
        self._reconnected = False  # this connection came from the reconnect loop
        self._refused: str | None = None  # why the last reconnect was refused
        self._target = config.port  # where the port led at the last connect

    @property
    def stats(self) -> CurtainLinkStats:
        """Link counters."""
        d = self._decoder
        return CurtainLinkStats(
            frames=d.frames,
            crc_errors=d.crc_errors,
            length_errors=d.length_errors,
            garbage_bytes=d.garbage_bytes,
            lost_frames=self._lost_frames,
            reconnects=self._reconnects,
        )

    @property
    def connected(self) -> bool:
        """Whether the port is open right now (and, after a reconnect, verified)."""
        return self._transport is not None and self._verified

    # -- connection --------------------------------------------------------------------

    def _check_node(self) -> str:
        """The device the port leads to now; refuse another node at a plain path."""
        port = self.config.port
        try:
            st = os.stat(port)
        except OSError as exc:
            raise PortLost(f"curtain {self.config.name!r}: cannot open {port}: {exc}") from exc
        target = os.path.realpath(port)
        known = self.identity
        if known is None:
            self.identity = PortIdentity(via_link=os.path.islink(port), rdev=st.st_rdev)
        elif not known.via_link and st.st_rdev != known.rdev:
            raise ForeignDevice(
                f"curtain {self.config.name!r}: {port} is now device "
                f"{os.major(st.st_rdev)}:{os.minor(st.st_rdev)}, it was "
                f"{os.major(known.rdev)}:{os.minor(known.rdev)}; refused")
        return target

    async def _connect(self) -> None:
        loop = asyncio.get_running_loop()
        link = _Link(self)
        self._target = self._check_node()
        try:
            transport, _ = await serial_asyncio_fast.create_serial_connection(
                loop, lambda: link, self.config.port, baudrate=self.config.baudrate,
                exclusive=True,  # one reader per curtain: a second daemon gets an error
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise PortLost(
                f"curtain {self.config.name!r}: cannot open {self.config.port}: {exc}"
            ) from exc
        # Drop whatever piled up while nobody read: a reading is never older than the call.
        try:
            port = transport.serial
            if port is not None:
                port.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            transport.close()
            raise PortLost(
                f"curtain {self.config.name!r}: {self.config.port} failed right after opening: "
                f"{exc}"
            ) from exc
        self._decoder = _carry_counts(self._decoder)
        self._transport, self._link = transport, link
        self._verified = False
        self._bad_run = 0
        self._last_seq = None
        logger.info("curtain %s: connected to %s", self.config.name, self.config.port)

    async def _open(self) -> None:
        self._reconnected = False
        await self._connect()
        reading = await self._next_reading()
        logger.info("curtain %s: streaming, %d beams (seq %d)", self.config.name,
                    reading.beams, reading.seq)

    async def _close(self) -> None:
        task, self._reconnector = self._reconnector, None
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
        transport, self._transport = self._transport, None
        self._link = None
        if transport is not None:
            transport.close()
        self._fail_waiters(PortLost(f"curtain {self.config.name!r}: closed"))

    async def _reconnect_loop(self) -> None:
        while not self._closed:
            await asyncio.sleep(self.config.reconnect_interval_s)
            self._reconnected = True
            try:
                await self._connect()
            except ForeignDevice as exc:
                self._refuse(str(exc))
                continue
            except PortLost as exc:
                logger.debug("%s", exc)
                continue
            # Identity: a valid scan of the configured beams within verify_s.
            deadline = time.monotonic() + self.config.verify_s
            while self._transport is not None and not self._verified:
                if time.monotonic() >= deadline:
                    self._refuse(f"no valid scan within {self.config.verify_s} s")
                    break
                await asyncio.sleep(min(0.01, self.config.verify_s / 10))
            if not self._verified:
                continue
            self._lost_since = None
            self._refused = None
            self._reconnects += 1
            logger.warning("curtain %s: reconnected to %s after %.2f s", self.config.name,
                           self.config.port, self._lost_for())
            self._reconnector = None
            return

    def _refuse(self, why: str) -> None:
        """Close a reconnected port that is not this curtain; reads fail with
        ForeignDevice until the reconnect loop finds the curtain again."""
        msg = why if why.startswith("curtain ") else (
            f"curtain {self.config.name!r}: {self.config.port} -> {self._target} is not "
            f"this curtain ({why}); refused, reconnecting every "
            f"{self.config.reconnect_interval_s} s")
        if msg != self._refused:
            logger.error("%s", msg)
        self._refused = msg
        transport, self._transport, self._link = self._transport, None, None
        self._verified = False
        if transport is not None:
            transport.close()
        self._fail_waiters(ForeignDevice(msg))

    def _lost_for(self) -> float:
        return 0.0 if self._lost_since is None else time.monotonic() - self._lost_since

    # -- protocol callbacks (event loop) -----------------------------------------------

    def _on_lost(self, link: _Link, exc: Exception | None) -> None:
        if link is not self._link:
            return
        self._transport = None
        self._link = None
        self._lost_since = time.monotonic()
        self._lost_reason = str(exc) if exc is not None else "closed by the device"
        if self._closed:
            return
        logger.error("curtain %s: port %s lost: %s", self.config.name, self.config.port,
                     self._lost_reason)
        self._fail_waiters(self._port_lost())
        if self._reconnector is None:
            self._reconnector = asyncio.get_running_loop().create_task(
                self._reconnect_loop(), name=f"curtain-{self.config.name}-reconnect"
            )

    def _port_lost(self) -> PortLost:
        return PortLost(
            f"curtain {self.config.name!r}: port {self.config.port} lost "
            f"{self._lost_for():.2f} s ago ({self._lost_reason}); reconnecting every "
            f"{self.config.reconnect_interval_s} s"
        )

    def _on_bytes(self, data: bytes) -> None:
        now = time.monotonic()
        for event in self._decoder.feed(data):
            if isinstance(event, ScanFrame):
                self._bad_run = 0
                self._on_scan(event, now)
            elif isinstance(event, BadFrame | Garbage):
                self._bad_run += 1
                what = (f"{event.reason} error" if isinstance(event, BadFrame)
                        else f"{event.count} garbage bytes")
                logger.debug("curtain %s: %s", self.config.name, what)
                if self._bad_run > self.config.max_bad_frames:
                    self._bad_run = 0
                    if self._reconnected and not self._verified:
                        self._refuse(f"{self.config.max_bad_frames + 1} bad frames in a "
                                     f"row (last: {what})")
                        return
                    self._fail_waiters(FrameError(
                        f"curtain {self.config.name!r} on {self.config.port}: "
                        f"{self.config.max_bad_frames + 1} bad frames in a row (last: {what}); "
                        f"totals: {self._decoder.crc_errors} CRC, "
                        f"{self._decoder.length_errors} length errors, "
                        f"{self._decoder.garbage_bytes} garbage bytes"
                    ))

    def _on_scan(self, frame: ScanFrame, now: float) -> None:
        if self._last_seq is not None:
            gap = (frame.seq - self._last_seq - 1) & 0xFFFF
            self._lost_frames += gap
        self._last_seq = frame.seq
        if frame.beams != self.config.beams:
            what = (f"curtain {self.config.name!r} on {self.config.port} reports "
                    f"{frame.beams} beams, the configuration says {self.config.beams}")
            if self._reconnected and not self._verified:
                self._refuse(f"it reports {frame.beams} beams, the configuration says "
                             f"{self.config.beams}")
            else:
                self._fail_waiters(DeviceNotReady(what))
            return
        if not self._verified:
            self._verified = True
            self._refused = None
        reading = CurtainReading(mask=frame.mask, beams=frame.beams, seq=frame.seq,
                                 timestamp_s=now)
        waiters, self._waiters = self._waiters, []
        for waiter in waiters:
            if not waiter.done():
                waiter.set_result(reading)

    def _fail_waiters(self, exc: CurtainError | DeviceNotReady) -> None:
        waiters, self._waiters = self._waiters, []
        for waiter in waiters:
            if not waiter.done():
                waiter.set_exception(exc)

    # -- reading -----------------------------------------------------------------------

    async def _next_reading(self) -> CurtainReading:
        if self._transport is None:
            if self._refused is not None:
                raise ForeignDevice(self._refused)
            raise self._port_lost()
        waiter: asyncio.Future[CurtainReading] = asyncio.get_running_loop().create_future()
        self._waiters.append(waiter)
        try:
            return await waiter
        finally:
            with contextlib.suppress(ValueError):
                self._waiters.remove(waiter)

    async def _read(self) -> CurtainReading:
        return await self._next_reading()


def _carry_counts(old: FrameDecoder) -> FrameDecoder:
    """A fresh decoder (no half frame from the old connection) keeping the counters."""
    new = FrameDecoder()
    new.frames = old.frames
    new.crc_errors = old.crc_errors
    new.length_errors = old.length_errors
    new.garbage_bytes = old.garbage_bytes
    new.unknown_frames = old.unknown_frames
    return new

