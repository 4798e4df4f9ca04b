"""Sensor-based planners on hand-built models: optimality against brute force,
nondeterministic actions, goals, expected length, several parts, and the reasons given
when no plan exists. (Plans on real parts, executed on the exact mechanics, are in
test_simulate_plans.py.)"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_plan_support import SynthState, brute_force_worst, ring, synthetic_model

from planning.errors import InvalidParameters, NoPlanExists, NotRecognizable, SearchBudgetExceeded
from planning.orienting.plan import Plan
from planning.orienting.search.andor import plan_andor
from planning.orienting.search.bottom_up import plan_bottom_up
from planning.orienting.search.greedy import plan_greedy
from planning.orienting.simulate import evaluate_on_model

MODELS = {
    "square-ish": ([ring([0, 80, 180, 270], [1, 2, 1, 2])], {}),
    "one-value": ([ring([0, 60, 150, 270], [1, 1, 1, 1])], {}),
    "three-alike": ([ring([0, 70, 130, 200, 290], [1, 1, 1, 2, 3])], {}),
    "noisy": ([ring([0, 50, 120, 200, 250, 310], [2, 3, 4, 3, 2, 4], noise=1)], {}),
    "nondeterministic": (
        [ring([0, 70, 130, 200, 290], [1, 1, 1, 2, 2])],
        {"nondeterministic_deg": 8.0},
    ),
}


def _check(plan: Plan, model, goal: str = "any") -> None:  # type: ignore[no-untyped-def]
    ev = evaluate_on_model(plan, model)
    assert ev.ok, ev.problem
    assert ev.worst_case_actions == plan.worst_case_actions == plan.depth()
    assert ev.expected_actions == pytest.approx(plan.expected_actions, abs=1e-6)
    assert Plan.from_json(plan.to_json()) == plan


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("goal", ["any", "edge"])
def test_optimal_planners_agree_with_brute_force(name: str, goal: str) -> None:
    """andor and bottom-up find the brute-force optimum; greedy is valid and no better."""
    parts, kw = MODELS[name]
    model = synthetic_model(parts, goal_state=[1], **kw)
    best = brute_force_worst(model, goal=goal)
    assert best is not None
    a = plan_andor(model, goal=goal)
    b = plan_bottom_up(model, goal=goal)
    g = plan_greedy(model, goal=goal)
    for p in (a, b, g):
        _check(p, model, goal)
    assert a.worst_case_actions == b.worst_case_actions == best
    assert g.worst_case_actions >= best


def test_nondeterministic_children_can_be_larger_than_parents() -> None:
    """With blurred boundaries some action's result holds more states than it started
    from, and the plan still reaches its goal over every outcome."""
    parts, kw = MODELS["nondeterministic"]
    model = synthetic_model(parts, **kw)
    grown = [
        ov
        for s in range(len(model.states))
        for ov in model.overlaps([s])
        if len(ov.result) > 1
    ]
    assert grown, "the model should have nondeterministic ranges"
    p = plan_andor(model)
    _check(p, model)


def test_expected_objective_is_no_worse_in_expectation() -> None:
    """The expected-length plan's mean is at most the worst-case plan's mean, and its
    worst case is still reported (and at least the optimum)."""
    for parts, kw in MODELS.values():
        model = synthetic_model(parts, **kw)
        w = plan_andor(model)
        e = plan_andor(model, objective="expected")
        eb = plan_bottom_up(model, objective="expected")
        _check(e, model)
        assert e.expected_actions <= w.expected_actions + 1e-9
        assert e.worst_case_actions >= w.worst_case_actions
        assert eb.expected_actions == pytest.approx(e.expected_actions)


def test_expected_weights_come_from_resting_widths() -> None:
    """A zero-action plan of a part with unique readings has expectation 0, and the
    one-value part's sensorless-like plan has expectation equal to its length."""
    m1 = synthetic_model([ring([0, 100, 200], [1, 2, 3])])
    assert plan_andor(m1).expected_actions == 0.0
    m2 = synthetic_model([ring([0, 60, 150, 270], [1, 1, 1, 1])])
    p = plan_andor(m2)
    assert p.expected_actions == pytest.approx(p.worst_case_actions)


def test_edge_goal_ends_on_the_goal_edge_including_transfer() -> None:
    """With goal 'edge' every leaf is the goal edge, and the transfer costs actions."""
    model = synthetic_model([ring([0, 100, 200], [1, 2, 3])], goal_state=[2])
    p = plan_andor(model, goal="edge")
    goal_edge = model.parts[0].goal_edge
    assert {g.edge for g in p.goals()} == {goal_edge}
    assert p.worst_case_actions == 1  # two of three states need one transfer action
    assert brute_force_worst(model, goal="edge") == 1
    _check(p, model, "edge")


def test_edge_goal_needs_a_goal_edge() -> None:
    """goal 'edge' on a part without goal_edge is a parameter error naming the part."""
    model = synthetic_model([ring([0, 100, 200], [1, 2, 3])])
    with pytest.raises(InvalidParameters, match="has no goal_edge"):
        plan_andor(model, goal="edge")


def test_symmetric_part_is_oriented_up_to_symmetry() -> None:
    """States in one symmetry class end the plan; the plan says so with the period."""
    sts = ring([0, 90, 180, 270], [1, 2, 1, 2])
    sts = [SynthState(s.theta_deg, s.lo_deg, s.hi_deg, s.reading, k % 2) for k, s in enumerate(sts)]
    model = synthetic_model([sts], periods=[180.0])
    p = plan_andor(model)
    assert p.symmetry_period_deg == 180.0
    assert p.worst_case_actions == 0
    _check(p, model)
    assert "symmetric (period 180 deg)" in p.render()


def test_symmetric_part_without_classes_has_no_plan_and_says_why() -> None:
    """Without symmetry classes a symmetric part cannot be oriented: the reason names
    the two edges no action tells apart."""
    model = synthetic_model([ring([0, 90, 180, 270], [1, 2, 1, 2])])
    with pytest.raises(NoPlanExists, match=r"no plan tells edges \(\d,\d\) and \(\d,\d\) apart"):
        plan_andor(model)
    with pytest.raises(NoPlanExists):
        plan_bottom_up(model)
    with pytest.raises(NoPlanExists):
        plan_greedy(model)


def test_narrow_ranges_reason_names_the_minimum_action_range() -> None:
    """When only ranges narrower than the minimum reach the goal edge (a 3 deg resting
    range), the reason says so and names the knob; with a smaller minimum a plan exists."""
    sts = ring([0, 3, 6, 180], [1, 1, 1, 2])
    model = synthetic_model([sts], goal_state=[1], min_action_range_deg=5.0)
    assert brute_force_worst(model, goal="edge") is None
    with pytest.raises(NoPlanExists, match=r"no action range of at least 5 deg leads from edge"):
        plan_andor(model, goal="edge")
    with pytest.raises(NoPlanExists, match="lower \\[planner\\] min_action_range_deg"):
        plan_bottom_up(model, goal="edge")
    loose = synthetic_model([sts], goal_state=[1], min_action_range_deg=0.5)
    p = plan_andor(loose, goal="edge")
    _check(p, loose, "edge")
    assert p.worst_case_actions == brute_force_worst(loose, goal="edge")


def test_several_parts_are_recognised() -> None:
    """A plan for two different parts ends, on every branch, on the right part."""
    a = ring([0, 80, 180, 270], [1, 2, 1, 2])
    b = ring([0, 120, 240], [2, 1, 3])
    model = synthetic_model([a, b], names=["A", "B"])
    for planner in (plan_andor, plan_bottom_up, plan_greedy):
        p = planner(model)
        assert p.part == ("A", "B")
        _check(p, model)  # evaluate_on_model checks the part of every state at each goal
    assert plan_andor(model).worst_case_actions == brute_force_worst(model)


def test_identical_parts_are_not_recognisable() -> None:
    """Two parts with the same push-diameter function: NotRecognizable (Lemma 5.7)."""
    a = ring([0, 80, 180, 270], [1, 2, 1, 2])
    model = synthetic_model([a, a], names=["A", "A2"])
    with pytest.raises(NotRecognizable, match="same push-diameter function"):
        plan_andor(model)


def test_one_reading_for_all_parts_is_not_recognisable() -> None:
    """Every state of both parts reads the same: Theorem 5.8's condition fails."""
    model = synthetic_model([ring([0, 100, 220], [4, 4, 4]), ring([0, 90, 200], [4, 4, 4])])
    with pytest.raises(NotRecognizable, match=r"Theorem 5\.8"):
        plan_andor(model)


def test_sensorless_cannot_recognise_parts() -> None:
    """A sensorless plan for several parts is refused with that reason."""
    model = synthetic_model([ring([0, 100, 220], [1, 2, 3]), ring([0, 90, 200], [1, 2, 3])])
    with pytest.raises(NotRecognizable, match="sensorless plan cannot tell parts apart"):
        plan_andor(model, sensorless=True)


def test_bottom_up_refuses_components_beyond_its_budget() -> None:
    """bottom-up needs 2^k state sets for k indistinguishable states and refuses, before
    any work, when they exceed max_nodes."""
    k = 12
    model = synthetic_model([ring([i * 360.0 / k + (i % 3) for i in range(k)], [1] * k)])
    with pytest.raises(SearchBudgetExceeded, match="andor or greedy") as info:
        plan_bottom_up(model, max_nodes=2**k - 1)
    assert info.value.max_nodes == 2**k - 1


def test_unknown_goal_and_objective_are_refused() -> None:
    """Bad goal or objective names are parameter errors listing the choices."""
    model = synthetic_model([ring([0, 100, 220], [1, 2, 3])])
    with pytest.raises(InvalidParameters, match="goal"):
        plan_andor(model, goal="up")
    with pytest.raises(InvalidParameters, match="objective"):
        plan_andor(model, objective="best")


@st.composite
def random_models(draw):  # type: ignore[no-untyped-def]
    n = draw(st.integers(2, 6))
    gaps = draw(st.lists(st.floats(20.0, 120.0), min_size=n, max_size=n))
    total = sum(gaps)
    thetas = []
    acc = draw(st.floats(0.0, 359.0))
    for g in gaps:
        thetas.append(acc % 360.0)
        acc += g * 360.0 / total
    readings = draw(st.lists(st.integers(1, 3), min_size=n, max_size=n))
    noise = draw(st.integers(0, 1))
    nd = draw(st.sampled_from([0.0, 0.0, 6.0]))
    order = sorted(range(n), key=lambda k: thetas[k])
    return synthetic_model(
        [ring([thetas[k] for k in order], [readings[k] for k in order], noise=noise)],
        nondeterministic_deg=nd,
        min_action_range_deg=2.0,
    )


@given(random_models())
def test_random_models_optimal_and_valid(model) -> None:  # type: ignore[no-untyped-def]
    """On random models (deterministic or not, noisy or not) the optimal planners agree
    with brute force, and when brute force finds nothing they say no plan exists."""
    best = brute_force_worst(model, max_depth=5)
    if best is None:  # none within 5 actions: none at all, or a longer one both agree on
        try:
            a = plan_andor(model)
        except NoPlanExists:
            with pytest.raises(NoPlanExists):
                plan_bottom_up(model)
            return
        assert a.worst_case_actions > 5
        assert plan_bottom_up(model).worst_case_actions == a.worst_case_actions
        _check(a, model)
        return
    a = plan_andor(model)
    b = plan_bottom_up(model)
    assert a.worst_case_actions == b.worst_case_actions == best
    _check(a, model)
    _check(b, model)
    try:
        g = plan_greedy(model)
    except NoPlanExists:
        return
    _check(g, model)
    assert g.worst_case_actions >= best


@settings(max_examples=30)
@given(random_models())
def test_random_models_sensorless(model) -> None:  # type: ignore[no-untyped-def]
    """Sensorless: the layered BFS, the AND/OR engine without the curtain and brute force
    agree; backchaining is valid and never shorter."""
    from planning.orienting.search.sensorless import plan_sensorless_backchain, plan_sensorless_bfs

    best = brute_force_worst(model, sensorless=True, max_depth=6)
    try:
        b = plan_sensorless_bfs(model)
    except NoPlanExists:
        assert best is None
        with pytest.raises(NoPlanExists):
            plan_andor(model, sensorless=True)
        return
    a = plan_andor(model, sensorless=True)
    assert b.worst_case_actions == a.worst_case_actions
    if best is not None:
        assert b.worst_case_actions == best
    _check(b, model)
    if any(len(r.outcome) > 1 for rs in model.action_ranges for r in rs):
        with pytest.raises(InvalidParameters, match="deterministic"):
            plan_sensorless_backchain(model)
        return
    try:
        c = plan_sensorless_backchain(model)
    except NoPlanExists:
        return
    _check(c, model)
    assert c.worst_case_actions >= b.worst_case_actions


@given(
    st.lists(st.integers(0, 2**63 - 1), min_size=1, max_size=70),
    st.data(),
)
def test_range_or_matches_a_plain_fold(values: list[int], data: st.DataObject) -> None:
    """The sparse-table window OR equals OR-ing each window's masks one by one, for
    windows of every length (uint64 masks) and for Python-int masks (> 63 states)."""
    from functools import reduce

    from planning.orienting.search.problem import _range_or

    n = len(values)
    windows = data.draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)),
                                 min_size=0, max_size=30))
    first = np.array([min(a, b) for a, b in windows], dtype=np.int64)
    last = np.array([max(a, b) for a, b in windows], dtype=np.int64)
    want = [reduce(lambda x, y: x | y, values[min(a, b) : max(a, b) + 1]) for a, b in windows]
    got = _range_or(np.array(values, dtype=np.uint64), first, last)
    assert [int(x) for x in got] == want
    big = np.array([v << 70 for v in values], dtype=object)
    got_big = _range_or(big, first, last)
    assert [int(x) for x in got_big] == [w << 70 for w in want]


@pytest.mark.parametrize("planner", [plan_andor, plan_bottom_up, plan_greedy])
def test_no_action_fits_inside_the_fence_limit(planner) -> None:  # type: ignore[no-untyped-def]
    """A fence limit narrower than half the minimum action range leaves no action:
    NoPlanExists naming both settings, not an IndexError from an empty action table."""
    model = synthetic_model([ring([0, 80, 180, 270], [1, 2, 1, 2])])
    with pytest.raises(NoPlanExists, match=r"max_action_deg.*min_action_range_deg"):
        planner(model, max_action_deg=0.5 * model.min_action_range_deg - 0.1)


@pytest.mark.parametrize("planner", [plan_andor, plan_bottom_up, plan_greedy])
def test_a_solved_start_needs_no_action_inside_any_fence_limit(planner) -> None:  # type: ignore[no-untyped-def]
    """A belief that is already solved needs no action, whatever the fence's limit."""
    model = synthetic_model([ring([0, 90], [1, 2])])
    plan = planner(model, max_action_deg=0.1)
    assert plan.worst_case_actions == 0
