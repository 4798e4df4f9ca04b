"""Both eject modes on the kinematic station simulator (the packaged station)."""

from __future__ import annotations

import pytest

from drivers.sim import SimParams, StationSimulator, Supply
from tests.drivers.eject_check import GEO, STATION, check_ejected, plan_for, run_both


@pytest.mark.parametrize("eject", ["stop", "release"])
@pytest.mark.parametrize("name", ["triangle", "tab"])
def test_both_modes_leave_downstream_in_the_simulator(name: str, eject: str) -> None:
    """Arriving parts are oriented and leave downstream: from the right stop (stop), in
    the goal orientation (release), several arrivals each (root goals and goals after
    pushes)."""
    part, ex = plan_for(name, eject)  # type: ignore[arg-type]
    sim = StationSimulator(GEO, SimParams(step_s=0.01, supply_interval_s=0.0, seed=3),
                           curtain=STATION.sensor, supply=Supply([part]))
    depths = set()
    for _ in range(5):
        run = run_both(sim, ex)
        check_ejected(sim, run, ex)
        depths.add(len(run.actions_deg))
    assert len(depths) > 1, "the arrivals all took the same path"
