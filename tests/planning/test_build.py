"""The orienting model, Table 5.1 classes and recognisability, with plans executed.

Expected values come from the geometry (diameters, symmetry of the shapes) and from the
thesis (Table 5.1); plans made on the model are executed on the exact mechanics from a
fine grid of initial orientations with +-1 degree error on every action.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from test_plan_support import consistent_sets, goal_sets, usable_results

from planning.errors import InvalidParameters, InvalidPart, NoPlanExists, NotRecognizable
from planning.mechanics import push as M
from planning.orienting.build import (
    build_model,
    check_recognizable,
    recognition_obstacle,
    same_push_diameter_function,
    same_push_function,
)
from planning.orienting.classify import classify_part, indistinguishable_sets
from planning.orienting.model import OrientingModel
from planning.orienting.planner import plan_orienting
from planning.orienting.sensor import Curtain
from planning.orienting.simulate import simulate
from planning.part import Part, make_part

CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=40, noise_mm=0.5)
RECT = make_part("rect", [[0, 0], [40, 0], [40, 20], [0, 20]])
SQUARE = make_part("square", [[0, 0], [10, 0], [10, 10], [0, 10]])
TRI = make_part("tri", [[0, 0], [30, 0], [0, 30]])
SCALENE = make_part("scalene", [[0, 0], [40, 0], [25, 20]])
# Off-centre com: push function asymmetric, diameters still 20, 40, 20, 40.
RECT_OFF = make_part("rect-off", [[0, 0], [40, 0], [40, 20], [0, 20]], com=[23.0, 11.0])


def turned(part: Part, deg: float, name: str, shift: tuple[float, float] = (7.0, -3.0)) -> Part:
    t = math.radians(deg)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    return make_part(name, part.vertices @ rot.T + shift)


# -- the model ---------------------------------------------------------------------------


def test_rectangle_model_states_readings_and_symmetry() -> None:
    """Four states; readings from the curtain; opposite sides share a symmetry class."""
    m = build_model(RECT, CURTAIN)
    assert [s.theta_deg for s in m.states] == pytest.approx([0, 90, 180, 270])
    assert [s.diameter_mm for s in m.states] == pytest.approx([20, 40, 20, 40])
    # diameter 20 +- 0.5: beams at 1, 3, ..., 19 are below 19.5 and 20.5 -> 10 beams
    assert [s.reading for s in m.states] == [(10, 10), (20, 20), (10, 10), (20, 20)]
    assert m.states[0].symmetry_class == m.states[2].symmetry_class
    assert m.states[1].symmetry_class == m.states[3].symmetry_class
    assert m.states[0].symmetry_class != m.states[1].symmetry_class
    assert m.symmetry_period_deg == (180.0,)
    for s in m.states:
        lo, hi = s.resting_range_deg
        assert lo < s.theta_deg < hi and hi - lo <= 360
        assert 0 <= s.theta_deg < 360


def test_model_action_ranges_index_model_states_for_several_parts() -> None:
    """Each part's outcomes point at its own states in the joint model."""
    m = build_model([TRI, RECT], CURTAIN)
    assert len(m.states) == 7 and len(m.action_ranges) == 7
    for s, st_ in enumerate(m.states):
        mine = {k for k, o in enumerate(m.states) if o.part_index == st_.part_index}
        for r in m.action_ranges[s]:
            assert r.outcome <= mine
            (out,) = r.outcome
            alpha = r.representative_deg
            want = M.catch(m.parts[st_.part_index], st_.theta_deg + alpha)
            assert m.states[out].theta_deg == pytest.approx(float(want))
    assert m.symmetry_period_deg == (None, 180.0)


def test_sensorless_symmetry_uses_the_push_function() -> None:
    """Off-centre com: no push symmetry either way; a square: 90 degrees both ways."""
    assert build_model(RECT_OFF, CURTAIN, sensorless=True).symmetry_period_deg == (None,)
    sq = build_model(SQUARE, CURTAIN, sensorless=True)
    assert sq.symmetry_period_deg == (90.0,)
    assert len({s.symmetry_class for s in sq.states}) == 1


def test_curtain_that_cannot_tell_diameters_apart_makes_them_one_value() -> None:
    """A curtain saturating below 20 mm reads the rectangle's sides alike: still 180."""
    low = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=5, noise_mm=0.0)
    m = build_model(RECT, low)
    assert {s.reading for s in m.states} == {(5, 5)}
    assert m.symmetry_period_deg == (180.0,)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"min_action_range_deg": -1.0}, "min_action_range_deg"),
        ({"min_action_range_deg": float("nan")}, "min_action_range_deg"),
        ({"min_action_range_deg": 400.0}, "min_action_range_deg"),
    ],
)
def test_bad_parameters_are_named(kwargs: dict[str, float], match: str) -> None:
    """Out-of-range planner parameters raise InvalidParameters naming the key."""
    with pytest.raises(InvalidParameters, match=match):
        build_model(RECT, CURTAIN, **kwargs)  # type: ignore[arg-type]


def test_duplicate_or_missing_parts_are_refused() -> None:
    """Plans name parts, so names must be unique; an empty list is an error."""
    with pytest.raises(InvalidParameters, match="unique"):
        build_model([RECT, turned(RECT, 30, "rect")], CURTAIN)
    with pytest.raises(InvalidParameters, match="at least one"):
        build_model([], CURTAIN)


# -- Table 5.1 -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("part", "curtain", "case", "bound_ops", "p"),
    [
        (SCALENE, CURTAIN, 1, 1, 1),  # heights 20, 32, 25 over its three sides
        (TRI, CURTAIN, 2, 2, 1),  # 30, 30, 21.2: m = 2
        (RECT_OFF, CURTAIN, 3, 2, 1),  # 20, 40, 20, 40, asymmetric: m = 2
        (RECT, CURTAIN, 4, 1, 2),  # m / p = 2 / 2
        (SCALENE, Curtain(pitch_mm=100.0, first_beam_mm=0.0, beams=1), 5, 5, 1),  # 2n - 1
        (SQUARE, CURTAIN, 6, 1, 4),  # 2n/p - 1 = 8/4 - 1
        (RECT, None, 6, 3, 2),  # sensorless: 2*4/2 - 1
        (TRI, None, 5, 5, 1),
    ],
)
def test_table_5_1_cases_and_bounds(
    part: Part, curtain: Curtain | None, case: int, bound_ops: int, p: int
) -> None:
    """Each thesis case with its bound in push-align operations."""
    c = classify_part(part, curtain)
    assert (c.case, c.bound_operations, c.p) == (case, bound_ops, p)
    assert c.bound_actions == bound_ops - 1
    assert c.up_to_symmetry == (p > 1)
    assert f"case {case}" in c.summary()


def test_indistinguishable_sets_chain_overlapping_ranges() -> None:
    """a~b and b~c put a, b, c in one set even though a and c are distinguishable (§5.3)."""
    assert indistinguishable_sets([[1, 2], [2, 3], [3, 4], [7, 7]]) == [[0, 1, 2], [3]]
    assert indistinguishable_sets([[5, 5], [1, 1], [5, 5]]) == [[1], [0, 2]]


# -- several parts: Lemma 5.7 / Theorem 5.8 ------------------------------------------------


def test_turned_copy_has_the_same_push_diameter_function() -> None:
    """A part turned and moved is the same part to the station: not recognisable."""
    other = turned(RECT, 37.0, "rect-b")
    assert same_push_function(RECT, other)
    assert same_push_diameter_function(RECT, other, CURTAIN)
    reason = recognition_obstacle([TRI, RECT, other], CURTAIN)
    assert reason == (
        "parts 'rect' and 'rect-b' have the same push-diameter function and cannot be "
        "recognised (Lemma 5.7)"
    )
    with pytest.raises(NotRecognizable, match="same push-diameter function"):
        check_recognizable(build_model([RECT, other], CURTAIN))


def test_scaled_copy_shares_the_push_function_but_not_the_diameters() -> None:
    """Lemma 5.4: similar parts have one push function; the curtain tells them apart."""
    big = make_part("rect-2x", RECT.vertices * 2.0)
    assert same_push_function(RECT, big)
    assert not same_push_diameter_function(RECT, big, CURTAIN)
    assert recognition_obstacle([RECT, big], CURTAIN) is None
    check_recognizable(build_model([RECT, big], CURTAIN))  # does not raise


def test_one_reading_for_every_state_cannot_recognise() -> None:
    """Theorem 5.8 needs more than one sensed diameter."""
    blind = Curtain(pitch_mm=100.0, first_beam_mm=0.0, beams=1)
    reason = recognition_obstacle([RECT, TRI], blind)
    assert reason is not None and "same curtain reading 1" in reason
    assert "sensorless" in (recognition_obstacle([RECT, TRI], CURTAIN, sensorless=True) or "")
    assert not same_push_function(RECT, SQUARE)


# -- plans made on the model, executed on the mechanics --------------------------------------

def _execute_everywhere(plan: object, part: Part, period: float | None) -> int:
    worst = 0
    for theta0 in np.arange(0.0, 360.0, 1.5):
        for err in (-1.0, 0.0, 1.0):
            tr = simulate(plan, part, CURTAIN, theta0_deg=theta0, action_error_deg=err)
            assert tr.reached(period), (theta0, err, tr.final_edge, tr.goal)
            worst = max(worst, tr.actions)
    return worst


@pytest.mark.parametrize("part", [RECT, SQUARE, TRI, SCALENE, RECT_OFF], ids=lambda p: p.name)
@pytest.mark.parametrize(("algorithm", "sensorless"), [("andor", False), ("backchain", True)])
def test_optimal_plans_on_the_model_orient_within_the_table_5_1_bound(
    part: Part, algorithm: str, sensorless: bool
) -> None:
    """Plans on the model reach their goal from everywhere, within Table 5.1's bound."""
    plan = plan_orienting(part, CURTAIN, algorithm=algorithm, sensorless=sensorless)
    period = plan.symmetry_period_deg
    worst = _execute_everywhere(plan, part, period)
    assert worst <= plan.worst_case_actions
    cls = classify_part(part, None if sensorless else CURTAIN)
    assert plan.worst_case_actions <= cls.bound_actions
    assert (period is not None) == cls.up_to_symmetry


@st.composite
def random_parts(draw: st.DrawFn) -> Part:
    n = draw(st.integers(3, 9))
    a = np.sort(np.asarray(draw(st.lists(st.floats(0, 6.28), min_size=n, max_size=n))))
    r = np.asarray(draw(st.lists(st.floats(8.0, 40.0), min_size=n, max_size=n)))
    try:
        return make_part("rnd", np.c_[r * np.cos(a), r * np.sin(a)])
    except Exception:
        assume(False)
        raise


def plan_exists(model: OrientingModel) -> bool:
    """Whether any sensor-based plan orients the part on ``model``, by exhaustive search.

    Every belief reachable from the first readings is expanded with every usable action
    (the planners' contract, :func:`test_plan_support.usable_results`), then "solvable"
    is computed as a least fixpoint: no depth bound, so False proves that no plan exists.
    Written from the contract, not from the planners.
    """
    goals = goal_sets(model, "any")

    def done(belief: frozenset[int]) -> bool:
        return any(belief <= g for g in goals)

    start = consistent_sets(model, model.all_states, False)
    links: dict[frozenset[int], list[set[frozenset[int]]]] = {}
    todo = list(start)
    while todo:
        belief = todo.pop()
        if belief in links or done(belief):
            continue
        links[belief] = [consistent_sets(model, r, False) for r in usable_results(model, belief)]
        todo.extend(c for children in links[belief] for c in children)
    solved = {b for b in links if done(b)}
    grew = True
    while grew:
        grew = False
        for belief, options in links.items():
            if belief not in solved and any(
                all(done(c) or c in solved for c in children) for children in options
            ):
                solved.add(belief)
                grew = True
    return all(done(c) or c in solved for c in start)


@settings(max_examples=30)
@given(random_parts(), st.sampled_from([5.0, 30.0]))
def test_random_parts_plans_execute_or_none_exists(part: Part, min_range_deg: float) -> None:
    """Random nonconvex parts: a sensor-based plan reaches its goal from everywhere, or
    the planner says NoPlanExists with a reason and exhaustive search finds none either."""
    try:
        plan = plan_orienting(
            part, CURTAIN, algorithm="andor", min_action_range_deg=min_range_deg
        )
    except NoPlanExists as exc:
        assert exc.reason
        model = build_model(part, CURTAIN, min_action_range_deg=min_range_deg)
        assert not plan_exists(model), f"the planner said no plan, but one exists: {exc.reason}"
        return
    _execute_everywhere(plan, part, plan.symmetry_period_deg)
    # the search agrees both ways, so its "none" above is not a search that finds nothing
    assert plan_exists(build_model(part, CURTAIN, min_action_range_deg=min_range_deg))


@pytest.mark.parametrize("min_range_deg", [20.0, 60.0])
def test_off_centre_rectangle_has_no_plan_with_wide_action_ranges(min_range_deg: float) -> None:
    """Edges (0,1) and (2,3) of the off-centre rectangle read the same diameter and only
    narrow action ranges separate them: the planner refuses, and exhaustive search on the
    model agrees; with the default 5 deg ranges a plan exists (and is executed above)."""
    with pytest.raises(NoPlanExists, match=r"separates edges \(0,1\) and \(2,3\)"):
        plan_orienting(RECT_OFF, CURTAIN, algorithm="andor", min_action_range_deg=min_range_deg)
    assert not plan_exists(build_model(RECT_OFF, CURTAIN, min_action_range_deg=min_range_deg))
    assert plan_exists(build_model(RECT_OFF, CURTAIN, min_action_range_deg=5.0))


@settings(max_examples=15)
@given(random_parts())
def test_random_parts_optimal_plan_length_is_within_table_5_1(part: Part) -> None:
    """With every action range usable (the thesis's assumption) the bound holds."""
    plan = plan_orienting(part, CURTAIN, algorithm="andor", min_action_range_deg=1e-9)
    assert plan.worst_case_actions <= classify_part(part, CURTAIN).bound_actions


@settings(max_examples=30)
@given(random_parts(), st.floats(0.0, 360.0), st.floats(1.02, 1.5))
def test_turned_copies_share_and_scaled_copies_differ_in_push_diameter(
    part: Part, deg: float, scale: float
) -> None:
    """Lemma 5.7 needs the same function up to rotation: a turned copy has it; a copy
    scaled up has the same push function (Lemma 5.4) but, when the curtain resolves
    its larger diameters, another push-diameter function."""
    try:  # rounding can fold a nearly degenerate random outline onto itself
        other = turned(part, deg, "copy")
        big = make_part("big", part.vertices * scale)
    except InvalidPart:
        assume(False)
        raise
    assert same_push_function(part, other)
    assert same_push_diameter_function(part, other, CURTAIN)
    assert same_push_function(part, big)
    small = [s.reading for s in build_model(part, CURTAIN).states]
    large = [s.reading for s in build_model(big, CURTAIN).states]
    if small == large:  # the curtain cannot see the difference
        assert same_push_diameter_function(part, big, CURTAIN)
    if sorted(small) != sorted(large):  # some reading only one of them gives
        assert not same_push_diameter_function(part, big, CURTAIN)


def _beam_case(seed: int) -> tuple[Part, Curtain, int]:
    """A near-regular 100-gon (diameter about 100 mm) and a fine noiseless curtain with
    beam 42 between the true height of one state and its snapped diameter: within
    1e-5 mm of both (issue 13 #10: 99.839993 mm against a beam at 99.84 mm)."""
    from planning.mechanics.push import push_align
    from planning.orienting.simulate import resting_edge

    rng = np.random.default_rng(seed)
    a = np.linspace(0.0, 2 * np.pi, 100, endpoint=False) + rng.uniform(-0.01, 0.01, 100)
    r = 50.0 + rng.uniform(-0.05, 0.05, 100)
    part = make_part("100-gon", np.stack([r * np.cos(a), r * np.sin(a)], axis=1))
    pa = push_align(part)
    gaps = [(abs(float(pa.diameter_mm[j]) - resting_edge(part, float(pa.theta_deg[j]))[1]), j)
            for j in range(pa.n_states)]
    gap, j = max(gaps)
    assert gap > 0.0, "no state's diameter was snapped"
    true = resting_edge(part, float(pa.theta_deg[j]))[1]
    beam = true + np.sign(float(pa.diameter_mm[j]) - true) * min(5e-6, gap / 2)
    pitch = 0.05
    return part, Curtain(pitch_mm=pitch, first_beam_mm=beam - 42 * pitch, beams=200), j


@pytest.mark.parametrize("seed", range(6))
def test_a_reading_at_a_beam_boundary_holds_both_readings(seed: int) -> None:
    """Every state's reading range holds the reading the contract's curtain gives for
    the resting part's true height (planning.orienting.simulate), also when that height
    is within 1e-5 mm of a beam: then the range holds both readings."""
    from planning.orienting.simulate import resting_edge

    part, curtain, j = _beam_case(seed)
    model = build_model([part], curtain)
    for s, state in enumerate(model.states):
        true = int(curtain.reading(resting_edge(part, state.theta_deg)[1]))
        assert state.reading[0] <= true <= state.reading[1], (s, state.reading, true)
    # the constructed state, and any other this close to a beam, holds two readings
    assert model.states[j].reading[1] - model.states[j].reading[0] == 1
    assert all(x.reading[1] - x.reading[0] <= 1 for x in model.states)


@pytest.mark.parametrize("seed", range(3))
def test_the_diameter_plot_labels_a_beam_boundary_state_with_both_readings(seed: int) -> None:
    """Issue 13 #10's neighbour: ``celld analyze``'s diameter plot labelled a state with
    its nominal diameter's one reading where the model (and the curtain, for the true
    height) holds two; it labels the model's ranges."""
    from celld.plots import reading_labels
    from planning.mechanics.push import push_align

    part, curtain, j = _beam_case(seed)
    model = build_model([part], curtain)
    labels = reading_labels(push_align(part), curtain)
    lo, hi = model.states[j].reading
    assert hi == lo + 1 and labels[j] == f"{lo}..{hi}"
    assert labels == [f"{a}" if a == b else f"{a}..{b}" for a, b in
                      (s.reading for s in model.states)]
