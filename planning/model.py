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

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from planning.part import Part

__all__ = [
    "ACTION_MAX_DEG",
    "ActionRange",
    "OrientingModel",
    "Overlap",
    "StableState",
    "overlap_ranges",
]

#: Actions are strictly inside (-ACTION_MAX_DEG, ACTION_MAX_DEG) (§4.2.2).
ACTION_MAX_DEG = 180.0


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
class ActionRange:
    """An open interval of actions with one outcome set for one state.

    ``outcome`` holds indices into ``OrientingModel.states``; a single element is a
    deterministic action, several a nondeterministic one (shape uncertainty).
    """

    lo_deg: float
    hi_deg: float
    outcome: frozenset[int]

    @property
    def width_deg(self) -> float:
        return self.hi_deg - self.lo_deg

    @property
    def representative_deg(self) -> float:
        """The middle of the range (§5.2.5)."""
        return 0.5 * (self.lo_deg + self.hi_deg)


@dataclass(frozen=True, slots=True)
class Overlap:
    """An overlap range of a set of states: one outcome set per state (§5.2.5).

    ``outcomes[k]`` is the outcome of ``states[k]`` for every action in (lo, hi).
    """

    lo_deg: float
    hi_deg: float
    states: tuple[int, ...]
    outcomes: tuple[frozenset[int], ...]

    @property
    def width_deg(self) -> float:
        return self.hi_deg - self.lo_deg

    @property
    def representative_deg(self) -> float:
        return 0.5 * (self.lo_deg + self.hi_deg)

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
    action_ranges : tuple of tuple of ActionRange
        ``action_ranges[s]`` partitions (-180, 180) (up to its boundary points) for
        state ``s``, sorted by ``lo_deg``.
    min_action_range_deg : float
        Overlap ranges narrower than this are not used (§4.3).
    symmetry_period_deg : tuple of float or None
        Per part: the period of its push (sensorless) or push-diameter (sensor-based)
        function when less than 360 degrees, else None.
    """

    parts: tuple[Part, ...]
    states: tuple[StableState, ...]
    action_ranges: tuple[tuple[ActionRange, ...], ...]
    min_action_range_deg: float
    symmetry_period_deg: tuple[float | None, ...]

    @property
    def all_states(self) -> frozenset[int]:
        return frozenset(range(len(self.states)))

    def indistinguishable(self, a: int, b: int) -> bool:
        """True when states a and b can produce the same reading."""
        ra, rb = self.states[a].reading, self.states[b].reading
        return not (ra[1] < rb[0] or rb[1] < ra[0])

    def overlaps(self, states: Iterable[int]) -> tuple[Overlap, ...]:
        """Overlap ranges of ``states`` at least ``min_action_range_deg`` wide."""
        return overlap_ranges(self, states, min_width_deg=self.min_action_range_deg)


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
    ranges is a boundary here; the overlaps cover (-180, 180) up to those points.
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
            out.append(Overlap(lo, hi, members, tuple(outcomes)))
        if hi <= lo:  # malformed ranges; avoid spinning forever
            raise ValueError(f"action ranges of states {members} do not advance past {lo}")
        lo = hi
    return tuple(out)
