"""The twin and the kinematic simulator in one station frame (planning.mechanics.station).

A station whose pivot sits at the left end of the fence (``pivot_along_mm = 0``, ch. 3)
and one whose pivot lies off the belt's centre line: a catch and a tilt end with the
part at the same place along the fence and against the same stop in both worlds.
"""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")

from drivers import primitives as prim
from drivers.sim.station import StationSimulator
from drivers.twin.plant import TwinPlant
from drivers.twin.station import TwinStation
from drivers.twin.world import TwinWorld
from drivers.world import World
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.part import make_part

pytestmark = [pytest.mark.twin, pytest.mark.timeout(120)]

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]], goal_edge=(0, 1))

STATIONS = {
    # ch. 3: the pivot at the left stop, the fence spanning x = -100 .. +100.
    "pivot-at-left-end": StationGeometry(Belt(width_mm=300.0), Fence(
        length_mm=200.0, pivot_mm=(-100.0, 0.0), pivot_along_mm=0.0)),
    # The pivot (in the fence's middle) 40 mm right of the belt's centre line.
    "pivot-off-centre": StationGeometry(Belt(width_mm=400.0), Fence(
        length_mm=200.0, pivot_mm=(40.0, 0.0))),
}


def _catch_and_tilt(world: World, x_mm: float) -> tuple[float, float, str | None]:
    world.feed(TRIANGLE, theta_deg=2.0, x_mm=x_mm)
    c = prim.catch(world)
    assert c.settled
    at_catch = c.state.com_mm[0]
    t = prim.tilt(world, "right", angle_deg=20.0)
    assert t.at_stop and abs(t.rotated_deg) < 1.0
    return at_catch, t.state.s_mm, t.state.stop


@pytest.mark.parametrize("name", list(STATIONS))
def test_a_catch_and_a_tilt_end_alike_in_sim_and_twin(name: str) -> None:
    """The part caught at x = 10 mm lies there in both worlds, and a tilt to the right
    stop ends with its centre of mass at the same distance from the pivot: the stop at
    ``pivot + right_mm`` less the part's reach."""
    geo = STATIONS[name]
    sim = StationSimulator(geo)
    twin_station = TwinStation(belt=geo.belt, fence=geo.fence)
    assert twin_station.geometry == geo
    twin = TwinPlant(twin_station, None, world=TwinWorld(TRIANGLE, twin_station),
                     spawn_distance_mm=2.0)
    x_sim, s_sim, stop_sim = _catch_and_tilt(sim, 10.0)
    x_twin, s_twin, stop_twin = _catch_and_tilt(twin, 10.0)
    assert x_sim == pytest.approx(10.0, abs=1.0) and x_twin == pytest.approx(10.0, abs=1.0)
    # Triangle on edge (0, 1): its right vertex lies 50 - 50/3 mm right of the com.
    expected = geo.fence.right_mm - (50.0 - 50.0 / 3.0)
    assert stop_sim == stop_twin == "right"
    assert s_sim == pytest.approx(expected, abs=0.5)
    assert s_twin == pytest.approx(expected, abs=1.0)
