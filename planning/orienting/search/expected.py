"""The expected number of actions of a sensor-based plan (§5.5.1, expected cost).

With ``objective="expected"`` the exact planners
(:func:`~planning.orienting.search.andor.plan_andor`,
:func:`~planning.orienting.search.bottom_up.plan_bottom_up`) minimise the expected number
of actions: initial states weighted by their resting-range widths, parts equally likely; a
reading is uniform over a state's reading range; a nondeterministic action splits
equally over its outcomes. The search runs among plans at most
``expected_depth_slack`` actions longer than the worst-case optimum, over the graph
expanded to that depth without pruning (:func:`~planning.orienting.search.graph.expand_to_depth`),
and without actions that keep a branch with every state of the belief. The worst case of
that plan is reported too.
"""

from __future__ import annotations

import math

from planning.orienting.model import OrientingModel, mask_states
from planning.orienting.plan import Branch, Node, Step
from planning.orienting.search.graph import Edge
from planning.orienting.search.problem import SearchAction, SearchProblem

__all__ = ["min_expected_root"]

_INF = math.inf


Belief = tuple[tuple[int, float], ...]


def _initial_weights(model: OrientingModel) -> dict[int, float]:
    """Initial probability of each state: resting-range width, parts equally likely."""
    per_part: dict[int, float] = {}
    for st in model.states:
        w = st.resting_range_deg[1] - st.resting_range_deg[0]
        per_part[st.part_index] = per_part.get(st.part_index, 0.0) + w
    nparts = len(per_part)
    return {
        s: (st.resting_range_deg[1] - st.resting_range_deg[0])
        / per_part[st.part_index]
        / nparts
        for s, st in enumerate(model.states)
    }


def _reading_fraction(reading: tuple[int, int], interval: tuple[int, int] | None) -> float:
    if interval is None:
        return 1.0
    lo, hi = max(reading[0], interval[0]), min(reading[1], interval[1])
    return max(0, hi - lo + 1) / (reading[1] - reading[0] + 1)


def _split(
    problem: SearchProblem, weights: dict[int, float], result: int
) -> list[tuple[tuple[int, int] | None, int, float, dict[int, float]]]:
    """Children of a result with their probabilities and normalised beliefs."""
    out = []
    for r, c in problem.children(result):
        w = {
            t: weights.get(t, 0.0) * _reading_fraction(problem.model.states[t].reading, r)
            for t in mask_states(c)
        }
        total = sum(w.values())
        if total <= 0.0:
            out.append((r, c, 0.0, w))
            continue
        out.append((r, c, total, {t: x / total for t, x in w.items()}))
    return out


def _push(
    problem: SearchProblem, act: SearchAction, weights: dict[int, float]
) -> dict[int, float]:
    out: dict[int, float] = {}
    for s, om in problem.outcomes(act):
        w = weights.get(s, 0.0)
        if w == 0.0:
            continue
        ts = mask_states(om)
        for t in ts:
            out[t] = out.get(t, 0.0) + w / len(ts)
    return out


def _key(mask: int, weights: dict[int, float], budget: int) -> tuple[int, int, Belief]:
    return (mask, budget, tuple(sorted((s, round(w, 12)) for s, w in weights.items() if w)))


def min_expected_root(
    problem: SearchProblem, graph: dict[int, list[Edge]], value: dict[int, int], depth: int
) -> tuple[float, Node]:
    """Minimum expected actions among plans no deeper than ``depth``.

    Exact depth-limited search over (belief set, state weights), memoised, with
    branch-and-bound: an action is skipped as soon as its partial expectation (or the
    lower bound 1 + P(some child still needs an action)) reaches the best found.
    """
    memo: dict[tuple[int, int, Belief], tuple[float, int]] = {}
    order: dict[int, list[int]] = {}

    def ranked(mask: int) -> list[int]:
        got = order.get(mask)
        if got is None:
            edges = graph.get(mask, [])
            keyed = []
            for k, (act, ch) in enumerate(edges):
                vals = [value.get(c, _INF) for c in ch]
                keyed.append(((1 + max(vals), sum(vals), -act.width_deg), k))
            got = [k for _, k in sorted(keyed)]
            order[mask] = got
        return got

    def solve(mask: int, weights: dict[int, float], budget: int) -> float:
        if problem.terminal(mask):
            return 0.0
        key = _key(mask, weights, budget)
        got = memo.get(key)
        if got is not None:
            return got[0]
        edges = graph.get(mask, [])
        best, best_k = _INF, -1
        for k in ranked(mask):
            act, ch = edges[k]
            if budget < 1 or not all(value.get(c, _INF) <= budget - 1 for c in ch):
                continue
            kids = _split(problem, _push(problem, act, weights), act.result)
            lb = 1.0 + sum(p for _, c, p, _ in kids if not problem.terminal(c))
            if lb >= best - 1e-12:
                continue
            total = 1.0
            for _, c, p, w in kids:
                if p > 0.0:
                    total += p * solve(c, w, budget - 1)
                if total >= best - 1e-12:
                    break
            if total < best - 1e-12:
                best, best_k = total, k
        assert best_k >= 0, "feasible belief without a feasible action"
        memo[key] = (best, best_k)
        return best

    def build(mask: int, weights: dict[int, float], budget: int) -> Step:
        if problem.terminal(mask):
            return problem.goal_step(mask)
        solve(mask, weights, budget)
        _, k = memo[_key(mask, weights, budget)]
        act, _ = graph[mask][k]
        kids = _split(problem, _push(problem, act, weights), act.result)
        node = Node(
            tuple(
                Branch(r, build(c, w, budget - 1), states=problem.labels(c))
                for r, c, _, w in kids
            )
        )
        return problem.act_step(act, node)

    w0 = _initial_weights(problem.model)
    total = 0.0
    branches = []
    for r, c, p, w in _split(problem, w0, problem.all_mask):
        total += p * solve(c, w, depth)
        branches.append(Branch(r, build(c, w, depth), states=problem.labels(c)))
    return total, Node(tuple(branches))
