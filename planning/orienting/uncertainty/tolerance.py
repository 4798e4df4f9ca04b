"""The shape-uncertainty model of thesis §6.1 and the centre-of-mass locus of App. C.

A *variational class* is a nominal convex part plus two radii: every vertex of an
instance lies in a disc of radius ``vertex_mm`` about its nominal position, the
instance's centre of mass in a disc of radius ``com_mm`` about the nominal centre of
mass, and the instance's edges are the straight segments between its vertices.

:func:`make_tolerance_model` checks the model's assumptions and refuses, naming the
vertices or edges at fault, when one fails:

* the model's discs apply to the convex-hull vertices, which the mechanics see; a
  nonconvex outline is accepted (an extension of the thesis, which treats convex parts)
  when every other vertex lies more than ``2 vertex_mm`` inside the hull (so it can
  never become a hull vertex) and the outline cannot cross itself; collinear or
  repeated vertices are refused;
* vertex discs do not intersect each other nor the centre-of-mass disc;
* each vertex disc meets only the two edges incident at its vertex;
* no instance can turn nonconvex (Fig. 6.2). Three consecutive vertices ``u, v, w``
  can become collinear (and then concave) exactly when some line meets all three discs,
  i.e. when the width of the triangle ``u v w`` (its smallest altitude) is at most
  ``2 vertex_mm``. A polygon whose every vertex turns left and that deforms
  continuously from the convex nominal keeps turning number one, so this local test
  also excludes edges crossing each other (Fig. 6.2 (b));
* the centre-of-mass disc lies inside every instance: its distance to every nominal
  edge line exceeds ``vertex_mm + com_mm`` (every instance contains the nominal polygon
  eroded by ``vertex_mm``, since the Hausdorff distance of the two is at most that).

When ``com_mm`` is not given for a uniform-density part (``part.com_given`` False), the
centre-of-mass locus is estimated as in App. C (:func:`estimate_com_locus`): a seeded,
vectorised sample of instances (the thesis used 100,000), extremal points of the
centroid in several directions found by a nonlinear program (SLSQP over the vertex
offsets, started from the extreme sample), the smallest enclosing circle of all of
them (``shapely.minimum_bounding_circle``), and a safety factor. The model's disc is
centred on the nominal centre of mass, so its radius is the distance to the enclosing
circle's centre plus the enlarged enclosing radius.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.optimize import minimize
from scipy.spatial import ConvexHull, QhullError

from planning.errors import InvalidParameters, ToleranceModelInvalid
from planning.part import Part

__all__ = [
    "DEFAULT_COM_SAMPLES",
    "DEFAULT_SAFETY_FACTOR",
    "ComLocusEstimate",
    "ToleranceModel",
    "check_tolerance",
    "estimate_com_locus",
    "make_tolerance_model",
    "polygon_centroids",
    "sample_instances",
]

_log = logging.getLogger(__name__)

#: Instances sampled for the App. C centre-of-mass locus (the thesis's number).
DEFAULT_COM_SAMPLES = 100_000
#: Enlargement of the sampled enclosing circle (App. C "enlarged by a safety factor").
DEFAULT_SAFETY_FACTOR = 1.1
#: Directions in which the nonlinear program pushes the centroid to its extreme.
_EXTREMAL_DIRECTIONS = 16
#: Edge orientations may vary by less than this for the stability analysis (§6.3).
_MAX_EPSILON_DEG = 45.0
_CHUNK = 20_000


@dataclass(frozen=True, slots=True, eq=False)
class ComLocusEstimate:
    """Estimated centre-of-mass locus of a uniform-density class (App. C).

    Attributes
    ----------
    samples : int
        Number of random instances sampled.
    seed : int or None
        Seed of the generator when one was given as an int.
    circle_center_mm : ndarray, shape (2,), mm
        Centre of the smallest circle enclosing the sampled and extremal centroids.
    circle_radius_mm : float
        Its radius (before the safety factor).
    extremal_points_mm : ndarray, shape (k, 2), mm
        Centroids found by the nonlinear program, one per direction.
    safety_factor : float
    com_mm : float
        Radius of the model's disc about the nominal centre of mass: it contains the
        enclosing circle enlarged by ``safety_factor``.
    """

    samples: int
    seed: int | None
    circle_center_mm: NDArray[np.float64]
    circle_radius_mm: float
    extremal_points_mm: NDArray[np.float64]
    safety_factor: float
    com_mm: float


@dataclass(frozen=True, slots=True, eq=False)
class ToleranceModel:
    """A validated variational class (§6.1).

    Attributes
    ----------
    part : Part
        The nominal part (convex).
    vertex_mm : float
        Radius of every vertex disc.
    com_mm : float
        Radius of the centre-of-mass disc.
    com_estimate : ComLocusEstimate or None
        How ``com_mm`` was obtained when the part file did not give it.
    """

    part: Part
    vertex_mm: float
    com_mm: float
    com_estimate: ComLocusEstimate | None = None

    @property
    def hull_points(self) -> NDArray[np.float64]:
        """Nominal hull vertices, shape (m, 2), counter-clockwise, mm."""
        return self.part.hull_points

    @property
    def com(self) -> NDArray[np.float64]:
        """Nominal centre of mass, shape (2,), mm."""
        return self.part.com

    def with_radii(self, *, vertex_mm: float, com_mm: float) -> ToleranceModel:
        """The same nominal part with other radii, re-validated."""
        return make_tolerance_model(self.part, vertex_mm=vertex_mm, com_mm=com_mm)


def _check_radius(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidParameters(f"{name}: expected a finite number of mm, got {value!r}")
    if value < 0:
        raise InvalidParameters(f"{name}: expected >= 0 mm, got {value}")
    return float(value)


def _segment_distances(
    pts: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distances, shape (len(pts), len(a)), from points to segments a[g]-b[g]."""
    ab = (b - a)[None, :, :]
    rel = pts[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("kgi,kgi->kg", rel, ab) / np.einsum("kgi,kgi->kg", ab, ab), 0.0, 1.0)
    out: NDArray[np.float64] = np.linalg.norm(rel - t[..., None] * ab, axis=2)
    return out


def _check_inner_vertices(part: Part, r_v: float) -> None:
    """Nonconvex outlines: vertices off the hull must stay off it, the outline simple.

    The mechanics only see the convex hull (§5.2.3), so the model applies to the hull
    vertices; a vertex strictly inside the hull stays strictly inside every instance's
    hull when it is more than ``2 r_v`` inside every hull edge line (the instance hull
    contains the nominal one eroded by ``r_v``). The outline (for the area centroid)
    stays simple when every vertex is more than ``2 r_v`` from every edge not incident
    at it. Collinear or repeated vertices are refused: they could become hull vertices.
    """
    name = part.name
    v = part.vertices
    n = len(v)
    inner = sorted(set(range(n)) - set(part.hull))
    if not inner:
        return
    hp = part.hull_points
    e = np.roll(hp, -1, axis=0) - hp
    n_in = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]
    depth = np.einsum("kgi,gi->kg", v[inner][:, None, :] - hp[None, :, :], n_in)
    k, g = (int(x) for x in np.unravel_index(int(np.argmin(depth)), depth.shape))
    if depth[k, g] <= 2.0 * r_v:
        what = "on" if depth[k, g] <= 1e-9 * part.size_mm else f"{depth[k, g]:.4g} mm inside"
        raise ToleranceModelInvalid(
            f"part {name!r}: vertex {inner[k]} is not a convex-hull vertex and lies {what} the "
            f"hull edge ({part.hull[g]}, {part.hull[(g + 1) % len(hp)]}); with vertex_mm "
            f"{r_v:.4g} it could become a hull vertex and change the mechanics (it must lie "
            f"more than 2*vertex_mm = {2 * r_v:.4g} mm inside); expected vertex_mm < "
            f"{0.5 * depth[k, g]:.4g} mm"
        )
    if r_v > 0 and n > 3:
        d = _segment_distances(v, v, np.roll(v, -1, axis=0))
        own = np.zeros((n, n), dtype=bool)
        own[np.arange(n), np.arange(n)] = True
        own[np.arange(n), (np.arange(n) - 1) % n] = True
        d[own] = np.inf
        k, g = (int(x) for x in np.unravel_index(int(np.argmin(d)), d.shape))
        if d[k, g] <= 2.0 * r_v:
            raise ToleranceModelInvalid(
                f"part {name!r}: the outline can cross itself: vertex {k} is {d[k, g]:.4g} mm "
                f"from outline edge ({g}, {(g + 1) % n}), at most 2*vertex_mm = {2 * r_v:.4g} mm; "
                f"expected vertex_mm < {0.5 * d[k, g]:.4g} mm"
            )


def _check_assumptions(part: Part, r_v: float, r_c: float) -> None:
    """Raise ToleranceModelInvalid naming the first §6.1 assumption that fails."""
    name = part.name
    _check_inner_vertices(part, r_v)
    h = part.hull
    p = part.hull_points
    c = part.com
    m = len(h)
    # vertex discs pairwise disjoint
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
    d[np.diag_indices(m)] = np.inf
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    if d[i, j] <= 2.0 * r_v:
        raise ToleranceModelInvalid(
            f"part {name!r}: the vertex discs of vertices {h[i]} and {h[j]} intersect: "
            f"they are {d[i, j]:.4g} mm apart, at most 2*vertex_mm = {2 * r_v:.4g} mm; "
            f"expected vertex_mm < {0.5 * d[i, j]:.4g} mm"
        )
    # vertex discs vs the com disc
    dc = np.linalg.norm(p - c, axis=1)
    k = int(np.argmin(dc))
    if dc[k] <= r_v + r_c:
        raise ToleranceModelInvalid(
            f"part {name!r}: the disc of vertex {h[k]} intersects the centre-of-mass disc: "
            f"distance {dc[k]:.4g} mm, vertex_mm + com_mm = {r_v + r_c:.4g} mm; expected "
            f"vertex_mm + com_mm < {dc[k]:.4g} mm"
        )
    # each vertex disc meets only its incident edges (all pairs at once)
    if r_v > 0 and m > 3:
        a = p[None, :, :]
        ab = np.roll(p, -1, axis=0)[None, :, :] - a
        t = np.clip(
            np.einsum("kgi,kgi->kg", p[:, None, :] - a, ab) / np.einsum("kgi,kgi->kg", ab, ab),
            0.0,
            1.0,
        )
        dist = np.linalg.norm(p[:, None, :] - (a + t[..., None] * ab), axis=2)
        own = np.zeros((m, m), dtype=bool)
        own[np.arange(m), np.arange(m)] = True
        own[np.arange(m), (np.arange(m) - 1) % m] = True
        dist[own] = np.inf
        kk, gg = (int(x) for x in np.unravel_index(int(np.argmin(dist)), dist.shape))
        if dist[kk, gg] <= r_v:
            raise ToleranceModelInvalid(
                f"part {name!r}: the disc of vertex {h[kk]} meets edge "
                f"({h[gg]}, {h[(gg + 1) % m]}), which is not incident at it "
                f"(distance {dist[kk, gg]:.4g} mm <= vertex_mm {r_v:.4g} mm); expected "
                f"vertex_mm < {dist[kk, gg]:.4g} mm"
            )
    # every instance stays convex: width of each consecutive vertex triple > 2 r_v
    for k in range(m):
        u, v, w = p[(k - 1) % m], p[k], p[(k + 1) % m]
        du, dw = v - u, w - u
        area2 = abs(float(du[0] * dw[1] - du[1] * dw[0]))
        sides = [np.linalg.norm(w - v), np.linalg.norm(u - w), np.linalg.norm(v - u)]
        width = area2 / max(float(s) for s in sides)
        if width <= 2.0 * r_v:
            raise ToleranceModelInvalid(
                f"part {name!r}: instances can turn nonconvex at vertex {h[k]} (Fig. 6.2): "
                f"it lies {width:.4g} mm from the line of its neighbours {h[(k - 1) % m]} and "
                f"{h[(k + 1) % m]} (triangle width), at most 2*vertex_mm = {2 * r_v:.4g} mm; "
                f"expected vertex_mm < {0.5 * width:.4g} mm"
            )
    # the com disc inside every instance
    e = np.roll(p, -1, axis=0) - p
    length = np.linalg.norm(e, axis=1)
    n_in = np.stack([-e[:, 1], e[:, 0]], axis=1) / length[:, None]
    depth = np.einsum("ij,ij->i", c - p, n_in)
    k = int(np.argmin(depth))
    if depth[k] <= r_v + r_c:
        raise ToleranceModelInvalid(
            f"part {name!r}: the centre of mass can leave the instance across edge "
            f"({h[k]}, {h[(k + 1) % m]}): it is {depth[k]:.4g} mm inside, at most "
            f"vertex_mm + com_mm = {r_v + r_c:.4g} mm; expected vertex_mm + com_mm < "
            f"{depth[k]:.4g} mm"
        )
    # edge orientation ranges small enough for the stability analysis
    k = int(np.argmin(length))
    if r_v > 0 and 2.0 * r_v / length[k] >= math.sin(math.radians(_MAX_EPSILON_DEG)):
        raise ToleranceModelInvalid(
            f"part {name!r}: edge ({h[k]}, {h[(k + 1) % m]}) of length {length[k]:.4g} mm is "
            f"too short for vertex_mm {r_v:.4g}: its orientation would vary by "
            f"asin(2*vertex_mm/length) >= {_MAX_EPSILON_DEG:g} deg; expected vertex_mm < "
            f"{0.5 * length[k] * math.sin(math.radians(_MAX_EPSILON_DEG)):.4g} mm"
        )


def check_tolerance(part: Part, *, vertex_mm: float, com_mm: float | None = None) -> None:
    """Check the assumptions of §6.1 that need no sampling (what a part file's reader can
    check at once; :func:`make_tolerance_model` checks again with the estimated
    ``com_mm``).

    With ``com_mm`` None the centre-of-mass disc is taken as a point: the estimate
    (:func:`estimate_com_locus`) can only make it larger.

    Raises
    ------
    InvalidParameters
        A radius that is negative or not finite.
    ToleranceModelInvalid
        As :func:`make_tolerance_model`.
    """
    r_v = _check_radius("vertex_mm", vertex_mm)
    if com_mm is None and part.com_given:
        raise ToleranceModelInvalid(_com_mm_required(part))
    r_c = 0.0 if com_mm is None else _check_radius("com_mm", com_mm)
    _check_assumptions(part, r_v, r_c)


def _com_mm_required(part: Part) -> str:
    return (f"part {part.name!r}: com_mm is required: the part gives its centre of mass, "
            "so its density is not uniform and the locus cannot be estimated from the outline")


def polygon_centroids(vertices: NDArray[np.float64]) -> NDArray[np.float64]:
    """Area centroids of many simple polygons at once.

    Parameters
    ----------
    vertices : ndarray, shape (N, n, 2), mm
        N polygons of n vertices each, in order.

    Returns
    -------
    ndarray, shape (N, 2), mm
    """
    v = vertices - vertices[:, :1, :]  # shift for precision
    x, y = v[..., 0], v[..., 1]
    x1, y1 = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    cross = x * y1 - x1 * y
    a = cross.sum(axis=1) / 2.0
    cx = ((x + x1) * cross).sum(axis=1) / (6.0 * a)
    cy = ((y + y1) * cross).sum(axis=1) / (6.0 * a)
    out: NDArray[np.float64] = np.stack([cx, cy], axis=1) + vertices[:, 0, :]
    return out


def _uniform_disc(
    rng: np.random.Generator, shape: tuple[int, ...], radius: float
) -> NDArray[np.float64]:
    r = radius * np.sqrt(rng.random(shape))
    a = rng.random(shape) * (2.0 * math.pi)
    out: NDArray[np.float64] = np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
    return out


def sample_instances(
    part: Part,
    vertex_mm: float,
    com_mm: float,
    count: int,
    *,
    rng: np.random.Generator,
    boundary_fraction: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Random instances of a variational class (vectorised).

    Parameters
    ----------
    part : Part
        Nominal part; instances perturb ``part.vertices`` in the given order.
    vertex_mm, com_mm : float
        Disc radii.
    count : int
        Number of instances N.
    rng : numpy.random.Generator, keyword-only
    boundary_fraction : float, keyword-only
        Fraction of offsets put on the disc boundaries (extremes matter most in tests).

    Returns
    -------
    vertices : ndarray, shape (N, n, 2), mm
    com : ndarray, shape (N, 2), mm
        The instance centres of mass, uniform in the centre-of-mass disc.
    """
    n = len(part.vertices)
    dv = _uniform_disc(rng, (count, n), vertex_mm)
    dc = _uniform_disc(rng, (count,), com_mm)
    if boundary_fraction > 0:
        on_v = rng.random((count, n)) < boundary_fraction
        nv = np.linalg.norm(dv, axis=-1, keepdims=True)
        dv = np.where(on_v[..., None] & (nv > 0), dv / np.maximum(nv, 1e-300) * vertex_mm, dv)
        on_c = rng.random(count) < boundary_fraction
        nc = np.linalg.norm(dc, axis=-1, keepdims=True)
        dc = np.where(on_c[:, None] & (nc > 0), dc / np.maximum(nc, 1e-300) * com_mm, dc)
    return part.vertices[None, :, :] + dv, part.com[None, :] + dc


def _centroid_and_gradient(
    v: NDArray[np.float64], u: NDArray[np.float64]
) -> tuple[float, NDArray[np.float64]]:
    """``u . centroid(v)`` of one polygon and its gradient with respect to ``v`` (n, 2).

    Shoelace terms ``c_i = x_i y_{i+1} - x_{i+1} y_i``, ``A = sum(c) / 2``,
    ``S = sum((v_i + v_{i+1}) c_i)``, centroid ``S / (6 A)``; differentiated by hand
    (the nonlinear program calls this thousands of times).
    """
    x, y = v[:, 0], v[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    xp, yp = np.roll(x, 1), np.roll(y, 1)
    c = x * yn - xn * y
    cp = np.roll(c, 1)
    area = 0.5 * float(c.sum())
    sx = float(((x + xn) * c).sum())
    sy = float(((y + yn) * c).sum())
    num = u[0] * sx + u[1] * sy
    d_sx_dx = c + cp + (x + xn) * yn - (xp + x) * yp
    d_sx_dy = -(x + xn) * xn + (xp + x) * xp
    d_sy_dx = (y + yn) * yn - (yp + y) * yp
    d_sy_dy = c + cp - (y + yn) * xn + (yp + y) * xp
    d_num = np.stack([u[0] * d_sx_dx + u[1] * d_sy_dx, u[0] * d_sx_dy + u[1] * d_sy_dy], axis=1)
    d_area = 0.5 * np.stack([yn - yp, xp - xn], axis=1)
    value = num / (6.0 * area)
    grad: NDArray[np.float64] = (d_num * area - num * d_area) / (6.0 * area * area)
    return value, grad


def _extremal_centroid(
    part: Part, r_v: float, direction: NDArray[np.float64], start: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Maximise direction . centroid over vertex offsets in their discs (SLSQP)."""
    v0 = part.vertices
    n = len(v0)

    def objective(x: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        val, grad = _centroid_and_gradient(v0 + x.reshape(n, 2), direction)
        return -val, -grad.ravel()

    def cons(x: NDArray[np.float64]) -> NDArray[np.float64]:
        out: NDArray[np.float64] = r_v * r_v - np.sum(x.reshape(n, 2) ** 2, axis=1)
        return out

    def cons_jac(x: NDArray[np.float64]) -> NDArray[np.float64]:
        d = x.reshape(n, 2)
        jac = np.zeros((n, 2 * n))
        jac[np.arange(n), 2 * np.arange(n)] = -2.0 * d[:, 0]
        jac[np.arange(n), 2 * np.arange(n) + 1] = -2.0 * d[:, 1]
        return jac

    res = minimize(
        objective,
        start.ravel(),
        jac=True,
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
        options={"maxiter": 200, "ftol": 1e-12},
    )
    x = res.x.reshape(n, 2)
    # project back into the discs (SLSQP may overstep by its tolerance)
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    x = np.where(norm > r_v, x / np.maximum(norm, 1e-300) * r_v, x)
    out: NDArray[np.float64] = polygon_centroids((v0 + x)[None])[0]
    return out


def estimate_com_locus(
    part: Part,
    vertex_mm: float,
    *,
    samples: int = DEFAULT_COM_SAMPLES,
    safety_factor: float = DEFAULT_SAFETY_FACTOR,
    rng: np.random.Generator | int | None = 0,
) -> ComLocusEstimate:
    """Estimate the centre-of-mass locus of a uniform-density class (App. C).

    Parameters
    ----------
    part : Part
        Nominal part, uniform density (its com is the area centroid).
    vertex_mm : float
        Vertex disc radius.
    samples : int, keyword-only
        Random instances (vertex offsets uniform in their discs).
    safety_factor : float, keyword-only
        Enlargement (>= 1) of the enclosing circle.
    rng : Generator, int or None, keyword-only
        Seed or generator; the default seed 0 makes the estimate reproducible.

    Returns
    -------
    ComLocusEstimate
    """
    r_v = _check_radius("vertex_mm", vertex_mm)
    if samples < 1:
        raise InvalidParameters(f"samples: expected >= 1, got {samples}")
    if not (math.isfinite(safety_factor) and safety_factor >= 1.0):
        raise InvalidParameters(f"safety_factor: expected a number >= 1, got {safety_factor}")
    seed = rng if isinstance(rng, int) else None
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    n = len(part.vertices)
    dirs = np.array(
        [
            [math.cos(a), math.sin(a)]
            for a in np.linspace(0, 2 * math.pi, _EXTREMAL_DIRECTIONS, endpoint=False)
        ]
    )
    pts: list[NDArray[np.float64]] = []
    best = np.full(len(dirs), -np.inf)
    best_off = np.zeros((len(dirs), n, 2))
    done = 0
    while done < samples:
        k = min(_CHUNK, samples - done)
        off = _uniform_disc(gen, (k, n), r_v)
        cen = polygon_centroids(part.vertices[None] + off)
        pts.append(cen)
        score = cen @ dirs.T  # (k, dirs)
        arg = np.argmax(score, axis=0)
        better = score[arg, np.arange(len(dirs))] > best
        best = np.where(better, score[arg, np.arange(len(dirs))], best)
        best_off[better] = off[arg[better]]
        done += k
    extremal = (
        np.array([_extremal_centroid(part, r_v, dirs[d], best_off[d]) for d in range(len(dirs))])
        if r_v > 0
        else np.repeat(part.com[None], len(dirs), axis=0)
    )
    allp = np.concatenate([*pts, extremal], axis=0)
    # Enclosing circle of the convex hull of the points (same circle, far fewer points).
    try:
        ring = allp[ConvexHull(allp).vertices]
    except QhullError:  # all centroids (nearly) collinear or equal: r_v ~ 0
        ring = allp
    hull = shapely.MultiPoint(ring).convex_hull
    circle = shapely.minimum_bounding_circle(hull)
    radius = float(shapely.minimum_bounding_radius(hull))
    center = np.array(circle.centroid.coords[0]) if radius > 0 else allp.mean(axis=0)
    com_mm = float(np.linalg.norm(center - part.com)) + safety_factor * radius
    _log.debug("com locus of %s: radius %.4g mm from %d samples", part.name, radius, samples)
    return ComLocusEstimate(
        samples=samples,
        seed=seed,
        circle_center_mm=center,
        circle_radius_mm=radius,
        extremal_points_mm=extremal,
        safety_factor=float(safety_factor),
        com_mm=com_mm,
    )


def make_tolerance_model(
    part: Part,
    *,
    vertex_mm: float,
    com_mm: float | None = None,
    samples: int = DEFAULT_COM_SAMPLES,
    safety_factor: float = DEFAULT_SAFETY_FACTOR,
    rng: np.random.Generator | int | None = 0,
) -> ToleranceModel:
    """Validate a variational class (§6.1), estimating ``com_mm`` if needed (App. C).

    Parameters
    ----------
    part : Part
        Nominal part; must be convex.
    vertex_mm : float, keyword-only
        Vertex disc radius, >= 0.
    com_mm : float or None, keyword-only
        Centre-of-mass disc radius; None estimates it for a uniform-density part.
    samples, safety_factor, rng : keyword-only
        Passed to :func:`estimate_com_locus` when ``com_mm`` is None.

    Raises
    ------
    InvalidParameters
        A radius that is negative or not finite.
    ToleranceModelInvalid
        An assumption of §6.1 fails (the message names the vertices or edge), or
        ``com_mm`` is missing for a part whose centre of mass is given (non-uniform
        density: App. C does not apply).
    """
    r_v = _check_radius("vertex_mm", vertex_mm)
    estimate: ComLocusEstimate | None = None
    if com_mm is None:
        if part.com_given:
            raise ToleranceModelInvalid(_com_mm_required(part))
        # the outline must be convex before instances can be sampled meaningfully
        _check_assumptions(part, r_v, 0.0)
        estimate = estimate_com_locus(
            part, r_v, samples=samples, safety_factor=safety_factor, rng=rng
        )
        r_c = estimate.com_mm
    else:
        r_c = _check_radius("com_mm", com_mm)
    _check_assumptions(part, r_v, r_c)
    return ToleranceModel(part=part, vertex_mm=r_v, com_mm=r_c, com_estimate=estimate)
