"""The Peshkin distance: how far a fence must push a part to turn it flush (thesis App. A).

Peshkin and Sanderson (1988) bound the distance a fence must translate in contact with a
part before an edge of the part rotates into alignment with it. With no slip at the
contact, the slowest rotation consistent with sticking ("sticking-slowest") gives, for a
pivot at distance ``c`` from the centre of mass of a part circumscribed by a circle of
radius ``a`` about its centre of mass,

    m = (a^2 + c^2) / (2 c) * ( ln|(1 - cos b2) / (1 + cos b2)|
                              - ln|(1 - cos b1) / (1 + cos b1)| )

where ``b`` is the angle between the line of motion (the push direction) and the line
from the contact to the centre of mass, ``b1`` its value at the start of the pivot and
``b2`` at the end. During a pivot b grows from b1 to b2 = b1 + (rotation), 0 < b < 90 deg.

Uses:

* pose plans (thesis ch. 2): every reorient push must be at least the Peshkin distance
  of its reorientation times a safety factor (thesis: 1.15, because centres of mass are
  never known exactly), :func:`reorient_distance_mm`;
* catches on the station (the belt drives the part into the fence): the belt travel,
  hence the time, a catch needs before the part rests, :func:`catch_distance_mm`
  (a catch that rolls over unstable edges is the sum over its pivots).

The bound is for a fence that does not let the contact slide. On the station's
low-friction fence a part may also slide, which only shortens the turn, so the bound
remains a safe catch time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planning.errors import InvalidParameters
from planning.mechanics.contact import PivotSegment, settle_on_fence
from planning.part import Part

__all__ = [
    "SAFETY_FACTOR",
    "CatchDistance",
    "catch_distance_mm",
    "circumscribing_radius_mm",
    "peshkin_distance_mm",
    "pivot_distance_mm",
]

#: The thesis's safety factor on computed Peshkin distances (§2.6).
SAFETY_FACTOR = 1.15


def _log_ratio(beta_rad: float) -> float:
    """ln((1 - cos b) / (1 + cos b)) = 2 ln tan(b / 2); -inf at b = 0."""
    if beta_rad <= 0.0:
        return -math.inf
    return 2.0 * math.log(math.tan(0.5 * beta_rad))


def peshkin_distance_mm(
    a_mm: float,
    c_mm: float,
    beta_start_deg: float,
    beta_end_deg: float,
    *,
    safety_factor: float = 1.0,
) -> float:
    """Push distance (mm) that guarantees a sticking pivot from ``beta_start`` to ``beta_end``.

    Parameters
    ----------
    a_mm : float
        Radius of the smallest circle about the centre of mass that contains the part
        (mm, > 0).
    c_mm : float
        Distance from the contact (pivot) to the centre of mass (mm, 0 < c <= a).
    beta_start_deg, beta_end_deg : float
        Angle between the push direction and the contact-to-centre-of-mass line at the
        start and the end of the pivot (deg, ``0 <= start <= end < 90``).
    safety_factor : float, keyword-only
        Multiplies the distance (>= 1; the pose planner uses :data:`SAFETY_FACTOR`).

    Returns
    -------
    float
        mm; ``inf`` when ``beta_start_deg == 0`` (the part balanced on its contact).

    Raises
    ------
    InvalidParameters
        Naming the argument that is out of range.
    """
    for name, value in (("a_mm", a_mm), ("c_mm", c_mm)):
        if not (math.isfinite(value) and value > 0.0):
            raise InvalidParameters(f"{name}: expected a finite number > 0, got {value!r}")
    if c_mm > a_mm * (1.0 + 1e-9):
        raise InvalidParameters(
            f"c_mm: the contact lies inside the circumscribing circle, so c <= a; "
            f"got c_mm={c_mm!r} > a_mm={a_mm!r}"
        )
    if not (math.isfinite(beta_start_deg) and 0.0 <= beta_start_deg < 90.0):
        raise InvalidParameters(
            f"beta_start_deg: expected 0 <= beta < 90, got {beta_start_deg!r}"
        )
    if not (math.isfinite(beta_end_deg) and beta_start_deg <= beta_end_deg < 90.0):
        raise InvalidParameters(
            f"beta_end_deg: expected beta_start_deg <= beta < 90, got {beta_end_deg!r}"
        )
    if not (math.isfinite(safety_factor) and safety_factor >= 1.0):
        raise InvalidParameters(
            f"safety_factor: expected a finite number >= 1, got {safety_factor!r}"
        )
    if beta_end_deg == beta_start_deg:
        return 0.0
    lo = _log_ratio(math.radians(beta_start_deg))
    if lo == -math.inf:
        return math.inf
    hi = _log_ratio(math.radians(beta_end_deg))
    return safety_factor * (a_mm * a_mm + c_mm * c_mm) / (2.0 * c_mm) * (hi - lo)


def circumscribing_radius_mm(part: Part) -> float:
    """Radius ``a`` (mm) of the smallest circle about the centre of mass containing the part."""
    return part.size_mm


def pivot_distance_mm(
    part: Part, segment: PivotSegment, *, safety_factor: float = 1.0
) -> float:
    """Peshkin distance (mm) of one pivot of a settling motion (see
    :mod:`planning.mechanics.contact`)."""
    return peshkin_distance_mm(
        circumscribing_radius_mm(part),
        min(segment.c_mm, circumscribing_radius_mm(part)),
        segment.beta_start_deg,
        segment.beta_end_deg,
        safety_factor=safety_factor,
    )


@dataclass(frozen=True, slots=True)
class CatchDistance:
    """How a catch from a given orientation ends and how far it must be pushed.

    Attributes
    ----------
    distance_mm : float
        Sum of the Peshkin distances of the pivots (times the safety factor); 0 when
        the part already rests on a stable edge.
    theta_deg : float
        Resting orientation, in [0, 360).
    edge : (int, int)
        The stable edge flush on the fence (indices into ``part.vertices``).
    pivots : tuple of PivotSegment
    """

    distance_mm: float
    theta_deg: float
    edge: tuple[int, int]
    pivots: tuple[PivotSegment, ...]


def catch_distance_mm(
    part: Part, theta_deg: float, *, safety_factor: float = 1.0
) -> CatchDistance:
    """Peshkin distance of a catch: the fence y = 0 pushes the part (toward +y) from
    orientation ``theta_deg`` until a stable edge is flush, without slip.

    Divide by the belt speed for the time a catch needs on the station.

    Parameters
    ----------
    part : Part
    theta_deg : float
        Part orientation at first contact (deg, the plan contract's frame).
    safety_factor : float, keyword-only
        Multiplies each pivot's distance (>= 1).

    Raises
    ------
    InvalidParameters
        A non-finite orientation or a safety factor below 1.
    planning.errors.InvalidPlan
        The part is balanced on a vertex (centre of mass exactly above it).
    """
    if not math.isfinite(theta_deg):
        raise InvalidParameters(f"theta_deg: expected a finite number, got {theta_deg!r}")
    s = settle_on_fence(part, (0.0, 0.0, float(theta_deg)))
    dist = sum(pivot_distance_mm(part, seg, safety_factor=safety_factor) for seg in s.segments)
    if not s.segments and not (math.isfinite(safety_factor) and safety_factor >= 1.0):
        raise InvalidParameters(
            f"safety_factor: expected a finite number >= 1, got {safety_factor!r}"
        )
    return CatchDistance(
        distance_mm=float(dist),
        theta_deg=float(s.pose[2] % 360.0),
        edge=s.edge,
        pivots=s.segments,
    )
