"""The LED light curtain: which beams the resting part blocks.

:class:`LightCurtain` is the interface every curtain backend implements; its public
:meth:`LightCurtain.read` is a template method: the base class enforces the deadline and
checks that the mask is plausible, backends implement ``_read``.

Beam ``k`` is bit ``k`` of the mask; beam 0 is the one nearest the fence. A part
resting against the fence blocks a run of beams starting at beam 0 (see
:mod:`planning.orienting.sensor`), so the reading the planners use is :attr:`CurtainReading.count`.
A gap inside the blocked beams (or, with ``require_from_first``, a run that does not
start at beam 0) cannot be the shadow of a part on the fence: :meth:`LightCurtain.read`
raises :class:`~drivers.errors.ImplausibleMask` carrying the reading, and the
caller decides whether to read again.

Backends (see :mod:`drivers.registry`): ``serial`` (:mod:`drivers.curtain.serial_link`)
and ``sim`` (:mod:`drivers.simdev`).
"""

from __future__ import annotations

import abc
import logging
import math
from dataclasses import dataclass
from typing import ClassVar

from drivers.curtain.protocol import MAX_BEAMS
from drivers.device import Device
from drivers.errors import ImplausibleMask

__all__ = ["CurtainConfig", "CurtainReading", "LightCurtain", "mask_gaps"]

logger = logging.getLogger(__name__)


def mask_gaps(mask: int) -> list[tuple[int, int]]:
    """Runs of clear beams strictly between blocked beams.

    Parameters
    ----------
    mask : int
        Blocked-beam bit mask, bit k = beam k.

    Returns
    -------
    list of (first, last)
        Inclusive beam ranges of each interior gap, lowest first.
    """
    gaps: list[tuple[int, int]] = []
    if mask <= 0:
        return gaps
    low = (mask & -mask).bit_length() - 1
    high = mask.bit_length() - 1
    start: int | None = None
    for k in range(low, high + 1):
        if not (mask >> k) & 1:
            if start is None:
                start = k
        elif start is not None:
            gaps.append((start, k - 1))
            start = None
    return gaps


@dataclass(frozen=True, slots=True)
class CurtainReading:
    """One scan of the curtain.

    Attributes
    ----------
    mask : int
        Blocked-beam bit mask, bit k = beam k (beam 0 nearest the fence).
    beams : int
        Number of beams.
    seq : int
        Scan sequence number from the device, 0..65535, wrapping.
    timestamp_s : float
        ``time.monotonic()`` when the scan arrived, seconds.
    """

    mask: int
    beams: int
    seq: int
    timestamp_s: float

    @property
    def blocked(self) -> tuple[int, ...]:
        """Indices of the blocked beams, ascending."""
        return tuple(k for k in range(self.beams) if (self.mask >> k) & 1)

    @property
    def count(self) -> int:
        """Number of blocked beams (the planners' curtain reading)."""
        return int(self.mask).bit_count()

    @property
    def contiguous(self) -> bool:
        """True when the blocked beams have no gap."""
        return not mask_gaps(self.mask)


@dataclass(frozen=True, slots=True)
class CurtainConfig:
    """Settings every curtain backend shares.

    Attributes
    ----------
    name : str
        Device name used in logs and error messages.
    beams : int
        Number of beams, 1..4096.
    max_gap_beams : int
        Longest tolerated run of clear beams inside the blocked ones (0: none).
    require_from_first : bool
        Also call a mask implausible when beam 0 is clear but others are blocked.
    default_timeout_s : float
        Deadline of calls made without ``timeout``, seconds.
    """

    name: str = "curtain"
    beams: int = 32
    max_gap_beams: int = 0
    require_from_first: bool = True
    default_timeout_s: float = 0.5

    def __post_init__(self) -> None:
        if isinstance(self.beams, bool) or not isinstance(self.beams, int) or not (
            1 <= self.beams <= MAX_BEAMS
        ):
            raise ValueError(
                f"curtain config 'beams': expected an integer in 1..{MAX_BEAMS}, "
                f"got {self.beams!r}"
            )
        if (isinstance(self.max_gap_beams, bool) or not isinstance(self.max_gap_beams, int)
                or self.max_gap_beams < 0):
            raise ValueError(
                f"curtain config 'max_gap_beams': expected an integer >= 0, "
                f"got {self.max_gap_beams!r}"
            )
        t = self.default_timeout_s
        if not isinstance(t, int | float) or not math.isfinite(t) or t <= 0:
            raise ValueError(f"curtain config 'default_timeout_s': expected > 0, got {t!r}")


class LightCurtain(Device):
    """An LED light curtain (async context manager).

    Parameters
    ----------
    config : CurtainConfig
        The backend's configuration (a subclass of :class:`CurtainConfig`).
    """

    kind: ClassVar[str] = "curtain"
    config_type: ClassVar[type[CurtainConfig]]
    config: CurtainConfig

    async def read(self, *, timeout: float | None = None) -> CurtainReading:
        """The next scan that arrives after the call, checked for plausibility.

        Parameters
        ----------
        timeout : float, optional
            Deadline, seconds (``None``: ``config.default_timeout_s``).

        Raises
        ------
        DriverTimeout
            No scan arrived in time.
        ImplausibleMask
            The scan's blocked beams have a gap (the reading is attached).
        FrameError, PortLost
            From the ``serial`` backend: corrupted frames, vanished port.
        """
        reading = await self._call("read()", self._read, timeout)
        self._check_plausible(reading)
        return reading

    def _check_plausible(self, reading: CurtainReading) -> None:
        cfg = self.config
        if reading.mask >> cfg.beams:
            raise ImplausibleMask(
                f"curtain {cfg.name!r}: mask 0x{reading.mask:X} (seq {reading.seq}) has "
                f"bits above beam {cfg.beams - 1}",
                reading,
            )
        bad = [g for g in mask_gaps(reading.mask) if g[1] - g[0] + 1 > cfg.max_gap_beams]
        if bad:
            first, last = bad[0]
            raise ImplausibleMask(
                f"curtain {cfg.name!r}: mask 0x{reading.mask:X} (seq {reading.seq}) has a gap "
                f"at beams {first}..{last} inside the blocked beams "
                f"(at most {cfg.max_gap_beams} tolerated)",
                reading,
            )
        if cfg.require_from_first and reading.mask and not reading.mask & 1:
            low = (reading.mask & -reading.mask).bit_length() - 1
            if low > cfg.max_gap_beams:
                raise ImplausibleMask(
                    f"curtain {cfg.name!r}: mask 0x{reading.mask:X} (seq {reading.seq}) is "
                    f"blocked from beam {low} but beam 0 (at the fence) is clear",
                    reading,
                )

    @abc.abstractmethod
    async def _open(self) -> None:
        """Connect and wait until the device streams scans."""

    @abc.abstractmethod
    async def _close(self) -> None:
        """Disconnect; must not raise and must be safe after a failed ``_open``."""

    @abc.abstractmethod
    async def _read(self) -> CurtainReading:
        """Wait for the next scan after the call."""
