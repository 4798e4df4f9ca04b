"""A part on one of its stable edges, in the edge's own frame (thesis §2.2, §3.2).

Both transfer planners push a part on a stable edge (one onto which the centre of mass
projects strictly inside, :func:`planning.mechanics.push.classify_edges`): the pose
planner's linear normal pushes (:mod:`planning.transfer.pose.pushes`) and the 1JOC's
jogs and rotating pushes (:mod:`planning.transfer.onejoc.model`). What they read of the
edge is the same geometry, computed here once per edge by :func:`stable_edge_frames`:

* the edge frame: origin at the edge's first vertex i, x along the edge towards j,
  y along the inward normal (into the part);
* the centre of mass in that frame, ``(s, h)``: the foot of the perpendicular from the
  centre of mass lies ``s`` along the edge, the centre of mass ``h`` above it;
* ``beta_i`` (``beta_j``): the angle between the inward normal and the line from i (j)
  to the centre of mass, ``atan2(s, h)`` (``atan2(L - s, h)``): past it a part pivoting
  on that vertex tips over it;
* the exterior angles of the hull at i and j: past one, the neighbouring edge at that
  vertex meets a flat fence first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planning.mechanics.push import EdgeClass, classify_edges
from planning.part import Part

__all__ = ["StableEdgeFrame", "stable_edge_frames", "turn_deg"]


@dataclass(frozen=True, slots=True, eq=False)
class StableEdgeFrame:
    """One stable hull edge of a part and its frame (part frame, mm and deg).

    Attributes
    ----------
    hull_index : int
        Position of the edge in ``part.hull_edges`` (edge k runs from hull vertex k to
        hull vertex k + 1, counter-clockwise).
    edge : (int, int)
        ``part.hull_edges[hull_index]``: indices into ``part.vertices``, i then j.
    start_mm, vector_mm : ndarray, shape (2,), mm
        Vertex i, and the edge as a vector from i to j.
    length_mm : float
    tangent, inward_normal : ndarray, shape (2,)
        Unit vectors along the edge (i to j) and into the part.
    com_along_mm, com_height_mm : float
        ``(s, h)``: the centre of mass in the edge frame.
    beta_i_deg, beta_j_deg : float
        Angle between the inward normal and the line from i (from j) to the centre of
        mass, deg, in (0, 90).
    exterior_i_deg, exterior_j_deg : float
        Exterior angle of the hull at i (at j), deg, in (0, 180).
    """

    hull_index: int
    edge: tuple[int, int]
    start_mm: NDArray[np.float64]
    vector_mm: NDArray[np.float64]
    length_mm: float
    tangent: NDArray[np.float64]
    inward_normal: NDArray[np.float64]
    com_along_mm: float
    com_height_mm: float
    beta_i_deg: float
    beta_j_deg: float
    exterior_i_deg: float
    exterior_j_deg: float


def stable_edge_frames(part: Part) -> tuple[StableEdgeFrame, ...]:
    """The stable edges of ``part`` with their frames, in hull order.

    Stability is :func:`~planning.mechanics.push.classify_edges`' (metastable edges, whose
    centre of mass projects onto an end, are not stable).
    """
    classes = classify_edges(part)
    pts = part.hull_points
    m = len(pts)
    out: list[StableEdgeFrame] = []
    for k, cls in enumerate(classes):
        if cls is not EdgeClass.STABLE:
            continue
        a, b = pts[k], pts[(k + 1) % m]
        e = b - a
        length = float(np.hypot(e[0], e[1]))
        t = e / length
        n_in = np.array([-t[1], t[0]])
        d = part.com - a
        s = float(d @ t)
        h = float(d @ n_in)
        out.append(
            StableEdgeFrame(
                hull_index=k,
                edge=part.hull_edges[k],
                start_mm=a,
                vector_mm=e,
                length_mm=length,
                tangent=t,
                inward_normal=n_in,
                com_along_mm=s,
                com_height_mm=h,
                beta_i_deg=math.degrees(math.atan2(s, h)),
                beta_j_deg=math.degrees(math.atan2(length - s, h)),
                exterior_i_deg=turn_deg(a - pts[(k - 1) % m], e),
                exterior_j_deg=turn_deg(e, pts[(k + 2) % m] - b),
            )
        )
    return tuple(out)


def turn_deg(u: NDArray[np.float64], v: NDArray[np.float64]) -> float:
    """Counter-clockwise turning angle from direction u to direction v, deg, (-180, 180]."""
    return math.degrees(math.atan2(u[0] * v[1] - u[1] * v[0], float(u @ v)))
