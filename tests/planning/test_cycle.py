"""The cycle model: the slide during a tilt, the order of its timings, its inputs."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest

from celld.config import load_station
from planning.mechanics.timing import slide_done_s, slide_time_s
from planning.orienting.cycle import (
    PHASES,
    Arrival,
    Controller,
    arrival_window_mm,
    cycle_estimates,
    cycle_of_arrival,
)
from planning.orienting.execution import ExecutablePlan, prepare_plan
from planning.orienting.planner import plan_orienting
from planning.orienting.simulate import simulate_many

ROOT = Path(__file__).resolve().parents[2]
STATION = load_station(ROOT / "celld" / "data" / "station.toml")


def _integrated_slide_s(distance_mm: float, tilt_deg: float, speed_dps: float, v: float,
                        mu: float, dt: float = 1e-4) -> float:
    """Step the fence angle and the part's slide (belt drag against the friction cone)."""
    t = s = 0.0
    while s < distance_mm:
        tau = math.radians(min(abs(tilt_deg), speed_dps * t))
        s += max(0.0, v * (math.sin(tau) - mu * math.cos(tau))) * dt
        t += dt
    return t


@pytest.mark.parametrize(("distance", "tilt", "speed", "mu"), [
    (5.0, 20.0, 6.0, 0.15),     # done during the tilt
    (120.0, 20.0, 6.0, 0.15),   # done after it
    (60.0, 35.0, 30.0, 0.0),    # frictionless, fast tilt
])
def test_slide_during_tilt_matches_integration(distance: float, tilt: float, speed: float,
                                               mu: float) -> None:
    """The actual slide (sliding from the friction angle on, during the tilt too) agrees
    with a step-by-step integration, and never exceeds the tilt plus the worst slide."""
    got = slide_done_s(distance, -tilt, speed, 20.0, mu)
    assert got == pytest.approx(_integrated_slide_s(distance, tilt, speed, 20.0, mu), abs=2e-3)
    assert got <= tilt / speed + slide_time_s(distance, 20.0, tilt, mu) + 1e-9
    assert slide_done_s(0.0, -tilt, speed, 20.0, mu) == 0.0


def test_slide_below_friction_angle_is_refused() -> None:
    """A tilt that does not pass the friction angle never slides: a ValueError."""
    with pytest.raises(ValueError, match="friction angle"):
        slide_done_s(10.0, 5.0, 6.0, 20.0, 0.15)


@functools.cache
def _prepared(name: str, eject: str = "stop") -> ExecutablePlan:
    part = STATION.part_file(name).part
    plan = plan_orienting([part], STATION.sensor, goal="edge",
                          max_action_deg=STATION.fence.max_action_deg, station=STATION.geometry,
                          eject=eject)
    # Executed: every orientation of a grid ends on the goal edge.
    runs = simulate_many(plan, [part], STATION.sensor, theta0_deg=np.arange(0.5, 360.0, 3.0))
    assert runs.reached(plan.symmetry_period_deg).all()
    return prepare_plan(plan, [part], STATION.sensor, STATION.geometry, eject=eject)


@pytest.mark.parametrize("name", ["bracket", "triangle"])
def test_bound_expected_worst_in_order(name: str) -> None:
    """Bound <= expected <= worst; stop sensors and the release eject only shorten the
    cycle (never below the bound of the same eject), and the phases sum to the cycle."""
    ex = _prepared(name)
    today = cycle_estimates(ex, STATION.sensor, STATION.geometry, grid_deg=6.0,
                            positions=3)[name]
    assert set(today.expected.phases_s) == set(PHASES)
    assert today.bound.total_s < today.expected.total_s <= today.worst.total_s
    assert today.expected.parts_per_min == pytest.approx(60.0 / today.expected.total_s)
    sensed = cycle_estimates(ex, STATION.sensor, STATION.geometry, grid_deg=6.0, positions=3,
                             controller=Controller(stop_sensors=True))[name]
    assert sensed.expected.phases_s["slide"] < today.expected.phases_s["slide"]
    assert sensed.bound.total_s <= sensed.expected.total_s < today.expected.total_s
    # Without stop sensors a release waits only for the slide that clears the pivot
    # (or none), not the whole fence's; with them a stop eject can be as quick.
    released = cycle_estimates(_prepared(name, "release"), STATION.sensor,
                               STATION.geometry, grid_deg=6.0, positions=3)[name]
    assert released.expected.phases_s["eject"] < today.expected.phases_s["eject"]
    assert released.bound.total_s <= released.expected.total_s
    # The bound does not depend on the controller's waits.
    assert sensed.bound.total_s == pytest.approx(today.bound.total_s)


def test_arrival_far_from_the_stop_slides_longer_with_stop_sensors() -> None:
    """With stop sensors the first slide depends on where the part arrived: farther from
    the push's stop, longer; without them the controller waits the worst case anyway."""
    ex = _prepared("bracket")
    lo, hi = arrival_window_mm(ex.parts[0], STATION.geometry)
    # An arrival that needs a push (the plan's root branches to an Act for it).
    theta = next(th for th in np.arange(1.0, 360.0, 7.0)
                 if cycle_of_arrival(ex, STATION.sensor, STATION.geometry, part="bracket",
                                     theta_deg=float(th), x_mm=0.0).phases_s["push"] > 0)
    ctl = Controller(stop_sensors=True)
    sensed = [cycle_of_arrival(ex, STATION.sensor, STATION.geometry, part="bracket",
                               theta_deg=float(theta), x_mm=x, controller=ctl).phases_s["slide"]
              for x in (lo, hi)]
    # The window spans ~150 mm: one end is far from the push's stop, the other near it.
    assert abs(sensed[0] - sensed[1]) > 5.0
    blind = [cycle_of_arrival(ex, STATION.sensor, STATION.geometry, part="bracket",
                              theta_deg=float(theta), x_mm=x).phases_s["slide"] for x in (lo, hi)]
    assert blind[0] == blind[1] > max(sensed)


def test_bad_inputs_are_named() -> None:
    """A negative latency or a reversed window names the field."""
    with pytest.raises(ValueError, match=r"Controller\.read_s"):
        Controller(read_s=-1.0)
    with pytest.raises(ValueError, match=r"Arrival\.window_mm"):
        Arrival(window_mm=(10.0, -10.0))
    with pytest.raises(ValueError, match="positions"):
        cycle_estimates(_prepared("triangle"), STATION.sensor, STATION.geometry, positions=0)


@pytest.mark.parametrize("name", ["bracket", "triangle", "tab"])
def test_faster_tilts_are_shallower_and_toward_the_same_stop(name: str) -> None:
    """Each motion's alternative tilts (for the bound) are at faster speeds, toward the
    same stop, no steeper than the prepared tilt and steeper than the friction angle."""
    part = STATION.part_file(name).part
    plan = plan_orienting([part], STATION.sensor, goal="edge",
                          max_action_deg=STATION.fence.max_action_deg, station=STATION.geometry)
    runs = simulate_many(plan, [part], STATION.sensor, theta0_deg=np.arange(0.5, 360.0, 5.0))
    assert runs.reached(plan.symmetry_period_deg).all()
    ex = prepare_plan(plan, [part], STATION.sensor, STATION.geometry)
    friction_deg = math.degrees(math.atan(STATION.fence.friction))
    motions = [*ex.motions.values(), ex.reject]
    assert any(m.faster for m in motions)  # a slow tilt was chosen somewhere: not vacuous
    for m in motions:
        for t in m.faster:
            assert t.tilt_speed_dps > m.tilt_speed_dps
            assert math.copysign(1.0, t.tilt_deg) == math.copysign(1.0, m.tilt_deg)
            assert friction_deg < abs(t.tilt_deg) <= abs(m.tilt_deg)
