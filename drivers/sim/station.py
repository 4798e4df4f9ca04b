"""The station simulator: belt, fence on one revolute joint, LED curtain and parts.

A time-stepped quasistatic model of the sensorless 1JOC (thesis ch. 4) and the 1JOC
(ch. 3) that implements :class:`drivers.world.World`, so the simulated devices
(the CiA 402 drive emulator, the curtain firmware emulator, the ``sim`` backends) drive
and read it exactly as they would a real station.

What it models (see ``kinematics`` for the contact law):

* **Arrivals**: singulated parts appear upstream of the pivot (``spawn_distance_mm``, and
  never within the fence's reach), no sooner than ``supply_interval_s`` after the
  previous one and only into a clear station (no part within the fence's reach, the
  fence not swung out past ``ARRIVAL_MAX_FENCE_DEG``), with a uniformly random
  orientation and lateral position in front of the fence. A part leaving downstream
  keeps drifting until it exits.
* **Drift**: a free part moves with the belt (toward -y) without turning.
* **Catch**: a part touching the fence is pushed along the fence normal at the relative
  approach speed (belt plus fence motion) and turns on its lowest vertex toward lower
  radius at the sticking-slowest rate, until a stable edge lies flush; so a catch
  settles after the Peshkin distance at belt speed. On a frictionless fence its centre
  of mass keeps its place along the fence (the contact slides); with friction the
  contact vertex sticks while the fence can supply the tangential force that pivoting
  needs (``PartKinematics.stick_ratio``), as the 1JOC's no-slip jogs assume.
* **Tilt**: a resting part on a fence tilted by tau past ``atan(friction)`` slides
  without turning, at ``v (sin tau - friction cos tau)``, until it meets a stop. Against the stop it
  stays on its edge while the tilt is within the maximum tilt angle of Fig. 4.3,
  otherwise it tips over (the failure of §4.3).
* **Stable push**: while the fence turns into a resting part, the part moves rigidly
  with the fence. When the fence turns away faster than the part drifts, the part is
  released; it drifts and is caught again, so a push by alpha followed by a catch gives
  push(theta + alpha).
* **Exit**: a part that drifts past the fence (for example when the fence swings away
  from a part held at a stop: the eject) or off the belt leaves the station; the exit
  records its orientation, position and last resting edge.
* **Curtain**: horizontal beams at ``first_beam_mm + k * pitch_mm`` above the fence's
  zero position; a beam is blocked when the part's outline straddles it (for a part
  resting on the fence at 0 degrees this is ``planning.orienting.sensor.Curtain.mask``).

Every public method is thread-safe (one lock). Angles in the API are degrees, lengths
mm, times simulated seconds.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import numbers
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from drivers.sim.clock import Clock, ManualClock
from drivers.sim.contact import push_hold, tilt_limits_deg
from drivers.sim.kinematics import PartKinematics, wrap_2pi
from drivers.sim.params import SimParams
from drivers.sim.supply import Supply
from drivers.world import (
    EventLog,
    Exit,
    Mode,
    PartState,
    RestWatch,
    SimEvent,
    Stop,
    belt_edge_crossed,
    run_until,
)
from planning.mechanics.station import StationGeometry
from planning.orienting.cycle import arrival_distance_mm, arrival_window_mm
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = ["DEFAULT_CURTAIN", "StationSimulator"]

#: The curtain of a simulator made without one: 48 beams, 2 mm apart, from 1 mm up.
DEFAULT_CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)

log = logging.getLogger(__name__)


_DEG = math.pi / 180.0
_TURN_AWAY_KICK_RAD = 1.0 * _DEG
#: The singulator holds parts back while the fence is swung out further than this.
ARRIVAL_MAX_FENCE_DEG = 60.0


def _is_real(x: object) -> bool:
    """A real number (numpy scalars included), not a bool."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


class _Body:
    """A part in the station (mutable, internal)."""

    __slots__ = (
        "caught", "edge", "kin", "last_edge", "mode", "phi", "sliding", "slowdown", "stop",
        "uid", "vertex", "x", "y",
    )

    def __init__(self, kin: PartKinematics, uid: int, x: float, y: float, phi: float) -> None:
        self.kin = kin
        self.uid = uid
        self.x, self.y, self.phi = x, y, phi
        self.mode: Mode = "free"
        self.vertex: int | None = None
        self.edge: int | None = None
        self.last_edge: int | None = None
        self.slowdown = 1.0
        self.caught = False
        self.sliding = False
        self.stop: Stop | None = None


class StationSimulator(EventLog):
    """A simulated feeder station; implements :class:`drivers.world.World`.

    Parameters
    ----------
    station : planning.mechanics.station.StationGeometry, optional
        Belt and fence geometry (default: ``StationGeometry()``).
    params : SimParams, optional
        Time step, arrivals, seed and imperfections.
    curtain : planning.orienting.sensor.Curtain, keyword-only, optional
        The LED curtain (default :data:`DEFAULT_CURTAIN`).
    clock : Clock, optional
        Time source; default a fresh :class:`~drivers.sim.clock.ManualClock` (time moves
        only with :meth:`advance`).
    supply : Supply or Part, optional
        Parts to feed; None feeds nothing until :meth:`set_supply` or :meth:`feed`.
    belt_running : bool, keyword-only
        Start with the belt running (default True).
    """

    def __init__(
        self,
        station: StationGeometry | None = None,
        params: SimParams | None = None,
        *,
        curtain: Curtain | None = None,
        clock: Clock | None = None,
        supply: Supply | Part | None = None,
        belt_running: bool = True,
    ) -> None:
        self.station = station if station is not None else StationGeometry()
        self.curtain = curtain if curtain is not None else DEFAULT_CURTAIN
        self.params = params if params is not None else SimParams()
        self.clock: Clock = clock if clock is not None else ManualClock()
        super().__init__(threading.RLock())
        self._rng = np.random.default_rng(self.params.seed)
        self._imp = self.params.imperfections
        f = self.station.fence
        self._px, self._py = float(f.pivot_mm[0]), float(f.pivot_mm[1])
        self._left, self._right = f.left_mm, f.right_mm
        self._stop_h = f.stop_height_mm
        self._mu = f.friction
        self._t = self.clock.now()
        # Fence joint (degrees).
        self._f_true = 0.0
        self._f_rep = 0.0
        self._f_target_true = 0.0
        self._f_target_rep = 0.0
        self._f_start_true = 0.0
        self._f_start_rep = 0.0
        self._f_vel = 0.0
        self._f_moving = False
        # Belt.
        self._belt_on = belt_running
        self._belt_set = self.station.belt.speed_mm_s
        self._ripple_phase = float(self._rng.uniform(0.0, 2.0 * math.pi))
        # Parts.
        self._kin: dict[Part, PartKinematics] = {}
        self._supply: Supply | None = None
        self._next_arrival = self._t
        # Parts in the station, oldest first: at most one at the fence, and any number
        # leaving downstream (free and entirely below the fence's zero line).
        self._bodies: list[_Body] = []
        self._uid = 0
        self._steps = 0
        if supply is not None:
            self.set_supply(supply)

    # ------------------------------------------------------------------ plant API

    def fence_angle_deg(self) -> float:
        """Joint angle as the encoder reports it (the true angle minus any move error)."""
        with self._lock:
            return self._f_rep

    def fence_moving(self) -> bool:
        with self._lock:
            return self._f_moving

    def command_fence(self, target_deg: float, velocity_dps: float) -> None:
        """Start a move to ``target_deg`` at ``velocity_dps`` (constant speed profile).

        Raises
        ------
        ValueError
            A non-finite target, a target beyond ``SimParams.fence_limit_deg``, or a
            velocity that is not > 0.
        """
        lim = self.params.fence_limit_deg
        if not _is_real(target_deg) or not math.isfinite(target_deg):
            raise ValueError(f"target_deg: expected a finite number, got {target_deg!r}")
        if abs(target_deg) > lim:
            raise ValueError(f"target_deg: {target_deg} is outside the joint's range +-{lim}")
        if not _is_real(velocity_dps) or not (math.isfinite(velocity_dps) and velocity_dps > 0):
            raise ValueError(f"velocity_dps: expected a finite number > 0, got {velocity_dps!r}")
        with self._lock:
            err = 0.0
            sigma = self._imp.fence_angle_error_deg
            if sigma > 0:
                err = float(self._rng.normal(0.0, sigma))
            self._f_start_true, self._f_start_rep = self._f_true, self._f_rep
            self._f_target_true = max(-lim, min(lim, float(target_deg) + err))
            self._f_target_rep = float(target_deg)
            self._f_vel = float(velocity_dps)
            self._f_moving = True

    def halt_fence(self) -> None:
        with self._lock:
            self._f_target_true, self._f_target_rep = self._f_true, self._f_rep
            self._f_moving = False

    @property
    def beams(self) -> int:
        return self.curtain.beams

    def curtain_mask(self) -> int:
        """Blocked-beam mask of the parts in the station (0 if none), with curtain noise."""
        with self._lock:
            jitter = self._imp.curtain_jitter_mm
            if jitter > 0:
                mask = 0
                for b in self._bodies:
                    mask |= self._body_mask(b, float(self._rng.uniform(-jitter, jitter)))
            else:
                mask = self._true_mask()
            rate = self._imp.curtain_flicker_rate
            if rate > 0 and self._rng.random() < rate:
                mask ^= 1 << int(self._rng.integers(self.beams))
            return mask

    def set_belt(self, running: bool, speed_mm_s: float | None = None) -> None:
        if speed_mm_s is not None and not (
            _is_real(speed_mm_s) and math.isfinite(speed_mm_s) and speed_mm_s > 0
        ):
            raise ValueError(f"speed_mm_s: expected a finite number > 0, got {speed_mm_s!r}")
        with self._lock:
            self._belt_on = bool(running)
            if speed_mm_s is not None:
                self._belt_set = float(speed_mm_s)

    def belt_speed_mm_s(self) -> float:
        with self._lock:
            return self._belt_speed(self._t)

    # ------------------------------------------------------------------ time

    @property
    def time_s(self) -> float:
        """Simulated time of the world's state."""
        with self._lock:
            return self._t

    @property
    def steps(self) -> int:
        """Number of time steps taken so far."""
        return self._steps

    def advance(self, dt_s: float) -> None:
        """Run the world ``dt_s`` simulated seconds forward (deterministic tests).

        With a :class:`ManualClock` (the default) the clock moves too; with a real or
        scaled clock, use :meth:`run` instead.
        """
        if not math.isfinite(dt_s) or dt_s < 0:
            raise ValueError(f"dt_s: expected a finite number >= 0, got {dt_s!r}")
        if isinstance(self.clock, ManualClock):
            self.clock.advance(dt_s)
            self.step_to(self.clock.now())
        else:
            raise RuntimeError(
                f"advance() needs a ManualClock; this simulator runs on {self.clock!r}: "
                "step it with drivers.stepper.start_stepper()"
            )

    def step_to(self, t_s: float) -> int:
        """Take whole time steps until the world's time reaches ``t_s``; return how many."""
        dt = self.params.step_s
        n = 0
        with self._lock:
            while self._t + dt <= t_s + 1e-12:
                self._step(dt)
                n += 1
        return n

    @property
    def tick_s(self) -> float:
        """One time step (``SimParams.step_s``): what :meth:`tick` advances."""
        return self.params.step_s

    def tick(self) -> None:
        """Advance one time step (manual clock)."""
        self.advance(self.params.step_s)

    def run_until(self, predicate: Callable[[Any], bool], *, timeout_s: float) -> bool:
        """Advance (manual clock) until ``predicate(self)`` holds; False on timeout."""
        return run_until(self, predicate, timeout_s=timeout_s)

    # ------------------------------------------------------------------ supply & ground truth

    def set_supply(self, supply: Supply | Part | None) -> None:
        """Switch the part supply (a part type, a mixed :class:`Supply`, or None to stop).

        Raises
        ------
        ValueError
            A part too large to arrive in front of the fence on this belt.
        """
        if isinstance(supply, Part):
            supply = Supply.single(supply)
        if supply is not None:
            for p in supply.parts:
                self._spawn_window(self._kinematics(p))
        with self._lock:
            self._supply = supply
            self._next_arrival = min(self._next_arrival, self._t)

    @property
    def supply(self) -> Supply | None:
        with self._lock:
            return self._supply

    def feed(self, part: Part, *, theta_deg: float | None = None,
             x_mm: float | None = None, y_mm: float | None = None) -> int:
        """Put a part upstream now (replacing any part in the station); return its uid.

        Unset values are drawn like an arrival's: uniform orientation, uniform lateral
        position in front of the fence, ``spawn_distance_mm`` upstream.
        """
        kin = self._kinematics(part)
        with self._lock:
            x0, x1 = self._spawn_window(kin)
            x = float(self._rng.uniform(x0, x1)) if x_mm is None else float(x_mm)
            y = self._py + self._spawn_distance(kin) if y_mm is None else float(y_mm)
            th = float(self._rng.uniform(0.0, 360.0)) if theta_deg is None else float(theta_deg)
            return self._spawn(kin, x, y, th * _DEG)

    def place_on_fence(self, part: Part, edge: tuple[int, int], *,
                       r_mm: float | None = None, s_mm: float | None = None) -> int:
        """Put a part resting on ``edge`` against the fence at its current angle.

        ``r_mm`` is the distance from the pivot to the edge's first vertex i (the 1JOC
        configuration); ``s_mm`` instead gives the centre of mass along the fence.
        Default: the centre of mass above the pivot.
        """
        kin = self._kinematics(part)
        k = kin.edge_position(edge)
        if not kin.stable[k]:
            raise ValueError(f"part {part.name!r}: edge {list(edge)} is not a stable edge")
        theta = kin.flush[k]
        with self._lock:
            if r_mm is not None:
                s = float(r_mm) - kin.contact_x(k, theta)
            else:
                s = 0.0 if s_mm is None else float(s_mm)
            uid = self._spawn(kin, 0.0, 0.0, 0.0)
            b = self._bodies[-1]
            b.mode, b.edge, b.last_edge, b.caught, b.vertex = "resting", k, k, True, k
            self._place(b, s, theta, self._f_true * _DEG)
            return uid

    def remove_part(self) -> None:
        """Take the part at the fence out of the station (no exit is recorded)."""
        with self._lock:
            b = self._current()
            if b is not None:
                self._bodies.remove(b)

    @property
    def parts_in_station(self) -> int:
        """Parts in the station: the one at the fence plus any still leaving downstream."""
        with self._lock:
            return len(self._bodies)

    def part_state(self) -> PartState | None:
        """Ground truth about the part at the fence, or None when none is.

        A part that has passed below the fence's zero line while free is *leaving*: it
        no longer counts here (the next part may arrive) although it still drifts and
        blocks nothing until it exits.
        """
        with self._lock:
            b = self._current()
            return None if b is None else self._state_of(b)

    def parts(self) -> tuple[PartState, ...]:
        """Ground truth about every part in the station, oldest first (leaving ones too)."""
        with self._lock:
            return tuple(self._state_of(b) for b in self._bodies)

    def _state_of(self, b: _Body) -> PartState:
        kin = b.kin
        th_f = self._f_true * _DEG
        ux, uy = math.cos(th_f), math.sin(th_f)
        s = (b.x - self._px) * ux + (b.y - self._py) * uy
        theta = wrap_2pi(b.phi - th_f)
        edge = r = diam = None
        if b.mode == "resting" and b.edge is not None:
            edge = kin.edge_indices(b.edge)
            r = s + kin.contact_x(b.edge, kin.flush[b.edge])
            diam = kin.height(kin.flush[b.edge])
        return PartState(
            part=kin.part, uid=b.uid, mode=b.mode, com_mm=(b.x, b.y),
            world_theta_deg=wrap_2pi(b.phi) / _DEG, theta_deg=theta / _DEG, edge=edge,
            s_mm=s, r_mm=r, diameter_mm=diam, stop=b.stop, leaving=self._leaving(b),
        )

    def fence_segment_mm(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The fence (true angle) from its left stop to its right stop, station frame."""
        with self._lock:
            th = self._f_true * _DEG
            ux, uy = math.cos(th), math.sin(th)
            return ((self._px + self._left * ux, self._py + self._left * uy),
                    (self._px + self._right * ux, self._py + self._right * uy))

    def resting_edge(self) -> tuple[int, int] | None:
        """The edge the part rests on, or None (no part, or not resting)."""
        st = self.part_state()
        return None if st is None else st.edge

    def true_fence_angle_deg(self) -> float:
        """The joint's real angle (differs from the reported one under fence errors)."""
        with self._lock:
            return self._f_true

    def true_curtain_mask(self) -> int:
        """The curtain mask without noise (flicker, jitter)."""
        with self._lock:
            return self._true_mask()

    def kinematics(self, part: Part) -> PartKinematics:
        """The contact kinematics the simulator uses for ``part``."""
        return self._kinematics(part)

    def max_tilt_deg(self, part: Part, edge: tuple[int, int], side: Stop) -> float:
        """Maximum tilt angle, degrees > 0, for ``part`` on ``edge`` while the fence tilts
        at the station's tilt speed (the moving-fence limit,
        :func:`drivers.sim.contact.tilt_limits_deg`; beyond it the part tips at the stop).

        ``side`` ``"right"``: clockwise tilt to the right stop; ``"left"``:
        counter-clockwise tilt to the left stop.
        """
        kin = self._kinematics(part)
        k = kin.edge_position(edge)
        return self._tilt_limits(kin, k, side)[0]

    def _tilt_limits(self, kin: PartKinematics, k: int, side: Stop) -> tuple[float, float]:
        return tilt_limits_deg(kin.part, kin.flush[k] / _DEG, side, self._geometry())

    def _geometry(self) -> StationGeometry:
        """The station at the belt's set speed (what the stop-contact limits depend on)."""
        g = self.station
        if self._belt_set != g.belt.speed_mm_s:
            g = dataclasses.replace(g, belt=dataclasses.replace(g.belt, speed_mm_s=self._belt_set))
        return g

    # ------------------------------------------------------------------ what the primitives ask

    def part_uid(self) -> int | None:
        with self._lock:
            b = self._current()
            return None if b is None else b.uid

    def part_theta_deg(self) -> float | None:
        """Orientation of the part at the fence relative to the fence (true angle), [0, 360)."""
        st = self.part_state()
        return None if st is None else st.theta_deg

    def stop_gap_mm(self, side: Stop) -> float | None:
        """Gap between the part at the fence and the stop on ``side`` (along the fence)."""
        with self._lock:
            b = self._current()
            if b is None:
                return None
            th_f = self._f_true * _DEG
            s = (b.x - self._px) * math.cos(th_f) + (b.y - self._py) * math.sin(th_f)
            xmin, xmax = b.kin.stop_extent(wrap_2pi(b.phi - th_f), self._stop_h)
            return self._right - (s + xmax) if side == "right" else (s + xmin) - self._left

    def clear_of_fence(self, uid: int) -> bool:
        """Part ``uid`` is leaving beyond the fence's reach plus its size, or has left."""
        f = self.station.fence
        px, py = f.pivot_mm
        for p in self.parts():
            if p.uid == uid:
                reach = max(-f.left_mm, f.right_mm) + p.part.size_mm
                return p.leaving and math.hypot(p.com_mm[0] - px, p.com_mm[1] - py) > reach
        return True

    def curtain_reading(self) -> int:
        """Blocked beams of :meth:`curtain_mask` (noise included)."""
        return bin(self.curtain_mask()).count("1")

    def watch_rest(self, at_stop: Stop | None = None) -> RestWatch:
        """The contact law decides: the part rests on a stable edge (the fence still and
        the part against ``at_stop`` when given)."""
        return _ModeWatch(self, at_stop)

    def primitive_timeout_s(self, primitive: str, angle_deg: float = 0.0) -> float:
        """Every primitive's default deadline: 60 simulated seconds."""
        return 60.0

    @property
    def tilt_speed_dps(self) -> float:
        return self.station.fence.tilt_speed_dps

    @property
    def push_speed_dps(self) -> float:
        return self.station.fence.push_speed_dps

    @property
    def drop_speed_dps(self) -> float:
        return self.station.fence.drop_speed_dps

    @property
    def default_tilt_deg(self) -> float | None:
        """None: tilt by the part's own limit (``drivers.primitives.tilt``)."""
        return None

    # ------------------------------------------------------------------ internals

    def _kinematics(self, part: Part) -> PartKinematics:
        kin = self._kin.get(part)
        if kin is None:
            kin = self._kin[part] = PartKinematics(part)
        return kin

    def _spawn_window(self, kin: PartKinematics) -> tuple[float, float]:
        """Where parts arrive across the belt (station x): the cycle model's window
        (:func:`planning.orienting.cycle.arrival_window_mm`, one rule for both)."""
        lo, hi = arrival_window_mm(kin.part, self.station,
                                   margin_mm=self.params.lateral_margin_mm)
        return self._px + lo, self._px + hi

    def _spawn(self, kin: PartKinematics, x: float, y: float, phi: float, *,
               replace: bool = True) -> int:
        if replace:
            cur = self._current()
            if cur is not None:
                self._bodies.remove(cur)
        self._uid += 1
        b = _Body(kin, self._uid, x, y, phi)
        self._bodies.append(b)
        self._emit("arrived", b, theta=phi)
        return self._uid

    def _reach_mm(self) -> float:
        return max(-self._left, self._right)

    def _spawn_distance(self, kin: PartKinematics) -> float:
        """Arrivals start upstream of everything the fence can sweep
        (:func:`planning.orienting.cycle.arrival_distance_mm`)."""
        return arrival_distance_mm(kin.part, self.station, self.params.spawn_distance_mm)

    def _ready_for_arrival(self) -> bool:
        """The singulator releases a part only into a clear station: every part already
        in it is leaving downstream beyond the fence's reach, and the fence is not swung
        out (|angle| <= ARRIVAL_MAX_FENCE_DEG)."""
        if abs(self._f_true) > ARRIVAL_MAX_FENCE_DEG:
            return False
        reach = self._reach_mm()
        return all(
            self._leaving(b) and math.hypot(b.x - self._px, b.y - self._py) > reach + b.kin.a
            for b in self._bodies
        )

    def _leaving(self, b: _Body) -> bool:
        if b.mode != "free" or b.y - b.kin.a >= self._py:
            return False
        if b.y + b.kin.a < self._py:
            return True
        _, ys = b.kin.rotated(b.phi)
        return b.y + max(ys) < self._py

    def _current(self) -> _Body | None:
        for b in self._bodies:
            if not self._leaving(b):
                return b
        return None

    def _emit(self, kind: str, b: _Body, *, edge: int | None = None,
              theta: float | None = None) -> None:
        ev = SimEvent(
            time_s=self._t, kind=kind, part=b.kin.part.name, uid=b.uid,
            edge=None if edge is None else b.kin.edge_indices(edge),
            theta_deg=None if theta is None else wrap_2pi(theta) / _DEG,
        )
        self._publish(ev)

    def _belt_speed(self, t: float) -> float:
        if not self._belt_on:
            return 0.0
        rip = self._imp.belt_ripple
        if rip > 0:
            w = 2.0 * math.pi / self.params.belt_ripple_period_s
            return self._belt_set * (1.0 + rip * math.sin(w * t + self._ripple_phase))
        return self._belt_set

    def _true_mask(self) -> int:
        mask = 0
        for b in self._bodies:
            mask |= self._body_mask(b)
        return mask

    def _body_mask(self, b: _Body, top_shift_mm: float = 0.0) -> int:
        _, ys = b.kin.rotated(b.phi)
        lo = b.y + min(ys) - self._py
        hi = b.y + max(ys) - self._py + top_shift_mm
        c = self.curtain
        if hi <= c.first_beam_mm or lo > c.top_mm:
            return 0
        if abs(lo) <= 1e-6:  # resting on the fence line: exactly the planners' model
            return c.mask(hi)
        k0 = max(0, math.ceil((lo - c.first_beam_mm) / c.pitch_mm - 1e-9))
        k1 = min(c.beams, math.ceil((hi - c.first_beam_mm) / c.pitch_mm))
        if k1 <= k0:
            return 0
        return ((1 << k1) - 1) ^ ((1 << k0) - 1)

    def _place(self, b: _Body, s: float, theta: float, th_f: float) -> None:
        """Put the body in contact with the fence at angle th_f: COM at s, height r."""
        r = b.kin.radius(theta)
        ux, uy = math.cos(th_f), math.sin(th_f)
        b.x = self._px + s * ux - r * uy
        b.y = self._py + s * uy + r * ux
        b.phi = wrap_2pi(th_f + theta)

    def _clamp_stops(self, b: _Body, s: float, theta: float) -> float:
        xmin, xmax = b.kin.stop_extent(theta, self._stop_h)
        lo, hi = self._left - xmin, self._right - xmax
        stop: Stop | None = None
        if s >= hi:
            s, stop = hi, "right"
        elif s <= lo:
            s, stop = lo, "left"
        if hi < lo:  # part longer than the fence: centre it
            s = 0.5 * (lo + hi)
        if stop is not None and stop != b.stop:
            self._emit("at_stop", b, edge=b.edge)
        b.stop = stop
        return s

    def _step(self, dt: float) -> None:
        self._t += dt
        self._steps += 1
        t = self._t
        if self._supply is not None and self._belt_on and t >= self._next_arrival \
                and self._ready_for_arrival():
            part = self._supply.draw(self._rng)
            kin = self._kinematics(part)
            x0, x1 = self._spawn_window(kin)
            x = float(self._rng.uniform(x0, x1))
            y = self._py + self._spawn_distance(kin)
            self._spawn(kin, x, y, self._supply.draw_theta_deg(self._rng) * _DEG, replace=False)
            self._next_arrival = t + self.params.supply_interval_s
        # Fence joint.
        th0 = self._f_true
        if self._f_moving:
            rem = self._f_target_true - self._f_true
            d = self._f_vel * dt
            if abs(rem) <= d:
                self._f_true = self._f_target_true
                self._f_rep = self._f_target_rep
                self._f_moving = False
            else:
                self._f_true += math.copysign(d, rem)
                span = self._f_target_true - self._f_start_true
                frac = (self._f_true - self._f_start_true) / span if span else 1.0
                self._f_rep = self._f_start_rep + (self._f_target_rep - self._f_start_rep) * frac
        if not self._bodies:
            return
        v = self._belt_speed(t)
        for b in tuple(self._bodies):
            self._step_body(b, dt, v, th0 * _DEG, self._f_true * _DEG)
            self._check_exit(b)

    def _step_body(self, b: _Body, dt: float, v: float, th0: float, th1: float) -> None:
        kin = b.kin
        px, py = self._px, self._py
        if b.mode == "free":
            b.y -= v * dt
            ux, uy = math.cos(th1), math.sin(th1)
            rx, ry = b.x - px, b.y - py
            h = -rx * uy + ry * ux
            if h <= 0.0 or h > kin.a:  # behind the fence, or too far to touch it
                return
            theta = wrap_2pi(b.phi - th1)
            r = kin.radius(theta)
            if h > r:
                return
            s = rx * ux + ry * uy
            vtx = kin.support_vertex(theta)
            sc = s + kin.contact_x(vtx, theta)
            if not (self._left <= sc <= self._right):
                return
            pen = r - h
            if ux > 0.2 and pen <= v * dt * ux * (1.0 + 1e-9):
                # The part drifted into the fence: undo this step's overshoot along the
                # belt motion, so it touches where it really met the fence line. (When
                # the fence swept into the part instead, it is pushed out along the
                # normal, keeping s.)
                ry += pen / ux
                s = rx * ux + ry * uy
            # Contact: push the part out onto the fence line.
            b.vertex, b.caught, b.stop = vtx, True, None
            rest = kin.resting_edge_at(theta)
            self._emit("contact", b, theta=theta)
            b.slowdown = 1.0
            if rest is not None:
                b.mode, b.edge, b.last_edge = "resting", rest, rest
                theta = kin.flush[rest]
                self._emit("rested", b, edge=rest, theta=theta)
            else:
                b.mode, b.edge = "catching", None
                rate = self._imp.short_catch_rate
                if rate > 0 and self._rng.random() < rate:
                    b.slowdown = self.params.short_catch_slowdown
                    self._emit("short_catch", b, theta=theta)
            s = self._clamp_stops(b, s, theta)
            self._place(b, s, theta, th1)
            return

        # In contact: fence-frame coordinates at the step's start.
        ux, uy = math.cos(th0), math.sin(th0)
        rx, ry = b.x - px, b.y - py
        s = rx * ux + ry * uy
        theta = wrap_2pi(b.phi - th0)
        dth = th1 - th0
        omega = dth / dt
        if b.mode == "resting":
            assert b.edge is not None
            sc = s
        else:
            vtx = kin.support_vertex(theta, b.vertex)
            sc = s + kin.contact_x(vtx, theta)
        approach = v * math.cos(th0) + omega * sc
        if approach < -1e-9:
            b.mode, b.edge, b.vertex, b.sliding, b.stop = "free", None, None, False, None
            self._emit("released", b, theta=theta)
            b.y -= v * dt
            return
        # Sliding along a tilted fence (quasistatic translation): the belt's drag on the
        # part and the fence's normal force plus Coulomb friction balance when the part
        # slides at v (sin|tau| - mu cos tau); it sticks while tan|tau| <= mu.
        sin0, cos0 = math.sin(th0), math.cos(th0)
        v_t = math.copysign(max(0.0, v * (abs(sin0) - self._mu * cos0)), -sin0)
        slip = abs(v_t) > 1e-12
        if b.mode == "resting":
            assert b.edge is not None
            k = b.edge
            if dth == 0.0 and not slip:  # fence still, part held: nothing moves
                b.sliding = False
                return
            if omega * sc > 0.0:  # stable push: the part turns with the fence
                if self._pushed(b, k, s, theta, th0, th1, v, omega, dt):
                    return
                self._place(b, s, theta, th1)
                return
            if slip:
                if not b.sliding:
                    b.sliding = True
                    if self._turns_away(b, k):
                        return
                s += v_t * dt
            else:
                b.sliding = False
            s = self._clamp_stops(b, s, theta)
            if b.stop is not None and slip and (v_t > 0) == (b.stop == "right"):
                # Against the stop it keeps its edge up to the tilt limit: the moving-fence
                # limit while the fence still turns toward the stop (§4.3), Fig. 4.3 once
                # it is still.
                direction = -1 if b.stop == "right" else 1
                moving, still = self._tilt_limits(kin, k, b.stop)
                tilting = dth != 0.0 and (dth < 0) == (b.stop == "right")
                if abs(th1) > (moving if tilting else still) * _DEG + 1e-9:
                    self._tip(b, k, kin.tip_direction_at_stop(k, direction), "tipped_at_stop")
                    return
            self._place(b, s, theta, th1)
            return

        # Catching: turn on the contact vertex.
        push = approach * dt
        vtx = kin.support_vertex(theta, b.vertex)
        stick = self._mu > 0 and kin.stick_ratio(vtx, theta) <= self._mu
        step = kin.advance_catch(theta, push, hint=vtx, slowdown=b.slowdown)
        if stick:
            s += kin.contact_x(vtx, theta) - kin.contact_x(vtx, step.theta_rad)
        elif slip:
            s += v_t * dt
        b.vertex = step.vertex
        if step.rested_edge is not None:
            k = step.rested_edge
            b.mode, b.edge, b.last_edge, b.slowdown = "resting", k, k, 1.0
            new_theta = kin.flush[k]
            self._emit("rested", b, edge=k, theta=new_theta)
        else:
            new_theta = wrap_2pi(step.theta_rad - dth)
        s = self._clamp_stops(b, s, new_theta)
        self._place(b, s, new_theta, th1)

    def _pushed(self, b: _Body, k: int, s: float, theta: float, th0: float, th1: float,
                v: float, omega: float, dt: float) -> bool:
        """A stable push of the part resting on edge k: True when it did not simply turn
        with the fence (it slid along the fence, or turned at the stop).

        At its stop the part stays while the fence and the stop can balance the belt's
        friction (:func:`drivers.sim.contact.push_hold`, Figs. 4.6-4.7). Where the belt
        pulls it away from the stop it slides along the fence without turning relative
        to it, and goes on sliding once it has left the stop (a part pushed away from
        the stops, as in the 1JOC's jogs, sticks and turns with the fence, as the fence
        friction of ch. 3 makes it). Quasi-statically the fence
        (normal force only) leaves the support friction no component along the fence:
        the part slides at ``u0 = omega h - v sin(phi)`` (h the height of its centre of
        mass above the fence, phi the fence angle; + toward the right stop), less the
        fence's Coulomb friction ``mu |omega s + v cos(phi)|`` (the normal speed relative
        to the belt), as a tilt's slide. Where the stop presses it but cannot balance
        the moment it turns off the edge at the stop (the twin's push-turned).
        """
        kin = b.kin
        side = b.stop
        if side is None and not b.sliding:
            return False  # pushed away from the stops: it sticks and turns with the fence
        if side is not None:
            sense = 1 if side == "right" else -1
            deg = round(sense * th0 / _DEG)
            hold = push_hold(kin.part, kin.flush[k] / _DEG, side, self._geometry(),
                             self._belt_set, deg)
            if hold == "held":
                b.sliding = False
                return False
            if hold == "turns":
                # It rolls over its vertex at the stop onto the next stable edge and is
                # pushed on, pressed against the fence and the stop (the twin's part
                # turns mid-push and stays on the fence).
                direction = -1 if side == "right" else 1
                turn = kin.tip_direction_at_stop(k, direction)
                tip = wrap_2pi(kin.tip_angle(k, turn) + turn * _TURN_AWAY_KICK_RAD)
                nk = kin.catch_result(tip)
                if nk is None or nk == k:
                    return False
                self._emit("turned_at_stop", b, edge=k, theta=tip)
                b.edge = b.last_edge = nk
                b.sliding = False
                theta = kin.flush[nk]
                self._emit("rested", b, edge=nk, theta=theta)
                s = self._clamp_stops(b, s, theta)
                self._place(b, s, theta, th1)
                return True
        u0 = omega * kin.radius(theta) - v * math.sin(th0)
        u = math.copysign(max(0.0, abs(u0) - self._mu * abs(omega * s + v * math.cos(th0))), u0)
        if u == 0.0 or (side is not None and (u > 0) == (side == "right")):
            b.sliding = False  # held by fence friction, or pressed into the stop
            return False
        if not b.sliding:
            b.sliding = True
            self._emit("slid_off_stop", b, edge=k)
        s = self._clamp_stops(b, s + u * dt, theta)
        self._place(b, s, theta, th1)
        return True

    def _turns_away(self, b: _Body, k: int) -> bool:
        """Failure injection: a tilt starting on a nearly unstable edge rolls the part."""
        rate = self._imp.turn_away_rate
        if rate <= 0:
            return False
        kin = b.kin
        if kin.margin_rad(k) >= self.params.nearly_unstable_deg * _DEG:
            return False
        if self._rng.random() >= rate:
            return False
        ccw = wrap_2pi(kin.tip_angle(k, +1) - kin.flush[k])
        cw = wrap_2pi(kin.flush[k] - kin.tip_angle(k, -1))
        self._tip(b, k, +1 if ccw <= cw else -1, "turned_away")
        return True

    def _tip(self, b: _Body, k: int, direction: int, kind: str) -> None:
        """Roll the part off stable edge k over the radius maximum on one side."""
        kin = b.kin
        th_f = self._f_true * _DEG
        ux, uy = math.cos(th_f), math.sin(th_f)
        s = (b.x - self._px) * ux + (b.y - self._py) * uy
        theta = wrap_2pi(kin.tip_angle(k, direction) + direction * _TURN_AWAY_KICK_RAD)
        b.mode, b.edge, b.sliding = "catching", None, False
        b.vertex = kin.support_vertex(theta)
        self._emit(kind, b, edge=k, theta=theta)
        s = self._clamp_stops(b, s, theta)
        self._place(b, s, theta, th_f)

    def _check_exit(self, b: _Body) -> None:
        """A part leaves by the rule both worlds share (:func:`drivers.world.belt_edge_crossed`:
        its centre of mass beyond a belt edge, wherever it is), or downstream when free
        and beyond the fence's reach."""
        edge = belt_edge_crossed(b.x, self.station.belt.width_mm)
        reason = None
        if edge is not None:
            reason = "off_belt"
        elif b.mode == "free" and b.y + b.kin.a < self._py - max(-self._left, self._right) - 1.0:
            reason = "downstream"
        if reason is None:
            return
        self._emit("exited", b, edge=b.last_edge, theta=b.phi)
        self._record_exit(Exit(
            time_s=self._t, part=b.kin.part.name, uid=b.uid, com_mm=(b.x, b.y),
            theta_deg=wrap_2pi(b.phi) / _DEG,
            last_edge=None if b.last_edge is None else b.kin.edge_indices(b.last_edge),
            reason=reason, belt_edge=edge, at_fence=b.mode != "free",
        ))
        self._bodies.remove(b)


class _ModeWatch:
    """:meth:`StationSimulator.watch_rest`: the part's mode says it at once."""

    __slots__ = ("_at_stop", "_sim")
    window_s = 0.0

    def __init__(self, sim: StationSimulator, at_stop: Stop | None) -> None:
        self._sim, self._at_stop = sim, at_stop

    def __call__(self) -> bool:
        st = self._sim.part_state()
        if st is None or st.mode != "resting":
            return False
        return self._at_stop is None or (not self._sim.fence_moving()
                                          and st.stop == self._at_stop)
