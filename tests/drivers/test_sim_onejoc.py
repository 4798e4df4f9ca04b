"""A 1JOC feeding plan (celld.1joc-plan/1) executed by the station simulator."""

from __future__ import annotations

import math

import pytest

from drivers.onejoc import run_onejoc_plan
from drivers.sim import SimParams, StationSimulator
from planning.mechanics.station import Fence, StationGeometry
from planning.part import make_part

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]])


def _onejoc_station() -> StationSimulator:
    """Thesis ch. 3: the pivot at the belt's edge, the fence along +x over the belt."""
    fence = Fence(length_mm=250.0, pivot_mm=(-150.0, 0.0), pivot_along_mm=0.0,
                        push_speed_dps=30.0, drop_speed_dps=60.0, friction=0.5)
    return StationSimulator(StationGeometry(fence=fence), SimParams(step_s=0.002))


def _plan(r0: float) -> tuple[dict[str, object], float]:
    """Two jogs and a turn, with the goal radius worked out from the contract alone."""
    r1 = r0 * math.cos(math.radians(20.0))  # jog +20: r cos A
    r2 = r1 / math.cos(math.radians(-15.0))  # jog -15: r / cos A
    p, q = 50.0, -40.0  # edge (2, 0) is 90 deg past (0, 1): P - Q = 90
    # On edge (0, 1), vertex 2 sits 30 mm above vertex 0; raised by P it is at world x
    # r2 cos P - 30 sin P and lands on the fence at Q at distance x / cos Q.
    r3 = (r2 * math.cos(math.radians(p)) - 30.0 * math.sin(math.radians(p))) / math.cos(
        math.radians(q))
    plan = {
        "format": "celld.1joc-plan/1", "part": "triangle",
        "start": {"edge": [0, 1], "r_mm": r0}, "goal": {"edge": [2, 0], "r_mm": r3},
        "steps": [
            {"kind": "jog", "angle_deg": 20.0, "edge_after": [0, 1], "r_after_mm": r1},
            {"kind": "jog", "angle_deg": -15.0, "edge_after": [0, 1], "r_after_mm": r2},
            {"kind": "turn", "raise_deg": p, "drop_deg": q, "edge_after": [2, 0],
             "r_after_mm": r3},
        ],
        "stages": 1, "time_s": 0.0,
    }
    return plan, r3


def test_simulated_1joc_plan_reaches_the_goal_edge_and_radius() -> None:
    """Jogs change r by cos A, a turn lands the next edge; the simulator ends at the goal."""
    sim = _onejoc_station()
    plan, r_goal = _plan(90.0)
    run = run_onejoc_plan(sim, TRIANGLE, plan)
    assert run.start.edge == (0, 1) and run.start.r_mm == pytest.approx(90.0, abs=1e-9)
    steps = plan["steps"]
    assert isinstance(steps, list)
    for state, step in zip(run.after_step, steps, strict=True):
        assert state.edge == tuple(step["edge_after"])
        assert state.r_mm == pytest.approx(step["r_after_mm"], abs=1e-6)
    assert run.edge_ok and abs(run.r_error_mm) < 1e-6
    assert run.final.r_mm == pytest.approx(r_goal, abs=1e-6)


def test_a_slipping_fence_breaks_the_no_slip_jog() -> None:
    """On a frictionless fence the jog's contact slides, so r misses r cos A."""
    fence = Fence(length_mm=250.0, pivot_mm=(-150.0, 0.0), pivot_along_mm=0.0,
                        drop_speed_dps=60.0, friction=0.0)
    sim = StationSimulator(StationGeometry(fence=fence), SimParams(step_s=0.002))
    plan, _ = _plan(90.0)
    plan["steps"] = plan["steps"][:1]  # type: ignore[index]
    run = run_onejoc_plan(sim, TRIANGLE, plan)
    assert run.final.edge == (0, 1)
    assert abs(run.final.r_mm - 90.0 * math.cos(math.radians(20.0))) > 0.5  # type: ignore[operator]


@pytest.mark.parametrize(
    ("patch", "match"),
    [({"format": "celld.plan/1"}, "format"), ({"part": "bracket"}, "not 'triangle'"),
     ({"steps": [{"kind": "spin"}]}, "kind"),
     ({"steps": [{"kind": "jog", "angle_deg": 95.0}]}, "angle_deg")],
)
def test_malformed_plans_are_refused(patch: dict[str, object], match: str) -> None:
    """A plan that is not a valid celld.1joc-plan/1 for this part is a ValueError."""
    plan, _ = _plan(90.0)
    plan.update(patch)
    with pytest.raises(ValueError, match=match):
        run_onejoc_plan(_onejoc_station(), TRIANGLE, plan)
