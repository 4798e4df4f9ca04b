"""Orienting plans from the planners executed on the physical station simulator.

The planners' own checks run plans on the exact push function; here the same plans run
on the time-stepped simulator (arrival, catch, curtain reading, tilt, stable push,
release, catch, eject), so a mismatch between the two models shows up as a part that
does not reach its goal.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from drivers.executor import run_plan
from drivers.primitives import eject, tilt
from drivers.sim import SimParams, StationSimulator, Supply
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.orienting.plan import Act, Node, Plan
from planning.orienting.planner import plan_orienting
from planning.orienting.sensor import Curtain
from planning.part import Part, make_part

try:  # Python 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib  # type: ignore[no-redef]

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "parts"
CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)
#: On a fixed pivot, a part pushed much past 90 degrees hangs on the fence's downstream
#: side once released and the returning fence may scoop it (the thesis's rolling pivot
#: avoids this, §4.1). Measured with a 90 deg/s drop: pushes up to 135 deg always ended
#: on push(theta + alpha), 135-150 deg in 82 % of trials, 165-178 deg in 58 %. The plans
#: checked here are planned within this bound (the station's ``max_action_deg``).
FIXED_PIVOT_MAX_ACTION_DEG = 135.0


def _load(name: str) -> Part:
    data = tomllib.loads((CONFIGS / f"{name}.toml").read_text())["part"]
    return make_part(data["name"], data["vertices"], com=data.get("com"),
                     goal_edge=data.get("goal_edge"))


def _actions(node: Node) -> list[float]:
    out: list[float] = []
    for b in node.branches:
        if isinstance(b.then, Act):
            out.append(b.then.action_deg)
            out.extend(_actions(b.then.next))
    return out


CASES = [("triangle", True, "any"), ("triangle", False, "any"), ("bracket", False, "any"),
         ("bracket", True, "any"), ("triangle", False, "edge"), ("bracket", False, "edge"),
         ("triangle+bracket", False, "any"), ("triangle+bracket", False, "edge")]


@pytest.mark.parametrize(("names", "sensorless", "goal"), CASES)
def test_plans_orient_arriving_parts_on_the_simulated_station(names: str, sensorless: bool,
                                                              goal: str) -> None:
    """Eight arrivals in random poses (a mixed supply for several parts): every run ends on
    the plan's goal, and a multi-part plan names the part that really arrived."""
    parts = [_load(n) for n in names.split("+")]
    plan: Plan = plan_orienting(parts, CURTAIN, sensorless=sensorless, goal=goal,
                                max_action_deg=FIXED_PIVOT_MAX_ACTION_DEG)
    assert all(abs(a) < FIXED_PIVOT_MAX_ACTION_DEG for a in _actions(plan.root))
    # The belt wider than the fence: no stop lies beyond a belt edge.
    station = StationGeometry(Belt(width_mm=400.0), Fence(drop_speed_dps=90.0))
    sim = StationSimulator(station, SimParams(step_s=0.01, supply_interval_s=0.0, seed=5),
                           curtain=CURTAIN, supply=Supply(parts))
    goals = []
    for _ in range(8):
        run = run_plan(sim, plan)
        assert run.failure is None and run.goal is not None, run
        assert run.final.part.name == run.goal.part
        assert run.final.edge == run.goal.edge, (run.readings, run.actions_deg)
        goals.append(run.goal.edge)
        tilt(sim, "right")
        eject(sim)
    sim.set_supply(None)
    sim.run_until(lambda s: s.parts_in_station == 0, timeout_s=60.0)
    # Every part left downstream on its goal edge; none slipped past uncaught.
    assert [e.last_edge for e in sim.exits()] == goals
    assert all(e.reason == "downstream" for e in sim.exits())
    assert {e.part for e in sim.exits()} == {p.name for p in parts}
