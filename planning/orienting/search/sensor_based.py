"""Sensor-based orienting planners over an :class:`~planning.orienting.model.OrientingModel` (§5.5).

The orienting problem is an AND/OR graph (§5.5.1). An OR node is a *belief*: the set of
stable states the part may be in after the actions so far and the readings seen. Its
OR choices are the representative actions of its overlap ranges (§5.2.5); an action
leads to an AND link over the children, one per distinct *information set* the curtain
can then report. Sets are Python ``int`` bit masks (bit ``s`` = state ``s``).

Usable actions (the contract every planner here and the tests' brute force share):
a range of rotations at least ``min_action_range_deg`` wide, inside
``(-max_action_deg, max_action_deg)``; either one overlap range (deterministic), or,
where overlap ranges are narrower than the minimum, the shortest run of consecutive
overlaps that is wide enough, whose result is the union of theirs (a nondeterministic
action, exactly as in ch. 6). The plan's action is the middle of the range, so it
tolerates an error of half the minimum width; the thesis's rule (only overlaps at least
the minimum wide) is the special case, and a plan is never worse for the extra choice
(it is what lets backchaining's intervals, §5.4.2, be searched too).

Readings. After an action the part is in one of the states of ``R``; each state can
produce any reading of its inclusive range. The reading axis is cut into the maximal
intervals on which the set of consistent states ``{s in R : reading in range(s)}`` is
constant; each interval is one branch and its consistent set one child. The intervals
are disjoint and cover every reading a state of ``R`` can produce (readings in gaps are
faults, see :mod:`planning.orienting.plan`). This is finer than the thesis's grouping into chains
of overlapping ranges (§5.5.1) and never worse: with sensor noise a reading in the
middle of a chain still excludes the states at its far end.

Nondeterministic actions (shape uncertainty, ch. 6) need nothing special: an action's
result is the union of its outcome sets, and a child may be larger than its parent.

Planners (each returns a :class:`~planning.orienting.plan.Plan`; ``goal`` is ``"any"`` or
``"edge"``, see :class:`SearchProblem`):

* :func:`plan_andor`: breadth-first AND/OR search, expanding layer by layer and labelling
  solved nodes with their optimal worst-case cost (Knuth's generalisation of Dijkstra to
  AND/OR graphs with max-cost links). It stops at the first layer that proves the
  optimum and reports failure only when the reachable graph is exhausted: optimal and
  complete (§5.5.3).
* :func:`plan_bottom_up`: the bottom-to-top algorithm (§5.5.5): the best action of
  *every* subset of every indistinguishable component, smallest first. Optimal and
  complete; exponential in the component size by design (it refuses components of more
  than :data:`BOTTOM_UP_MAX_COMPONENT` states).
* :func:`plan_greedy`: the greedy heuristic of §5.5.4 (maximise the number of
  information sets, then minimise the number of distinct states), polynomial per node
  in practice; it backtracks to its next choice when a branch gets stuck (up to
  :data:`GREEDY_MAX_EXPANSIONS` beliefs), and when it still fails it says whether an
  optimal planner finds a plan.

For the worst case, actions that keep a branch with every state of the belief, and
actions whose result contains another action's result, are never better and are
dropped before the search (monotonicity: a subset of a belief is never harder).

With ``objective="expected"`` :func:`plan_andor` and :func:`plan_bottom_up` minimise the
expected number of actions (initial states weighted by their resting-range widths,
parts equally likely; a reading is uniform over a state's reading range; a
nondeterministic action splits equally over its outcomes), among plans at most
``expected_depth_slack`` actions longer than the worst-case optimum (and without
actions that keep a branch with every state of the belief). The worst case of that
plan is reported too.
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planning.errors import (
    InvalidParameters,
    NoPlanExists,
    NotRecognizable,
    PlanningError,
    SearchBudgetExceeded,
)
from planning.orienting.model import ACTION_MAX_DEG, ActionRangeTable, OrientingModel, mask_states
from planning.orienting.plan import Act, Branch, Goal, Node, Plan, Step
from planning.orienting.simulate import evaluate_on_model

__all__ = [
    "DEFAULT_MAX_NODES",
    "GOALS",
    "GREEDY_MAX_EXPANSIONS",
    "OBJECTIVES",
    "SearchAction",
    "SearchProblem",
    "diagnose",
    "finish_plan",
    "plan_andor",
    "plan_bottom_up",
    "plan_greedy",
]

_log = logging.getLogger(__name__)

GOALS = ("any", "edge")
OBJECTIVES = ("worst", "expected")
#: Default search budget of the exact planners (andor, bottom-up, bfs, and greedy's
#: backtracking): the number of state sets a search may generate, every expanded belief
#: and every child of every link counted (duplicates included, so the count follows
#: both time and memory: a few hundred bytes each, about 100 MB and a few seconds at
#: the default). Beyond it :class:`~planning.errors.SearchBudgetExceeded` is raised.
#: The bottom-to-top planner needs 2**k state sets for a k-state component.
DEFAULT_MAX_NODES = 300_000
#: The greedy planner gives up after expanding this many beliefs (backtracking).
GREEDY_MAX_EXPANSIONS = 20_000

_INF = math.inf



def _popcount(mask: int) -> int:
    return mask.bit_count()


def _range_or(values: NDArray[Any], first: NDArray[np.int64],
              last: NDArray[np.int64]) -> NDArray[Any]:
    """``values[first[p]] | ... | values[last[p]]`` for every p (first <= last).

    Overlapping windows of any length, so no ``reduceat``: a sparse table of ORs over
    runs of 2^j values answers each window with two lookups (uint64 masks); masks of
    more than 63 states (Python ints) go window by window.
    """
    out = values[first].copy()
    span = last - first + 1
    if values.dtype != np.dtype(np.uint64):
        for p in np.flatnonzero(span > 1).tolist():
            out[p] = np.bitwise_or.reduce(values[first[p] : last[p] + 1])
        return out
    top = int(span.max()) if span.size else 1
    if top == 1:
        return out
    kmax = top.bit_length() - 1
    table = np.zeros((kmax + 1, values.size), dtype=values.dtype)
    table[0] = values  # table[j, i] = values[i] | ... | values[i + 2^j - 1]
    for j in range(1, kmax + 1):
        half = 1 << (j - 1)
        table[j, : values.size - 2 * half + 1] = (
            table[j - 1, : values.size - 2 * half + 1] | table[j - 1, half : values.size - half + 1]
        )
    k = np.frexp(span.astype(np.float64))[1] - 1  # floor(log2(span)), exact for ints
    res: NDArray[Any] = table[k, first] | table[k, last - (1 << k) + 1]
    return res


@dataclass(frozen=True, slots=True)
class SearchAction:
    """One representative action of a belief: a usable range of rotations and its result.

    The range ``(lo_deg, hi_deg)`` is at least ``min_action_range_deg`` wide and is either
    one overlap range (§5.2.5) or the union of consecutive overlap ranges that are each
    narrower (then the action is nondeterministic: each state may end in any of the
    outcomes of the overlaps it spans, and ``result`` is the union of all of them). The
    representative action is the middle of the range, so it tolerates an error of half
    its width. ``belief`` is the mask of states the action is applied to.
    """

    lo_deg: float
    hi_deg: float
    result: int
    belief: int

    @property
    def action_deg(self) -> float:
        return 0.5 * (self.lo_deg + self.hi_deg)

    @property
    def width_deg(self) -> float:
        return self.hi_deg - self.lo_deg


@dataclass(slots=True)
class SearchProblem:
    """The AND/OR search space of an orienting model (shared by every planner).

    Parameters
    ----------
    model : OrientingModel
    sensorless : bool
        Ignore the curtain: every action has one child, its whole result.
    goal : {"any", "edge"}
        ``"any"``: a belief is solved when all its states belong to one part and one
        symmetry class (orientation known up to symmetry, §5.5.2). ``"edge"``: when all
        its states are the part's ``goal_edge`` or edges congruent to it.
    min_width_deg : float, optional
        Narrowest usable overlap range; default ``model.min_action_range_deg``.
    max_action_deg : float, optional
        Largest rotation the station's fence executes (``[fence].max_action_deg``):
        actions stay inside (-max, max).
    max_nodes : int, optional
        Search budget in state sets (see :data:`DEFAULT_MAX_NODES`), shared by every
        search run on this problem; :meth:`spend` raises beyond it.
    algorithm : str, optional
        Name of the planner, for the budget's error message.

    Raises
    ------
    InvalidParameters
        Unknown goal, or ``goal="edge"`` with a part that has no ``goal_edge``.
    NoPlanExists
        ``goal="edge"`` and a goal edge on which the part cannot rest.
    """

    model: OrientingModel
    sensorless: bool
    goal: str = "any"
    min_width_deg: float | None = None
    max_action_deg: float = ACTION_MAX_DEG
    max_nodes: int = DEFAULT_MAX_NODES
    algorithm: str = "search"
    spent: list[int] = field(default_factory=lambda: [0])
    terminal_of: list[int] = field(default_factory=list)
    goal_state: dict[int, int] = field(default_factory=dict)
    _actions: dict[int, tuple[SearchAction, ...]] = field(default_factory=dict)
    _children: dict[int, tuple[tuple[tuple[int, int] | None, int], ...]] = field(
        default_factory=dict
    )
    _fs_mask: dict[frozenset[int], int] = field(default_factory=dict)
    _his: list[NDArray[np.float64]] = field(default_factory=list)
    _outs: list[NDArray[Any]] = field(default_factory=list)
    _dtype: np.dtype[Any] = field(default_factory=lambda: np.dtype(np.uint64))
    _labels: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.goal not in GOALS:
            raise InvalidParameters(f"goal: expected one of {list(GOALS)}, got {self.goal!r}")
        if self.min_width_deg is None:
            self.min_width_deg = self.model.min_action_range_deg
        if not 0.0 < self.max_action_deg <= ACTION_MAX_DEG:
            raise InvalidParameters(
                f"max_action_deg: expected in (0, {ACTION_MAX_DEG:g}], got {self.max_action_deg}"
            )
        if isinstance(self.max_nodes, bool) or not isinstance(self.max_nodes, int) or (
            self.max_nodes < 1
        ):
            raise InvalidParameters(f"max_nodes: expected an int >= 1, got {self.max_nodes!r}")
        m = self.model
        n = len(m.states)
        if n == 0:
            raise NoPlanExists("the model has no stable states")
        classes: dict[tuple[int, int], int] = {}
        for s, st in enumerate(m.states):
            key = (st.part_index, st.symmetry_class)
            classes[key] = classes.get(key, 0) | (1 << s)
        self.terminal_of = [0] * n
        if self.goal == "any":
            for s, st in enumerate(m.states):
                self.terminal_of[s] = classes[(st.part_index, st.symmetry_class)]
            return
        for p, part in enumerate(m.parts):
            if part.goal_edge is None:
                raise InvalidParameters(
                    f"goal 'edge': part {part.name!r} has no goal_edge; set [part] goal_edge "
                    "in its part file or plan with goal 'any'"
                )
            mine = [s for s, st in enumerate(m.states) if st.part_index == p]
            hit = [s for s in mine if _same_edge(part, m.states[s].edge, part.goal_edge)]
            if not hit:
                stable = ", ".join(f"[{m.states[s].edge[0]}, {m.states[s].edge[1]}]" for s in mine)
                raise NoPlanExists(
                    f"goal edge [{part.goal_edge[0]}, {part.goal_edge[1]}] of part "
                    f"{part.name!r} is not a stable edge (the part never rests on it); "
                    f"its stable edges are {stable}"
                )
            g = hit[0]
            self.goal_state[p] = g
            cls = classes[(p, m.states[g].symmetry_class)]
            for s in mask_states(cls):
                self.terminal_of[s] = cls

    # -- the search budget -----------------------------------------------------------

    def spend(self, k: int) -> None:
        """Count ``k`` more generated state sets; raise once the budget is exceeded.

        Raises
        ------
        SearchBudgetExceeded
            With what to try instead.
        """
        done = self.spent[0] + k
        self.spent[0] = done
        if done > self.max_nodes:
            assert self.min_width_deg is not None
            alt = "backchain" if self.sensorless else "greedy"
            raise SearchBudgetExceeded(
                f"{self.algorithm}: the exact search over sets of the "
                f"{len(self.model.states)} stable states generated {done} state sets "
                f"(budget max_nodes={self.max_nodes}) without proving the optimum or that "
                f"no plan exists; try --algorithm {alt}, or raise [planner] "
                f"min_action_range_deg (now {self.min_width_deg:g} deg) so fewer, wider "
                "actions remain",
                nodes=done,
                max_nodes=self.max_nodes,
            )

    # -- basic queries -------------------------------------------------------------

    @property
    def all_mask(self) -> int:
        return (1 << len(self.model.states)) - 1

    def terminal(self, mask: int) -> bool:
        """True when a belief needs no more actions."""
        if mask == 0:
            return True
        low = (mask & -mask).bit_length() - 1
        t = self.terminal_of[low]
        return t != 0 and mask & ~t == 0

    def known(self, mask: int) -> bool:
        """True when the part and its orientation (up to symmetry) are determined."""
        st = self.model.states
        items = mask_states(mask)
        first = st[items[0]]
        return all(
            st[s].part_index == first.part_index and st[s].symmetry_class == first.symmetry_class
            for s in items
        )

    def mask_of(self, fs: frozenset[int]) -> int:
        got = self._fs_mask.get(fs)
        if got is None:
            got = 0
            for s in fs:
                got |= 1 << s
            self._fs_mask[fs] = got
        return got

    def _tables(self) -> None:
        """Per state: the action ranges' upper ends and outcome masks as arrays."""
        n = len(self.model.states)
        self._dtype = np.dtype(np.uint64) if n <= 63 else np.dtype(object)
        self._his = []
        self._outs = []
        ar = self.model.action_ranges
        if isinstance(ar, ActionRangeTable):  # arrays already: no ActionRange objects
            one = np.ones(1, dtype=self._dtype)
            for s in range(n):
                self._his.append(ar.his(s))
                o = ar.outcome_states(s)
                if n <= 63:
                    self._outs.append(np.left_shift(one, o.astype(np.uint64)))
                else:
                    self._outs.append(np.array([1 << t for t in o.tolist()], dtype=object))
            return
        for rs in ar:
            self._his.append(np.array([r.hi_deg for r in rs], dtype=np.float64))
            masks = [self.mask_of(r.outcome) for r in rs]
            self._outs.append(
                np.array(masks, dtype=np.uint64) if n <= 63 else np.array(masks, dtype=object)
            )

    def actions(self, mask: int) -> tuple[SearchAction, ...]:
        """Representative actions of a belief, one per distinct result (the widest range).

        The overlap ranges of the belief's states are computed on arrays (every state's
        range ends merged, each state's outcome looked up per overlap, outcomes OR-ed as
        bit masks). Usable actions are the overlaps at least ``min_width_deg`` wide and,
        between narrower overlaps, the shortest runs of consecutive overlaps that are
        that wide together (nondeterministic, see :class:`SearchAction`). Actions whose
        result is the same set have the same children, so only the widest range of each
        is kept; ties go to the smaller rotation.
        """
        got = self._actions.get(mask)
        if got is not None:
            return got
        arrays = self.action_arrays(mask)
        if arrays is not None:
            lo, hi, r = arrays
            got = tuple(SearchAction(a, b, c, mask) for a, b, c in
                        zip(lo.tolist(), hi.tolist(), r.tolist(), strict=True))
            self._actions[mask] = got
            return got
        # more than 63 states: Python-int masks, the widest window per result by hand
        lo, hi, r = self._windows(mask)
        best: dict[int, SearchAction] = {}
        for t in range(lo.size):
            act = SearchAction(float(lo[t]), float(hi[t]), int(r[t]), mask)
            old = best.get(act.result)
            if old is None or (act.width_deg, -abs(act.action_deg)) > (
                old.width_deg,
                -abs(old.action_deg),
            ):
                best[act.result] = act
        got = tuple(sorted(best.values(), key=lambda a: a.lo_deg))
        self._actions[mask] = got
        return got

    def action_arrays(
        self, mask: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.uint64]] | None:
        """:meth:`actions` as arrays ``(lo_deg, hi_deg, result)``, ascending ``lo_deg``,
        for models of at most 63 states (bit masks fit a uint64); None for larger ones."""
        if not self._his:
            self._tables()
        if self._dtype != np.dtype(np.uint64):
            return None
        lo, hi, r = self._windows(mask)
        # the widest window of each distinct result, ties to the smaller rotation
        order = np.lexsort((np.abs(lo + hi), lo - hi, r))
        rs = r[order]
        first = order[np.concatenate(([True], rs[1:] != rs[:-1]))]
        first.sort()
        return lo[first], hi[first], r[first]

    def _windows(self, mask: int) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                            NDArray[Any]]:
        """Every usable window of a belief: ``(lo_deg, hi_deg, result mask)`` arrays."""
        if not self._his:
            self._tables()
        states = mask_states(mask)
        assert self.min_width_deg is not None
        width = self.min_width_deg
        his = np.unique(np.concatenate([self._his[s] for s in states]))
        los = np.concatenate(([-ACTION_MAX_DEG], his[:-1]))
        lim = self.max_action_deg
        if lim < ACTION_MAX_DEG:  # the fence's own limit: clip the ranges to it
            los, his = np.maximum(los, -lim), np.minimum(his, lim)
        keep = his > los
        his, los = his[keep], los[keep]
        mids = 0.5 * (los + his)
        res = np.zeros(his.size, dtype=self._dtype)
        for s in states:
            res |= self._outs[s][np.searchsorted(self._his[s], mids, side="left")]
        m = his.size
        # first overlap k >= i such that overlaps i..k are together wide enough
        j = np.maximum(np.searchsorted(his, los + width - 1e-9, side="left"), np.arange(m))
        minimal = (j < m) & np.concatenate((j[1:] > j[:-1], [True]))
        idx = np.flatnonzero(minimal)
        kk = j[idx]
        return los[idx], his[kk], _range_or(res, idx, kk)

    def outcomes(self, act: SearchAction) -> tuple[tuple[int, int], ...]:
        """``((state, outcome mask), ...)`` of each state of the action's belief."""
        out = []
        if self.model.deterministic and isinstance(self.model.action_ranges, ActionRangeTable):
            if not self._his:
                self._tables()
            for s in mask_states(act.belief):
                h, o = self._his[s], self.model.action_ranges.outcome_states(s)
                a = int(np.searchsorted(h, act.lo_deg, side="right"))
                b = int(np.searchsorted(h, act.hi_deg, side="left"))
                om = 0
                for t in o[a : b + 1].tolist():
                    om |= 1 << t
                out.append((s, om))
            return tuple(out)
        for s in mask_states(act.belief):
            om = 0
            for r in self.model.action_ranges[s]:
                if r.hi_deg > act.lo_deg and r.lo_deg < act.hi_deg:
                    om |= self.mask_of(r.outcome)
            out.append((s, om))
        return tuple(out)

    def children(self, result: int) -> tuple[tuple[tuple[int, int] | None, int], ...]:
        """The branches after a catch: ``((reading interval or None, belief), ...)``."""
        got = self._children.get(result)
        if got is not None:
            return got
        if self.sensorless:
            got = ((None, result),)
        else:
            got = _partition_by_reading(
                [(s, self.model.states[s].reading) for s in mask_states(result)]
            )
        self._children[result] = got
        return got

    # -- explanations ----------------------------------------------------------------

    def label(self, s: int) -> str:
        if not self._labels:
            self._labels = [self._make_label(t) for t in range(len(self.model.states))]
        return self._labels[s]

    def _make_label(self, s: int) -> str:
        st = self.model.states[s]
        prefix = f"{st.part} " if len(self.model.parts) > 1 else ""
        return f"{prefix}({st.edge[0]},{st.edge[1]})@{st.theta_deg:.1f}"

    def labels(self, mask: int) -> tuple[str, ...]:
        return tuple(self.label(s) for s in mask_states(mask))

    def goal_step(self, mask: int) -> Goal:
        """The goal step of a solved belief (its goal edge, or its first state)."""
        items = mask_states(mask)
        rep = items[0]
        if self.goal == "edge":
            p = self.model.states[rep].part_index
            rep = self.goal_state.get(p, rep)
        st = self.model.states[rep]
        return Goal(st.part, st.edge, st.theta_deg, states=self.labels(mask))

    def act_step(self, act: SearchAction, nxt: Node) -> Act:
        moves = tuple(
            f"{self.label(s)} -> {' | '.join(self.label(t) for t in mask_states(om))}"
            for s, om in self.outcomes(act)
        )
        return Act(act.action_deg, nxt, range_deg=(act.lo_deg, act.hi_deg), transitions=moves)


def _same_edge(part: object, edge: tuple[int, int], goal: tuple[int, int]) -> bool:
    if edge == goal:
        return True
    v = getattr(part, "vertices", None)
    if v is None:
        return False
    return bool(
        tuple(v[edge[0]]) == tuple(v[goal[0]]) and tuple(v[edge[1]]) == tuple(v[goal[1]])
    )


def _partition_by_reading(
    items: Sequence[tuple[int, tuple[int, int]]],
) -> tuple[tuple[tuple[int, int] | None, int], ...]:
    """Cut the reading axis into maximal intervals with a constant consistent set."""
    cuts = sorted({r[0] for _, r in items} | {r[1] + 1 for _, r in items})
    out: list[tuple[tuple[int, int], int]] = []
    for a, b in itertools.pairwise(cuts):
        m = 0
        for s, (lo, hi) in items:
            if lo <= a <= hi:
                m |= 1 << s
        if m == 0:
            continue  # a gap no state can produce: a fault reading
        if out and out[-1][1] == m and out[-1][0][1] == a - 1:
            out[-1] = ((out[-1][0][0], b - 1), m)
        else:
            out.append(((a, b - 1), m))
    return tuple(out)


# ------------------------------------------------------------------------------------
# the AND/OR graph and its labelling

Edge = tuple[SearchAction, tuple[int, ...]]


def _expand(problem: SearchProblem, mask: int, *, prune: bool = True) -> list[Edge]:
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


def _label(graph: dict[int, list[Edge]], problem: SearchProblem) -> dict[int, int]:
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


def _build_worst(
    problem: SearchProblem, graph: dict[int, list[Edge]], value: dict[int, int]
) -> Callable[[int], Step]:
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


def _explore_layered(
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
            edges = _expand(problem, m, prune=prune)
            graph[m] = edges
            for _, ch in edges:
                for c in ch:
                    if c not in seen:
                        seen.add(c)
                        if not problem.terminal(c):
                            nxt.append(c)
        value = _label(graph, problem)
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


# ------------------------------------------------------------------------------------
# expected number of actions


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


def _plan_expected(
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


# ------------------------------------------------------------------------------------
# planners


def _period(model: OrientingModel) -> float | None:
    periods = [p for p in model.symmetry_period_deg if p is not None and p < 360.0]
    return min(periods) if periods else None


def _part_field(model: OrientingModel) -> str | tuple[str, ...]:
    names = tuple(p.name for p in model.parts)
    return names[0] if len(names) == 1 else names


def finish_plan(
    problem: SearchProblem, root: Node, *, algorithm: str, started: float
) -> Plan:
    """Wrap a root node into a :class:`Plan`: evaluate it on the model, time it."""
    provisional = Plan(
        part=_part_field(problem.model),
        mode="sensorless" if problem.sensorless else "sensor",
        algorithm=algorithm,
        worst_case_actions=0,
        expected_actions=0.0,
        planning_ms=0.0,
        root=root,
        symmetry_period_deg=_period(problem.model),
    )
    ev = evaluate_on_model(provisional, problem.model, sensorless=problem.sensorless)
    if not ev.ok:  # a planner bug: never hand out a plan the model says fails
        raise PlanningError(
            f"internal error: planner {algorithm} produced a plan that fails on the model "
            f"({ev.problem}); please report it with the part files"
        )
    elapsed_ms = (time.perf_counter() - started) * 1e3
    return Plan(
        part=provisional.part,
        mode=provisional.mode,
        algorithm=algorithm,
        worst_case_actions=ev.worst_case_actions,
        expected_actions=round(ev.expected_actions, 9),
        planning_ms=round(elapsed_ms, 3),
        root=root,
        symmetry_period_deg=provisional.symmetry_period_deg,
    )


def _check_objective(objective: str) -> None:
    if objective not in OBJECTIVES:
        raise InvalidParameters(
            f"objective: expected one of {list(OBJECTIVES)}, got {objective!r}"
        )


def _optimal(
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
        graph, value, _ = _explore_layered(problem, roots, max_depth=depth + 1, prune=False)
        graph, value = _deepen(problem, graph, value, depth)
        _, root = _plan_expected(problem, graph, value, depth)
    else:
        step = _build_worst(problem, graph, value)
        root = Node(
            tuple(
                Branch(r, step(c), states=problem.labels(c))
                for r, c in problem.children(problem.all_mask)
            )
        )
    return finish_plan(problem, root, algorithm=algorithm, started=started)


def _deepen(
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
                graph[m] = _expand(problem, m, prune=False)
            for _, ch in graph[m]:
                for c in ch:
                    if c not in seen:
                        seen.add(c)
                        nxt.append(c)
        frontier = nxt
    return graph, _label(graph, problem)


def plan_andor(
    model: OrientingModel,
    *,
    goal: str = "any",
    objective: str = "worst",
    sensorless: bool = False,
    expected_depth_slack: int = 1,
    max_action_deg: float = ACTION_MAX_DEG,
    max_nodes: int = DEFAULT_MAX_NODES,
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

    Raises
    ------
    NoPlanExists, NotRecognizable
        With a reason a person can act on (see :func:`diagnose`).
    SearchBudgetExceeded
        The search generated more than ``max_nodes`` state sets (no verdict).
    """
    started = time.perf_counter()
    _check_objective(objective)
    problem = SearchProblem(
        model,
        sensorless=sensorless,
        goal=goal,
        max_action_deg=max_action_deg,
        max_nodes=max_nodes,
        algorithm="bfs" if sensorless else "andor",
    )
    _refuse_unrecognisable(problem)
    roots = [c for _, c in problem.children(problem.all_mask)]
    graph, value, solved = _explore_layered(problem, roots)
    return _optimal(
        problem,
        graph,
        value,
        solved,
        algorithm="bfs" if sensorless else "andor",
        objective=objective,
        expected_depth_slack=expected_depth_slack,
        started=started,
    )


def _components(problem: SearchProblem) -> list[list[int]]:
    """States chained by overlapping reading ranges (§5.3); one component if sensorless."""
    n = len(problem.model.states)
    if problem.sensorless:
        return [list(range(n))]
    order = sorted(range(n), key=lambda s: problem.model.states[s].reading)
    comps: list[list[int]] = []
    top = -1
    for s in order:
        lo, hi = problem.model.states[s].reading
        if comps and lo <= top:
            comps[-1].append(s)
            top = max(top, hi)
        else:
            comps.append([s])
            top = hi
    return comps


def plan_bottom_up(
    model: OrientingModel,
    *,
    goal: str = "any",
    objective: str = "worst",
    sensorless: bool = False,
    expected_depth_slack: int = 1,
    max_action_deg: float = ACTION_MAX_DEG,
    max_nodes: int = DEFAULT_MAX_NODES,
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
        The subsets (or the links between them) exceed ``max_nodes`` state sets.
    NoPlanExists, NotRecognizable
    """
    started = time.perf_counter()
    _check_objective(objective)
    problem = SearchProblem(
        model,
        sensorless=sensorless,
        goal=goal,
        max_action_deg=max_action_deg,
        max_nodes=max_nodes,
        algorithm="bottom-up",
    )
    _refuse_unrecognisable(problem)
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
        for m in sorted(subsets[1:], key=_popcount):
            if not problem.terminal(m):
                graph[m] = _expand(problem, m)
    value = _label(graph, problem)
    roots = [c for _, c in problem.children(problem.all_mask)]
    solved = all(r in value for r in roots)
    return _optimal(
        problem,
        graph,
        value,
        solved,
        algorithm="bottom-up",
        objective=objective,
        expected_depth_slack=expected_depth_slack,
        started=started,
    )


def plan_greedy(
    model: OrientingModel,
    *,
    goal: str = "any",
    max_action_deg: float = ACTION_MAX_DEG,
    max_nodes: int = DEFAULT_MAX_NODES,
) -> Plan:
    """A sensor-based plan by the greedy heuristic of §5.5.4 (not always the shortest).

    At each belief the action with the most information sets is taken, ties broken by
    the fewest distinct resulting states, then the smallest largest child, then the
    widest range. Actions that keep a belief or an ancestor's states are never taken,
    so every path makes progress; when a branch gets stuck the next-best action is
    tried. Once the state is known (goal ``"edge"``) the remaining transfer is found
    by the optimal search, which is cheap for a single known state.

    ``max_nodes`` bounds the state sets its backtracking may generate (candidate
    actions counted), and the optimal searches it runs for a known state.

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
        algorithm="greedy",
    )
    _refuse_unrecognisable(problem)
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
            key = (-len(ch), _popcount(act.result), max(map(_popcount, ch)), -act.width_deg,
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
                    model, goal=goal, max_action_deg=max_action_deg, max_nodes=max_nodes
                )
            except NoPlanExists as exc:
                raise NoPlanExists(exc.reason) from None
            except SearchBudgetExceeded as exc:
                # whether a plan exists is unknown: not a NoPlanExists
                raise SearchBudgetExceeded(
                    "greedy: the heuristic found no plan and the exact search that would "
                    f"decide whether one exists stopped at its budget of {exc.max_nodes} "
                    "state sets; raise "
                    "[planner] min_action_range_deg, or plan sensorless with --algorithm "
                    "backchain",
                    nodes=exc.nodes,
                    max_nodes=exc.max_nodes,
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
    graph, value, solved = _explore_layered(problem, [mask])
    if not solved or mask not in value:
        return None
    return _build_worst(problem, graph, value)(mask)


# ------------------------------------------------------------------------------------
# why there is no plan


def _refuse_unrecognisable(problem: SearchProblem) -> None:
    m = problem.model
    if len(m.parts) < 2:
        return
    names = ", ".join(p.name for p in m.parts)
    if problem.sensorless:
        raise NotRecognizable(
            f"a sensorless plan cannot tell parts apart ({names}); plan with the curtain"
        )
    # Lemma 5.7 / Theorem 5.8 on the model itself (the same tests as
    # planning.orienting.build.check_recognizable, which reads the parts' mechanics instead; on a
    # model built by build_model the two agree, and this one also serves hand-made models).
    for a in range(len(m.parts)):
        for b in range(a + 1, len(m.parts)):
            if _same_push_diameter(m, a, b):
                raise NotRecognizable(
                    f"parts {m.parts[a].name!r} and {m.parts[b].name!r} have the same "
                    "push-diameter function and cannot be recognised (Lemma 5.7)"
                )
    readings = {st.reading for st in m.states}
    if len(readings) == 1:
        raise NotRecognizable(
            f"every stable state of {names} gives the same curtain reading "
            f"{next(iter(readings))}: the parts cannot be recognised (Theorem 5.8 needs more "
            "than one distinct diameter)"
        )


def _same_push_diameter(m: OrientingModel, a: int, b: int) -> bool:
    sa = sorted((st for st in m.states if st.part_index == a), key=lambda s: s.theta_deg)
    sb = sorted((st for st in m.states if st.part_index == b), key=lambda s: s.theta_deg)
    if len(sa) != len(sb):
        return False
    n = len(sa)
    tol = 1e-6

    def ang(x: float) -> float:
        return (x + 180.0) % 360.0 - 180.0

    for k in range(n):
        shift = sb[k].theta_deg - sa[0].theta_deg
        ok = True
        for i in range(n):
            x, y = sa[i], sb[(i + k) % n]
            if (
                abs(ang(y.theta_deg - x.theta_deg - shift)) > tol
                or abs(ang(y.resting_range_deg[0] - x.resting_range_deg[0] - shift)) > tol
                or abs(ang(y.resting_range_deg[1] - x.resting_range_deg[1] - shift)) > tol
                or x.reading != y.reading
            ):
                ok = False
                break
        if ok:
            return True
    return False


def _solvable(problem: SearchProblem, mask: int) -> bool:
    _, value, solved = _explore_layered(problem, [mask])
    return solved and mask in value


def _pair_text(problem: SearchProblem, s: int, t: int) -> str:
    a, b = problem.model.states[s], problem.model.states[t]
    if a.part_index == b.part_index:
        return (
            f"edges ({a.edge[0]},{a.edge[1]}) and ({b.edge[0]},{b.edge[1]})"
            + (f" of part {a.part!r}" if len(problem.model.parts) > 1 else "")
        )
    return (
        f"edge ({a.edge[0]},{a.edge[1]}) of part {a.part!r} and edge "
        f"({b.edge[0]},{b.edge[1]}) of part {b.part!r}"
    )


def diagnose(problem: SearchProblem) -> str:
    """One actionable line saying why no plan exists for ``problem``.

    Looks for the smallest obstruction: a state that cannot reach the goal edge, or a
    pair of states no plan can tell apart, and whether narrower action ranges (a smaller
    ``min_action_range_deg``) would help.
    """
    width = problem.min_width_deg
    assert width is not None
    # The diagnosis gets a budget of its own (the search that failed may have used all
    # of the problem's); when it runs out, the reason is the general one.
    problem.spent[0] = 0
    try:
        return _diagnose(problem)
    except SearchBudgetExceeded:
        states = ", ".join(problem.labels(problem.all_mask))
        return f"no plan with action ranges of at least {width:g} deg orients the states {states}"


def _diagnose(problem: SearchProblem) -> str:
    m = problem.model
    width = problem.min_width_deg
    assert width is not None
    loose = SearchProblem(
        m,
        sensorless=problem.sensorless,
        goal=problem.goal,
        min_width_deg=1e-9,
        max_action_deg=problem.max_action_deg,
        max_nodes=problem.max_nodes,
        spent=problem.spent,
    )
    n = len(m.states)
    if problem.goal == "edge":
        for s in range(n):
            if not _solvable(problem, 1 << s):
                st = m.states[s]
                g = m.parts[st.part_index].goal_edge
                assert g is not None
                hint = (
                    f"; narrower ranges would do: lower [planner] min_action_range_deg "
                    f"below {width:g}"
                    if _solvable(loose, 1 << s)
                    else ""
                )
                return (
                    f"no action range of at least {width:g} deg leads from edge "
                    f"({st.edge[0]},{st.edge[1]}) of part {st.part!r} to its goal edge "
                    f"({g[0]},{g[1]}){hint}"
                )
    for s in range(n):
        for t in range(s + 1, n):
            if problem.terminal((1 << s) | (1 << t)):
                continue
            if not problem.sensorless and not m.indistinguishable(s, t):
                continue
            if _solvable(problem, (1 << s) | (1 << t)):
                continue
            what = _pair_text(problem, s, t)
            if _solvable(loose, (1 << s) | (1 << t)):
                return (
                    f"no action range of at least {width:g} deg separates {what}; lower "
                    f"[planner] min_action_range_deg to plan with narrower ranges"
                )
            if m.states[s].part_index != m.states[t].part_index:
                return (
                    f"parts {m.states[s].part!r} and {m.states[t].part!r} cannot be told "
                    f"apart: {what} give the same readings after every action"
                )
            return (
                f"no plan tells {what} apart: they give the same readings after every action "
                "(change the curtain's pitch or noise, or the part)"
            )
    states = ", ".join(problem.labels(problem.all_mask))
    return (
        f"no plan with action ranges of at least {width:g} deg orients the states {states}"
        + ("" if _solvable(loose, problem.all_mask)
           else " (no plan exists even with narrower ranges)")
    )
