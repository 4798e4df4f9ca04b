"""How long a station's motions take: catch waits, tilts and slides (thesis §4.2, App. A).

Plain mechanics on a :class:`~planning.mechanics.station.StationGeometry`, used by the
plan walk of :mod:`planning.orienting.execution` and so by the daemon:

* **Catch waits** (:func:`catch_wait_s`, :func:`root_catch_bound_s`): the Peshkin catch
  distance (App. A, sticking-slowest, with the thesis's safety factor 1.15) over the
  belt speed, the largest over the orientations the part may meet the fence in: each
  possible state's theta plus the action, +-:data:`ACTION_ERROR_DEG`, or, at the root
  where the orientation is unknown, a grid over the circle.
* **Mid-catch holds** (:func:`turning_holds`): how long a catch can show each reading
  unchanged while the part is still turning; the daemon trusts a steady reading after
  that long (and at least :data:`SETTLE_S`), never after a worst-case wait.
* **Tilts** (:func:`choose_tilt`): before each stable push the fence tilts toward the
  stop the push needs, by at most :data:`MAX_TILT_DEG` and at most :data:`TILT_SAFETY`
  of every possible state's limit while the fence is still tilting
  (:func:`planning.mechanics.limits.max_tilt_moving_deg`; see :func:`safe_tilt_deg`),
  and steeper than the fence's friction angle, or the part would not slide. With fence
  friction ``mu`` the part slides along the fence at ``v (sin tau - mu cos tau)`` (belt
  drag against the friction cone, as ``drivers.sim`` moves it), so the slide to the
  stop takes at most ``L / (v (sin tau - mu cos tau))`` (:func:`slide_time_s`). The
  moving-fence limit rises as the fence turns slower, and a tilt just above the
  friction angle slides for minutes (the bracket's 270 deg state: 9.9 deg at 6 deg/s,
  a 529 s slide on the default station), so each tilt is made at the fence's
  ``tilt_speed_dps`` or a fraction of it (:data:`TILT_SPEED_FRACTIONS`), whichever
  gives the shortest tilt plus slide (the same state at 3 deg/s: 23.4 deg, 56 s).

All durations are station seconds.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from planning.errors import PlanningError
from planning.mechanics.contact import settle_on_fence
from planning.mechanics.peshkin import SAFETY_FACTOR, catch_distance_mm, circumscribing_radius_mm
from planning.mechanics.push import diameter_function, push_align
from planning.mechanics.station import StationGeometry
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = [
    "ACTION_ERROR_DEG",
    "ARRIVAL_READS",
    "DRIFT_SAFETY",
    "HOLD_SAFETY",
    "LOST_EMPTY_S",
    "MAX_TILT_DEG",
    "POLL_S",
    "SENSE_GAP_S",
    "SENSE_READS",
    "SETTLE_S",
    "SLOW_CATCH_FACTOR",
    "TILT_SAFETY",
    "TILT_SPEED_FRACTIONS",
    "Tilt",
    "catch_path",
    "catch_wait_s",
    "choose_tilt",
    "drift_clear_s",
    "friction_angle_deg",
    "root_catch_bound_s",
    "safe_tilt_deg",
    "slide_done_s",
    "slide_time_s",
    "steepest_safe_tilt_deg",
    "turning_holds",
]

#: Tilts never exceed this (the thesis experiments used small tilts).
MAX_TILT_DEG = 45.0
#: Tilts stay below this fraction of every possible state's moving-fence tilt limit.
TILT_SAFETY = 0.9
#: Tilt speeds tried, as fractions of ``[fence].tilt_speed_dps`` (fastest first).
TILT_SPEED_FRACTIONS = (1.0, 0.5, 0.25)
#: A catch counts as done once the reading stayed the same this long after contact
#: (longer for a reading the catch can hold while still turning: :func:`turning_holds`).
#: Ten curtain polls: a flickering beam or a part still moving changes the reading.
SETTLE_S = 1.0
# The controller's waits (``celld.station.cycle`` runs them; the cycle model predicts
# them): station seconds.
#: Curtain polling period while waiting and settling.
POLL_S = 0.1
#: Consecutive non-empty curtain scans that make an arrival (a flicker is one scan).
ARRIVAL_READS = 3
#: Curtain reads per sensing (the median of the plausible ones), this far apart.
SENSE_READS = 5
SENSE_GAP_S = 0.05
#: A part seen on the curtain that then shows nothing for this long has left the
#: station (a part at the fence, or drifting to it, is always in view).
LOST_EMPTY_S = 1.0
#: Mid-catch holds (:func:`turning_holds`) are stretched by the catch bound's safety
#: factor (thesis App. A).
HOLD_SAFETY = SAFETY_FACTOR
#: After a reading the plan does not expect, the station assumes the catch may turn up to
#: this many times slower than the contact law says (a short catch: a part that pauses on
#: its way to rest, as the simulator's ``short_catch_slowdown`` makes it): a reading must
#: stay unchanged this many times longer before the part counts as resting.
SLOW_CATCH_FACTOR = 4.0
#: The drift after a swing (:func:`drift_clear_s`) is stretched by this much: a belt
#: that runs up to 10 % under its nominal speed still carries the part out of reach.
DRIFT_SAFETY = 1.1
#: Arrivals this close (deg) to a radius maximum are added to the root's holds grid.
NEAR_MAXIMUM_DEG = (0.05, 0.1, 0.2)
#: Orientation error allowed around each commanded action when bounding catch times.
ACTION_ERROR_DEG = 1.0
_ROOT_GRID = 180


@dataclass(frozen=True, slots=True)
class Tilt:
    """A tilt of the fence toward a stop and the part's slide to it.

    Attributes
    ----------
    tilt_deg : float
        Signed fence angle of the tilt (< 0: clockwise, part to the right stop).
    tilt_speed_dps : float
        Fence speed of the tilt (at most ``[fence].tilt_speed_dps``).
    slide_s : float
        Longest time the part needs to slide to the stop at that tilt.
    """

    tilt_deg: float
    tilt_speed_dps: float
    slide_s: float

    @property
    def tilt_s(self) -> float:
        """Fence travel of the tilt plus the longest slide to the stop, seconds."""
        return abs(self.tilt_deg) / self.tilt_speed_dps + self.slide_s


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


def slide_done_s(distance_mm: float, tilt_deg: float, tilt_speed_dps: float,
                 belt_speed_mm_s: float, friction: float) -> float:
    """When a part resting on the fence has slid ``distance_mm`` to its stop, seconds from
    the start of the tilt that makes it slide (the fence turning from 0 to ``tilt_deg``
    at ``tilt_speed_dps``).

    The part slides once the fence passes the friction angle ``tau_f = atan(mu)``, during
    the tilt too, at ``v (sin tau - mu cos tau) = v sqrt(1 + mu^2) sin(tau - tau_f)``
    (as :func:`slide_time_s`): by fence angle ``tau`` it has covered
    ``v sqrt(1 + mu^2) (1 - cos(tau - tau_f)) / w``; after the tilt it goes on at the
    speed of the final angle. The actual slide, where :func:`slide_time_s` is the
    longest (the whole fence, from the end of the tilt).

    Raises
    ------
    ValueError
        When the tilt does not exceed the friction angle (the part does not slide).
    """
    d = max(0.0, float(distance_mm))
    tau1 = math.radians(abs(tilt_deg))
    tau_f = math.atan(friction)
    if tau1 <= tau_f:
        raise ValueError(f"tilt {tilt_deg:g} deg does not exceed the friction angle "
                         f"({math.degrees(tau_f):.1f} deg)")
    if d == 0.0:
        return 0.0
    w = math.radians(tilt_speed_dps)
    k = belt_speed_mm_s * math.hypot(1.0, friction)
    covered = k * (1.0 - math.cos(tau1 - tau_f)) / w
    if covered >= d:
        return (tau_f + math.acos(1.0 - d * w / k)) / w
    return tau1 / w + (d - covered) / (k * math.sin(tau1 - tau_f))


def friction_angle_deg(station: StationGeometry) -> float:
    """The fence's friction angle, deg: a part slides only on a steeper tilt."""
    return math.degrees(math.atan(station.fence.friction))


def safe_tilt_deg(limits_deg: Iterable[float]) -> float:
    """At most :data:`MAX_TILT_DEG` and :data:`TILT_SAFETY` of every possible state's
    moving-fence tilt limit (deg, each from
    :func:`~planning.mechanics.limits.max_tilt_moving_deg`)."""
    lim = MAX_TILT_DEG
    for x in limits_deg:
        lim = min(lim, TILT_SAFETY * x)
    return lim


@functools.lru_cache(maxsize=1024)
def _fastest_tilt_s(length_mm: float, belt_speed_mm_s: float, friction: float,
                    speed_dps: float) -> float:
    """The least tilt plus slide at ``speed_dps`` over every tilt up to MAX_TILT_DEG: a
    lower bound whatever the states' limits (``tau / w + L / (v (sin tau - mu cos
    tau))`` is convex above the friction angle, so the bounded search is global). It
    depends on the station and the speed only: one search per station and speed."""
    friction_deg = math.degrees(math.atan(friction))
    if friction_deg + 1.0 >= MAX_TILT_DEG:
        return math.inf
    res = minimize_scalar(
        lambda tau: tau / speed_dps + slide_time_s(length_mm, belt_speed_mm_s, tau, friction),
        bounds=(friction_deg + 1.0, MAX_TILT_DEG), method="bounded",
        options={"xatol": 1e-6})
    return float(res.fun) - 1e-6


def choose_tilt(limit_deg: Callable[[float], float], station: StationGeometry, *,
                direction: int) -> Tilt | None:
    """The fastest tilt (tilt plus slide) toward a stop over the speeds tried.

    Parameters
    ----------
    limit_deg : callable
        The safe tilt (deg, > 0) at a tilt speed (deg/s) for the part's possible states,
        e.g. :func:`safe_tilt_deg` of their moving-fence limits; called once per speed
        tried, fastest first (:data:`TILT_SPEED_FRACTIONS` of the fence's
        ``tilt_speed_dps``), and not at all for speeds that cannot beat the best so far.
    station : StationGeometry
    direction : {-1, +1}, keyword-only
        -1: clockwise, to the right stop; +1: counter-clockwise, to the left stop.

    Returns
    -------
    Tilt or None
        None when no safe tilt exceeds the fence's friction angle by a degree: the part
        would not slide to the stop (:func:`steepest_safe_tilt_deg` says how steep the
        tilts could be).
    """
    fence, belt = station.fence, station.belt
    friction_deg = friction_angle_deg(station)
    best: Tilt | None = None
    for frac in TILT_SPEED_FRACTIONS:
        speed = fence.tilt_speed_dps * frac
        if best is not None and best.tilt_s <= _fastest_tilt_s(
                fence.length_mm, belt.speed_mm_s, fence.friction, speed):
            break  # no tilt at this speed or slower can beat it: skip the limits
        tilt = limit_deg(speed)  # steeper slides faster
        if tilt <= friction_deg + 1.0:
            continue
        t = Tilt(tilt_deg=math.copysign(tilt, direction), tilt_speed_dps=speed,
                 slide_s=slide_time_s(fence.length_mm, belt.speed_mm_s, tilt, fence.friction))
        if best is None or t.tilt_s < best.tilt_s:
            best = t
    return best


def steepest_safe_tilt_deg(limit_deg: Callable[[float], float],
                           station: StationGeometry) -> float:
    """The steepest safe tilt over every speed :func:`choose_tilt` tries, deg (>= 0)."""
    return max(0.0, *(limit_deg(station.fence.tilt_speed_dps * frac)
                      for frac in TILT_SPEED_FRACTIONS))


def catch_wait_s(contacts: Iterable[tuple[Part, float]], belt_speed_mm_s: float, *,
                 error_deg: float = ACTION_ERROR_DEG) -> float:
    """Longest catch of a part meeting the fence at any of ``contacts``, seconds.

    Parameters
    ----------
    contacts : iterable of (Part, float)
        Each possible part and its orientation at first contact (deg): a state's theta
        plus the action just made.
    belt_speed_mm_s : float
    error_deg : float, keyword-only
        Orientation error allowed around each contact orientation.

    Orientations balanced exactly on a vertex are skipped (plans avoid them).
    """
    worst = 0.0
    for part, theta_deg in contacts:
        for d in (-error_deg, 0.0, error_deg):
            try:
                c = catch_distance_mm(part, theta_deg + d, safety_factor=SAFETY_FACTOR)
            except PlanningError:  # balanced on a vertex: the plan avoids these
                continue
            worst = max(worst, c.distance_mm)
    return worst / belt_speed_mm_s


def drift_clear_s(station: StationGeometry, curtain: Curtain) -> float:
    """How long after the curtain last saw a part, the fence swung away, the part is
    beyond the fence's reach, whatever the part, seconds: the fence may sweep home then.

    The curtain sees nothing only when every point of every part lies below its first
    beam (y < pivot + ``first_beam_mm``; a flicker can clear one beam more: a pitch is
    added); the belt carries it downstream at its speed until every point is the longer
    arm's length (and the rolling pivot's travel, :attr:`Fence.pivot_radius_mm`, at most
    twice its radius) below the pivot, out of the circle either arm sweeps; stretched by
    :data:`DRIFT_SAFETY` for a slow belt. It needs no knowledge of the part: a reject's
    (the station does not recognise the part) and a release's (it does not know where
    along the fence the part left)."""
    f = station.fence
    reach = max(-f.left_mm, f.right_mm) + 2.0 * f.pivot_radius_mm
    drift_mm = reach + curtain.first_beam_mm + curtain.pitch_mm
    return DRIFT_SAFETY * drift_mm / station.belt.speed_mm_s


def root_catch_bound_s(parts: Iterable[Part], belt_speed_mm_s: float) -> float:
    """Longest first catch, from every orientation of a 2 degree grid, seconds.

    The worst case is unbounded near balance points, so this bounds the root catch only
    away from them (the daemon also waits for a steady reading, :data:`SETTLE_S`)."""
    return max((_root_catch_mm(p) for p in parts), default=0.0) / belt_speed_mm_s


@functools.lru_cache(maxsize=256)
def _root_catch_mm(part: Part) -> float:
    worst = 0.0
    for k in range(_ROOT_GRID):
        try:
            worst = max(worst, catch_distance_mm(part, (k + 0.5) * 360.0 / _ROOT_GRID,
                                                 safety_factor=SAFETY_FACTOR).distance_mm)
        except PlanningError:
            continue
    return worst


def catch_path(part: Part, theta_deg: float, belt_speed_mm_s: float, *,
               samples: int = 160) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The orientation of a part caught from ``theta_deg``, over time since contact.

    Peshkin's sticking-slowest rate (:mod:`planning.mechanics.peshkin`, no safety
    factor: the slowest turn, as the station simulator turns parts), sampled evenly in
    time, ``samples`` per pivot.

    Returns
    -------
    times_s, theta_deg : ndarray, shape (k,)
        From contact (0 s, ``theta_deg``) to the stable edge flush (the last sample;
        ``theta_deg`` not wrapped).

    Raises
    ------
    planning.errors.InvalidPlan
        Balanced exactly on a vertex (the catch takes infinitely long).
    """
    a = circumscribing_radius_mm(part)
    segs = settle_on_fence(part, (0.0, 0.0, float(theta_deg))).segments
    th, t = [np.array([float(theta_deg)])], [np.array([0.0])]
    theta, t0 = float(theta_deg), 0.0
    for seg in segs:
        c = min(seg.c_mm, a)
        u0 = math.log(math.tan(math.radians(seg.beta_start_deg) / 2))
        u1 = math.log(math.tan(math.radians(seg.beta_end_deg) / 2))
        u = np.linspace(u0, u1, samples)[1:]  # evenly in time
        beta = np.degrees(2.0 * np.arctan(np.exp(u)))
        th.append(theta + math.copysign(1.0, seg.rotation_deg) * (beta - seg.beta_start_deg))
        t.append(t0 + (a * a + c * c) / (c * belt_speed_mm_s) * (u - u0))
        theta, t0 = float(th[-1][-1]), float(t[-1][-1])
    return np.concatenate(t), np.concatenate(th)


def turning_holds(parts: Sequence[Part], curtain: Curtain, belt_speed_mm_s: float, *,
                  contacts: Iterable[tuple[Part, float]] | None = None,
                  error_deg: float = ACTION_ERROR_DEG, grid_deg: float = 0.5,
                  samples: int = 160) -> dict[int, float]:
    """How long a catch can show each reading unchanged while the part is still turning:
    reading -> seconds (times :data:`HOLD_SAFETY`).

    A steady reading is trusted as the part at rest once it was shown unchanged longer
    than this (and at least :data:`SETTLE_S`); readings absent from the map are never
    held mid-catch. The station moves on when the catch is done, never after a
    worst-case wait: only a reading the physics can hold while still turning waits, and
    only as long as the physics can hold it.

    Parameters
    ----------
    parts : sequence of Part
        Where the orientation at contact is unknown (the root: ``contacts`` None), each
        part is caught from every orientation of a ``grid_deg`` grid (half a step off 0).
    curtain : Curtain
    belt_speed_mm_s : float
    contacts : iterable of (Part, float), keyword-only, optional
        After an action the orientations at first contact are known: each possible part
        and state's theta plus the action (deg), caught from within ``error_deg`` of it
        (a 0.25 deg grid).

    Each catch follows Peshkin's sticking-slowest rate (:mod:`planning.mechanics.peshkin`,
    no safety factor: the slowest turn), sampled evenly in time, its height read by the
    curtain with its noise. Two kinds of reading come out: those near a radius maximum,
    where the turn starts arbitrarily slowly (bounded here by the grid: the root map
    holds them about as long as the slowest first catch), and those where the height
    itself is stationary while the part turns (a maximum or minimum of the height,
    passed slowly). Why not a library: no package models the quasistatic catch.

    Per part and per contact set it is memoised (by content): stations of a cell that
    feed the same parts compute it once.
    """
    out: dict[int, float] = {}
    if contacts is None:
        for part in parts:
            _merge(out, _part_holds(part, curtain, belt_speed_mm_s, grid_deg, samples))
    else:
        n = max(1, round(error_deg / 0.25))
        for part, theta in contacts:
            thetas = tuple(round(theta + error_deg * k / n, 6) for k in range(-n, n + 1))
            _merge(out, _contact_holds(part, thetas, curtain, belt_speed_mm_s, samples))
    return {r: HOLD_SAFETY * t for r, t in out.items()}


def _merge(into: dict[int, float], more: dict[int, float]) -> None:
    for r, t in more.items():
        if t > into.get(r, 0.0):
            into[r] = t


@functools.lru_cache(maxsize=256)
def _part_holds(part: Part, curtain: Curtain, belt_speed_mm_s: float, grid_deg: float,
                samples: int) -> dict[int, float]:
    out: dict[int, float] = {}
    # The grid, and orientations closer to each radius maximum than the grid comes:
    # there the turn starts arbitrarily slowly, so the holds bound all but arrivals
    # within NEAR_MAXIMUM_DEG[0] of a maximum (about 0.03 % of them per maximum).
    thetas = [(k + 0.5) * grid_deg for k in range(round(360.0 / grid_deg))]
    thetas += [m + d for m in push_align(part).maxima_deg
               for a in NEAR_MAXIMUM_DEG for d in (-a, a)]
    for theta in thetas:
        _merge(out, _catch_holds(part, theta % 360.0, curtain, belt_speed_mm_s, samples))
    return out


@functools.lru_cache(maxsize=4096)
def _contact_holds(part: Part, thetas: tuple[float, ...], curtain: Curtain,
                   belt_speed_mm_s: float, samples: int) -> dict[int, float]:
    out: dict[int, float] = {}
    for theta0 in thetas:
        _merge(out, _catch_holds(part, theta0 % 360.0, curtain, belt_speed_mm_s, samples))
    return out


def _catch_holds(part: Part, theta0: float, curtain: Curtain, belt_speed_mm_s: float,
                 samples: int) -> dict[int, float]:
    """The longest unchanged run of each reading of one catch from ``theta0`` while the
    part turns (seconds; the final reading's run lasts until the part rests: a part
    may turn its last degrees showing the reading it will rest with)."""
    out: dict[int, float] = {}
    try:
        times, th = catch_path(part, theta0, belt_speed_mm_s, samples=samples)
    except PlanningError:  # balanced exactly on a vertex: the plans avoid it
        return out
    d = diameter_function(part, th % 360.0)
    lo = curtain.reading(d - curtain.noise_mm)
    hi = curtain.reading(d + curtain.noise_mm)
    for r in range(int(lo.min()), int(hi.max()) + 1):
        shown = np.concatenate(([False], (lo <= r) & (r <= hi), [False]))
        edges = np.flatnonzero(shown[1:] != shown[:-1])  # run starts, run ends
        starts, ends = edges[0::2], edges[1::2] - 1
        if len(starts):
            # a run lasts until the next sample shows another reading
            nxt = np.minimum(ends + 1, len(times) - 1)
            out[r] = float(np.max(times[nxt] - times[starts]))
    return out
