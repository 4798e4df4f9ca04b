"""A planned 1JOC feeding plan run through the station simulator (drivers.sim), not our executor."""

from __future__ import annotations

import pytest

from drivers.onejoc import run_onejoc_plan
from drivers.sim import SimParams, StationSimulator
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.part import make_part
from planning.transfer.onejoc.model import OneJocStation
from planning.transfer.onejoc.planner import plan_onejoc

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]])


@pytest.mark.parametrize(("start", "goal"), [(((0, 1), 90.0), ((2, 0), 100.0)),
                                             (((0, 1), 120.0), ((1, 2), 80.0))])
def test_planned_plan_reaches_the_goal_in_the_station_simulator(
    start: tuple[tuple[int, int], float], goal: tuple[tuple[int, int], float]
) -> None:
    """The simulator's own mechanics take the part through every step to the goal."""
    station = OneJocStation(belt_speed_mm_s=20.0, fence_length_mm=250.0, push_speed_dps=30.0,
                            drop_speed_dps=60.0, friction=0.5, min_stable_radius_mm=40.0)
    plan = plan_onejoc(TRIANGLE, station, start, goal, starts=2)
    fence = Fence(length_mm=250.0, pivot_mm=(-150.0, 0.0), pivot_along_mm=0.0,
                        push_speed_dps=30.0, drop_speed_dps=60.0, friction=0.5)
    sim = StationSimulator(
        StationGeometry(fence=fence, belt=Belt(speed_mm_s=20.0, width_mm=400.0)),
        SimParams(step_s=0.002),
    )
    run = run_onejoc_plan(sim, TRIANGLE, plan.to_json())
    for state, step in zip(run.after_step, plan.steps, strict=True):
        assert state.edge == step.edge_after
        assert state.r_mm == pytest.approx(step.r_after_mm, abs=1e-6)
    assert run.edge_ok and abs(run.r_error_mm) < 1e-6
    # Our executor's timing model and the simulator's agree to a few simulation steps.
    assert run.time_s == pytest.approx(plan.time_s, abs=0.05 * len(plan.steps) + 0.05)
