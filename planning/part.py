"""The part model: a rigid polygon in mm with its centre of mass.

Contact with a flat fence only ever touches the convex hull, so every mechanical
quantity is computed on ``Part.hull``; the centre of mass comes from the real
(possibly nonconvex) outline's area unless the part file gives it.

Edges are named by pairs of indices into the vertices *as given* (``(i, j)``,
i then j counter-clockwise around the hull), so that a plan printed for a user
points at the same vertices the user typed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull, QhullError

from planning.errors import InvalidPart

__all__ = ["MAX_VERTICES", "Part", "check_vertices", "make_part"]

#: Parts with more vertices are refused: no real part outline needs them and
#: the planners' cost grows with the hull size.
MAX_VERTICES = 10_000

# Relative tolerance (times the part's size) for "on the boundary" and "zero area".
_REL_TOL = 1e-9


@dataclass(frozen=True, slots=True, eq=False)
class Part:
    """A validated polygonal part.

    Attributes
    ----------
    name : str
    vertices : ndarray, shape (n, 2), mm
        The outline exactly as given (any order, possibly nonconvex).
    com : ndarray, shape (2,), mm
        Centre of mass, strictly inside the convex hull.
    hull : tuple of int
        Indices into ``vertices`` of the strict convex hull (no collinear points),
        counter-clockwise.
    area_mm2 : float
        Area of the outline.
    goal_edge : (int, int) or None
        Hull edge that should end on the fence, i then j counter-clockwise.
    com_given : bool
        True when the centre of mass came from the part file, not from the area.
    """

    name: str
    vertices: NDArray[np.float64]
    com: NDArray[np.float64]
    hull: tuple[int, ...]
    area_mm2: float
    goal_edge: tuple[int, int] | None = None
    com_given: bool = False
    _key: bytes = field(default=b"", repr=False)

    @property
    def hull_points(self) -> NDArray[np.float64]:
        """Hull vertices, shape (m, 2), counter-clockwise, in mm (part frame)."""
        return self.vertices[list(self.hull)]

    @property
    def hull_edges(self) -> tuple[tuple[int, int], ...]:
        """Hull edges as (i, j) vertex-index pairs, counter-clockwise."""
        h = self.hull
        return tuple((h[k], h[(k + 1) % len(h)]) for k in range(len(h)))

    @property
    def size_mm(self) -> float:
        """Largest distance of a hull vertex from the centre of mass."""
        return float(np.max(np.linalg.norm(self.hull_points - self.com, axis=1)))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Part):
            return NotImplemented
        return self._key == other._key

    def __hash__(self) -> int:
        return hash(self._key)

    def to_mapping(self) -> dict[str, Any]:
        """The part as a plain mapping (the ``[part]`` table of a part file)."""
        out: dict[str, Any] = {"name": self.name, "vertices": self.vertices.tolist()}
        if self.com_given:
            out["com"] = self.com.tolist()
        if self.goal_edge is not None:
            out["goal_edge"] = list(self.goal_edge)
        return out


def check_vertices(vertices: ArrayLike, *, what: str = "vertices") -> NDArray[np.float64]:
    """Coerce an outline to a finite float64 array of shape (n, 2), 3 <= n <= MAX_VERTICES.

    Raises
    ------
    InvalidPart
        Naming what is wrong: shape, non-finite numbers, too many or too few points.
    """
    try:
        v = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidPart(f"{what}: expected a list of [x, y] pairs of numbers ({exc})") from exc
    if v.ndim != 2 or v.shape[1] != 2:
        raise InvalidPart(f"{what}: expected a list of [x, y] pairs, got shape {v.shape}")
    if v.shape[0] > MAX_VERTICES:
        raise InvalidPart(f"{what}: {v.shape[0]} vertices, at most {MAX_VERTICES} are allowed")
    if not np.all(np.isfinite(v)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(v), axis=1))[0])
        raise InvalidPart(f"{what}: vertex {bad} is not finite: {v[bad].tolist()}")
    if len(np.unique(v, axis=0)) < 3:
        raise InvalidPart(f"{what}: fewer than 3 distinct points")
    return v


def _outline_area_centroid(v: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
    """Signed area and centroid of a simple polygon (shoelace; exact in float64)."""
    x, y = v[:, 0], v[:, 1]
    # Shift to the first vertex so large offsets do not cost precision.
    x0, y0 = x - x[0], y - y[0]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    cross = x0 * y1 - x1 * y0
    a = cross.sum() / 2.0
    if a == 0.0:
        return 0.0, v.mean(axis=0)
    cx = ((x0 + x1) * cross).sum() / (6.0 * a) + x[0]
    cy = ((y0 + y1) * cross).sum() / (6.0 * a) + y[0]
    return float(a), np.array([cx, cy])


def _strict_hull(v: NDArray[np.float64], qhull: Any, tol: float) -> tuple[int, ...]:
    """Qhull's counter-clockwise hull (``qhull``, indices into ``v``) less every vertex
    within ``tol`` of the segment its two hull neighbours make: a vertex repeated up to
    rounding, or one within rounding of a straight side. Qhull keeps such points (they
    are distinct), but a fence meets one side there: a side of length ~0 is no stable
    edge, and the contact laws fail on it (a pose plan's pushes did not settle).
    Written by hand: shapely's ``simplify`` reorders and renumbers, and the hull must
    stay indices into the part's own vertices."""
    h = [int(i) for i in qhull]
    dropped = True
    while dropped and len(h) > 3:  # until a pass drops nothing (a drop moves neighbours)
        dropped = False
        k = 0
        while k < len(h) and len(h) > 3:
            a, b, c = v[h[k - 1]], v[h[k]], v[h[(k + 1) % len(h)]]
            ac = c - a
            t = float(np.clip(np.dot(b - a, ac) / max(float(np.dot(ac, ac)), 1e-300),
                              0.0, 1.0))
            if float(np.linalg.norm(b - (a + t * ac))) <= tol:
                del h[k]
                dropped = True
            else:
                k += 1
    return tuple(h)


def make_part(
    name: str,
    vertices: ArrayLike,
    *,
    com: ArrayLike | None = None,
    goal_edge: tuple[int, int] | list[int] | None = None,
) -> Part:
    """Validate a part outline and build its :class:`Part`.

    Parameters
    ----------
    name : str
        Non-empty part name.
    vertices : array_like, shape (n, 2), mm
        Outline in any order (clockwise or counter-clockwise); nonconvex allowed.
    com : array_like, shape (2,), mm, optional
        Centre of mass; default: the centroid of the outline's area (uniform density).
    goal_edge : (int, int), optional
        Indices into ``vertices`` of a hull edge, i then j counter-clockwise.

    Raises
    ------
    InvalidPart
        Fewer than 3 distinct points, zero area, a self-intersecting outline, a centre
        of mass outside the hull or on its boundary, non-finite numbers, more than
        MAX_VERTICES vertices, or a goal edge that is not a hull edge.
    """
    if not isinstance(name, str) or not name.strip():
        raise InvalidPart("name: expected a non-empty string")
    v = check_vertices(vertices)
    scale = float(np.max(np.ptp(v, axis=0)))
    centred = v - v.mean(axis=0)
    if np.linalg.matrix_rank(centred, tol=_REL_TOL * max(scale, 1e-300)) < 2:
        raise InvalidPart(f"part {name!r}: the outline has zero area (all points are collinear)")
    ring = shapely.LinearRing(v)
    if not ring.is_simple:
        raise InvalidPart(f"part {name!r}: the outline is self-intersecting")
    area, centroid = _outline_area_centroid(v)
    if abs(area) <= _REL_TOL * scale * scale:
        raise InvalidPart(f"part {name!r}: the outline has zero area")
    try:
        ch = ConvexHull(v)
    except QhullError as exc:  # degenerate input that passed the checks above
        raise InvalidPart(f"part {name!r}: cannot compute the convex hull ({exc})") from exc
    hull = _strict_hull(v, ch.vertices, _REL_TOL * scale)
    hp = v[list(hull)]

    if com is None:
        c = centroid
        com_given = False
    else:
        c = np.asarray(com, dtype=np.float64)
        if c.shape != (2,):
            raise InvalidPart(f"part {name!r}: com: expected [x, y], got shape {c.shape}")
        if not np.all(np.isfinite(c)):
            raise InvalidPart(f"part {name!r}: com is not finite: {c.tolist()}")
        com_given = True
    # Signed distance of the com inside every hull edge's supporting line.
    e = np.roll(hp, -1, axis=0) - hp
    n_in = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]
    depth = np.einsum("ij,ij->i", c - hp, n_in)
    if np.min(depth) <= _REL_TOL * scale:
        where = "on the boundary of" if np.min(depth) > -_REL_TOL * scale else "outside"
        raise InvalidPart(
            f"part {name!r}: centre of mass {np.round(c, 6).tolist()} is {where} the convex hull"
        )

    ge: tuple[int, int] | None = None
    if goal_edge is not None:
        try:
            i, j = (int(k) for k in goal_edge)
        except (TypeError, ValueError) as exc:
            raise InvalidPart(f"part {name!r}: goal_edge: expected [i, j] ({exc})") from exc
        n = len(v)
        if not (0 <= i < n and 0 <= j < n):
            raise InvalidPart(
                f"part {name!r}: goal_edge [{i}, {j}]: indices must be in 0..{n - 1}"
            )
        edges = {(int(a), int(b)) for a, b in zip(hull, hull[1:] + hull[:1], strict=True)}
        # Duplicated points: match by coordinates, not only by index.
        pts = {(tuple(v[a]), tuple(v[b])) for a, b in edges}
        if (i, j) not in edges and (tuple(v[i]), tuple(v[j])) not in pts:
            hint = " (it is a hull edge the other way round: use [j, i])" if (
                (j, i) in edges
            ) else ""
            raise InvalidPart(
                f"part {name!r}: goal_edge [{i}, {j}] is not a convex-hull edge taken "
                f"counter-clockwise{hint}; hull edges are {sorted(edges)}"
            )
        ge = (i, j)

    key = b"|".join([name.encode(), v.tobytes(), c.tobytes(), repr(ge).encode()])
    return Part(
        name=name,
        vertices=v,
        com=c,
        hull=hull,
        area_mm2=abs(area),
        goal_edge=ge,
        com_given=com_given,
        _key=key,
    )
