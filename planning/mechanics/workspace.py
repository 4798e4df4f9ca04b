"""The station's workspace: where a part goes during each primitive, and where it is lost.

The push-align model (ch. 4, 5) says what an action does to a part's orientation; it
knows nothing of where the part is. A station does: the belt has edges, the fence a
length and a pivot, the stops a place. This module follows a part resting on a stable
edge through one stage of a plan on a :class:`~planning.mechanics.station.StationGeometry`
and names the first thing that would lose it:

* **Tilt** to the stop the push starts from (the clockwise tilt to the right stop for
  alpha >= 0, §4.2.2), at most :data:`~planning.mechanics.timing.MAX_TILT_DEG`: the
  part slides along the fence and rests against the stop (where the stop reaches:
  :func:`~planning.mechanics.limits.resting_geometry`).
* **Stable push** from the tilt to alpha: the part turns rigidly with the fence about
  the pivot. It must stay on the belt (every point of its outline within the belt's
  edges less :data:`BELT_MARGIN_MM`) and keep its orientation on the fence (the
  stable-push condition of Figs. 4.6-4.7 at the station's belt and push speeds, with
  the uniform support pressure of the twin): a part the stop cannot hold may slide
  along the face away from the stop without turning (the twin shows it: "pushes that
  slid off the stop, orientation kept"), but a part that would turn on the fence is
  lost to the plan.
* **Release**: the fence returns to 0 at drop speed, away from the part; neither arm
  may sweep through it.
* **Re-catch**: the part drifts with the belt onto the fence at 0 and turns to its
  new edge with its centre of mass in place along the fence (frictionless fence);
  every orientation it passes through must keep it between the stops (less
  :data:`STOP_MARGIN_MM`), or it is caught on a stop and the push function no longer
  says what happens.
* **Eject / reject**: the part at the right (left) stop after the tilt leaves with the
  belt once the fence swings away: it must be on the belt there.
* **Release** (``[station] eject = "release"``): the fence swings away at once, the part
  leaves with the belt wherever it is along the fence. The arm on the part's side swings
  downstream, away from it; the other arm swings upstream through whatever lies on its
  side of the pivot. The twin (MuJoCo, the packaged parts and station, fence at 180
  deg/s) keeps the orientation (within 2 deg) only when the whole part lies at least
  :data:`RELEASE_CLEARANCE_MM` beyond the pivot on the side it swings away from (96 of
  96 releases, within 1.1 deg; 20-30 mm: 8 of 8; 10-20 mm: 6 of 22); a part nearer the
  pivot, or across it, is mostly spun by 10 to 170 deg or pinned against the upstream
  arm. So a released part first slides toward its stop (the eject's right
  stop, the reject's left: the lanes stay those of ``"stop"``) until it is clear
  (:meth:`Workspace.release_shortfall_mm`): where the plan knows its place (it was
  re-caught after a push: :meth:`Workspace.landing_mm`) only as far as that needs (no
  tilt at all when it is already clear), elsewhere from anywhere on the fence
  (:meth:`Workspace.release_slide_mm`); the part must fit between the pivot's
  clearance and that stop. (Swung away from a tilted fence, a part at the stop is
  dragged round by it, 4-7 deg in the twin; a release's eject brings the fence back
  to 0 first: :mod:`planning.orienting.execution`.)

A limit is a :class:`Limit`, with a message a user can act on ("the +128.0 deg push
carries the triangle 31 mm past the belt's right edge; widen the belt or move the
pivot"). :meth:`Workspace.executable` gives, per stable state, the actions in
(-180, 180) that pass every check, as sorted open intervals; the orienting planners
keep their actions inside them (``planning.orienting.model.OrientingModel.workspace``).

Conservative where the station is not known yet: the planners do not know the tilt
that :func:`planning.orienting.execution.prepare_plan` will choose, so the belt check
covers every tilt up to ``MAX_TILT_DEG``; ``prepare_plan`` checks again with the tilt it
chose.

Angles in degrees, lengths mm, the station frame of :mod:`planning.mechanics.station`.
Written by hand: the checks are the station's own geometry; shapely does the contact
clipping (in :func:`~planning.mechanics.limits.resting_geometry`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from planning.mechanics.limits import (
    RestingGeometry,
    pivot_x_mm,
    push_hold,
    resting_geometry,
    support_grid_fence,
)
from planning.mechanics.push import push_align
from planning.mechanics.station import StationGeometry, Stop
from planning.mechanics.support import support_grid
from planning.mechanics.timing import MAX_TILT_DEG
from planning.part import Part

__all__ = [
    "BELT_MARGIN_MM",
    "HOLD_STEP_DEG",
    "RELEASE_CLEARANCE_MM",
    "STEP_DEG",
    "STOP_MARGIN_MM",
    "Limit",
    "Workspace",
    "hull_extent_mm",
]

#: Clearance every point of a part keeps from the belt's edges, mm.
BELT_MARGIN_MM = 2.0
#: Clearance a re-caught part keeps from each stop, mm.
STOP_MARGIN_MM = 2.0
#: Clearance from the pivot, along the fence, that every point of a released part keeps
#: on the side the fence swings away from, mm (measured in the twin: see the module
#: docstring and README "Eject modes").
RELEASE_CLEARANCE_MM = 30.0
#: Angular resolution of the executable action intervals, deg (the planners' actions
#: lie in the middle of ranges at least ``min_action_range_deg`` wide, 5 deg packaged).
STEP_DEG = 0.5
#: Resolution of the stable-push condition along a push, deg.
HOLD_STEP_DEG = 1.0
#: Orientations sampled along a re-catch (a catch turns the part monotonically).
_CATCH_SAMPLES = 9
#: Points per mm of outline used for the release sweep.
_OUTLINE_STEP_MM = 1.0


@dataclass(frozen=True, slots=True)
class Limit:
    """Why one action (or eject / reject) of one state cannot run on this station.

    Attributes
    ----------
    kind : str
        ``"belt_edge"`` (a point of the part beyond an edge, less the margin),
        ``"turns_on_fence"`` (the stable push cannot hold the part's orientation),
        ``"release"`` (the returning fence sweeps through the part),
        ``"recatch"`` (the part is caught outside the stops, or on one),
        ``"release_pivot"`` (a released part cannot be carried clear of the pivot).
    primitive : str
        ``"tilt"``, ``"push"``, ``"release"``, ``"catch"``, ``"eject"``, ``"reject"``.
    action_deg : float or None
        The push (None for an eject / reject).
    excess_mm : float
        How far past the limit (mm; 0 for ``turns_on_fence``).
    message : str
        Says what happens and what to change.
    """

    kind: str
    primitive: str
    action_deg: float | None
    excess_mm: float
    message: str

    def __str__(self) -> str:
        return self.message


def _rot(points: NDArray[np.float64], deg: NDArray[np.float64]) -> tuple[
        NDArray[np.float64], NDArray[np.float64]]:
    """x and y of ``points`` (m, 2) rotated by each angle of ``deg`` (k,): arrays (k, m)."""
    r = np.radians(deg)[:, None]
    c, s = np.cos(r), np.sin(r)
    x, y = points[:, 0][None, :], points[:, 1][None, :]
    return c * x - s * y, s * x + c * y


def _outline(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Points along a closed polygon's edges, about every ``_OUTLINE_STEP_MM``."""
    out = []
    for a, b in zip(points, np.roll(points, -1, axis=0), strict=True):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / _OUTLINE_STEP_MM))
        t = np.arange(n)[:, None] / n
        out.append(a + t * (b - a))
    return np.concatenate(out)


def _intervals(ok: NDArray[np.bool_], grid: NDArray[np.float64]) -> tuple[
        tuple[float, float], ...]:
    """Open intervals of the grid where ``ok`` holds: runs of consecutive True points,
    each from its first to its last point (a run of one point is dropped)."""
    out: list[tuple[float, float]] = []
    start: int | None = None
    for i, good in enumerate(ok.tolist()):
        if good and start is None:
            start = i
        if (not good or i == len(ok) - 1) and start is not None:
            end = i if good else i - 1
            if end > start:
                out.append((float(grid[start]), float(grid[end])))
            start = None
    return tuple(out)


class Workspace:
    """The workspace of one station, and the limits of each part's stages on it.

    Parameters
    ----------
    station : StationGeometry
    supports : int, keyword-only
        Support points of the uniform pressure for the stable-push condition
        (``[twin].supports``).
    """

    def __init__(self, station: StationGeometry, *, supports: int = 50) -> None:
        self.station = station
        self.supports = supports
        b, f = station.belt, station.fence
        self.belt_lo_mm = -0.5 * b.width_mm + BELT_MARGIN_MM
        self.belt_hi_mm = 0.5 * b.width_mm - BELT_MARGIN_MM
        self.pivot = np.asarray(f.pivot_mm, dtype=np.float64)

    # ------------------------------------------------------------------ geometry

    def fence_origin_mm(self, angle_deg: NDArray[np.float64]) -> NDArray[np.float64]:
        """Where the pivot point is at each fence angle, shape (k, 2): ``pivot_mm`` for a
        fixed pivot; with the rolling pivot circle of §4.1 (radius r) the fence rolls
        without slipping on a circle tangent to its face at the pivot point."""
        r = self.station.fence.pivot_radius_mm
        k = np.asarray(angle_deg, dtype=np.float64)
        out = np.tile(self.pivot, (k.size, 1))
        if r:
            phi = np.radians(k)
            out[:, 0] += r * np.sin(phi) - r * phi * np.cos(phi)
            out[:, 1] += r - r * np.cos(phi) - r * phi * np.sin(phi)
        return out

    def world_mm(self, points_fence: NDArray[np.float64],
                 angle_deg: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                          NDArray[np.float64]]:
        """Station-frame x and y, arrays (k, m), of fence-frame points at each angle."""
        ang = np.atleast_1d(np.asarray(angle_deg, dtype=np.float64))
        x, y = _rot(points_fence, ang)
        o = self.fence_origin_mm(ang)
        return x + o[:, :1], y + o[:, 1:]

    def out_of_reach_s(self, com_mm: NDArray[np.float64], size_mm: float) -> float:
        """How long a free part whose centre of mass is at ``com_mm`` (station frame)
        takes to drift with the belt out of the fence's reach (the circle its arms sweep,
        widened by ``size_mm``), seconds: the fence may swing home then."""
        f = self.station.fence
        r = max(-f.left_mm, f.right_mm) + size_mm
        dx = float(com_mm[0]) - float(self.pivot[0])
        dy = float(com_mm[1]) - float(self.pivot[1])
        if abs(dx) >= r:
            return 0.0
        return max(0.0, (dy + math.sqrt(r * r - dx * dx)) / self.station.belt.speed_mm_s)

    def leave_at_stop_s(self, part: Part, theta_deg: float, side: str,
                        tilt_deg: float, size_mm: float) -> float:
        """:meth:`out_of_reach_s` of the part resting at ``theta_deg`` against the
        ``side`` stop of the fence tilted to ``tilt_deg`` (an eject or reject swings it
        away from there)."""
        _, com = self.at_stop_mm(part, theta_deg, side)
        (cx,), (cy,) = (a[:, 0] for a in self.world_mm(com[None, :], np.array([tilt_deg])))
        return self.out_of_reach_s(np.array([cx, cy]), size_mm)

    def at_stop_mm(self, part: Part, theta_deg: float, side: str) -> tuple[
            NDArray[np.float64], NDArray[np.float64]]:
        """The part resting at ``theta_deg`` against the ``side`` stop, in the pivot frame
        with the fence at 0 deg (x along the fence from the pivot, y off its face): hull
        vertices, shape (m, 2), and centre of mass, shape (2,), mm (read-only)."""
        hull, com, _ = _at_stop(part, float(theta_deg), side, self.station)
        return hull, com

    # ------------------------------------------------------------------ checks

    def belt_excess_mm(self, points_fence: NDArray[np.float64],
                       angle_deg: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                NDArray[np.float64]]:
        """How far the points pass the right and the left belt edge (less the margin)
        at each angle, arrays (k,) (<= 0: on the belt)."""
        x, _ = self.world_mm(points_fence, angle_deg)
        return x.max(axis=1) - self.belt_hi_mm, self.belt_lo_mm - x.min(axis=1)

    def action_limit(self, part: Part, theta_deg: float, alpha_deg: float, *,
                     tilt_deg: float = MAX_TILT_DEG) -> Limit | None:
        """The first limit a stable push of ``alpha_deg`` of the part resting at
        ``theta_deg`` meets (tilt, push, release, re-catch), None when it runs.

        ``tilt_deg`` is the tilt before the push (the planners do not know it yet:
        every tilt up to it is checked)."""
        if not -180.0 < alpha_deg < 180.0:
            raise ValueError(f"alpha_deg: expected in (-180, 180), got {alpha_deg!r}")
        t = _tables(part, float(theta_deg), self.station, self.supports)
        return t.limit(float(alpha_deg), float(tilt_deg))

    def exit_limit(self, part: Part, theta_deg: float, side: str, *,
                   tilt_deg: float = MAX_TILT_DEG) -> Limit | None:
        """The limit an eject (``side="right"``) or reject (``"left"``) of the part
        resting at ``theta_deg`` meets: the tilt to the stop must keep it on the belt."""
        t = _tables(part, float(theta_deg), self.station, self.supports)
        return t.tilt_limit(side, "eject" if side == "right" else "reject", float(tilt_deg))

    def release_shortfall_mm(self, part: Part, theta_deg: float, s_mm: float,
                             side: Stop = "right") -> float:
        """How far the part resting at ``theta_deg`` with its centre of mass ``s_mm``
        along the fence from the pivot must still slide toward the ``side`` stop before
        a release swings the fence away from it (to -90 deg for ``"right"``, +90 for
        ``"left"``): until every point of it lies :data:`RELEASE_CLEARANCE_MM` beyond the
        pivot on that side (0: it already does; either swing's upstream arm hits a part
        nearer the pivot or across it), mm."""
        lo, hi, _, _ = hull_extent_mm(part, float(theta_deg))
        clear = s_mm + lo if side == "right" else -(s_mm + hi)
        return max(0.0, RELEASE_CLEARANCE_MM - clear)

    def landing_mm(self, part: Part, theta_deg: float, alpha_deg: float) -> float:
        """Where the part resting at ``theta_deg`` lands along the fence (centre of mass
        from the pivot, mm) after the stable push of ``alpha_deg``, the release and the
        re-catch (with its centre of mass in place along the fence)."""
        t = _tables(part, float(theta_deg), self.station, self.supports)
        side = "right" if alpha_deg >= 0 else "left"
        return float(t._recatch(np.array([float(alpha_deg)]), side)[0, 2])

    def release_slide_mm(self, side: Stop) -> float:
        """How far a part must slide toward the ``side`` stop, from anywhere on the fence,
        to lie clear of the pivot for a release (the pivot's distance from the other stop
        plus :data:`RELEASE_CLEARANCE_MM`), mm."""
        f = self.station.fence
        return (-f.left_mm if side == "right" else f.right_mm) + RELEASE_CLEARANCE_MM

    def release_limit(self, part: Part, theta_deg: float, side: Stop, *,
                      tilt_deg: float = MAX_TILT_DEG) -> Limit | None:
        """The limit a release after a tilt toward ``side`` meets (the eject toward the
        right stop, the reject toward the left): the tilt must keep the part on the belt
        (as :meth:`exit_limit`) and the part must fit between the pivot's clearance and
        the stop, so that the slide can carry it clear of the pivot."""
        primitive = "eject" if side == "right" else "reject"
        got = self.exit_limit(part, theta_deg, side, tilt_deg=tilt_deg)
        if got is not None:
            return got
        f = self.station.fence
        lo, hi, _, _ = hull_extent_mm(part, float(theta_deg))
        room = (f.right_mm if side == "right" else -f.left_mm) - RELEASE_CLEARANCE_MM
        if hi - lo > room:
            return Limit("release_pivot", primitive, None, hi - lo - room,
                         f"the release {'eject' if side == 'right' else 'reject'} of the "
                         f"{part.name} needs it clear of the pivot by "
                         f"{RELEASE_CLEARANCE_MM:g} mm on the {side} arm, but it is "
                         f"{hi - lo:.0f} mm long on the fence and the arm leaves "
                         f"{room:.0f} mm; lengthen the fence, move the pivot or use "
                         "[station] eject = \"stop\"")
        return None

    def executable(self, part: Part, theta_deg: float, *, tilt_deg: float = MAX_TILT_DEG,
                   hold: bool = True) -> tuple[tuple[float, float], ...]:
        """Actions (deg) the station executes for the part resting at ``theta_deg``: sorted
        disjoint open intervals in (-max_action_deg, max_action_deg), on a
        :data:`STEP_DEG` grid (each end a grid point at which every check passes).

        ``hold=False`` leaves out the stable-push condition (for an edge the part given
        does not rest on: a class of shapes may, the nominal part cannot be held there)."""
        t = _tables(part, float(theta_deg), self.station, self.supports, hold)
        return t.executable if tilt_deg == MAX_TILT_DEG else t.executable_with(float(tilt_deg))


# ---------------------------------------------------------------------- tables

@lru_cache(maxsize=4096)
def hull_extent_mm(part: Part, theta_deg: float) -> tuple[float, float, float, float]:
    """(min x, max x, min y, max y) of the part's hull about its centre of mass, turned
    to ``theta_deg`` (fence frame: x along the fence, y off its face), mm."""
    c, s = math.cos(math.radians(theta_deg)), math.sin(math.radians(theta_deg))
    q = part.hull_points - part.com
    x = c * q[:, 0] - s * q[:, 1]
    y = s * q[:, 0] + c * q[:, 1]
    return float(x.min()), float(x.max()), float(y.min()), float(y.max())


@lru_cache(maxsize=4096)
def _at_stop(part: Part, theta_deg: float, side: str, station: StationGeometry) -> tuple[
        NDArray[np.float64], NDArray[np.float64], RestingGeometry]:
    """(hull in the pivot frame, centre of mass in the pivot frame, the resting geometry
    in the fence-middle frame of :mod:`~planning.mechanics.limits`) of the part at the
    ``side`` stop."""
    f = station.fence
    geo = resting_geometry(part, theta_deg, side, half_length_mm=f.half_length_mm,
                           stop_height_mm=f.stop_height_mm)
    shift = np.array([pivot_x_mm(f), 0.0])
    hull = np.asarray(geo.hull_mm - shift, dtype=np.float64)
    hull.setflags(write=False)
    com = np.asarray(geo.com_mm - shift, dtype=np.float64)
    return hull, com, geo


class _Tables:
    """Every check of one state on one station, on the action grid, computed at once."""

    def __init__(self, part: Part, theta_deg: float, station: StationGeometry,
                 supports: int, hold: bool) -> None:
        self.station, self.theta, self.part = station, theta_deg, part
        self.ws = Workspace(station, supports=supports)
        self.pa = push_align(part)
        f, b = station.fence, station.belt
        n = round(180.0 / STEP_DEG)
        self.grid = np.arange(-n + 1, n, dtype=np.float64) * STEP_DEG  # open (-180, 180)
        self.zero = n - 1  # index of 0 deg
        sup = support_grid(part, supports)
        omega = math.radians(f.push_speed_dps)
        self.at_stop: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        self.first_turn: dict[str, float] = {}
        self._tilt: dict[tuple[str, str, float], Limit | None] = {}
        for side in ("right", "left"):
            hull, com, geo = _at_stop(part, theta_deg, side, station)
            self.at_stop[side] = (hull, com)
            # Stable push: the first fence angle (each way from 0, on a HOLD_STEP_DEG
            # grid) at which the part would turn on the fence.
            sign = 1.0 if side == "right" else -1.0
            steps = np.arange(0.0, min(f.max_action_deg, 180.0) + HOLD_STEP_DEG,
                              HOLD_STEP_DEG)
            holds = push_hold(geo, support_grid_fence(part, theta_deg, geo, sup),
                              fence_angle_deg=sign * steps,
                              v_over_omega_mm=b.speed_mm_s / omega, pivot_x_mm=pivot_x_mm(f),
                              pivot_radius_mm=f.pivot_radius_mm,
                              ccw=side == "right") if hold else ["held"] * steps.size
            turning = [a for a, h in zip(steps.tolist(), holds, strict=True) if h == "turns"]
            self.first_turn[side] = sign * (turning[0] if turning else 180.0)
        # Every grid action's checks: the push sweep from 0 (the tilt is checked once per
        # side), then release and re-catch at the action itself.
        self.sweep = np.zeros((self.grid.size, 2))  # worst (right, left) belt excess
        for side, sl in (("right", slice(self.zero, None)), ("left", slice(None, self.zero + 1))):
            ex_r, ex_l = self.ws.belt_excess_mm(self.at_stop[side][0], self.grid[sl])
            ex = np.column_stack([ex_r, ex_l])
            if side == "left":
                ex = np.maximum.accumulate(ex[::-1], axis=0)[::-1]
            else:
                ex = np.maximum.accumulate(ex, axis=0)
            self.sweep[sl] = ex
        self.release_hits = np.zeros(self.grid.size, dtype=bool)
        self.catch = np.zeros((self.grid.size, 3))  # (into left, into right, s along)
        for side, sl in (("right", slice(self.zero, None)), ("left", slice(None, self.zero))):
            self.release_hits[sl] = self._release(self.grid[sl], side)
            self.catch[sl] = self._recatch(self.grid[sl], side)
        ok = (np.abs(self.grid) < f.max_action_deg) & (self.sweep.max(axis=1) <= 0.0)
        ok &= ~self.release_hits & (self.catch[:, :2].max(axis=1) <= 0.0)
        ok &= np.where(self.grid >= 0, self.grid < self.first_turn["right"] - 1e-9,
                       self.grid > self.first_turn["left"] + 1e-9)
        self._ok = ok
        self.executable = self.executable_with(MAX_TILT_DEG)

    def executable_with(self, tilt_deg: float) -> tuple[tuple[float, float], ...]:
        """The executable intervals when the tilt before each push is at most
        ``tilt_deg``."""
        ok = self._ok.copy()
        for side in ("right", "left"):
            if self.tilt_limit(side, "tilt", tilt_deg) is not None:
                ok &= (self.grid < 0) if side == "right" else (self.grid >= 0)
        return _intervals(ok, self.grid)

    # -- vectorised checks --------------------------------------------------------

    def _release(self, alpha: NDArray[np.float64], side: str) -> NDArray[np.bool_]:
        """The fence returns from alpha to 0: the right arm (0..right_mm along it) sweeps
        the polar angles between 0 and alpha about the pivot, the left arm
        (0..-left_mm) those between 180 and 180 + alpha; does either cross the part?"""
        f = self.station.fence
        pts = _outline(self.at_stop[side][0])
        ang0 = np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))[None, :]
        rad = np.hypot(pts[:, 0], pts[:, 1])[None, :]
        a = alpha[:, None]
        hits = np.zeros((alpha.size, pts.shape[0]), dtype=bool)
        for start, length in ((0.0, f.right_mm), (180.0, -f.left_mm)):
            rel = (ang0 + a - start) % 360.0
            inside = np.where(a >= 0, (rel > 1e-6) & (rel < a - 1e-6),
                              (rel < 360.0 - 1e-6) & (rel > 360.0 + a + 1e-6))
            hits = hits | (inside & (rad <= length + 1.0))
        out: NDArray[np.bool_] = np.asarray(hits.any(axis=1), dtype=bool)
        return out

    def _recatch(self, alpha: NDArray[np.float64], side: str) -> NDArray[np.float64]:
        """The released part drifts onto the fence at 0 and turns to its new edge with
        its centre of mass in place along the fence: (how far it reaches into the left
        stop, into the right stop, where it lands along the fence), each (k,), mm."""
        f = self.station.fence
        com = self.at_stop[side][1]
        cx, _ = _rot(com[None, :], alpha)
        origin = self.ws.fence_origin_mm(alpha)
        s = cx[:, 0] + origin[:, 0] - self.ws.pivot[0]
        start = (self.theta + alpha) % 360.0
        end = self.pa.push(start)
        d = (end - start + 180.0) % 360.0 - 180.0  # the catch turns the short way
        q = np.asarray(self.part.hull_points - self.part.com, dtype=np.float64)
        thetas = start[:, None] + d[:, None] * np.linspace(0.0, 1.0, _CATCH_SAMPLES)[None, :]
        xs, _ = _rot(q, thetas.ravel())
        xs = xs.reshape(alpha.size, _CATCH_SAMPLES * q.shape[0])
        into_left = (f.left_mm + STOP_MARGIN_MM) - (s + xs.min(axis=1))
        into_right = (s + xs.max(axis=1)) - (f.right_mm - STOP_MARGIN_MM)
        return np.column_stack([into_left, into_right, s])

    # -- why ------------------------------------------------------------------------

    def tilt_limit(self, side: str, primitive: str, tilt_deg: float) -> Limit | None:
        key = (side, primitive, tilt_deg)
        if key not in self._tilt:
            self._tilt[key] = self._tilt_limit(side, primitive, tilt_deg)
        return self._tilt[key]

    def _tilt_limit(self, side: str, primitive: str, tilt_deg: float) -> Limit | None:
        hull = self.at_stop[side][0]
        sign = -1.0 if side == "right" else 1.0
        tilt = np.linspace(0.0, tilt_deg, max(2, math.ceil(tilt_deg / STEP_DEG) + 1))
        ex_r, ex_l = self.ws.belt_excess_mm(hull, sign * tilt)
        worst_r, worst_l = float(ex_r.max()), float(ex_l.max())
        if max(worst_r, worst_l) <= 0.0:
            return None
        edge = "right" if worst_r >= worst_l else "left"
        what = (f"the tilt to the {side} stop" if primitive == "tilt"
                else f"the {primitive} from the {side} stop")
        return Limit("belt_edge", primitive, None, max(worst_r, worst_l),
                     f"{what} puts the {self.part.name} {max(worst_r, worst_l):.0f} mm past "
                     f"the belt's {edge} edge (margin {BELT_MARGIN_MM:g} mm): the {side} stop "
                     "lies beyond the belt; widen the belt or move the pivot")

    def limit(self, alpha: float, tilt_deg: float) -> Limit | None:
        """The first limit the push of ``alpha`` after a tilt of at most ``tilt_deg``
        meets, checked at alpha itself (the sweep sampled every STEP_DEG up to it)."""
        name, f = self.part.name, self.station.fence
        side = "right" if alpha >= 0 else "left"
        got = self.tilt_limit(side, "tilt", tilt_deg)
        if got is not None:
            return Limit(got.kind, "tilt", alpha, got.excess_mm,
                         f"before the {alpha:+.1f} deg push, {got.message}")
        if abs(alpha) >= f.max_action_deg:
            return Limit("max_action", "push", alpha, 0.0,
                         f"the {alpha:+.1f} deg push is larger than the station executes "
                         f"([fence].max_action_deg {f.max_action_deg:g})")
        a = np.array([alpha])
        sweep = np.linspace(0.0, alpha, max(2, math.ceil(abs(alpha) / STEP_DEG) + 1))
        ex_r, ex_l = self.ws.belt_excess_mm(self.at_stop[side][0], sweep)
        worst_r, worst_l = float(ex_r.max()), float(ex_l.max())
        if max(worst_r, worst_l) > 0.0:
            edge = "right" if worst_r >= worst_l else "left"
            excess = max(worst_r, worst_l)
            return Limit("belt_edge", "push", alpha, excess,
                         f"the {alpha:+.1f} deg push carries the {name} {excess:.0f} mm past "
                         f"the belt's {edge} edge (margin {BELT_MARGIN_MM:g} mm); widen the "
                         "belt or move the pivot")
        turn = self.first_turn[side]
        if abs(alpha) >= abs(turn) - 1e-9:
            return Limit("turns_on_fence", "push", alpha, 0.0,
                         f"the {alpha:+.1f} deg push turns the {name} on the fence at "
                         f"{turn:+.1f} deg (the {side} stop cannot hold it at belt "
                         f"{self.station.belt.speed_mm_s:g} mm/s and push "
                         f"{f.push_speed_dps:g} deg/s, Figs. 4.6-4.7); slow the belt or "
                         "speed up the push")
        if bool(self._release(a, side)[0]):
            return Limit("release", "release", alpha, 0.0,
                         f"after the {alpha:+.1f} deg push the fence's return to 0 deg sweeps "
                         f"through the {name} (it lies behind the fence's other arm); use a "
                         "smaller push or move the pivot")
        into_left, into_right, s = self._recatch(a, side)[0].tolist()
        if max(into_left, into_right) > 0.0:
            stop = "left" if into_left >= into_right else "right"
            return Limit("recatch", "catch", alpha, max(into_left, into_right),
                         f"after the {alpha:+.1f} deg push the {name} is caught "
                         f"{max(into_left, into_right):.0f} mm into the {stop} stop (it lands "
                         f"{s:+.0f} mm from the pivot along the fence, the stops are at "
                         f"{f.left_mm:+.0f} and {f.right_mm:+.0f} mm, margin "
                         f"{STOP_MARGIN_MM:g} mm); lengthen the fence or move the pivot")
        return None


@lru_cache(maxsize=4096)
def _tables(part: Part, theta_deg: float, station: StationGeometry, supports: int,
            hold: bool = True) -> _Tables:
    return _Tables(part, theta_deg, station, supports, hold)
