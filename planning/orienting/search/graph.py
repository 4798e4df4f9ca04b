"""The AND/OR graph of a search problem and its worst-case labelling (§5.5.1, §5.5.3).

Shared by every exact planner and by the diagnosis of why no plan exists:

* :func:`expand_belief`: a belief's OR choices (action, children), with the actions that
  cannot improve the worst case dropped: those that keep a branch with every state of
  the belief, and (``prune``) those whose result contains another action's result
  (monotonicity: a subset of a belief is never harder);
* :func:`label_worst_case`: the optimal worst-case number of actions of every node the
  explored graph solves (Knuth's generalisation of Dijkstra to AND/OR graphs with
  max-cost links);
* :func:`explore_layered`: breadth-first expansion, labelling after each layer, that
  stops at the first layer that proves the optimum, and reports failure only when the
  reachable graph is exhausted: optimal and complete;
* :func:`worst_case_steps`: the plan steps of the labelled optimum;
* :func:`expand_to_depth`: every belief within a number of actions (for the expected
  cost, :mod:`planning.orienting.search.expected`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from planning.orienting.plan import Branch, Node, Step
from planning.orienting.search.problem import SearchAction, SearchProblem

__all__ = [
    "Edge",
    "expand_belief",
    "expand_to_depth",
    "explore_layered",
    "label_worst_case",
    "worst_case_steps",
]

#: One OR choice of a belief: the action and the beliefs of its AND link's children.
Edge = tuple[SearchAction, tuple[int, ...]]


def expand_belief(problem: SearchProblem, mask: int, *, prune: bool = True) -> list[Edge]:
    """OR choices of a belief; actions that can only return a superset of it are useless
    for a worst-case plan and dropped.

    With ``prune`` an action whose result contains another action's result is dropped
    too: every child of the smaller result lies inside a child of the larger one, so the
    larger is never better in the worst case (it may be in expectation, so the expected
    search passes ``prune=False``).
    """
    problem.spend(1)
    arrays = problem.action_arrays(mask) if prune else None
    if arrays is not None:
        # bit masks in uint64: prune on the arrays, make actions only for the survivors
        lo, hi, rs = arrays
        if rs.size > 1:
            # sub[a, b]: result a is inside result b (a != b: results are distinct)
            sub = (rs[:, None] & rs[None, :]) == rs[:, None]
            np.fill_diagonal(sub, False)
            keep = ~sub.any(axis=0)
            lo, hi, rs = lo[keep], hi[keep], rs[keep]
        acts = tuple(SearchAction(a, b, c, mask) for a, b, c in
                     zip(lo.tolist(), hi.tolist(), rs.tolist(), strict=True))
    else:
        acts = problem.actions(mask)
        if prune and len(acts) > 1:  # more than 63 states: masks are Python ints
            kept: list[SearchAction] = []
            for act in sorted(acts, key=lambda a: a.result.bit_count()):
                problem.check_deadline()  # quadratic in the number of actions
                r = act.result
                if not any(k.result & r == k.result for k in kept):
                    kept.append(act)
            acts = tuple(kept)
    out = []
    for act in acts:
        ch = tuple(c for _, c in problem.children(act.result))
        if any(c & mask == mask for c in ch):
            # some branch keeps every state (or more): the worst case cannot improve
            continue
        out.append((act, ch))
    problem.spend(sum(len(ch) for _, ch in out))
    return out


def label_worst_case(graph: dict[int, list[Edge]], problem: SearchProblem) -> dict[int, int]:
    """Optimal worst-case number of actions of every node the explored graph can solve.

    Knuth's generalised Dijkstra for AND/OR graphs with ``1 + max`` links: nodes are
    settled level by level; a link completes when its last child is settled.
    """
    value: dict[int, int] = {}
    parents: dict[int, list[tuple[int, int]]] = {}
    remaining: dict[tuple[int, int], int] = {}
    nodes: set[int] = set(graph)
    for p, edges in graph.items():
        for ei, (_, ch) in enumerate(edges):
            uniq = set(ch)
            remaining[(p, ei)] = len(uniq)
            for c in uniq:
                parents.setdefault(c, []).append((p, ei))
                nodes.add(c)
    level = [c for c in nodes if problem.terminal(c)]
    for c in level:
        value[c] = 0
    cost = 0
    while level:
        nxt: list[int] = []
        for c in level:
            for p, ei in parents.get(c, ()):
                k = remaining[(p, ei)] - 1
                remaining[(p, ei)] = k
                if k == 0 and p not in value:
                    value[p] = cost + 1
                    nxt.append(p)
        level = nxt
        cost += 1
    return value


def _best_edge(edges: list[Edge], value: dict[int, int]) -> Edge | None:
    best: Edge | None = None
    best_key: tuple[float, ...] = ()
    for act, ch in edges:
        if not all(c in value for c in ch):
            continue
        vals = [value[c] for c in ch]
        key = (1 + max(vals), sum(vals), -act.width_deg, abs(act.action_deg))
        if best is None or key < best_key:
            best, best_key = (act, ch), key
    return best


def worst_case_steps(
    problem: SearchProblem, graph: dict[int, list[Edge]], value: dict[int, int]
) -> Callable[[int], Step]:
    """The step of each labelled belief in the worst-case optimum (memoised): the solving
    link of least worst case, then least total, widest range, smallest rotation."""
    memo: dict[int, Step] = {}

    def step(mask: int) -> Step:
        got = memo.get(mask)
        if got is not None:
            return got
        if problem.terminal(mask):
            out: Step = problem.goal_step(mask)
        else:
            be = _best_edge(graph[mask], value)
            assert be is not None, "labelled node without a solving link"
            act = be[0]
            node = Node(
                tuple(
                    Branch(r, step(c), states=problem.labels(c))
                    for r, c in problem.children(act.result)
                )
            )
            out = problem.act_step(act, node)
        memo[mask] = out
        return out

    return step


def explore_layered(
    problem: SearchProblem,
    roots: Sequence[int],
    *,
    max_depth: int | None = None,
    prune: bool = True,
) -> tuple[dict[int, list[Edge]], dict[int, int], bool]:
    """Breadth-first AND/OR expansion with labelling after each layer (§5.5.1).

    Returns the explored graph, the node values and whether the roots are solved
    optimally. Stops at the first layer ``d`` at which every root is solved with a worst
    case of at most ``d + 1`` (then no shorter plan can exist: a plan of ``L`` actions
    only visits beliefs at breadth-first depth below ``L``), or when nothing is left to
    expand, or (``max_depth``) after that many layers.
    """
    graph: dict[int, list[Edge]] = {}
    seen = set(roots)
    layer = [r for r in dict.fromkeys(roots) if not problem.terminal(r)]
    depth = 0
    value: dict[int, int] = {r: 0 for r in roots if problem.terminal(r)}
    if not layer:
        return graph, value, True
    while True:
        nxt: list[int] = []
        for m in layer:
            edges = expand_belief(problem, m, prune=prune)
            graph[m] = edges
            for _, ch in edges:
                for c in ch:
                    if c not in seen:
                        seen.add(c)
                        if not problem.terminal(c):
                            nxt.append(c)
        value = label_worst_case(graph, problem)
        if all(r in value for r in roots):
            worst = max(value[r] for r in roots)
            if worst <= depth + 1 or not nxt:
                return graph, value, True
        if not nxt:
            return graph, value, False
        if max_depth is not None and depth + 1 >= max_depth:
            return graph, value, all(r in value for r in roots)
        layer = nxt
        depth += 1


def expand_to_depth(
    problem: SearchProblem, graph: dict[int, list[Edge]], value: dict[int, int], depth: int
) -> tuple[dict[int, list[Edge]], dict[int, int]]:
    """Expand every belief reachable within ``depth`` actions (for the expected search)."""
    frontier = [c for _, c in problem.children(problem.all_mask)]
    seen = set(frontier)
    for _ in range(depth):
        nxt = []
        for m in frontier:
            if problem.terminal(m):
                continue
            if m not in graph:
                graph[m] = expand_belief(problem, m, prune=False)
            for _, ch in graph[m]:
                for c in ch:
                    if c not in seen:
                        seen.add(c)
                        nxt.append(c)
        frontier = nxt
    return graph, label_worst_case(graph, problem)
