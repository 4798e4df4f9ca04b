"""The LED curtain model of §5.3 / Appendix B."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from planning.errors import InvalidParameters
from planning.orienting.sensor import Curtain, distinguishable


def test_reading_counts_beams_strictly_below_the_top() -> None:
    """Beams at 2, 4, 6, ... mm: a 6 mm part blocks 2 beams, a 6.01 mm part blocks 3."""
    c = Curtain(pitch_mm=2.0, first_beam_mm=2.0, beams=10)
    assert int(c.reading(1.9)) == 0
    assert int(c.reading(2.0)) == 0
    assert int(c.reading(6.0)) == 2
    assert int(c.reading(6.01)) == 3
    assert int(c.reading(500.0)) == 10  # saturates at the top beam


def test_mask_is_a_run_of_ones_from_beam_zero() -> None:
    """The mask of a resting part has the low `reading` bits set."""
    c = Curtain(pitch_mm=1.0, first_beam_mm=0.5, beams=16)
    assert c.mask(3.2) == 0b111  # beams at 0.5, 1.5, 2.5 mm
    assert c.mask(0.1) == 0


def test_noise_widens_a_diameter_into_a_reading_range() -> None:
    """noise_mm turns one diameter into an inclusive range of readings."""
    c = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=20, noise_mm=0.6)
    assert c.reading_range(10.0) == (int(c.reading(9.4)), int(c.reading(10.6)))
    assert c.reading_range(10.0) == (5, 5)
    assert c.reading_range(12.0) == (6, 6)  # beams at 1, 3, ..., 11 mm
    assert c.reading_range(11.2) == (5, 6)  # 10.6 .. 11.8 straddles the 11 mm beam


def test_indistinguishability_is_not_transitive() -> None:
    """a~b and b~c do not imply a~c (§5.3)."""
    a, b, c = (3, 4), (4, 5), (5, 6)
    assert not distinguishable(a, b)
    assert not distinguishable(b, c)
    assert distinguishable(a, c)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"pitch_mm": 0.0, "first_beam_mm": 0.0, "beams": 4},
        {"pitch_mm": 1.0, "first_beam_mm": -1.0, "beams": 4},
        {"pitch_mm": 1.0, "first_beam_mm": 0.0, "beams": 0},
        {"pitch_mm": 1.0, "first_beam_mm": 0.0, "beams": 2.5},
        {"pitch_mm": 1.0, "first_beam_mm": 0.0, "beams": 4, "noise_mm": -0.1},
        {"pitch_mm": float("inf"), "first_beam_mm": 0.0, "beams": 4},
    ],
)
def test_bad_parameters_are_refused(kwargs) -> None:
    """Invalid curtain geometry raises InvalidParameters naming the key."""
    with pytest.raises(InvalidParameters):
        Curtain(**kwargs)


@given(st.floats(0, 200), st.floats(0, 200))
def test_reading_is_monotonic_in_diameter(d1, d2) -> None:
    """A taller part never blocks fewer beams."""
    c = Curtain(pitch_mm=1.5, first_beam_mm=0.7, beams=64)
    lo, hi = sorted((d1, d2))
    assert int(c.reading(lo)) <= int(c.reading(hi))


def test_a_height_within_tolerance_of_a_beam_holds_both_readings() -> None:
    """Issue 13 #10: a 99.839993 mm diameter, beam 42 at 99.84 mm, no noise: the curtain
    reads 42; known to 1e-5 mm, the range holds 42 and 43, not one snapped reading."""
    c = Curtain(pitch_mm=0.5, first_beam_mm=78.84, beams=64, noise_mm=0.0)
    assert int(c.reading(99.839993)) == 42 and int(c.reading(99.840001)) == 43
    assert c.reading_range(99.839993) == (42, 42)
    assert c.reading_range(99.839993, tol_mm=1e-5) == (42, 43)
    assert c.reading_range(99.5, tol_mm=1e-5) == (42, 42)  # far from a beam: unchanged
    assert c.readings([[99.839993, 99.839993], [99.5, 99.5]], tol_mm=1e-5).tolist() == [
        [42, 43], [42, 42]]
    with pytest.raises(InvalidParameters, match="tol_mm"):
        c.reading_range(99.5, tol_mm=-1.0)
