"""The 1JOC feeding planner (thesis ch. 3): plans satisfy 3.5-3.16 and execute to the goal."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, reject, settings
from hypothesis import strategies as st
from test_part_support import star_polygons

from planning.errors import InvalidParameters, InvalidPlan, NoPlanExists
from planning.part import Part, make_part
from planning.transfer.onejoc.model import (
    JocEdge,
    OneJocStation,
    estimate_min_stable_radius_mm,
    joc_edges,
    rotating_push_stable,
)
from planning.transfer.onejoc.planner import (
    ONEJOC_PLAN_FORMAT,
    JogStep,
    OneJocPlan,
    TurnStep,
    jog_series,
    plan_onejoc,
    turn_radius_mm,
)
from planning.transfer.onejoc.simulate import execute_onejoc_plan

STATION = OneJocStation(belt_speed_mm_s=20.0, fence_length_mm=400.0, push_speed_dps=30.0,
                        drop_speed_dps=60.0, friction=0.5, min_stable_radius_mm=40.0)
TRIANGLE = make_part("triangle", [[0, 0], [60, 0], [10, 40]])
PENTAGON = make_part("pentagon", [[0, 0], [40, 0], [52, 25], [20, 45], [-12, 25]])
# Only its two long edges are stable, and they are parallel: needs a convergent turn.
PARALLELOGRAM = make_part("parallelogram", [[0, 0], [100, 0], [130, 10], [30, 10]])


def parts() -> st.SearchStrategy[Part]:
    """Random star-shaped polygons, 3-6 vertices, 15-50 mm."""
    return star_polygons(vertices=(3, 6), radius_mm=(15.0, 50.0))


def _by_edge(part: Part, station: OneJocStation) -> dict[tuple[int, int], JocEdge]:
    return {e.edge: e for e in joc_edges(part, station)}


def check_constraints(part: Part, station: OneJocStation, plan: OneJocPlan) -> None:
    """Constraints 3.5-3.16 of the thesis, evaluated from the plan's stage values."""
    edges = _by_edge(part, station)
    v, wd = station.belt_speed_mm_s, station.drop_speed_dps
    r_prev = plan.start[1]  # (3.15)
    assert plan.stage_solutions[0].edge_from == plan.start[0] if plan.stages else True
    for s in plan.stage_solutions:
        j, k = edges[s.edge_from], edges[s.edge_to]
        assert s.r_plus_mm == pytest.approx(r_prev + s.g_mm, abs=1e-9)  # (3.5)
        delta = (k.phi_deg - j.phi_deg) % 360.0
        assert s.raise_deg - s.drop_deg == pytest.approx(delta - s.kappa_deg, abs=1e-9)  # (3.7)
        if s.kappa_deg == 0.0:
            # (3.6) with the virtual vertex of the extended edges, computed here afresh.
            pts = part.hull_points
            m = len(pts)
            pi, pj = pts[j.hull_index], pts[(j.hull_index + 1) % m]
            kp, kq = pts[k.hull_index], pts[(k.hull_index + 1) % m]
            a = np.array([pj - pi, -(kq - kp)]).T
            if abs(np.linalg.det(a)) > 1e-12:
                t_j, _t_k = np.linalg.solve(a, kp - pi)
                virt = pi + t_j * (pj - pi)
                d_j = float(np.linalg.norm(virt - pi))
                d_k = float(np.linalg.norm(virt - kq))
            else:
                d_j = d_k = 0.0
            cp, cm = math.cos(math.radians(s.raise_deg)), math.cos(math.radians(s.drop_deg))
            r_minus = (s.r_plus_mm - d_j) * cp / cm - (k.length_mm + d_k)
            assert s.r_minus_mm == pytest.approx(r_minus, abs=1e-6)
        else:
            assert delta > 178.9  # convergent turns only where ordinary ones cannot
        assert j.r_max_mm + 1e-9 >= s.r_plus_mm >= j.min_stable_radius_mm - 1e-9  # (3.8)
        assert k.r_max_mm + 1e-9 >= s.r_minus_mm >= k.min_stable_radius_mm - 1e-9  # (3.9)
        assert 90.0 > s.raise_deg >= 0.0  # (3.10)
        assert 0.0 >= s.drop_deg > -90.0  # (3.11)
        tp, tm = math.radians(s.raise_deg), math.radians(s.drop_deg)
        assert np.all((s.r_plus_mm + j.along_mm) * math.cos(tp) - j.perp_mm * math.sin(tp)
                      > 0.0)  # (3.12)
        assert math.radians(wd) * s.r_plus_mm * math.cos(tp) > v  # (3.13)
        # (3.14), the drift height measured on the far vertex of e_k (on e_k's line).
        q = (k.hull_index + 1) % len(part.hull)
        a_q, p_q = j.vertex_frame(q)
        y_up = (s.r_plus_mm + a_q) * math.sin(tp) + p_q * math.cos(tp)
        y_down = (s.r_minus_mm + k.length_mm) * math.sin(tm)
        assert (y_up - y_down) / v > (s.raise_deg - s.drop_deg) / wd
        r_prev = s.r_minus_mm
    assert plan.goal[1] == pytest.approx(r_prev + plan.final_g_mm, abs=1e-9)  # (3.16)


def _execute_json(part: Part, station: OneJocStation, plan: OneJocPlan) -> None:
    """Run the JSON steps (not the planner's objects) through the executor to the goal."""
    doc = plan.to_json()
    assert doc["format"] == ONEJOC_PLAN_FORMAT
    steps: list[JogStep | TurnStep] = []
    for s in doc["steps"]:
        if s["kind"] == "jog":
            steps.append(JogStep(s["angle_deg"], tuple(s["edge_after"]), s["r_after_mm"]))
        else:
            steps.append(TurnStep(s["raise_deg"], s["drop_deg"], tuple(s["edge_after"]),
                                  s["r_after_mm"]))
    run = execute_onejoc_plan(part, station, tuple(doc["start"]["edge"]),
                              doc["start"]["r_mm"], steps)
    assert run.edge == tuple(doc["goal"]["edge"])
    assert abs(run.r_mm - doc["goal"]["r_mm"]) < 1e-6
    assert doc["stages"] == sum(s["kind"] == "turn" for s in doc["steps"])
    assert run.time_s == pytest.approx(doc["time_s"])


def test_closed_form_single_turn_matches_the_executor() -> None:
    """Eqs. 3.3-3.4 give the turn between neighbouring edges; executing it lands at r_k."""
    edges = joc_edges(PENTAGON, STATION)
    by_phi = sorted(edges, key=lambda e: e.phi_deg)
    ej = by_phi[0]
    ek = min((e for e in edges if e is not ej),
             key=lambda e: (e.phi_deg - ej.phi_deg) % 360.0)
    assert ek.edge[1] == ej.edge[0]  # the clockwise neighbour shares vertex i
    dphi = math.radians((ek.phi_deg - ej.phi_deg) % 360.0)
    r_j, r_k = 150.0, 140.0
    t_minus = math.degrees(math.atan(1 / math.tan(dphi) - (r_k + ek.length_mm)
                                     / (r_j * math.sin(dphi))))  # (3.3)
    t_plus = math.degrees(dphi) + t_minus  # (3.4)
    run = execute_onejoc_plan(PENTAGON, STATION, ej.edge, r_j,
                              [TurnStep(t_plus, t_minus, ek.edge, r_k)])
    assert run.edge == ek.edge and run.r_mm == pytest.approx(r_k, abs=1e-9)


@pytest.mark.parametrize("part", [TRIANGLE, PENTAGON], ids=lambda p: p.name)
def test_every_pair_of_stable_edges_gets_a_verified_plan(part: Part) -> None:
    """From stable edges to every stable edge a plan exists, meets 3.5-3.16 and executes."""
    edges = joc_edges(part, STATION)
    for es in edges[:2]:
        for eg in edges:
            plan = plan_onejoc(part, STATION, (es.edge, 120.0), (eg.edge, 160.0), starts=2)
            check_constraints(part, STATION, plan)
            _execute_json(part, STATION, plan)
            if es.edge == eg.edge:
                assert plan.stages == 0 and all(s.kind == "jog" for s in plan.steps)


def test_parallel_stable_edges_need_a_convergent_turn() -> None:
    """The parallelogram's two parallel stable edges are joined by a convergent turn, whose
    landing pivot stays inside the fence's friction angle."""
    station = replace(STATION, friction=10.0)
    edges = joc_edges(PARALLELOGRAM, station)
    assert len(edges) == 2
    plan = plan_onejoc(PARALLELOGRAM, station, (edges[0].edge, 150.0), (edges[1].edge, 150.0))
    turns = [s for s in plan.steps if isinstance(s, TurnStep)]
    assert len(turns) == 1 and turns[0].convergent
    assert abs(turns[0].drop_deg) <= math.degrees(math.atan(station.friction))
    check_constraints(PARALLELOGRAM, station, plan)
    _execute_json(PARALLELOGRAM, station, plan)


@pytest.mark.parametrize("friction", [0.0, 0.15, 0.3, 0.5])
def test_a_convergent_turn_beyond_the_friction_angle_is_refused(friction: float) -> None:
    """A convergent turn lands the part on a vertex of a steeply lowered fence; beyond the
    friction angle the twin's part slides down the fence while it pivots (issue 14): no
    plan, naming the friction angle and the friction that would do."""
    station = replace(STATION, friction=friction)
    edges = joc_edges(PARALLELOGRAM, station)
    with pytest.raises(NoPlanExists, match="friction angle") as info:
        plan_onejoc(PARALLELOGRAM, station, (edges[0].edge, 150.0), (edges[1].edge, 150.0))
    assert "convergent turn" in info.value.reason and "at least" in info.value.reason


def test_the_executor_refuses_a_pivot_on_a_fence_lowered_past_the_friction_angle() -> None:
    """The plan a friction-blind planner made (drop -77.8 deg at friction 0.15) is invalid."""
    station = replace(STATION, friction=0.15)
    steps = [TurnStep(66.226, -77.774, (2, 3), 0.0, convergent=True)]
    with pytest.raises(InvalidPlan, match="friction angle"):
        execute_onejoc_plan(PARALLELOGRAM, station, (0, 1), 150.0, steps)


@settings(max_examples=15, deadline=None)
@given(part=parts(), data=st.data())
def test_random_plans_meet_every_constraint_and_reach_the_goal(part: Part,
                                                               data: st.DataObject) -> None:
    """Whatever plan the planner returns for a random problem is valid and executes."""
    station = replace(
        STATION,
        friction=data.draw(st.sampled_from([0.3, 0.5, 0.9])),
        drop_speed_dps=data.draw(st.sampled_from([40.0, 60.0, 120.0])),
        min_stable_radius_mm=data.draw(st.sampled_from([30.0, 60.0])),
        belt_width_mm=data.draw(st.sampled_from([None, 450.0])),
    )
    edges = joc_edges(part, station)
    es = data.draw(st.sampled_from(edges))
    eg = data.draw(st.sampled_from(edges))
    if min(es.r_max_mm, eg.r_max_mm) < 62.0:
        reject()
    r_s = data.draw(st.floats(max(60.0, es.r_min_mm + 1), es.r_max_mm))
    r_g = data.draw(st.floats(max(60.0, eg.r_min_mm + 1), eg.r_max_mm))
    try:
        plan = plan_onejoc(part, station, (es.edge, r_s), (eg.edge, r_g), starts=3)
    except NoPlanExists as exc:
        assert exc.reason
        return
    check_constraints(part, station, plan)
    _execute_json(part, station, plan)


def test_jog_series_reaches_the_radius_with_the_largest_jogs() -> None:
    """m jogs of gamma and one smaller jog take r exactly to the target, both ways."""
    e = joc_edges(TRIANGLE, STATION)[0]
    down = jog_series(150.0, 100.0, e)
    assert all(0 < a <= e.jog_max_deg + 1e-12 for a in down)
    assert all(a == down[0] for a in down[:-1]) and down[-1] <= down[0]
    assert 150.0 * np.prod(np.cos(np.radians(down))) == pytest.approx(100.0, rel=1e-12)
    up = jog_series(100.0, 150.0, e)
    assert all(e.jog_min_deg - 1e-12 <= a < 0 for a in up)
    assert 100.0 / np.prod(np.cos(np.radians(up))) == pytest.approx(150.0, rel=1e-12)
    # One fewer full jog would not suffice.
    g = math.cos(math.radians(down[0]))
    assert 150.0 * g ** (len(down) - 1) > 100.0 * (1 + 1e-12) or len(down) == 1


def test_min_stable_radius_estimate_is_the_threshold_of_the_test() -> None:
    """At the estimate the push is stable at every fence angle; at half of it, not."""
    st0 = replace(STATION, min_stable_radius_mm=None)
    e = joc_edges(TRIANGLE, st0)[0]
    s, h = e.com_mm
    rho = st0.belt_speed_mm_s / st0.omega_stable_rad_s
    r = e.min_stable_radius_mm
    assert math.isfinite(r) and not e.min_stable_radius_given
    angles = np.linspace(-90, 90, 181)
    assert all(rotating_push_stable(s, h, e.length_mm, TRIANGLE.size_mm, r, a, rho, 0.5)
               for a in angles)
    assert not all(rotating_push_stable(s, h, e.length_mm, TRIANGLE.size_mm, 0.5 * r, a, rho,
                                        0.5) for a in angles)
    # More fence friction never needs a larger radius; none at all never suffices.
    more = estimate_min_stable_radius_mm(s, h, e.length_mm, TRIANGLE.size_mm,
                                         replace(st0, friction=0.9))
    assert more <= r
    assert estimate_min_stable_radius_mm(s, h, e.length_mm, TRIANGLE.size_mm,
                                         replace(st0, friction=0.0)) == math.inf


def test_sensitivity_matches_finite_differences() -> None:
    """3.19-3.21 agree with numerical derivatives of the executed turn."""
    edges = joc_edges(PENTAGON, STATION)
    plan = plan_onejoc(PENTAGON, STATION, (edges[0].edge, 150.0), (edges[1].edge, 150.0))
    k = next(i for i, s in enumerate(plan.steps) if isinstance(s, TurnStep))
    turn = plan.steps[k]
    assert isinstance(turn, TurnStep)
    r_before = plan.steps[k - 1].r_after_mm if k else plan.start[1]
    e_before = plan.steps[k - 1].edge_after if k else plan.start[0]

    def r_after(dr: float = 0.0, dup: float = 0.0, ddn: float = 0.0) -> float:
        step = TurnStep(turn.raise_deg + dup, turn.drop_deg + ddn, turn.edge_after, 0.0)
        with pytest.raises(InvalidPlan, match="the plan says r") as info:
            execute_onejoc_plan(PENTAGON, STATION, e_before, r_before + dr, [step])
        return float(str(info.value).split("simulation ")[-1].split(" mm")[0])

    sens = plan.sensitivity[0]
    h = 1e-4
    # Changing r+ keeps the landing flush: the executed turn gives dr-/dr+ (3.19).
    assert (r_after(dr=h) - r_after(dr=-h)) / (2 * h) == pytest.approx(sens.dr_dr, rel=1e-4)
    # 3.20 and 3.21 are partial derivatives of (3.18) with the other angle held.
    sol = plan.stage_solutions[0]
    j, k = _by_edge(PENTAGON, STATION)[sol.edge_from], _by_edge(PENTAGON, STATION)[sol.edge_to]
    def formula(up: float, dn: float) -> float:
        return turn_radius_mm(j, k, sol.r_plus_mm, up, dn)

    up, dn = sol.raise_deg, sol.drop_deg
    assert (formula(up + h, dn) - formula(up - h, dn)) / (2 * h) == pytest.approx(
        sens.dr_draise_mm_per_deg, rel=1e-5)
    assert (formula(up, dn + h) - formula(up, dn - h)) / (2 * h) == pytest.approx(
        sens.dr_ddrop_mm_per_deg, rel=1e-5)


def test_executor_rejects_what_the_mechanics_forbid() -> None:
    """Turns below the stable radius, jogs beyond their range, wrong claims all fail."""
    edges = joc_edges(PENTAGON, STATION)
    e = edges[0]
    with pytest.raises(InvalidPlan, match="minimum stable radius"):
        execute_onejoc_plan(PENTAGON, STATION, e.edge, 30.0, [TurnStep(40.0, -20.0, e.edge, 1)])
    with pytest.raises(InvalidPlan, match="jog range"):
        execute_onejoc_plan(PENTAGON, STATION, e.edge, 150.0,
                            [JogStep(e.jog_max_deg + 1.0, e.edge, 1.0)])
    r = 150.0 * math.cos(math.radians(5.0))
    with pytest.raises(InvalidPlan, match="the plan says r"):
        execute_onejoc_plan(PENTAGON, STATION, e.edge, 150.0, [JogStep(5.0, e.edge, r + 0.01)])
    run = execute_onejoc_plan(PENTAGON, STATION, e.edge, 150.0, [JogStep(5.0, e.edge, r)])
    assert run.r_mm == pytest.approx(r, abs=1e-9)


def test_bad_configurations_are_named() -> None:
    """Unstable edges and radii off the fence raise InvalidParameters naming start/goal."""
    edges = joc_edges(PARALLELOGRAM, STATION)
    unstable = next(h for h in PARALLELOGRAM.hull_edges if h not in {e.edge for e in edges})
    with pytest.raises(InvalidParameters, match=r"start: edge .* not a stable one"):
        plan_onejoc(PARALLELOGRAM, STATION, (unstable, 100.0), (edges[0].edge, 100.0))
    with pytest.raises(InvalidParameters, match="goal: r = "):
        plan_onejoc(PARALLELOGRAM, STATION, (edges[0].edge, 100.0), (edges[0].edge, 1000.0))


def test_sensitivity_bound_is_respected_and_plans_still_execute() -> None:
    """With a bound on 3.20/3.21 every turn respects it and the plan still reaches the goal."""
    free = plan_onejoc(PENTAGON, STATION, ((0, 1), 120.0), ((2, 3), 160.0), starts=2)
    bounded = plan_onejoc(PENTAGON, STATION, ((0, 1), 120.0), ((2, 3), 160.0), starts=2,
                          max_sensitivity_mm_per_deg=5.0)
    for t in bounded.sensitivity:
        assert abs(t.dr_draise_mm_per_deg) <= 5.0 + 1e-6
        assert abs(t.dr_ddrop_mm_per_deg) <= 5.0 + 1e-6
    check_constraints(PENTAGON, STATION, bounded)
    _execute_json(PENTAGON, STATION, bounded)
    assert bounded.objective >= free.objective - 1e-6 or bounded.time_s >= free.time_s - 1e-6


def test_belt_width_bounds_radii_and_is_checked_by_the_executor() -> None:
    """A narrow belt lowers r_max; the executor refuses jogs that carry the part off it."""
    narrow = replace(STATION, belt_width_mm=150.0)
    e = joc_edges(PENTAGON, narrow)[0]
    wide = joc_edges(PENTAGON, STATION)[0]
    dist = np.hypot(e.r_max_mm + e.along_mm, e.perp_mm)
    assert float(dist.max()) == pytest.approx(150.0)  # the part fits the belt-wide disc
    assert e.r_max_mm < wide.r_max_mm
    r0 = e.r_max_mm
    a = e.jog_min_deg  # r -> r / cos(a): pushes the part past the far side
    with pytest.raises(InvalidPlan, match="far side"):
        execute_onejoc_plan(PENTAGON, narrow, e.edge, r0,
                            [JogStep(a, e.edge, r0 / math.cos(math.radians(a)))])
    plan = plan_onejoc(PENTAGON, narrow, (e.edge, 60.0), (e.edge, e.r_max_mm), starts=2)
    _execute_json(PENTAGON, narrow, plan)
