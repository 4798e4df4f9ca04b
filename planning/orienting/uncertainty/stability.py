"""Shrunken and expanded stability regions, and the edge classification (thesis §6.3).

An instance edge ``a'b'`` (unit direction ``t'``) is stable when its centre of mass
``c'`` projects strictly inside it: ``(c' - a') . t' > 0`` and ``(b' - c') . t' > 0``.
Since ``|(c' - a') . t' - (c - a) . t'| <= r_v + r_c`` and ``t'`` turns by at most
``epsilon`` (§6.2), with ``m = r_v + r_c`` and ``t1, t2`` the extreme directions:

* the edge is **always stable** when ``(c - a) . t_s > m`` and ``(b - c) . t_s > m`` for
  both extremes (for ``epsilon < 90`` deg the minimum over the arc of directions is at
  an end, so the two extremes stand for every direction in between);
* it is **always unstable** when ``(c - a) . t_s <= -m`` for both extremes or
  ``(b - c) . t_s <= -m`` for both: no instance can then project inside;
* otherwise it is **sometimes stable** (conservatively: the test is sufficient for the
  two definite classes, never the other way round).

These are the thesis's conservative regions (Fig. 6.7) written as half-planes in the
nominal centre of mass: the *shrunken stability region* is the polygon eroded by
``r_v`` intersected with the four inner half-planes (the lines ``e'``, ``n_cw^max`` and
``n_ccw^min`` moved inward by ``r_c``), the *expanded stability region* the polygon
dilated by ``r_v`` intersected with the unions of the outer half-planes. The regions
are returned as shapely polygons for plots and reports; the classification uses the
inequalities themselves.

An edge that is not always stable may let the part roll off it over vertex ``a``
(onto the previous hull edge) when ``(c - a) . t_s <= m`` for some extreme, over ``b``
(onto the next) when ``(b - c) . t_s <= m``. An always-unstable edge can only roll one
way: the class is connected, the roll direction can only change by passing through a
stable instance. That fixes the transition vertices of a class with one qualitative
shape (see :mod:`planning.orienting.uncertainty.qualitative`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from planning.orienting.uncertainty.effects import ClassEffects

__all__ = [
    "ROLL_NEXT",
    "ROLL_PREVIOUS",
    "EdgeStability",
    "Stability",
    "stability_regions",
]

#: Roll directions of an unstable edge: onto the previous / next hull edge.
ROLL_PREVIOUS = -1
ROLL_NEXT = 1


class Stability(enum.Enum):
    """Classification of a hull edge over a variational class (§6.3)."""

    ALWAYS = "always stable"
    NEVER = "always unstable"
    SOMETIMES = "sometimes stable"


@dataclass(frozen=True, slots=True, eq=False)
class EdgeStability:
    """Stability of one hull edge over the class.

    Attributes
    ----------
    hull_index : int
    edge : (int, int)
        Indices into the part's vertices, counter-clockwise.
    stability : Stability
    nominal_stable : bool
        Stable for the nominal shape.
    rolls : frozenset of int
        Directions (``ROLL_PREVIOUS``, ``ROLL_NEXT``) in which some instance on which the
        edge is unstable rolls off it; empty for an always-stable edge.
    shrunken_region : shapely Polygon
        Nominal centre-of-mass locations for which the edge is always stable.
    expanded_region : shapely Polygon
        Nominal centre-of-mass locations for which the edge may be stable.
    margin_in_mm : float
        Smallest slack of the always-stable inequalities (positive: always stable).
    margin_out_mm : float
        Slack of the may-be-stable test (positive: may be stable).
    """

    hull_index: int
    edge: tuple[int, int]
    stability: Stability
    nominal_stable: bool
    rolls: frozenset[int]
    shrunken_region: BaseGeometry
    expanded_region: BaseGeometry
    margin_in_mm: float
    margin_out_mm: float


def _halfplane(
    point: NDArray[np.float64], normal: NDArray[np.float64], offset: float, size: float
) -> BaseGeometry:
    """The half-plane {x : (x - point) . normal >= offset}, clipped to a large square."""
    n = normal / np.linalg.norm(normal)
    base = point + offset * n
    t = np.array([-n[1], n[0]])
    pts = [base - size * t, base + size * t, base + size * t + size * n, base - size * t + size * n]
    return shapely.Polygon(pts)


def stability_regions(fx: ClassEffects) -> tuple[EdgeStability, ...]:
    """Classify every hull edge of a class as always, never or sometimes stable (§6.3)."""
    tm = fx.tolerance
    p = tm.hull_points
    c = tm.com
    r_v, r_c = tm.vertex_mm, tm.com_mm
    mg = r_v + r_c
    m = fx.m
    poly = shapely.Polygon(p)
    size = 20.0 * (tm.part.size_mm + mg + 1.0)
    inner = poly.buffer(-r_v, join_style="mitre") if r_v > 0 else poly
    outer = poly.buffer(r_v, join_style="mitre") if r_v > 0 else poly
    out: list[EdgeStability] = []
    for k in range(m):
        a, b = p[k], p[(k + 1) % m]
        phi = math.atan2(b[1] - a[1], b[0] - a[0])
        eps = math.radians(float(fx.epsilon_deg[k]))
        ts = [np.array([math.cos(phi + s * eps), math.sin(phi + s * eps)]) for s in (-1.0, 1.0)]
        a_side = [float((c - a) @ t) for t in ts]
        b_side = [float((b - c) @ t) for t in ts]
        t0 = (b - a) / np.linalg.norm(b - a)
        nominal = bool((c - a) @ t0 > 0 and (b - c) @ t0 > 0)
        margin_in = min(*a_side, *b_side) - mg
        margin_out = min(max(a_side), max(b_side)) + mg
        if margin_in > 0:
            cls = Stability.ALWAYS
        elif margin_out <= 0:
            cls = Stability.NEVER
        else:
            cls = Stability.SOMETIMES
        rolls: set[int] = set()
        if cls is not Stability.ALWAYS:
            if min(a_side) <= mg:
                rolls.add(ROLL_PREVIOUS)
            if min(b_side) <= mg:
                rolls.add(ROLL_NEXT)
        shrunk = inner
        for t in ts:
            shrunk = shrunk.intersection(_halfplane(a, t, mg, size))
            shrunk = shrunk.intersection(_halfplane(b, -t, mg, size))
        grown_a = _halfplane(a, ts[0], -mg, size).union(_halfplane(a, ts[1], -mg, size))
        grown_b = _halfplane(b, -ts[0], -mg, size).union(_halfplane(b, -ts[1], -mg, size))
        expanded = outer.intersection(grown_a).intersection(grown_b)
        out.append(
            EdgeStability(
                hull_index=k,
                edge=fx.edges[k],
                stability=cls,
                nominal_stable=nominal,
                rolls=frozenset(rolls),
                shrunken_region=shrunk,
                expanded_region=expanded,
                margin_in_mm=margin_in,
                margin_out_mm=margin_out,
            )
        )
    return tuple(out)
