"""A station of scripted devices for the runner's tests: no simulator, no wall-clock waits.

The fence, curtain and belt implement the drivers' interfaces (:class:`FenceAxis`,
:class:`LightCurtain`, :class:`BeltDrive`: only the backend hooks are written here, the
base classes' checks and deadlines run as on a cell) around one :class:`ScriptedWorld`
the test drives:

* a part arrives when the station waits and the test has queued one
  (:meth:`ScriptedWorld.queue`); its readings are scripted per push: ``[13, 15]``
  shows 13 beams until the fence comes back to 0 after a push, then 15; ``None`` is
  a part the curtain does not see (gone); :data:`TURNING` a part that never comes to
  rest (another reading at every scan); it leaves when the fence is sent to +-90 deg;
* every device call and every clock sleep passes one checkpoint, where a test can
  hold the runner in a phase (:meth:`ScriptedWorld.hold_in`) and make calls fail
  (:meth:`ScriptedWorld.fail`, :meth:`ScriptedWorld.break_`);
* :class:`InstantClock` is the station clock: ``sleep`` advances station time at once.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from celld.cache import PlanCache
from celld.config import StationFile
from celld.devices import StationDevices
from celld.machine import EventType, Phase, StationState, Transition
from celld.station import StationRunner
from celld.telemetry import NullTelemetry
from drivers.belt import BeltConfig, BeltDrive, BeltStatus
from drivers.curtain import CurtainConfig, CurtainReading, LightCurtain
from drivers.errors import DriverTimeout
from drivers.fence import AxisState, FenceAxis, FenceAxisConfig, FenceStatus

__all__ = [
    "TURNING",
    "InstantClock",
    "Recorder",
    "Rig",
    "ScriptedBelt",
    "ScriptedCurtain",
    "ScriptedFence",
    "ScriptedWorld",
    "Timed",
    "TracingRunner",
]


#: A scripted reading: the part keeps turning, its reading changes at every scan.
TURNING = -1


@dataclass(frozen=True, slots=True)
class Timed:
    """A scripted reading that changes with station time: ``steps`` are (seconds since
    the part arrived, reading) pairs, each reading shown from its time on (a part that
    turns slowly, pausing at readings on its way to rest)."""

    steps: tuple[tuple[float, int], ...]

    def at(self, t_s: float) -> int:
        shown = self.steps[0][1]
        for since, reading in self.steps:
            if t_s >= since:
                shown = reading
        return shown


class InstantClock:
    """Station time that advances by exactly what the runner sleeps, at once."""

    def __init__(self, world: ScriptedWorld) -> None:
        self.world = world
        self.t_s = 0.0
        world.clock = self

    @property
    def scale(self) -> float:
        return math.inf

    def now(self) -> float:
        return self.t_s

    async def sleep(self, dt_s: float) -> None:
        await self.world.checkpoint("clock.sleep")
        self.t_s += max(0.0, dt_s)


class ScriptedWorld:
    """The part at the fence, the fence angle, and the checkpoint of every call."""

    def __init__(self, phase: Callable[[], Phase]) -> None:
        self.phase = phase
        self.arrivals: deque[list[int | Timed | None]] = deque()
        self.part: list[int | Timed | None] | None = None
        self.clock: InstantClock | None = None
        self.arrived_s = 0.0
        self.pushes = 0
        self.scans = 0
        self.fence_deg = 0.0
        self.calls: list[tuple[str, Phase]] = []
        self._failures: list[tuple[str, Phase | None, BaseException]] = []
        self._broken: dict[str, BaseException] = {}
        self._hold: Phase | None = None
        self._held = asyncio.Event()
        self._release = asyncio.Event()

    # -- what the test scripts ------------------------------------------------------

    def queue(self, *readings: int | Timed | None) -> None:
        """A part that arrives when the station next waits, with these readings."""
        self.arrivals.append(list(readings))

    def fail(self, call: str, exc: BaseException, *, phase: Phase | None = None) -> None:
        """The next ``call`` (in ``phase``, if given) raises ``exc``, once."""
        self._failures.append((call, phase, exc))

    def break_(self, call: str, exc: BaseException) -> None:
        """Every ``call`` raises ``exc`` until :meth:`heal`."""
        self._broken[call] = exc

    def heal(self) -> None:
        self._broken.clear()
        self._failures.clear()

    def hold_in(self, phase: Phase) -> None:
        """Hold the runner at its first call in ``phase`` (see :meth:`held`)."""
        self._hold = phase
        self._held.clear()
        self._release.clear()

    async def held(self, timeout: float = 10.0) -> None:
        """Until the runner is held (wall seconds; nothing in the station waits)."""
        async with asyncio.timeout(timeout):
            await self._held.wait()

    def release(self) -> None:
        self._hold = None
        self._release.set()

    # -- what the devices see -------------------------------------------------------

    async def checkpoint(self, call: str) -> None:
        phase = self.phase()
        self.calls.append((call, phase))
        if self._hold is not None and phase is self._hold:
            self._hold = None
            self._held.set()
            await self._release.wait()
        phase = self.phase()
        if call in self._broken:
            raise self._broken[call]
        for k, (name, when, exc) in enumerate(self._failures):
            if name == call and (when is None or when is phase):
                del self._failures[k]
                raise exc
        await asyncio.sleep(0)

    def mask(self) -> int:
        now = 0.0 if self.clock is None else self.clock.t_s
        if self.part is None and self.arrivals and self.phase() is Phase.WAITING:
            self.part, self.pushes, self.arrived_s = self.arrivals.popleft(), 0, now
        if self.part is None:
            return 0
        reading = self.part[min(self.pushes, len(self.part) - 1)]
        if isinstance(reading, Timed):
            reading = reading.at(now - self.arrived_s)
        if reading == TURNING:
            self.scans += 1
            reading = 10 + self.scans % 7
        return 0 if reading is None else (1 << reading) - 1

    def fence_moved(self, angle_deg: float) -> None:
        before, self.fence_deg = self.fence_deg, angle_deg
        if self.part is None:
            return
        if abs(angle_deg) == 90.0:
            self.part = None  # swung off the belt to a side (eject or reject)
        elif angle_deg == 0.0 and abs(before) > 1.0:
            self.pushes += 1


class ScriptedFence(FenceAxis):
    """A fence that is wherever it was last told to go (no dynamics)."""

    backend = "scripted"

    def __init__(self, world: ScriptedWorld) -> None:
        super().__init__(FenceAxisConfig(min_deg=-180.0, max_deg=180.0,
                                         max_velocity_dps=1000.0))
        self.world = world
        self.axis = AxisState.SWITCH_ON_DISABLED

    async def _open(self) -> None:
        return None

    async def _close(self) -> None:
        return None

    async def _enable(self) -> None:
        await self.world.checkpoint("fence.enable")
        self.axis = AxisState.OPERATION_ENABLED

    async def _disable(self) -> None:
        await self.world.checkpoint("fence.disable")
        self.axis = AxisState.SWITCH_ON_DISABLED

    async def _home(self) -> None:
        await self.world.checkpoint("fence.home")
        self.world.fence_moved(0.0)

    async def _move_to(self, angle_deg: float, velocity_dps: float) -> None:
        await self.world.checkpoint("fence.move_to")
        self.world.fence_moved(angle_deg)

    async def _halt(self) -> None:
        return None

    async def _quick_stop(self) -> None:
        await self.world.checkpoint("fence.quick_stop")
        self.axis = AxisState.QUICK_STOP_ACTIVE

    async def _fault_reset(self) -> None:
        await self.world.checkpoint("fence.fault_reset")
        self.axis = AxisState.SWITCH_ON_DISABLED

    async def _position_deg(self) -> float:
        await self.world.checkpoint("fence.position_deg")
        return self.world.fence_deg

    async def _status(self) -> FenceStatus:
        await self.world.checkpoint("fence.status")
        return FenceStatus(self.axis, self.world.fence_deg, self.homed, False, None,
                           time.monotonic())


class ScriptedCurtain(LightCurtain):
    """A curtain that shows the scripted part: beams 0..reading-1 blocked."""

    backend = "scripted"

    def __init__(self, world: ScriptedWorld, beams: int) -> None:
        super().__init__(CurtainConfig(beams=beams))
        self.world = world
        self.seq = 0

    async def _open(self) -> None:
        return None

    async def _close(self) -> None:
        return None

    async def _read(self) -> CurtainReading:
        await self.world.checkpoint("curtain.read")
        self.seq = (self.seq + 1) & 0xFFFF
        return CurtainReading(self.world.mask(), self.config.beams, self.seq, time.monotonic())


class ScriptedBelt(BeltDrive):
    """A belt at its set speed at once."""

    backend = "scripted"

    def __init__(self, world: ScriptedWorld, speed_mm_s: float) -> None:
        super().__init__(BeltConfig(speed_mm_s=speed_mm_s))
        self.world = world
        self.running = False

    async def _open(self) -> None:
        return None

    async def _close(self) -> None:
        return None

    async def _start(self, speed_mm_s: float) -> None:
        await self.world.checkpoint("belt.start")
        self.running = True

    async def _stop(self) -> None:
        await self.world.checkpoint("belt.stop")
        self.running = False

    async def _status(self) -> BeltStatus:
        await self.world.checkpoint("belt.status")
        speed = self._set_speed_mm_s if self.running else 0.0
        return BeltStatus(self.running, self._set_speed_mm_s, speed, time.monotonic())


class Recorder(NullTelemetry):
    """A telemetry sink that keeps every document (a scripted fake, not a mock)."""

    def __init__(self) -> None:
        self.states: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.sensors: list[dict[str, Any]] = []
        self.alarms: list[dict[str, Any]] = []

    def state(self, station: str, doc: Mapping[str, Any]) -> None:
        self.states.append(dict(doc))

    def alarm(self, station: str, doc: Mapping[str, Any]) -> None:
        self.alarms.append(dict(doc))

    def event(self, station: str, doc: Mapping[str, Any]) -> None:
        self.events.append(dict(doc))

    def sensor(self, station: str, doc: Mapping[str, Any]) -> None:
        self.sensors.append(dict(doc))


class TracingRunner(StationRunner):
    """A runner that also keeps every table entry the machine fired (in ``trace``)."""

    trace: list[Transition]

    def feed(self, etype: EventType, **kw: Any) -> StationState:
        after = super().feed(etype, **kw)
        self.trace.extend(after.transitions)
        return after


Step = tuple[Phase, EventType, Phase]


class Rig:
    """A :class:`StationRunner` on scripted devices.

    Parameters
    ----------
    sf : StationFile
        The station (its ``[sim]`` table is not used: the devices are scripted).
    reload_sf : StationFile
        The same station with another library (``library_changed``).
    cache_dir, state_dir : Path
    """

    def __init__(self, sf: StationFile, reload_sf: StationFile, cache_dir: Path,
                 state_dir: Path) -> None:
        self.reload_sf = reload_sf
        self.recorder = Recorder()
        self.wall_waits: list[float] = []
        self.world = ScriptedWorld(lambda: self.runner.state.phase)
        self.clock = InstantClock(self.world)
        self._dirs = (cache_dir, state_dir)
        self.runner = self._runner(sf)
        self.not_executable: set[str] = set()  # part types prepare_plan refuses
        self._mark = 0

    def _runner(self, sf: StationFile) -> TracingRunner:
        cache_dir, state_dir = self._dirs
        runner = TracingRunner(sf, PlanCache(cache_dir), state_dir=state_dir, cell="c1",
                               telemetry=[self.recorder], device_opener=self._open,
                               wall_sleep=self._wall_sleep)
        runner.trace = []
        return runner

    async def restart(self) -> None:
        """A new runner on the same state directory, as after the daemon died (the old
        one is dropped without a shutdown); its plans are prepared, its devices open."""
        self.runner = self._runner(self.runner.sf)
        self._mark = 0
        await self.start()

    async def _open(self, sf: StationFile, *, time_scale: float | None) -> StationDevices:
        w = self.world
        fence, curtain = ScriptedFence(w), ScriptedCurtain(w, sf.sensor.beams)
        belt = ScriptedBelt(w, sf.belt.speed_mm_s)
        for dev in (fence, curtain, belt):
            await dev.open()
        return StationDevices(fence=fence, curtain=curtain, belt=belt, clock=self.clock)

    async def _wall_sleep(self, wall_s: float) -> None:
        self.wall_waits.append(wall_s)
        await asyncio.sleep(0)

    async def start(self) -> Rig:
        await self.runner.prepare_plans()
        await self.runner.open()
        return self

    async def close(self) -> None:
        self.world.heal()
        self.world.release()
        await self.runner.shutdown()

    # -- driving -------------------------------------------------------------------------

    async def until(self, pred: Callable[[], bool], timeout: float = 10.0) -> None:
        """Wall seconds: only the event loop's turns pass, never station waits."""
        async with asyncio.timeout(timeout):
            while not pred():
                await asyncio.sleep(0.001)

    async def reach(self, phase: Phase, part: tuple[int | None, ...] | None = None) -> None:
        """Bring the runner into ``phase``; a phase with a job is held at its first call.

        ``part``: the readings of the part that arrives (default: one that leads to
        ``phase``: 13 then 15, a push then the goal; 15, the goal; 40, unexpected).
        """
        r, w = self.runner, self.world
        P = Phase
        if phase is P.STOPPED:
            return
        if phase is P.RESETTING:
            w.hold_in(phase)
            r.start_loop()
            await w.held()
            return
        r.start_loop()
        await self.until(lambda: r.state.phase is P.IDLE)
        if phase is P.IDLE:
            return
        if phase is P.STOPPING:
            w.hold_in(phase)
            await r.command("stop", {})
            await w.held()
            return
        if phase is P.FAULTED:  # a job that fails for good (a device error is retried)
            w.fail("curtain.read", RuntimeError("scripted: the curtain driver crashed"))
            await r.command("start", {})
            await self.until(lambda: r.state.phase is P.FAULTED)
            return
        if phase is P.HELD:
            w.hold_in(P.WAITING)
            await r.command("start", {})
            await w.held()
            await r.command("hold", {})
            await self.until(lambda: r.state.phase is P.HELD)
            return
        default = {P.EJECTING: (15,), P.REJECTING: (40,), P.WAITING: None}
        readings = part if part is not None else default.get(phase, (13, 15))
        if readings is not None:
            w.queue(*readings)
        if phase is P.RECOVERING:
            w.fail("fence.move_to", DriverTimeout("fence 'fence' move_to()", 1.0),
                   phase=P.ACTING)
        w.hold_in(phase)
        await r.command("start", {})
        await w.held()

    def mark(self) -> None:
        """What the runner fires from now on is what :meth:`fired` looks at."""
        self._mark = len(self.runner.trace)

    def fired(self) -> list[Step]:
        return [(t.previous_phase, t.event, t.phase) for t in self.runner.trace[self._mark:]]

    async def saw(self, expected: Sequence[Step], timeout: float = 10.0) -> None:
        """Until the runner has fired ``expected``, in a row, since :meth:`mark`."""
        n = len(expected)

        def found() -> bool:
            got = self.fired()
            return any(got[k:k + n] == list(expected) for k in range(len(got) - n + 1))

        try:
            await self.until(found, timeout)
        except TimeoutError:
            raise AssertionError(f"expected {expected} in {self.fired()}") from None

    def reload(self) -> None:
        """The station file re-read with another library (``celld/<cell>/cmd/reload``)."""
        self.runner.replace_station_file(self.reload_sf)
