"""Support points under a part: the uniform support pressure of §4.1 as a point grid.

The thesis's quasi-static mechanics assume uniform pressure between part and belt, so
the centre of friction is the centre of mass. :func:`support_grid` discretises that
pressure as equal loads on a grid over the part's real footprint: the analytic limits
(:mod:`planning.mechanics.limits`) integrate the support friction over it, and the MuJoCo
twin stands the part on one small sphere per point, so both see the same distribution.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from numpy.typing import NDArray

from planning.part import Part

__all__ = ["support_grid"]


def support_grid(
    part: Part, count: int = 50, *, inset_mm: float = 1.0
) -> NDArray[np.float64]:
    """Support points on the part's real footprint.

    A square grid clipped to the outline (so a nonconvex part stands on its real
    footprint, not on its hull), with spacing chosen so that k is close to
    ``count``, then shifted so that its mean is exactly the centre of mass: with
    equal load on every point the centre of friction is then the centre of mass,
    as the thesis assumes (§4.1). A sliver with fewer than 3 grid points falls back
    to points just inside the hull's vertices.

    Parameters
    ----------
    part : Part
    count : int
        About how many points.
    inset_mm : float, keyword-only
        The grid keeps this far inside the outline (the twin's support-sphere radius),
        unless that leaves less than 5 % of the area.

    Returns
    -------
    ndarray, shape (k, 2), mm
        Relative to the centre of mass; their mean is 0.
    """
    outline = shapely.Polygon(part.vertices)
    if not outline.is_valid:
        outline = outline.buffer(0)
    inner = outline.buffer(-inset_mm)
    if inner.is_empty or inner.area < 0.05 * outline.area:
        inner = outline
    minx, miny, maxx, maxy = inner.bounds
    spacing = math.sqrt(inner.area / count)
    pts = np.empty((0, 2))
    for _ in range(12):
        xs = np.arange(minx + spacing / 2, maxx, spacing)
        ys = np.arange(miny + spacing / 2, maxy, spacing)
        gx, gy = np.meshgrid(xs, ys)
        cand = np.column_stack([gx.ravel(), gy.ravel()])
        inside = shapely.contains_xy(inner, cand[:, 0], cand[:, 1])
        pts = cand[inside]
        if len(pts) >= 3 and abs(len(pts) - count) <= max(3, count // 10):
            break
        spacing *= math.sqrt(max(len(pts), 1) / count)
    if len(pts) < 3:  # a sliver: fall back to points along the outline's skeleton
        pts = np.asarray(part.hull_points, dtype=np.float64) * 0.9 + 0.1 * part.com
    pts = pts + (part.com - pts.mean(axis=0))
    return np.asarray(pts - part.com, dtype=np.float64)
