"""Overlap ranges of a set of states (§5.2.5), on hand-built models."""

from __future__ import annotations

import pytest

from planning.orienting.model import ActionRange, OrientingModel, StableState, overlap_ranges
from planning.part import make_part


def _model(ranges: list[list[tuple[float, float, int]]], min_width: float = 5.0) -> OrientingModel:
    part = make_part("p", [[0, 0], [10, 0], [10, 10], [0, 10]])
    states = tuple(
        StableState("p", 0, (0, 1), 90.0 * k, 10.0, (90.0 * k - 45, 90.0 * k + 45), (5, 5), k)
        for k in range(len(ranges))
    )
    ar = tuple(
        tuple(ActionRange(lo, hi, frozenset({out})) for lo, hi, out in per) for per in ranges
    )
    return OrientingModel((part,), states, ar, min_width, (None,))


def test_overlaps_split_at_every_members_boundary() -> None:
    """Two states with boundaries at -10 and 30 give three overlaps with paired outcomes."""
    m = _model(
        [
            [(-180, -10, 0), (-10, 180, 1)],
            [(-180, 30, 1), (30, 180, 0)],
        ]
    )
    ov = overlap_ranges(m, {0, 1})
    assert [(o.lo_deg, o.hi_deg) for o in ov] == [(-180, -10), (-10, 30), (30, 180)]
    assert [o.outcomes for o in ov] == [
        (frozenset({0}), frozenset({1})),
        (frozenset({1}), frozenset({1})),
        (frozenset({1}), frozenset({0})),
    ]
    assert ov[1].result == frozenset({1})
    assert ov[1].representative_deg == pytest.approx(10.0)


def test_narrow_overlaps_are_dropped() -> None:
    """An overlap narrower than the minimum action range is not offered to planners."""
    m = _model([[(-180, 0, 0), (0, 180, 1)], [(-180, 3, 1), (3, 180, 0)]])
    widths = [o.width_deg for o in m.overlaps({0, 1})]
    assert widths == [180.0, 177.0]
    assert len(overlap_ranges(m, {0, 1})) == 3


def test_empty_set_has_no_overlaps() -> None:
    """No states, no actions."""
    m = _model([[(-180, 180, 0)]])
    assert overlap_ranges(m, set()) == ()
