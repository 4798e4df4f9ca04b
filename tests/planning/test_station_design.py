"""planning.orienting.design: the station search, its drop limits and its ranking."""

from __future__ import annotations

import math

import pytest

from planning.errors import NoPlanExists
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.orienting.design import (
    DROP_DRAG_MAX_DEG,
    DesignSpace,
    binding_limit,
    candidate_station,
    drop_contact_radius_mm,
    drop_drag_deg,
    inertia_ratio,
    search_stations,
)
from planning.orienting.planner import plan_orienting
from planning.orienting.sensor import Curtain
from planning.part import Part, make_part

CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)
TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]], goal_edge=(0, 1))
BASE = StationGeometry(Belt(width_mm=300.0), Fence(friction=0.15, drop_speed_dps=180.0))


def _plan_for(part: Part, station: StationGeometry):  # type: ignore[no-untyped-def]
    return plan_orienting([part], CURTAIN, goal="edge", max_action_deg=150.0, station=station)


def test_drop_contact_radius_is_the_resting_edge_end_nearest_the_pivot() -> None:
    """A 40 x 20 plate on a 200 mm fence: 60 mm from a middle pivot (100 - 40), 10 mm
    from a pivot 50 mm from the left stop (its left-stop contact spans 0..40 mm)."""
    plate = make_part("plate", [[0, 0], [40, 0], [40, 20], [0, 20]])
    mid = candidate_station(BASE, belt_speed_mm_s=20, tilt_per_belt=0.3, push_per_belt=1.5,
                            length_mm=200, pivot_fraction=0.5)
    off = candidate_station(BASE, belt_speed_mm_s=20, tilt_per_belt=0.3, push_per_belt=1.5,
                            length_mm=200, pivot_fraction=0.25)
    assert drop_contact_radius_mm([plate], mid) == pytest.approx(60.0, abs=1e-6)
    assert drop_contact_radius_mm([plate], off) == pytest.approx(10.0, abs=1e-6)


def test_drop_drag_is_the_angle_turned_before_the_face_outruns_the_belt() -> None:
    """Stepping the fence's constant acceleration until r * omega reaches v gives the
    same angle as the closed form (and none at all for an infinitely fast drive)."""
    v, a_dps2, r = 80.0, 300.0, 61.0
    a = math.radians(a_dps2)
    t, omega, angle, dt = 0.0, 0.0, 0.0, 1e-5
    while omega * r < v:
        angle += omega * dt + 0.5 * a * dt * dt
        omega += a * dt
        t += dt
    assert drop_drag_deg(v, a_dps2, r) == pytest.approx(math.degrees(angle), rel=1e-3)
    assert drop_drag_deg(v, 1e12, r) < 1e-6
    assert drop_drag_deg(v, a_dps2, 0.0) == math.inf


def test_design_space_rejects_bad_grids() -> None:
    """Empty grids, non-positive speeds and pivots off the fence are ValueErrors that
    name the field."""
    with pytest.raises(ValueError, match="belt_speeds_mm_s"):
        DesignSpace(belt_speeds_mm_s=())
    with pytest.raises(ValueError, match="push_per_belt"):
        DesignSpace(push_per_belt=(-1.0,))
    with pytest.raises(ValueError, match="pivot_fractions"):
        DesignSpace(pivot_fractions=(1.5,))


def test_search_ranks_faster_belts_first_until_the_drop_binds() -> None:
    """Triangle, 250 mm fence, 300 deg/s^2: 60 mm/s beats 20 mm/s, and 200 mm/s is
    infeasible because the drop would drag the part back beyond the twin's limit; that
    is the binding limit of the best candidate."""
    space = DesignSpace(belt_speeds_mm_s=(20.0, 60.0, 200.0), push_per_belt=(1.5,),
                        lengths_mm=(250.0,), fence_accels_dps2=(300.0,))
    cands = search_stations([TRIANGLE], CURTAIN, BASE, space, plan_for=_plan_for)
    by_v = {c.belt_speed_mm_s: c for c in cands}
    assert by_v[20.0].feasible and by_v[60.0].feasible
    assert by_v[60.0].parts_per_min > 2.0 * by_v[20.0].parts_per_min  # type: ignore[operator]
    fast = by_v[200.0]
    assert not fast.feasible and fast.limit is not None and fast.limit.limit == "drop"
    assert fast.drop_drag_deg > DROP_DRAG_MAX_DEG
    best = cands[0]
    assert best.belt_speed_mm_s == 60.0
    b = binding_limit(cands, best)
    assert b is not None and b.limit == "drop"
    # Every feasible candidate's plan was made for its own station, speeds included.
    assert by_v[60.0].station.fence.push_speed_dps == pytest.approx(90.0)
    assert by_v[60.0].station.fence.tilt_speed_dps == pytest.approx(18.0)


def test_a_part_without_a_plan_makes_the_candidate_infeasible_with_the_reason() -> None:
    """A planner that finds no plan: the candidate is infeasible, limit "plan", and the
    planner's reason is kept."""
    def no_plan(part: Part, station: StationGeometry):  # type: ignore[no-untyped-def]
        raise NoPlanExists("no action range of at least 5 deg")

    space = DesignSpace(belt_speeds_mm_s=(20.0,), push_per_belt=(1.5,), lengths_mm=(250.0,))
    (c,) = search_stations([TRIANGLE], CURTAIN, BASE, space, plan_for=no_plan)
    assert not c.feasible and c.parts_per_min is None
    assert c.limit is not None and c.limit.limit == "plan"
    assert "5 deg" in (c.limit.reason or "")


def test_inertia_ratio_by_hand_and_the_search_refuses_a_too_fast_push() -> None:
    """250 mm fence, pivot in the middle (stops 125 mm out), push 180 deg/s, 900 deg/s^2:
    centripetal pi**2 * 125 = 1234 mm/s^2, tangential 15.71 * 125 = 1963 mm/s^2, over
    0.3 g = 2942 mm/s^2: 0.667. A push at 2.25 deg/s per mm/s on a 160 mm/s belt (360
    deg/s: 4.19 over 0.3 g) is infeasible with limit "inertia"."""
    g = candidate_station(BASE, belt_speed_mm_s=120, tilt_per_belt=0.3, push_per_belt=1.5,
                          length_mm=250, pivot_fraction=0.5)
    assert inertia_ratio(g, 900.0, 0.3) == pytest.approx(1963.5 / 2941.995, rel=1e-3)
    assert inertia_ratio(g, 1.0, 0.3) == pytest.approx(1233.7 / 2941.995, rel=1e-3)
    space = DesignSpace(belt_speeds_mm_s=(160.0,), push_per_belt=(2.25,), lengths_mm=(250.0,),
                        fence_accels_dps2=(1200.0,))

    def never(part: Part, station: StationGeometry):  # type: ignore[no-untyped-def]
        raise AssertionError("an infeasible candidate is not planned")

    (c,) = search_stations([TRIANGLE], CURTAIN, BASE, space, plan_for=never)
    assert c.limit is not None and c.limit.limit == "inertia"
