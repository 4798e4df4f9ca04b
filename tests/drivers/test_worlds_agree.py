"""The kinematic simulator loses, tips and slides a part where the twin does.

Hand-built cases, each run through the one set of primitives (:mod:`drivers.primitives`)
in both worlds, the expected outcome written down from the mechanics (belt edges,
Fig. 4.3 and the moving-fence limit of §4.3, Figs. 4.6-4.7), never from either world:

* a stable push that carries the part's centre of mass past the belt's edge (a belt
  narrower than the fence): lost during the push, off the right edge;
* a tilt between the moving-fence limit and the still one (Fig. 4.3), the part meeting
  the stop mid-tilt: it turns;
* a stable push the stop cannot hold at the belt's speed: the part slides off the stop
  with its orientation kept, and the catch after the release ends where the push
  function says.
"""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")

from drivers import primitives as prim
from drivers.sim.contact import push_hold, tilt_limits_deg
from drivers.sim.station import StationSimulator
from drivers.twin.plant import TwinPlant
from drivers.twin.station import TwinStation
from drivers.twin.world import TwinWorld
from drivers.world import World
from planning.mechanics import push as mechanics
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.part import make_part

pytestmark = [pytest.mark.twin, pytest.mark.timeout(300)]

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]], goal_edge=(0, 1))
WIDE = StationGeometry(Belt(width_mm=400.0), Fence(length_mm=250.0))
#: The right stop 125 mm from the pivot, the belt's edges at +-90 mm.
NARROW = StationGeometry(Belt(width_mm=180.0), Fence(length_mm=250.0))
WORLDS = ("sim", "twin")


def _world(kind: str, geo: StationGeometry) -> World:
    if kind == "sim":
        return StationSimulator(geo)
    st = TwinStation(belt=geo.belt, fence=geo.fence)
    return TwinPlant(st, None, world=TwinWorld(TRIANGLE, st), spawn_distance_mm=1.0)


def _rest(world: World, theta_deg: float, x_mm: float) -> None:
    world.feed(TRIANGLE, theta_deg=theta_deg, x_mm=x_mm)
    c = prim.catch(world)
    assert c.settled and abs((c.theta_deg - theta_deg + 180) % 360 - 180) < 1.0


@pytest.mark.parametrize("kind", WORLDS)
def test_a_push_past_the_belt_edge_loses_the_part_during_the_push(kind: str) -> None:
    """The triangle at the right stop after a 30 deg tilt has its centre of mass 84 mm
    from the belt's centre line; a +60 deg push swings it through 91.7 mm (fence at 0)
    past the edge at 90 mm: lost during the push, off the right edge."""
    w = _world(kind, NARROW)
    _rest(w, 0.0, 40.0)
    t = prim.tilt(w, "right", angle_deg=30.0)
    assert t.at_stop and w.part_state() is not None
    with pytest.raises(prim.PrimitiveFailed, match="stable push"):
        prim.stable_push(w, 60.0)
    (ex,) = w.exits()
    assert (ex.reason, ex.belt_edge, ex.at_fence) == ("off_belt", "right", True)
    assert ex.what == "off the belt's right edge"


@pytest.mark.parametrize("kind", WORLDS)
def test_a_tilt_beyond_the_moving_fence_limit_turns_the_part(kind: str) -> None:
    """The triangle's 90 deg state against the left stop: the moving-fence limit (6 deg/s)
    is about 30 deg, the still one 50 deg. Starting 30 mm from the stop it meets the
    stop mid-tilt; a 20 deg tilt keeps it, a 42 deg one turns it."""
    moving, still = tilt_limits_deg(TRIANGLE, 90.0, "left", WIDE)
    assert 25.0 < moving < 35.0 < 45.0 < still
    turned = {}
    for angle in (20.0, 42.0):
        w = _world(kind, WIDE)
        _rest(w, 90.0, WIDE.fence.left_mm + 30.0)
        turned[angle] = abs(prim.tilt(w, "left", angle_deg=angle).rotated_deg)
    assert turned[20.0] < 1.0
    assert turned[42.0] > 5.0


@pytest.mark.parametrize("kind", WORLDS)
def test_a_push_the_stop_cannot_hold_slides_off_it_orientation_kept(kind: str) -> None:
    """The triangle's 0 deg state pushed +60 deg from the right stop at 20 mm/s: past
    about 16 deg the belt pulls it away from the stop (Figs. 4.6-4.7); it slides along
    the fence without turning, and release and catch end on push(0 + 60)."""
    holds = {a: push_hold(TRIANGLE, 0.0, "right", WIDE, 20.0, a) for a in (0, 30, 60)}
    assert holds == {0: "held", 30: "slides", 60: "slides"}
    w = _world(kind, WIDE)
    _rest(w, 0.0, 40.0)
    assert prim.tilt(w, "right", angle_deg=30.0).at_stop
    p = prim.stable_push(w, 60.0)
    assert p.left_stop and p.max_slip_deg < 2.0
    prim.release(w)
    c = prim.catch(w)
    expected = float(mechanics.catch(TRIANGLE, 60.0))
    assert c.settled and abs((c.theta_deg - expected + 180) % 360 - 180) < 2.0
