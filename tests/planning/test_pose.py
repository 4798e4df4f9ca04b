"""The pose planner (thesis ch. 2): every plan is executed by the exact push simulator."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_part_support import star_polygons

from planning.errors import InvalidParameters, InvalidPlan
from planning.mechanics.contact import settle_on_fence
from planning.part import Part, make_part
from planning.transfer.pose.lp import is_feasible, solve_distance_lp
from planning.transfer.pose.planner import (
    POSE_PLAN_FORMAT,
    PoseParameters,
    PosePush,
    plan_pose,
    pose_candidates,
    pose_program,
)
from planning.transfer.pose.pushes import (
    PartClass,
    part_class,
    positively_spans,
    reorient_sequence,
    stable_push_edges,
    step_angle_deg,
    translation_image,
)
from planning.transfer.pose.simulate import angle_diff_deg, simulate_pose_plan, simulate_push

TRIANGLE = make_part("triangle", [[0, 0], [60, 0], [10, 40]])
# Found by a random search: with this centre of mass only one edge is stable.
UNI = make_part(
    "uni", [[13.8, 16.1], [0.7, 19.3], [-12.0, 7.7], [-5.6, -6.0], [3.6, -3.8]], com=[-8.4, 0.1]
)
BIPLUS = make_part("biplus", [[0, 0], [40, 0], [44, 6], [20, 14], [-4, 6]], com=[5, 3])
RECT = make_part("rect", [[0, 0], [40, 0], [40, 20], [0, 20]])


def parts() -> st.SearchStrategy[Part]:
    """Random star-shaped polygons, centre of mass from the area or drawn inside the hull."""
    return star_polygons(vertices=(3, 7), radius_mm=(8.0, 50.0), drawn_com=True)


poses = st.tuples(st.floats(-300, 300), st.floats(-300, 300), st.floats(0.0, 360.0))


def _resimulate_json(part: Part, doc: dict[str, object]) -> None:
    """Execute the JSON pushes (not the planner's objects) in the simulator."""
    pushes = [
        PosePush(
            kind=p["kind"], edge=tuple(p["edge"]), push_dir_deg=p["push_dir_deg"],
            distance_mm=p["distance_mm"], pose_after=tuple(p["pose_after"]),
        )
        for p in doc["pushes"]  # type: ignore[attr-defined]
    ]
    simulate_pose_plan(part, tuple(doc["start"]), tuple(doc["goal"]), pushes)  # type: ignore[arg-type]


def test_class_examples() -> None:
    """The three classes of §2.2.3 are recognised."""
    assert part_class(UNI) is PartClass.UNI_STABLE
    assert part_class(BIPLUS) is PartClass.BIPLUS_STABLE
    assert part_class(RECT) is PartClass.SPANNING_STABLE


@settings(max_examples=40, deadline=None)
@given(part=parts(), start=poses, goal=poses, objective=st.sampled_from(["distance", "time"]))
def test_every_random_problem_gets_a_plan_that_reaches_the_goal(
    part: Part, start: tuple[float, float, float], goal: tuple[float, float, float],
    objective: str,
) -> None:
    """Completeness (§2.4.1): a plan always exists and its simulated pushes reach the goal."""
    plan = plan_pose(part, start, goal, objective=objective)
    doc = plan.to_json()
    assert doc["format"] == POSE_PLAN_FORMAT
    _resimulate_json(part, doc)
    # Reorient pushes are at least 1.15 Peshkin distances; the simulator needs 1.
    for p in plan.pushes:
        if p.kind == "reorient":
            assert p.distance_mm >= p.min_distance_mm * (1 - 1e-12) > 0
    assert plan.total_distance_mm == pytest.approx(sum(p.distance_mm for p in plan.pushes))
    # §2.5 with the thesis's k_d = 0.025 s/mm and k_p = 3 s/push.
    assert plan.execution_time_s == pytest.approx(
        0.025 * plan.total_distance_mm + 3.0 * len(plan.pushes))


@pytest.mark.parametrize("part", [UNI, BIPLUS, RECT, TRIANGLE], ids=lambda p: p.name)
@pytest.mark.parametrize(
    ("start", "goal"),
    [
        ((0, 0, 0), (100, 50, 180)),  # the singular reorientation
        ((0, 0, 30), (-80, 120, 210)),
        ((10, 10, 90), (-150, -40, 90)),  # same orientation: maybe translation only
        ((0, 0, 0), (0, 0, 0)),
    ],
)
def test_hand_picked_problems_reach_the_goal(
    part: Part, start: tuple[float, float, float], goal: tuple[float, float, float]
) -> None:
    """Each class, including 180 deg turns and the empty problem, is planned and executes."""
    for objective in ("distance", "time"):
        plan = plan_pose(part, start, goal, objective=objective)
        _resimulate_json(part, plan.to_json())
    if start == goal:
        assert plan.pushes == ()


def test_unistable_half_turn_may_need_a_singularity_plan() -> None:
    """For the uni-stable part some 180 deg problems need the opposite first reorient."""
    strategies = set()
    for ang in np.linspace(0.0, 350.0, 8):
        t = (120.0 * math.cos(math.radians(ang)), 120.0 * math.sin(math.radians(ang)), 180.0)
        plan = plan_pose(UNI, (0.0, 0.0, 0.0), t)
        _resimulate_json(UNI, plan.to_json())
        strategies.add(plan.strategy)
        if "singularity" in plan.strategy:
            rot = [p.rotation_deg for p in plan.pushes if p.kind == "reorient"]
            assert np.sign(rot[0]) != np.sign(rot[-1])
    assert any("singularity" in s for s in strategies)


def test_time_objective_never_loses_to_distance_on_time() -> None:
    """The time-optimal plan is no slower than the distance-optimal plan, and vice versa."""
    for part in (TRIANGLE, BIPLUS, UNI):
        for goal in ((200, 100, 135), (-50, 300, 10), (0, -200, 270)):
            d = plan_pose(part, (0, 0, 0), goal, objective="distance")
            t = plan_pose(part, (0, 0, 0), goal, objective="time")
            assert t.execution_time_s <= d.execution_time_s + 1e-6
            assert d.total_distance_mm <= t.total_distance_mm + 1e-6


def test_time_plans_use_at_most_two_translation_pushes() -> None:
    """§2.5: plans minimising time never need more than two translation pushes."""
    for goal in ((200, 100, 135), (-50, 300, 10), (0, -200, 270), (300, 0, 0)):
        plan = plan_pose(TRIANGLE, (0, 0, 0), goal, objective="time")
        assert sum(p.kind == "translate" for p in plan.pushes) <= 2


@settings(max_examples=25, deadline=None)
@given(part=parts(), theta=st.floats(0.0, 360.0))
def test_translation_image_matches_translation_only_plans(part: Part, theta: float) -> None:
    """Translation pushes alone reach a goal exactly when it is in the translation image."""
    img = translation_image(part, (0.0, 0.0, theta))
    for ang in (0.0, 100.0, 200.0, 300.0):
        goal = (150.0 * math.cos(math.radians(ang)), 150.0 * math.sin(math.radians(ang)), theta)
        cand = pose_candidates(part, theta, theta)[0]
        assert cand.strategy == "translation"
        lp = pose_program(part, (0.0, 0.0, theta), goal, cand)
        assert is_feasible(lp) == img.contains(goal[:2]), (img, goal)
        highs = solve_distance_lp(lp, solver="highs")
        assert (highs is not None) == img.contains(goal[:2])
        plan = plan_pose(part, (0.0, 0.0, theta), goal)
        if not img.contains(goal[:2]):
            assert any(p.kind == "reorient" for p in plan.pushes)


@settings(max_examples=25, deadline=None)
@given(part=parts())
def test_max_reorient_angles_are_the_limits_of_a_clean_reorient(part: Part) -> None:
    """Below the maximum a reorient pivots once onto the edge; just above it does not."""
    for e in stable_push_edges(part):
        ev = part.vertices[e.edge[1]] - part.vertices[e.edge[0]]
        flush = -math.degrees(math.atan2(ev[1], ev[0]))
        for direction, sign in (("cw", 1.0), ("ccw", -1.0)):
            mx = e.max_deg(direction)
            ok = settle_on_fence(part, (0.0, 0.0, flush + sign * 0.98 * mx))
            assert ok.edge == e.edge and len(ok.segments) == 1
            assert ok.segments[0].vertex == e.pivot(direction)
            assert ok.rotation_deg == pytest.approx(-sign * 0.98 * mx)
            if mx + 0.5 < 89.0:
                try:
                    bad = settle_on_fence(part, (0.0, 0.0, flush + sign * (mx + 0.5)))
                except InvalidPlan:
                    continue
                assert not (bad.edge == e.edge and len(bad.segments) == 1)


def test_angle_eating_sequence_and_step_angle() -> None:
    """Whole steps then one smaller step; the margin is 7 deg unless that halves the step."""
    assert reorient_sequence(100.0, 30.0) == (30.0, 30.0, 30.0, 10.0)
    assert reorient_sequence(90.0, 30.0) == (30.0, 30.0, 30.0)
    assert step_angle_deg(40.0) == 33.0
    assert step_angle_deg(10.0) == 5.0
    assert positively_spans([0, 100, 200]) and not positively_spans([0, 90, 179])


def test_simulator_rejects_short_reorients_and_wrong_claims() -> None:
    """A push below the Peshkin distance, or a wrong pose_after, fails in simulation."""
    plan = plan_pose(TRIANGLE, (0, 0, 0), (200, 100, 135))
    k = next(i for i, p in enumerate(plan.pushes) if p.kind == "reorient")
    p = plan.pushes[k]
    before = plan.start if k == 0 else plan.pushes[k - 1].pose_after
    need = simulate_push(TRIANGLE, before, push_dir_deg=p.push_dir_deg,
                         distance_mm=p.distance_mm).required_mm
    assert 0 < need < p.distance_mm
    short = list(plan.pushes)
    short[k] = dataclasses.replace(p, distance_mm=0.9 * need)
    with pytest.raises(InvalidPlan, match="incomplete"):
        simulate_pose_plan(TRIANGLE, plan.start, plan.goal, short)
    moved = list(plan.pushes)
    last = moved[-1]
    moved[-1] = dataclasses.replace(last, pose_after=(last.pose_after[0] + 1e-3,
                                                      *last.pose_after[1:]))
    with pytest.raises(InvalidPlan, match="pose_after"):
        simulate_pose_plan(TRIANGLE, plan.start, plan.goal, moved)


def test_translation_push_moves_along_the_edge_normal() -> None:
    """Pushing the rectangle's bottom edge along +y translates it without turning."""
    r = simulate_push(RECT, (0.0, 0.0, 0.0), push_dir_deg=90.0, distance_mm=25.0)
    assert r.kind == "translate" and r.edge == (0, 1)
    assert r.pose_after == pytest.approx((0.0, 25.0, 0.0))


def test_bad_poses_and_parameters_are_named() -> None:
    """Non-finite poses and bad knobs raise InvalidParameters naming them."""
    with pytest.raises(InvalidParameters, match="goal"):
        plan_pose(RECT, (0, 0, 0), (math.nan, 0, 0))
    with pytest.raises(InvalidParameters, match="objective"):
        plan_pose(RECT, (0, 0, 0), (1, 0, 0), objective="fast")
    with pytest.raises(InvalidParameters, match="safety_factor"):
        PoseParameters(safety_factor=0.5)


def test_goal_orientation_is_reached_exactly() -> None:
    """The last pose's orientation equals the goal's to 1e-9 deg."""
    plan = plan_pose(BIPLUS, (5, 5, 359.5), (40, -60, 0.25))
    assert abs(angle_diff_deg(plan.pushes[-1].pose_after[2], 0.25)) < 1e-9


@settings(max_examples=25, deadline=None)
@given(part=parts())
def test_max_reorient_angles_read_off_the_radius_function(part: Part) -> None:
    """Fig. 2.6: from an edge's minimum the radius function rises on its pivot's sinusoid up
    to the maximum reorient angle, and just past it peaks or kinks (another vertex)."""
    from planning.mechanics.push import radius_function

    for e in stable_push_edges(part):
        ev = part.vertices[e.edge[1]] - part.vertices[e.edge[0]]
        flush = -math.degrees(math.atan2(ev[1], ev[0]))
        for direction, sign in (("cw", 1.0), ("ccw", -1.0)):
            mx = e.max_deg(direction)
            q = part.vertices[e.pivot(direction)] - part.com

            def pivot_height(th: np.ndarray, q: np.ndarray = q) -> np.ndarray:
                t = np.radians(th)
                return -(q[0] * np.sin(t) + q[1] * np.cos(t))

            inside = flush + sign * np.linspace(0.01, 0.99, 60) * mx
            r_in = radius_function(part, inside)
            np.testing.assert_allclose(r_in, pivot_height(inside), atol=1e-9)
            assert np.all(np.diff(r_in) > 0.0)
            if mx + 0.5 < 89.0:
                past = np.array([flush + sign * mx, flush + sign * (mx + 0.5)])
                r_past = radius_function(part, past)
                kinked = abs(r_past[1] - float(pivot_height(past[1:])[0])) > 1e-9
                assert kinked or r_past[1] < r_past[0]
