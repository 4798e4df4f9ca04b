"""The exact planners stay within their search budget (``max_nodes``): a 40-gon whose
~32 stable states all give the same reading either plans or raises
SearchBudgetExceeded after bounded work, counted in expanded beliefs, not time."""

from __future__ import annotations

import numpy as np
import pytest

from planning.errors import InvalidParameters, PlanningError, SearchBudgetExceeded
from planning.orienting.build import build_model
from planning.orienting.plan import Plan
from planning.orienting.planner import plan_on_model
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
    with pytest.raises(SearchBudgetExceeded):
        plan_on_model(model, algorithm="andor", goal="edge", max_nodes=1)


def test_max_nodes_must_be_a_positive_int() -> None:
    """max_nodes 0 (or a float) is a bad argument."""
    part = make_part("rectangle", [[0, 0], [40, 0], [40, 20], [0, 20]])
    model = build_model([part], STATION)
    for bad in (0, 2.5):
        with pytest.raises(InvalidParameters, match="max_nodes"):
            plan_on_model(model, algorithm="andor", max_nodes=bad)  # type: ignore[arg-type]
