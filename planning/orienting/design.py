"""Station design: the belt, fence speeds, fence length and pivot that feed a part
library fastest within the primitives' limits (issue 11, item 5).

A station is a :class:`~planning.mechanics.station.StationGeometry`; a *design space*
(:class:`DesignSpace`) is a grid over its knobs:

* belt speed ``v`` (mm/s);
* tilt and push speeds *per unit of belt speed* (deg/s per mm/s: the analytic limits
  depend on ``v / omega``, §4.1: the moving-fence tilt limit on ``v / omega_tilt``,
  Figs. 4.6-4.7 on ``v / omega_push``; the thesis's station is 6 and 30 deg/s at
  20 mm/s, ratios 0.3 and 1.5);
* fence length and the pivot's place along it (a fraction of the length from the left
  stop; 0.5 the middle); a longer fence than the station's comes with a belt wider by
  as much (the stops swing further out);
* the fence drive's acceleration (``[twin].accel_dps2``): per candidate the smallest of
  a list that passes the drop limit below.

Every candidate station is judged part type by part type, exactly as the daemon would
run it: the plan for that station (``plan_for``: a callable the caller supplies; celld
passes :func:`celld.cache.default_planner` of :func:`celld.cache.plan_request`, which
keeps every action inside the station's workspace and its stable-push limit,
:mod:`planning.mechanics.workspace`), its motions
(:func:`~planning.orienting.execution.prepare_plan`: every tilt within the moving-fence
limit, above the friction angle), and the drop and inertia checks below. A part type with no plan,
or whose plan the station cannot execute, makes the candidate infeasible, and the
reason is kept: that is the *binding limit* the report shows.

Limits beyond the quasi-static analysis
---------------------------------------
The analytic limits are quasi-static: they depend on ``v / omega`` only, so with fast
enough fences they would allow any belt speed. The twin shows what else binds:

* **Drop** (:func:`drop_contact_radius_mm`, :func:`drop_drag_deg`): after a push the
  fence returns to 0 at ``drop_speed_dps``; the belt drives the part after it. The
  face outruns the part where it touches it, at the contact nearest the pivot (radius
  ``r``), once ``omega r > v``: the design's drop speed is that times
  :data:`DROP_MARGIN`. Until then the fence, accelerating at ``a`` (the drive's
  acceleration, ``[twin].accel_dps2``), carries the part back with it, like a stable
  push the other way, through about ``v**2 / (2 a r**2)`` radians: the part is then
  caught from the wrong orientation. The twin (issue 11; packaged library, 250 mm
  fence, pivot in the middle, fence speeds scaled with the belt, 4-6 trials per part
  type; the library's nearest contact is the bracket's, 61 mm from the pivot) fails
  where that drag exceeds about 10 degrees and not below (:data:`DROP_DRAG_MAX_DEG`):
  at 300 deg/s^2, 80 mm/s (drag 9.4 deg) 24/24 trials, 100 mm/s (14.7 deg) 18/24
  (``wrong-edge``), 120 mm/s (21.1 deg) 4/8 (``push-turned``, ``wrong-edge``), a 200 mm
  fence at 80 mm/s (36 mm, 26.9 deg) 11/24 (``wrong-edge`` after pushes that slid off
  the stop); at 600 deg/s^2, 100 mm/s (7.3 deg) 12/12; at 900 deg/s^2, 120 mm/s (7.0
  deg) 12/12. The rule fits the library, not each part: at 100 mm/s and 300 deg/s^2
  the bracket (its own drag 14.7 deg) fed 6/6 and the tab (9.7 deg) 3/6, so momentum
  at the fence matters too, which is why celld screens candidates in the twin. Each
  candidate gets the smallest acceleration of ``DesignSpace.fence_accels_dps2`` that
  keeps the drag within the limit.
* **Inertia** (:func:`inertia_ratio`): the quasi-static balance leaves out the part's
  own acceleration while it turns with the fence, centripetal ``omega**2 r`` at the
  push's (or tilt's) speed and tangential ``alpha r`` while the fence accelerates, at
  ``r`` the stop's distance from the pivot. Against the belt's friction ``mu g`` (the
  twin's ``[twin].belt_friction``, 0.3) the larger of the two must stay within
  :data:`INERTIA_MAX` (0.7). Measured in the twin, 250 mm fence, 6 trials per part
  type of the library: 0.66 (100 mm/s, push 225 deg/s, 600 deg/s^2; centripetal) and
  0.67 (120 mm/s, push 180, 900 deg/s^2; tangential) fed every trial; 0.89 (140 mm/s,
  push 210, 1200 deg/s^2) 23/24 (one ``tilt-turned``), 0.89 and 0.75 (160 mm/s, push
  240, 1200 deg/s^2) 19/24, 1.28 (140 mm/s, push 315) 16/24, 1.68 (160 mm/s, push
  360) 12/24, mostly ``push-turned``.
* **Belt speed cap** (``DesignSpace.twin_max_belt_speed_mm_s``, off by default): belt
  speeds above it are marked infeasible, for a designer who measured a limit the
  checks here do not model. celld's design command also screens the best candidates in
  the twin before recommending one (:mod:`celld.design`).

The cycle
---------
The search ranks candidates by parts per minute over the library, ``60 / mean cycle``
(part types equally likely). The cycle of one part type's plan is a :data:`CycleFn`
(``cycle_s(executable_plan, curtain, station) -> seconds``); the default,
:func:`expected_cycle_s`, is the cycle model's expected cycle
(:mod:`planning.orienting.cycle`) with the station's controller.

Written by hand: a grid search over at most a few hundred candidates, each a handful of
planner calls; no optimiser helps with a planner in the loop (the objective is
piecewise constant in the plan's structure).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from itertools import product

from planning.errors import PlanningError
from planning.mechanics.limits import pivot_x_mm, resting_geometry
from planning.mechanics.push import stable_orientations
from planning.mechanics.station import StationGeometry
from planning.orienting.cycle import Controller, cycle_estimates
from planning.orienting.execution import ExecutablePlan, NotExecutable, prepare_plan
from planning.orienting.plan import Plan
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = [
    "DROP_DRAG_MAX_DEG",
    "DROP_MARGIN",
    "INERTIA_MAX",
    "THESIS_PUSH_PER_BELT",
    "THESIS_TILT_PER_BELT",
    "Candidate",
    "CycleFn",
    "DesignSpace",
    "PartOutcome",
    "PlanFn",
    "binding_limit",
    "candidate_station",
    "drop_contact_radius_mm",
    "drop_drag_deg",
    "evaluate_candidate",
    "expected_cycle_s",
    "inertia_ratio",
    "search_stations",
]

log = logging.getLogger(__name__)

#: The thesis's tilt and push speeds per unit of belt speed: 6 and 30 deg/s at 20 mm/s.
THESIS_TILT_PER_BELT = 6.0 / 20.0
THESIS_PUSH_PER_BELT = 30.0 / 20.0
#: The drop's face speed at the part's nearest fence contact over the belt speed.
DROP_MARGIN = 1.5
#: The largest part acceleration while it turns with the fence, over the belt's
#: friction ``mu g``, the twin survives (measured: see the module docstring).
INERTIA_MAX = 0.7
#: Standard gravity, mm/s^2.
G_MM_S2 = 9806.65
#: The largest drag of the part back with an accelerating drop the twin survives, deg
#: (measured: see the module docstring).
DROP_DRAG_MAX_DEG = 10.0

#: ``plan_for(part, station) -> Plan``: the plan the daemon would run on ``station``;
#: raises :class:`~planning.errors.PlanningError` (e.g. NoPlanExists) when there is none.
PlanFn = Callable[[Part, StationGeometry], Plan]
#: ``cycle_s(plan, curtain, station) -> s``: one part type's cycle under its plan.
CycleFn = Callable[[ExecutablePlan, Curtain, StationGeometry], float]


@dataclass(frozen=True, slots=True)
class DesignSpace:
    """The grid of stations the search tries.

    Attributes
    ----------
    belt_speeds_mm_s : tuple of float
        Belt speeds, mm/s.
    tilt_per_belt, push_per_belt : tuple of float
        Fence tilt and push speeds per unit of belt speed, (deg/s) / (mm/s).
    lengths_mm : tuple of float
        Fence lengths (between the stops), mm. A fence longer than the base station's
        comes with a belt wider by as much (:func:`candidate_station`).
    pivot_fractions : tuple of float
        Pivot positions along the fence from the left stop, as fractions of the length
        in [0, 1]; 0.5 is the middle (written as the default, no ``pivot_along_mm``).
    fence_accels_dps2 : tuple of float
        Fence drive accelerations, deg/s^2 (``[twin].accel_dps2``): each candidate takes
        the smallest that keeps the drop's drag within :data:`DROP_DRAG_MAX_DEG`.
    max_fence_speed_dps : float
        The fence drive's top speed, deg/s: no tilt, push or drop is faster.
    twin_max_belt_speed_mm_s : float or None
        Belt speeds above this are marked infeasible (a limit measured in the twin that
        the checks here do not model); None (default): no cap.
    belt_friction : float
        Belt-part Coulomb coefficient (``[twin].belt_friction``) for
        :func:`inertia_ratio`.
    """

    belt_speeds_mm_s: tuple[float, ...] = (20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 140.0, 160.0)
    tilt_per_belt: tuple[float, ...] = (THESIS_TILT_PER_BELT,)
    push_per_belt: tuple[float, ...] = (THESIS_PUSH_PER_BELT, 2.25)
    lengths_mm: tuple[float, ...] = (200.0, 250.0, 300.0)
    pivot_fractions: tuple[float, ...] = (0.5,)
    fence_accels_dps2: tuple[float, ...] = (300.0, 600.0, 900.0, 1200.0)
    max_fence_speed_dps: float = 720.0
    twin_max_belt_speed_mm_s: float | None = None
    belt_friction: float = 0.3

    def __post_init__(self) -> None:
        for name in ("belt_speeds_mm_s", "tilt_per_belt", "push_per_belt", "lengths_mm",
                     "pivot_fractions", "fence_accels_dps2"):
            values = getattr(self, name)
            if not values:
                raise ValueError(f"DesignSpace.{name}: expected at least one value")
            for v in values:
                if isinstance(v, bool) or not isinstance(v, int | float) \
                        or not math.isfinite(v):
                    raise ValueError(f"DesignSpace.{name}: expected finite numbers, got {v!r}")
                if name == "pivot_fractions":
                    if not 0.0 <= v <= 1.0:
                        raise ValueError(f"DesignSpace.{name}: expected values in [0, 1], "
                                         f"got {v!r}")
                elif v <= 0.0:
                    raise ValueError(f"DesignSpace.{name}: expected values > 0, got {v!r}")
        if not (math.isfinite(self.max_fence_speed_dps) and self.max_fence_speed_dps > 0):
            raise ValueError("DesignSpace.max_fence_speed_dps: expected a number > 0, got "
                             f"{self.max_fence_speed_dps!r}")
        if not (math.isfinite(self.belt_friction) and self.belt_friction > 0):
            raise ValueError("DesignSpace.belt_friction: expected a number > 0, got "
                             f"{self.belt_friction!r}")
        t = self.twin_max_belt_speed_mm_s
        if t is not None and not (math.isfinite(t) and t > 0):
            raise ValueError(f"DesignSpace.twin_max_belt_speed_mm_s: expected a number > 0 "
                             f"or None, got {t!r}")

    @property
    def size(self) -> int:
        return (len(self.belt_speeds_mm_s) * len(self.tilt_per_belt) * len(self.push_per_belt)
                * len(self.lengths_mm) * len(self.pivot_fractions))


@dataclass(frozen=True, slots=True)
class PartOutcome:
    """One part type on one candidate station.

    ``cycle_s`` is None when the part cannot be fed there; ``limit`` then names the
    limit (``"plan"``: no plan within the workspace and stable-push limits;
    ``"execution"``: the plan's motions, e.g. no safe tilt above the friction angle;
    ``"drop"``: the drop cannot outrun the belt or drags the part back; ``"inertia"``:
    the part's acceleration on the turning fence; ``"fence-speed"``: above the drive's
    top speed; ``"twin"``: above a measured belt speed cap, or failed in the twin)
    and ``reason`` says it with numbers."""

    part: str
    cycle_s: float | None
    limit: str | None = None
    reason: str | None = None
    plan: Plan | None = field(default=None, compare=False, repr=False)
    worst_case_actions: int | None = None

    @property
    def ok(self) -> bool:
        return self.cycle_s is not None


@dataclass(frozen=True, slots=True)
class Candidate:
    """A candidate station and how the library fares on it.

    Attributes
    ----------
    station : StationGeometry
    tilt_per_belt, push_per_belt, pivot_fraction : float
        The grid point it was made from.
    parts : tuple of PartOutcome
    fence_accel_dps2 : float or None
        The fence drive's acceleration it needs (None: none of the space's).
    drop_drag_deg : float
        The drop's drag (:func:`drop_drag_deg`) at that acceleration.
    """

    station: StationGeometry
    tilt_per_belt: float
    push_per_belt: float
    pivot_fraction: float
    parts: tuple[PartOutcome, ...]
    fence_accel_dps2: float | None = None
    drop_drag_deg: float = 0.0

    @property
    def feasible(self) -> bool:
        return all(p.ok for p in self.parts)

    @property
    def cycle_s(self) -> float | None:
        """Mean cycle over the part types (equally likely), s; None when infeasible."""
        if not self.feasible:
            return None
        return sum(p.cycle_s for p in self.parts if p.cycle_s is not None) / len(self.parts)

    @property
    def parts_per_min(self) -> float | None:
        c = self.cycle_s
        return None if c is None else 60.0 / c

    @property
    def limit(self) -> PartOutcome | None:
        """The first part type that cannot be fed here (None: feasible)."""
        return next((p for p in self.parts if not p.ok), None)

    @property
    def belt_speed_mm_s(self) -> float:
        return self.station.belt.speed_mm_s


def candidate_station(base: StationGeometry, *, belt_speed_mm_s: float, tilt_per_belt: float,
                      push_per_belt: float, length_mm: float, pivot_fraction: float,
                      drop_speed_dps: float | None = None) -> StationGeometry:
    """``base`` with this grid point's belt speed, fence speeds, length and pivot
    (friction, stops and angles kept; the belt as wide as ``base``'s, wider by as much as
    the fence is longer than ``base``'s). ``drop_speed_dps`` None keeps the base's."""
    along = None if pivot_fraction == 0.5 else pivot_fraction * length_mm
    # A longer fence swings its stops further out: the belt widens with it, keeping the
    # base's margin (width - length) beyond the stops; it never narrows.
    width = max(base.belt.width_mm, length_mm + base.belt.width_mm - base.fence.length_mm)
    fence = replace(base.fence, length_mm=float(length_mm), pivot_along_mm=along,
                    tilt_speed_dps=float(tilt_per_belt * belt_speed_mm_s),
                    push_speed_dps=float(push_per_belt * belt_speed_mm_s),
                    drop_speed_dps=float(base.fence.drop_speed_dps if drop_speed_dps is None
                                         else drop_speed_dps))
    return StationGeometry(replace(base.belt, speed_mm_s=float(belt_speed_mm_s),
                                   width_mm=float(width)), fence)


def drop_contact_radius_mm(parts: Sequence[Part], station: StationGeometry) -> float:
    """The smallest distance from the pivot (mm) of a fence contact of any stable state
    of ``parts`` resting against either stop: where a drop releases the part last."""
    fence = station.fence
    r_min = math.inf
    # Fence frame of resting_geometry: x = 0 the fence's middle, the pivot at pivot_x.
    pivot_x = pivot_x_mm(fence)
    for part in parts:
        for theta in stable_orientations(part):
            for side in ("right", "left"):
                geo = resting_geometry(part, float(theta), side,
                                       half_length_mm=fence.half_length_mm,
                                       stop_height_mm=fence.stop_height_mm)
                for x in geo.edge_x_mm:
                    r_min = min(r_min, abs(x - pivot_x))
    return r_min


def drop_drag_deg(belt_speed_mm_s: float, accel_dps2: float, radius_mm: float) -> float:
    """How far (deg) a drop accelerating at ``accel_dps2`` carries back a part touching
    the fence ``radius_mm`` from the pivot before the face outruns the belt:
    ``v**2 / (2 a r**2)`` radians (inf for a contact on the pivot)."""
    if radius_mm <= 1e-9:
        return math.inf
    a = math.radians(accel_dps2)
    return math.degrees(belt_speed_mm_s ** 2 / (2.0 * a * radius_mm ** 2))


def inertia_ratio(station: StationGeometry, accel_dps2: float, belt_friction: float) -> float:
    """The part's largest acceleration while it turns with the fence at a stop, over the
    belt's friction ``mu g``: ``max(omega**2 r, alpha r) / (mu g)`` with ``omega`` the
    faster of the push and tilt speeds, ``alpha = accel_dps2`` and ``r`` the farther
    stop's distance from the pivot."""
    f = station.fence
    r = max(-f.left_mm, f.right_mm)
    omega = math.radians(max(f.push_speed_dps, f.tilt_speed_dps))
    a = math.radians(accel_dps2) * r
    return max(omega * omega * r, a) / (belt_friction * G_MM_S2)


def expected_cycle_s(controller: Controller | None = None) -> CycleFn:
    """The cycle model's expected cycle (:mod:`planning.orienting.cycle`: orientations,
    readings and places along the fence as the supply delivers them, the controller's
    waits included), the mean over the plan's part types, s, as a :data:`CycleFn`.
    ``controller``: the station's (stop sensors or not; default: without).
    The model runs on a coarse grid (6 deg, 3 places): candidates are ranked, the
    chosen one is confirmed in the twin."""

    def cycle(ex: ExecutablePlan, curtain: Curtain, station: StationGeometry) -> float:
        est = cycle_estimates(ex, curtain, station, controller=controller, grid_deg=6.0,
                              positions=3)
        return sum(e.expected.total_s for e in est.values()) / len(est)

    return cycle


def evaluate_candidate(parts: Sequence[Part], curtain: Curtain, station: StationGeometry, *,
                       plan_for: PlanFn, cycle_s: CycleFn | None = None,
                       min_action_range_deg: float = 5.0, supports: int = 50,
                       twin_max_belt_speed_mm_s: float | None = None,
                       grid: tuple[float, float, float] = (0.0, 0.0, 0.5)) -> Candidate:
    """Judge one station for every part type (see the module docstring); ``grid`` is the
    (tilt_per_belt, push_per_belt, pivot_fraction) it was made from, kept on the
    :class:`Candidate`. ``cycle_s`` defaults to :func:`expected_cycle_s`."""
    cycle_s = expected_cycle_s() if cycle_s is None else cycle_s
    v = station.belt.speed_mm_s
    out: list[PartOutcome] = []
    for part in parts:
        if twin_max_belt_speed_mm_s is not None and v > twin_max_belt_speed_mm_s + 1e-9:
            out.append(PartOutcome(part.name, None, "twin",
                                   f"belt {v:g} mm/s is above {twin_max_belt_speed_mm_s:g} "
                                   "mm/s, the fastest belt the twin fed the library at "
                                   "without failures (quasi-static limits no longer hold)"))
            continue
        try:
            plan = plan_for(part, station)
        except PlanningError as exc:
            out.append(PartOutcome(part.name, None, "plan", str(exc)))
            continue
        try:
            ex = prepare_plan(plan, [part], curtain, station,
                              min_action_range_deg=min_action_range_deg, supports=supports)
        except NotExecutable as exc:
            out.append(PartOutcome(part.name, None, "execution", str(exc), plan=plan))
            continue
        out.append(PartOutcome(part.name, float(cycle_s(ex, curtain, station)), plan=plan,
                               worst_case_actions=plan.worst_case_actions))
    return Candidate(station, grid[0], grid[1], grid[2], tuple(out))


def search_stations(parts: Sequence[Part], curtain: Curtain, base: StationGeometry,
                    space: DesignSpace, *, plan_for: PlanFn,
                    cycle_s: CycleFn | None = None, min_action_range_deg: float = 5.0,
                    supports: int = 50,
                    progress: Callable[[Candidate], None] | None = None) -> list[Candidate]:
    """Every candidate of ``space`` on ``base`` (belt width, friction, stops kept),
    judged for ``parts``; best first (feasible by parts/min, then the infeasible ones by
    belt speed).

    Each candidate's drop speed outruns the belt at :func:`drop_contact_radius_mm` by
    :data:`DROP_MARGIN` (at least ``base``'s, rounded up to 10 deg/s) and its fence
    acceleration is the smallest of ``space.fence_accels_dps2`` whose drag
    (:func:`drop_drag_deg`) is within :data:`DROP_DRAG_MAX_DEG`; a candidate with no such
    acceleration, whose :func:`inertia_ratio` exceeds :data:`INERTIA_MAX`, or whose tilt,
    push or drop would exceed ``space.max_fence_speed_dps``, is infeasible (``limit =
    "drop"``, ``"inertia"`` or ``"fence-speed"``)."""
    if not parts:
        raise ValueError("parts: expected at least one part")
    out: list[Candidate] = []
    top = space.max_fence_speed_dps
    for v, tr, pr, length, frac in product(space.belt_speeds_mm_s, space.tilt_per_belt,
                                           space.push_per_belt, space.lengths_mm,
                                           space.pivot_fractions):
        geo = candidate_station(base, belt_speed_mm_s=v, tilt_per_belt=tr, push_per_belt=pr,
                                length_mm=length, pivot_fraction=frac)
        grid = (tr, pr, frac)
        r = drop_contact_radius_mm(parts, geo)
        need = math.degrees(v / r) if r > 1e-9 else math.inf
        drop = max(base.fence.drop_speed_dps, 10.0 * math.ceil(DROP_MARGIN * need / 10.0)) \
            if math.isfinite(need) else math.inf
        accel = next((a for a in sorted(space.fence_accels_dps2)
                      if drop_drag_deg(v, a, r) <= DROP_DRAG_MAX_DEG), None)
        drag = drop_drag_deg(v, max(space.fence_accels_dps2) if accel is None else accel, r)
        why: tuple[str, str] | None = None
        if drop > top:
            why = ("drop", f"the drop must outrun the belt at the part's fence contact "
                           f"nearest the pivot ({r:.0f} mm): {DROP_MARGIN:g} x {need:.0f} "
                           f"deg/s, above the fence's top speed {top:g} deg/s")
        elif accel is None:
            why = ("drop", f"the drop carries the part back {drag:.1f} deg (contact "
                           f"{r:.0f} mm from the pivot, belt {v:g} mm/s, fence "
                           f"{max(space.fence_accels_dps2):g} deg/s^2), more than the "
                           f"{DROP_DRAG_MAX_DEG:g} deg the twin survives")
        elif inertia_ratio(geo, accel, space.belt_friction) > INERTIA_MAX:
            why = ("inertia", f"the part's acceleration turning with the fence is "
                              f"{inertia_ratio(geo, accel, space.belt_friction):.2f} of the "
                              f"belt's friction (push {geo.fence.push_speed_dps:g} deg/s, "
                              f"{accel:g} deg/s^2), above the {INERTIA_MAX:g} the twin "
                              "survives")
        elif max(geo.fence.tilt_speed_dps, geo.fence.push_speed_dps) > top:
            why = ("fence-speed", f"tilt {geo.fence.tilt_speed_dps:g} / push "
                                  f"{geo.fence.push_speed_dps:g} deg/s exceed the fence's "
                                  f"top speed {top:g} deg/s")
        if why is not None:
            c = Candidate(geo, *grid, tuple(PartOutcome(p.name, None, *why) for p in parts),
                          fence_accel_dps2=accel, drop_drag_deg=drag)
        else:
            geo = replace(geo, fence=replace(geo.fence, drop_speed_dps=float(drop)))
            c = evaluate_candidate(parts, curtain, geo, plan_for=plan_for, cycle_s=cycle_s,
                                   min_action_range_deg=min_action_range_deg,
                                   supports=supports,
                                   twin_max_belt_speed_mm_s=space.twin_max_belt_speed_mm_s,
                                   grid=grid)
            c = replace(c, fence_accel_dps2=accel, drop_drag_deg=drag)
        log.debug("design candidate v=%g L=%g push/v=%g: %s", v, length, pr,
                  c.parts_per_min if c.feasible else c.limit)
        out.append(c)
        if progress is not None:
            progress(c)
    return sorted(out, key=_rank)


def _rank(c: Candidate) -> tuple[int, float]:
    ppm = c.parts_per_min
    return (0, -ppm) if ppm is not None else (1, -c.belt_speed_mm_s)


def binding_limit(candidates: Sequence[Candidate], best: Candidate) -> PartOutcome | None:
    """Why the search cannot go faster than ``best``: at the slowest belt speed above
    ``best``'s where no candidate of the grid is feasible, the limit of the candidate
    made like ``best`` (same length, pivot and speed ratios; else the first). None when
    every faster belt speed has a feasible candidate (the grid's edge binds)."""
    speeds = sorted({c.belt_speed_mm_s for c in candidates
                     if c.belt_speed_mm_s > best.belt_speed_mm_s + 1e-9})
    for v in speeds:
        at_v = [c for c in candidates if abs(c.belt_speed_mm_s - v) <= 1e-9]
        if any(c.feasible for c in at_v):
            continue
        # The candidate like ``best`` (same length, pivot and speed ratios) if tried.
        like = [c for c in at_v if (c.station.fence.length_mm, c.pivot_fraction,
                                    c.tilt_per_belt, c.push_per_belt)
                == (best.station.fence.length_mm, best.pivot_fraction, best.tilt_per_belt,
                    best.push_per_belt)]
        return (like or at_v)[0].limit
    return None
