"""Sensor-based plans by the greedy heuristic of §5.5.4 (polynomial, not always shortest).

:func:`plan_greedy` maximises the number of information sets, then minimises the number
of distinct states, polynomial per node in practice; it backtracks to its next choice
when a branch gets stuck (up to :data:`GREEDY_MAX_EXPANSIONS` beliefs), and when it
still fails it says whether an optimal planner finds a plan.
"""

from __future__ import annotations

import time

from planning.errors import NoPlanExists, SearchBudgetExceeded
from planning.orienting.model import ACTION_MAX_DEG, OrientingModel
from planning.orienting.plan import Branch, Node, Plan, Step
from planning.orienting.search.andor import plan_andor
from planning.orienting.search.diagnosis import refuse_unrecognisable
from planning.orienting.search.graph import explore_layered, worst_case_steps
from planning.orienting.search.problem import (
    DEFAULT_MAX_MEMORY_MB,
    DEFAULT_MAX_NODES,
    DEFAULT_MAX_SECONDS,
    SearchProblem,
    finish_plan,
)

__all__ = ["GREEDY_MAX_EXPANSIONS", "plan_greedy"]

#: The greedy planner gives up after expanding this many beliefs (backtracking).
GREEDY_MAX_EXPANSIONS = 20_000


def plan_greedy(
    model: OrientingModel,
    *,
    goal: str = "any",
    max_action_deg: float = ACTION_MAX_DEG,
    max_nodes: int = DEFAULT_MAX_NODES,
    max_seconds: float | None = DEFAULT_MAX_SECONDS,
    max_memory_mb: float = DEFAULT_MAX_MEMORY_MB,
) -> Plan:
    """A sensor-based plan by the greedy heuristic of §5.5.4 (not always the shortest).

    At each belief the action with the most information sets is taken, ties broken by
    the fewest distinct resulting states, then the smallest largest child, then the
    widest range. Actions that keep a belief or an ancestor's states are never taken,
    so every path makes progress; when a branch gets stuck the next-best action is
    tried. Once the state is known (goal ``"edge"``) the remaining transfer is found
    by the optimal search, which is cheap for a single known state.

    ``max_nodes`` bounds the state sets its backtracking may generate (candidate
    actions counted), and the optimal searches it runs for a known state;
    ``max_seconds`` and ``max_memory_mb`` bound its time and memory, the exact search it
    runs when the heuristic fails included.

    Raises
    ------
    NoPlanExists
        When the heuristic finds no plan (the reason says whether an optimal planner
        does).
    SearchBudgetExceeded
        Its budget ran out before a plan was found.
    """
    started = time.perf_counter()
    problem = SearchProblem(
        model,
        sensorless=False,
        goal=goal,
        max_action_deg=max_action_deg,
        max_nodes=max_nodes,
        max_seconds=max_seconds,
        max_memory_mb=max_memory_mb,
        algorithm="greedy",
    )
    refuse_unrecognisable(problem)
    done: dict[int, Step] = {}
    # A failure can depend on the path (ancestors forbid some actions): key it by both.
    failed: set[tuple[int, frozenset[int]]] = set()
    budget = [GREEDY_MAX_EXPANSIONS]
    max_depth = 2 * len(model.states) + 4

    def rec(mask: int, ancestors: tuple[int, ...]) -> Step | None:
        if problem.terminal(mask):
            return problem.goal_step(mask)
        if mask in done:
            return done[mask]
        fkey = (mask, frozenset(ancestors))
        if fkey in failed:
            return None
        problem.check_deadline()
        budget[0] -= 1
        if budget[0] < 0:
            return None
        if problem.known(mask):
            sub = _transfer(problem, mask)
            if sub is not None:
                done[mask] = sub
            else:
                failed.add(fkey)
            return sub
        path = (*ancestors, mask)
        if len(path) > max_depth:
            return None  # a plan this deep is no use (and the model walk refuses it)
        cands = []
        for act in problem.actions(mask):
            ch = [c for _, c in problem.children(act.result)]
            if any(c & a == a for c in ch for a in path):
                continue  # no progress: a child holds every state of the belief or an ancestor
            key = (-len(ch), act.result.bit_count(), max(map(int.bit_count, ch)), -act.width_deg,
                   abs(act.action_deg))
            cands.append((key, act))
        problem.spend(1 + len(cands))
        cands.sort(key=lambda kv: kv[0])
        for _, act in cands:
            branches = []
            for r, c in problem.children(act.result):
                sub = rec(c, path)
                if sub is None:
                    break
                branches.append(Branch(r, sub, states=problem.labels(c)))
            else:
                out = problem.act_step(act, Node(tuple(branches)))
                done[mask] = out
                return out
        failed.add(fkey)
        return None

    branches = []
    for r, c in problem.children(problem.all_mask):
        sub = rec(c, ())
        if sub is None:
            try:
                plan_andor(
                    model, goal=goal, max_action_deg=max_action_deg, max_nodes=max_nodes,
                    max_seconds=problem.seconds_left(), max_memory_mb=max_memory_mb,
                )
            except NoPlanExists as exc:
                raise NoPlanExists(exc.reason) from None
            except SearchBudgetExceeded as exc:
                # whether a plan exists is unknown: not a NoPlanExists
                raise SearchBudgetExceeded(
                    "greedy: the heuristic found no plan and the exact search that would "
                    f"decide whether one exists stopped at its budget ({exc}); or raise "
                    "[planner] min_action_range_deg, or plan sensorless with --algorithm "
                    "backchain",
                    nodes=exc.nodes,
                    max_nodes=exc.max_nodes,
                    budget=exc.budget,
                ) from None
            raise NoPlanExists(
                "the greedy heuristic found no plan although one exists; use "
                "--algorithm andor or bottom-up"
                + (" (it gave up after its expansion budget)" if budget[0] < 0 else "")
            )
        branches.append(Branch(r, sub, states=problem.labels(c)))
    return finish_plan(problem, Node(tuple(branches)), algorithm="greedy", started=started)


def _transfer(problem: SearchProblem, mask: int) -> Step | None:
    """Optimal remaining plan from a belief whose state is known."""
    graph, value, solved = explore_layered(problem, [mask])
    if not solved or mask not in value:
        return None
    return worst_case_steps(problem, graph, value)(mask)
