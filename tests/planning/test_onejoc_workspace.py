"""The station's workspace in 1JOC planning: geometry from StationGeometry, the part on the
belt (less BELT_MARGIN_MM) through every jog, turn and release."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, reject, settings
from hypothesis import strategies as st
from test_onejoc import parts  # random star-shaped parts, 3-6 vertices, 15-50 mm

from planning.errors import InvalidParameters, NoPlanExists
from planning.mechanics.contact import world_hull
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.mechanics.workspace import BELT_MARGIN_MM
from planning.part import Part, make_part
from planning.transfer.onejoc.model import OneJocStation, joc_edges
from planning.transfer.onejoc.planner import OneJocPlan, plan_onejoc
from planning.transfer.onejoc.simulate import execute_onejoc_plan

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]])


def _geometry(width: float, pivot_x: float, length: float = 250.0,
              friction: float = 0.5) -> StationGeometry:
    return StationGeometry(Belt(speed_mm_s=20.0, width_mm=width), Fence(
        length_mm=length, pivot_mm=(pivot_x, 0.0), pivot_along_mm=0.0, push_speed_dps=30.0,
        drop_speed_dps=60.0, friction=friction))


def test_the_1joc_takes_its_geometry_from_the_station() -> None:
    """Speeds and friction as given, the fence from the pivot to the right stop, the belt's
    edges in the pivot's frame less the 2 mm margin."""
    g = _geometry(300.0, -170.0)
    s = OneJocStation.from_geometry(g, min_stable_radius_mm=40.0)
    assert (s.belt_speed_mm_s, s.push_speed_dps, s.drop_speed_dps, s.friction) == (
        20.0, 30.0, 60.0, 0.5)
    assert s.fence_length_mm == 250.0 and s.min_stable_radius_mm == 40.0
    assert s.belt_near_mm == pytest.approx(20.0 + BELT_MARGIN_MM)
    assert s.belt_width_mm == pytest.approx(320.0 - BELT_MARGIN_MM)
    on_belt = OneJocStation.from_geometry(_geometry(300.0, -100.0))
    assert on_belt.belt_near_mm == 0.0  # the pivot on the belt: the thesis's x > 0
    middle = OneJocStation.from_geometry(StationGeometry(fence=Fence(
        length_mm=250.0, pivot_along_mm=125.0)))
    assert middle.fence_length_mm == 125.0  # the arm from the pivot to the right stop
    unplaced = OneJocStation.from_geometry(StationGeometry(fence=Fence(length_mm=250.0)))
    assert unplaced.fence_length_mm == 250.0  # taken as the 1JOC of ch. 3
    with pytest.raises(InvalidParameters, match="pivot_mm"):
        OneJocStation.from_geometry(_geometry(300.0, 150.0))


def test_a_start_off_the_belt_is_no_plan_naming_the_edge() -> None:
    """A radius the fence allows but the belt (less its margin) does not: NoPlanExists
    naming the belt's edge and how far past it the part goes."""
    s = OneJocStation.from_geometry(_geometry(200.0, -100.0), min_stable_radius_mm=40.0)
    with pytest.raises(NoPlanExists, match="past the belt's right edge") as info:
        plan_onejoc(TRIANGLE, s, ((0, 1), 180.0), ((2, 0), 80.0))
    assert "margin 2 mm" in info.value.reason and "widen the belt" in info.value.reason
    near = OneJocStation.from_geometry(_geometry(200.0, -130.0), min_stable_radius_mm=40.0)
    with pytest.raises(NoPlanExists, match="belt's left edge"):
        plan_onejoc(TRIANGLE, near, ((0, 1), 10.0), ((2, 0), 80.0))


def _sweep(part: Part, pose: tuple[float, float, float], a0: float, a1: float,
           n: int = 91) -> np.ndarray:
    """x (pivot frame) of the hull of the part carried rigidly with the fence from a0 to
    a1 degrees, where ``pose`` is its pose with the fence at a0."""
    return np.concatenate([world_hull(part, _rotate(pose, float(f)))[:, 0]
                           for f in np.linspace(0.0, a1 - a0, n)])


def _rotate(pose: tuple[float, float, float], f: float) -> tuple[float, float, float]:
    c, s = math.cos(math.radians(f)), math.sin(math.radians(f))
    x, y, th = pose
    return (c * x - s * y, s * x + c * y, th + f)


def _reach_x(part: Part, station: OneJocStation, plan: OneJocPlan) -> np.ndarray:
    """Every x (pivot frame) the part's hull reaches while the plan's fence motions carry it
    (releases and drifts keep x; a landing's pivot ends in the next carry's start)."""
    run = execute_onejoc_plan(part, station, plan.start[0], plan.start[1], plan.steps)
    pose = run.start_pose
    xs = [world_hull(part, pose)[:, 0]]
    for step, done in zip(plan.steps, run.steps, strict=True):
        end = done.snapshots[-1][1]
        if step.kind == "jog":
            a = step.angle_deg  # type: ignore[union-attr]
            if a > 0:
                xs.append(_sweep(part, pose, 0.0, a))
            elif a < 0:
                xs.append(_sweep(part, _rotate(end, a), a, 0.0))
        else:
            (p, raised), (q, landed), _ = done.snapshots
            xs.append(_sweep(part, pose, 0.0, p))
            xs.append(world_hull(part, raised)[:, 0])
            xs.append(world_hull(part, landed)[:, 0])
            xs.append(_sweep(part, _rotate(end, q), q, 0.0))
        xs.append(world_hull(part, end)[:, 0])
        pose = end
    return np.concatenate(xs)


@settings(max_examples=40, deadline=None)
@given(part=parts(), data=st.data())
def test_no_plan_takes_the_part_off_the_belt(part: Part, data: st.DataObject) -> None:
    """For random parts and stations (belt width, pivot across the belt, fence length,
    friction), every point of the part stays inside the belt's edges less the margin
    through every carry of every plan; no plan is fine, with a reason."""
    width = data.draw(st.floats(150.0, 450.0))
    pivot_x = -0.5 * width + data.draw(st.floats(-30.0, 60.0))
    g = _geometry(width, pivot_x, length=data.draw(st.floats(150.0, 300.0)),
                  friction=data.draw(st.sampled_from([0.3, 0.5, 0.9])))
    try:
        station = OneJocStation.from_geometry(
            g, min_stable_radius_mm=data.draw(st.sampled_from([30.0, 50.0])))
    except InvalidParameters:
        reject()
    edges = joc_edges(part, station)
    if not edges:
        reject()
    es = data.draw(st.sampled_from(edges))
    eg = data.draw(st.sampled_from(edges))
    lo_s, lo_g = max(0.0, -float(es.along_mm.min())), max(0.0, -float(eg.along_mm.min()))
    hi_s = station.fence_length_mm - es.length_mm
    hi_g = station.fence_length_mm - eg.length_mm
    if hi_s <= lo_s + 2.0 or hi_g <= lo_g + 2.0:
        reject()
    r_s = data.draw(st.floats(lo_s + 1.0, hi_s))
    r_g = data.draw(st.floats(lo_g + 1.0, hi_g))
    try:
        plan = plan_onejoc(part, station, (es.edge, r_s), (eg.edge, r_g), starts=2)
    except NoPlanExists as exc:
        assert exc.reason
        return
    x = _reach_x(part, station, plan) + pivot_x  # the station frame
    assert float(x.min()) >= -0.5 * width + BELT_MARGIN_MM - 1e-6
    assert float(x.max()) <= 0.5 * width - BELT_MARGIN_MM + 1e-6
