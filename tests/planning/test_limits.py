"""The bisection every primitive limit is found with (planning.mechanics.limits)."""

from __future__ import annotations

import math

from planning.mechanics.limits import largest_passing


def test_largest_passing_closes_on_the_threshold_from_below() -> None:
    """For a test that passes up to sqrt(2), 30 halvings of [0, 90] end below the
    threshold and within 90 / 2**30 of it, after exactly 30 tests."""
    calls: list[float] = []

    def ok(x: float) -> bool:
        calls.append(x)
        return x <= math.sqrt(2.0)

    got = largest_passing(ok, 0.0, 90.0, iterations=30)
    assert len(calls) == 30
    assert got <= math.sqrt(2.0)
    assert math.sqrt(2.0) - got < 90.0 / 2**30


def test_largest_passing_returns_the_low_end_when_nothing_inside_passes() -> None:
    """A test that fails everywhere above lo leaves lo, the only value taken to pass."""
    assert largest_passing(lambda x: x <= 1.0, 1.0, 160.0, iterations=6) == 1.0
    assert largest_passing(lambda x: True, 0.0, 8.0, iterations=3) == 7.0
