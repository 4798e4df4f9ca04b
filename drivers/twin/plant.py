"""The twin as a simulated station: :class:`TwinPlant` implements ``StationPlant``.

The simulated devices (the CiA 402 drive emulator on the virtual CAN bus, the curtain
firmware emulator on a pty, the ``sim`` backends) drive and read a plant only through
:class:`drivers.plant.StationPlant`; this one puts MuJoCo contact physics behind it,
so the daemon's end-to-end tests can include real contact (slower than the kinematic
simulator: keep those to a few cases).

It also offers the parts of :class:`drivers.sim.station.StationSimulator`'s surface
the daemon uses for simulated stations -- ``set_supply``, ``add_listener`` /
``remove_listener`` with the same :class:`~drivers.sim.station.SimEvent` kinds
(``arrived``, ``contact``, ``rested``, ``exited``), ``exits()``, ``start_thread()``,
``advance()`` on a manual clock -- so it can stand in for it.

One part at a time is in the station, as in the thesis's singulated feed: a part
arrives ``spawn_distance_mm`` upstream of the fence, at a random orientation and
position across the fence, ``supply_interval_s`` after the last one left; it leaves
when it has drifted entirely below the fence's zero line (``downstream``, e.g. after
the fence swung away for an eject) or off the side of the belt (``off_belt``).

Every public method is thread-safe (one re-entrant lock): the CAN emulator calls in
from python-can's notifier thread while the world steps on another.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Sequence

import numpy as np

from drivers.sim.clock import Clock, ManualClock
from drivers.sim.station import Exit, SimEvent
from drivers.sim.supply import Supply
from drivers.twin.primitives import CONTACT_MM
from drivers.twin.station import TwinStation
from drivers.twin.world import TwinWorld
from planning.mechanics import push as mechanics
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = ["TwinPlant"]

log = logging.getLogger(__name__)

_MAX_EVENTS = 10_000
_CHECK_EVERY = 20  # physics steps between bookkeeping checks (20 ms)


def _edge_at(part: Part, theta_deg: float, tol_deg: float = 2.0) -> tuple[int, int] | None:
    """The stable edge (vertex indices as given) of the resting orientation, if any."""
    pa = mechanics.push_align(part)
    d = np.abs((theta_deg - pa.theta_deg + 180.0) % 360.0 - 180.0)
    k = int(np.argmin(d))
    if d[k] > tol_deg:
        return None
    return part.hull_edges[int(pa.stable_hull_edge[k])]


class TwinPlant:
    """A feeder station simulated in MuJoCo; implements ``drivers.plant.StationPlant``.

    Parameters
    ----------
    station : TwinStation
    curtain : planning.orienting.sensor.Curtain
        Beam geometry: beam k at ``first_beam_mm + k * pitch_mm`` above the fence's zero
        line is blocked when the part's outline straddles it.
    clock : Clock, optional
        Default a fresh :class:`~drivers.sim.clock.ManualClock` (use :meth:`advance`).
    supply : Supply or Part, optional
    supply_interval_s : float
        Simulated seconds between one part leaving and the next arriving.
    spawn_distance_mm : float
        How far upstream of the fence parts arrive (their lowest point).
    seed : int
        Seeds orientations, positions and the twin's friction spread.
    tick_wall_s : float
        Wall period of :meth:`start_thread`'s stepping loop.
    """

    def __init__(
        self,
        station: TwinStation,
        curtain: Curtain,
        *,
        clock: Clock | None = None,
        supply: Supply | Part | None = None,
        supply_interval_s: float = 2.0,
        spawn_distance_mm: float = 60.0,
        seed: int = 0,
        tick_wall_s: float = 0.01,
    ) -> None:
        if not (math.isfinite(supply_interval_s) and supply_interval_s >= 0):
            raise ValueError(
                f"supply_interval_s: expected a number >= 0, got {supply_interval_s!r}"
            )
        if not (math.isfinite(spawn_distance_mm) and spawn_distance_mm > 0):
            raise ValueError(
                f"spawn_distance_mm: expected a number > 0, got {spawn_distance_mm!r}"
            )
        self.station = station
        self.curtain = curtain
        self.clock: Clock = clock if clock is not None else ManualClock()
        self.supply_interval_s = float(supply_interval_s)
        self.spawn_distance_mm = float(spawn_distance_mm)
        self.tick_wall_s = float(tick_wall_s)
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._lock = threading.RLock()
        self._worlds: dict[Part, TwinWorld] = {}
        self._world: TwinWorld | None = None
        self._supply: Supply | None = None
        self._belt_running = True
        self._belt_set = station.belt_speed_mm_s
        # Fence joint as commanded (kept here so it survives switching part types).
        self._t = self.clock.now()
        self._next_arrival = self._t
        self._uid = 0
        self._touching = False
        self._rested = False
        self._last_edge: tuple[int, int] | None = None
        window = max(2, round(1.0 / (_CHECK_EVERY * station.timestep_s)))
        self._yaw: deque[float] = deque(maxlen=window)
        self._events: deque[SimEvent] = deque(maxlen=_MAX_EVENTS)
        self._exits: deque[Exit] = deque(maxlen=_MAX_EVENTS)
        self._listeners: list[Callable[[SimEvent], None]] = []
        self._world_for(None)
        if supply is not None:
            self.set_supply(supply)

    # ------------------------------------------------------------------ worlds

    def _world_for(self, part: Part | None) -> TwinWorld:
        """The world of ``part`` (built once), synchronised to the plant's state."""
        if part is None:
            # A placeholder world with a tiny part parked far away: it carries the fence
            # while the station is empty.
            from planning.part import make_part

            part = make_part("_empty", [[0, 0], [1, 0], [0, 1]])
        w = self._worlds.get(part)
        if w is None:
            w = TwinWorld(part, self.station, seed=self._seed)
            self._worlds[part] = w
        old = self._world
        if old is not None and old is not w:
            old.remove_part()
            w.follow(old)  # time, the fence's motion and the belt carry over
        w.set_belt(self._belt_running, self._belt_set)
        self._world = w
        return w

    @property
    def world(self) -> TwinWorld:
        """The MuJoCo world currently stepped (read-only use; hold no reference)."""
        with self._lock:
            assert self._world is not None
            return self._world

    # ------------------------------------------------------------------ FencePlant

    def fence_angle_deg(self) -> float:
        with self._lock:
            assert self._world is not None
            return self._world.fence_angle_deg()

    def fence_moving(self) -> bool:
        with self._lock:
            assert self._world is not None
            return self._world.fence_moving()

    def command_fence(self, target_deg: float, velocity_dps: float) -> None:
        with self._lock:
            assert self._world is not None
            self._world.command_fence(target_deg, velocity_dps)

    def halt_fence(self) -> None:
        with self._lock:
            assert self._world is not None
            self._world.halt_fence()

    # ------------------------------------------------------------------ CurtainPlant

    @property
    def beams(self) -> int:
        return self.curtain.beams

    def curtain_mask(self) -> int:
        """Beams the part's outline straddles (heights above the fence's zero line)."""
        with self._lock:
            w = self._world
            if w is None or not w.part_present:
                return 0
            y = w.part_hull_world_mm()[:, 1] - self.station.pivot_mm[1]
            lo, hi = float(y.min()), float(y.max())
            h = self.curtain.heights_mm
            mask = 0
            for k in np.flatnonzero((h > lo) & (h < hi)):
                mask |= 1 << int(k)
            return mask

    # ------------------------------------------------------------------ BeltPlant

    def set_belt(self, running: bool, speed_mm_s: float | None = None) -> None:
        with self._lock:
            assert self._world is not None
            self._world.set_belt(running, speed_mm_s)
            self._belt_running = bool(running)
            if speed_mm_s is not None:
                self._belt_set = float(speed_mm_s)

    def belt_speed_mm_s(self) -> float:
        with self._lock:
            assert self._world is not None
            return self._world.belt_speed_mm_s()

    # ------------------------------------------------------------------ supply & truth

    def set_supply(self, supply: Supply | Part | None) -> None:
        """Switch the part supply (a part type, a mixed Supply, or None to stop)."""
        if isinstance(supply, Part):
            supply = Supply.single(supply)
        with self._lock:
            self._supply = supply
            self._next_arrival = min(self._next_arrival, self._t + self.supply_interval_s)

    def feed(self, part: Part, *, theta_deg: float | None = None,
             x_mm: float | None = None) -> int:
        """Put a part upstream now (replacing any part in the station); return its uid."""
        with self._lock:
            return self._spawn(part, theta_deg, x_mm)

    def events(self, kind: str | None = None) -> tuple[SimEvent, ...]:
        with self._lock:
            return tuple(e for e in self._events if kind is None or e.kind == kind)

    def exits(self) -> tuple[Exit, ...]:
        with self._lock:
            return tuple(self._exits)

    def add_listener(self, fn: Callable[[SimEvent], None]) -> None:
        with self._lock:
            self._listeners.append(fn)

    def remove_listener(self, fn: Callable[[SimEvent], None]) -> None:
        with self._lock:
            if fn in self._listeners:
                self._listeners.remove(fn)

    def part_theta_deg(self) -> float | None:
        """Orientation of the part in the station relative to the fence, [0, 360)."""
        with self._lock:
            w = self._world
            if w is None or not w.part_present:
                return None
            return w.relative_theta_deg() % 360.0

    # ------------------------------------------------------------------ time

    @property
    def time_s(self) -> float:
        with self._lock:
            return self._t

    def advance(self, dt_s: float) -> None:
        """Run ``dt_s`` simulated seconds (manual clock only)."""
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"dt_s: expected a finite number >= 0, got {dt_s!r}")
        if not isinstance(self.clock, ManualClock):
            raise RuntimeError("advance() needs a ManualClock; use start_thread()")
        self.clock.advance(dt_s)
        self.step_to(self.clock.now())

    def step_to(self, t_s: float) -> int:
        """Step the physics until the plant's time reaches ``t_s``; return the steps."""
        n = 0
        dt = self.station.timestep_s
        while True:
            with self._lock:
                if self._t + dt * _CHECK_EVERY > t_s + 1e-12:
                    return n
                self._tick()
                n += _CHECK_EVERY

    def start_thread(self) -> Callable[[], None]:
        """Step on a daemon thread following a real or scaled clock; return a stopper."""
        if isinstance(self.clock, ManualClock):
            raise RuntimeError("start_thread() needs a real or scaled clock")
        stop = threading.Event()

        def loop() -> None:
            while not stop.wait(self.tick_wall_s):
                self.step_to(self.clock.now())

        th = threading.Thread(target=loop, name="station-twin", daemon=True)
        th.start()

        def stopper() -> None:
            stop.set()
            th.join()

        return stopper

    # ------------------------------------------------------------------ internals

    def _emit(self, kind: str, theta_deg: float | None = None,
              edge: tuple[int, int] | None = None) -> None:
        w = self._world
        assert w is not None
        ev = SimEvent(time_s=self._t, kind=kind, part=w.part.name, uid=self._uid,
                      edge=edge, theta_deg=theta_deg)
        self._events.append(ev)
        for fn in list(self._listeners):
            try:
                fn(ev)
            except Exception:  # a listener must not stop the world
                log.exception("twin plant listener failed")

    def _spawn(self, part: Part, theta_deg: float | None, x_mm: float | None, *,
               from_supply: bool = False) -> int:
        w = self._world_for(part)
        half = self.station.half_length_mm - part.size_mm
        x = float(self._rng.uniform(-half, half)) if x_mm is None else float(x_mm)
        if theta_deg is not None:
            th = float(theta_deg)
        elif from_supply and self._supply is not None:
            th = self._supply.draw_theta_deg(self._rng)  # uniform unless restricted
        else:
            th = float(self._rng.uniform(0.0, 360.0))
        w.drop_part(th, x, gap_mm=self.spawn_distance_mm)
        self._uid += 1
        self._touching = self._rested = False
        self._last_edge = None
        self._yaw.clear()
        self._emit("arrived", th)
        return self._uid

    def _fence_lowest_y_mm(self, w: TwinWorld) -> float:
        """Lowest world y of the fence face and its stops: a part entirely below it
        has passed the fence (downstream)."""
        half, h = self.station.half_length_mm, self.station.stop_height_mm
        px, py = self.station.pivot_mm
        ang = math.radians(w.fence_angle_deg())
        _, oy = w.fence_origin_mm(w.fence_angle_deg())
        c, s = math.cos(ang), math.sin(ang)
        ys = [oy + s * (x - px) + c * (y - py)
              for x in (-half, half) for y in (0.0, h)]
        return min(ys)

    def _tick(self) -> None:
        w = self._world
        assert w is not None
        if not w.part_present and self._supply is not None and self._t >= self._next_arrival:
            self._spawn(self._supply.draw(self._rng), None, None, from_supply=True)
            w = self._world
            assert w is not None
        w.step(_CHECK_EVERY)
        self._t = w.time_s
        if not w.part_present:
            return
        hull = w.part_hull_world_mm()
        pose = w.part_pose()
        off_belt = not w.part_on_belt()
        downstream = float(hull[:, 1].max()) < self._fence_lowest_y_mm(w) - 1.0
        if off_belt or downstream:
            self._exits.append(Exit(
                time_s=self._t, part=w.part.name, uid=self._uid,
                com_mm=(pose.x_mm, pose.y_mm), theta_deg=pose.theta_mod_deg,
                last_edge=self._last_edge, reason="off_belt" if off_belt else "downstream",
            ))
            self._emit("exited", pose.theta_mod_deg)
            w.remove_part()
            self._next_arrival = self._t + self.supply_interval_s
            return
        touching = w.part_clearance_mm() < CONTACT_MM
        if touching and not self._touching:
            self._emit("contact")
        self._touching = touching
        if not touching:
            self._yaw.clear()
            self._rested = False
            return
        self._yaw.append(w.relative_theta_deg())
        full = len(self._yaw) == self._yaw.maxlen
        steady = full and max(self._yaw) - min(self._yaw) < 0.2
        if steady and not self._rested:
            theta = w.relative_theta_deg() % 360.0
            self._last_edge = _edge_at(w.part, theta)
            self._emit("rested", theta, self._last_edge)
        self._rested = steady

    def parts(self) -> Sequence[Part]:
        """Part types the plant has built worlds for."""
        with self._lock:
            return tuple(p for p in self._worlds if p.name != "_empty")
