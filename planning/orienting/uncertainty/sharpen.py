"""Tighter action-range limits than the independence assumption (thesis §6.6, issue item 7).

The thesis bounds the action from state ``i`` to a resting-range limit at transition
vertex ``t`` as if the start edge's orientation and the vertex were independent:
``(theta*_t +- delta_t) - (theta_i -+ epsilon_i)``. When ``t`` is an endpoint of the
start edge itself (transitions to the adjacent edges, and back to the same edge) the
two share that vertex, and the bound is loose (§6.6). Here the deviation

    Delta = (theta*_t' - theta*_t) - (theta_i' - theta_i)
          = -[angle(s' - c') - angle(s - c)] + [angle(o' - s') - angle(o - s)]   (t = a)

(``s`` the shared vertex, ``o`` the other endpoint of edge i; for ``t = b`` the edge
vector is ``s' - o'``, same deviation) is bounded jointly. For a fixed ``s'`` the other
endpoint and the centre of mass vary independently in their discs, and the angle of a
vector to a point in a disc of radius r at distance d varies by exactly
``+- asin(r / d)``, so

    Delta(s') in center(s') +- [asin(r_c / |s' - c|) + asin(r_v / |o - s'|)].

The outer optimum over ``s'`` in its disc is taken on a grid (points outside the disc
projected onto it, which never increases a distance to the disc), refined once around
the cells that can still hold the optimum (a cell whose value plus the Lipschitz
constant times its covering radius cannot beat the best value is dropped), and made
*sound* by adding the Lipschitz constant times the fine grid's covering radius. The
final bound is never looser than the independence bound (it is clipped to it). A plan
built on these ranges is therefore still guaranteed for every instance, and plans exist
for larger tolerances.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from planning.orienting.uncertainty.effects import ClassEffects

__all__ = ["shared_vertex_deviation"]

_GRID = 41
_REFINE = 9


def _turn(base: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Signed angle (rad) from the direction ``base`` (2,) to each row of ``v`` (k, 2)."""
    cross = base[0] * v[:, 1] - base[1] * v[:, 0]
    dot = base[0] * v[:, 0] + base[1] * v[:, 1]
    out: NDArray[np.float64] = np.arctan2(cross, dot)
    return out


def shared_vertex_deviation(fx: ClassEffects, edge: int, vertex: int) -> tuple[float, float]:
    """Sound range (deg) of ``Delta`` for start hull edge ``edge`` and its endpoint ``vertex``.

    Parameters
    ----------
    fx : ClassEffects
    edge : int
        Hull index of the start edge i (from hull vertex ``edge`` to ``edge + 1``).
    vertex : int
        Hull index of the transition vertex; must be ``edge`` or ``edge + 1`` (mod m).

    Returns
    -------
    (lo_deg, hi_deg)
        ``lo <= Delta <= hi`` for every instance; inside the independence bound
        ``+-(delta_t + epsilon_i)``.
    """
    tm = fx.tolerance
    m = fx.m
    if vertex % m not in (edge % m, (edge + 1) % m):
        raise ValueError(f"vertex {vertex} is not an endpoint of hull edge {edge}")
    r_v, r_c = tm.vertex_mm, tm.com_mm
    indep = float(fx.delta_deg[vertex % m] + fx.epsilon_deg[edge % m])
    if r_v == 0.0:
        return -indep, indep
    p = tm.hull_points
    c = tm.com
    s = p[vertex % m]
    o = p[(edge + 1) % m] if vertex % m == edge % m else p[edge % m]
    base_sc = s - c
    base_os = o - s

    def bounds(off: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(center - half, center + half) at offsets of s' (projected into its disc)."""
        norm = np.sqrt(np.einsum("ki,ki->k", off, off))[:, None]
        off = np.where(norm > r_v, off * (r_v / np.maximum(norm, 1e-300)), off)
        sp = s + off
        to_s = sp - c
        to_o = o - sp
        rho_c = np.sqrt(np.einsum("ki,ki->k", to_s, to_s))
        rho_o = np.sqrt(np.einsum("ki,ki->k", to_o, to_o))
        center = _turn(base_os, to_o) - _turn(base_sc, to_s)
        half = np.arcsin(np.minimum(r_c / rho_c, 1.0)) + np.arcsin(np.minimum(r_v / rho_o, 1.0))
        return center - half, center + half

    # Lipschitz constant (rad/mm) of center +- half over the disc of s'.
    pc = float(np.linalg.norm(s - c)) - r_v
    po = float(np.linalg.norm(o - s)) - r_v
    lip = 1.0 / pc + 1.0 / po
    lip += r_c / (pc * math.sqrt(max(pc * pc - r_c * r_c, 1e-300)))
    lip += r_v / (po * math.sqrt(max(po * po - r_v * r_v, 1e-300)))

    # Coarse grid: every disc point is within h / sqrt(2) of a grid point's projection.
    g = np.linspace(-r_v, r_v, _GRID)
    h = float(g[1] - g[0])
    gx, gy = np.meshgrid(g, g)
    cells = np.stack([gx.ravel(), gy.ravel()], axis=1)
    lo_c, hi_c = bounds(cells)
    slack = lip * h / math.sqrt(2.0)
    # One branch-and-bound level: only cells whose bound can beat the best value found
    # are refined on a finer grid (the bound of a pruned cell is below that value).
    fine = np.linspace(-0.5 * h, 0.5 * h, _REFINE)
    fx_, fy_ = np.meshgrid(fine, fine)
    sub = np.stack([fx_.ravel(), fy_.ravel()], axis=1)
    slack_f = lip * (fine[1] - fine[0]) / math.sqrt(2.0)
    keep_hi = cells[hi_c + slack >= hi_c.max()]
    keep_lo = cells[lo_c - slack <= lo_c.min()]
    _, hi_f = bounds((keep_hi[:, None, :] + sub[None, :, :]).reshape(-1, 2))
    lo_f, _ = bounds((keep_lo[:, None, :] + sub[None, :, :]).reshape(-1, 2))
    hi = math.degrees(max(float(hi_f.max()), float(hi_c.max())) + slack_f)
    lo = math.degrees(min(float(lo_f.min()), float(lo_c.min())) - slack_f)
    return max(lo, -indep), min(hi, indep)
