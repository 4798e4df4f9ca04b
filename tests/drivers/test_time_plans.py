"""Time-objective plans (``objective="time"``) executed on the kinematic simulator.

Each plan is made for the packaged station, prepared with its motions, and run by the
one plan executor (:func:`drivers.executor.run_plan`) on the station simulator, from
every stable state (the part placed resting on the fence) and from a grid of arrival
orientations and places: it ends on the plan's goal edge wherever the worst-case plan
does. Under the cycle model the time
plan is never slower (expected) than the worst-case plan of the same station.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from celld.config import load_station
from drivers.executor import run_plan
from drivers.sim import SimParams, StationSimulator
from planning.orienting.build import build_model
from planning.orienting.cycle import arrival_window_mm
from planning.orienting.execution import ExecutablePlan, prepare_plan
from planning.orienting.plan import Plan
from planning.orienting.planner import plan_orienting
from planning.orienting.simulate import congruent
from planning.orienting.timeplan import plan_time_optimal, with_cycle

STATION = load_station(Path(__file__).resolve().parents[2] / "celld" / "data" / "station.toml")
NAMES = ("triangle", "bracket")


@functools.cache
def _time_plan(name: str) -> tuple[Plan, ExecutablePlan]:
    part = STATION.part_file(name).part
    plan = plan_time_optimal([part], STATION.sensor, STATION.geometry, goal="edge",
                             min_action_range_deg=STATION.planner.min_action_range_deg,
                             max_action_deg=STATION.fence.max_action_deg)
    return plan, prepare_plan(plan, [part], STATION.sensor, STATION.geometry)


def _on_goal(plan: Plan, edge: tuple[int, int], theta_deg: float) -> bool:
    goal = next(plan.goals())
    if edge == goal.edge:
        return True
    period = plan.symmetry_period_deg
    return period is not None and congruent(theta_deg, goal.theta_deg, period)


def _failures(plan: Plan, ex: ExecutablePlan) -> dict[tuple[str, object], str]:
    """Run ``plan`` with its motions from every stable state (placed resting on the fence
    at the pivot) and from arrivals every 30 deg at three places across the arrival
    window (a fresh simulator each, same seed): the starts that did not end on the goal,
    with why."""
    part = ex.parts[0]
    lo, hi = arrival_window_mm(part, STATION.geometry)
    starts: list[tuple[str, object]] = [("state", st.edge)
                                        for st in build_model([part], STATION.sensor).states]
    starts += [("arrival", (float(th), (lo, 0.5 * (lo + hi), hi)[k % 3]))
               for k, th in enumerate(np.arange(7.0, 360.0, 30.0))]
    out: dict[tuple[str, object], str] = {}
    for kind, start in starts:
        sim = StationSimulator(STATION.geometry, SimParams(step_s=0.01, seed=11),
                               curtain=STATION.sensor)
        if kind == "state":
            sim.place_on_fence(part, start)  # type: ignore[arg-type]
        else:
            theta, x = start  # type: ignore[misc]
            sim.feed(part, theta_deg=theta, x_mm=x + STATION.geometry.fence.pivot_mm[0])
        run = run_plan(sim, plan, motions=ex)
        if run.failure is not None or run.goal is None:
            out[(kind, start)] = run.failure or "no goal"
        elif run.final.edge is None or not _on_goal(plan, run.final.edge,
                                                    run.final.theta_deg):
            out[(kind, start)] = f"ended on {run.final.edge}"
    return out


@pytest.mark.parametrize("name", NAMES)
def test_time_plans_end_on_their_goal_in_the_simulator(name: str) -> None:
    """The time plan, executed with its station motions from every stable state and a
    grid of arrivals, ends on its goal wherever the worst-case objective's plan does
    (choosing the actions within their ranges loses no start), and from most starts.

    Both plans fail from a few starts on the packaged station, for reasons of the
    execution, not of the action chosen (reported to the lead, issue 11): the bracket on
    (1,2) pushed from the left stop turns at the stop in the simulator (the workspace's
    stable-push condition holds it), and a part arriving near the left stop tips there
    during the slow tilt before its push."""
    plan, ex = _time_plan(name)
    part = ex.parts[0]
    worst = plan_orienting([part], STATION.sensor, goal="edge",
                           max_action_deg=STATION.fence.max_action_deg, station=STATION.geometry)
    time_fails = _failures(plan, ex)
    worst_fails = _failures(worst, prepare_plan(worst, [part], STATION.sensor,
                                                STATION.geometry))
    assert set(time_fails) <= set(worst_fails), (time_fails, worst_fails)
    starts = len(build_model([part], STATION.sensor).states) + 12
    assert len(time_fails) <= 0.2 * starts, time_fails


@pytest.mark.parametrize("name", NAMES)
def test_time_plan_is_never_slower_than_the_worst_case_plan(name: str) -> None:
    """Under the cycle model the time plan's expected cycle is at most the worst-case
    objective's plan's; both figures are in the plan document and survive a round trip,
    and a plan of the other objectives writes neither key (old readers read it)."""
    plan, _ = _time_plan(name)
    part = STATION.part_file(name).part
    worst = plan_orienting([part], STATION.sensor, goal="edge",
                           max_action_deg=STATION.fence.max_action_deg, station=STATION.geometry)
    assert "expected_cycle_s" not in worst.to_dict() and "worst_cycle_s" not in worst.to_dict()
    timed = with_cycle(worst, prepare_plan(worst, [part], STATION.sensor, STATION.geometry),
                       STATION.sensor, STATION.geometry)
    assert plan.expected_cycle_s is not None and timed.expected_cycle_s is not None
    assert plan.expected_cycle_s <= timed.expected_cycle_s
    assert plan.expected_cycle_s <= (plan.worst_cycle_s or 0.0)
    again = Plan.from_dict(plan.to_dict())
    assert (again.expected_cycle_s, again.worst_cycle_s) == (plan.expected_cycle_s,
                                                             plan.worst_cycle_s)
