"""One check of both eject modes, for every simulated world: a plan made for the mode,
its station motions, run with the one executor until the part has left."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from celld.config import load_station
from drivers.executor import PlanRun, run_plan
from drivers.world import World
from planning.mechanics.station import StationGeometry
from planning.orienting.execution import ExecutablePlan, prepare_plan
from planning.orienting.plan import EjectMode
from planning.orienting.planner import plan_orienting
from planning.part import Part

ROOT = Path(__file__).resolve().parents[2]
STATION = load_station(ROOT / "configs" / "station.toml")
GEO = StationGeometry(STATION.belt, STATION.fence)
#: A released part's turn on its way out, and its edge's distance from the goal, deg.
TOL_DEG = 2.0


def plan_for(name: str, eject: EjectMode) -> tuple[Part, ExecutablePlan]:
    """The packaged part's plan on the packaged station, and its motions, for ``eject``."""
    part = STATION.part_file(name).part
    plan = plan_orienting([part], STATION.sensor, goal="edge", station=GEO, eject=eject)
    return part, prepare_plan(plan, [part], STATION.sensor, GEO, eject=eject)


def _wrap(d: float) -> float:
    return (d + 180.0) % 360.0 - 180.0


def check_ejected(world: World, run: PlanRun, ex: ExecutablePlan) -> None:
    """The part reached its goal and left downstream: in ``stop`` from the right stop,
    in ``release`` in the orientation it had on the fence (the goal's, turned by the
    fence's angle when the swing began) and wherever along the fence it was."""
    assert run.ok and run.goal is not None, run.failure
    e = run.ejected
    assert e is not None, "no eject"
    uid = e.uid
    world.run_until(lambda w: any(x.uid == uid for x in w.exits()), timeout_s=60.0)
    left = [x for x in world.exits() if x.uid == uid]
    assert left, "the part did not leave"
    e = replace(e, exit=left[-1])
    assert e.exit is not None and e.exit.reason == "downstream", e.exit
    assert abs(_wrap(e.theta_deg - run.goal.theta_deg)) <= TOL_DEG, (e, run.goal)
    assert e.swing_deg == -90.0
    if ex.eject == "stop":
        assert e.stop == "right", e
    else:
        turn = _wrap(e.exit.theta_deg - e.world_theta_deg)
        assert abs(turn) <= TOL_DEG, (turn, e)


def run_both(world: World, ex: ExecutablePlan) -> PlanRun:
    """The plan on the part arriving at ``world``'s fence, ejected at the goal."""
    return run_plan(world, ex.plan, motions=ex, final_tilt=True, eject_at_goal=True)
