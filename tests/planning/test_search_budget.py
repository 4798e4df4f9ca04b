"""The planners stay within their budget: ``max_nodes`` (a 40-gon whose ~32 stable
states all give the same reading either plans or raises SearchBudgetExceeded after
bounded work, counted in expanded beliefs), ``max_seconds`` (a 200-gon whose single
expansions take seconds) and ``max_memory_mb`` (the model and the stored state sets)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from planning.errors import InvalidParameters, PlanningError, SearchBudgetExceeded
from planning.orienting.build import build_model
from planning.orienting.plan import Plan
from planning.orienting.planner import plan_on_model, plan_orienting
from planning.orienting.search.problem import SearchProblem
from planning.orienting.sensor import Curtain
from planning.orienting.simulate import evaluate_on_model
from planning.part import Part, make_part

STATION = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)
BUDGET = 20_000


def near_regular_ngon(n: int, seed: int = 0) -> Part:
    """A slightly perturbed regular n-gon: many stable states, nearly equal diameters."""
    rng = np.random.default_rng(seed)
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + rng.uniform(-0.02, 0.02, n)
    r = 30.0 + rng.uniform(-0.3, 0.3, n)
    return make_part(f"{n}-gon", np.stack([r * np.cos(a), r * np.sin(a)], axis=1))


class CountingActions:
    """Counts the beliefs whose actions a search computes (one per expansion)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.calls = 0
        original = SearchProblem.actions

        def counted(problem: SearchProblem, mask: int):  # type: ignore[no-untyped-def]
            self.calls += 1
            return original(problem, mask)

        monkeypatch.setattr(SearchProblem, "actions", counted)


@pytest.mark.parametrize("algorithm", ["andor", "bottom-up", "bfs", "greedy"])
def test_forty_gon_plans_or_fails_within_the_budget(
    algorithm: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each exact planner on the 40-gon returns a plan that works on the model, or raises
    SearchBudgetExceeded saying what to try, after at most max_nodes expansions."""
    part = near_regular_ngon(40)
    sensorless = algorithm == "bfs"
    model = build_model([part], STATION, sensorless=sensorless)
    assert len(model.states) >= 20
    assert len({s.reading for s in model.states}) < len(model.states) // 4
    counter = CountingActions(monkeypatch)
    try:
        plan = plan_on_model(model, sensorless=sensorless, algorithm=algorithm,
                             max_nodes=BUDGET)
    except SearchBudgetExceeded as exc:
        assert exc.max_nodes == BUDGET
        assert "--algorithm" in str(exc)
        if algorithm != "bottom-up":
            assert "min_action_range_deg" in str(exc)
    except PlanningError as exc:  # greedy may give up, but only with a reason
        assert algorithm == "greedy", exc
        assert str(exc)
    else:
        assert isinstance(plan, Plan)
        assert evaluate_on_model(plan, model, sensorless=sensorless).ok
    # every expansion spends at least one state set; the diagnosis has a budget of its own
    assert counter.calls <= 2 * BUDGET + 1


def test_the_budget_does_not_change_small_plans() -> None:
    """A budget far above the work of a small part gives the same optimal plan."""
    part = make_part("rectangle", [[0, 0], [40, 0], [40, 20], [0, 20]], goal_edge=[0, 1])
    model = build_model([part], STATION)
    a = plan_on_model(model, algorithm="andor", goal="edge")
    b = plan_on_model(model, algorithm="andor", goal="edge", max_nodes=1_000)
    assert a.root == b.root
    with pytest.raises(SearchBudgetExceeded) as info:
        plan_on_model(model, algorithm="andor", goal="edge", max_nodes=1)
    assert info.value.budget == "max_nodes"


def test_max_nodes_must_be_a_positive_int() -> None:
    """max_nodes 0 (or a float) is a bad argument."""
    part = make_part("rectangle", [[0, 0], [40, 0], [40, 20], [0, 20]])
    model = build_model([part], STATION)
    for bad in (0, 2.5):
        with pytest.raises(InvalidParameters, match="max_nodes"):
            plan_on_model(model, algorithm="andor", max_nodes=bad)  # type: ignore[arg-type]


def random_convex_ngon(n: int, seed: int = 0, radius_mm: float = 40.0) -> Part:
    """A random convex n-gon: n points on a circle (issue 13 #3's 200- to 10,000-gons)."""
    rng = np.random.default_rng(seed)
    a = np.sort(rng.uniform(0.0, 2 * np.pi, n))
    return make_part(f"{n}-gon", np.stack([radius_mm * np.cos(a), radius_mm * np.sin(a)], 1))


@pytest.mark.parametrize("algorithm", ["andor", "greedy"])
def test_a_200_gon_stops_at_its_time_budget(algorithm: str) -> None:
    """On a random convex 200-gon one expansion of the root takes seconds, so the node
    budget does not bound time (it ran past 150 s): max_seconds does, checked inside an
    expansion, and the error names the time budget and what to try."""
    part = random_convex_ngon(200)
    t0 = time.monotonic()
    with pytest.raises(SearchBudgetExceeded) as info:
        plan_orienting(part, STATION, algorithm=algorithm, max_action_deg=150.0,
                       max_seconds=1.0)
    elapsed = time.monotonic() - t0
    assert elapsed < 1.0 + 2.5, elapsed  # the deadline, plus one pass of an inner loop
    assert info.value.budget == "max_seconds"
    text = str(info.value)
    assert "ran out of time" in text and "max_seconds" in text
    assert "--max-seconds" in text and "--algorithm" in text


def test_a_model_over_the_memory_budget_is_refused_before_it_is_built() -> None:
    """A 3,000-gon's model holds 9 million action ranges (about 650 MB; a 10,000-gon's
    took 7 GB and 40 s to build): over max_memory_mb it is refused at once, naming the
    memory budget and what to try."""
    part = random_convex_ngon(3000)
    t0 = time.monotonic()
    with pytest.raises(SearchBudgetExceeded) as info:
        plan_orienting(part, STATION, max_memory_mb=100.0)
    assert time.monotonic() - t0 < 1.0  # building it takes seconds
    assert info.value.budget == "max_memory_mb"
    text = str(info.value)
    assert "max_memory_mb=100" in text and "--max-memory-mb" in text
    assert "fewer hull vertices" in text


def test_the_stored_state_sets_stay_within_the_memory_budget() -> None:
    """The state sets a search stores are counted in bytes: with a node budget far
    away, a small memory budget stops the 40-gon's search, naming max_memory_mb."""
    model = build_model([near_regular_ngon(40)], STATION)
    with pytest.raises(SearchBudgetExceeded) as info:
        plan_on_model(model, algorithm="andor", max_nodes=10**9, max_memory_mb=1.0)
    assert info.value.budget == "max_memory_mb"
    assert "memory budget max_memory_mb" in str(info.value)
    assert "--max-memory-mb" in str(info.value)
    assert info.value.nodes * 400 <= 2 * 2**20  # stopped near 1 MB of state sets


def test_time_and_memory_budgets_must_be_positive() -> None:
    """max_seconds must be None or > 0, max_memory_mb > 0: anything else is a bad
    argument naming it."""
    part = make_part("rectangle", [[0, 0], [40, 0], [40, 20], [0, 20]])
    model = build_model([part], STATION)
    for bad in (0, -1.0, float("nan"), float("inf"), True):
        with pytest.raises(InvalidParameters, match="max_seconds"):
            plan_on_model(model, algorithm="andor", max_seconds=bad)
    for bad in (0, -5.0, float("nan")):
        with pytest.raises(InvalidParameters, match="max_memory_mb"):
            plan_on_model(model, algorithm="andor", max_memory_mb=bad)
    assert plan_on_model(model, algorithm="andor", max_seconds=None).worst_case_actions >= 0
