"""Random parts for the property tests of planning (a Hypothesis strategy, no tests).

:func:`star_polygons`: star-shaped polygons around the origin, the shape the pose, 1JOC
and Peshkin tests draw (each with its own vertex count and radii).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import reject
from hypothesis import strategies as st

from planning.errors import InvalidPart
from planning.part import Part, make_part


@st.composite
def star_polygons(
    draw: st.DrawFn,
    *,
    vertices: tuple[int, int] = (3, 6),
    radius_mm: tuple[float, float] = (8.0, 50.0),
    drawn_com: bool = False,
) -> Part:
    """Random star-shaped polygons: ``vertices`` (min, max) distinct angles, sorted, each
    at a radius in ``radius_mm`` (min, max) from the origin; a polygon ``make_part``
    refuses is rejected. The centre of mass is the area's, or with ``drawn_com`` half
    the time a random convex combination of the vertices (inside the hull)."""
    n = draw(st.integers(*vertices))
    ang = sorted(draw(st.lists(st.floats(0.0, 2 * math.pi, exclude_max=True),
                               min_size=n, max_size=n, unique=True)))
    rad = draw(st.lists(st.floats(*radius_mm), min_size=n, max_size=n))
    pts = np.array([[r * math.cos(a), r * math.sin(a)] for a, r in zip(ang, rad, strict=True)])
    com = None
    if drawn_com and draw(st.booleans()):
        w = np.array(draw(st.lists(st.floats(0.05, 1.0), min_size=n, max_size=n)))
        com = (w / w.sum()) @ pts
    try:
        return make_part("random", pts, com=com)
    except InvalidPart:
        reject()
        raise  # pragma: no cover
