"""Symmetric instances in a variational class (thesis §6.6).

A class whose nominal shape has a symmetric push-diameter function cannot be oriented
beyond that symmetry, and neither can a class that merely *contains* a symmetric
instance (the rectangle whose class holds a square with a centred centre of mass,
§6.6). Both are refused with :class:`~planning.errors.SymmetricClass`.

An instance with ``k``-fold rotational symmetry about its centre of mass ``p`` maps hull
vertex ``i`` to ``i + m/k``. It exists iff some ``p`` in the centre-of-mass disc and, for
every orbit ``i, i + s, ..., i + (k-1)s`` (``s = m/k``), points ``x`` with
``p + R^r (x - p)`` in the disc of vertex ``i + r s`` for all ``r``: i.e. the discs of
radius ``r_v`` about ``R^-r (v_{i+rs} - p)`` share a point, i.e. these centres have a
smallest enclosing circle of radius at most ``r_v``. The largest such radius over the
orbits is convex in ``p`` (a pointwise maximum of convex functions), so minimising it
over the disc (Nelder-Mead with an exact penalty, 2 variables) decides existence; a
Lipschitz bound rejects most orders without any search.
This detects rotational symmetry of the polygon; an instance whose push function is
periodic without the polygon being symmetric (possible with unstable edges) is not
detected here, but no plan is lost or wrongly promised: the action ranges are sound, so
the planners find no plan for such a class.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.optimize import minimize

from planning.orienting.uncertainty.tolerance import ToleranceModel

__all__ = ["SymmetricInstance", "symmetric_instance"]


@dataclass(frozen=True, slots=True)
class SymmetricInstance:
    """A witness: ``order``-fold symmetry about ``com_mm`` within the class."""

    order: int
    com_mm: tuple[float, float]
    slack_mm: float  # vertex_mm minus the largest enclosing radius (>= 0)


def _orbit_radius(p: NDArray[np.float64], v: NDArray[np.float64], k: int) -> float:
    m = len(v)
    s = m // k
    worst = 0.0
    for i in range(s):
        pts = []
        for r in range(k):
            a = -2.0 * math.pi * r / k
            q = v[(i + r * s) % m] - p
            pts.append(
                (math.cos(a) * q[0] - math.sin(a) * q[1], math.sin(a) * q[0] + math.cos(a) * q[1])
            )
        if k == 2:
            rad = 0.5 * math.dist(pts[0], pts[1])
        else:
            rad = float(shapely.minimum_bounding_radius(shapely.MultiPoint(pts)))
        worst = max(worst, rad)
    return worst


def symmetric_instance(tm: ToleranceModel) -> SymmetricInstance | None:
    """An instance with rotational symmetry about its centre of mass, or None."""
    v = tm.hull_points
    c = tm.com
    m = len(v)
    r_v, r_c = tm.vertex_mm, tm.com_mm
    scale = tm.part.size_mm
    for k in range(2, m + 1):
        if m % k:
            continue
        # Quick rejection: moving p by x moves every orbit point by at most 2|x| (the
        # enclosing radius is 1-Lipschitz in the points), so the largest radius over
        # the disc is at least its value at c minus 2 r_c.
        if _orbit_radius(c, v, k) - 2.0 * r_c > r_v * (1.0 + 1e-9) + 1e-12 * scale:
            continue

        def f(x: NDArray[np.float64], k: int = k) -> float:
            out = c + x
            excess = max(0.0, float(np.linalg.norm(x)) - r_c)
            return _orbit_radius(out, v, k) + 10.0 * excess

        res = minimize(
            f,
            np.zeros(2),
            method="Nelder-Mead",
            options={"xatol": 1e-9 * scale, "fatol": 1e-12 * scale, "maxiter": 2000},
        )
        x = res.x
        nx = float(np.linalg.norm(x))
        if nx > r_c:
            x = x / nx * r_c if nx > 0 else x
        radius = _orbit_radius(c + x, v, k)
        if radius <= r_v * (1.0 + 1e-9) + 1e-12 * scale:
            p = c + x
            return SymmetricInstance(
                order=k, com_mm=(float(p[0]), float(p[1])), slack_mm=r_v - radius
            )
    return None
