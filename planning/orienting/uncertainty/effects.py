"""Effects of shape uncertainty on one edge or vertex (thesis §6.2, §6.4.1).

All bounds here hold for *every* instance of the class (they are sound), and the
first two are attained:

* **Edge orientation.** The direction of instance edge ``a'b'`` differs from the
  nominal one by at most ``epsilon = asin(2 r_v / l)`` (the inner common tangents of
  the two vertex discs), so the resting orientation ``theta = -atan2(b' - a')`` lies in
  ``theta_nominal +- epsilon``.
* **Transition vertices.** A resting-range limit is a radius maximum: the orientation
  ``theta* = -90 - atan2(v_t' - c')`` at which the transition vertex ``v_t`` lies
  straight below the centre of mass. The direction of ``v_t' - c'`` varies by at most
  ``delta = asin((r_v + r_c) / |v_t - c|)``, so the limit lies in ``theta*_nominal +- delta``.
* **Diameter.** The thesis gives ``d +- 2 r_v``. That holds for vertices that project
  inside the resting edge, but a vertex that overhangs the edge sees the tilted edge
  line amplified by its lever arm. :func:`class_effects` therefore bounds the height of
  each vertex above the instance edge line exactly, over every line through both
  vertex discs of the edge (direction ``beta`` in ``[-epsilon, epsilon]``, offset
  constrained by both discs) plus the vertex's own disc. The diameter range is
  ``[max_k min h_k, max_k max h_k]``: the upper end is attained, the lower end is a
  sound bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planning.orienting.uncertainty.tolerance import ToleranceModel

__all__ = ["ClassEffects", "class_effects", "sinusoid_range"]


@dataclass(frozen=True, slots=True, eq=False)
class ClassEffects:
    """Per-edge and per-vertex bounds of a variational class (hull order).

    Hull edge k runs from hull vertex k to hull vertex k+1, counter-clockwise.

    Attributes
    ----------
    tolerance : ToleranceModel
    edges : tuple of (int, int)
        Hull edges as indices into the part's vertices.
    length_mm : ndarray, shape (m,)
    theta_deg : ndarray, shape (m,)
        Nominal flush orientation of each hull edge, in [0, 360).
    epsilon_deg : ndarray, shape (m,)
        Half-width of the edge orientation range.
    diameter_mm : ndarray, shape (m,)
        Nominal height of the part resting on the edge.
    diameter_lo_mm, diameter_hi_mm : ndarray, shape (m,)
        Bounds of the instance diameter on the edge.
    vertex_angle_deg : ndarray, shape (m,)
        Direction of ``v_k - com`` unwrapped so that it increases with k, from
        ``atan2`` of hull vertex 0 (total turn 360).
    peak_deg : ndarray, shape (m,)
        Nominal radius-maximum orientation ``-90 - atan2(v_k - com)`` of hull vertex k,
        in [0, 360).
    delta_deg : ndarray, shape (m,)
        Half-width of the range of that orientation over the class.
    """

    tolerance: ToleranceModel
    edges: tuple[tuple[int, int], ...]
    length_mm: NDArray[np.float64]
    theta_deg: NDArray[np.float64]
    epsilon_deg: NDArray[np.float64]
    diameter_mm: NDArray[np.float64]
    diameter_lo_mm: NDArray[np.float64]
    diameter_hi_mm: NDArray[np.float64]
    vertex_angle_deg: NDArray[np.float64]
    peak_deg: NDArray[np.float64]
    delta_deg: NDArray[np.float64]

    @property
    def m(self) -> int:
        """Number of hull edges (= hull vertices)."""
        return len(self.edges)


def sinusoid_range(
    a: NDArray[np.float64], b: NDArray[np.float64], lo_rad: float, hi_rad: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Min and max of ``a cos(beta) + b sin(beta)`` over ``beta`` in [lo, hi] (vectorised).

    ``hi - lo`` must be below pi.
    """
    r = np.hypot(a, b)
    g = np.arctan2(b, a)  # peak of the sinusoid
    ends = np.stack(
        [a * math.cos(lo_rad) + b * math.sin(lo_rad), a * math.cos(hi_rad) + b * math.sin(hi_rad)]
    )
    mid = 0.5 * (lo_rad + hi_rad)
    half = 0.5 * (hi_rad - lo_rad)

    def inside(x: NDArray[np.float64]) -> NDArray[np.bool_]:
        d = np.abs(np.mod(x - mid + math.pi, 2 * math.pi) - math.pi)
        out: NDArray[np.bool_] = d <= half
        return out

    hi = np.where(inside(g), r, ends.max(axis=0))
    lo = np.where(inside(g + math.pi), -r, ends.min(axis=0))
    return lo, hi


def class_effects(tm: ToleranceModel) -> ClassEffects:
    """Compute the bounds of §6.2 for every hull edge and vertex of a class."""
    p = tm.hull_points
    c = tm.com
    r_v, r_c = tm.vertex_mm, tm.com_mm
    m = len(p)
    e = np.roll(p, -1, axis=0) - p
    length = np.linalg.norm(e, axis=1)
    theta = np.mod(-np.degrees(np.arctan2(e[:, 1], e[:, 0])), 360.0)
    eps = np.arcsin(np.minimum(2.0 * r_v / length, 1.0))

    d_nom = np.empty(m)
    d_lo = np.empty(m)
    d_hi = np.empty(m)
    for k in range(m):
        t = e[k] / length[k]
        n_in = np.array([-t[1], t[0]])
        rel = p - p[k]
        x = rel @ t
        y = rel @ n_in
        ek = float(eps[k])
        lk = float(length[k])
        # beta in [0, eps]: max Y cos - X sin + r_v; min Y cos - (X - l) sin - 2 r_v
        # beta in [-eps, 0]: max Y cos - (X - l) sin + r_v; min Y cos - X sin - 2 r_v
        _, hi_pos = sinusoid_range(y, -x, 0.0, ek)
        _, hi_neg = sinusoid_range(y, -(x - lk), -ek, 0.0)
        lo_pos, _ = sinusoid_range(y, -(x - lk), 0.0, ek)
        lo_neg, _ = sinusoid_range(y, -x, -ek, 0.0)
        h_hi = np.maximum(hi_pos, hi_neg) + 2.0 * r_v
        h_lo = np.minimum(lo_pos, lo_neg) - 2.0 * r_v
        others = np.ones(m, dtype=bool)
        others[[k, (k + 1) % m]] = False
        d_nom[k] = float(np.max(y))
        d_hi[k] = float(np.max(h_hi[others]))
        d_lo[k] = float(np.max(h_lo[others]))

    q = p - c
    ang = np.degrees(np.arctan2(q[:, 1], q[:, 0]))
    ang = ang[0] + np.concatenate([[0.0], np.cumsum(np.mod(np.diff(ang), 360.0))])
    peak = np.mod(-90.0 - ang, 360.0)
    dist = np.linalg.norm(q, axis=1)
    delta = np.degrees(np.arcsin(np.minimum((r_v + r_c) / dist, 1.0)))
    return ClassEffects(
        tolerance=tm,
        edges=tm.part.hull_edges,
        length_mm=length,
        theta_deg=theta,
        epsilon_deg=np.degrees(eps),
        diameter_mm=d_nom,
        diameter_lo_mm=d_lo,
        diameter_hi_mm=d_hi,
        vertex_angle_deg=ang,
        peak_deg=peak,
        delta_deg=delta,
    )
