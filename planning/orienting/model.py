"""The orienting problem as data: stable states, action ranges, readings (thesis §5.2.6).

This module is the seam between the mechanics (which build an
:class:`OrientingModel` from one or more parts, a curtain and planner parameters)
and the planners (which search it). The planners see nothing but this model, so
the same search code serves exact parts (deterministic actions, ch. 5) and parts
with shape uncertainty (nondeterministic actions, ch. 6).

Conventions (the plan contract, see the README):

* ``theta_deg`` is the part orientation: a part point p is at R(theta)(p - com) + t,
  theta counter-clockwise, the fence is y = 0 and the part lies above it.
* An action ``alpha`` in the open interval (-180, 180) turns the part from theta to
  theta + alpha before the next catch.
* Action ranges are open intervals ``(lo_deg, hi_deg)``; their boundaries are the
  orientations at which the outcome changes (radius-function maxima), where the
  outcome is undefined and no plan may act.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

from planning.mechanics.station import StationGeometry
from planning.part import Part

__all__ = [
    "ACTION_MAX_DEG",
    "ActionRange",
    "ActionRangeTable",
    "OrientingModel",
    "Overlap",
    "StableState",
    "mask_states",
    "overlap_ranges",
]

#: Actions are strictly inside (-ACTION_MAX_DEG, ACTION_MAX_DEG) (§4.2.2).
ACTION_MAX_DEG = 180.0


def mask_states(mask: int) -> list[int]:
    """The states of a bit mask of states (bit t = state t), ascending."""
    out = []
    while mask:
        low = mask & -mask
        out.append(low.bit_length() - 1)
        mask ^= low
    return out


@dataclass(frozen=True, slots=True)
class StableState:
    """One stable resting state of one part on the fence.

    Attributes
    ----------
    part : str
        Name of the part.
    part_index : int
        Index of the part in ``OrientingModel.parts``.
    edge : (int, int)
        The hull edge on the fence, indices into the part's vertices as given, i then j
        counter-clockwise.
    theta_deg : float
        Resting orientation, in [0, 360).
    diameter_mm : float
        Height of the resting part above the fence.
    resting_range_deg : (float, float)
        Open interval (lo, hi), lo < theta_deg < hi, hi - lo <= 360, of initial
        orientations (mod 360) that a catch brings to this state.
    reading : (int, int)
        Inclusive range of curtain readings this state can produce (noise included).
    symmetry_class : int
        States of one part related by its push / push-diameter symmetry share a class;
        no action or reading can ever tell them apart.
    """

    part: str
    part_index: int
    edge: tuple[int, int]
    theta_deg: float
    diameter_mm: float
    resting_range_deg: tuple[float, float]
    reading: tuple[int, int]
    symmetry_class: int


@dataclass(frozen=True, slots=True)
class _Rotations:
    """An open interval ``(lo_deg, hi_deg)`` of actions; the one a plan takes is its
    middle, which tolerates an error of half the width (§5.2.5)."""

    lo_deg: float
    hi_deg: float

    @property
    def width_deg(self) -> float:
        return self.hi_deg - self.lo_deg

    @property
    def representative_deg(self) -> float:
        """The middle of the range (§5.2.5)."""
        return 0.5 * (self.lo_deg + self.hi_deg)


@dataclass(frozen=True, slots=True)
class ActionRange(_Rotations):
    """An open interval of actions with one outcome set for one state.

    ``outcome`` holds indices into ``OrientingModel.states``; a single element is a
    deterministic action, several a nondeterministic one (shape uncertainty).
    """

    outcome: frozenset[int]


#: Offset between states in the table's global sort key (> the 360 deg action span).
_ROW_DEG = 400.0


class ActionRangeTable(Sequence[tuple[ActionRange, ...]]):
    """Deterministic action ranges of every state, stored as flat arrays.

    Behaves as the tuple of tuples of :class:`ActionRange` it stands for
    (``table[s]``, ``len``, iteration, equality with such a tuple) but builds
    ``table[s]`` only on first access, so a model of an n-state part does not create
    n**2 objects up front; planners read the arrays (:meth:`his`, :meth:`outcome_states`)
    directly.

    Parameters
    ----------
    lo_deg, hi_deg : array_like, shape (m,), degrees
        Range ends, state after state, each state's ranges sorted and covering
        (-180, 180).
    outcome : array_like of int, shape (m,)
        The one outcome state (model index) of each range.
    starts : array_like of int, shape (n + 1,)
        Ranges of state ``s`` are ``starts[s]:starts[s + 1]``.
    """

    __slots__ = ("_cache", "_hi", "_key", "_lo", "_out", "_starts")

    def __init__(
        self, lo_deg: Any, hi_deg: Any, outcome: Any, starts: Any
    ) -> None:
        self._lo: NDArray[np.float64] = np.ascontiguousarray(lo_deg, dtype=np.float64)
        self._hi: NDArray[np.float64] = np.ascontiguousarray(hi_deg, dtype=np.float64)
        self._out: NDArray[np.int64] = np.ascontiguousarray(outcome, dtype=np.int64)
        self._starts: NDArray[np.int64] = np.ascontiguousarray(starts, dtype=np.int64)
        if not (self._lo.shape == self._hi.shape == self._out.shape) or self._starts[-1] != (
            self._lo.size
        ):
            raise ValueError("ActionRangeTable: lo, hi, outcome and starts do not match")
        row = np.repeat(np.arange(self._starts.size - 1), np.diff(self._starts))
        self._key: NDArray[np.float64] = self._hi + _ROW_DEG * row
        self._cache: list[tuple[ActionRange, ...] | None] = [None] * (self._starts.size - 1)

    @classmethod
    def concatenate(cls, tables: Sequence[ActionRangeTable]) -> ActionRangeTable:
        """One table of the states of several tables, in order."""
        starts = [np.zeros(1, dtype=np.int64)]
        total = 0
        for t in tables:
            starts.append(t._starts[1:] + total)
            total += int(t._starts[-1])
        return cls(
            np.concatenate([t._lo for t in tables]),
            np.concatenate([t._hi for t in tables]),
            np.concatenate([t._out for t in tables]),
            np.concatenate(starts),
        )

    def __len__(self) -> int:
        return self._starts.size - 1

    @overload
    def __getitem__(self, s: int) -> tuple[ActionRange, ...]: ...

    @overload
    def __getitem__(self, s: slice) -> tuple[tuple[ActionRange, ...], ...]: ...

    def __getitem__(
        self, s: int | slice
    ) -> tuple[ActionRange, ...] | tuple[tuple[ActionRange, ...], ...]:
        if isinstance(s, slice):
            return tuple(self[k] for k in range(*s.indices(len(self))))
        n = len(self)
        if not -n <= s < n:
            raise IndexError(f"state {s} out of range (model has {n} states)")
        s %= n
        got = self._cache[s]
        if got is None:
            a, b = int(self._starts[s]), int(self._starts[s + 1])
            got = tuple(
                ActionRange(lo, hi, frozenset((o,)))
                for lo, hi, o in zip(
                    self._lo[a:b].tolist(), self._hi[a:b].tolist(), self._out[a:b].tolist(),
                    strict=True,
                )
            )
            self._cache[s] = got
        return got

    def __iter__(self) -> Iterator[tuple[ActionRange, ...]]:
        for s in range(len(self)):
            yield self[s]

    def __eq__(self, other: object) -> bool:
        if isinstance(other, ActionRangeTable):
            return bool(
                np.array_equal(self._starts, other._starts)
                and np.array_equal(self._lo, other._lo)
                and np.array_equal(self._hi, other._hi)
                and np.array_equal(self._out, other._out)
            )
        if isinstance(other, tuple):
            return tuple(self) == other
        return NotImplemented

    def __hash__(self) -> int:
        return hash((self._starts.tobytes(), self._hi.tobytes(), self._out.tobytes()))

    def __repr__(self) -> str:
        return f"ActionRangeTable({len(self)} states, {self._lo.size} ranges)"

    # -- array access for planners ---------------------------------------------------

    def his(self, s: int) -> NDArray[np.float64]:
        """Upper ends of state ``s``'s ranges (read-only view), sorted."""
        v = self._hi[self._starts[s] : self._starts[s + 1]]
        v.flags.writeable = False
        return v

    def outcome_states(self, s: int) -> NDArray[np.int64]:
        """Outcome state of each of state ``s``'s ranges (read-only view)."""
        v = self._out[self._starts[s] : self._starts[s + 1]]
        v.flags.writeable = False
        return v

    def outcome_masks_at(self, states: Sequence[int], action_deg: float) -> list[int]:
        """Bit mask of the outcomes of each state for ``action_deg`` (a range's closed
        interval holds it; at a boundary both neighbours count)."""
        if not len(states):
            return []
        if not -ACTION_MAX_DEG <= action_deg <= ACTION_MAX_DEG:
            return [0] * len(states)
        st = np.asarray(states, dtype=np.int64)
        q = action_deg + _ROW_DEG * st
        i = np.searchsorted(self._key, q, side="left")
        start, end = self._starts[st], self._starts[st + 1]
        i = np.minimum(i, end - 1)
        # the offset key rounds: correct by one range against the exact upper ends
        hi = self._hi
        i = np.where((i > start) & (hi[np.maximum(i - 1, 0)] >= action_deg), i - 1, i)
        i = np.where((hi[i] < action_deg) & (i < end - 1), i + 1, i)
        o1 = self._out[i].tolist()
        tie = ((hi[i] == action_deg) & (i + 1 < end)).tolist()
        nxt = np.minimum(i + 1, self._out.size - 1)
        o2 = self._out[nxt].tolist()
        return [
            (1 << a) | ((1 << b) if t else 0) for a, b, t in zip(o1, o2, tie, strict=True)
        ]


@dataclass(frozen=True, slots=True)
class Overlap(_Rotations):
    """An overlap range of a set of states: one outcome set per state (§5.2.5).

    ``outcomes[k]`` is the outcome of ``states[k]`` for every action in (lo, hi).
    """

    states: tuple[int, ...]
    outcomes: tuple[frozenset[int], ...]

    @property
    def result(self) -> frozenset[int]:
        """Union of the outcomes: the state set after this action."""
        return frozenset().union(*self.outcomes)


@dataclass(frozen=True, slots=True)
class OrientingModel:
    """Everything a planner needs to know about the parts, the curtain and the station.

    Attributes
    ----------
    parts : tuple of Part
    states : tuple of StableState
        All stable states of all parts.
    action_ranges : tuple of tuple of ActionRange, or ActionRangeTable
        ``action_ranges[s]`` partitions (-180, 180) (up to its boundary points) for
        state ``s``, sorted by ``lo_deg``. :func:`planning.orienting.build.build_model` gives an
        :class:`ActionRangeTable` (the same sequence, built lazily from arrays).
    min_action_range_deg : float
        Overlap ranges narrower than this are not used (§4.3).
    symmetry_period_deg : tuple of float or None
        Per part: the period of its push (sensorless) or push-diameter (sensor-based)
        function when less than 360 degrees, else None.
    executable : tuple of ndarray, or None
        The actions the station executes from each state
        (:meth:`planning.mechanics.workspace.Workspace.executable`), as the flat sorted
        ends ``[lo0, hi0, lo1, hi1, ...]`` of open intervals; None: every action (a
        model made without a station). Planners keep every action inside them.
    station : planning.mechanics.station.StationGeometry or None
        The station ``executable`` was computed for (to explain a limit).
    """

    parts: tuple[Part, ...]
    states: tuple[StableState, ...]
    action_ranges: Sequence[tuple[ActionRange, ...]]
    min_action_range_deg: float
    symmetry_period_deg: tuple[float | None, ...]
    executable: tuple[NDArray[np.float64], ...] | None = None
    station: StationGeometry | None = None

    def executable_at(self, states: Iterable[int], actions_deg: NDArray[np.float64]
                      ) -> NDArray[np.bool_]:
        """Whether the station executes each of ``actions_deg`` from every one of
        ``states`` (all True for a model without a station)."""
        ok = np.ones(np.shape(actions_deg), dtype=bool)
        if self.executable is None:
            return ok
        for s in states:
            ends = self.executable[s]
            k = np.searchsorted(ends, actions_deg, side="right")
            # strictly inside an interval: an odd number of ends below, none equal
            ok &= (k % 2 == 1) & (np.searchsorted(ends, actions_deg, side="left") == k)
        return ok

    def executable_ends(self, states: Iterable[int]) -> NDArray[np.float64]:
        """Every interval end of the executable actions of ``states`` (empty without a
        station): the points where executability can change."""
        if self.executable is None:
            return np.empty(0)
        arrays = [self.executable[s] for s in states]
        return np.concatenate(arrays) if arrays else np.empty(0)

    @property
    def all_states(self) -> frozenset[int]:
        return frozenset(range(len(self.states)))

    def indistinguishable(self, a: int, b: int) -> bool:
        """True when states a and b can produce the same reading."""
        ra, rb = self.states[a].reading, self.states[b].reading
        return not (ra[1] < rb[0] or rb[1] < ra[0])

    @property
    def deterministic(self) -> bool:
        """True when every action range has a single outcome (an exact part)."""
        if isinstance(self.action_ranges, ActionRangeTable):
            return True
        return all(len(r.outcome) == 1 for rs in self.action_ranges for r in rs)

    def outcome_masks_at(self, states: Sequence[int], action_deg: float) -> list[int]:
        """Bit mask (bit t = state t) of each state's outcomes after ``action_deg``: the
        union over the ranges whose closed interval holds it (0 when none does)."""
        ar = self.action_ranges
        if isinstance(ar, ActionRangeTable):
            return ar.outcome_masks_at(states, action_deg)
        out = []
        for s in states:
            m = 0
            for rg in ar[s]:
                if rg.lo_deg <= action_deg <= rg.hi_deg:
                    for t in rg.outcome:
                        m |= 1 << t
            out.append(m)
        return out

    def overlaps(self, states: Iterable[int]) -> tuple[Overlap, ...]:
        """Overlap ranges of ``states`` at least ``min_action_range_deg`` wide."""
        return overlap_ranges(self, states, min_width_deg=self.min_action_range_deg)


def _executable_pieces(model: OrientingModel, members: Sequence[int], lo: float,
                       hi: float) -> list[tuple[float, float]]:
    """The parts of (lo, hi) the station executes from every state of ``members``."""
    if model.executable is None:
        return [(lo, hi)]
    ends = model.executable_ends(members)
    cuts = np.unique(np.concatenate(([lo, hi], ends[(ends > lo) & (ends < hi)])))
    mids = 0.5 * (cuts[:-1] + cuts[1:])
    ok = model.executable_at(members, mids)
    out: list[tuple[float, float]] = []
    for a, b, good in zip(cuts[:-1].tolist(), cuts[1:].tolist(), ok.tolist(), strict=True):
        if not good:
            continue
        if out and out[-1][1] == a:
            out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def overlap_ranges(
    model: OrientingModel, states: Iterable[int], *, min_width_deg: float = 0.0
) -> tuple[Overlap, ...]:
    """Intersect the action ranges of several states (§5.2.5 "Action ranges for a set").

    Parameters
    ----------
    model : OrientingModel
    states : iterable of int
        State indices; order is normalised (sorted).
    min_width_deg : float, keyword-only
        Drop overlaps narrower than this.

    Returns
    -------
    tuple of Overlap, sorted by ``lo_deg``. Every boundary of every member's action
    ranges is a boundary here; the overlaps cover (-180, 180) up to those points, less
    what the station does not execute (``model.executable``).
    """
    members = tuple(sorted(set(states)))
    if not members:
        return ()
    per_state: Sequence[tuple[ActionRange, ...]] = [model.action_ranges[s] for s in members]
    cursor = [0] * len(members)
    lo = -ACTION_MAX_DEG
    out: list[Overlap] = []
    while lo < ACTION_MAX_DEG:
        hi = ACTION_MAX_DEG
        outcomes = []
        for k, ranges in enumerate(per_state):
            while cursor[k] < len(ranges) - 1 and ranges[cursor[k]].hi_deg <= lo:
                cursor[k] += 1
            r = ranges[cursor[k]]
            outcomes.append(r.outcome)
            hi = min(hi, r.hi_deg)
        if hi - lo >= min_width_deg and hi > lo:
            out.extend(Overlap(a, b, members, tuple(outcomes))
                       for a, b in _executable_pieces(model, members, lo, hi)
                       if b - a >= min_width_deg)
        if hi <= lo:  # malformed ranges; avoid spinning forever
            raise ValueError(f"action ranges of states {members} do not advance past {lo}")
        lo = hi
    return tuple(out)
