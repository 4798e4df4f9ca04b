"""Optimal sensor-based plans by the bottom-to-top algorithm (§5.5.5).

:func:`plan_bottom_up` finds the best action of *every* subset of every indistinguishable
component (states chained by overlapping reading ranges, §5.3), smallest first.
Optimal and complete; exponential in the component size by design: it refuses before
any work when the ``2**k`` subsets of a ``k``-state component exceed the search budget.
"""

from __future__ import annotations

import time

from planning.errors import SearchBudgetExceeded
from planning.orienting.classify import indistinguishable_sets
from planning.orienting.model import ACTION_MAX_DEG, OrientingModel
from planning.orienting.plan import Plan
from planning.orienting.search.andor import optimal_plan
from planning.orienting.search.diagnosis import refuse_unrecognisable
from planning.orienting.search.graph import Edge, expand_belief, label_worst_case
from planning.orienting.search.problem import (
    DEFAULT_MAX_MEMORY_MB,
    DEFAULT_MAX_NODES,
    DEFAULT_MAX_SECONDS,
    SearchProblem,
    check_objective,
)

__all__ = ["plan_bottom_up"]


def _components(problem: SearchProblem) -> list[list[int]]:
    """States chained by overlapping reading ranges (§5.3); one component if sensorless."""
    if problem.sensorless:
        return [list(range(len(problem.model.states)))]
    readings = [st.reading for st in problem.model.states]
    # each in reading order: the order its subsets are expanded in (and so where a
    # budget that runs out mid-way stops, and the count its message gives)
    return [
        sorted(comp, key=readings.__getitem__) for comp in indistinguishable_sets(readings)
    ]


def plan_bottom_up(
    model: OrientingModel,
    *,
    goal: str = "any",
    objective: str = "worst",
    sensorless: bool = False,
    expected_depth_slack: int = 1,
    max_action_deg: float = ACTION_MAX_DEG,
    max_nodes: int = DEFAULT_MAX_NODES,
    max_seconds: float | None = DEFAULT_MAX_SECONDS,
    max_memory_mb: float = DEFAULT_MAX_MEMORY_MB,
) -> Plan:
    """Optimal sensor-based plan by the bottom-to-top algorithm (§5.5.5).

    Every subset of every indistinguishable component gets its best action, smallest
    subsets first; links to subsets of the same size or larger (possible with
    nondeterministic actions) are resolved by the same labelling, so, unlike the
    thesis's version, the result is optimal and complete even then.

    It needs ``2**k`` state sets for a component of ``k`` indistinguishable states;
    when they exceed ``max_nodes`` it refuses before any work.

    Raises
    ------
    SearchBudgetExceeded
        The subsets (or the links between them) exceed ``max_nodes`` state sets, or the
        time or memory budget (``max_seconds``, ``max_memory_mb``) ran out.
    NoPlanExists, NotRecognizable
    """
    started = time.perf_counter()
    check_objective(objective)
    problem = SearchProblem(
        model,
        sensorless=sensorless,
        goal=goal,
        max_action_deg=max_action_deg,
        max_nodes=max_nodes,
        max_seconds=max_seconds,
        max_memory_mb=max_memory_mb,
        algorithm="bottom-up",
    )
    refuse_unrecognisable(problem)
    graph: dict[int, list[Edge]] = {}
    comps = _components(problem)
    sizes = sorted((len(c) for c in comps), reverse=True)
    if sum(2 ** k for k in sizes) > max_nodes:
        raise SearchBudgetExceeded(
            f"bottom-up: enumerating every subset of {sizes[0]} indistinguishable states "
            f"needs 2^{sizes[0]} state sets, more than the budget max_nodes={max_nodes}; "
            "try --algorithm andor or greedy, or a curtain that tells more states apart",
            nodes=sum(2 ** k for k in sizes),
            max_nodes=max_nodes,
        )
    for comp in comps:
        subsets = [0]
        for s in comp:
            subsets += [m | (1 << s) for m in subsets]
        for m in sorted(subsets[1:], key=int.bit_count):
            problem.check_deadline()
            if not problem.terminal(m):
                graph[m] = expand_belief(problem, m)
    value = label_worst_case(graph, problem)
    roots = [c for _, c in problem.children(problem.all_mask)]
    solved = all(r in value for r in roots)
    return optimal_plan(
        problem,
        graph,
        value,
        solved,
        algorithm="bottom-up",
        objective=objective,
        expected_depth_slack=expected_depth_slack,
        started=started,
    )
