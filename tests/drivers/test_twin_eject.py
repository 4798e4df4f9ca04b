"""Both eject modes in the MuJoCo twin (the packaged station), and the physics that
sets the release's clearance of the pivot."""

from __future__ import annotations

import pytest

from celld.devices import twin_station_for
from drivers.primitives import catch, eject
from planning.mechanics.workspace import RELEASE_CLEARANCE_MM
from planning.part import Part
from tests.drivers.eject_check import STATION, check_ejected, plan_for, run_both

pytest.importorskip("mujoco")  # the optional twin dependency, not our code
pytestmark = pytest.mark.twin

from drivers.twin.plant import TwinPlant  # noqa: E402  (after the optional import)

TWIN = twin_station_for(STATION)


def _wrap(d: float) -> float:
    return (d + 180.0) % 360.0 - 180.0


def _released_turn_deg(part: Part, hull_lo_mm: float) -> float:
    """The triangle's turn when the fence swings at once to -90 deg with the part
    resting on its goal edge, its hull starting ``hull_lo_mm`` right of the pivot."""
    world = TwinPlant(TWIN, None, seed=1)
    # Edge (0, 1) flush on the fence: vertex 0, the right angle, is the hull's leftmost
    # point (the triangle [[0, 0], [50, 0], [0, 30]]).
    world.place_on_fence(part, (0, 1), r_mm=hull_lo_mm)
    c = catch(world)
    assert c.settled
    e = eject(world, swing_deg=-90.0)
    world.run_until(lambda w: any(x.uid == e.uid for x in w.exits()), timeout_s=30.0)
    left = [x for x in world.exits() if x.uid == e.uid]
    assert left and left[-1].reason == "downstream"
    return abs(_wrap(left[-1].theta_deg - c.state.world_theta_deg))


def test_release_keeps_orientation_only_clear_of_the_pivot() -> None:
    """A part RELEASE_CLEARANCE_MM right of the pivot leaves with its orientation
    (within 2 deg) when the fence swings away clockwise; across the pivot the left
    arm, swinging upstream, spins it."""
    part = STATION.part_file("triangle").part
    assert _released_turn_deg(part, RELEASE_CLEARANCE_MM) <= 2.0
    assert _released_turn_deg(part, -10.0) > 20.0


@pytest.mark.timeout(300)
@pytest.mark.parametrize("eject_mode", ["stop", "release"])
def test_both_modes_leave_downstream_in_the_twin(eject_mode: str) -> None:
    """Arriving triangles are oriented in the twin and leave downstream: from the
    right stop (stop), in the goal orientation (release)."""
    part, ex = plan_for("triangle", eject_mode)  # type: ignore[arg-type]
    world = TwinPlant(TWIN, STATION.sensor, supply=part, supply_interval_s=0.5, seed=2)
    for _ in range(2):
        run = run_both(world, ex)
        check_ejected(world, run, ex)
