"""Push-align mechanics: radius function, stable edges, catch, resting and action ranges.

A catch (the part drifting on the belt into the fence, thesis §4.1.1 / §5.2.1) is a
linear normal push by a frictionless fence: the part turns in the direction that lowers
its *radius* (the height of the centre of mass above the fence) until a stable edge lies
flush on the fence. Everything here is exact: it is derived from the minima and maxima of
the piecewise-sinusoidal radius function (§5.2.3), never from a numeric descent.

Frames (the plan contract): a part point p is at ``R(theta) (p - com) + t``; the fence
is y = 0 and the part lies above it. With ``q = p - com``, the height of q above the
centre of mass is ``q_x sin(theta) + q_y cos(theta)``, so

    radius(theta) = -min over hull vertices of (q_x sin(theta) + q_y cos(theta)).

Hull edge k runs from hull vertex k to hull vertex k+1 (counter-clockwise) and is flush on
the fence at ``theta_k = -atan2(e_y, e_x)``; hull vertex k touches the fence for theta in
``[theta_k, theta_{k-1}]``, where ``radius = |q_k| cos(theta - theta*_k)`` peaks at
``theta*_k = -90 - atan2(q_k)``.

Edge classes (§5.2.1). Let ``s`` be the distance along edge (i, j) from i to the foot of
the perpendicular from the centre of mass, ``L`` the edge length:

* **stable**: ``tol < s < L - tol`` (the com projects strictly inside the edge): a
  local minimum of the radius function, a resting state;
* **metastable**: ``|s| <= tol`` or ``|s - L| <= tol`` (the com projects onto a vertex);
* **unstable**: otherwise.

The tolerance is ``tol = METASTABLE_REL_TOL * part.size_mm`` unless given. The same
tolerance merges rounding kinks: a hull vertex within ``tol`` of the chord of its
neighbours (a midpoint typed a hair off a straight side) does not split the side, so
the side is one *flat*, classified as a whole: the hull edge under the centre of mass
names it and gets its class (a stable flat is one state), the flat's other hull edges
count as unstable. Without this a com
right above such a kink would make both halves metastable and the part would never rest
on its flat side.

**Metastable edges** (documented decision). At a metastable orientation the radius is
stationary on one side only and keeps decreasing through it, so the slightest disturbance
(belt vibration, or the deliberate perturbing rotation of §5.2.1) carries the part on to
the next stable edge in the descending direction. celld therefore:

1. never makes a metastable edge a :class:`~planning.orienting.model.StableState` (no plan can rely
   on one, no goal is one);
2. lets the catch pass through it: the resting range of the stable edge beyond it covers
   the metastable edge's approach, so resting ranges still partition the circle;
3. puts an action-range boundary wherever ``theta + alpha`` meets a metastable orientation
   (as at a radius maximum), so no representative action (the middle of a range) lands
   the part on one, and an action range never straddles a metastable edge's *approach*
   (the orientations from which an ideal catch would stop on it).

In the ideal frictionless model a catch from the approach does stop on the metastable
edge (its centre of mass balanced over a vertex), so pass-through is exact only for a
station that perturbs the part, as §5.2.1 proposes: after a catch that may have ended on
a metastable edge, a small rotation in ``MetastableEdge.roll_sign`` direction (and a
catch) rolls it on to ``MetastableEdge.state``. :func:`metastable_edges` gives, per
metastable edge, its orientation, approach, roll direction and the state it rolls on to,
for the station and for planners that want to avoid the approaches altogether.

Exactly at a radius maximum (a set of measure zero) the outcome is undefined; the
functions here return the state whose resting range starts there (counter-clockwise side).
"""

from __future__ import annotations

import contextlib
import enum
import functools
import gc
import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planning.errors import InvalidParameters, InvalidPart
from planning.orienting.model import ACTION_MAX_DEG, ActionRange, ActionRangeTable
from planning.part import Part

__all__ = [
    "DIAMETER_REL_TOL",
    "METASTABLE_REL_TOL",
    "SYMMETRY_TOL_DEG",
    "EdgeClass",
    "MetastableEdge",
    "PushAlign",
    "action_range_table",
    "action_ranges",
    "catch",
    "catch_state",
    "classify_edges",
    "diameter_function",
    "metastable_edges",
    "metastable_orientations",
    "push_align",
    "push_diameter_function",
    "push_diameter_period_deg",
    "push_function",
    "push_period_deg",
    "radius_function",
    "resting_ranges",
    "stable_orientations",
    "symmetry_shift",
]

_log = logging.getLogger(__name__)

#: Metastable tolerance, relative to ``Part.size_mm``: the com's projection within this
#: distance of an edge's end makes the edge metastable.
METASTABLE_REL_TOL = 1e-9
#: Angles (stable orientations, radius maxima) closer than this are equal when comparing
#: push functions for symmetry or between parts. Outlines come from drawings and CAD
#: exports rounded to a micrometre or so: a regular pentagon of 25 mm radius given to
#: 0.001 mm has push-function steps 0.003 deg apart, and no fence can act on a difference
#: that small, so treating it as symmetric (orienting up to symmetry) is the honest call.
SYMMETRY_TOL_DEG = 1e-2
#: Diameters within this fraction of the part size are equal (push-diameter symmetry);
#: 1e-5 is 0.25 um on a 25 mm part, far below any curtain's resolution.
DIAMETER_REL_TOL = 1e-5


class EdgeClass(enum.Enum):
    """Mechanical class of a hull edge (§5.2.1)."""

    STABLE = "stable"
    UNSTABLE = "unstable"
    METASTABLE = "metastable"


@dataclass(frozen=True, slots=True, eq=False)
class PushAlign:
    """The push-align mechanics of one part, computed once (see :func:`push_align`).

    States are sorted by resting orientation. Arrays are read-only.

    Attributes
    ----------
    part : Part
    edge_theta_deg : ndarray, shape (m,), deg
        Orientation in [0, 360) at which hull edge k (``part.hull_edges[k]``) is flush.
    edge_class : tuple of EdgeClass, length m
        Class of each hull edge.
    stable_hull_edge : ndarray of int, shape (n,)
        Hull-edge index of each stable state, sorted by ``theta_deg``.
    theta_deg : ndarray, shape (n,), deg
        Resting orientations in [0, 360), ascending.
    resting_lo_deg, resting_hi_deg : ndarray, shape (n,), deg
        Resting range (lo, hi) of each state, ``lo < theta < hi``, bounded by the
        neighbouring radius maxima; ``hi[k] == lo[k + 1]`` (mod 360).
    radius_mm : ndarray, shape (n,), mm
        Height of the centre of mass above the fence at rest.
    diameter_mm : ndarray, shape (n,), mm
        Height of the resting part above the fence.
    metastable_deg : ndarray, shape (k,), deg
        Orientations in [0, 360) at which a metastable edge is flush, ascending.
    """

    part: Part
    edge_theta_deg: NDArray[np.float64]
    edge_class: tuple[EdgeClass, ...]
    stable_hull_edge: NDArray[np.int64]
    theta_deg: NDArray[np.float64]
    resting_lo_deg: NDArray[np.float64]
    resting_hi_deg: NDArray[np.float64]
    radius_mm: NDArray[np.float64]
    diameter_mm: NDArray[np.float64]
    metastable_deg: NDArray[np.float64]
    # sorted radius maxima in [0, 360) and the state whose range starts at each
    _max_sorted_deg: NDArray[np.float64]
    _max_state: NDArray[np.int64]
    # contact lookup: sorted flush orientations and the hull vertex touching from there
    _contact_deg: NDArray[np.float64]
    _contact_vertex: NDArray[np.int64]
    # metastable edges in metastable_deg order: their hull edge and roll direction
    _meta_hull_edge: NDArray[np.int64]
    _meta_sign: NDArray[np.int64]

    @property
    def n_states(self) -> int:
        return int(self.theta_deg.shape[0])

    @property
    def edges(self) -> tuple[tuple[int, int], ...]:
        """Stable edges as (i, j) indices into ``part.vertices``, in state order."""
        he = self.part.hull_edges
        return tuple(he[int(k)] for k in self.stable_hull_edge)

    @property
    def maxima_deg(self) -> NDArray[np.float64]:
        """Radius maxima (resting-range boundaries) in [0, 360), ascending."""
        return self._max_sorted_deg

    # -- evaluation -----------------------------------------------------------------

    def radius(self, theta_deg: ArrayLike) -> NDArray[np.float64]:
        """Radius function (mm) at orientations ``theta_deg`` (any shape)."""
        return _radius_at(
            self.part.hull_points - self.part.com,
            self._contact_deg,
            self._contact_vertex,
            np.asarray(theta_deg, dtype=np.float64),
        )

    def state_of(self, theta_deg: ArrayLike) -> NDArray[np.int64]:
        """Index of the state a catch from ``theta_deg`` ends in (any shape)."""
        x = _mod360(np.asarray(theta_deg, dtype=np.float64))
        pos = np.searchsorted(self._max_sorted_deg, x, side="right") - 1
        out: NDArray[np.int64] = self._max_state[pos]
        return out

    def push(self, theta_deg: ArrayLike) -> NDArray[np.float64]:
        """Push function, unwrapped: ``theta`` plus the signed rotation of the catch.

        A monotone non-decreasing step function of ``theta`` with
        ``push(theta + 360) == push(theta) + 360``.
        """
        th = np.asarray(theta_deg, dtype=np.float64)
        s = self.state_of(th)
        lo = self.resting_lo_deg[s]
        # shift theta into [lo, lo + 360) of its state, then move to the state's theta
        wraps = np.floor((th - lo) / 360.0)
        out: NDArray[np.float64] = self.theta_deg[s] + 360.0 * wraps
        return out


def _mod360(x: ArrayLike) -> NDArray[np.float64]:
    """``x`` mod 360 in [0, 360): ``np.mod`` returns 360.0 for tiny negative inputs."""
    r = np.mod(np.asarray(x, dtype=np.float64), 360.0)
    out: NDArray[np.float64] = np.where(r >= 360.0, r - 360.0, r)
    return out


def _radius_at(
    q: NDArray[np.float64],
    contact_deg: NDArray[np.float64],
    contact_vertex: NDArray[np.int64],
    theta_deg: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Radius at ``theta_deg`` from the contact vertex found by binary search: exact, and
    O(log m) per angle instead of a min over all m vertices."""
    pos = np.searchsorted(contact_deg, _mod360(theta_deg), side="right") - 1  # -1: last
    k = contact_vertex[pos]
    rad = np.deg2rad(theta_deg)
    out: NDArray[np.float64] = -(q[k, 0] * np.sin(rad) + q[k, 1] * np.cos(rad))
    return out


def _check_theta(theta_deg: ArrayLike) -> NDArray[np.float64]:
    th = np.asarray(theta_deg, dtype=np.float64)
    if not np.all(np.isfinite(th)):
        raise InvalidParameters("theta_deg: expected finite angles")
    return th


def _edge_geometry(
    p: NDArray[np.float64], com: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """For a convex CCW polygon ``p``: per edge k (p[k] -> p[k+1]) the flush orientation
    (deg, [0, 360)), the distance s from p[k] to the com's foot and the length; per
    vertex the orientation (deg, [0, 360)) at which its radius peaks."""
    q = p - com
    e = np.roll(p, -1, axis=0) - p
    length = np.hypot(e[:, 0], e[:, 1])
    beta = np.degrees(np.arctan2(e[:, 1], e[:, 0]))
    theta_edge = _mod360(-beta)
    s = np.einsum("ij,ij->i", -q, e) / length
    peak = _mod360(-90.0 - np.degrees(np.arctan2(q[:, 1], q[:, 0])))
    return theta_edge, s, length, peak


def _corners(p: NDArray[np.float64], tol: float) -> NDArray[np.bool_]:
    """Hull vertices farther than ``tol`` from the chord of their neighbours.

    The others are rounding kinks in a straight side (a midpoint typed 1e-14 mm off the
    line); the side is one flat to the part, whatever the kink's side of the line. Kinks
    are removed a few at a time, never two neighbours at once, so two nearly coincident
    vertices that together make a real corner keep one of them.
    """
    idx = np.arange(p.shape[0])
    while idx.size > 3:
        c = p[idx]
        prev, nxt = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
        chord = nxt - prev
        cl = np.hypot(chord[:, 0], chord[:, 1])
        cross = chord[:, 0] * (c[:, 1] - prev[:, 1]) - chord[:, 1] * (c[:, 0] - prev[:, 0])
        kink = np.abs(cross) / np.where(cl > 0.0, cl, 1.0)
        cand = kink <= tol
        if not cand.any():
            break
        rank = np.empty(idx.size, dtype=np.int64)
        rank[np.lexsort((np.arange(idx.size), kink))] = np.arange(idx.size)
        drop = (
            cand
            & (~np.roll(cand, 1) | (rank < np.roll(rank, 1)))
            & (~np.roll(cand, -1) | (rank < np.roll(rank, -1)))
        )
        if idx.size - int(drop.sum()) < 3:
            break
        idx = idx[~drop]
    keep = np.zeros(p.shape[0], dtype=np.bool_)
    keep[idx] = True
    return keep


def _classes(s: NDArray[np.float64], length: NDArray[np.float64], tol: float) -> NDArray[np.int8]:
    """0 stable, 1 unstable, 2 metastable."""
    meta = (np.abs(s) <= tol) | (np.abs(s - length) <= tol)
    stable = (s > tol) & (s < length - tol)
    out = np.ones(s.shape, dtype=np.int8)
    out[stable] = 0
    out[meta] = 2
    return out


def _snap(x: NDArray[np.float64], tol: float) -> NDArray[np.float64]:
    """Give values within ``tol`` of their sorted neighbour one common value.

    Congruent states' diameters differ by rounding (1e-14 mm); snapped, they produce
    the same curtain reading even when a beam lies exactly at that height, so rounding
    never breaks a part's push-diameter symmetry.
    """
    if x.size < 2:
        return x.copy()
    order = np.argsort(x, kind="stable")
    xs = x[order]
    new_group = np.r_[True, np.diff(xs) > tol]
    starts = np.flatnonzero(new_group)
    means = np.add.reduceat(xs, starts) / np.diff(np.r_[starts, xs.size])
    out = np.empty_like(x)
    out[order] = means[np.cumsum(new_group) - 1]
    return out


_CLASS_OF_CODE = (EdgeClass.STABLE, EdgeClass.UNSTABLE, EdgeClass.METASTABLE)


_G = TypeVar("_G", bound=np.generic)


def _frozen(a: NDArray[_G]) -> NDArray[_G]:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _name_flats(
    hull: NDArray[np.float64],
    kept: NDArray[np.int64],
    s: NDArray[np.float64],
    length: NDArray[np.float64],
    codes: NDArray[np.int8],
    tol: float,
) -> NDArray[np.int64]:
    """The hull edge that names each flat: itself when the flat is one hull edge; on a
    flat of several, the one under the com's foot (metastable: the one at the vertex the
    com is over)."""
    m_hull, m = hull.shape[0], kept.size
    named = kept.astype(np.int64).copy()
    spans = (np.roll(kept, -1) - kept) % m_hull
    if m == m_hull:
        return named
    for a in np.flatnonzero(spans > 1).tolist():
        start = int(kept[a])
        subs = [(start + u) % m_hull for u in range(int(spans[a]))]
        d = (hull[(start + int(spans[a])) % m_hull] - hull[start]) / length[a]
        ends = [float((hull[(k + 1) % m_hull] - hull[start]) @ d) for k in subs]
        starts = [0.0, *ends[:-1]]
        # slivers (rounding-sized sub-edges) never name a flat
        real = [k for k, b, e in zip(subs, starts, ends, strict=True) if e - b > tol] or subs
        foot = float(s[a])
        if codes[a] == 2 and abs(foot - length[a]) < abs(foot):
            named[a] = real[-1]
        elif codes[a] == 2:
            named[a] = real[0]
        else:
            named[a] = next(
                (k for k, e in zip(subs, ends, strict=True) if foot < e and k in real), real[-1]
            )
    return named


@functools.lru_cache(maxsize=512)
def _push_align_cached(part: Part, tol_mm: float) -> PushAlign:
    hull = part.hull_points
    q_hull = hull - part.com
    theta_hull, _, _, _ = _edge_geometry(hull, part.com)
    # The extremum structure comes from the hull with rounding kinks removed ("flats");
    # radii and diameters from the exact hull.
    keep = _corners(hull, tol_mm)
    kept = np.flatnonzero(keep)
    pts = hull[kept]
    q = pts - part.com
    m = q.shape[0]
    theta_edge, s, length, peak = _edge_geometry(pts, part.com)
    codes = _classes(s, length, tol_mm)
    named = _name_flats(hull, kept, s, length, codes, tol_mm)
    stable = np.flatnonzero(codes == 0)
    if stable.size == 0:  # impossible for a valid part; the nearest edge is always stable
        raise InvalidPart(
            f"part {part.name!r}: no stable edge within tolerance {tol_mm:g} mm; "
            "the centre of mass is too close to the hull's vertices' normals"
        )

    # Vertex k touches the fence on [theta_edge[k], theta_edge[k] + ext[k]].
    ext = _mod360(theta_edge[(np.arange(m) - 1) % m] - theta_edge)
    # Radius on that interval is |q_k| cos(theta - peak_k); clip the peak into it.
    off = _mod360(peak - theta_edge)
    outside = off > ext
    to_right = outside & ((off - ext) < (360.0 - off))
    off_c = np.where(outside, np.where(to_right, ext, 0.0), off)
    dist = np.hypot(q[:, 0], q[:, 1])
    value = dist * np.cos(np.deg2rad(off_c - off))
    max_pos = _mod360(theta_edge + off_c)

    # Walk the vertices in ascending theta (decreasing hull index), starting at the
    # vertex just after the first stable edge; each stable edge opens a gap, and the
    # highest clipped peak in a gap is the radius maximum that bounds it.
    start = int(stable[0])
    walk = (start - np.arange(m)) % m  # vertex indices in ascending theta
    is_stable = codes[walk] == 0  # edge walk[i] lies just before vertex walk[i]
    seg = np.cumsum(is_stable) - 1  # gap id per walked vertex, 0..n-1
    order = np.lexsort((-value[walk], seg))
    first = np.flatnonzero(np.r_[True, seg[order][1:] != seg[order][:-1]])
    gap_max_vertex = walk[order[first]]  # one per gap, gap g follows stable edge g
    gap_edges = walk[is_stable]  # stable hull edges in ascending theta from `start`

    n = gap_edges.size
    th_state = theta_edge[gap_edges]
    mx = max_pos[gap_max_vertex]
    # Unwrap: gap g lies between state g and state g+1, so theta_g < mx_g < theta_{g+1}.
    hi = th_state + np.mod(mx - th_state, 360.0)
    # lo of state g is hi of state g-1, moved into (theta_g - 360, theta_g)
    lo = th_state - np.mod(th_state - np.roll(hi, 1), 360.0)
    if n == 1:
        lo = hi - 360.0

    # Name each state by its hull edge (the one under the com on a flat) and rest it
    # exactly flush on that edge; sort by theta in [0, 360).
    st_edges = named[gap_edges]
    shift = theta_hull[st_edges] - th_state
    shift = np.mod(shift + 180.0, 360.0) - 180.0  # rounding-sized on a flat, else 0
    # The boundaries stay where the flats put them (shared by neighbours, so the ranges
    # still tile the circle); a state keeps the flat's orientation if the shift would
    # take it out of its own range.
    moved = th_state + shift
    moved = np.where((moved > lo) & (moved < hi), moved, th_state)
    wrap = moved - _mod360(moved)  # 0 or +-360
    th_state, lo, hi = moved - wrap, lo - wrap, hi - wrap
    order_t = np.argsort(th_state, kind="stable")
    th_state, lo, hi = th_state[order_t], lo[order_t], hi[order_t]
    st_edges = st_edges[order_t]
    rad = np.deg2rad(th_state)
    contact_sorted = np.argsort(theta_hull, kind="stable")
    contact_deg = theta_hull[contact_sorted]
    contact_vertex = contact_sorted  # hull vertex k starts touching at theta_hull[k]

    # At the resting orientation the stable edge is flush: radius = -height of its ends.
    radius = -(q_hull[st_edges, 0] * np.sin(rad) + q_hull[st_edges, 1] * np.cos(rad))
    top = _radius_at(q_hull, contact_deg, contact_vertex, th_state + 180.0)
    diameter = _snap(radius + top, DIAMETER_REL_TOL * part.size_mm)

    mx_mod = _mod360(lo)
    mo = np.argsort(mx_mod, kind="stable")
    meta_flats = np.flatnonzero(codes == 2)
    meta_order = np.argsort(theta_edge[meta_flats], kind="stable")
    meta_flats = meta_flats[meta_order]
    meta = theta_edge[meta_flats]
    meta_sign = np.where(np.abs(s[meta_flats]) <= np.abs(s[meta_flats] - length[meta_flats]), 1, -1)
    # A flat's class goes to the hull edge that names it; the other hull edges of a flat
    # (rounding slivers) are not where the part rests: unstable.
    hull_codes = np.ones(hull.shape[0], dtype=np.int8)
    hull_codes[named] = codes
    if meta.size:
        _log.debug("part %r has %d metastable edges", part.name, meta.size)
    return PushAlign(
        part=part,
        edge_theta_deg=_frozen(theta_hull),
        edge_class=tuple(_CLASS_OF_CODE[int(c)] for c in hull_codes),
        stable_hull_edge=_frozen(st_edges.astype(np.int64)),
        theta_deg=_frozen(th_state),
        resting_lo_deg=_frozen(lo),
        resting_hi_deg=_frozen(hi),
        radius_mm=_frozen(radius),
        diameter_mm=_frozen(diameter),
        metastable_deg=_frozen(meta),
        _meta_hull_edge=_frozen(named[meta_flats].astype(np.int64)),
        _meta_sign=_frozen(meta_sign.astype(np.int64)),
        _max_sorted_deg=_frozen(mx_mod[mo]),
        _max_state=_frozen(mo.astype(np.int64)),
        _contact_deg=_frozen(contact_deg),
        _contact_vertex=_frozen(contact_vertex.astype(np.int64)),
    )


def push_align(part: Part, *, tol_mm: float | None = None) -> PushAlign:
    """The push-align mechanics of ``part`` (cached per part and tolerance).

    Parameters
    ----------
    part : Part
    tol_mm : float, keyword-only, optional
        Metastable tolerance in mm; default ``METASTABLE_REL_TOL * part.size_mm``.

    Returns
    -------
    PushAlign
    """
    if tol_mm is None:
        tol_mm = METASTABLE_REL_TOL * part.size_mm
    elif not (math.isfinite(tol_mm) and tol_mm >= 0.0):
        raise InvalidParameters(f"tol_mm: expected a finite number >= 0, got {tol_mm!r}")
    return _push_align_cached(part, float(tol_mm))


def radius_function(part: Part, theta_deg: ArrayLike) -> NDArray[np.float64]:
    """Height (mm) of the centre of mass above the fence, support line flush on the fence.

    Parameters
    ----------
    part : Part
    theta_deg : array_like, deg
        Part orientations, any shape.

    Returns
    -------
    ndarray, same shape as ``theta_deg``, mm
    """
    return push_align(part).radius(_check_theta(theta_deg))


def diameter_function(part: Part, theta_deg: ArrayLike) -> NDArray[np.float64]:
    """Height (mm) of the part above the fence at orientation ``theta_deg`` (not resting)."""
    th = _check_theta(theta_deg)
    pa = push_align(part)
    return pa.radius(th) + pa.radius(th + 180.0)


def classify_edges(part: Part, *, tol_mm: float | None = None) -> tuple[EdgeClass, ...]:
    """Class of every hull edge, aligned with ``part.hull_edges`` (see module docstring)."""
    return push_align(part, tol_mm=tol_mm).edge_class


def stable_orientations(part: Part) -> NDArray[np.float64]:
    """Resting orientations (deg, [0, 360), ascending), one per stable edge."""
    return push_align(part).theta_deg


def metastable_orientations(part: Part) -> NDArray[np.float64]:
    """Orientations (deg, [0, 360), ascending) at which a metastable edge is flush."""
    return push_align(part).metastable_deg


@dataclass(frozen=True, slots=True)
class MetastableEdge:
    """A hull edge whose centre-of-mass projection is one of its vertices (§5.2.1).

    Attributes
    ----------
    edge : (int, int)
        Indices into the part's vertices, i then j counter-clockwise.
    theta_deg : float
        Orientation in [0, 360) at which it is flush on the fence.
    roll_sign : int
        +1 when the part rolls on toward larger theta (the com is over vertex i), -1
        toward smaller theta (over vertex j): the direction of a perturbing rotation.
    approach_deg : (float, float)
        Orientations (lo, hi), lo <= theta_deg <= hi, from which a catch descends onto
        the edge: from the neighbouring radius maximum (or metastable edge) up to it.
    state : int
        Index into ``stable_orientations(part)`` of the state it rolls on to.
    """

    edge: tuple[int, int]
    theta_deg: float
    roll_sign: int
    approach_deg: tuple[float, float]
    state: int


def metastable_edges(part: Part, *, tol_mm: float | None = None) -> tuple[MetastableEdge, ...]:
    """The part's metastable edges with their approach and roll direction, by theta."""
    pa = push_align(part, tol_mm=tol_mm)
    if pa.metastable_deg.size == 0:
        return ()
    marks = np.sort(np.concatenate([pa.maxima_deg, pa.metastable_deg]))
    out: list[MetastableEdge] = []
    for th_, k, sign_ in zip(
        pa.metastable_deg.tolist(),
        pa._meta_hull_edge.tolist(),
        pa._meta_sign.tolist(),
        strict=True,
    ):
        th, sign = float(th_), int(sign_)
        # com over vertex i: the part rolls on to larger theta, so it arrives from the
        # mark below; over vertex j: it rolls to smaller theta, arrives from above.
        pos = int(np.searchsorted(marks, th, side="left"))
        if sign > 0:
            below = marks[(pos - 1) % marks.size]
            lo = th - float(_mod360(th - below)) if marks.size > 1 else th - 360.0
            approach = (lo, th)
        else:
            nxt = pos + 1 if pos < marks.size and marks[pos] == th else pos
            above = marks[nxt % marks.size]
            hi = th + float(_mod360(above - th)) if marks.size > 1 else th + 360.0
            approach = (th, hi)
        out.append(
            MetastableEdge(
                edge=part.hull_edges[int(k)],
                theta_deg=th,
                roll_sign=sign,
                approach_deg=approach,
                state=int(pa.state_of(th + sign * 1e-6)),
            )
        )
    return tuple(out)


def resting_ranges(part: Part) -> NDArray[np.float64]:
    """Resting ranges, shape (n, 2), deg: ``(lo, hi)`` around each stable orientation.

    Row k belongs to ``stable_orientations(part)[k]``; ``lo < theta < hi`` and the
    ranges partition the circle (``hi[k] == lo[k + 1]`` mod 360).
    """
    pa = push_align(part)
    return np.stack([pa.resting_lo_deg, pa.resting_hi_deg], axis=1)


def catch(part: Part, theta_deg: ArrayLike) -> NDArray[np.float64]:
    """Resting orientation (deg, [0, 360)) after a catch from ``theta_deg`` (vectorised)."""
    pa = push_align(part)
    th = _check_theta(theta_deg)
    out: NDArray[np.float64] = pa.theta_deg[pa.state_of(th)]
    return out


def catch_state(part: Part, theta_deg: ArrayLike) -> NDArray[np.int64]:
    """Index into ``stable_orientations(part)`` of the state a catch ends in."""
    return push_align(part).state_of(_check_theta(theta_deg))


def push_function(part: Part, theta_deg: ArrayLike) -> NDArray[np.float64]:
    """Push function (§5.2.2), unwrapped: the resting orientation as a monotone step
    function of the initial orientation (``catch`` is this value mod 360)."""
    return push_align(part).push(_check_theta(theta_deg))


def push_diameter_function(part: Part, theta_deg: ArrayLike) -> NDArray[np.float64]:
    """Push-diameter function (§5.2.2): diameter (mm) of the resting part after a catch."""
    pa = push_align(part)
    out: NDArray[np.float64] = pa.diameter_mm[pa.state_of(_check_theta(theta_deg))]
    return out


@contextlib.contextmanager
def _no_gc() -> Iterator[None]:
    """Pause the cyclic garbage collector while building n**2 acyclic small objects.

    A part with n stable states has about n**2 action ranges; the collector's
    generation-0 passes over them double the build time and can free nothing (frozen
    dataclasses of floats and frozensets hold no cycles).
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def action_ranges(
    part: Part,
    *,
    state_index: ArrayLike | None = None,
    outcome_offset: int = 0,
) -> tuple[tuple[ActionRange, ...], ...]:
    """Action ranges of each state: open intervals of actions with one outcome (§5.2.5).

    For state i at ``theta_i`` the boundaries are the actions alpha in (-180, 180) at
    which ``theta_i + alpha`` is a radius maximum or a metastable orientation; the ranges
    between them (and -180, 180) partition the action interval.

    Parameters
    ----------
    part : Part
    state_index : array_like of int, optional
        Model index of each of the part's states (default ``outcome_offset + k``).
    outcome_offset : int, keyword-only
        Added to the part's state numbers when ``state_index`` is not given.

    Returns
    -------
    tuple, one per state (in ``stable_orientations`` order), of ActionRange sorted by
    ``lo_deg``; ``outcome`` holds model state indices.
    """
    return tuple(
        action_range_table(part, state_index=state_index, outcome_offset=outcome_offset)
    )


def action_range_table(
    part: Part,
    *,
    state_index: ArrayLike | None = None,
    outcome_offset: int = 0,
) -> ActionRangeTable:
    """The :func:`action_ranges` of a part as an array-backed, lazily materialised
    :class:`~planning.orienting.model.ActionRangeTable` (same parameters, same ranges)."""
    pa = push_align(part)
    n = pa.n_states
    idx = (
        np.arange(n, dtype=np.int64) + outcome_offset
        if state_index is None
        else np.asarray(state_index, dtype=np.int64)
    )
    pts = np.concatenate([pa.maxima_deg, pa.metastable_deg])
    # boundaries of all states at once, shape (n, k), sorted per row
    b = _mod360(pts[None, :] - pa.theta_deg[:, None] + ACTION_MAX_DEG) - ACTION_MAX_DEG
    b.sort(axis=1)
    ends = np.empty((n, 1))
    edges = np.hstack([ends * 0.0 - ACTION_MAX_DEG, b, ends * 0.0 + ACTION_MAX_DEG])
    los, his = edges[:, :-1], edges[:, 1:]
    keep = his > los  # drops a boundary at -180 and duplicates
    res = pa.state_of(pa.theta_deg[:, None] + 0.5 * (los + his))
    starts = np.concatenate(([0], np.cumsum(keep.sum(axis=1))))
    return ActionRangeTable(los[keep], his[keep], idx[res[keep]], starts)


def symmetry_shift(pa: PushAlign, *, values: ArrayLike | None = None) -> int:
    """Smallest state shift k (dividing n) under which the push function repeats.

    With ``values`` (one per state, e.g. diameters or reading ranges encoded as
    numbers), they must repeat too (the push-diameter function). Returns n when the
    function has no symmetry (period 360).
    """
    n = pa.n_states
    th = pa.theta_deg
    lo = pa.resting_lo_deg
    vals = None if values is None else np.asarray(values)
    for k in range(1, n):
        if n % k:
            continue
        shift = np.mod(th[k] - th[0], 360.0)
        d_th = np.mod(np.roll(th, -k) - th - shift + 180.0, 360.0) - 180.0
        d_lo = np.mod(np.roll(lo, -k) - lo - shift + 180.0, 360.0) - 180.0
        if np.max(np.abs(d_th)) > SYMMETRY_TOL_DEG or np.max(np.abs(d_lo)) > SYMMETRY_TOL_DEG:
            continue
        if vals is not None and not _values_equal(np.roll(vals, -k, axis=0), vals):
            continue
        return k
    return n


def _values_equal(a: NDArray[np.generic], b: NDArray[np.generic]) -> bool:
    if np.issubdtype(a.dtype, np.floating):
        fa, fb = a.astype(np.float64), b.astype(np.float64)
        scale = max(1.0, float(np.max(np.abs(fb))) if fb.size else 1.0)
        return bool(np.all(np.abs(fa - fb) <= DIAMETER_REL_TOL * scale))
    return bool(np.array_equal(a, b))


def push_period_deg(part: Part) -> float:
    """Period (deg) of the push function: 360 / p for its p-fold symmetry, else 360."""
    pa = push_align(part)
    return 360.0 * symmetry_shift(pa) / pa.n_states


def push_diameter_period_deg(part: Part) -> float:
    """Period (deg) of the push-diameter function (diameters compared with
    ``DIAMETER_REL_TOL`` times the part size): 360 when it is asymmetric."""
    pa = push_align(part)
    k = symmetry_shift(pa, values=pa.diameter_mm)
    return 360.0 * k / pa.n_states
