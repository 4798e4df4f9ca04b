"""The emulated curtain keeps a stable link, and the serial backend checks who answers
after a reconnect (issue 13, defect 7: a reconnect by pty number reached another
process's terminal)."""

from __future__ import annotations

import asyncio
import contextlib
import os
import stat
import time
import tty
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import pytest
from conftest import serial_pair
from driver_fakes import ScriptedCurtain

from drivers.curtain.emulator import CurtainEmulator, CurtainEmulatorConfig
from drivers.curtain.protocol import encode_scan
from drivers.curtain.serial_link import SerialCurtain
from drivers.errors import CurtainError, ForeignDevice

pytestmark = pytest.mark.timeout(10)


@contextlib.contextmanager
def _foreign_pty() -> Iterator[tuple[int, str]]:
    """Someone else's pty: (master fd, slave path)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    try:
        yield master, os.ttyname(slave)
    finally:
        for fd in (master, slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def _point(link: Path, target: str) -> None:
    tmp = link.with_name(link.name + ".tmp")
    os.symlink(target, tmp)
    os.replace(tmp, link)


@contextlib.asynccontextmanager
async def _vanished(tmp_path: Path) -> AsyncIterator[tuple[SerialCurtain, CurtainEmulator, Path]]:
    """An open serial curtain (16 beams) whose emulated port has just vanished."""
    link = tmp_path / "tty-curtain"
    curtain, emulator = serial_pair(ScriptedCurtain(beams=16, mask=0b111), link)
    try:
        async with curtain:
            emulator.vanish()
            yield curtain, emulator, link
    finally:
        emulator.close()


async def _connected(curtain: SerialCurtain, within_s: float = 2.0) -> None:
    deadline = time.monotonic() + within_s
    while not curtain.connected:
        assert time.monotonic() < deadline, "did not reconnect"
        await asyncio.sleep(0.02)


def test_emulator_port_is_a_private_stable_link() -> None:
    """Without a configured link the emulator serves its pty through a symlink in a
    directory only it owns (mode 0700), removed on vanish, recreated on reappear (the
    same path), and gone with the directory on close."""
    emulator = CurtainEmulator(CurtainEmulatorConfig(frame_interval_s=0.01),
                               ScriptedCurtain(beams=16))
    emulator.start()
    try:
        port = Path(emulator.port)
        assert port.is_symlink() and not str(port).startswith("/dev/")
        assert stat.S_IMODE(port.parent.stat().st_mode) == 0o700
        first = os.readlink(port)
        emulator.vanish()
        assert not port.exists() and not port.is_symlink()
        emulator.reappear()
        assert Path(emulator.port) == port and port.is_symlink()
        assert os.readlink(port).startswith("/dev/")
        assert first.startswith("/dev/")
    finally:
        emulator.close()
    assert not port.parent.exists()


async def test_silent_foreign_pty_behind_the_link_is_refused(tmp_path: Path) -> None:
    """After a vanish the link points at another process's (silent) pty: reads fail with
    ForeignDevice (a PortLost), not a silent timeout; once the real curtain is back
    behind the link the backend reconnects to it."""
    async with _vanished(tmp_path) as (curtain, emulator, link):
        with pytest.raises(CurtainError):
            await curtain.read(timeout=1.0)
        with _foreign_pty() as (_, name):
            _point(link, name)
            deadline = time.monotonic() + 2.0
            while True:
                with pytest.raises(CurtainError) as caught:
                    await curtain.read(timeout=1.0)
                if isinstance(caught.value, ForeignDevice):
                    break
                assert time.monotonic() < deadline, f"never refused: {caught.value!r}"
                await asyncio.sleep(0.05)
            assert name in str(caught.value)
            assert not curtain.connected
            os.unlink(link)
        emulator.reappear()
        await _connected(curtain)
        assert (await curtain.read()).mask == 0b111


async def test_foreign_curtain_with_other_beams_is_refused(tmp_path: Path) -> None:
    """A device behind the link that streams valid frames of another beam count after a
    reconnect is refused with ForeignDevice naming both counts."""
    async with _vanished(tmp_path) as (curtain, _, link):
        with _foreign_pty() as (master, name):
            _point(link, name)
            refused = None
            deadline = time.monotonic() + 3.0
            seq = 0
            while refused is None and time.monotonic() < deadline:
                with contextlib.suppress(BlockingIOError, OSError):
                    os.write(master, encode_scan(seq, seq, 32, 0b11))
                seq += 1
                try:
                    await curtain.read(timeout=0.05)
                except ForeignDevice as exc:
                    refused = exc
                except (CurtainError, TimeoutError):
                    pass
                await asyncio.sleep(0.01)  # let the reconnect loop run
            assert refused is not None, "a 32-beam device was accepted"
            assert "32" in str(refused) and "16" in str(refused)
