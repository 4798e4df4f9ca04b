"""The primitives' analytic limits (thesis §4.1, App. A) on a station's geometry.

Analytic (quasi-static, frictionless fence and stops, uniform support pressure so the
centre of friction is the centre of mass, §4.1):

* :func:`max_tilt_deg` -- Fig. 4.3: the steepest tilt at which a part resting on a
  stable edge against a stop does not turn. The belt's friction on the part, which
  slides on the belt without turning, is ``mu m g`` along the belt motion through the
  centre of mass; the fence (two forces normal to it at the ends of the resting edge)
  and the stop (forces along the fence where the part touches it) must balance it
  with non-negative magnitudes. The largest such tilt is found by bisection on that
  feasibility problem (non-negative least squares), which also covers the stop
  meeting a sloping edge of the part above its corner.
* :func:`stable_push_feasible` / :func:`max_stable_belt_speed_mm_s` -- Fig. 4.6-4.7:
  during a stable push the part turns with the fence, so relative to the belt it
  rotates about the rotation centre ``x = theta r + (v / omega) cos(pi - theta)``,
  ``y = (v / omega) sin(pi - theta)`` (fence frame, r the pivot-circle radius); the
  support friction of that motion must be balanced by the fence and the stop. The
  thesis asks for every pressure distribution (Lynch's V_stable); the twin, like the
  thesis's model, has uniform pressure, so we check that distribution exactly (the
  weaker, twin-matching condition; say so when comparing).
* :func:`catch_time_bound_s` -- App. A: the Peshkin distance of the catch
  (sticking-slowest, :func:`planning.mechanics.peshkin.catch_distance_mm`) over the belt speed,
  plus the approach.

The station is a :class:`~planning.mechanics.station.StationGeometry`; values that are not
its geometry are keyword arguments: the number of support points of the uniform pressure
(:func:`~planning.mechanics.support.support_grid`) and the tilt a stable push starts from.
The MuJoCo twin measures the same limits (``drivers.twin.experiments.measure``) and bisects on the
same knobs, with the same :func:`largest_passing`.

Written by hand: the balance problems are 2-D wrench feasibility with three to four
contact forces; ``scipy.optimize.nnls`` does the solving.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import nnls

from planning.mechanics.peshkin import catch_distance_mm
from planning.mechanics.station import Fence, StationGeometry
from planning.mechanics.support import support_grid
from planning.part import Part

__all__ = [
    "RestingGeometry",
    "catch_time_bound_s",
    "largest_passing",
    "max_stable_belt_speed_mm_s",
    "max_tilt_deg",
    "max_tilt_moving_deg",
    "pivot_x_mm",
    "push_hold",
    "resting_geometry",
    "stable_push_feasible",
    "support_grid_fence",
]

_RESID_REL = 1e-7


@dataclass(frozen=True, slots=True)
class RestingGeometry:
    """A part resting on a stable edge against a stop, in the fence frame (mm).

    The fence face is y = 0, x = 0 its middle, the stops at x = -/+ half length.

    Attributes
    ----------
    hull_mm : ndarray, shape (m, 2)
        Hull vertices.
    com_mm : ndarray, shape (2,)
    edge_x_mm : (float, float)
        x of the two ends of the resting edge (the fence contacts).
    stop_points_mm : ndarray, shape (k, 2)
        Where the stop touches the part.
    stop_normals : ndarray, shape (k, 2)
        Direction of the stop's force on the part at each point (unit).
    side : str
    """

    hull_mm: NDArray[np.float64]
    com_mm: NDArray[np.float64]
    edge_x_mm: tuple[float, float]
    stop_points_mm: NDArray[np.float64]
    stop_normals: NDArray[np.float64]
    side: str


def resting_geometry(
    part: Part, theta_deg: float, side: str, *, half_length_mm: float, stop_height_mm: float
) -> RestingGeometry:
    """Place ``part`` at orientation ``theta_deg`` (a stable edge flush on the fence)
    against the ``side`` stop and find the stop contacts."""
    if side not in ("right", "left"):
        raise ValueError(f"side: expected 'right' or 'left', got {side!r}")
    c, s = math.cos(math.radians(theta_deg)), math.sin(math.radians(theta_deg))
    q = part.hull_points - part.com
    h = np.column_stack([c * q[:, 0] - s * q[:, 1], s * q[:, 0] + c * q[:, 1]])
    h[:, 1] -= h[:, 1].min()
    com = np.array([0.0, -float((np.column_stack([c * q[:, 0] - s * q[:, 1],
                                                   s * q[:, 0] + c * q[:, 1]]))[:, 1].min())])
    size = float(np.ptp(h, axis=0).max())
    tol = 1e-6 * size
    on_fence = np.flatnonzero(h[:, 1] <= tol)
    if len(on_fence) < 2:
        raise ValueError(f"theta_deg {theta_deg}: no hull edge is flush on the fence")
    sign = 1.0 if side == "right" else -1.0
    # The part of the hull the stop can reach: below the stop's top.
    poly = shapely.Polygon(h)
    low = poly.intersection(shapely.box(-1e6, -1.0, 1e6, stop_height_mm))
    lp = np.asarray(low.exterior.coords)[:-1] if not low.is_empty else h
    reach = float((sign * lp[:, 0]).max())
    shift = sign * half_length_mm - sign * reach
    h[:, 0] += shift
    com[0] += shift
    lp = lp + np.array([shift, 0.0])
    touching = lp[np.abs(sign * lp[:, 0] - half_length_mm) <= tol]
    points, normals = [], []
    hv = {tuple(np.round(v, 9)) for v in h}
    for p in touching:
        is_vertex = tuple(np.round(p, 9)) in hv or p[1] < stop_height_mm - tol
        if is_vertex:
            points.append(p)
            normals.append((-sign, 0.0))
        else:
            # The stop's top corner on a sloping hull edge: force along the edge normal.
            k = int(np.argmin([_seg_dist(p, h[i], h[(i + 1) % len(h)]) for i in range(len(h))]))
            e = h[(k + 1) % len(h)] - h[k]
            n_in = np.array([-e[1], e[0]]) / np.linalg.norm(e)  # inward for a CCW hull
            points.append(p)
            normals.append(tuple(n_in))
    xs = h[on_fence, 0]
    return RestingGeometry(
        hull_mm=h,
        com_mm=com,
        edge_x_mm=(float(xs.min()), float(xs.max())),
        stop_points_mm=np.asarray(points, dtype=np.float64).reshape(-1, 2),
        stop_normals=np.asarray(normals, dtype=np.float64).reshape(-1, 2),
        side=side,
    )


def _seg_dist(p: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-300), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def _balance(geo: RestingGeometry, force: NDArray[np.float64], moment: float) -> bool:
    """Can non-negative contact forces cancel the wrench (force at com, moment)?"""
    cols = []
    com = geo.com_mm
    for x in geo.edge_x_mm:
        r = np.array([x, 0.0]) - com
        cols.append([0.0, 1.0, r[0] * 1.0 - r[1] * 0.0])
    for p, n in zip(geo.stop_points_mm, geo.stop_normals, strict=True):
        r = p - com
        cols.append([n[0], n[1], r[0] * n[1] - r[1] * n[0]])
    a = np.asarray(cols, dtype=np.float64).T
    scale = float(np.ptp(geo.hull_mm, axis=0).max())
    a[2] /= scale
    b = -np.array([force[0], force[1], moment / scale])
    _, resid = nnls(a, b)
    return bool(resid <= _RESID_REL * max(1.0, float(np.linalg.norm(b))) + 1e-9)


def max_tilt_deg(
    part: Part,
    theta_deg: float,
    side: str,
    *,
    half_length_mm: float = 100.0,
    stop_height_mm: float = 15.0,
    iterations: int = 40,
) -> float:
    """Fig. 4.3: the largest tilt (deg, 0..90) at which the part resting at
    ``theta_deg`` stays put against the ``side`` stop."""
    geo = resting_geometry(part, theta_deg, side, half_length_mm=half_length_mm,
                           stop_height_mm=stop_height_mm)
    sign = 1.0 if side == "right" else -1.0

    def ok(tau_deg: float) -> bool:
        phi = -sign * math.radians(tau_deg)  # fence angle: CW for the right stop
        f = np.array([-math.sin(phi), -math.cos(phi)])  # belt friction, fence frame
        return _balance(geo, f, 0.0)

    if ok(90.0 - 1e-9):
        return 90.0
    return largest_passing(ok, 0.0, 90.0, iterations=iterations)


def max_tilt_moving_deg(
    part: Part,
    theta_deg: float,
    side: str,
    station: StationGeometry,
    *,
    supports_mm: NDArray[np.float64] | None = None,
    supports: int = 50,
    step_deg: float = 2.0,
    iterations: int = 14,
) -> float:
    """The largest tilt (deg) at which the part stays put against the ``side`` stop
    *while the fence is still tilting* at ``station.fence.tilt_speed_dps``.

    A part that reaches the stop before the tilt ends is carried by the turning fence:
    relative to the belt it moves as in a stable push (at the tilt speed, CW for the
    right stop), so the support friction is no longer along the belt motion. At 6 deg/s
    with the stop 100 mm from the pivot the part moves at about 10 mm/s, which tilts the
    friction force by tens of degrees at a 20 mm/s belt: this limit is well below
    :func:`max_tilt_deg` (Fig. 4.3 treats the fence as still) and is the one the twin
    sees (§4.3: "a part contacts the fence stop in the middle of a tilt").

    ``supports_mm`` (part frame, mm, shape (k, 2)) are the support points of the
    uniform pressure; None: :func:`~planning.mechanics.support.support_grid` with about
    ``supports`` points."""
    fence = station.fence
    geo = resting_geometry(part, theta_deg, side, half_length_mm=fence.half_length_mm,
                           stop_height_mm=fence.stop_height_mm)
    sup = support_grid(part, supports) if supports_mm is None else supports_mm
    sf = support_grid_fence(part, theta_deg, geo, sup)
    omega = math.radians(fence.tilt_speed_dps)
    sign = 1.0 if side == "right" else -1.0

    hi = max_tilt_deg(part, theta_deg, side, half_length_mm=fence.half_length_mm,
                      stop_height_mm=fence.stop_height_mm)
    kw = dict(v_over_omega_mm=station.belt.speed_mm_s / omega, pivot_x_mm=pivot_x_mm(fence),
              pivot_radius_mm=fence.pivot_radius_mm, ccw=side == "left")
    toward_stop = 1.0 if side == "right" else -1.0

    def held(angles: NDArray[np.float64]) -> NDArray[np.bool_]:
        # stable_push_feasible(only_when_pressed=True) for many fence angles at once
        forces, moments = _push_wrench(sf, geo.com_mm, fence_angle_deg=-sign * angles,
                                       **kw)  # type: ignore[arg-type]
        return np.array([toward_stop * forces[i, 0] <= 0.0
                         or _balance(geo, forces[i], float(moments[i]))
                         for i in range(angles.size)], dtype=bool)

    # The first fence angle (a scan every step_deg / 4) at which the part turns, then
    # its boundary to 2**-iterations of the scan step: the tilts below it all hold.
    scan = np.arange(0.0, hi + 0.25 * step_deg, 0.25 * step_deg)
    scan = np.append(scan[scan < hi], hi)
    good = held(scan)
    if good.all():
        return hi
    first = int(np.argmin(good))
    if first == 0:
        return 0.0
    return largest_passing(lambda a: bool(held(np.array([a]))[0]), float(scan[first - 1]),
                           float(scan[first]), iterations=iterations)


def largest_passing(ok: Callable[[float], bool], lo: float, hi: float, *,
                    iterations: int) -> float:
    """Bisection for the largest value at which a monotone test passes (every limit
    here, and the twin's measured ones): ``ok(lo)`` passes (or is taken to), ``ok(hi)``
    fails; the bracket is halved ``iterations`` times and its low end returned, the
    largest value seen to pass (``lo`` if none did).

    Written here rather than with ``scipy.optimize.bisect``, which wants a continuous
    function that changes sign and returns the middle of its last bracket, not a value
    known to pass."""
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def pivot_x_mm(fence: Fence) -> float:
    """The pivot's position along the fence measured from its middle, mm (the fence
    frame of :class:`RestingGeometry`; 0 for a pivot at the middle)."""
    along = fence.half_length_mm if fence.pivot_along_mm is None else fence.pivot_along_mm
    return along - fence.half_length_mm


def support_grid_fence(part: Part, theta_deg: float, geo: RestingGeometry,
                        supports_mm: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = math.cos(math.radians(theta_deg)), math.sin(math.radians(theta_deg))
    return np.column_stack([c * supports_mm[:, 0] - s * supports_mm[:, 1],
                            s * supports_mm[:, 0] + c * supports_mm[:, 1]]) + geo.com_mm


def _push_wrench(supports_fence_mm: NDArray[np.float64], com_mm: NDArray[np.float64], *,
                 fence_angle_deg: ArrayLike, v_over_omega_mm: float, pivot_x_mm: float,
                 pivot_radius_mm: float, ccw: bool, slide_mm: ArrayLike = 0.0,
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Support friction (force at the centre of mass, shape (k, 2), and moment about it,
    shape (k,); uniform pressure, total 1) on a part turning with the fence at each of k
    fence angles, sliding ``slide_mm`` (per radian of fence turn, along the face, one
    value or one per angle) relative to it."""
    th = np.radians(np.atleast_1d(np.asarray(fence_angle_deg, dtype=np.float64)))
    k = v_over_omega_mm if ccw else -v_over_omega_mm
    # Instantaneous centre of the fence (contact with the pivot circle), fence frame.
    cx = pivot_x_mm + pivot_radius_mm * th
    cor = np.column_stack([cx + k * np.cos(np.pi - th), k * np.sin(np.pi - th)])
    w = 1.0 if ccw else -1.0
    d = supports_fence_mm[None, :, :] - cor[:, None, :]
    ux = -w * d[:, :, 1] + np.broadcast_to(np.asarray(slide_mm, dtype=np.float64),
                                           th.shape)[:, None]
    uy = w * d[:, :, 0]  # (ux, uy): velocity relative to the belt
    n = np.maximum(np.hypot(ux, uy), 1e-12) * supports_fence_mm.shape[0]
    fx, fy = -ux / n, -uy / n
    rx = supports_fence_mm[None, :, 0] - com_mm[0]
    ry = supports_fence_mm[None, :, 1] - com_mm[1]
    moment = (rx * fy - ry * fx).sum(axis=1)
    return np.column_stack([fx.sum(axis=1), fy.sum(axis=1)]), moment


def stable_push_feasible(
    geo: RestingGeometry,
    supports_fence_mm: NDArray[np.float64],
    *,
    fence_angle_deg: float,
    v_over_omega_mm: float,
    pivot_x_mm: float,
    pivot_radius_mm: float = 0.0,
    ccw: bool = True,
    only_when_pressed: bool = False,
) -> bool:
    """Can the fence and stop hold the part during a stable push at this fence angle?

    With ``only_when_pressed``, a wrench that pulls the part away from the stop
    counts as held (the part slides back along the fence without turning: what a tilt
    does before the part reaches the stop).

    ``supports_fence_mm`` are the support points (uniform pressure) in the fence
    frame; the rotation centre relative to the belt follows §4.1 (Fig. 4.6).
    """
    forces, moments = _push_wrench(supports_fence_mm, geo.com_mm,
                                   fence_angle_deg=fence_angle_deg,
                                   v_over_omega_mm=v_over_omega_mm, pivot_x_mm=pivot_x_mm,
                                   pivot_radius_mm=pivot_radius_mm, ccw=ccw)
    force, moment = forces[0], float(moments[0])
    if only_when_pressed:
        toward_stop = 1.0 if geo.side == "right" else -1.0
        if toward_stop * force[0] <= 0.0:
            return True
    return _balance(geo, force, moment)


def push_hold(
    geo: RestingGeometry,
    supports_fence_mm: NDArray[np.float64],
    *,
    fence_angle_deg: ArrayLike,
    v_over_omega_mm: float,
    pivot_x_mm: float,
    pivot_radius_mm: float = 0.0,
    ccw: bool = True,
) -> list[str]:
    """What the part does at each fence angle of a stable push: ``"held"`` against the
    stop (:func:`stable_push_feasible`), ``"slides"`` along the face away from the stop
    without turning, or ``"turns"`` on the fence.

    Sliding: the stop cannot hold the part, which then moves along the frictionless
    face at the speed (per radian of fence turn) that leaves no tangential support
    friction, found by bisection for every angle at once (the tangential force falls
    monotonically with that speed); it slides without turning when that speed carries
    it away from the stop (toward it, the stop would hold it) and the fence's two edge
    contacts alone balance the rest of the wrench with non-negative forces."""
    angles = np.atleast_1d(np.asarray(fence_angle_deg, dtype=np.float64))
    kw = dict(v_over_omega_mm=v_over_omega_mm, pivot_x_mm=pivot_x_mm,
              pivot_radius_mm=pivot_radius_mm, ccw=ccw)
    forces, moments = _push_wrench(supports_fence_mm, geo.com_mm, fence_angle_deg=angles,
                                   **kw)  # type: ignore[arg-type]
    held = np.array([_balance(geo, forces[i], float(moments[i])) for i in range(angles.size)],
                    dtype=bool)
    out = ["held"] * angles.size
    todo = np.flatnonzero(~held)
    if todo.size == 0:
        return out
    angles = angles[todo]
    scale = 10.0 * float(np.ptp(supports_fence_mm - geo.com_mm, axis=0).max() + abs(
        v_over_omega_mm) + abs(pivot_x_mm) + float(np.abs(geo.com_mm).max()))
    lo, hi = np.full(angles.size, -scale), np.full(angles.size, scale)
    for _ in range(32):  # 2**-32 of the bracket: far below a support spacing
        mid = 0.5 * (lo + hi)
        f, _ = _push_wrench(supports_fence_mm, geo.com_mm, fence_angle_deg=angles,
                            slide_mm=mid, **kw)  # type: ignore[arg-type]
        up = f[:, 0] > 0.0
        lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
    slide = 0.5 * (lo + hi)
    forces, moments = _push_wrench(supports_fence_mm, geo.com_mm, fence_angle_deg=angles,
                                   slide_mm=slide, **kw)  # type: ignore[arg-type]
    away = -1.0 if geo.side == "right" else 1.0
    free = replace(geo, stop_points_mm=np.empty((0, 2)), stop_normals=np.empty((0, 2)))
    for j, i in enumerate(todo.tolist()):
        slides = away * slide[j] > 0.0 and _balance(free, np.array([0.0, forces[j, 1]]),
                                                    float(moments[j]))
        out[i] = "slides" if slides else "turns"
    return out


def max_stable_belt_speed_mm_s(
    part: Part,
    theta_deg: float,
    alpha_deg: float,
    station: StationGeometry,
    *,
    tilt_deg: float = 45.0,
    supports_mm: NDArray[np.float64] | None = None,
    supports: int = 50,
    step_deg: float = 1.0,
    v_max_mm_s: float = 2000.0,
    iterations: int = 30,
    start_deg: float | None = None,
) -> float:
    """Fig. 4.7: the largest belt speed (mm/s) at which a stable push of ``alpha_deg``
    from ``start_deg`` (default: the tilt before it, ``-/+ tilt_deg``) stays stable, at
    ``station.fence.push_speed_dps``, for the part resting at ``theta_deg``. 0 when even
    a vanishing belt speed fails (the fence is too short for the part, §4.1).

    ``supports_mm`` and ``supports`` as in :func:`max_tilt_moving_deg`."""
    fence = station.fence
    side = "right" if alpha_deg >= 0 else "left"
    geo = resting_geometry(part, theta_deg, side, half_length_mm=fence.half_length_mm,
                           stop_height_mm=fence.stop_height_mm)
    sup = support_grid(part, supports) if supports_mm is None else supports_mm
    sf = support_grid_fence(part, theta_deg, geo, sup)
    start = (-tilt_deg if alpha_deg >= 0 else tilt_deg) \
        if start_deg is None else float(start_deg)
    n = max(2, int(abs(alpha_deg - start) / step_deg) + 1)
    angles = np.linspace(start, alpha_deg, n)
    omega = math.radians(fence.push_speed_dps)
    pivot_x = pivot_x_mm(fence)

    def ok(v: float) -> bool:
        return all(
            stable_push_feasible(geo, sf, fence_angle_deg=float(a), v_over_omega_mm=v / omega,
                                 pivot_x_mm=pivot_x, pivot_radius_mm=fence.pivot_radius_mm,
                                 ccw=alpha_deg >= 0)
            for a in angles
        )

    if not ok(1e-6):
        return 0.0
    if ok(v_max_mm_s):
        return v_max_mm_s
    return largest_passing(ok, 0.0, v_max_mm_s, iterations=iterations)


def catch_time_bound_s(part: Part, theta_deg: float, belt_speed_mm_s: float,
                       *, gap_mm: float = 0.0) -> float:
    """App. A: approach (``gap_mm``) plus Peshkin distance of the catch, over the belt speed."""
    d = catch_distance_mm(part, float(theta_deg)).distance_mm
    return (gap_mm + d) / belt_speed_mm_s
