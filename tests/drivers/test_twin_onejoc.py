"""A planned 1JOC transfer plan run end to end in the MuJoCo twin (one short trial)."""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")

from drivers.twin.experiments.onejoc import run_onejoc_trials
from drivers.twin.station import TwinStation
from planning.mechanics.station import Belt, Fence
from planning.part import make_part
from planning.transfer.onejoc.model import OneJocStation
from planning.transfer.onejoc.planner import plan_onejoc

pytestmark = [pytest.mark.twin, pytest.mark.timeout(120)]

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]])


def test_a_jog_turn_jog_plan_lands_on_the_goal_edge_near_the_goal_radius() -> None:
    """Jog, turn (edge [0, 1] -> [2, 0]) and jog in the twin: the goal edge, within 3 mm."""
    station = OneJocStation(belt_speed_mm_s=20.0, fence_length_mm=250.0, push_speed_dps=30.0,
                            drop_speed_dps=60.0, friction=0.5, min_stable_radius_mm=40.0)
    plan = plan_onejoc(TRIANGLE, station, ((0, 1), 90.0), ((2, 0), 100.0), starts=2)
    twin = TwinStation(belt=Belt(width_mm=400.0), fence=Fence(
        length_mm=250.0, pivot_mm=(-125.0, 0.0), pivot_along_mm=0.0, push_speed_dps=30.0,
        drop_speed_dps=60.0, friction=0.5))
    got = run_onejoc_trials(twin, TRIANGLE, plan.to_json(), trials=1)
    (t,) = got.trials
    assert t.failure is None and t.edge == (2, 0)
    assert [e for e, _ in t.after_step] == [s.edge_after for s in plan.steps]
    assert abs(t.r_error_mm) < 3.0
    assert got.on_goal_edge == 1 and "1/1 on the goal edge" in got.table()


def test_a_station_that_is_not_a_1joc_is_refused() -> None:
    """The pivot in the middle of the fence is not the 1JOC of ch. 3."""
    with pytest.raises(ValueError, match="pivot_along_mm"):
        run_onejoc_trials(TwinStation(), TRIANGLE, {}, trials=1)
