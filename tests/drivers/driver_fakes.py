"""Scripted kinematic plants for the driver tests (fakes, not mocks).

They implement the :mod:`drivers.world` protocols with the simplest physics that can
still disagree with a wrong driver: the fence moves at the commanded velocity along a
straight line in time (computed from ``time.monotonic()`` under a lock, so it is
thread-safe and needs no stepping), the curtain returns whatever mask the test set,
and the belt reaches its set speed at once.
"""

from __future__ import annotations

import threading
import time

__all__ = ["KinematicBelt", "KinematicFence", "ScriptedCurtain"]


class KinematicFence:
    """A joint that moves at exactly the commanded speed toward its target.

    Parameters
    ----------
    angle_deg : float
        Initial joint angle, degrees.
    """

    def __init__(self, angle_deg: float = 0.0) -> None:
        self._lock = threading.Lock()
        self._start_deg = angle_deg
        self._target_deg = angle_deg
        self._velocity_dps = 0.0
        self._t0 = time.monotonic()
        self.commands: list[tuple[float, float]] = []
        self.halts = 0

    def _angle(self, now: float) -> float:
        span = self._target_deg - self._start_deg
        if self._velocity_dps <= 0 or span == 0:
            return self._target_deg
        travelled = self._velocity_dps * (now - self._t0)
        if travelled >= abs(span):
            return self._target_deg
        return self._start_deg + travelled * (1 if span > 0 else -1)

    def fence_angle_deg(self) -> float:
        with self._lock:
            return self._angle(time.monotonic())

    def fence_moving(self) -> bool:
        with self._lock:
            return self._angle(time.monotonic()) != self._target_deg

    def command_fence(self, target_deg: float, velocity_dps: float) -> None:
        if not velocity_dps > 0:
            raise ValueError(f"velocity must be > 0, got {velocity_dps}")
        with self._lock:
            now = time.monotonic()
            self._start_deg = self._angle(now)
            self._target_deg = float(target_deg)
            self._velocity_dps = float(velocity_dps)
            self._t0 = now
            self.commands.append((float(target_deg), float(velocity_dps)))

    def halt_fence(self) -> None:
        with self._lock:
            now = time.monotonic()
            here = self._angle(now)
            self._start_deg = self._target_deg = here
            self._t0 = now
            self.halts += 1


class ScriptedCurtain:
    """A curtain whose mask the test sets (``mask`` attribute)."""

    def __init__(self, beams: int = 32, mask: int = 0) -> None:
        self._beams = beams
        self._lock = threading.Lock()
        self._mask = mask

    @property
    def beams(self) -> int:
        return self._beams

    def set_mask(self, mask: int) -> None:
        with self._lock:
            self._mask = mask

    def curtain_mask(self) -> int:
        with self._lock:
            return self._mask


class KinematicBelt:
    """A belt that reaches its set speed at once."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.running = False
        self.set_speed_mm_s = 0.0

    def set_belt(self, running: bool, speed_mm_s: float | None = None) -> None:
        with self._lock:
            self.running = running
            if speed_mm_s is not None:
                self.set_speed_mm_s = float(speed_mm_s)

    def belt_speed_mm_s(self) -> float:
        with self._lock:
            return self.set_speed_mm_s if self.running else 0.0
