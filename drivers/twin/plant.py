"""The twin as a simulated station: :class:`TwinPlant` implements ``drivers.world.World``.

The simulated devices (the CiA 402 drive emulator on the virtual CAN bus, the curtain
firmware emulator on a pty, the ``sim`` backends) drive and read a plant only through
:class:`drivers.world.StationPlant`; this one puts MuJoCo contact physics behind it,
so the daemon's end-to-end tests can include real contact (slower than the kinematic
simulator: keep those to a few cases).

It is a whole :class:`~drivers.world.World`, like
:class:`drivers.sim.station.StationSimulator`: supply, events (``arrived``,
``contact``, ``rested``, ``exited``), ``exits()``, ground truth for the primitives of
:mod:`drivers.primitives` (which the twin's experiments run on a plant wrapped around
one :class:`TwinWorld`), ``advance()`` / ``tick()`` on a manual clock; a real or scaled
clock is followed by :func:`drivers.stepper.start_stepper`.

Settle rule (measured on MuJoCo 4.0.1, issue 7; :meth:`TwinPlant.watch_rest`): a part
held against the fence by the belt chatters by about 0.05 degrees, so it has settled
when its yaw relative to the fence stays within 0.2 degrees for 1 s while it touches
the fence; at a stop after a tilt, when yaw and position along the fence (within
0.05 mm) are steady for 0.5 s once the fence has stopped.

The station is the station frame of :mod:`planning.mechanics.station` (the belt's centre
line x = 0, the fence turning about ``[fence].pivot_mm``, its stops at ``left_mm`` and
``right_mm`` along it). One part at a time is in the station, as in the thesis's
singulated feed: a part arrives ``spawn_distance_mm`` upstream of the fence, at a random
orientation and position in front of the fence on the belt, ``supply_interval_s`` after
the last one left; it leaves when it has drifted entirely below the fence's zero line
(``downstream``, e.g. after the fence swung away for an eject) or off the belt
(``off_belt``: :func:`drivers.world.belt_edge_crossed`, or fallen off its top).

Every public method is thread-safe (one re-entrant lock): the CAN emulator calls in
from python-can's notifier thread while the world steps on another.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from drivers.sim.clock import Clock, ManualClock
from drivers.sim.supply import Supply
from drivers.twin.station import TwinStation
from drivers.twin.world import TwinWorld
from drivers.world import (
    EventLog,
    Exit,
    PartState,
    RestWatch,
    SimEvent,
    Stop,
    run_until,
    stop_reach_mm,
)
from planning.mechanics import push as mechanics
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = ["TwinPlant"]

log = logging.getLogger(__name__)

_CHECK_EVERY = 20  # physics steps between bookkeeping checks (20 ms): one tick
#: A hull vertex this close to the fence face (mm) touches it.
CONTACT_MM = 0.1
#: The settle rule: yaw within this (deg) over the window ...
SETTLE_TOL_DEG = 0.2
#: ... of this long on the fence (s) ...
SETTLE_WINDOW_S = 1.0
#: ... or this long at a stop (s), position along the fence within this (mm).
STOP_WINDOW_S = 0.5
STOP_TOL_MM = 0.05


def _flush_theta_deg(part: Part, edge: tuple[int, int]) -> float:
    """The part's orientation relative to the fence with ``edge`` (i -> j) flush on it."""
    e = part.vertices[edge[1]] - part.vertices[edge[0]]
    return -math.degrees(math.atan2(float(e[1]), float(e[0])))


def _edge_at(part: Part, theta_deg: float, tol_deg: float = 2.0) -> tuple[int, int] | None:
    """The stable edge (vertex indices as given) of the resting orientation, if any."""
    pa = mechanics.push_align(part)
    d = np.abs((theta_deg - pa.theta_deg + 180.0) % 360.0 - 180.0)
    k = int(np.argmin(d))
    if d[k] > tol_deg:
        return None
    return part.hull_edges[int(pa.stable_hull_edge[k])]


class TwinPlant(EventLog):
    """A feeder station simulated in MuJoCo; implements :class:`drivers.world.World`.

    Parameters
    ----------
    station : TwinStation
    curtain : planning.orienting.sensor.Curtain or None
        Beam geometry: beam k at ``first_beam_mm + k * pitch_mm`` above the fence's zero
        line is blocked when the part's outline straddles it (None: no curtain, for
        sensorless experiments).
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
        Wall period for a stepper (:func:`drivers.stepper.start_stepper`) to use.
    world : TwinWorld, optional
        Step this world (its part only) instead of building one per part type: the
        twin's experiments wrap the world they were given. Its part then leaves only
        by leaving the belt (an experiment follows it wherever the belt and the fence
        take it, e.g. around a steeply tilted fence's end), not by passing the fence,
        unless ``exit_downstream``.
    exit_downstream : bool or None
        Whether a part that passes the fence leaves the station (``downstream``);
        default: unless ``world`` is given (a trial that ejects its part sets it).
    """

    def __init__(
        self,
        station: TwinStation,
        curtain: Curtain | None,
        *,
        clock: Clock | None = None,
        supply: Supply | Part | None = None,
        supply_interval_s: float = 2.0,
        spawn_distance_mm: float = 60.0,
        seed: int = 0,
        tick_wall_s: float = 0.01,
        world: TwinWorld | None = None,
        exit_downstream: bool | None = None,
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
        if clock is None:
            clock = ManualClock(world.time_s if world is not None else 0.0)
        self.clock: Clock = clock
        self.supply_interval_s = float(supply_interval_s)
        self.spawn_distance_mm = float(spawn_distance_mm)
        self.tick_wall_s = float(tick_wall_s)
        self._seed = seed
        self._exit_downstream = world is None if exit_downstream is None else exit_downstream
        self._rng = np.random.default_rng(seed)
        super().__init__(threading.RLock())
        self._worlds: dict[Part, TwinWorld] = {}
        self._world: TwinWorld | None = None
        self._supply: Supply | None = None
        self._belt_running = True if world is None else world.belt_running
        self._belt_set = station.belt_speed_mm_s if world is None else world.belt_set_mm_s
        # Fence joint as commanded (kept here so it survives switching part types).
        self._t = self.clock.now()
        self._next_arrival = self._t
        self._uid = 0
        self._touching = False
        self._rested = False
        self._last_edge: tuple[int, int] | None = None
        window = max(2, round(1.0 / (_CHECK_EVERY * station.timestep_s)))
        self._yaw: deque[float] = deque(maxlen=window)
        if world is not None:
            self._worlds[world.part] = self._world = world
        else:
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
        return 0 if self.curtain is None else self.curtain.beams

    def curtain_mask(self) -> int:
        """Beams the part's outline straddles (heights above the fence's zero line)."""
        with self._lock:
            w = self._world
            if w is None or not w.part_present or self.curtain is None:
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
             x_mm: float | None = None, gap_mm: float | None = None) -> int:
        """Put a part upstream now (replacing any part in the station); return its uid.

        ``gap_mm`` (default ``spawn_distance_mm``) is how far above the fence line its
        lowest point starts.
        """
        with self._lock:
            return self._spawn(part, theta_deg, x_mm, gap_mm=gap_mm)

    def place_on_fence(self, part: Part, edge: tuple[int, int], *,
                       r_mm: float | None = None, s_mm: float | None = None) -> int:
        """Put a part with stable ``edge`` flush on the fence at its current angle
        (a hair above the face, the belt presses it on); return its uid. ``r_mm`` is the
        distance along the fence from the pivot to the edge's vertex i; ``s_mm`` instead
        the centre of mass's (default 0)."""
        i, j = int(edge[0]), int(edge[1])
        if (i, j) not in part.hull_edges or _edge_at(
                part, _flush_theta_deg(part, (i, j))) != (i, j):
            raise ValueError(f"part {part.name!r}: edge {list(edge)} is not a stable edge")
        with self._lock:
            w = self._world_for(part)
            ang = w.fence_angle_deg()
            th = ang + _flush_theta_deg(part, (i, j))
            c, s = math.cos(math.radians(th)), math.sin(math.radians(th))
            vi = part.vertices[i] - part.com
            vi_rot = np.array([c * vi[0] - s * vi[1], s * vi[0] + c * vi[1]])
            ox, oy = w.fence_origin_mm(ang)
            along = float(r_mm) if r_mm is not None else (
                (0.0 if s_mm is None else float(s_mm)) - float(
                    (part.com - part.vertices[i]) @ (part.vertices[j] - part.vertices[i])
                    / np.linalg.norm(part.vertices[j] - part.vertices[i])))
            fx, fy = along, 0.05  # vertex i in the fence frame (from the pivot), a hair up
            ca, sa = math.cos(math.radians(ang)), math.sin(math.radians(ang))
            vx, vy = ox + ca * fx - sa * fy, oy + sa * fx + ca * fy
            w.place_part(th % 360.0, vx - float(vi_rot[0]), vy - float(vi_rot[1]))
            self._uid += 1
            self._touching = self._rested = False
            self._last_edge = None
            self._yaw.clear()
            self._emit("arrived", th % 360.0)
            return self._uid

    def remove_part(self) -> None:
        """Take the part off the belt (no exit is recorded)."""
        with self._lock:
            assert self._world is not None
            self._world.remove_part()

    # ------------------------------------------------------------------ ground truth

    def _present(self) -> TwinWorld | None:
        w = self._world
        return w if w is not None and w.part_present else None

    def part_uid(self) -> int | None:
        with self._lock:
            return None if self._present() is None else self._uid

    def part_theta_deg(self) -> float | None:
        """Orientation of the part relative to the fence, degrees (continuous)."""
        with self._lock:
            w = self._present()
            return None if w is None else w.relative_theta_deg()

    def stop_gap_mm(self, side: Stop) -> float | None:
        """Distance from the part's hull to the stop face on ``side`` (fence frame), where
        the stop reaches (:func:`drivers.world.stop_reach_mm`)."""
        with self._lock:
            w = self._present()
            if w is None:
                return None
            h = w.part_in_fence_frame()
            lo, hi = stop_reach_mm(h[:, 0].tolist(), h[:, 1].tolist(),
                                   self.station.stop_height_mm)
            st = self.station
            return float(st.right_mm - hi) if side == "right" else float(lo - st.left_mm)

    def part_state(self) -> PartState | None:
        """The part at the fence: ``mode`` and ``edge`` as the ``rested`` events say."""
        with self._lock:
            w = self._present()
            if w is None:
                return None
            pose = w.part_pose()
            s = float(w.to_fence_frame(np.array([[pose.x_mm, pose.y_mm]]))[0][0])
            gaps = {side: self.stop_gap_mm(side) for side in ("left", "right")}
            stop: Stop | None = None
            for side in ("left", "right"):
                g = gaps[side]
                if g is not None and g < 0.5:
                    stop = side
            rested = self._rested
            return PartState(
                part=w.part, uid=self._uid,
                mode="resting" if rested else ("catching" if self._touching else "free"),
                com_mm=(pose.x_mm, pose.y_mm), world_theta_deg=pose.theta_mod_deg,
                theta_deg=w.relative_theta_deg() % 360.0,
                edge=self._last_edge if rested else None, s_mm=s,
                r_mm=self._r_mm(w) if rested and self._last_edge is not None else None,
                diameter_mm=w.part_height_mm() if rested else None, stop=stop,
            )

    def _r_mm(self, w: TwinWorld) -> float:
        """Distance along the fence from the pivot to the resting edge's vertex i."""
        assert self._last_edge is not None
        pose = w.part_pose()
        c, s = math.cos(math.radians(pose.theta_deg)), math.sin(math.radians(pose.theta_deg))
        v = w.part.vertices[self._last_edge[0]] - w.part.com
        p = np.array([[pose.x_mm + c * v[0] - s * v[1], pose.y_mm + s * v[0] + c * v[1]]])
        return float(w.to_fence_frame(p)[0][0])  # the fence frame is measured from the pivot

    def clear_of_fence(self, uid: int) -> bool:
        """The part ``uid`` has left (the twin removes a part once it is downstream)."""
        with self._lock:
            return self._uid != uid or self._present() is None

    def curtain_reading(self) -> int:
        """The curtain model's reading of the part's height above the fence."""
        with self._lock:
            w = self._present()
            if self.curtain is None:
                raise RuntimeError("this twin plant has no curtain")
            return 0 if w is None else int(self.curtain.reading(w.part_height_mm()))

    def watch_rest(self, at_stop: Stop | None = None) -> RestWatch:
        """The twin's settle rule (module docstring), started now."""
        return _SettleWatch(self, at_stop is not None)

    def max_tilt_deg(self, part: Part, edge: tuple[int, int], side: Stop) -> float:
        """The static limit of Fig. 4.3 for ``part`` on ``edge`` at this station's stops."""
        from planning.mechanics import limits

        pa = mechanics.push_align(part)
        k = [part.hull_edges[int(e)] for e in pa.stable_hull_edge].index(edge)
        return limits.max_tilt_deg(part, float(pa.theta_deg[k]), side,
                                   half_length_mm=self.station.half_length_mm,
                                   stop_height_mm=self.station.stop_height_mm)

    def primitive_timeout_s(self, primitive: str, angle_deg: float = 0.0) -> float:
        """A catch: 15 s plus the time the belt needs to bring the part to the fence; a
        tilt: its own duration plus the time a part sliding at the terminal speed (belt
        speed times the sine of the tilt) needs for the whole fence, plus 5 s; a fence
        motion: no deadline (the profile always ends)."""
        st = self.station
        with self._lock:
            if primitive == "catch":
                w = self._present()
                gap = 0.0 if w is None else max(0.0, w.part_clearance_mm())
                return 15.0 + gap / max(self.belt_speed_mm_s(), 1e-6)
        if primitive == "tilt":
            slide = st.belt_speed_mm_s * math.sin(math.radians(max(angle_deg, 1.0)))
            return angle_deg / st.tilt_speed_dps + st.fence_length_mm / slide + 5.0
        return math.inf

    @property
    def tilt_speed_dps(self) -> float:
        return self.station.tilt_speed_dps

    @property
    def push_speed_dps(self) -> float:
        return self.station.push_speed_dps

    @property
    def drop_speed_dps(self) -> float:
        return self.station.drop_speed_dps

    @property
    def default_tilt_deg(self) -> float | None:
        return self.station.tilt_deg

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
            raise RuntimeError("advance() needs a ManualClock; step with drivers.stepper")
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
            # Let the emulators' threads in between ticks: Python's locks are not fair,
            # and a stepper catching up with its clock would otherwise re-take the lock
            # at once and starve the curtain and the drive for seconds.
            time.sleep(0)

    @property
    def tick_s(self) -> float:
        """One bookkeeping period (20 physics steps): what :meth:`tick` advances."""
        return _CHECK_EVERY * self.station.timestep_s

    def tick(self) -> None:
        """Step one bookkeeping period (manual clock only)."""
        if not isinstance(self.clock, ManualClock):
            raise RuntimeError("tick() needs a ManualClock; step with drivers.stepper")
        with self._lock:
            self._tick()
            self.clock.advance(max(0.0, self._t - self.clock.now()))

    def run_until(self, predicate: Callable[[Any], bool], *, timeout_s: float) -> bool:
        """Tick (manual clock) until ``predicate(self)`` holds; False on timeout."""
        return run_until(self, predicate, timeout_s=timeout_s)

    # ------------------------------------------------------------------ internals

    def _emit(self, kind: str, theta_deg: float | None = None,
              edge: tuple[int, int] | None = None) -> None:
        w = self._world
        assert w is not None
        ev = SimEvent(time_s=self._t, kind=kind, part=w.part.name, uid=self._uid,
                      edge=edge, theta_deg=theta_deg)
        self._publish(ev)

    def _spawn(self, part: Part, theta_deg: float | None, x_mm: float | None, *,
               from_supply: bool = False, gap_mm: float | None = None) -> int:
        w = self._world_for(part)
        st = self.station
        px = st.pivot_mm[0]
        half_belt = 0.5 * st.belt_width_mm - part.size_mm
        lo = max(px + st.left_mm + part.size_mm, -half_belt)
        hi = min(px + st.right_mm - part.size_mm, half_belt)
        if hi < lo:
            lo = hi = 0.5 * (lo + hi)
        x = float(self._rng.uniform(lo, hi)) if x_mm is None else float(x_mm)
        if theta_deg is not None:
            th = float(theta_deg)
        elif from_supply and self._supply is not None:
            th = self._supply.draw_theta_deg(self._rng)  # uniform unless restricted
        else:
            th = float(self._rng.uniform(0.0, 360.0))
        w.drop_part(th, x, gap_mm=self.spawn_distance_mm if gap_mm is None else gap_mm)
        self._uid += 1
        self._touching = self._rested = False
        self._last_edge = None
        self._yaw.clear()
        self._emit("arrived", th)
        return self._uid

    def _fence_lowest_y_mm(self, w: TwinWorld) -> float:
        """Lowest world y of the fence face and its stops: a part entirely below it
        has passed the fence (downstream)."""
        st = self.station
        ang = math.radians(w.fence_angle_deg())
        _, oy = w.fence_origin_mm(w.fence_angle_deg())
        c, s = math.cos(ang), math.sin(ang)
        return min(oy + s * x + c * y
                   for x in (st.left_mm, st.right_mm) for y in (0.0, st.stop_height_mm))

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
        downstream = (self._exit_downstream
                      and float(hull[:, 1].max()) < self._fence_lowest_y_mm(w) - 1.0)
        if off_belt or downstream:
            self._record_exit(Exit(
                time_s=self._t, part=w.part.name, uid=self._uid,
                com_mm=(pose.x_mm, pose.y_mm), theta_deg=pose.theta_mod_deg,
                last_edge=self._last_edge, reason="off_belt" if off_belt else "downstream",
                belt_edge=w.off_belt_edge() if off_belt else None, at_fence=self._touching,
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
        steady = full and max(self._yaw) - min(self._yaw) < SETTLE_TOL_DEG
        if steady and not self._rested:
            theta = w.relative_theta_deg() % 360.0
            self._last_edge = _edge_at(w.part, theta)
            self._emit("rested", theta, self._last_edge)
        self._rested = steady

    def parts(self) -> Sequence[Part]:
        """Part types the plant has built worlds for."""
        with self._lock:
            return tuple(p for p in self._worlds if p.name != "_empty")


class _SettleWatch:
    """:meth:`TwinPlant.watch_rest`: samples once per tick after it starts."""

    __slots__ = ("_n", "_plant", "_settled", "_stop", "_t", "_touch", "_xs", "_yaw",
                 "window_s")

    def __init__(self, plant: TwinPlant, at_stop: bool) -> None:
        self._plant = plant
        self._stop = at_stop
        self.window_s = STOP_WINDOW_S if at_stop else SETTLE_WINDOW_S
        self._n = max(2, round(self.window_s / (_CHECK_EVERY * plant.world.dt_s)))
        self._yaw: deque[float] = deque(maxlen=self._n)
        self._xs: deque[float] = deque(maxlen=self._n)
        self._touch: deque[bool] = deque(maxlen=self._n)
        self._t = plant.time_s
        self._settled = False

    def __call__(self) -> bool:
        p = self._plant
        with p._lock:
            if p.time_s == self._t:
                return self._settled
            self._t = p.time_s
            w = p._present()
            if w is None:
                self._settled = False
                return False
            if self._stop:
                if w.fence_moving():
                    return self._settled
                self._yaw.append(w.relative_theta_deg())
                self._xs.append(float(w.part_in_fence_frame()[:, 0].mean()))
                self._settled = (len(self._yaw) == self._n
                                 and max(self._yaw) - min(self._yaw) < SETTLE_TOL_DEG
                                 and max(self._xs) - min(self._xs) < STOP_TOL_MM)
            else:
                touch = w.part_clearance_mm() < CONTACT_MM
                self._yaw.append(w.relative_theta_deg())
                self._touch.append(touch)
                self._settled = (len(self._yaw) == self._n and all(self._touch)
                                 and max(self._yaw) - min(self._yaw) < SETTLE_TOL_DEG)
            return self._settled
