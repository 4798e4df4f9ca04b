"""How a station executes a plan: the motions and waits behind every plan step.

A plan (``celld.plan/1``) says what to do (read, branch, turn by alpha, stop at the
goal); this module works out how, for one station, by walking the plan over the
orienting model so that every node knows the stable states the part may be in:

* **Catch wait** before each sensing node: the part drifts into the fence and turns
  until a stable edge is flush. After an action the orientations at first contact are
  known (each possible state's theta plus alpha, +-1 degree), so the wait is the
  Peshkin catch distance (thesis App. A, sticking-slowest, with the thesis's safety
  factor 1.15) over the belt speed, the largest over those orientations. At the root
  the orientation is unknown and the worst case is unbounded near balance points, so
  the daemon waits for the curtain reading to stay unchanged for :data:`SETTLE_S`
  after contact, and for a reading a catch can hold that long while still turning
  (:func:`slow_readings`) until the worst case over a grid (``root_catch_cap_s``).
* **Tilt** before each stable push: toward the stop the push needs (clockwise, to the
  right stop, for alpha >= 0; §4.2.2), by at most 45 degrees and at most 90 % of the
  maximum tilt angle of every possible state *while the fence is still tilting*
  (:func:`drivers.twin.limits.max_tilt_moving_deg`): a part reaching the stop
  mid-tilt is carried by the turning fence, which tips it at angles well below the
  still-fence limit of Fig. 4.3 (the twin shows it at 6 deg/s; §4.3). The tilt must
  exceed the fence's friction angle or the part would not slide (then the plan cannot
  run here and :class:`NotExecutable` says why). With fence friction ``mu`` the part
  slides along the fence at ``v (sin tau - mu cos tau)`` (belt drag against the
  friction cone, as ``drivers.sim`` moves it), so the slide to the stop takes at most
  ``L / (v (sin tau - mu cos tau))``. The moving-fence limit rises as the fence turns
  slower, and a tilt just above the friction angle slides for minutes (the bracket's
  270 deg state: 9.9 deg at 6 deg/s, a 529 s slide on the default station), so each tilt
  is made at the configured ``tilt_speed_dps`` or a fraction of it
  (:data:`TILT_SPEED_FRACTIONS`), whichever gives the shortest tilt plus slide (the same
  state at 3 deg/s: 23.4 deg, 56 s).
* **Eject** at the goal (to the right stop, then the fence swings to -90 degrees and
  the part leaves downstream) and **reject** (to the left stop and +90 degrees: the
  reject lane) use the tilt of the goal state, or of every state for a reject.

All durations are station seconds. The annotations are computed once per plan, in the
planning worker thread, and cached in memory with the plan.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar

from celld.devices import twin_station_from_config
from drivers.twin.limits import max_tilt_moving_deg
from drivers.twin.station import TwinStation
from planning.mechanics.station import Belt, Fence
from planning.orienting.build import build_model
from planning.mechanics.contact import settle_on_fence
from planning.errors import PlanningError
from planning.mechanics.push import diameter_function
from planning.orienting.model import OrientingModel
from planning.part import Part
from planning.mechanics.peshkin import SAFETY_FACTOR, catch_distance_mm, circumscribing_radius_mm
from planning.orienting.plan import Act, Goal, Node, Plan
from planning.orienting.sensor import Curtain

__all__ = [
    "MAX_TILT_DEG",
    "TILT_SAFETY",
    "TILT_SPEED_FRACTIONS",
    "ExecutablePlan",
    "Motion",
    "NotExecutable",
    "prepare_plan",
    "slide_time_s",
    "slow_readings",
]

#: Tilts never exceed this (the thesis experiments used small tilts).
MAX_TILT_DEG = 45.0
#: Tilts stay below this fraction of every possible state's moving-fence tilt limit.
TILT_SAFETY = 0.9
#: Tilt speeds tried, as fractions of ``[fence].tilt_speed_dps`` (fastest first).
TILT_SPEED_FRACTIONS = (1.0, 0.5, 0.25)
#: A catch counts as done once the reading stayed the same this long after contact.
SETTLE_S = 3.0
#: Orientation error allowed around each commanded action when bounding catch times.
ACTION_ERROR_DEG = 1.0
_ROOT_GRID = 180


class NotExecutable(PlanningError):
    """A plan that this station's hardware cannot execute (e.g. friction too high)."""


@dataclass(frozen=True, slots=True)
class Motion:
    """The motions of one stable push (or of the eject / reject).

    Attributes
    ----------
    tilt_deg : float
        Signed fence angle of the tilt (< 0: clockwise, part to the right stop).
    tilt_speed_dps : float
        Fence speed of the tilt (at most ``[fence].tilt_speed_dps``).
    slide_s : float
        Longest time the part needs to slide to the stop at that tilt.
    action_deg : float or None
        The stable push (fence angle), None for eject / reject.
    catch_s : float
        Catch wait after the push (before the next sensing), station seconds.
    """

    tilt_deg: float
    tilt_speed_dps: float
    slide_s: float
    action_deg: float | None
    catch_s: float

    @property
    def tilt_s(self) -> float:
        """Fence travel of the tilt plus the longest slide to the stop, seconds."""
        return abs(self.tilt_deg) / self.tilt_speed_dps + self.slide_s


@dataclass(frozen=True, slots=True, eq=False)
class ExecutablePlan:
    """A plan with the station's motions for each of its steps.

    ``motions`` maps ``id(step)`` of every Act and Goal of ``plan`` to its Motion;
    ``states`` maps ``id(node)`` to the model states possible there.
    ``root_catch_cap_s`` bounds the first catch (Peshkin, from every orientation of a
    2 degree grid); ``slow_readings`` (:func:`slow_readings`) are the readings a catch
    can hold for :data:`SETTLE_S` before the part rests elsewhere: a steady one of them
    at the root is trusted only after ``root_catch_cap_s``.
    """

    plan: Plan
    parts: tuple[Part, ...]
    model: OrientingModel
    root_catch_cap_s: float
    slow_readings: frozenset[int]
    reject: Motion
    motions: dict[int, Motion]
    states: dict[int, frozenset[int]]

    def motion(self, step: Act | Goal) -> Motion:
        return self.motions[id(step)]

    @property
    def label(self) -> str:
        return "+".join(p.name for p in self.parts)

    def part(self, name: str) -> Part:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(name)


class _TiltLimits:
    """Moving-fence tilt limits per (state, direction, tilt speed), computed once per plan."""

    def __init__(self, model: OrientingModel, parts: dict[str, Part], twin_station: Any) -> None:
        self._model = model
        self._parts = parts
        self._station = twin_station
        self._memo: dict[tuple[int, int, float], float] = {}

    def state_deg(self, s: int, direction: int, speed_dps: float) -> float:
        key = (s, direction, speed_dps)
        if key not in self._memo:
            st = self._model.states[s]
            side = "right" if direction < 0 else "left"  # clockwise tilt: right stop
            station = self._station.with_(tilt_speed_dps=speed_dps)
            self._memo[key] = max_tilt_moving_deg(self._parts[st.part], st.theta_deg, side,
                                                  station)
        return self._memo[key]

    def limit_deg(self, states: Iterable[int], direction: int, speed_dps: float) -> float:
        """At most MAX_TILT_DEG and 90 % of every state's moving-fence limit."""
        lim = MAX_TILT_DEG
        for s in states:
            lim = min(lim, TILT_SAFETY * self.state_deg(s, direction, speed_dps))
        return lim


def slide_time_s(length_mm: float, belt_speed_mm_s: float, tilt_deg: float,
                 friction: float) -> float:
    """Longest slide along a fence tilted by ``tilt_deg`` to its stop, seconds.

    The belt drags the part at ``v``; the fence's normal force and Coulomb friction
    ``mu`` leave it sliding along the fence at ``v (sin tau - mu cos tau)``.

    Raises
    ------
    ValueError
        When the tilt does not exceed the friction angle (the part does not slide).
    """
    tau = math.radians(abs(tilt_deg))
    speed = belt_speed_mm_s * (math.sin(tau) - friction * math.cos(tau))
    if speed <= 0.0:
        raise ValueError(f"tilt {tilt_deg:g} deg does not exceed the friction angle "
                         f"({math.degrees(math.atan(friction)):.1f} deg)")
    return length_mm / speed


def slow_readings(parts: Sequence[Part], curtain: Curtain, belt_speed_mm_s: float, *,
                  settle_s: float = SETTLE_S, grid_deg: float = 0.5,
                  samples: int = 160) -> frozenset[int]:
    """Readings a catch can show unchanged for ``settle_s`` or longer before the part
    rests on an edge with another reading.

    Each part is caught from every orientation of a ``grid_deg`` grid (half a step off
    0) at Peshkin's sticking-slowest rate (:mod:`planning.mechanics.peshkin`, no safety factor:
    the slowest turn), sampled evenly in time, its height read by the curtain with its
    noise. Two kinds of reading come out: those near a radius maximum, where the turn
    starts arbitrarily slowly, and those where the height itself is stationary while
    the part turns (a maximum or minimum of the height, passed slowly). The station
    simulator, which turns parts at the same rate, sensed 2.7 % of random trapezoid
    arrivals mid-catch with a plain 3 s steadiness test, each time at a reading of this
    set. Why not a library: no package models the quasistatic catch.

    Per part it is memoised (by content): stations of a cell that feed the same parts
    compute it once.
    """
    out: set[int] = set()
    for part in parts:
        out |= _part_slow_readings(part, curtain, belt_speed_mm_s, settle_s, grid_deg,
                                   samples)
    return frozenset(out)


@functools.lru_cache(maxsize=256)
def _part_slow_readings(part: Part, curtain: Curtain, belt_speed_mm_s: float,
                        settle_s: float, grid_deg: float, samples: int) -> frozenset[int]:
    out: set[int] = set()
    a = circumscribing_radius_mm(part)
    for k in range(round(360.0 / grid_deg)):
        theta0 = (k + 0.5) * grid_deg
        try:
            segs = settle_on_fence(part, (0.0, 0.0, theta0)).segments
        except PlanningError:  # balanced exactly on a vertex: not on this grid
            continue
        th, t = [np.array([theta0])], [np.array([0.0])]
        theta, t0 = theta0, 0.0
        for seg in segs:
            c = min(seg.c_mm, a)
            u0 = math.log(math.tan(math.radians(seg.beta_start_deg) / 2))
            u1 = math.log(math.tan(math.radians(seg.beta_end_deg) / 2))
            u = np.linspace(u0, u1, samples)[1:]  # evenly in time
            beta = np.degrees(2.0 * np.arctan(np.exp(u)))
            th.append(theta + math.copysign(1.0, seg.rotation_deg) * (beta - seg.beta_start_deg))
            t.append(t0 + (a * a + c * c) / (c * belt_speed_mm_s) * (u - u0))
            theta, t0 = float(th[-1][-1]), float(t[-1][-1])
        times = np.concatenate(t)
        d = diameter_function(part, np.concatenate(th) % 360.0)
        lo = curtain.reading(d - curtain.noise_mm)
        hi = curtain.reading(d + curtain.noise_mm)
        final = range(int(lo[-1]), int(hi[-1]) + 1)
        for r in range(int(lo.min()), int(hi.max()) + 1):
            if r in final or r in out:
                continue
            shown = np.concatenate(([False], (lo <= r) & (r <= hi), [False]))
            edges = np.flatnonzero(shown[1:] != shown[:-1])  # run starts, run ends
            starts, ends = edges[0::2], edges[1::2] - 1
            if np.any(times[ends] - times[starts] >= settle_s):
                out.add(r)
    return frozenset(out)


def _catch_s(model: OrientingModel, parts: dict[str, Part], states: Iterable[int],
             action_deg: float, belt: Belt) -> float:
    worst = 0.0
    for s in states:
        st = model.states[s]
        for d in (-ACTION_ERROR_DEG, 0.0, ACTION_ERROR_DEG):
            try:
                c = catch_distance_mm(parts[st.part], st.theta_deg + action_deg + d,
                                      safety_factor=SAFETY_FACTOR)
            except PlanningError:  # balanced on a vertex: the plan avoids these
                continue
            worst = max(worst, c.distance_mm)
    return worst / belt.speed_mm_s


def _outcome(model: OrientingModel, s: int, alpha: float) -> frozenset[int]:
    for r in model.action_ranges[s]:
        if r.lo_deg < alpha < r.hi_deg:
            return r.outcome
    # On a range boundary: both neighbours are possible.
    out: set[int] = set()
    for r in model.action_ranges[s]:
        if r.lo_deg <= alpha <= r.hi_deg:
            out |= r.outcome
    return frozenset(out)


def prepare_plan(
    plan: Plan,
    parts: Sequence[Part],
    curtain: Curtain,
    fence: Fence,
    belt: Belt,
    *,
    min_action_range_deg: float = 5.0,
    twin: TwinStation | None = None,
) -> ExecutablePlan:
    """Annotate ``plan`` with this station's motions and waits.

    Parameters
    ----------
    twin : drivers.twin.station.TwinStation or None, keyword-only
        The station's ``[twin]`` (stop height, supports, rolling pivot) for the
        moving-fence tilt limit; None: the twin's defaults.

    Raises
    ------
    NotExecutable
        A tilt the part cannot survive that is still below the fence's friction angle.
    """
    model = build_model(list(parts), curtain, min_action_range_deg=min_action_range_deg,
                        sensorless=plan.mode == "sensorless")
    by_name = {p.name: p for p in parts}
    tilts = _TiltLimits(model, by_name, twin_station_from_config(fence, belt, twin))
    friction_deg = math.degrees(math.atan(fence.friction))

    @functools.cache
    def fastest_tilt_s(speed: float) -> float:
        """The least tilt plus slide at ``speed`` over every tilt up to MAX_TILT_DEG: a
        lower bound whatever the states' limits (``tau / w + L / (v (sin tau - mu cos
        tau))`` is convex above the friction angle, so the bounded search is global).
        It depends on the speed only: one search per speed and plan."""
        if friction_deg + 1.0 >= MAX_TILT_DEG:
            return math.inf
        res = minimize_scalar(
            lambda tau: tau / speed + slide_time_s(fence.length_mm, belt.speed_mm_s, tau,
                                                   fence.friction),
            bounds=(friction_deg + 1.0, MAX_TILT_DEG), method="bounded",
            options={"xatol": 1e-6})
        return float(res.fun) - 1e-6

    def motion(states: frozenset[int], direction: int, action: float | None,
               catch_s: float, what: str) -> Motion:
        best: Motion | None = None
        steepest = 0.0
        for frac in TILT_SPEED_FRACTIONS:
            speed = fence.tilt_speed_dps * frac
            if best is not None and best.tilt_s <= fastest_tilt_s(speed):
                break  # no tilt at this speed or slower can beat it: skip the limits
            tilt = tilts.limit_deg(states, direction, speed)  # steeper slides faster
            steepest = max(steepest, tilt)
            if tilt <= friction_deg + 1.0:
                continue
            m = Motion(tilt_deg=math.copysign(tilt, direction), tilt_speed_dps=speed,
                       slide_s=slide_time_s(fence.length_mm, belt.speed_mm_s, tilt,
                                            fence.friction),
                       action_deg=action, catch_s=catch_s)
            if best is None or m.tilt_s < best.tilt_s:
                best = m
        if best is None:
            names = sorted({model.states[s].part for s in states})
            raise NotExecutable(
                f"{what} of {', '.join(names)}: the largest safe tilt ({steepest:.1f} deg, "
                "the moving-fence limit at down to "
                f"{fence.tilt_speed_dps * min(TILT_SPEED_FRACTIONS):g} deg/s) does not "
                f"exceed the fence's friction angle ({friction_deg:.1f} deg): the part "
                "would not slide to the stop; lower [fence].friction or "
                "[fence].tilt_speed_dps"
            )
        return best

    motions: dict[int, Motion] = {}
    node_states: dict[int, frozenset[int]] = {}

    def walk(node: Node, states: frozenset[int]) -> None:
        node_states[id(node)] = states
        for b in node.branches:
            if b.reading is None:
                sub = states
            else:
                lo, hi = b.reading
                sub = frozenset(s for s in states
                                if not (model.states[s].reading[1] < lo
                                        or hi < model.states[s].reading[0]))
            step = b.then
            if isinstance(step, Goal):
                # Eject: slide to the right stop (clockwise tilt), swing away.
                goal_states = sub or states
                motions[id(step)] = motion(goal_states, -1, None, 0.0, "eject")
            else:
                assert isinstance(step, Act)
                a = step.action_deg
                if abs(a) > fence.max_action_deg:
                    names = sorted({model.states[s].part for s in (sub or states)})
                    raise NotExecutable(
                        f"{', '.join(names)}: the plan needs a stable push of {a:+.1f} deg; "
                        f"this station executes at most {fence.max_action_deg:g} deg "
                        "([fence].max_action_deg): larger pushes release the part before "
                        "the re-catch")
                direction = -1 if a >= 0 else 1  # clockwise tilt for alpha >= 0 (§4.2.2)
                nxt = frozenset().union(*(_outcome(model, s, a) for s in sub)) if sub else states
                catch_s = _catch_s(model, by_name, sub or states, a, belt)
                motions[id(step)] = motion(sub or states, direction, a, catch_s, "stable push")
                walk(step.next, nxt)

    walk(plan.root, model.all_states)
    worst = 0.0
    for p in parts:
        for k in range(_ROOT_GRID):
            try:
                worst = max(worst, catch_distance_mm(p, (k + 0.5) * 360.0 / _ROOT_GRID,
                                                     safety_factor=SAFETY_FACTOR).distance_mm)
            except PlanningError:
                continue
    reject = motion(model.all_states, +1, None, 0.0, "reject")
    return ExecutablePlan(plan=plan, parts=tuple(parts), model=model,
                          root_catch_cap_s=worst / belt.speed_mm_s,
                          slow_readings=slow_readings(parts, curtain, belt.speed_mm_s),
                          reject=reject,
                          motions=motions, states=node_states)
