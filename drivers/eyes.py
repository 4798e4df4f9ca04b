"""Simulated photo-eyes at the fence stops: the plant behind the drive's digital inputs.

A station with stop sensors (``[stop_sensors]``) has a photo-eye in each fence stop,
wired to a digital input of the fence drive (CiA 402 object 0x60FD, the bits of
:class:`drivers.fence.StopSensors`). In simulation :class:`StopEyes` is that wiring: it
wraps a :class:`~drivers.world.World` as the fence drive's plant (the joint is the
world's, delegated unchanged) and adds :meth:`StopEyes.digital_inputs`, the 0x60FD word
the drive reports, so the ``canopen`` drive emulator
(:class:`drivers.cia402.emulator.Cia402Emulator`) sends it in its TPDO and the ``sim``
fence backend (:class:`drivers.simdev.SimFenceAxis`) reads it directly. Both read the
same eyes, so both backends see the same physics and the same faults.

When an eye sees the part is :func:`drivers.world.stop_eye_sees` (written once, over
any World: the kinematic simulator and the MuJoCo twin alike).

Fault injection (``sim/fault``: ``dead_eye``, ``dead_eye_once``): :meth:`StopEyes.kill`
(an eye that never fires: a cut cable, a dirty lens) and :meth:`StopEyes.miss_next`
(an eye that misses the next part reaching it and works again once that part has left
its range).

Thread-safe: the drive emulator's control loop and the event loop may read it at once.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, get_args

from drivers.world import Stop, World, check_plant, stop_eye_sees

if TYPE_CHECKING:
    from drivers.fence import StopSensors

__all__ = ["StopEyes"]

_SIDES: tuple[Stop, ...] = get_args(Stop)


class StopEyes:
    """The fence of a simulated world with a photo-eye at each stop.

    Implements :class:`~drivers.world.FencePlant` (the world's joint) and
    :class:`~drivers.world.InputPlant` (the eyes on the drive's inputs).

    Parameters
    ----------
    world : World
        The simulated station.
    sensors : StopSensors
        Which 0x60FD bit each eye is wired to.
    range_mm : float
        Detection distance of the eyes, mm (``[sim] stop_sensor_range_mm``).
    """

    def __init__(self, world: World, sensors: StopSensors, *, range_mm: float) -> None:
        check_plant(world, World)
        if not range_mm >= 0.0:
            raise ValueError(f"range_mm: expected >= 0 mm, got {range_mm!r}")
        self.world = world
        self.sensors = sensors
        self.range_mm = float(range_mm)
        self._lock = threading.Lock()
        #: side -> ((world time, part uid), seen): the world changes only when it steps
        #: or a part comes or goes, while the drive emulator reads the eyes every tick
        #: (2 ms); the twin's geometry costs ~0.4 ms a read.
        self._cache: dict[Stop, tuple[tuple[float, int | None], bool]] = {}
        self._dead: set[Stop] = set()
        #: side -> whether the part it is to miss has come within range yet
        self._missing: dict[Stop, bool] = {}

    # -- the joint: the world's --------------------------------------------------------

    def fence_angle_deg(self) -> float:
        return self.world.fence_angle_deg()

    def fence_moving(self) -> bool:
        return self.world.fence_moving()

    def command_fence(self, target_deg: float, velocity_dps: float) -> None:
        self.world.command_fence(target_deg, velocity_dps)

    def halt_fence(self) -> None:
        self.world.halt_fence()

    # -- the eyes ----------------------------------------------------------------------

    def _physics(self, side: Stop) -> bool:
        """:func:`~drivers.world.stop_eye_sees` of the world's current state."""
        key = (self.world.time_s, self.world.part_uid())
        with self._lock:
            cached = self._cache.get(side)
        if cached is not None and cached[0] == key:
            return cached[1]
        seen = stop_eye_sees(self.world, side, self.range_mm)
        with self._lock:
            self._cache[side] = (key, seen)
        return seen

    def sees(self, side: Stop) -> bool:
        """What the eye at ``side`` reports now (the physics, then any injected fault)."""
        seen = self._physics(side)
        with self._lock:
            if side in self._dead:
                return False
            if side in self._missing:
                if seen:
                    self._missing[side] = True  # the part it misses is there
                    return False
                if self._missing[side]:  # that part has left: the eye works again
                    del self._missing[side]
            return seen

    def digital_inputs(self) -> int:
        """The drive's digital inputs (CiA 402 0x60FD): the eyes' bits, others clear."""
        return self.sensors.word(left=self.sees("left"), right=self.sees("right"))

    # -- fault injection ---------------------------------------------------------------

    def kill(self, side: Stop | None = None) -> None:
        """The eye at ``side`` (None: both) never fires again until :meth:`revive`."""
        with self._lock:
            self._dead.update(_SIDES if side is None else (_check(side),))

    def miss_next(self, side: Stop | None = None) -> None:
        """The eye at ``side`` (None: both) misses the next part that reaches it; it
        works again once that part has left its range."""
        with self._lock:
            for s in _SIDES if side is None else (_check(side),):
                self._missing[s] = False

    def revive(self) -> None:
        """Both eyes work again."""
        with self._lock:
            self._dead.clear()
            self._missing.clear()


def _check(side: Stop) -> Stop:
    if side not in _SIDES:
        raise ValueError(f"side: expected 'left' or 'right', got {side!r}")
    return side
