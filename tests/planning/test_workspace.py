"""The station's workspace in planning (issue 14): plans only command what the station
can execute, and a part that cannot be oriented on a station is refused with the
binding limit.

The checks here are written independently of :mod:`planning.mechanics.workspace`:
shapely polygons turned about the pivot on a fine grid, stops found by clipping, so a
mistake in the module's vectorised geometry shows up as a disagreement."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely import affinity

from celld.config import load_part, load_station
from planning.errors import NoPlanExists
from planning.mechanics.push import push_function
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.mechanics.timing import MAX_TILT_DEG
from planning.mechanics.workspace import BELT_MARGIN_MM, STOP_MARGIN_MM, Workspace
from planning.orienting.build import build_model
from planning.orienting.execution import prepare_plan, station_limits, walk_plan
from planning.orienting.plan import Act, Plan
from planning.orienting.planner import plan_orienting
from planning.orienting.sensor import Curtain
from planning.orienting.simulate import simulate_many
from planning.orienting.uncertainty import plan_orienting_uncertain
from planning.part import Part, make_part

ROOT = Path(__file__).resolve().parents[2]
STATION = load_station(ROOT / "configs" / "station.toml")
CURTAIN = STATION.sensor
PARTS = ("triangle", "bracket", "tab", "trapezoid")


def _part(name: str) -> Part:
    return load_part(ROOT / "configs" / "parts" / f"{name}.toml").part


# ---------------------------------------------------------------- independent geometry

def _polygon_at(part: Part, theta_deg: float) -> tuple[shapely.Polygon, float]:
    """The part's hull at ``theta_deg`` resting on the fence face y = 0 (centre of mass
    at x = 0), and the centre of mass's height."""
    hull = shapely.Polygon(part.hull_points - part.com)
    rot = affinity.rotate(hull, theta_deg, origin=(0.0, 0.0))
    return affinity.translate(rot, 0.0, -rot.bounds[1]), -rot.bounds[1]


def _at_stop(part: Part, theta_deg: float, side: str,
             fence: Fence) -> tuple[shapely.Polygon, tuple[float, float]]:
    """The part against the stop, in the fence frame with the pivot at the origin (the
    stop touches whatever of the part lies below its top), and its centre of mass."""
    poly, h = _polygon_at(part, theta_deg)
    low = poly.intersection(shapely.box(-1e4, -1.0, 1e4, fence.stop_height_mm))
    dx = fence.right_mm - low.bounds[2] if side == "right" else fence.left_mm - low.bounds[0]
    return affinity.translate(poly, dx, 0.0), (dx, h)


def _world(poly: shapely.Polygon, fence: Fence, angle_deg: float) -> shapely.Polygon:
    px, py = fence.pivot_mm
    return affinity.translate(affinity.rotate(poly, angle_deg, origin=(0.0, 0.0)), px, py)


def _independent_limits(part: Part, theta_deg: float, alpha: float,
                        station: StationGeometry) -> list[str]:
    """What an action breaks, by brute force (fixed pivot)."""
    fence, belt = station.fence, station.belt
    side = "right" if alpha >= 0 else "left"
    sign = 1.0 if alpha >= 0 else -1.0
    at, (cx, cy) = _at_stop(part, theta_deg, side, fence)
    half = 0.5 * belt.width_mm - BELT_MARGIN_MM
    out = []
    # tilt (up to the planners' largest) and push: on the belt, on a 0.5 deg grid
    for a in [*np.arange(-sign * MAX_TILT_DEG, alpha, sign * 0.5).tolist(), alpha]:
        b = _world(at, fence, a).bounds
        if b[2] > half + 0.05 or b[0] < -half - 0.05:
            out.append(f"belt at {a:+.2f}")
            break
    # release: the fence segment at each angle from alpha back to 0 must miss the part
    end = _world(at, fence, alpha)
    px, py = fence.pivot_mm
    for a in [*np.arange(alpha, 0.0, -sign * 0.5).tolist()[1:], 0.0]:
        r = math.radians(a)
        u = np.array([math.cos(r), math.sin(r)])
        seg = shapely.LineString([(px + fence.left_mm * u[0], py + fence.left_mm * u[1]),
                                  (px + fence.right_mm * u[0], py + fence.right_mm * u[1])])
        if seg.intersects(end.buffer(-0.5)):
            out.append(f"release at {a:+.2f}")
            break
    # re-catch between the stops: centre of mass kept along the fence
    r = math.radians(alpha)
    s = cx * math.cos(r) - cy * math.sin(r)  # along the fence at 0, from the pivot
    start = (theta_deg + alpha) % 360.0
    stop = float(push_function(part, start)) % 360.0
    d = (stop - start + 180.0) % 360.0 - 180.0
    hull = shapely.Polygon(part.hull_points - part.com)
    for th in np.linspace(start, start + d, 9):
        b = affinity.rotate(hull, th, origin=(0.0, 0.0)).bounds
        if s + b[0] < fence.left_mm + STOP_MARGIN_MM - 0.05 or \
                s + b[2] > fence.right_mm - STOP_MARGIN_MM + 0.05:
            out.append("recatch")
            break
    return out


def _walk(plan: Plan, parts: list[Part], station: StationGeometry) -> tuple[Any, Any]:
    """The plan walked over the parts' model (without the station: what the plan does
    is checked, not what the model allowed)."""
    del station
    model = build_model(parts, CURTAIN, min_action_range_deg=5.0)
    return model, walk_plan(plan, model)


# ---------------------------------------------------------------- the packaged station

@pytest.mark.parametrize("name", PARTS)
def test_packaged_plans_execute_on_the_packaged_station(name: str) -> None:
    """Every action of the daemon's plan for each packaged part passes the independent
    checks on the packaged station, and the plan still orients in simulation."""
    part = _part(name)
    geo = STATION.geometry
    plan = plan_orienting(part, CURTAIN, goal="edge", max_action_deg=geo.fence.max_action_deg,
                          station=geo)
    model, walked = _walk(plan, [part], geo)
    for step, states in walked.steps:
        if isinstance(step, Act):
            for s in states:
                theta = model.states[s].theta_deg
                assert _independent_limits(part, theta, step.action_deg, geo) == [], (
                    name, theta, step.action_deg)
    prepare_plan(plan, [part], CURTAIN, geo)
    runs = simulate_many(plan, [part], CURTAIN, theta0_deg=np.linspace(0.5, 359.5, 72))
    assert runs.reached().all()
    assert all(g.edge == part.goal_edge for g in runs.goals)


def test_a_narrow_belt_names_the_binding_limit() -> None:
    """The packaged fence on the old 200 mm belt: its stops lie beyond the belt, so no
    plan executes and the reason says what to change."""
    geo = replace(STATION.geometry, belt=replace(STATION.geometry.belt, width_mm=200.0))
    with pytest.raises(NoPlanExists, match=r"past the belt's (right|left) edge.*widen the "
                                           r"belt or move the pivot"):
        plan_orienting(_part("triangle"), CURTAIN, goal="edge", max_action_deg=150.0,
                       station=geo)


def test_a_push_near_180_is_refused_for_the_returning_fence() -> None:
    """A push close to 180 deg leaves the part behind the fence's far arm."""
    part = _part("trapezoid")
    ws = Workspace(STATION.geometry)
    theta = float(build_model([part], CURTAIN).states[0].theta_deg)
    got = ws.action_limit(part, theta, -175.0)
    assert got is not None and got.kind in ("release", "max_action")
    relaxed = replace(STATION.geometry,
                      fence=replace(STATION.geometry.fence, max_action_deg=180.0))
    got = Workspace(relaxed).action_limit(part, theta, -175.0)
    assert got is not None and got.kind == "release", got
    assert "release" in " ".join(_independent_limits(part, theta, -175.0, relaxed))


def test_small_pushes_put_the_part_on_the_stop() -> None:
    """A push of a few degrees from the right stop re-catches the part on that stop."""
    part = _part("triangle")
    theta = float(build_model([part], CURTAIN).states[0].theta_deg)
    got = Workspace(STATION.geometry).action_limit(part, theta, 3.0)
    assert got is not None and got.kind == "recatch" and "right stop" in got.message
    assert _independent_limits(part, theta, 3.0, STATION.geometry) == ["recatch"]


def test_toleranced_plans_keep_to_the_workspace() -> None:
    """Shape uncertainty (the tab's class) on the packaged station."""
    part = _part("tab")
    pf = load_part(ROOT / "configs" / "parts" / "tab.toml")
    geo = STATION.geometry
    plan = plan_orienting_uncertain([part], CURTAIN, tolerances=[pf.tolerance], goal="edge",
                                    max_action_deg=geo.fence.max_action_deg, station=geo)
    model, walked = _walk(plan, [part], geo)
    assert station_limits(walked, model, geo) == []


def test_several_parts_keep_to_the_workspace() -> None:
    """One plan that orients and recognises two parts (§5.7) on the packaged station."""
    parts = [_part("triangle"), _part("bracket")]
    geo = STATION.geometry
    plan = plan_orienting(parts, CURTAIN, max_action_deg=geo.fence.max_action_deg, station=geo)
    model, walked = _walk(plan, parts, geo)
    assert station_limits(walked, model, geo) == []
    by = {p.name: p for p in parts}
    for step, states in walked.steps:
        if isinstance(step, Act):
            for s in states:
                stt = model.states[s]
                assert _independent_limits(by[stt.part], stt.theta_deg, step.action_deg,
                                           geo) == []


# ---------------------------------------------------------------- random parts and stations

@st.composite
def parts_and_stations(draw: st.DrawFn) -> tuple[Part, StationGeometry]:
    n = draw(st.integers(3, 6))
    angles = sorted(draw(st.lists(st.floats(0.0, 2 * math.pi, allow_nan=False),
                                  min_size=n, max_size=n, unique=True)))
    radii = draw(st.lists(st.floats(10.0, 35.0), min_size=n, max_size=n))
    pts = [(r * math.cos(a), r * math.sin(a)) for r, a in zip(radii, angles, strict=True)]
    hull = shapely.Polygon(pts).convex_hull
    if hull.geom_type != "Polygon" or hull.area < 150.0:
        pts = [(0.0, 0.0), (40.0, 0.0), (0.0, 25.0)]
    else:
        pts = list(hull.exterior.coords)[:-1]
    part = make_part("p", np.asarray(pts))
    length = draw(st.floats(150.0, 300.0))
    along = draw(st.one_of(st.none(), st.floats(0.25 * length, 0.75 * length)))
    fence = Fence(length_mm=length, pivot_mm=(draw(st.floats(-30.0, 30.0)), 0.0),
                  pivot_along_mm=along, push_speed_dps=30.0, tilt_speed_dps=6.0,
                  drop_speed_dps=180.0, friction=0.0, max_action_deg=150.0)
    belt = Belt(speed_mm_s=20.0, width_mm=draw(st.floats(200.0, 500.0)))
    return part, StationGeometry(belt, fence)


@settings(max_examples=12, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(parts_and_stations())
def test_no_plan_commands_a_forbidden_motion(case: tuple[Part, StationGeometry]) -> None:
    """For random parts and stations, every action of every plan passes the
    independent geometry checks from every state possible at it; when there is no
    plan, the refusal says why."""
    part, geo = case
    curtain = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)
    try:
        plan = plan_orienting(part, curtain, max_action_deg=150.0, station=geo)
    except NoPlanExists as err:
        assert err.reason
        return
    model = build_model([part], curtain)
    walked = walk_plan(plan, model)
    for step, states in walked.steps:
        if isinstance(step, Act):
            assert abs(step.action_deg) < 150.0
            for s in states:
                theta = model.states[s].theta_deg
                assert _independent_limits(part, theta, step.action_deg, geo) == [], (
                    theta, step.action_deg)
