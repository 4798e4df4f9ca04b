"""Firmware emulator of the LED curtain, speaking :mod:`drivers.curtain.protocol` on a pty.

The emulator owns a pseudo-terminal pair (:func:`os.openpty`): it writes SCAN frames
to the master side every ``frame_interval_s`` from a thread, sampling a
:class:`~drivers.world.CurtainPlant`; the host opens the slave side like any serial
port. Because a pty's slave name changes when it is recreated (and its old number
may be handed to another process's terminal), the host never opens the slave by
number: the emulator keeps a symlink pointing at the current slave, the way udev
keeps ``/dev/serial/by-id/...`` for a USB adapter that is unplugged and plugged back.
The link is ``link_path``, or (``None``) ``curtain`` in a private directory the
emulator creates (mode 0700) and removes on close.

Fault injection (everything reaches the host only through the pty):

- :meth:`CurtainEmulator.corrupt_next`: the next frames go out with a wrong CRC;
- :meth:`CurtainEmulator.send_garbage`: raw bytes between frames;
- :meth:`CurtainEmulator.implausible_next`: the next scans report a mask with a gap;
- :meth:`CurtainEmulator.vanish` / :meth:`CurtainEmulator.reappear`: the port
  disappears (pty closed, symlink removed) and comes back under the same link;
- :meth:`CurtainEmulator.pause` / :meth:`CurtainEmulator.resume`: firmware stops
  streaming (the host sees silence).
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import tempfile
import threading
import time
import tty
from dataclasses import dataclass

from drivers.curtain.protocol import encode_scan
from drivers.emulator import Emulator
from drivers.world import CurtainPlant, check_plant

__all__ = ["CurtainEmulator", "CurtainEmulatorConfig"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class CurtainEmulatorConfig:
    """Settings of the emulated curtain firmware.

    Attributes
    ----------
    link_path : str or None
        Symlink kept pointing at the current pty slave (``None``: a link in a private
        directory of the emulator's own; :attr:`CurtainEmulator.port` names it).
    frame_interval_s : float
        Scan period, seconds.
    """

    link_path: str | None = None
    frame_interval_s: float = 0.005

    def __post_init__(self) -> None:
        if not self.frame_interval_s > 0:
            raise ValueError(
                f"curtain emulator 'frame_interval_s': expected > 0, got {self.frame_interval_s}"
            )


class CurtainEmulator(Emulator):
    """The curtain's firmware on a pty pair, backed by a plant.

    Parameters
    ----------
    config : CurtainEmulatorConfig
        Link path and scan rate.
    plant : CurtainPlant
        Source of the blocked-beam mask.
    """

    def __init__(self, config: CurtainEmulatorConfig, plant: CurtainPlant) -> None:
        check_plant(plant, CurtainPlant)
        super().__init__()
        self.config = config
        self._plant = plant
        self._lock = threading.Lock()
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_name: str | None = None
        self._private_dir: str | None = None  # owned when link_path is None
        self._link: str | None = config.link_path
        self._seq = 0
        self._t0 = time.monotonic()
        self._corrupt = 0
        self._implausible = 0
        self._implausible_mask: int | None = None
        self._garbage = bytearray()
        self._paused = False
        self.frames_sent = 0
        self.frames_dropped = 0

    # -- lifecycle (start / close / context manager: drivers.emulator.Emulator) ---------

    def _thread_name(self) -> str:
        return "curtain-emulator"

    def _attach(self) -> None:
        """Create the pty and its link; streaming starts with the thread."""
        if self.config.link_path is None and self._private_dir is None:
            self._private_dir = tempfile.mkdtemp(prefix="celld-curtain-")  # mode 0700
            self._link = os.path.join(self._private_dir, "curtain")
        self._open_pty()

    def _detach(self) -> None:
        """Remove the pty and link (and the private directory)."""
        with self._lock:
            self._close_pty()
        private, self._private_dir = self._private_dir, None
        if private is not None:
            shutil.rmtree(private, ignore_errors=True)
            self._link = None

    @property
    def port(self) -> str:
        """Path the host should open: the link (stable across vanish / reappear)."""
        if self._link is None:
            raise RuntimeError("curtain emulator is not started")
        return self._link

    # -- fault injection ---------------------------------------------------------------

    def corrupt_next(self, count: int = 1) -> None:
        """Send the next ``count`` frames with a wrong CRC."""
        with self._lock:
            self._corrupt += count

    def send_garbage(self, data: bytes) -> None:
        """Write ``data`` raw between two frames."""
        with self._lock:
            self._garbage += data

    def implausible_next(self, count: int = 1, mask: int | None = None) -> None:
        """Report a mask with a gap (default: beams 0-1 and 4-5 blocked) ``count`` times."""
        with self._lock:
            self._implausible += count
            self._implausible_mask = mask

    def vanish(self) -> None:
        """The port disappears: pty closed (the host reads EIO), link removed."""
        with self._lock:
            self._close_pty()

    def reappear(self) -> None:
        """The port comes back (a new pty behind the same link)."""
        with self._lock:
            if self._master is None:
                self._open_pty()

    def pause(self) -> None:
        """Stop streaming scans (the port stays)."""
        with self._lock:
            self._paused = True

    def resume(self) -> None:
        """Stream scans again."""
        with self._lock:
            self._paused = False

    # -- internals ---------------------------------------------------------------------

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no CR/LF translation: a binary line
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self._slave_name = os.ttyname(slave)
        link = self._link
        if link is not None:
            tmp = f"{link}.{os.getpid()}.tmp"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(self._slave_name, tmp)
            os.replace(tmp, link)
        logger.info("curtain emulator on %s (link %s)", self._slave_name, link)

    def _close_pty(self) -> None:
        link = self._link
        if link is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(link)
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None
        self._slave_name = None

    def _next_frame(self) -> bytes:
        beams = self._plant.beams
        mask = int(self._plant.curtain_mask())
        if self._implausible:
            self._implausible -= 1
            mask = self._implausible_mask if self._implausible_mask is not None else 0b110011
            mask &= (1 << beams) - 1
        tick_ms = int((time.monotonic() - self._t0) * 1000)
        frame = bytearray(encode_scan(self._seq, tick_ms, beams, mask))
        self._seq = (self._seq + 1) & 0xFFFF
        if self._corrupt:
            self._corrupt -= 1
            frame[-1] ^= 0x5A
        out = bytes(self._garbage) + bytes(frame)
        self._garbage.clear()
        return out

    def _run(self) -> None:
        interval = self.config.frame_interval_s
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += interval
            delay = next_t - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                break
            if delay < -interval:  # fell behind (loaded machine): do not burst
                next_t = time.monotonic()
            with self._lock:
                if self._master is None or self._paused:
                    continue
                data = self._next_frame()
                try:
                    os.write(self._master, data)
                    self.frames_sent += 1
                except BlockingIOError:
                    self.frames_dropped += 1  # nobody reads: drop, like a UART FIFO
                except OSError as exc:
                    logger.warning("curtain emulator: write failed: %s", exc)
