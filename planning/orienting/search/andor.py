"""Optimal sensor-based plans by breadth-first AND/OR search (§5.5.1, §5.5.3).

:func:`plan_andor` expands the AND/OR graph of :mod:`planning.orienting.search.graph`
layer by layer, labelling solved nodes with their optimal worst-case cost, and stops at
the first layer that proves the optimum; it reports failure only when the reachable
graph is exhausted: optimal and complete. :func:`optimal_plan`, shared with the
bottom-to-top planner, turns a labelled graph into the plan that is optimal in the
worst case or in expectation (:mod:`planning.orienting.search.expected`), or raises
with the reason there is none (:mod:`planning.orienting.search.diagnosis`).
"""

from __future__ import annotations

import time

from planning.errors import NoPlanExists
from planning.orienting.model import ACTION_MAX_DEG, OrientingModel
from planning.orienting.plan import Branch, Node, Plan
from planning.orienting.search.diagnosis import diagnose, refuse_unrecognisable
from planning.orienting.search.expected import min_expected_root
from planning.orienting.search.graph import (
    Edge,
    expand_to_depth,
    explore_layered,
    worst_case_steps,
)
from planning.orienting.search.problem import (
    DEFAULT_MAX_MEMORY_MB,
    DEFAULT_MAX_NODES,
    DEFAULT_MAX_SECONDS,
    SearchProblem,
    check_objective,
    finish_plan,
)

__all__ = ["optimal_plan", "plan_andor"]


def optimal_plan(
    problem: SearchProblem,
    graph: dict[int, list[Edge]],
    value: dict[int, int],
    solved: bool,
    *,
    algorithm: str,
    objective: str,
    expected_depth_slack: int,
    started: float,
) -> Plan:
    """The optimal plan of an explored graph (worst case, or expected cost within
    ``expected_depth_slack`` actions of the worst-case optimum), checked and timed.

    Raises
    ------
    NoPlanExists
        The roots are not solved (with the reason, :func:`diagnose`).
    """
    roots = [c for _, c in problem.children(problem.all_mask)]
    for r in roots:
        if problem.terminal(r):
            value[r] = 0
    solved = solved or all(r in value for r in roots)
    if not solved or not all(r in value for r in roots):
        raise NoPlanExists(diagnose(problem))
    if objective == "expected":
        worst = max(value[r] for r in roots)
        depth = worst + expected_depth_slack
        graph, value, _ = explore_layered(problem, roots, max_depth=depth + 1, prune=False)
        graph, value = expand_to_depth(problem, graph, value, depth)
        _, root = min_expected_root(problem, graph, value, depth)
    else:
        step = worst_case_steps(problem, graph, value)
        root = Node(
            tuple(
                Branch(r, step(c), states=problem.labels(c))
                for r, c in problem.children(problem.all_mask)
            )
        )
    return finish_plan(problem, root, algorithm=algorithm, started=started)


def plan_andor(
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
    """Optimal sensor-based plan by breadth-first AND/OR search (§5.5.1).

    Parameters
    ----------
    model : OrientingModel
    goal : {"any", "edge"}, keyword-only
    objective : {"worst", "expected"}, keyword-only
        Minimise the worst-case (default) or the expected number of actions.
    sensorless : bool, keyword-only
        Ignore the curtain (then this is the breadth-first sensorless planner).
    expected_depth_slack : int, keyword-only
        With ``objective="expected"``: how many actions longer than the worst-case
        optimum the plan may be.
    max_action_deg : float, keyword-only
        The fence's limit: actions stay inside (-max, max).
    max_nodes : int, keyword-only
        Search budget in state sets (:data:`DEFAULT_MAX_NODES`).
    max_seconds : float or None, keyword-only
        Time budget, wall seconds (:data:`DEFAULT_MAX_SECONDS`); None for no limit.
    max_memory_mb : float, keyword-only
        Memory budget of the stored state sets (:data:`DEFAULT_MAX_MEMORY_MB`).

    Raises
    ------
    NoPlanExists, NotRecognizable
        With a reason a person can act on (see :func:`diagnose`).
    SearchBudgetExceeded
        The search generated more than ``max_nodes`` state sets, or ran out of time or
        memory (no verdict; the message names the budget).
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
        algorithm="bfs" if sensorless else "andor",
    )
    refuse_unrecognisable(problem)
    roots = [c for _, c in problem.children(problem.all_mask)]
    graph, value, solved = explore_layered(problem, roots)
    return optimal_plan(
        problem,
        graph,
        value,
        solved,
        algorithm="bfs" if sensorless else "andor",
        objective=objective,
        expected_depth_slack=expected_depth_slack,
        started=started,
    )
