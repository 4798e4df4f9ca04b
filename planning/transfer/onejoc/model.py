"""The 1JOC model (thesis §3.2.1-3.2.2): a fence on one revolute joint over a belt.

The pivot is the origin; the fence at angle ``theta`` (deg, counter-clockwise from +x) is
the segment from the pivot of length ``fence_length_mm``; the belt is the half plane
x > 0 drifting toward -y at ``belt_speed_mm_s``. A *configuration* ``(edge, r)`` has the
fence at 0 and the part on the +y side with hull edge ``(i, j)`` flush on it (i then j
counter-clockwise, so i is nearer the pivot) and vertex i at distance r from the pivot.

Per stable edge this module computes what the primitives need:

* the **edge frame** (origin at i, x along i->j, y the inward normal): the centre of mass
  at ``(s, h)``, every hull vertex at ``(a_v, p_v)`` (used by constraint 3.12);
* the **jog range** ``[theta_min, theta_max]`` of fixed fence angles at which the part stays
  on the edge (Lemma 3.2): the belt's drag (through the centre of mass, toward -y) must
  meet the edge inside it (``theta < beta_i`` raising, ``|theta| < beta_j`` lowering),
  lie in the fence's friction cone (``|theta| <= atan(mu)``), and the released part must
  fall back onto the same edge pivoting about i (``|theta| < min(beta_i, exterior_i)``);
  a fraction of that range (``jog_fraction``) is used;
* the **minimum stable radius** (Fig. 3.8): from the station file, or a conservative
  estimate. While the fence turns counter-clockwise at ``omega`` with the part, the part
  moves relative to the belt about the net centre of rotation ``(-v / omega, 0)`` (world),
  which sweeps a semicircle about the pivot in the part's frame as the fence turns from
  -90 to 90 deg. The push is taken to be stable at a fence angle when, for every support
  pressure distribution inside the circle of radius ``a`` about the centre of mass, the
  belt's friction force (direction within ``asin(a / R)`` of the centre of mass's
  relative velocity, line of action within ``a^2 / (R - a)`` of the centre of mass, R the
  distance from the centre of rotation to the centre of mass) can be balanced by the fence:
  its direction inside the friction cone and its line meeting the edge strictly inside.
  The estimate is the smallest r stable at every fence angle (1 deg grid, bisection),
  times 1.05.

Metastable edges (the centre of mass above an end of the edge) are not stable and never
used (§3.2.2 remark).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planning.errors import InvalidParameters
from planning.mechanics.edges import stable_edge_frames
from planning.mechanics.station import StationGeometry
from planning.mechanics.workspace import BELT_MARGIN_MM
from planning.part import Part

__all__ = [
    "JOG_FRACTION",
    "JocEdge",
    "OneJocStation",
    "estimate_min_stable_radius_mm",
    "joc_edges",
    "rotating_push_stable",
]

#: Fraction of the stable fixed-angle range used for jogs.
JOG_FRACTION = 0.8

_RHO_FACTOR = 1.05


@dataclass(frozen=True, slots=True)
class OneJocStation:
    """Station parameters of the 1JOC (from the station file's ``[belt]``, ``[fence]``,
    ``[onejoc]``).

    Attributes
    ----------
    belt_speed_mm_s : float
    fence_length_mm : float
    push_speed_dps : float
        omega_stable: fence speed while it carries the part (stable pushes).
    drop_speed_dps : float
        omega_drop: fence speed when it drops away from the part.
    friction : float
        Fence-part friction coefficient.
    min_stable_radius_mm : float or mapping (i, j) -> float or None
        From ``[onejoc]``; None (or an edge missing from the mapping): estimated.
    belt_width_mm : float or None
        The belt's far (right) edge, as x from the pivot: the part stays at
        ``x < belt_width_mm``; None: unbounded (the thesis assumes a belt wider than the
        fence is long).
    belt_near_mm : float
        The belt's near (left) edge, as x from the pivot, >= 0: the part stays at
        ``x > belt_near_mm`` (0: the thesis's half plane x > 0, the pivot at the belt's
        edge or on the belt).

    :meth:`from_geometry` takes all of it from the station's
    :class:`~planning.mechanics.station.StationGeometry`, with the belt edges less
    :data:`planning.mechanics.workspace.BELT_MARGIN_MM`.
    """

    belt_speed_mm_s: float = 20.0
    fence_length_mm: float = 250.0
    push_speed_dps: float = 30.0
    drop_speed_dps: float = 30.0
    friction: float = 0.3
    min_stable_radius_mm: float | Mapping[tuple[int, int], float] | None = None
    belt_width_mm: float | None = None
    belt_near_mm: float = 0.0

    @classmethod
    def from_geometry(
        cls, geometry: StationGeometry, *,
        min_stable_radius_mm: float | Mapping[tuple[int, int], float] | None = None,
    ) -> OneJocStation:
        """The 1JOC of a station: belt speed, fence speeds and friction as given, the fence
        from the pivot to its right stop (``length_mm - pivot_along_mm``: the whole fence
        for the 1JOC of ch. 3, ``pivot_along_mm = 0``; a station that does not place its
        pivot along the fence, None, is taken as that 1JOC too), and the belt's edges (the
        station frame: the belt spans ``-width / 2 <= x <= width / 2``, the pivot at
        ``fence.pivot_mm``) in the pivot's frame, each less ``BELT_MARGIN_MM``.

        Raises
        ------
        InvalidParameters
            The fence has no arm over the belt, or the pivot lies beyond the belt's right
            edge.
        """
        b, f = geometry.belt, geometry.fence
        px = float(f.pivot_mm[0])
        far = 0.5 * b.width_mm - px - BELT_MARGIN_MM
        near = max(0.0, -0.5 * b.width_mm - px + BELT_MARGIN_MM)
        arm = f.length_mm - (0.0 if f.pivot_along_mm is None else f.pivot_along_mm)
        if arm <= 0.0:
            raise InvalidParameters(
                "[fence].pivot_along_mm: the pivot is at the fence's right stop, so no fence "
                "runs over the belt from it (the 1JOC of ch. 3 has its pivot at the left end, 0)")
        if far <= near:
            raise InvalidParameters(
                f"[fence].pivot_mm: the pivot at x = {px:g} mm leaves no belt to its right "
                f"(belt edges at +-{0.5 * b.width_mm:g} mm, margin {BELT_MARGIN_MM:g} mm)")
        return cls(belt_speed_mm_s=b.speed_mm_s, fence_length_mm=arm,
                   push_speed_dps=f.push_speed_dps, drop_speed_dps=f.drop_speed_dps,
                   friction=f.friction, min_stable_radius_mm=min_stable_radius_mm,
                   belt_width_mm=far, belt_near_mm=near)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.belt_near_mm) and self.belt_near_mm >= 0.0):
            raise InvalidParameters(
                f"belt_near_mm: expected a number >= 0, got {self.belt_near_mm!r}")
        if self.belt_width_mm is not None and not (
            math.isfinite(self.belt_width_mm) and self.belt_width_mm > 0.0
        ):
            raise InvalidParameters(
                f"belt_width_mm: expected a number > 0 or None, got {self.belt_width_mm!r}"
            )
        for name in ("belt_speed_mm_s", "fence_length_mm", "push_speed_dps", "drop_speed_dps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise InvalidParameters(f"{name}: expected a finite number > 0, got {v!r}")
        if not (math.isfinite(self.friction) and self.friction >= 0.0):
            raise InvalidParameters(f"friction: expected a number >= 0, got {self.friction!r}")
        msr = self.min_stable_radius_mm
        values = (
            list(msr.values()) if isinstance(msr, Mapping) else ([] if msr is None else [msr])
        )
        for v in values:
            if not (math.isfinite(v) and v > 0.0):
                raise InvalidParameters(
                    f"min_stable_radius_mm: expected numbers > 0 mm, got {v!r}"
                )

    @property
    def omega_stable_rad_s(self) -> float:
        return math.radians(self.push_speed_dps)

    @property
    def omega_drop_rad_s(self) -> float:
        return math.radians(self.drop_speed_dps)

    def given_min_stable_radius_mm(self, edge: tuple[int, int]) -> float | None:
        msr = self.min_stable_radius_mm
        if isinstance(msr, Mapping):
            v = msr.get(edge)
            return None if v is None else float(v)
        return None if msr is None else float(msr)


@dataclass(frozen=True, slots=True, eq=False)
class JocEdge:
    """A stable edge of a part on the 1JOC fence.

    Attributes
    ----------
    edge : (int, int)
    hull_index : int
    phi_deg : float
        Part orientation with this edge flush on the fence at 0 deg, [0, 360).
    length_mm : float
    com_mm : (float, float)
        Centre of mass ``(s, h)`` in the edge frame.
    along_mm, perp_mm : ndarray, shape (m,)
        Hull vertices ``(a_v, p_v)`` in the edge frame, hull order.
    beta_i_deg, beta_j_deg, exterior_i_deg, exterior_j_deg : float
    jog_max_deg, jog_min_deg : float
        The jog range used (``jog_min_deg <= 0 <= jog_max_deg``).
    min_stable_radius_mm : float
        ``inf`` when no radius is stable.
    min_stable_radius_given : bool
        True when it came from the station file.
    r_min_mm, r_max_mm : float
        Radii at which the part at fence 0 lies on the belt (x > ``belt_near_mm``) and its
        edge on the fence; with a belt width, ``r_max`` also keeps every vertex within
        ``belt_width_mm`` of the pivot, so that no fence motion carries the part past the
        belt's far side.
    """

    edge: tuple[int, int]
    hull_index: int
    phi_deg: float
    length_mm: float
    com_mm: tuple[float, float]
    along_mm: NDArray[np.float64]
    perp_mm: NDArray[np.float64]
    beta_i_deg: float
    beta_j_deg: float
    exterior_i_deg: float
    exterior_j_deg: float
    jog_max_deg: float
    jog_min_deg: float
    min_stable_radius_mm: float
    min_stable_radius_given: bool
    r_min_mm: float
    r_max_mm: float

    def vertex_frame(self, hull_index: int) -> tuple[float, float]:
        """``(a_v, p_v)`` of a hull vertex."""
        return float(self.along_mm[hull_index]), float(self.perp_mm[hull_index])


def rotating_push_stable(
    s_mm: float,
    h_mm: float,
    length_mm: float,
    a_mm: float,
    r_mm: float,
    fence_deg: float,
    rho_mm: float,
    friction: float,
) -> bool:
    """Whether the conservative test of the module docstring holds at one fence angle.

    Parameters
    ----------
    s_mm, h_mm : float
        Centre of mass in the edge frame.
    length_mm : float
        Edge length.
    a_mm : float
        Radius of the circle about the centre of mass that contains the part.
    r_mm : float
        Contact radius (pivot to vertex i).
    fence_deg : float
        Fence angle.
    rho_mm : float
        ``v / omega``: distance of the net centre of rotation from the pivot.
    friction : float
    """
    t = math.radians(fence_deg)
    cx, cy = -rho_mm * math.cos(t), rho_mm * math.sin(t)
    dx, dy = r_mm + s_mm - cx, h_mm - cy
    big_r = math.hypot(dx, dy)
    if big_r <= a_mm * 1.000001:
        return False
    fx, fy = -dy, dx  # direction of the centre of mass's velocity relative to the belt
    if fy <= 0.0:
        return False
    psi = math.atan2(fx, fy)  # angle of the fence force from the edge normal
    cos_spread = math.sqrt(1.0 - (a_mm / big_r) ** 2)
    delta = math.atan(a_mm * a_mm / (big_r * (big_r - a_mm) * cos_spread))
    if abs(psi) + delta > math.atan(friction):
        return False
    ecc = 2.0 * a_mm * a_mm / ((big_r - a_mm) * cos_spread)
    gx, gy = r_mm + s_mm, h_mm
    for p in (psi - delta, psi + delta):
        if abs(p) >= math.pi / 2:
            return False
        x_hit = gx - gy * math.tan(p)
        spread = ecc / math.cos(p)
        if not (r_mm < x_hit - spread and x_hit + spread < r_mm + length_mm):
            return False
    return True


def estimate_min_stable_radius_mm(
    s_mm: float,
    h_mm: float,
    length_mm: float,
    a_mm: float,
    station: OneJocStation,
    *,
    r_limit_mm: float | None = None,
) -> float:
    """The conservative minimum stable radius of Fig. 3.8 (mm; ``inf`` if none up to the limit).

    ``r_limit_mm`` defaults to 20 fence lengths.
    """
    rho = station.belt_speed_mm_s / station.omega_stable_rad_s
    angles = np.linspace(-90.0, 90.0, 181)
    limit = 20.0 * station.fence_length_mm if r_limit_mm is None else r_limit_mm

    def ok(r: float) -> bool:
        return all(
            rotating_push_stable(s_mm, h_mm, length_mm, a_mm, r, float(th), rho, station.friction)
            for th in angles
        )

    lo, hi = 0.0, max(1.0, a_mm)
    while not ok(hi):
        lo, hi = hi, hi * 1.5
        if hi > limit:
            return math.inf
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-3:
            break
    return hi * _RHO_FACTOR


def _belt_r_max(station: OneJocStation, along: NDArray[np.float64],
                perp: NDArray[np.float64]) -> float:
    """Largest r keeping every vertex within ``belt_width_mm`` of the pivot.

    Then no fence angle can carry a vertex past the belt's far side (x <= distance from
    the pivot), whatever jogs and turns do between configurations.
    """
    w = station.belt_width_mm
    if w is None:
        return math.inf
    if float(np.max(perp)) >= w:
        return -math.inf
    return float(np.min(np.sqrt(w * w - perp * perp) - along))


def joc_edges(
    part: Part, station: OneJocStation, *, jog_fraction: float = JOG_FRACTION
) -> tuple[JocEdge, ...]:
    """The part's stable edges with everything the 1JOC planner needs, in hull order."""
    if not (0.0 < jog_fraction <= 1.0):
        raise InvalidParameters(f"jog_fraction: expected 0 < f <= 1, got {jog_fraction!r}")
    pts = part.hull_points
    a_mm = part.size_mm
    mu_deg = math.degrees(math.atan(station.friction))
    out: list[JocEdge] = []
    for f in stable_edge_frames(part):
        rel = pts - f.start_mm
        along = rel @ f.tangent
        perp = rel @ f.inward_normal
        s, h, length = f.com_along_mm, f.com_height_mm, f.length_mm
        up = min(f.beta_i_deg, f.exterior_i_deg, mu_deg)
        down = min(f.beta_i_deg, f.exterior_i_deg, f.beta_j_deg, mu_deg)
        given = station.given_min_stable_radius_mm(f.edge)
        rst = (
            given
            if given is not None
            else estimate_min_stable_radius_mm(s, h, length, a_mm, station)
        )
        e = f.vector_mm
        out.append(
            JocEdge(
                edge=f.edge,
                hull_index=f.hull_index,
                phi_deg=(-math.degrees(math.atan2(e[1], e[0]))) % 360.0,
                length_mm=length,
                com_mm=(s, h),
                along_mm=along,
                perp_mm=perp,
                beta_i_deg=f.beta_i_deg,
                beta_j_deg=f.beta_j_deg,
                exterior_i_deg=f.exterior_i_deg,
                exterior_j_deg=f.exterior_j_deg,
                jog_max_deg=jog_fraction * up,
                jog_min_deg=-jog_fraction * down,
                min_stable_radius_mm=float(rst),
                min_stable_radius_given=given is not None,
                r_min_mm=max(0.0, station.belt_near_mm - float(along.min())),
                r_max_mm=min(station.fence_length_mm - length, _belt_r_max(station, along, perp)),
            )
        )
    return tuple(out)
