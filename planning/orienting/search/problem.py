"""The sensor-based orienting problem as an AND/OR search space (§5.5.1).

The orienting problem over an :class:`~planning.orienting.model.OrientingModel` is an
AND/OR graph. An OR node is a *belief*: the set of stable states the part may be in
after the actions so far and the readings seen. Its OR choices are the representative
actions of its overlap ranges (§5.2.5); an action leads to an AND link over the
children, one per distinct *information set* the curtain can then report. Sets are
Python ``int`` bit masks (bit ``s`` = state ``s``). :class:`SearchProblem` is that
space, shared by every planner of :mod:`planning.orienting.search`, with the search
budget they all spend; :func:`finish_plan` turns a planner's root into a checked
:class:`~planning.orienting.plan.Plan`.

The budget has three parts, each raising :class:`~planning.errors.SearchBudgetExceeded`
(not a verdict) with a message naming the part that ran out and what to try:

* ``max_nodes``: state sets generated (:data:`DEFAULT_MAX_NODES`);
* ``max_seconds``: wall time (:data:`DEFAULT_MAX_SECONDS`), a deadline checked
  cooperatively wherever one step of a search can take long (every expansion, and inside
  the per-state loops of a belief's actions, which cost O(states x ranges) each: on a
  200-gon one expansion of the root took 3 s);
* ``max_memory_mb``: memory (:data:`DEFAULT_MAX_MEMORY_MB`), accounted, not measured:
  the stored state sets (``max_nodes`` of them at most, each a mask of n bits: the bytes
  the node budget already implies, which grow with the number of states), the arrays
  of one expansion, and the model itself (:func:`check_model_size`, before it is built:
  n**2 action ranges for an n-state part). Accounting is deterministic and works the
  same in ``celld plan`` and the daemon's worker; an ``RLIMIT_AS`` would not (the
  systemd unit's system call filter refuses ``@resources``, and a MemoryError can hit
  any allocation, not only the search's).

Usable actions (the contract every planner and the tests' brute force share):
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
faults, see :mod:`planning.orienting.plan`). This is finer than the thesis's grouping
into chains of overlapping ranges (§5.5.1) and never worse: with sensor noise a reading
in the middle of a chain still excludes the states at its far end.

Nondeterministic actions (shape uncertainty, ch. 6) need nothing special: an action's
result is the union of its outcome sets, and a child may be larger than its parent.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planning.errors import InvalidParameters, NoPlanExists, PlanningError, SearchBudgetExceeded
from planning.orienting.model import ACTION_MAX_DEG, ActionRangeTable, OrientingModel, mask_states
from planning.orienting.plan import Act, Goal, Node, Plan
from planning.orienting.simulate import evaluate_on_model

__all__ = [
    "DEFAULT_MAX_MEMORY_MB",
    "DEFAULT_MAX_NODES",
    "DEFAULT_MAX_SECONDS",
    "GOALS",
    "OBJECTIVES",
    "SearchAction",
    "SearchProblem",
    "check_budget",
    "check_model_size",
    "check_objective",
    "finish_plan",
]

GOALS = ("any", "edge")
OBJECTIVES = ("worst", "expected")
#: Default search budget of the exact planners (andor, bottom-up, bfs, and greedy's
#: backtracking): the number of state sets a search may generate, every expanded belief
#: and every child of every link counted (duplicates included, so the count follows
#: memory: a few hundred bytes each, about 120 MB at the default for up to 63 states).
#: Beyond it :class:`~planning.errors.SearchBudgetExceeded` is raised. It does not
#: bound time (one expansion of a belief of a 200-gon's states takes seconds):
#: :data:`DEFAULT_MAX_SECONDS` does.
#: The bottom-to-top planner needs 2**k state sets for a k-state component.
DEFAULT_MAX_NODES = 300_000
#: Default time budget of a planning run (model building and search), wall seconds.
DEFAULT_MAX_SECONDS = 60.0
#: Default memory budget of a planning run (the model and the stored state sets), MB.
DEFAULT_MAX_MEMORY_MB = 1024.0

#: Bytes one generated state set keeps alive, besides its mask's n / 8 (an int object,
#: its entries in the graph's dicts and sets, its share of a SearchAction and of the
#: AND links' tuples): the peak measured with tracemalloc over 60,000 sets of the
#: andor search was 386 bytes per set on the 40-gon of the budget tests (32 states),
#: 354 on a 90-gon (40 states); so the default node budget stays near 120 MB.
_SET_BYTES = 400
#: Bytes per action range of a built model (ActionRangeTable: lo, hi, outcome and key
#: arrays, and the temporaries of building them); measured on a 10,000-gon: 7 GB for
#: 96.6 million ranges.
_RANGE_BYTES = 72
#: The deadline is checked every this many iterations of a cheap inner loop.
_CHECK_EVERY = 4096


def check_budget(max_nodes: int, max_seconds: float | None, max_memory_mb: float) -> None:
    """Refuse a budget that is not one: ``max_nodes`` an int >= 1, ``max_seconds``
    None (no time limit) or > 0, ``max_memory_mb`` > 0."""
    if isinstance(max_nodes, bool) or not isinstance(max_nodes, int) or max_nodes < 1:
        raise InvalidParameters(f"max_nodes: expected an int >= 1, got {max_nodes!r}")
    if max_seconds is not None and (
        isinstance(max_seconds, bool) or not isinstance(max_seconds, int | float)
        or not max_seconds > 0 or max_seconds == float("inf")
    ):
        raise InvalidParameters(
            f"max_seconds: expected a number of seconds > 0 (or None), got {max_seconds!r}"
        )
    if isinstance(max_memory_mb, bool) or not isinstance(max_memory_mb, int | float) or not (
        0 < max_memory_mb < float("inf")
    ):
        raise InvalidParameters(f"max_memory_mb: expected a number > 0, got {max_memory_mb!r}")


def check_model_size(hull_sizes: Sequence[int], max_memory_mb: float) -> float:
    """Refuse, before building it, a model larger than the memory budget; return the
    model's estimated size in MB (the search gets the rest of the budget).

    A part whose hull has h vertices has at most h stable states, each with at most h
    action ranges (one per outcome change); every state of a mixed supply has one table
    per part. Building the model costs time in proportion too (a 10,000-gon: 7 GB and
    40 s), so this bound is also what keeps model building short.

    Raises
    ------
    SearchBudgetExceeded
        The model's action ranges would need more than ``max_memory_mb`` (``nodes``
        and ``max_nodes`` are 0: no search ran).
    """
    states = sum(hull_sizes)
    ranges = sum(h * h for h in hull_sizes)
    need_mb = ranges * _RANGE_BYTES / 2**20
    if need_mb > max_memory_mb:
        raise SearchBudgetExceeded(
            f"model: up to {states} stable states with {ranges} action ranges need about "
            f"{need_mb:.0f} MB, over the memory budget max_memory_mb={max_memory_mb:g}; "
            "simplify the outline (fewer hull vertices: an n-gon costs n**2), or raise "
            "--max-memory-mb",
            nodes=0,
            max_nodes=0,
            budget="max_memory_mb",
        )
    return need_mb


def _range_or(values: NDArray[Any], first: NDArray[np.int64],
              last: NDArray[np.int64], tick: Callable[[], None] | None = None) -> NDArray[Any]:
    """``values[first[p]] | ... | values[last[p]]`` for every p (first <= last).

    Overlapping windows of any length, so no ``reduceat``: a sparse table of ORs over
    runs of 2^j values answers each window with two lookups (uint64 masks); masks of
    more than 63 states (Python ints) go window by window, calling ``tick`` (the
    budget's deadline check) for each.
    """
    out = values[first].copy()
    span = last - first + 1
    if values.dtype != np.dtype(np.uint64):
        for p in np.flatnonzero(span > 1).tolist():
            if tick is not None:
                tick()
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
    max_seconds : float or None, optional
        Time budget (:data:`DEFAULT_MAX_SECONDS`): the problem's ``deadline`` is this
        long after it is made, unless ``deadline`` is given; None for no limit.
    max_memory_mb : float, optional
        Memory budget of the stored state sets and one expansion's arrays
        (:data:`DEFAULT_MAX_MEMORY_MB`).
    deadline : float or None, optional
        ``time.monotonic()`` after which :meth:`check_deadline` raises (shared by the
        searches of one planning run, e.g. greedy's fallback and the diagnosis).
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
    max_seconds: float | None = DEFAULT_MAX_SECONDS
    max_memory_mb: float = DEFAULT_MAX_MEMORY_MB
    deadline: float | None = None
    _set_bytes: int = 0
    _ticks: int = 0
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
        check_budget(self.max_nodes, self.max_seconds, self.max_memory_mb)
        if self.deadline is None and self.max_seconds is not None:
            self.deadline = time.monotonic() + self.max_seconds
        m = self.model
        n = len(m.states)
        self._set_bytes = _SET_BYTES + n // 8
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
        """Count ``k`` more generated state sets; raise once a budget is exceeded.

        Raises
        ------
        SearchBudgetExceeded
            Over ``max_nodes``, ``max_memory_mb`` (the stored sets) or the deadline;
            the message names which, and what to try instead.
        """
        done = self.spent[0] + k
        self.spent[0] = done
        if done > self.max_nodes:
            self._exceeded(f"generated {done} state sets (budget max_nodes={self.max_nodes})",
                           budget="max_nodes")
        mb = done * self._set_bytes / 2**20
        if mb > self.max_memory_mb:
            self._exceeded(
                f"would store {done} state sets, about {mb:.0f} MB (memory budget "
                "max_memory_mb)",
                more="--max-memory-mb",
                budget="max_memory_mb",
            )
        self.check_deadline()

    def check_deadline(self) -> None:
        """Raise :class:`~planning.errors.SearchBudgetExceeded` once the deadline passed."""
        if self.deadline is not None and time.monotonic() > self.deadline:
            self._exceeded(
                f"ran out of time after {self.spent[0]} state sets (time budget "
                "max_seconds)",
                more="--max-seconds",
                budget="max_seconds",
            )

    def tick(self) -> None:
        """:meth:`check_deadline` every :data:`_CHECK_EVERY` calls (for cheap inner loops)."""
        self._ticks += 1
        if self._ticks % _CHECK_EVERY == 0:
            self.check_deadline()

    def seconds_left(self) -> float | None:
        """What remains of the time budget (None: no limit), for a search run next."""
        if self.deadline is None:
            return None
        return max(self.deadline - time.monotonic(), 1e-3)

    def reserve(self, nbytes: int, what: str) -> None:
        """Refuse one step's arrays (``nbytes``) when they alone exceed the memory budget."""
        mb = nbytes / 2**20
        if mb > self.max_memory_mb:
            self._exceeded(f"would need about {mb:.0f} MB for {what} (memory budget "
                           "max_memory_mb)", more="--max-memory-mb", budget="max_memory_mb")

    def _exceeded(self, what: str, *, budget: str, more: str = "") -> None:
        assert self.min_width_deg is not None
        alt = "backchain" if self.sensorless or self.algorithm == "greedy" else "greedy"
        raise SearchBudgetExceeded(
            f"{self.algorithm}: the exact search over sets of the "
            f"{len(self.model.states)} stable states {what} without proving the optimum or "
            f"that no plan exists; try --algorithm {alt}, "
            + (f"raise {more}, " if more else "")
            + f"or raise [planner] min_action_range_deg (now {self.min_width_deg:g} deg) so "
            "fewer, wider actions remain",
            nodes=self.spent[0],
            max_nodes=self.max_nodes,
            budget=budget,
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
            self.tick()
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
        if r.size == 0:
            return lo, hi, r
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
        lim = self.max_action_deg
        if 2.0 * lim < width - 1e-9:  # only an unsolved belief asks for actions
            raise NoPlanExists(
                f"no action fits inside the fence's limit: [fence].max_action_deg {lim:g} "
                f"allows rotations in (-{lim:g}, {lim:g}) deg, narrower than [planner] "
                f"min_action_range_deg {width:g}; raise max_action_deg to at least "
                f"{0.5 * width:g} or lower min_action_range_deg"
            )
        # the arrays below: every range end of every state, a few float and index
        # arrays of that size, and one result mask per window (n bits each beyond 63)
        size = sum(self._his[s].size for s in states)
        per = 64 if self._dtype == np.dtype(np.uint64) else 96 + len(self.model.states) // 8
        self.reserve(size * per, f"the action windows of a belief of {len(states)} states")
        self.check_deadline()
        ends = self.model.executable_ends(states)  # the station's workspace (if any)
        ends = ends[(ends > -ACTION_MAX_DEG) & (ends < ACTION_MAX_DEG)]
        his = np.unique(np.concatenate([self._his[s] for s in states] + [ends]))
        los = np.concatenate(([-ACTION_MAX_DEG], his[:-1]))
        if lim < ACTION_MAX_DEG:  # the fence's own limit: clip the ranges to it
            los, his = np.maximum(los, -lim), np.minimum(his, lim)
        keep = his > los
        his, los = his[keep], los[keep]
        mids = 0.5 * (los + his)
        # overlaps the station cannot execute from some state: no window may hold one
        barred = np.cumsum(~self.model.executable_at(states, mids))
        res = np.zeros(his.size, dtype=self._dtype)
        for s in states:
            if self._dtype != np.dtype(np.uint64):
                self.check_deadline()  # each pass ORs his.size Python ints
            res |= self._outs[s][np.searchsorted(self._his[s], mids, side="left")]
        m = his.size
        # first overlap k >= i such that overlaps i..k are together wide enough
        j = np.maximum(np.searchsorted(his, los + width - 1e-9, side="left"), np.arange(m))
        minimal = (j < m) & np.concatenate((j[1:] > j[:-1], [True]))
        idx = np.flatnonzero(minimal)
        kk = j[idx]
        if barred.size and barred[-1]:
            # a valid window that is not minimal contains a minimal one (same end, a
            # later start): dropping the barred minimal windows loses no valid one
            before = np.where(idx > 0, barred[np.maximum(idx - 1, 0)], 0)
            clear: NDArray[np.bool_] = (barred[kk] - before) == 0
            idx, kk = idx[clear], kk[clear]
        return los[idx], his[kk], _range_or(res, idx, kk, self.tick)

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


def check_objective(objective: str) -> None:
    """Refuse an objective other than those of :data:`OBJECTIVES`."""
    if objective not in OBJECTIVES:
        raise InvalidParameters(
            f"objective: expected one of {list(OBJECTIVES)}, got {objective!r}"
        )
