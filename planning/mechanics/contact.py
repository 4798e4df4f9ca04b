"""No-slip settling of a polygonal part onto a straight fence.

When a fence pushes a part that touches it at one vertex, and the contact sticks (the
no-slip assumption of thesis §2.1 and §3.3.2), the part pivots about that vertex until
the next hull edge lies flush on the fence. If that edge is unstable (the centre of mass
does not project strictly inside it) the part keeps pivoting about the edge's far end,
and so on, until a stable edge is flush. This module computes that motion exactly (each
step is a rotation through a known angle about a known vertex); it is the geometric core
of the pose-plan simulator (:mod:`planning.transfer.pose.simulate`), the 1JOC executor
(:mod:`planning.transfer.onejoc.simulate`) and the Peshkin distance of a catch
(:func:`planning.mechanics.peshkin.catch_distance_mm`).

Frame: the *fence frame* has the fence on the line y = 0 and the part above it (the fence
pushes toward +y). A pose ``(x, y, theta_deg)`` places a part point p at
``R(theta) (p - com) + (x, y)``, as everywhere in celld.

Written by hand because no library models quasi-static no-slip pivoting of a polygon on
a line; it is a few rotations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planning.errors import InvalidPlan
from planning.part import Part

__all__ = [
    "PivotSegment",
    "Settle",
    "flush_edge",
    "rotation_matrix",
    "settle_on_fence",
    "world_hull",
]

#: Relative tolerance (times the part size) for "flush" and "strictly inside".
CONTACT_REL_TOL = 1e-9


@dataclass(frozen=True, slots=True)
class PivotSegment:
    """One pivot of a settling motion.

    Attributes
    ----------
    vertex : int
        Index into ``part.vertices`` of the pivot vertex (it stays on the fence).
    rotation_deg : float
        Signed rotation of the part about the pivot, counter-clockwise positive.
    c_mm : float
        Distance from the pivot to the centre of mass.
    beta_start_deg, beta_end_deg : float
        Angle between the push direction (+y of the fence frame) and the line from the
        pivot to the centre of mass, before and after the pivot; ``0 < start < end < 90``.
    """

    vertex: int
    rotation_deg: float
    c_mm: float
    beta_start_deg: float
    beta_end_deg: float


@dataclass(frozen=True, slots=True)
class Settle:
    """Result of :func:`settle_on_fence`.

    Attributes
    ----------
    pose : (float, float, float)
        Final pose ``(x_mm, y_mm, theta_deg)`` in the fence frame (theta unwrapped: the
        start theta plus the signed rotations).
    edge : (int, int)
        The stable hull edge flush on the fence at the end (indices into
        ``part.vertices``, i then j counter-clockwise).
    segments : tuple of PivotSegment
        The pivots in order; empty when the part was already resting on ``edge``.
    """

    pose: tuple[float, float, float]
    edge: tuple[int, int]
    segments: tuple[PivotSegment, ...]

    @property
    def rotation_deg(self) -> float:
        """Total signed rotation (deg, counter-clockwise positive)."""
        return float(sum(s.rotation_deg for s in self.segments))


def rotation_matrix(theta_deg: float) -> NDArray[np.float64]:
    """The 2x2 counter-clockwise rotation by ``theta_deg``."""
    t = math.radians(theta_deg)
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s], [s, c]])


def world_hull(part: Part, pose: tuple[float, float, float]) -> NDArray[np.float64]:
    """Hull points, shape (m, 2), mm, counter-clockwise, at ``pose = (x, y, theta_deg)``."""
    x, y, th = pose
    pts: NDArray[np.float64] = (part.hull_points - part.com) @ rotation_matrix(th).T
    out: NDArray[np.float64] = pts + np.array([x, y], dtype=np.float64)
    return out


def _tol(part: Part) -> float:
    return CONTACT_REL_TOL * max(part.size_mm, 1.0)


def flush_edge(part: Part, pose: tuple[float, float, float]) -> tuple[int, int] | None:
    """The hull edge lying flush on the fence frame's line y = min y, or None.

    Returns the edge (i, j) as indices into ``part.vertices`` when two consecutive hull
    vertices are both lowest within the contact tolerance.
    """
    pts = world_hull(part, pose)
    tol = _tol(part)
    low = pts[:, 1] <= pts[:, 1].min() + tol
    m = len(pts)
    for k in range(m):
        if low[k] and low[(k + 1) % m] and pts[(k + 1) % m, 0] > pts[k, 0]:
            return (part.hull[k], part.hull[(k + 1) % m])
    return None


def settle_on_fence(
    part: Part, pose: tuple[float, float, float], *, max_pivots: int | None = None
) -> Settle:
    """Pivot a part touching the fence y = 0 (no slip) until a stable edge is flush.

    Parameters
    ----------
    part : Part
    pose : (float, float, float)
        ``(x_mm, y_mm, theta_deg)`` in the fence frame; the part's lowest point is taken
        as the contact (the part is moved vertically so that it touches y = 0).
    max_pivots : int, keyword-only, optional
        Refuse motions with more pivots (default: the hull size, enough for any part).

    Returns
    -------
    Settle

    Raises
    ------
    InvalidPlan
        When the part is balanced on a vertex with its centre of mass exactly above it
        (the motion is undefined and takes infinitely long) or does not settle.
    """
    x, y, th = (float(v) for v in pose)
    pts = world_hull(part, (x, y, th))
    y -= float(pts[:, 1].min())
    com = np.array([x, y])
    m = len(part.hull)
    tol = _tol(part)
    limit = m + 1 if max_pivots is None else max_pivots
    segments: list[PivotSegment] = []
    for _ in range(limit + 1):
        pts = world_hull(part, (float(com[0]), float(com[1]), th))
        ymin = float(pts[:, 1].min())
        low = np.flatnonzero(pts[:, 1] <= ymin + tol)
        flush: tuple[int, int] | None = None
        for k in low:
            k1 = (int(k) + 1) % m
            if k1 in low and pts[k1, 0] > pts[k, 0]:
                flush = (int(k), k1)
        if flush is not None:
            a, b = flush
            if pts[a, 0] + tol < com[0] < pts[b, 0] - tol:
                return Settle(
                    pose=(float(com[0]), float(com[1]), th),
                    edge=(part.hull[a], part.hull[b]),
                    segments=tuple(segments),
                )
            # Unstable or metastable flush edge: pivot about the end on the com's side.
            pivot = a if com[0] <= pts[a, 0] + tol else b
            if abs(com[0] - pts[pivot, 0]) <= tol:
                raise InvalidPlan(
                    f"part {part.name!r}: the centre of mass is above vertex "
                    f"{part.hull[pivot]} on a metastable edge; the settling is undefined"
                )
        else:
            pivot = int(low[np.argmin(pts[low, 1])])
        if len(segments) >= limit:
            break
        d = com - pts[pivot]
        if abs(d[0]) <= tol:
            raise InvalidPlan(
                f"part {part.name!r}: balanced on vertex {part.hull[pivot]} with the centre "
                f"of mass directly above it; the settling is undefined"
            )
        if d[0] > 0.0:  # com right of the pivot: turns clockwise onto edge (pivot, next)
            nb = (pivot + 1) % m
            e = pts[nb] - pts[pivot]
            rot = -math.degrees(math.atan2(e[1], e[0]))
        else:  # com left: turns counter-clockwise onto edge (prev, pivot)
            nb = (pivot - 1) % m
            e = pts[nb] - pts[pivot]
            rot = 180.0 - math.degrees(math.atan2(e[1], e[0]))
            if rot > 180.0:
                rot -= 360.0
        beta0 = math.degrees(math.atan2(abs(d[0]), d[1]))
        segments.append(
            PivotSegment(
                vertex=part.hull[pivot],
                rotation_deg=rot,
                c_mm=float(np.hypot(d[0], d[1])),
                beta_start_deg=beta0,
                beta_end_deg=beta0 + abs(rot),
            )
        )
        rm = rotation_matrix(rot)
        com = pts[pivot] + rm @ d
        th += rot
    raise InvalidPlan(f"part {part.name!r}: did not settle on a stable edge")
