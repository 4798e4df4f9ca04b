"""The station's geometry and speeds as the mechanics see them: belt, fence, stops.

One frozen value per station, built from the station file by the daemon's config and
handed to every computation that depends on the hardware (the primitives' analytic
limits, motion timing, the simulated worlds), so that none of them keeps its own copy.

Station frame (mm): x across the belt, the belt's centre line at x = 0 (the belt spans
``-width_mm / 2 <= x <= width_mm / 2``), y along the belt, which drives parts toward -y.
The fence turns about ``pivot_mm``; at 0 degrees it lies along +x, from its left stop
at ``pivot_mm + left_mm`` to its right stop at ``pivot_mm + right_mm`` (along the fence),
and parts arrive from +y (upstream). Fence angles are counter-clockwise positive.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Belt", "Fence", "StationGeometry"]


@dataclass(frozen=True, slots=True)
class Belt:
    """The conveyor belt (``[belt]``).

    Attributes
    ----------
    speed_mm_s : float
        Set speed, mm/s (thesis: 20).
    width_mm : float
        Width across x, mm.
    """

    speed_mm_s: float = 20.0
    width_mm: float = 200.0


@dataclass(frozen=True, slots=True)
class Fence:
    """The fence on one revolute joint (``[fence]``; the stops' physical extras from
    ``[twin]``).

    Attributes
    ----------
    length_mm : float
        Distance between the two stops.
    pivot_mm : (float, float)
        Pivot position in the station frame.
    push_speed_dps, tilt_speed_dps, drop_speed_dps : float
        Angular speeds of stable pushes (thesis 30), tilts (thesis 6) and drops, deg/s.
    friction : float
        Fence-part Coulomb friction coefficient (0: frictionless).
    pivot_along_mm : float or None
        Distance of the pivot from the left stop along the fence; None puts the pivot at
        the middle (the sensorless 1JOC of ch. 4); 0 at the left end (ch. 3).
    home_deg : float
        Angle the fence returns to when stopping.
    max_action_deg : float
        Largest stable push the station executes.
    stop_height_mm : float
        How far each stop reaches out of the fence face.
    pivot_radius_mm : float
        Rolling pivot circle of §4.1 (0: the fixed pivot of §4.3).
    """

    length_mm: float = 250.0
    pivot_mm: tuple[float, float] = (0.0, 0.0)
    push_speed_dps: float = 30.0
    tilt_speed_dps: float = 6.0
    drop_speed_dps: float = 30.0
    friction: float = 0.0
    pivot_along_mm: float | None = None
    home_deg: float = 0.0
    max_action_deg: float = 150.0
    stop_height_mm: float = 15.0
    pivot_radius_mm: float = 0.0

    @property
    def left_mm(self) -> float:
        """Position of the left stop along the fence, measured from the pivot (<= 0)."""
        along = 0.5 * self.length_mm if self.pivot_along_mm is None else self.pivot_along_mm
        return -along

    @property
    def right_mm(self) -> float:
        """Position of the right stop along the fence, measured from the pivot (>= 0)."""
        return self.left_mm + self.length_mm

    @property
    def half_length_mm(self) -> float:
        """Distance from the fence's middle to each stop."""
        return 0.5 * self.length_mm


@dataclass(frozen=True, slots=True)
class StationGeometry:
    """A station's belt and fence."""

    belt: Belt = field(default_factory=Belt)
    fence: Fence = field(default_factory=Fence)
