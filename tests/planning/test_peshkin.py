"""The Peshkin distance (thesis App. A) and the no-slip settling it is applied to."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from test_part_support import star_polygons

from planning.errors import InvalidParameters, InvalidPlan
from planning.mechanics.contact import settle_on_fence, world_hull
from planning.mechanics.peshkin import SAFETY_FACTOR, catch_distance_mm, peshkin_distance_mm
from planning.mechanics.push import catch
from planning.part import Part, make_part


def polygons() -> st.SearchStrategy[Part]:
    """Random star-shaped polygons (3-9 vertices) around the origin, mm."""
    return star_polygons(vertices=(3, 9), radius_mm=(5.0, 60.0))


def test_closed_form_matches_the_sticking_slowest_ode() -> None:
    """The formula equals the integral of ds = (a^2 + c^2) / (c sin b) db (Peshkin 1988)."""
    a, c = 40.0, 25.0

    def rhs(_s: float, b: list[float]) -> list[float]:
        return [c * math.sin(b[0]) / (a * a + c * c)]

    b1, b2 = math.radians(12.0), math.radians(55.0)
    d = peshkin_distance_mm(a, c, 12.0, 55.0)
    sol = solve_ivp(rhs, (0.0, d), [b1], rtol=1e-11, atol=1e-12)
    assert sol.y[0, -1] == pytest.approx(b2, rel=1e-7)


def test_distance_is_additive_and_grows_with_the_turn() -> None:
    """Pivoting 10->30 then 30->50 deg costs exactly 10->50; a longer turn costs more."""
    a, c = 30.0, 12.0
    d13 = peshkin_distance_mm(a, c, 10.0, 50.0)
    assert peshkin_distance_mm(a, c, 10.0, 30.0) + peshkin_distance_mm(a, c, 30.0, 50.0) == (
        pytest.approx(d13)
    )
    assert peshkin_distance_mm(a, c, 10.0, 60.0) > d13 > 0.0
    assert peshkin_distance_mm(a, c, 10.0, 50.0, safety_factor=SAFETY_FACTOR) == (
        pytest.approx(1.15 * d13)
    )


def test_balanced_start_needs_infinite_push() -> None:
    """With the centre of mass right above the contact the turn never starts."""
    assert peshkin_distance_mm(30.0, 10.0, 0.0, 20.0) == math.inf


@pytest.mark.parametrize(
    ("args", "word"),
    [
        ((0.0, 1.0, 10.0, 20.0), "a_mm"),
        ((10.0, 20.0, 10.0, 20.0), "c_mm"),
        ((10.0, 5.0, -1.0, 20.0), "beta_start_deg"),
        ((10.0, 5.0, 30.0, 20.0), "beta_end_deg"),
        ((10.0, 5.0, 10.0, 90.0), "beta_end_deg"),
    ],
)
def test_bad_arguments_name_the_argument(args: tuple[float, ...], word: str) -> None:
    """Out-of-range arguments raise InvalidParameters naming the argument."""
    with pytest.raises(InvalidParameters, match=word):
        peshkin_distance_mm(*args)


def test_square_catch_pivots_once_onto_the_lower_edge() -> None:
    """A square tilted 10 deg pivots 10 deg back about its lowest corner."""
    sq = make_part("sq", [[0, 0], [20, 0], [20, 20], [0, 20]])
    cd = catch_distance_mm(sq, 10.0)
    assert len(cd.pivots) == 1
    assert cd.pivots[0].rotation_deg == pytest.approx(-10.0)
    assert cd.theta_deg == pytest.approx(0.0, abs=1e-9) or cd.theta_deg == pytest.approx(360.0)
    # Pivot at the corner: c = 10 sqrt(2), beta from 35 to 45 deg.
    assert cd.pivots[0].beta_start_deg == pytest.approx(35.0)
    a = c = 10.0 * math.sqrt(2.0)
    assert cd.distance_mm == pytest.approx(peshkin_distance_mm(a, c, 35.0, 45.0))


def test_balanced_part_is_refused() -> None:
    """A square on its corner with the centre of mass straight above cannot settle."""
    sq = make_part("sq", [[0, 0], [20, 0], [20, 20], [0, 20]])
    with pytest.raises(InvalidPlan, match="balanced"):
        catch_distance_mm(sq, 45.0)


@settings(max_examples=40, deadline=None)
@given(part=polygons(), theta=st.floats(0.0, 360.0))
def test_settling_agrees_with_the_radius_function_catch(part: Part, theta: float) -> None:
    """No-slip settling ends on the orientation the radius-function catch predicts."""
    try:
        s = settle_on_fence(part, (0.0, 0.0, theta))
    except InvalidPlan:
        return  # balanced on a vertex: measure zero, undefined for both
    got = s.pose[2] % 360.0
    want = float(catch(part, theta))
    diff = (got - want + 180.0) % 360.0 - 180.0
    assert abs(diff) < 1e-6
    pts = world_hull(part, s.pose)
    # The final edge is flush at y = 0 and carries the centre of mass over it.
    i, j = (part.hull.index(k) for k in s.edge)
    assert abs(pts[i, 1]) < 1e-6 and abs(pts[j, 1]) < 1e-6
    assert pts[i, 0] < s.pose[0] < pts[j, 0]
    # Every pivot turns less than 90 deg and in the direction that lowers the com.
    assert all(0.0 <= p.beta_start_deg < p.beta_end_deg < 90.0 for p in s.segments)
    start_height = -float(np.min(world_hull(part, (0.0, 0.0, theta))[:, 1]))
    assert s.pose[1] <= start_height + 1e-9


@settings(max_examples=30, deadline=None)
@given(part=polygons(), theta=st.floats(0.0, 360.0))
def test_catch_distance_is_positive_unless_already_resting(part: Part, theta: float) -> None:
    """A catch that turns the part needs a positive, finite push."""
    try:
        cd = catch_distance_mm(part, theta)
    except InvalidPlan:
        return
    if cd.pivots:
        assert 0.0 < cd.distance_mm < math.inf
    else:
        assert cd.distance_mm == 0.0
