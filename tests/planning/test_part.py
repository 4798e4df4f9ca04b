"""The part model: validation and derived geometry."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from planning.errors import InvalidPart
from planning.part import MAX_VERTICES, make_part


def test_rectangle_com_is_the_centre_and_hull_is_counter_clockwise() -> None:
    """A clockwise rectangle gets its centroid and a CCW hull of all four vertices."""
    p = make_part("r", [[0, 0], [0, 20], [40, 20], [40, 0]])
    np.testing.assert_allclose(p.com, [20.0, 10.0])
    pts = p.hull_points
    signed = 0.5 * np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1])
    assert signed > 0
    assert sorted(p.hull) == [0, 1, 2, 3]
    assert p.area_mm2 == pytest.approx(800.0)


def test_nonconvex_part_uses_area_centroid_not_hull_centroid() -> None:
    """An L shape's centre of mass is the area centroid of the L, inside its hull."""
    p = make_part("L", [[0, 0], [30, 0], [30, 10], [10, 10], [10, 30], [0, 30]])
    # Two rectangles 30x10 (centroid 15,5) and 10x20 (centroid 5,20): areas 300 and 200.
    np.testing.assert_allclose(p.com, [(15 * 300 + 5 * 200) / 500, (5 * 300 + 20 * 200) / 500])
    assert 3 not in p.hull  # the reflex vertex is not on the hull


def test_collinear_vertices_are_not_hull_vertices() -> None:
    """A midpoint on a side does not split the side into two hull edges."""
    p = make_part("m", [[0, 0], [10, 0], [20, 0], [20, 10], [0, 10]])
    assert 1 not in p.hull
    assert (0, 2) in p.hull_edges


@pytest.mark.parametrize("vertices", [
    # two vertices 8e-10 mm apart (Hypothesis found it: the planners read the 1e-9 mm
    # side as a stable edge, and a pose plan's pushes then did not settle)
    [[8.0, 0.0], [8.0, 8e-10], [4.32241845, 6.73176788], [-3.32917469, 7.27437941]],
    # a vertex repeated within 1e-9 mm (the second case Hypothesis found)
    [[8.0, 0.0], [4.322418446945118, 6.731767878463172],
     [4.322418446271941, 6.731767878895414], [-3.3291746923771393, 7.274379414605454]],
    # a vertex within rounding of a straight side
    [[0.0, 0.0], [10.0, 1e-9], [20.0, 0.0], [20.0, 10.0], [0.0, 10.0]],
])
def test_vertices_within_rounding_of_a_hull_side_are_not_hull_vertices(vertices) -> None:
    """The hull is the outline a fence meets: a repeated vertex, or one within rounding
    (1e-9 of the part's size) of the straight side its neighbours make, gives no side of
    its own; every hull side is longer than rounding, and every hull vertex turns."""
    p = make_part("near", vertices)
    pts = p.hull_points
    size = float(np.max(np.ptp(p.vertices, axis=0)))
    sides = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    assert sides.min() > 1e-6 * size, (p.hull, sides)
    assert len(p.hull) == len(vertices) - 1


@pytest.mark.parametrize(
    ("vertices", "kwargs", "message"),
    [
        ([[0, 0], [1, 1]], {}, "fewer than 3 distinct"),
        ([[0, 0], [1, 0], [1, 0]], {}, "fewer than 3 distinct"),
        ([[0, 0], [1, 0], [2, 0]], {}, "zero area"),
        ([[0, 0], [1, 1], [1, 0], [0, 1]], {}, "self-intersecting"),
        ([[0, 0], [1, 0], [float("nan"), 1]], {}, "not finite"),
        ([[0, 0], [10, 0], [0, 10]], {"com": [20, 20]}, "outside the convex hull"),
        ([[0, 0], [10, 0], [0, 10]], {"com": [5, 0]}, "on the boundary"),
        ([[0, 0], [10, 0], [0, 10]], {"goal_edge": [1, 0]}, "use [j, i]"),
        ([[0, 0], [10, 0], [0, 10]], {"goal_edge": [0, 7]}, "indices must be in"),
        ([[0, 0], [10, 0], [0, 10]], {"com": [1, 2, 3]}, "com: expected [x, y]"),
        ([1, 2, 3], {}, "expected a list of [x, y] pairs"),
    ],
)
def test_bad_parts_are_refused_with_a_reason(vertices, kwargs, message) -> None:
    """Every validation failure raises InvalidPart naming the problem."""
    with pytest.raises(InvalidPart, match=re.escape(message)):
        make_part("bad", vertices, **kwargs)


def test_too_many_vertices_is_refused() -> None:
    """More than MAX_VERTICES vertices is an error, not a slow plan."""
    t = np.linspace(0, 2 * np.pi, MAX_VERTICES + 1, endpoint=False)
    with pytest.raises(InvalidPart, match="at most"):
        make_part("circle", np.c_[np.cos(t), np.sin(t)])


def test_empty_name_is_refused() -> None:
    """A part needs a name: plans and logs refer to it."""
    with pytest.raises(InvalidPart, match="name"):
        make_part(" ", [[0, 0], [1, 0], [0, 1]])


@given(
    st.lists(
        st.tuples(st.floats(-100, 100), st.floats(-100, 100)), min_size=3, max_size=30
    )
)
def test_random_point_sets_either_validate_or_raise_invalid_part(points) -> None:
    """No input crashes: it is a valid part (com strictly inside the hull) or InvalidPart."""
    try:
        p = make_part("h", points)
    except InvalidPart:
        return
    hp = p.hull_points
    e = np.roll(hp, -1, axis=0) - hp
    inward = np.stack([-e[:, 1], e[:, 0]], axis=1)
    assert np.all(np.einsum("ij,ij->i", p.com - hp, inward) > 0)


def test_equal_parts_hash_equal() -> None:
    """Parts with the same content are equal and hash alike (plan-cache keys)."""
    a = make_part("t", [[0, 0], [10, 0], [0, 5]])
    b = make_part("t", [[0, 0], [10, 0], [0, 5]])
    c = make_part("t", [[0, 0], [10, 0], [0, 6]])
    assert a == b and hash(a) == hash(b)
    assert a != c
