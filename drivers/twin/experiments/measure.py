"""What the twin measures: catch agreement and the guard band, the primitives' limits.

Each function builds fresh worlds as it needs and returns frozen records; the
analytic counterparts are in :mod:`planning.mechanics.limits`. :func:`check_limits`
puts twin and analytic values side by side and says where they disagree.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from drivers import primitives
from drivers.primitives import PrimitiveFailed
from drivers.twin.experiments.trials import EDGE_TOL_DEG, TURN_TOL_DEG, limit_distance_deg
from drivers.twin.plant import TwinPlant
from drivers.twin.station import TwinStation
from drivers.twin.world import TwinWorld
from drivers.world import Stop
from planning.mechanics import limits
from planning.mechanics import push as mechanics
from planning.part import Part

__all__ = [
    "CatchSample",
    "LimitsReport",
    "check_limits",
    "measure_catches",
    "measure_guard_band_deg",
    "measure_max_belt_speed_mm_s",
    "measure_max_tilt_deg",
]


def _same(a_deg: float, b_deg: float) -> bool:
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0) <= EDGE_TOL_DEG


@dataclass(frozen=True, slots=True)
class CatchSample:
    """One catch: start, twin result, push-function prediction, timing."""

    theta0_deg: float
    theta_deg: float
    expected_deg: float
    limit_distance_deg: float
    settled: bool
    settle_time_s: float
    bound_s: float
    wall_s: float

    @property
    def agrees(self) -> bool:
        return self.settled and _same(self.theta_deg, self.expected_deg)


def measure_catches(
    part: Part,
    station: TwinStation,
    theta0_deg: np.ndarray | list[float],
    *,
    gap_mm: float = 2.0,
    world: TwinWorld | None = None,
) -> tuple[CatchSample, ...]:
    """Catch the part from each start orientation (fence at 0, part ``gap_mm`` above
    it at x = 0) and compare with ``planning.mechanics.push.catch``."""
    w = world if world is not None else TwinWorld(part, station)
    out = []
    for th in np.asarray(theta0_deg, dtype=np.float64):
        w.reset()
        plant = TwinPlant(w.station, None, world=w)
        plant.feed(part, theta_deg=float(th), x_mm=0.0, gap_mm=gap_mm)
        c = primitives.catch(plant)
        try:
            bound = limits.catch_time_bound_s(part, float(th), station.belt_speed_mm_s,
                                              gap_mm=gap_mm)
        except Exception:  # balanced on a vertex: no finite bound
            bound = math.inf
        out.append(CatchSample(
            theta0_deg=float(th), theta_deg=c.theta_deg,
            expected_deg=float(mechanics.catch(part, float(th))),
            limit_distance_deg=limit_distance_deg(part, float(th)),
            settled=c.settled, settle_time_s=c.settle_time_s, bound_s=bound, wall_s=c.wall_s,
        ))
    return tuple(out)


def measure_guard_band_deg(
    part: Part,
    station: TwinStation,
    *,
    offsets_deg: tuple[float, ...] = (0.1, 0.2, 0.35, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 5.0),
    seeds: int = 3,
) -> tuple[float, tuple[CatchSample, ...]]:
    """Catch from both sides of every resting-range limit at growing offsets, on
    ``seeds`` differently seeded parts (the friction spread differs per seed); the
    guard band is the largest offset at which the twin disagreed with the push
    function (0 when it never did). Returns (band, samples)."""
    lims = mechanics.resting_ranges(part)[:, 0]
    starts = [b + s * d for b in lims for d in offsets_deg for s in (-1.0, 1.0)]
    samples: list[CatchSample] = []
    for seed in range(seeds if station.friction_spread > 0 else 1):
        samples.extend(measure_catches(part, station, starts,
                                       world=TwinWorld(part, station, seed=seed)))
    bad = [s.limit_distance_deg for s in samples if not s.agrees]
    return (max(bad) if bad else 0.0), tuple(samples)


def _x_near_stop(part: Part, station: TwinStation, theta_deg: float, side: str,
                 gap_mm: float) -> float:
    """Centre-of-mass x (station frame, fence at 0) that puts the part ``gap_mm`` from
    the ``side`` stop."""
    c, s = math.cos(math.radians(theta_deg)), math.sin(math.radians(theta_deg))
    q = part.hull_points - part.com
    x = c * q[:, 0] - s * q[:, 1]
    px = station.pivot_mm[0]
    if side == "right":
        return float(px + station.right_mm - gap_mm - x.max())
    return float(px + station.left_mm + gap_mm - x.min())


def _rest_at(part: Part, station: TwinStation, theta_deg: float, x_mm: float) -> TwinPlant:
    w = TwinPlant(station, None, world=TwinWorld(part, station))
    w.feed(part, theta_deg=theta_deg, x_mm=x_mm, gap_mm=0.3)
    c = primitives.catch(w)
    if not _same(c.theta_deg, theta_deg):
        raise PrimitiveFailed(
            f"could not rest {part.name!r} at {theta_deg:.2f} deg (it settled at "
            f"{c.theta_deg:.2f})"
        )
    return w


def measure_max_tilt_deg(
    part: Part,
    station: TwinStation,
    theta_deg: float,
    side: str,
    *,
    iterations: int = 6,
    lo_deg: float = 2.0,
    hi_deg: float = 89.0,
    start_gap_mm: float = 5.0,
) -> float:
    """Largest tilt (deg) at which the twin slides the part resting at ``theta_deg``
    to the ``side`` stop without turning it by more than ``TURN_TOL_DEG`` (bisection).

    The part starts ``start_gap_mm`` from the stop, so that slow small tilts finish;
    a part that slides from farther arrives faster (at most the belt speed times the
    sine of the tilt) and may turn at a smaller angle on impact."""
    if side not in ("right", "left"):
        raise ValueError(f"side: expected 'right' or 'left', got {side!r}")
    stop: Stop = "right" if side == "right" else "left"
    x0 = _x_near_stop(part, station, theta_deg, side, start_gap_mm)

    def ok(angle: float) -> bool:
        w = _rest_at(part, station, theta_deg, x0)
        try:
            t = primitives.tilt(w, stop, angle_deg=angle, timeout_s=60.0)
        except PrimitiveFailed:
            return False
        return abs(t.rotated_deg) <= TURN_TOL_DEG and t.at_stop

    if not ok(lo_deg):
        return 0.0
    if ok(hi_deg):
        return hi_deg
    return limits.largest_passing(ok, lo_deg, hi_deg, iterations=iterations)


def measure_max_belt_speed_mm_s(
    part: Part,
    station: TwinStation,
    theta_deg: float,
    alpha_deg: float,
    *,
    hold_stop: bool = True,
    iterations: int = 6,
    hi_mm_s: float = 160.0,
) -> float:
    """Largest belt speed (mm/s) at which a stable push of ``alpha_deg`` keeps the
    part fixed to the fence (no turn beyond ``TURN_TOL_DEG`` and, with ``hold_stop``,
    still at the stop), at the station's push speed (bisection).

    The push starts at fence angle 0 with the part caught against the stop (compare
    with ``limits.max_stable_belt_speed_mm_s(..., start_deg=0)``): a tilt first would
    mix in the tilt's own limit, which depends on the belt speed too (a slow belt
    cannot keep the part on a fence tilting away from it)."""

    def ok(v: float) -> bool:
        st = station.with_(belt_speed_mm_s=v)
        side = primitives.side_for_action(alpha_deg)
        w = _rest_at(part, st, theta_deg, _x_near_stop(part, st, theta_deg, side, 0.2))
        try:
            p = primitives.stable_push(w, alpha_deg)
        except PrimitiveFailed:
            return False
        return p.max_slip_deg <= TURN_TOL_DEG and not (hold_stop and p.left_stop)

    if not ok(1.0):
        return 0.0
    if ok(hi_mm_s):
        return hi_mm_s
    return limits.largest_passing(ok, 1.0, hi_mm_s, iterations=iterations)


@dataclass(frozen=True, slots=True)
class LimitsReport:
    """Twin against analytic values for one part on one station.

    ``tilt`` rows: (theta_deg, side, analytic_still_deg, analytic_tilting_deg, twin_deg):
    Fig. 4.3 treats the fence as still; :func:`limits.max_tilt_moving_deg` includes
    the fence's motion during the tilt, which is what the twin (and a station) sees.
    ``push`` rows: (theta_deg, alpha_deg, analytic_mm_s, twin_mm_s).
    ``catches``: random catches; ``guard_band_deg``: measured band.
    """

    part: str
    station: TwinStation
    tilt: tuple[tuple[float, str, float, float, float], ...]
    push: tuple[tuple[float, float, float, float], ...]
    catches: tuple[CatchSample, ...]
    guard_band_deg: float
    wall_s: float

    def table(self) -> str:
        st = self.station
        lines = [f"primitive limits for {self.part}: belt {st.belt_speed_mm_s:g} mm/s, "
                 f"push {st.push_speed_dps:g} deg/s, tilt {st.tilt_speed_dps:g} deg/s, "
                 f"fence {st.fence_length_mm:g} mm, friction {st.fence_friction:g}"]
        lines.append("  max tilt angle          theta  stop   Fig. 4.3 (still)  tilting  twin")
        for th, side, a, m, t in self.tilt:
            flag = "  <-- disagree" if abs(m - t) > 10.0 else ""
            lines.append(f"  {'':<22}{th:6.1f}  {side:<5} {a:12.1f} {m:12.1f} {t:6.1f}{flag}")
        lines.append("  max belt speed, stable push from 0 (Fig. 4.7)  theta  alpha  analytic"
                     "  twin  [mm/s]")
        for th, al, a, t in self.push:
            flag = "  <-- disagree" if abs(a - t) > max(3.0, 0.5 * max(a, t)) else ""
            lines.append(f"  {'':<47}{th:5.1f} {al:+6.1f} {a:8.1f} {t:6.1f}{flag}")
        cs = self.catches
        if cs:
            far = [c for c in cs if c.limit_distance_deg >= self.guard_band_deg]
            agree = sum(c.agrees for c in far)
            times = np.array([c.settle_time_s for c in cs if c.settled])
            ratio = np.array([c.settle_time_s / c.bound_s for c in cs
                              if c.settled and math.isfinite(c.bound_s) and c.bound_s > 0])
            lines.append(f"  catches: {agree}/{len(far)} agree with the push function away "
                         f"from the guard band ({self.guard_band_deg:.2f} deg measured)")
            wall = float(np.mean([c.wall_s for c in cs]))
            if len(times):
                lines.append(f"  catch settle time: median {np.median(times):.2f} s, max "
                             f"{times.max():.2f} s simulated; wall {wall:.3f} s per catch")
            if len(ratio):
                lines.append("  settle time / Peshkin bound (App. A): median "
                             f"{np.median(ratio):.2f}, max {ratio.max():.2f}")
        lines.append(f"  ({self.wall_s:.1f} s wall)")
        return "\n".join(lines)


def check_limits(
    part: Part,
    station: TwinStation,
    *,
    alphas_deg: tuple[float, ...] = (60.0, -60.0),
    catches: int = 24,
    seed: int = 0,
    iterations: int = 4,
) -> LimitsReport:
    """Measure the twin's primitive limits for every stable state and compare them
    with :mod:`planning.mechanics.limits`."""
    wall0 = time.perf_counter()
    states = mechanics.stable_orientations(part)
    tilt_rows = []
    for th in states:
        for side in ("right", "left"):
            a = limits.max_tilt_deg(part, float(th), side, half_length_mm=station.half_length_mm,
                                    stop_height_mm=station.stop_height_mm)
            m = limits.max_tilt_moving_deg(part, float(th), side, station.geometry,
                                           supports=station.supports)
            t = measure_max_tilt_deg(part, station, float(th), side, iterations=iterations)
            tilt_rows.append((float(th), side, a, m, t))
    push_rows = []
    for th in states:
        for al in alphas_deg:
            a = limits.max_stable_belt_speed_mm_s(part, float(th), al, station.geometry,
                                                  supports=station.supports, start_deg=0.0)
            t = measure_max_belt_speed_mm_s(part, station, float(th), al, iterations=iterations)
            push_rows.append((float(th), al, a, t))
    band, _ = measure_guard_band_deg(part, station)
    rng = np.random.default_rng(seed)
    cs = measure_catches(part, station, rng.uniform(0.0, 360.0, catches))
    return LimitsReport(part=part.name, station=station, tilt=tuple(tilt_rows),
                        push=tuple(push_rows), catches=cs, guard_band_deg=band,
                        wall_s=time.perf_counter() - wall0)
