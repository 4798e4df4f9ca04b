"""The cycle model: how long one part takes on a station, by phase, and its physical bound.

For an :class:`~planning.orienting.execution.ExecutablePlan` on a station this module
follows each part from its release by the supply to the release of the next one
(a *cycle*; 60 over its mean is the station's parts per minute) through the phases

``arrival``
    the part drifts from the supply until the controller sees it on the curtain
    (``ARRIVAL_READS`` scans in a row);
``catch``
    it drifts on to the fence and turns until a stable edge is flush (Peshkin's
    sticking-slowest rate, as the station simulator turns parts:
    :func:`~planning.mechanics.timing.catch_path`); after a push, from the fence's
    return to 0 (it drifts from where the push left it);
``settle``
    the controller's wait beyond the physics: the reading unchanged since contact for
    :data:`~planning.mechanics.timing.SETTLE_S`, or for a reading the catch can also
    show while still turning, its hold
    (:func:`~planning.mechanics.timing.turning_holds`);
``sensing``
    ``SENSE_READS`` curtain reads ``SENSE_GAP_S`` apart;
``tilt``, ``slide``, ``push``, ``drop``
    each stable push: the fence tilts toward its stop, the controller waits for the
    slide (without stop sensors the worst case over the whole fence,
    ``Motion.slide_s``; with them until the eye at the stop fires: the part's actual
    slide, :func:`~planning.mechanics.timing.slide_done_s`, from where it rests to the
    stop, sliding from the moment the fence passes the friction angle), pushes to the
    action angle and returns to 0 (the part is released);
``eject``
    the plan's eject Motion (``ExecutablePlan.eject_motion``): ``stop``: tilt to the
    right stop, slide, swing to -90 deg, wait until the curtain is clear, let the part
    drift clear of the fence's sweep, home; ``release``: swing to -90 deg at once where
    the plan knows the part lies clear of the pivot, else tilt, slide until clear (cut
    short by the eye at the stop), back to 0 and swing;
``reject``
    the same to the left (the reject lane); a plan that runs as planned never rejects,
    so the reject is reported on its own (:attr:`CycleEstimate.reject_s`).

Three timings of the same plan:

* **expected**: the mean over arrivals, with the distribution the ``expected``
  objective uses (:mod:`planning.orienting.search.expected`): orientations uniform on
  the circle (each stable state weighted by its resting-range width), a reading
  uniform over a state's reading range, a nondeterministic action splitting equally
  over its outcomes, and parts equally likely; and over where along the fence the part
  arrives (:class:`Arrival`: uniform over a window, as the simulator's supply spawns
  parts);
* **worst**: the longest of those cycles (over an orientation grid, the ends and the
  middle of the arrival window, every outcome);
* **bound**: the physical lower bound of the same plan, expected over the same
  arrivals: the plan's motions at their speeds, no controller dead time (no polling,
  no settle or catch bound, no sensing time, no worst-case slide wait: slides as long
  as the part needs, each tilt the fastest of the prepared one and the shallower safe
  ones at faster speeds, ``Motion.faster``), the eject done once the part is out of the
  fence's reach and the fence home (the next part may then be released).

Assumptions (what the model leaves out): the centre of mass keeps its place along the
fence during a catch (exact on a frictionless fence; the simulator's sticking contact
moves it a few mm), a part released after a push keeps its orientation until it meets
the fence at 0 deg, device calls take no station time except the curtain reads
(``Controller.read_s``), and the imperfections of a real station (belt ripple, angle
errors, short catches) are off.

Angles in degrees, lengths mm, durations station seconds.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from planning.errors import PlanningError
from planning.mechanics.peshkin import circumscribing_radius_mm
from planning.mechanics.push import diameter_function
from planning.mechanics.station import StationGeometry, check_quantities, quantity
from planning.mechanics.timing import (
    ARRIVAL_READS,
    POLL_S,
    SENSE_GAP_S,
    SENSE_READS,
    SETTLE_S,
    catch_path,
    drift_clear_s,
    slide_done_s,
)
from planning.mechanics.workspace import Workspace, hull_extent_mm
from planning.orienting.execution import ExecutablePlan, Motion
from planning.orienting.plan import Act, Branch, Goal, Node
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = [
    "PHASES",
    "Arrival",
    "Controller",
    "CycleEstimate",
    "CycleTime",
    "arrival_distance_mm",
    "arrival_window_mm",
    "cycle_estimates",
    "cycle_of_arrival",
]

#: The phases of a cycle, in the order a part meets them.
PHASES = ("arrival", "catch", "settle", "sensing", "tilt", "slide", "push", "drop",
          "eject", "reject")
#: How the part leaves at its goal (``[station] eject``).
#: The fence's swing out of the part's way when it leaves, deg from 0.
_SWING_DEG = 90.0
_P = {name: k for k, name in enumerate(PHASES)}
#: Orientation offsets tried when a catch starts balanced exactly on a vertex, deg.
_OFFSETS_DEG = (0.0, 1e-3, -1e-3, 0.1, -0.1)


def arrival_window_mm(part: Part, station: StationGeometry, *,
                      margin_mm: float = 2.0) -> tuple[float, float]:
    """Where along the fence (from the pivot, the fence at 0 deg) parts arrive: the
    centre of mass lies uniformly in this window, which keeps the part (its
    circumscribing radius) ``margin_mm`` from the stops and the belt edges.

    The rule of the station simulator's supply (``drivers.sim``, ``[sim]
    lateral_margin_mm``).

    Raises
    ------
    ValueError
        The part cannot arrive in front of the fence.
    """
    f, half = station.fence, 0.5 * station.belt.width_mm
    px = float(f.pivot_mm[0])
    m = margin_mm + circumscribing_radius_mm(part)
    lo = max(f.left_mm + m, -half + m - px)
    hi = min(f.right_mm - m, half - m - px)
    if hi < lo:
        raise ValueError(
            f"part {part.name!r} (radius {m - margin_mm:.1f} mm about its centre of mass) "
            f"cannot arrive in front of the fence: the fence spans x = "
            f"[{px + f.left_mm:.1f}, {px + f.right_mm:.1f}] mm and the belt "
            f"[{-half:.1f}, {half:.1f}] mm")
    return lo, hi


def arrival_distance_mm(part: Part, station: StationGeometry, distance_mm: float) -> float:
    """How far upstream of the pivot a released part's centre of mass starts: at least
    ``distance_mm`` and beyond everything the fence can sweep (its reach plus the part's
    radius plus 1 mm), so that a swinging fence never meets an arriving part (the rule
    of the simulator's supply, ``[sim] spawn_distance_mm``)."""
    f = station.fence
    return max(distance_mm, max(-f.left_mm, f.right_mm) + circumscribing_radius_mm(part) + 1.0)


@dataclass(frozen=True, slots=True)
class Arrival:
    """Where the supply releases parts (a model input).

    Attributes
    ----------
    distance_mm : float
        Requested release distance upstream of the pivot (``[sim] spawn_distance_mm``;
        :func:`arrival_distance_mm` makes it clear of the fence's reach).
    margin_mm : float
        Clearance of the arrival window (:func:`arrival_window_mm`, ``[sim]
        lateral_margin_mm``).
    window_mm : (float, float) or None
        The window along the fence from the pivot, mm; None: :func:`arrival_window_mm`.
    """

    distance_mm: float = quantity(120.0, gt=0.0, unit="mm")
    margin_mm: float = quantity(2.0, ge=0.0, unit="mm")
    window_mm: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        check_quantities(self)
        if self.window_mm is not None and not (
                len(self.window_mm) == 2 and all(math.isfinite(v) for v in self.window_mm)
                and self.window_mm[0] <= self.window_mm[1]):
            raise ValueError(f"Arrival.window_mm: expected (lo, hi) with lo <= hi, "
                             f"got {self.window_mm!r}")

    def window(self, part: Part, station: StationGeometry) -> tuple[float, float]:
        return (self.window_mm if self.window_mm is not None
                else arrival_window_mm(part, station, margin_mm=self.margin_mm))


@dataclass(frozen=True, slots=True)
class Controller:
    """How the controller executes the plan (a model input; defaults: today's daemon).

    Attributes
    ----------
    stop_sensors : bool
        A photo-eye at each stop: the controller moves on when it fires (the actual
        slide), instead of waiting ``Motion.slide_s`` after each tilt.
    read_s : float
        Station seconds one curtain read takes (a scan; on a simulated station with the
        ``sim`` curtain its ``scan_interval_ms`` times the time scale).
    move_s : float
        Station seconds each fence move takes beyond its travel (until the controller
        sees it done: on the ``sim`` fence backend half its poll interval times the
        time scale).
    """

    stop_sensors: bool = False
    read_s: float = quantity(0.0, ge=0.0, unit="s")
    move_s: float = quantity(0.0, ge=0.0, unit="s")

    def __post_init__(self) -> None:
        check_quantities(self)
        if not isinstance(self.stop_sensors, bool):
            raise ValueError(f"Controller.stop_sensors: expected a bool, "
                             f"got {self.stop_sensors!r}")


@dataclass(frozen=True, slots=True)
class CycleTime:
    """One cycle (or the mean of many) by phase.

    Attributes
    ----------
    phases_s : mapping of str to float
        Station seconds in each phase of :data:`PHASES`.
    """

    phases_s: Mapping[str, float]

    @property
    def total_s(self) -> float:
        """The whole cycle, from one part's release to the next one's."""
        return float(sum(self.phases_s.values()))

    @property
    def in_hand_s(self) -> float:
        """From the moment the controller sees the part to its eject done (the daemon's
        ``cycle_s`` of a finished part)."""
        return self.total_s - self.phases_s["arrival"]

    @property
    def parts_per_min(self) -> float:
        return 60.0 / self.total_s if self.total_s > 0 else math.inf

    def to_dict(self) -> dict[str, object]:
        return {"cycle_s": round(self.total_s, 3), "parts_per_min": round(self.parts_per_min, 4),
                "phases_s": {k: round(v, 3) for k, v in self.phases_s.items()}}

    @classmethod
    def of(cls, vec: NDArray[np.float64]) -> CycleTime:
        return cls({name: float(vec[k]) for k, name in enumerate(PHASES)})


@dataclass(frozen=True, slots=True)
class CycleEstimate:
    """The cycle of one part type under a plan on a station.

    Attributes
    ----------
    part : str
    expected, worst, bound : CycleTime
        The mean cycle, the longest, and the physical lower bound of the mean.
    reject_s : float
        The longest reject (a part sent down the reject lane after the first sensing).
    controller : Controller
    eject : {"stop", "release"}
        The plan's eject mode (``ExecutablePlan.eject``).
    """

    part: str
    expected: CycleTime
    worst: CycleTime
    bound: CycleTime
    reject_s: float
    controller: Controller = field(default_factory=Controller)
    eject: str = "stop"

    def to_dict(self) -> dict[str, object]:
        return {"expected": self.expected.to_dict(), "worst": self.worst.to_dict(),
                "bound": self.bound.to_dict(), "reject_s": round(self.reject_s, 3),
                "stop_sensors": self.controller.stop_sensors,
                "eject": self.eject}


# ---------------------------------------------------------------------- catches

@dataclass(frozen=True, slots=True)
class _Catch:
    turn_s: float  # contact to the stable edge flush
    last_change_s: float  # contact to the last change of the curtain reading
    theta_deg: float  # the orientation it rests at, [0, 360)
    reading: int  # the curtain reading at rest


@functools.lru_cache(maxsize=65536)
def _catch(part: Part, theta_deg: float, belt_speed_mm_s: float, curtain: Curtain) -> _Catch:
    for off in _OFFSETS_DEG:
        try:
            times, th = catch_path(part, theta_deg + off, belt_speed_mm_s, samples=60)
            break
        except PlanningError:  # balanced exactly on a vertex: take it a hair off
            continue
    else:  # pragma: no cover - a vertex balance is a single orientation
        raise PlanningError(f"part {part.name!r}: no catch near {theta_deg:g} deg settles")
    r = curtain.reading(diameter_function(part, th % 360.0))
    changed = np.flatnonzero(r != r[-1])
    last = float(times[changed[-1] + 1]) if changed.size else 0.0
    return _Catch(float(times[-1]), last, float(th[-1] % 360.0), int(r[-1]))


def _hull_y(part: Part, theta_deg: float) -> tuple[float, float]:
    """Lowest and highest y of the hull about the centre of mass at ``theta_deg``."""
    _, _, lo, hi = hull_extent_mm(part, float(theta_deg))
    return lo, hi


# ---------------------------------------------------------------------- the walk

Paths = list[tuple[float, NDArray[np.float64]]]


class _Walk:
    """One plan on one station under one timing (``bound`` or the controller's)."""

    def __init__(self, ex: ExecutablePlan, curtain: Curtain, station: StationGeometry,
                 controller: Controller, arrival: Arrival, *, bound: bool,
                 nominal: bool, supports: int) -> None:
        self.ex, self.curtain, self.station = ex, curtain, station
        self.c, self.arrival, self.bound, self.nominal = controller, arrival, bound, nominal
        self.ws = Workspace(station, supports=supports)
        self.v = station.belt.speed_mm_s
        f = station.fence
        self.reach = max(-f.left_mm, f.right_mm)
        self.poll = POLL_S + controller.read_s
        self.move_s = 0.0 if bound else controller.move_s
        self.size = max(p.size_mm for p in ex.parts)
        self.model = ex.model
        self._memo: dict[tuple[int, int, float], Paths] = {}

    # -- helpers -------------------------------------------------------------------

    def vec(self, **phases: float) -> NDArray[np.float64]:
        out = np.zeros(len(PHASES))
        for k, x in phases.items():
            out[_P[k]] += x
        return out

    def state_at(self, part: Part, theta_deg: float) -> int:
        best, arg = math.inf, -1
        for s, st in enumerate(self.model.states):
            if st.part != part.name:
                continue
            d = abs((st.theta_deg - theta_deg + 180.0) % 360.0 - 180.0)
            if d < best:
                best, arg = d, s
        return arg

    def sensing(self) -> float:
        if self.bound:
            return 0.0
        return SENSE_READS * self.c.read_s + (SENSE_READS - 1) * SENSE_GAP_S

    def branches(self, node: Node, s: int, reading: int) -> list[tuple[float, Branch]]:
        """The branches a state takes, with their probabilities: the nominal reading (a
        single arrival), or uniform over the state's reading range (the expectation)."""
        if self.nominal:
            return [(1.0, node.branch_for(reading))]
        lo, hi = self.model.states[s].reading
        out = []
        for b in node.branches:
            if b.reading is None:
                return [(1.0, b)]
            r0, r1 = max(lo, b.reading[0]), min(hi, b.reading[1])
            if r0 <= r1:
                out.append(((r1 - r0 + 1) / (hi - lo + 1), b))
        return out

    def settle(self, catch: _Catch, contact_s: float, holds: Mapping[int, float],
               start_s: float) -> tuple[float, float]:
        """(catch, settle) phases from ``start_s`` (the controller starts watching) for a
        part touching the fence at ``contact_s`` (same origin): the controller trusts
        the reading once it has stayed unchanged since contact for ``SETTLE_S`` or, for
        a reading the catch can hold while still turning, its hold (``holds``:
        :func:`~planning.mechanics.timing.turning_holds`)."""
        rest = contact_s + catch.turn_s
        if self.bound:
            return rest - start_s, 0.0
        hold = catch.last_change_s + max(SETTLE_S, holds.get(catch.reading, 0.0))
        done = contact_s + hold + 0.5 * self.poll
        end = min(rest, done)
        return end - start_s, done - end

    def slide(self, m: Motion, distance_mm: float, then_deg: float | None = None, *,
              halts: bool = True) -> tuple[float, float, float]:
        """(tilt, slide wait, fence angle at the end) of the tilt before a push to
        ``then_deg`` (None: the swing away of an eject), the part ``distance_mm`` from its
        stop. With stop sensors (and in the bound) a part that reaches the stop while the
        fence still tilts halts it there (``halts``: the daemon's pushes and stop ejects
        do; a release's slide does not). The controller tilts as prepared; the bound
        takes the fastest of the prepared tilt and the shallower ones at faster speeds
        (``Motion.faster``), push or swing included."""
        f = self.station.fence
        if not self.bound and not self.c.stop_sensors:
            return abs(m.tilt_deg - f.home_deg) / m.tilt_speed_dps + self.move_s, \
                m.slide_s, m.tilt_deg
        late = 0.0 if self.bound else 0.5 * self.poll
        best: tuple[float, float, float, float] | None = None
        for t in ((m, *m.faster) if self.bound else (m,)):
            tilt = abs(t.tilt_deg - f.home_deg) / t.tilt_speed_dps + self.move_s
            done = slide_done_s(distance_mm, t.tilt_deg, t.tilt_speed_dps, self.v, f.friction)
            if halts and done + late < tilt:
                phase, wait = done + late, 0.0
                angle = math.copysign(t.tilt_speed_dps * (done + late), t.tilt_deg)
            else:
                phase, wait, angle = tilt, max(0.0, done - tilt) + late, t.tilt_deg
            after = (abs(then_deg - angle) / f.push_speed_dps if then_deg is not None
                     else (_SWING_DEG - abs(angle)) / f.drop_speed_dps)
            if best is None or phase + wait + after < best[0]:
                best = (phase + wait + after, phase, wait, angle)
        assert best is not None
        return best[1], best[2], best[3]

    def out_of_reach_s(self, com: NDArray[np.float64]) -> float:
        """From its release, how long a free part takes to drift out of the fence's reach."""
        return self.ws.out_of_reach_s(com, self.size)

    # -- root ----------------------------------------------------------------------

    def arrival_paths(self, part: Part, theta0_deg: float, x_mm: float) -> Paths:
        v, top = self.v, self.curtain.top_mm
        dist = arrival_distance_mm(part, self.station, self.arrival.distance_mm)
        low, _ = _hull_y(part, theta0_deg)
        contact = (dist + low) / v  # from the release
        if self.bound:  # the phases split where the part enters the curtain
            seen = max(0.0, (dist + low - top) / v)
        else:
            seen = max(0.0, (dist + low - top) / v) + 0.5 * self.poll + \
                (ARRIVAL_READS - 1) * self.poll
        c = _catch(part, round(theta0_deg, 6), v, self.curtain)
        s = self.state_at(part, c.theta_deg)
        catch, settle = self.settle(c, contact - seen, self.ex.holds_at(self.ex.plan.root),
                                    0.0)
        head = self.vec(arrival=seen, catch=catch, settle=settle, sensing=self.sensing())
        return [(w, head + tail) for w, tail in self.node(self.ex.plan.root, s, c.reading, x_mm)]

    # -- steps ---------------------------------------------------------------------

    def node(self, node: Node, s: int, reading: int, s_mm: float) -> Paths:
        out: Paths = []
        for w, branch in self.branches(node, s, reading):
            for w2, vec in self.step(branch, s, s_mm):
                out.append((w * w2, vec))
        return out

    def step(self, branch: Branch, s: int, s_mm: float) -> Paths:
        step = branch.then
        key = (id(branch), s, round(s_mm, 2))
        got = self._memo.get(key)
        if got is None:
            got = self._memo[key] = (
                self.leave(self.ex.eject_motion(branch), s, s_mm, "eject")
                if isinstance(step, Goal) else self.act(step, s, s_mm))
        return got

    def act(self, step: Act, s: int, s_mm: float) -> Paths:
        st = self.model.states[s]
        part = self.ex.part(st.part)
        m = self.ex.motion(step)
        f, v = self.station.fence, self.v
        a = step.action_deg
        side = "right" if m.tilt_deg < 0 else "left"
        _, com = self.ws.at_stop_mm(part, st.theta_deg, side)
        tilt, slide, angle = self.slide(m, abs(float(com[0]) - s_mm), a)
        push = abs(a - angle) / f.push_speed_dps + self.move_s
        drop = abs(a) / f.drop_speed_dps + self.move_s
        # Released at a: it drifts down onto the fence at 0 (after the fence is back).
        (cx,), (cy,) = (arr[:, 0] for arr in self.ws.world_mm(com[None, :], np.array([a])))
        py = float(f.pivot_mm[1])
        low, _ = _hull_y(part, st.theta_deg + a)
        contact = max(drop, (cy + low - py) / v)  # from the start of the drop
        c = _catch(part, round((st.theta_deg + a) % 360.0, 6), v, self.curtain)
        catch, settle = self.settle(c, contact - drop, self.ex.holds_at(step.next), 0.0)
        head = self.vec(tilt=tilt, slide=slide, push=push, drop=drop, catch=catch,
                        settle=settle, sensing=self.sensing())
        landing = cx - float(f.pivot_mm[0])
        mask = self.model.outcome_masks_at([s], a)[0]
        outs = [t for t in range(len(self.model.states)) if mask >> t & 1]
        if self.nominal or not outs:  # one arrival: its catch says where it rests
            outs = [self.state_at(part, c.theta_deg)]
        out: Paths = []
        for t in outs:
            reading = c.reading if len(outs) == 1 else int(np.mean(self.model.states[t].reading))
            for w, vec in self.node(step.next, t, reading, landing):
                out.append((w / len(outs), head + vec))
        return out

    def leave(self, m: Motion, s: int, s_mm: float, phase: str) -> Paths:
        """Eject (right stop, -90 deg) or reject (left stop, +90 deg)."""
        st = self.model.states[s]
        part = self.ex.part(st.part)
        f, v = self.station.fence, self.v
        side = "right" if m.tilt_deg < 0 else "left"
        tilt = slide = back = 0.0
        angle = 0.0
        com = np.array([s_mm, -_hull_y(part, st.theta_deg)[0]])  # resting where it is
        if m.tilt_deg:
            _, at_stop = self.ws.at_stop_mm(part, st.theta_deg, side)
            distance = abs(float(at_stop[0]) - s_mm)
            if self.ex.eject == "release" and phase == "eject":  # (a reject: as "stop")
                # the slide that carries the part clear of the pivot (m.slide_s after the
                # tilt), cut short by the eye at the stop; the bound: the slide needed
                tilt, to_stop, _ = self.slide(m, distance, halts=False)
                if self.bound:
                    slide = min(to_stop, m.slide_s)
                else:
                    slide = min(to_stop, m.slide_s) if self.c.stop_sensors else m.slide_s
                if slide >= to_stop:
                    com = at_stop
                angle = m.tilt_deg
            else:
                tilt, slide, angle = self.slide(m, distance, halts=phase == "eject")
                if phase == "reject" and not self.bound:  # the daemon's rejects are blind
                    tilt = abs(m.tilt_deg) / m.tilt_speed_dps + self.move_s
                    slide, angle = m.slide_s, m.tilt_deg
                com = at_stop
            if m.return_dps is not None:  # a release: back to 0 before the swing
                back = abs(m.tilt_deg) / m.return_dps + self.move_s
                angle = 0.0
        tilt += back
        (cx,), (cy,) = (arr[:, 0] for arr in self.ws.world_mm(com[None, :], np.array([angle])))
        swing = (_SWING_DEG - abs(angle)) / f.drop_speed_dps + self.move_s
        home = (_SWING_DEG + abs(f.home_deg)) / f.drop_speed_dps + self.move_s
        if self.bound:
            rest = max(self.out_of_reach_s(np.array([cx, cy])), swing + home)
        else:
            _, high = _hull_y(part, st.theta_deg + angle)
            py = float(f.pivot_mm[1])
            clear = max(0.0, (cy + high - py - self.curtain.first_beam_mm) / v)
            wait = max(0.0, clear - swing) + 0.5 * self.poll
            if m.clear_s is not None:  # known at its stop: until it is out of reach
                rest = swing + max(wait, m.clear_s - swing + 0.5 * self.poll) + home
            else:
                rest = swing + wait + drift_clear_s(self.station, self.curtain) + home
        return [(1.0, self.vec(**{phase: tilt + slide + rest}))]


# ---------------------------------------------------------------------- public API

def cycle_of_arrival(ex: ExecutablePlan, curtain: Curtain, station: StationGeometry, *,
                     part: str, theta_deg: float, x_mm: float,
                     controller: Controller | None = None, arrival: Arrival | None = None,
                     bound: bool = False, supports: int = 50) -> CycleTime:
    """The cycle of one arrival: ``part`` released at orientation ``theta_deg`` with its
    centre of mass ``x_mm`` along the fence from the pivot (the controller's timing, or
    the physical ``bound``). The reading is the nominal one (the simulator's, without
    noise); a nondeterministic action is averaged over its outcomes."""
    walk = _Walk(ex, curtain, station, controller or Controller(), arrival or Arrival(),
                 bound=bound, nominal=True, supports=supports)
    paths = walk.arrival_paths(ex.part(part), float(theta_deg), float(x_mm))
    return CycleTime.of(sum((w * vec for w, vec in paths), np.zeros(len(PHASES))))


def cycle_estimates(ex: ExecutablePlan, curtain: Curtain, station: StationGeometry, *,
                    controller: Controller | None = None, arrival: Arrival | None = None,
                    grid_deg: float = 2.0, positions: int = 9,
                    supports: int = 50) -> dict[str, CycleEstimate]:
    """Expected, worst and bound cycle of every part type of ``ex``.

    Parameters
    ----------
    ex : ExecutablePlan
        Prepared for ``station`` (:func:`~planning.orienting.execution.prepare_plan`).
    curtain : Curtain
    station : StationGeometry
    controller : Controller, keyword-only, optional
        Stop sensors and timing (default: today's daemon, no stop sensors); the eject
        mode is the plan's (``ex.eject``).
    arrival : Arrival, keyword-only, optional
        Where the supply releases parts (default: the simulator's defaults).
    grid_deg : float, keyword-only
        Arrival orientations: every ``grid_deg``, half a step off 0.
    positions : int, keyword-only
        Arrival positions along the window (evenly, both ends included; >= 1).
    supports : int, keyword-only
        As for ``prepare_plan``.

    Returns
    -------
    dict of str to CycleEstimate
        By part name.
    """
    if not (math.isfinite(grid_deg) and 0.0 < grid_deg <= 90.0):
        raise ValueError(f"grid_deg: expected in (0, 90], got {grid_deg!r}")
    if isinstance(positions, bool) or not isinstance(positions, int) or positions < 1:
        raise ValueError(f"positions: expected an int >= 1, got {positions!r}")
    controller = controller or Controller()
    arrival = arrival or Arrival()
    walks = {b: _Walk(ex, curtain, station, controller, arrival, bound=b, nominal=False,
                      supports=supports) for b in (False, True)}
    thetas = (np.arange(round(360.0 / grid_deg)) + 0.5) * (360.0 / round(360.0 / grid_deg))
    out: dict[str, CycleEstimate] = {}
    for part in ex.parts:
        lo, hi = arrival.window(part, station)
        xs = np.linspace(lo, hi, positions) if positions > 1 else np.array([0.5 * (lo + hi)])
        mean = {b: np.zeros(len(PHASES)) for b in walks}
        worst: NDArray[np.float64] | None = None
        n = thetas.size * xs.size
        for th in thetas.tolist():
            for x in xs.tolist():
                for b, walk in walks.items():
                    paths = walk.arrival_paths(part, th, x)
                    mean[b] += sum((w * vec for w, vec in paths), np.zeros(len(PHASES))) / n
                    if not b:
                        for _, vec in paths:
                            if worst is None or vec.sum() > worst.sum():
                                worst = vec
        assert worst is not None
        out[part.name] = CycleEstimate(
            part=part.name, expected=CycleTime.of(mean[False]), worst=CycleTime.of(worst),
            bound=CycleTime.of(mean[True]), reject_s=_reject_s(walks[False], part, xs.tolist()),
            controller=controller, eject=ex.eject)
    return out


def _reject_s(walk: _Walk, part: Part, xs: Sequence[float]) -> float:
    """The longest reject lane leave of the part's states, from the arrival window."""
    worst = 0.0
    for s, st in enumerate(walk.model.states):
        if st.part != part.name:
            continue
        for x in (xs[0], xs[-1]):
            for _, vec in walk.leave(walk.ex.reject, s, float(x), "reject"):
                worst = max(worst, float(vec.sum()))
    return worst
