"""Every plan of every algorithm, executed on the exact push-align mechanics.

Plans are run by ``planning.orienting.simulate`` (``mechanics.catch`` on the real polygon and the
curtain reading of the rotated hull's height, never the model's transition table) from
a fine grid of initial orientations, with -1, 0 and +1 degree of error on every action
and with diameter errors inside the curtain noise; every run must end on its goal edge
(or a congruent one for symmetric parts) of the right part.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from test_plan_support import brute_force_worst

from planning.errors import InvalidPart, NoPlanExists
from planning.mechanics.push import metastable_orientations, push_align
from planning.orienting.build import build_model
from planning.orienting.plan import Plan
from planning.orienting.planner import plan_orienting
from planning.orienting.sensor import Curtain
from planning.orienting.simulate import evaluate_on_model, simulate, simulate_many
from planning.part import Part, make_part

CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=40, noise_mm=0.2)
EXACT = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=40, noise_mm=0.0)
DATA = Path(__file__).resolve().parents[2] / "celld" / "data" / "parts"

PARTS = {
    "rectangle": make_part("rectangle", [[0, 0], [40, 0], [40, 20], [0, 20]], goal_edge=[0, 1]),
    "rectangle-offset": make_part(
        "rectangle-offset", [[0, 0], [40, 0], [40, 20], [0, 20]], com=[17, 8], goal_edge=[1, 2]
    ),
    "isosceles-right": make_part(
        "isosceles-right", [[0, 0], [40, 0], [0, 40]], goal_edge=[1, 2]
    ),
    "triangle": make_part("triangle", [[0, 0], [50, 0], [0, 30]], goal_edge=[0, 1]),
    "octagon": make_part(
        "octagon",
        [[0, 0], [30, -4], [46, 6], [52, 22], [44, 36], [24, 42], [6, 34], [-4, 16]],
        goal_edge=[0, 1],
    ),
    "bracket": make_part(
        "bracket",
        [[0, 0], [40, 0], [40, 10], [10, 10], [10, 30], [0, 30]],
        goal_edge=[0, 1],
    ),
}

SENSOR_ALGOS = ("andor", "bottom-up", "greedy")
SENSORLESS_ALGOS = ("bfs", "backchain")


def grid(part: Part, step_deg: float = 0.5) -> np.ndarray:
    """Initial orientations every ``step_deg``, skipping 0.05 deg around the resting-range
    boundaries and metastable orientations, where the outcome is undefined."""
    th = np.arange(0.0, 360.0, step_deg) + 0.125
    bad = np.concatenate([push_align(part).maxima_deg, metastable_orientations(part)])
    if bad.size:
        d = np.abs(((th[:, None] - bad[None, :]) + 180.0) % 360.0 - 180.0)
        th = th[d.min(axis=1) > 0.05]
    return th


def check_plan(plan: Plan, parts: list[Part], curtain: Curtain, *, step_deg: float = 0.5) -> None:
    """Run the plan for every part, grid orientation and error; assert every goal."""
    derr = [0.0] if plan.mode == "sensorless" else [-0.9 * curtain.noise_mm, 0.0,
                                                    0.9 * curtain.noise_mm]
    model = build_model(parts, curtain, sensorless=plan.mode == "sensorless")
    for pi, part in enumerate(parts):
        th = grid(part, step_deg)
        period = model.symmetry_period_deg[pi]
        for aerr in (-1.0, 0.0, 1.0):
            for de in derr:
                runs = simulate_many(plan, parts, curtain, part=pi, theta0_deg=th,
                                     action_error_deg=aerr, diameter_error_mm=de)
                ok = runs.reached(period)
                wanted = [g.edge for g, o in zip(runs.goals, ok, strict=True) if not o][:3]
                assert ok.all(), (
                    f"{plan.algorithm}: {part.name} from theta {th[~ok][:3]} with action error "
                    f"{aerr}, diameter error {de}: ends on {runs.final_edge[~ok][:3].tolist()} "
                    f"instead of {wanted}"
                )
                assert runs.actions.max() <= plan.worst_case_actions


@pytest.mark.parametrize("name", sorted(PARTS))
@pytest.mark.parametrize("algorithm", SENSOR_ALGOS + SENSORLESS_ALGOS)
@pytest.mark.parametrize("goal", ["any", "edge"])
def test_every_plan_reaches_its_goal_on_the_exact_mechanics(
    name: str, algorithm: str, goal: str
) -> None:
    """Each algorithm's plan for each thesis-like part works from every orientation with
    +-1 deg of action error and diameter errors within the curtain noise."""
    part = PARTS[name]
    try:
        plan = plan_orienting([part], CURTAIN, algorithm=algorithm, goal=goal)
    except NoPlanExists as exc:
        pytest.fail(f"{name}: {exc.reason}")
    check_plan(plan, [part], CURTAIN)
    if goal == "edge":
        model = build_model([part], CURTAIN, sensorless=plan.mode == "sensorless")
        goal_theta = next(s.theta_deg for s in model.states if s.edge == part.goal_edge)
        assert all(g.theta_deg == goal_theta for g in plan.goals())


@pytest.mark.parametrize("name", sorted(PARTS))
def test_optimal_planners_agree_with_each_other_and_brute_force(name: str) -> None:
    """andor == bottom-up == brute force (sensor-based); bfs == brute force (sensorless),
    and backchaining is never shorter than the sensorless optimum."""
    part = PARTS[name]
    for goal in ("any", "edge"):
        m = build_model([part], CURTAIN)
        best = brute_force_worst(m, goal=goal)
        a = plan_orienting([part], CURTAIN, algorithm="andor", goal=goal)
        b = plan_orienting([part], CURTAIN, algorithm="bottom-up", goal=goal)
        assert a.worst_case_actions == b.worst_case_actions == best
        ms = build_model([part], CURTAIN, sensorless=True)
        best_s = brute_force_worst(ms, goal=goal, sensorless=True, max_depth=8)
        s = plan_orienting([part], CURTAIN, algorithm="bfs", goal=goal)
        c = plan_orienting([part], CURTAIN, algorithm="backchain", goal=goal)
        assert s.worst_case_actions == best_s
        assert c.worst_case_actions >= s.worst_case_actions
        assert a.worst_case_actions <= s.worst_case_actions  # the curtain never hurts


def test_rectangle_four_stable_states_and_symmetry() -> None:
    """The rectangle rests on its four edges; centred it is symmetric (period 180) and is
    oriented up to symmetry; with its centre of mass off-centre it is oriented fully."""
    m = build_model([PARTS["rectangle"]], CURTAIN)
    assert len(m.states) == 4
    assert sorted(round(s.diameter_mm) for s in m.states) == [20, 20, 40, 40]
    p = plan_orienting([PARTS["rectangle"]], CURTAIN)
    assert p.symmetry_period_deg == pytest.approx(180.0)
    assert p.worst_case_actions == 0  # the reading tells long side from short side
    assert "symmetry_period_deg" in p.to_dict()
    q = plan_orienting([PARTS["rectangle-offset"]], CURTAIN)
    assert q.symmetry_period_deg is None
    assert q.worst_case_actions >= 1
    s = plan_orienting([PARTS["rectangle"]], CURTAIN, sensorless=True)
    assert s.symmetry_period_deg == pytest.approx(180.0)
    check_plan(s, [PARTS["rectangle"]], CURTAIN)


def test_isosceles_right_triangle() -> None:
    """Three stable states, the two legs read alike (Fig. 5.18): one action suffices in
    the worst case (Table 5.1, case 2: m = 2 push-aligns), none for the hypotenuse."""
    part = PARTS["isosceles-right"]
    m = build_model([part], CURTAIN)
    assert len(m.states) == 3
    readings = sorted(s.reading for s in m.states)
    assert readings[0] != readings[1] == readings[2] or readings[0] == readings[1] != readings[2]
    p = plan_orienting([part], CURTAIN)
    assert p.worst_case_actions == 1
    assert p.expected_actions < 1.0  # the hypotenuse state needs no action
    check_plan(p, [part], CURTAIN)


def test_grid_mean_matches_expected_actions() -> None:
    """With a noise-free curtain, the mean number of actions over a uniform grid of
    initial orientations is the plan's expected_actions."""
    for name in ("triangle", "octagon", "rectangle-offset"):
        part = PARTS[name]
        for objective in ("worst", "expected"):
            p = plan_orienting([part], EXACT, objective=objective)
            th = np.arange(0.0, 360.0, 0.05) + 0.01
            runs = simulate_many(p, [part], EXACT, theta0_deg=th)
            assert runs.actions.mean() == pytest.approx(p.expected_actions, abs=0.01)


def test_expected_objective_lowers_the_mean() -> None:
    """objective='expected' never has a higher mean than the worst-case plan, and it still
    reports an honest worst case (checked by execution)."""
    for name in ("octagon", "bracket", "triangle"):
        part = PARTS[name]
        w = plan_orienting([part], CURTAIN)
        e = plan_orienting([part], CURTAIN, objective="expected")
        assert e.expected_actions <= w.expected_actions + 1e-9
        assert e.worst_case_actions >= w.worst_case_actions
        check_plan(e, [part], CURTAIN, step_deg=1.0)


def test_scalar_simulate_returns_the_trajectory() -> None:
    """simulate() records each catch, the reading and the applied action (with error)."""
    part = PARTS["triangle"]
    p = plan_orienting([part], CURTAIN, sensorless=True)
    tr = simulate(p, [part], CURTAIN, theta0_deg=123.0, action_error_deg=[0.5, -0.5])
    assert tr.actions == p.worst_case_actions
    assert tr.reached()
    for k, s in enumerate(tr.steps[:-1]):
        assert s.applied_deg == pytest.approx(s.action_deg + (0.5 if k % 2 == 0 else -0.5))
        assert tr.steps[k + 1].theta_in_deg == pytest.approx(s.theta_deg + s.applied_deg)
    assert tr.steps[-1].edge == tr.final_edge == part.goal_edge or tr.final_edge == tr.goal.edge


def test_several_parts_are_oriented_and_recognised() -> None:
    """One plan for the triangle, the octagon and the bracket ends, for every part and
    orientation, on that part (Fig. 5.32)."""
    parts = [PARTS["triangle"], PARTS["octagon"], PARTS["bracket"]]
    for algorithm in SENSOR_ALGOS:
        p = plan_orienting(parts, CURTAIN, algorithm=algorithm)
        assert p.part == ("triangle", "octagon", "bracket")
        check_plan(p, parts, CURTAIN, step_deg=1.0)
    e = plan_orienting(parts, CURTAIN, goal="edge")
    check_plan(e, parts, CURTAIN, step_deg=1.0)


def test_scaled_copies_cannot_be_recognised_sensorless_or_with_equal_readings() -> None:
    """Same push function: a sensorless plan cannot tell them apart; the reason says so."""
    a = PARTS["triangle"]
    b = make_part("triangle-copy", a.vertices)
    with pytest.raises(NoPlanExists, match="same push-diameter function"):
        plan_orienting([a, b], CURTAIN)
    with pytest.raises(NoPlanExists, match="sensorless plan cannot tell parts apart"):
        plan_orienting([a, b], CURTAIN, sensorless=True)


def test_large_minimum_action_range_gives_an_actionable_reason() -> None:
    """A minimum action range wider than what the part allows: NoPlanExists naming it."""
    part = PARTS["octagon"]
    with pytest.raises(NoPlanExists, match=r"at least 170 deg"):
        plan_orienting([part], CURTAIN, min_action_range_deg=170.0, goal="edge")


# ------------------------------------------------------------------ random polygons


@st.composite
def polygons(draw, convex: bool):  # type: ignore[no-untyped-def]
    n = draw(st.integers(3, 7))
    # gaps between vertex directions: none wider than ~pi, none degenerate
    w = np.array(draw(st.lists(st.floats(1.0, 1.8), min_size=n, max_size=n)))
    start = draw(st.floats(0.0, 2 * math.pi))
    ang = start + np.concatenate(([0.0], np.cumsum(w[:-1]))) * 2 * math.pi / w.sum()
    rad = draw(st.lists(st.floats(12.0, 40.0), min_size=n, max_size=n))
    pts = np.stack([np.cos(ang) * rad, np.sin(ang) * rad], axis=1)
    try:
        part = make_part("random", pts)
    except InvalidPart:
        assume(False)
    if convex:
        part = make_part("random", part.hull_points)
    assume(len(push_align(part).theta_deg) >= 2)
    return part


@settings(max_examples=25)
@given(polygons(convex=True), st.sampled_from(SENSOR_ALGOS + SENSORLESS_ALGOS))
def test_random_convex_polygons(part: Part, algorithm: str) -> None:
    """Plans for random convex polygons work on the exact mechanics with +-1 deg error."""
    _random_case(part, algorithm)


@settings(max_examples=25)
@given(polygons(convex=False), st.sampled_from(SENSOR_ALGOS + SENSORLESS_ALGOS))
def test_random_nonconvex_polygons(part: Part, algorithm: str) -> None:
    """Plans for random nonconvex polygons (contact on the hull, com of the real outline)."""
    _random_case(part, algorithm)


def _random_case(part: Part, algorithm: str) -> None:
    try:
        plan = plan_orienting([part], CURTAIN, algorithm=algorithm)
    except NoPlanExists as exc:
        assert exc.reason  # the only acceptable refusal has a reason
        # the optimal planner must agree that nothing exists
        if algorithm in ("andor", "bfs"):
            m = build_model([part], CURTAIN, sensorless=algorithm == "bfs")
            assert brute_force_worst(m, sensorless=algorithm == "bfs", max_depth=6) is None
        return
    check_plan(plan, [part], CURTAIN, step_deg=2.0)
    assert evaluate_on_model(plan, build_model([part], CURTAIN,
                                               sensorless=plan.mode == "sensorless")).ok


# ------------------------------------------------------------------ Table 5.1


def _table_bound(model, sensorless: bool) -> int:  # type: ignore[no-untyped-def]
    """Thesis Table 5.1 bound on push-align operations (the first catch included)."""
    n = len(model.states)
    period = model.symmetry_period_deg[0]
    p = 1 if period is None else round(360.0 / period)
    values = [s.reading for s in model.states]
    if sensorless or len(set(values)) == 1:
        return 2 * n // p - 1
    counts = {v: values.count(v) for v in set(values)}
    m = max(counts.values())
    if m == 1:
        return 1
    return m // p if p > 1 else m


@settings(max_examples=40)
@given(polygons(convex=True), st.booleans())
def test_table_5_1_bounds(part: Part, sensorless: bool) -> None:
    """Optimal plans (all action ranges usable, noise-free curtain) respect Table 5.1:
    1, m, m/p, 2n - 1 or 2n/p - 1 push-align operations."""
    curtain = Curtain(pitch_mm=4.0, first_beam_mm=1.0, beams=40, noise_mm=0.0)
    model = build_model([part], curtain, sensorless=sensorless, min_action_range_deg=0.0)
    from planning.orienting.planner import plan_on_model

    plan = plan_on_model(model, sensorless=sensorless, algorithm="bfs" if sensorless else "andor")
    assert plan.worst_case_actions + 1 <= _table_bound(model, sensorless)


def test_the_checks_catch_a_broken_plan() -> None:
    """Turning one action of a correct plan into a wrong one is caught by the exact
    simulation and by the model walk (the checks can fail)."""
    from dataclasses import replace

    from planning.orienting.plan import Act, Branch, Node

    part = PARTS["triangle"]
    good = plan_orienting([part], CURTAIN, sensorless=True)
    first = good.root.branches[0].then
    assert isinstance(first, Act)
    bad_act = replace(first, action_deg=first.action_deg - 90.0 if first.action_deg > 0
                      else first.action_deg + 90.0)
    bad = replace(good, root=Node((Branch(None, bad_act),)))
    with pytest.raises(AssertionError):
        check_plan(bad, [part], CURTAIN, step_deg=2.0)
    assert not evaluate_on_model(bad, build_model([part], CURTAIN, sensorless=True)).ok


@pytest.mark.parametrize("algorithm", SENSOR_ALGOS + SENSORLESS_ALGOS)
def test_fence_limit_keeps_every_action_inside_it(algorithm: str) -> None:
    """With max_action_deg (the station's fence limit) every action stays inside it, with
    its tolerance, and the plan still works."""
    part = PARTS["octagon"]
    plan = plan_orienting([part], CURTAIN, algorithm=algorithm, goal="edge", max_action_deg=45.0)

    def actions(p: Plan) -> list[float]:
        out, stack = [], [p.root]
        while stack:
            for b in stack.pop().branches:
                if not isinstance(b.then, type(next(p.goals()))):
                    out.append(b.then.action_deg)  # type: ignore[union-attr]
                    stack.append(b.then.next)  # type: ignore[union-attr]
        return out

    assert actions(plan)
    assert all(abs(a) <= 45.0 - 2.5 for a in actions(plan))
    check_plan(plan, [part], CURTAIN, step_deg=1.0)


@settings(max_examples=15)
@given(polygons(convex=True), polygons(convex=False))
def test_random_pairs_are_recognised_or_refused_with_a_reason(a: Part, b: Part) -> None:
    """Two random parts: one plan orients and recognises both (checked by execution), or
    the planner says why not."""
    b = make_part("other", b.vertices)
    try:
        plan = plan_orienting([a, b], CURTAIN, objective="expected")
    except NoPlanExists as exc:
        assert exc.reason
        return
    check_plan(plan, [a, b], CURTAIN, step_deg=2.0)


def test_both_simulators_pick_the_part_on_the_belt_by_name_or_index() -> None:
    """simulate and simulate_many run the part named (or indexed) and refuse a name the
    plan was not made for, naming the parts it knows."""
    parts = [PARTS["rectangle"], PARTS["triangle"]]
    plan = plan_orienting(parts, CURTAIN, algorithm="andor")
    for which in ("triangle", 1):
        one = simulate(plan, parts, CURTAIN, part=which, theta0_deg=33.0)
        many = simulate_many(plan, parts, CURTAIN, part=which, theta0_deg=[33.0])
        assert one.part == many.part == "triangle"
        assert one.goal.part == "triangle"
        assert math.isclose(one.final_theta_deg, float(many.final_theta_deg[0]), abs_tol=1e-9)
    refused = r"part: 'disc' is not one of \['rectangle', 'triangle'\]"
    for run in (simulate, simulate_many):
        with pytest.raises(ValueError, match=refused):
            run(plan, parts, CURTAIN, part="disc", theta0_deg=33.0)
