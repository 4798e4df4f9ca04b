"""Faults of the ``serial`` curtain backend, each injected by the firmware emulator on the pty.

CRC errors, garbage bytes, a vanishing port, an implausible mask and silence must
each produce their typed error (or be absorbed within the configured tolerance),
never a hang, and the link must recover by itself.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator
from pathlib import Path

import pytest
from conftest import serial_pair
from driver_fakes import ScriptedCurtain

from drivers.curtain import CurtainReading
from drivers.curtain.emulator import CurtainEmulator
from drivers.curtain.serial_link import SerialCurtain, SerialCurtainConfig
from drivers.errors import DeviceNotReady, DriverTimeout, FrameError, ImplausibleMask, PortLost

pytestmark = pytest.mark.timeout(10)


@contextlib.asynccontextmanager
async def _opened(link: Path, **overrides: object
                  ) -> AsyncIterator[tuple[SerialCurtain, CurtainEmulator]]:
    """An open serial curtain (16 beams, mask 0b111) and its emulator; closes both."""
    curtain, emulator = serial_pair(ScriptedCurtain(beams=16, mask=0b111), link, **overrides)
    try:
        async with curtain:
            yield curtain, emulator
    finally:
        emulator.close()


async def _pending_read(curtain: SerialCurtain, timeout: float | None = None
                        ) -> asyncio.Task[CurtainReading]:
    """A read() already waiting for the next scan."""
    reader = asyncio.create_task(curtain.read(timeout=timeout))
    await asyncio.sleep(0)
    return reader


@pytest.fixture
async def strict(tmp_path: Path) -> AsyncIterator[tuple[SerialCurtain, CurtainEmulator]]:
    """A serial curtain that tolerates no bad frame at all."""
    async with _opened(tmp_path / "tty-curtain", max_bad_frames=0) as pair:
        yield pair


@pytest.fixture
async def tolerant(tmp_path: Path) -> AsyncIterator[tuple[SerialCurtain, CurtainEmulator]]:
    """A serial curtain with the default tolerance (2 bad frames in a row)."""
    async with _opened(tmp_path / "tty-curtain") as pair:
        yield pair


async def test_crc_error_raises_frame_error_then_recovers(
    strict: tuple[SerialCurtain, CurtainEmulator],
) -> None:
    """A frame with a bad CRC fails the pending read with FrameError; the next read works."""
    curtain, emulator = strict
    reader = await _pending_read(curtain)
    emulator.corrupt_next(1)
    with pytest.raises(FrameError, match="crc"):
        await reader
    assert curtain.stats.crc_errors == 1
    assert (await curtain.read()).mask == 0b111


async def test_isolated_crc_errors_are_absorbed_within_tolerance(
    tolerant: tuple[SerialCurtain, CurtainEmulator],
) -> None:
    """Two bad frames in a row are skipped (counted); three fail the read."""
    curtain, emulator = tolerant
    emulator.corrupt_next(2)
    await asyncio.sleep(0.02)
    assert (await curtain.read()).mask == 0b111
    assert curtain.stats.crc_errors == 2
    assert curtain.stats.lost_frames >= 2
    reader = await _pending_read(curtain, timeout=1.0)
    emulator.corrupt_next(3)
    with pytest.raises(FrameError, match="3 bad frames in a row"):
        await reader


async def test_garbage_is_reported_and_the_stream_resynchronises(
    strict: tuple[SerialCurtain, CurtainEmulator],
) -> None:
    """Garbage (with fake start bytes in it) gives FrameError, then the decoder resyncs."""
    curtain, emulator = strict
    reader = await _pending_read(curtain)
    emulator.send_garbage(b"\x00\xa5\x07\x00\xff\xa5\xa5hello\xa5")
    with pytest.raises(FrameError, match="garbage"):
        await reader
    reading = await curtain.read()
    assert reading.mask == 0b111
    assert curtain.stats.garbage_bytes >= 10


async def test_garbage_is_absorbed_by_the_tolerant_default(
    tolerant: tuple[SerialCurtain, CurtainEmulator],
) -> None:
    """With the default tolerance a garbage burst costs nothing but a counter."""
    curtain, emulator = tolerant
    emulator.send_garbage(bytes(range(256)) * 2)
    await asyncio.sleep(0.03)
    readings = [await curtain.read() for _ in range(3)]
    assert all(r.mask == 0b111 for r in readings)
    assert curtain.stats.garbage_bytes > 0


async def test_vanished_port_raises_port_lost_and_reconnects(
    tolerant: tuple[SerialCurtain, CurtainEmulator],
) -> None:
    """When the port vanishes reads fail fast with PortLost; once back, reads work again."""
    curtain, emulator = tolerant
    reader = await _pending_read(curtain, timeout=1.0)
    started = time.monotonic()
    emulator.vanish()
    with pytest.raises(PortLost, match="lost"):
        await reader
    assert time.monotonic() - started < 0.3
    with pytest.raises(PortLost):
        await curtain.read()
    assert not curtain.connected
    await asyncio.sleep(0.15)  # several reconnect attempts against a missing port
    emulator.reappear()
    deadline = time.monotonic() + 1.5
    while not curtain.connected:
        assert time.monotonic() < deadline, "did not reconnect"
        await asyncio.sleep(0.02)
    assert (await curtain.read()).mask == 0b111
    assert curtain.stats.reconnects == 1


async def test_firmware_implausible_mask_raises(
    tolerant: tuple[SerialCurtain, CurtainEmulator],
) -> None:
    """A scan whose mask has a gap raises ImplausibleMask carrying that scan."""
    curtain, emulator = tolerant
    reader = await _pending_read(curtain)
    emulator.implausible_next(1, mask=0b1110111)
    with pytest.raises(ImplausibleMask, match=r"gap at beams 3\.\.3") as caught:
        await reader
    assert caught.value.reading.mask == 0b1110111
    assert (await curtain.read()).mask == 0b111


async def test_silent_firmware_times_out(tolerant: tuple[SerialCurtain, CurtainEmulator]) -> None:
    """No scans: read() raises DriverTimeout at its deadline, not later."""
    curtain, emulator = tolerant
    emulator.pause()
    await asyncio.sleep(0.02)
    started = time.monotonic()
    with pytest.raises(DriverTimeout, match="read"):
        await curtain.read(timeout=0.15)
    assert 0.14 < time.monotonic() - started < 0.4
    emulator.resume()
    assert (await curtain.read()).mask == 0b111


async def test_wrong_beam_count_is_a_configuration_error(tmp_path: Path) -> None:
    """A curtain reporting another beam count than configured fails open() clearly."""
    plant = ScriptedCurtain(beams=16)
    curtain, emulator = serial_pair(plant, tmp_path / "tty", beams=32)
    try:
        with pytest.raises(DeviceNotReady, match=r"reports 16 beams"):
            await curtain.open(timeout=0.5)
    finally:
        emulator.close()


async def test_missing_port_fails_open_with_port_lost(tmp_path: Path) -> None:
    """Opening a port that does not exist raises PortLost naming the path."""
    curtain = SerialCurtain(SerialCurtainConfig(port=str(tmp_path / "nothing-here")))
    with pytest.raises(PortLost, match="nothing-here"):
        await curtain.open(timeout=0.5)


async def test_a_second_reader_is_refused(
    tolerant: tuple[SerialCurtain, CurtainEmulator],
) -> None:
    """The port is opened exclusively: a second curtain on it fails with PortLost."""
    curtain, emulator = tolerant
    second = SerialCurtain(SerialCurtainConfig(port=emulator.port, beams=16))
    with pytest.raises(PortLost, match="cannot open"):
        await second.open(timeout=0.5)
    assert (await curtain.read()).mask == 0b111
