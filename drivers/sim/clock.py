"""One injectable clock for the station simulator: real, scaled or manual time.

Everything simulated runs on *simulated seconds*. A clock says what simulated time it
is now and lets a coroutine sleep for a simulated duration:

* :class:`ScaledClock` follows the wall clock, ``scale`` simulated seconds per wall
  second (``scale=1`` is real time; ``scale=20`` runs a station cycle 20 times faster).
* :class:`ManualClock` only moves when a test calls :meth:`ManualClock.advance`; it makes
  simulator tests deterministic and independent of the machine's load.

The simulator's async loop (``StationSimulator.run``) sleeps on its clock, so the same
loop serves the daemon (real or scaled time) and deterministic tests (manual time).
"""

from __future__ import annotations

import asyncio
import heapq
import math
import threading
import time
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "ManualClock", "ScaledClock"]


@runtime_checkable
class Clock(Protocol):
    """Simulated time source."""

    @property
    def scale(self) -> float:
        """Simulated seconds per wall second (``math.inf`` for a manual clock)."""
        ...

    def now(self) -> float:
        """Current simulated time, seconds."""
        ...

    async def sleep(self, dt_s: float) -> None:
        """Sleep ``dt_s`` simulated seconds."""
        ...


class ScaledClock:
    """Wall-clock time scaled by ``scale`` (1 = real time), starting at 0.

    Parameters
    ----------
    scale : float
        Simulated seconds per wall second, > 0 and finite.
    """

    __slots__ = ("_scale", "_t0")

    def __init__(self, scale: float = 1.0) -> None:
        if not isinstance(scale, int | float) or not math.isfinite(scale) or scale <= 0:
            raise ValueError(f"scale: expected a finite number > 0, got {scale!r}")
        self._scale = float(scale)
        self._t0 = time.perf_counter()

    @property
    def scale(self) -> float:
        return self._scale

    def now(self) -> float:
        return (time.perf_counter() - self._t0) * self._scale

    async def sleep(self, dt_s: float) -> None:
        await asyncio.sleep(max(0.0, dt_s) / self._scale)

    def __repr__(self) -> str:
        return f"ScaledClock(scale={self._scale:g})"


class ManualClock:
    """A clock that moves only when told to: ``advance(dt_s)``.

    Coroutines sleeping on it wake (on their own event loop) once the clock has been
    advanced past their deadline. ``advance`` may be called from any thread.
    """

    __slots__ = ("_lock", "_seq", "_t", "_waiters")

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = float(start_s)
        self._lock = threading.Lock()
        self._seq = 0
        # (deadline, seq, loop, future)
        self._waiters: list[
            tuple[float, int, asyncio.AbstractEventLoop, asyncio.Future[None]]
        ] = []

    @property
    def scale(self) -> float:
        return math.inf

    def now(self) -> float:
        return self._t

    def advance(self, dt_s: float) -> float:
        """Move the clock forward by ``dt_s`` >= 0 simulated seconds; return the new time."""
        if not math.isfinite(dt_s) or dt_s < 0:
            raise ValueError(f"dt_s: expected a finite number >= 0, got {dt_s!r}")
        due: list[tuple[asyncio.AbstractEventLoop, asyncio.Future[None]]] = []
        with self._lock:
            self._t += dt_s
            while self._waiters and self._waiters[0][0] <= self._t:
                _, _, loop, fut = heapq.heappop(self._waiters)
                due.append((loop, fut))
            now = self._t
        for loop, fut in due:
            if not loop.is_closed():
                loop.call_soon_threadsafe(_resolve, fut)
        return now

    async def sleep(self, dt_s: float) -> None:
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[None] = loop.create_future()
        with self._lock:
            deadline = self._t + max(0.0, dt_s)
            if deadline <= self._t:
                fut.set_result(None)
            else:
                self._seq += 1
                heapq.heappush(self._waiters, (deadline, self._seq, loop, fut))
        await fut

    def __repr__(self) -> str:
        return f"ManualClock(now={self._t:g})"


def _resolve(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)
