"""Linear normal pushes in the obstacle-free plane (thesis §2.2): the pose planner's mechanics.

A *linear normal push* moves a straight fence along its own normal. Pushed on a stable
edge (one onto which the centre of mass projects strictly inside, §2.2.2) it is either

* a **translation push**: the fence is parallel to the edge, the part translates along the
  edge's inward normal without turning; or
* a **reorient push**: the fence starts at an angle ``delta`` to the edge, touching one end
  of it; the part pivots about that end (no slip, §2.1 assumption 8) until the edge lies
  flush, then translates. The push must be at least the Peshkin distance (App. A).

Conventions: a pose ``(x, y, theta_deg)`` places a part point p at
``R(theta) (p - com) + (x, y)``. An edge ``(i, j)`` is a hull edge, i then j
counter-clockwise. A **clockwise** reorient turns the part clockwise (theta decreases)
and pivots about the edge's first vertex i; a **counter-clockwise** reorient pivots about
j. The maximum reorient angle for a direction is the angle from the edge's minimum of
the radius function to the nearest maximum or kink on that side (Fig. 2.6): with the
pivot vertex v, ``min(beta_v, exterior_v)``, where ``beta_v`` is the angle between the
edge normal and the line from v to the centre of mass when the edge is flush (past it the
centre of mass crosses over v and the part turns the other way), and ``exterior_v`` the
exterior angle of the hull at v (past it the other edge at v touches the fence first).
Both are below 90 deg.

Part classes (§2.2.3), from the inward normals of the stable edges: **uni-stable** (one
stable edge: the translation image is a ray), **biplus-stable** (several, not positively
spanning the plane: a cone) and **spanning-stable** (positively spanning: the plane).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planning.errors import InvalidParameters
from planning.mechanics.edges import stable_edge_frames
from planning.mechanics.peshkin import circumscribing_radius_mm, peshkin_distance_mm
from planning.part import Part

__all__ = [
    "MARGIN_DEG",
    "PartClass",
    "PushEdge",
    "TranslationImage",
    "part_class",
    "positively_spans",
    "reorient_peshkin_mm",
    "reorient_sequence",
    "stable_push_edges",
    "step_angle_deg",
    "translation_image",
    "unit",
]

#: The thesis's margin angle between the step angle and the maximum reorient angle (§2.6).
MARGIN_DEG = 7.0


class PartClass(enum.Enum):
    """Part classes for linear normal pushes (§2.2.3)."""

    UNI_STABLE = "uni-stable"
    BIPLUS_STABLE = "biplus-stable"
    SPANNING_STABLE = "spanning-stable"


@dataclass(frozen=True, slots=True)
class PushEdge:
    """A stable edge for linear normal pushes.

    Attributes
    ----------
    edge : (int, int)
        Indices into ``part.vertices``, i then j counter-clockwise.
    hull_index : int
        Position of the edge in ``part.hull_edges``.
    normal_deg : float
        Direction of the edge's inward unit normal in the part frame (deg, [0, 360)).
    length_mm : float
    beta_i_deg, beta_j_deg : float
        Angle between the inward normal and the line from i (from j) to the centre of
        mass, deg, in (0, 90).
    exterior_i_deg, exterior_j_deg : float
        Exterior angle of the hull at i (at j), deg, in (0, 180).
    cw_max_deg, ccw_max_deg : float
        Maximum reorient angles for clockwise (pivot i) and counter-clockwise (pivot j)
        reorients onto this edge, deg, in (0, 90).
    """

    edge: tuple[int, int]
    hull_index: int
    normal_deg: float
    length_mm: float
    beta_i_deg: float
    beta_j_deg: float
    exterior_i_deg: float
    exterior_j_deg: float
    cw_max_deg: float
    ccw_max_deg: float

    def max_deg(self, direction: str) -> float:
        """Maximum reorient angle for ``direction`` ("cw" or "ccw")."""
        return self.cw_max_deg if direction == "cw" else self.ccw_max_deg

    def pivot(self, direction: str) -> int:
        """Vertex (index into ``part.vertices``) a reorient in ``direction`` pivots about."""
        return self.edge[0] if direction == "cw" else self.edge[1]


def unit(angle_deg: float) -> NDArray[np.float64]:
    """The unit vector at ``angle_deg`` (counter-clockwise from +x)."""
    t = math.radians(angle_deg)
    return np.array([math.cos(t), math.sin(t)])


def stable_push_edges(part: Part) -> tuple[PushEdge, ...]:
    """The stable edges of ``part`` for linear normal pushes, in hull order.

    Stability is :func:`planning.mechanics.push.classify_edges`' (metastable edges, whose
    centre of mass projects onto an end, are not stable and never pushed on); the edge
    geometry is :func:`planning.mechanics.edges.stable_edge_frames`'.
    """
    return tuple(
        PushEdge(
            edge=f.edge,
            hull_index=f.hull_index,
            normal_deg=math.degrees(math.atan2(f.inward_normal[1], f.inward_normal[0])) % 360.0,
            length_mm=f.length_mm,
            beta_i_deg=f.beta_i_deg,
            beta_j_deg=f.beta_j_deg,
            exterior_i_deg=f.exterior_i_deg,
            exterior_j_deg=f.exterior_j_deg,
            cw_max_deg=min(f.beta_i_deg, f.exterior_i_deg),
            ccw_max_deg=min(f.beta_j_deg, f.exterior_j_deg),
        )
        for f in stable_edge_frames(part)
    )


def positively_spans(angles_deg: list[float] | NDArray[np.float64]) -> bool:
    """Whether unit vectors at ``angles_deg`` positively span the plane (Davis 1954).

    In the plane that holds exactly when every angular gap between consecutive
    directions is below 180 deg.
    """
    a = np.sort(np.mod(np.asarray(angles_deg, dtype=np.float64), 360.0))
    if len(a) < 3:
        return False
    gaps = np.diff(np.concatenate([a, [a[0] + 360.0]]))
    return bool(np.max(gaps) < 180.0 - 1e-9)


def part_class(part: Part) -> PartClass:
    """The part's class for linear normal pushes (§2.2.3)."""
    edges = stable_push_edges(part)
    if len(edges) == 1:
        return PartClass.UNI_STABLE
    if positively_spans([e.normal_deg for e in edges]):
        return PartClass.SPANNING_STABLE
    return PartClass.BIPLUS_STABLE


@dataclass(frozen=True, slots=True)
class TranslationImage:
    """Positions a part can be translated to at one orientation (§2.2.3).

    The convex cone, apex at the centre of mass, of the stable edges' inward normals.

    Attributes
    ----------
    apex_mm : (float, float)
    part_class : PartClass
    directions_deg : tuple of float
        World directions of the generating normals (deg, [0, 360)).
    bounds_deg : (float, float) or None
        The cone as a counter-clockwise sweep from ``bounds[0]`` to ``bounds[1]``; None
        for the whole plane (spanning-stables).
    """

    apex_mm: tuple[float, float]
    part_class: PartClass
    directions_deg: tuple[float, ...]
    bounds_deg: tuple[float, float] | None

    def contains(self, point_mm: tuple[float, float], *, tol_mm: float = 1e-9) -> bool:
        """Whether the part can be translated to ``point_mm`` without turning."""
        v = np.asarray(point_mm, dtype=np.float64) - np.asarray(self.apex_mm)
        if self.bounds_deg is None or float(np.hypot(v[0], v[1])) <= tol_mm:
            return True
        lo, hi = self.bounds_deg
        ang = math.degrees(math.atan2(v[1], v[0]))
        width = (hi - lo) % 360.0
        off = (ang - lo) % 360.0
        if off <= width + 1e-12:
            return True
        # Within tol of a bounding ray.
        for b in (lo, hi):
            u = unit(b)
            if float(v @ u) >= 0.0 and abs(float(u[0] * v[1] - u[1] * v[0])) <= tol_mm:
                return True
        return False


def translation_image(part: Part, pose: tuple[float, float, float]) -> TranslationImage:
    """The translation image of ``part`` at ``pose = (x_mm, y_mm, theta_deg)``."""
    x, y, th = pose
    edges = stable_push_edges(part)
    dirs = sorted(float((e.normal_deg + th) % 360.0) for e in edges)
    cls = part_class(part)
    if cls is PartClass.SPANNING_STABLE:
        return TranslationImage((x, y), cls, tuple(dirs), None)
    # The cone is the complement of the largest gap between directions.
    a = np.array(dirs)
    gaps = np.diff(np.concatenate([a, [a[0] + 360.0]]))
    k = int(np.argmax(gaps))
    lo = float(a[(k + 1) % len(a)])
    hi = float(a[k])
    return TranslationImage((x, y), cls, tuple(dirs), (lo, hi))


def step_angle_deg(max_deg: float, margin_deg: float = MARGIN_DEG) -> float:
    """Step angle for reorients onto an edge with maximum reorient angle ``max_deg``.

    The maximum less the margin angle (thesis: 7 deg), but never less than half the
    maximum, so that edges with a small maximum still reorient (with a proportionally
    smaller margin).
    """
    if not (math.isfinite(max_deg) and 0.0 < max_deg < 90.0):
        raise InvalidParameters(f"max_deg: expected 0 < max < 90, got {max_deg!r}")
    if not (math.isfinite(margin_deg) and margin_deg >= 0.0):
        raise InvalidParameters(f"margin_deg: expected a number >= 0, got {margin_deg!r}")
    return max(max_deg - margin_deg, 0.5 * max_deg)


def reorient_sequence(total_deg: float, step_deg: float) -> tuple[float, ...]:
    """The angle-eating heuristic (§2.2.4): whole steps, then one smaller final step.

    Returns the unsigned reorient angles, summing to ``total_deg`` (deg, >= 0).
    """
    if not (math.isfinite(total_deg) and total_deg >= 0.0):
        raise InvalidParameters(f"total_deg: expected a number >= 0, got {total_deg!r}")
    if not (math.isfinite(step_deg) and step_deg > 0.0):
        raise InvalidParameters(f"step_deg: expected a number > 0, got {step_deg!r}")
    if total_deg == 0.0:
        return ()
    n = max(1, math.ceil(total_deg / step_deg - 1e-9))
    last = total_deg - (n - 1) * step_deg
    return tuple([step_deg] * (n - 1) + [last])


def reorient_peshkin_mm(
    part: Part, edge: PushEdge, direction: str, angle_deg: float, *, safety_factor: float = 1.0
) -> float:
    """Peshkin distance (mm) of a reorient by ``angle_deg`` onto ``edge`` in ``direction``.

    The pivot is the edge's end for that direction; the angle between the push and the
    pivot-to-centre-of-mass line grows from ``beta_v - angle`` to ``beta_v``.
    """
    if direction not in ("cw", "ccw"):
        raise InvalidParameters(f"direction: expected 'cw' or 'ccw', got {direction!r}")
    beta = edge.beta_i_deg if direction == "cw" else edge.beta_j_deg
    if not (0.0 < angle_deg < edge.max_deg(direction)):
        raise InvalidParameters(
            f"angle_deg: a {direction} reorient onto edge {list(edge.edge)} must turn less "
            f"than its maximum reorient angle {edge.max_deg(direction):.6g} deg, got {angle_deg!r}"
        )
    v = part.vertices[edge.pivot(direction)]
    c = float(np.hypot(*(part.com - v)))
    a = circumscribing_radius_mm(part)
    return peshkin_distance_mm(a, min(c, a), beta - angle_deg, beta, safety_factor=safety_factor)
