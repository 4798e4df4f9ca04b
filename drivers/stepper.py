"""The one threaded stepper: any :class:`~drivers.world.World` on its own thread.

``start_stepper(world, tick_wall_s=...)`` wakes every ``tick_wall_s`` wall seconds and
lets the world catch up with its (real or scaled) clock with ``world.step_to``. The
returned :class:`Stepper` stops the thread when called and counts the CPU seconds the
thread used (benchmarks subtract them from the daemon's cost).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Protocol

from drivers.sim.clock import Clock, ManualClock

__all__ = ["Stepper", "start_stepper"]

log = logging.getLogger(__name__)


class _Steppable(Protocol):
    @property
    def clock(self) -> Clock: ...

    def step_to(self, t_s: float) -> int: ...


class Stepper:
    """A running stepping thread; call it (or :meth:`stop`) to stop and join it.

    Attributes
    ----------
    cpu_s : float
        CPU seconds the stepping thread has used so far.
    """

    def __init__(self, world: _Steppable, *, tick_wall_s: float,
                 name: str = "world-stepper") -> None:
        if isinstance(world.clock, ManualClock):
            raise RuntimeError("a stepper needs a real or scaled clock (this world runs on "
                               "a ManualClock: use advance())")
        if not (math.isfinite(tick_wall_s) and tick_wall_s > 0):
            raise ValueError(f"tick_wall_s: expected a number > 0, got {tick_wall_s!r}")
        self.cpu_s = 0.0
        self._world = world
        self._tick = float(tick_wall_s)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        log.info("stepping %r on a thread (every %.4f s wall, clock %r)",
                 world, self._tick, world.clock)
        self._thread.start()

    def _loop(self) -> None:
        w = self._world
        while not self._stop.wait(self._tick):
            t0 = time.thread_time()
            w.step_to(w.clock.now())
            self.cpu_s += time.thread_time() - t0

    def stop(self) -> None:
        """Stop stepping and wait for the thread (idempotent)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join()

    def __call__(self) -> None:
        self.stop()


def start_stepper(world: _Steppable, *, tick_wall_s: float,
                  name: str = "world-stepper") -> Stepper:
    """Step ``world`` on a daemon thread following its clock; return the stopper."""
    return Stepper(world, tick_wall_s=tick_wall_s, name=name)
