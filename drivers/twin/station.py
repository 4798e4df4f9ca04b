"""The station as the twin sees it: the station geometry plus the twin's physical extras.

The geometry is the station's own (:class:`planning.mechanics.station.Belt` and
:class:`~planning.mechanics.station.Fence`, from ``[belt]``, ``[fence]`` and the stop
height and rolling pivot radius of ``[twin]``); a contact simulation also needs what a
kinematic planner does not (part thickness and density, belt friction, fence
acceleration, the tilt angle, the physics step): those are declared here, once, with
their defaults (the thesis set-up, §4.3: delrin parts, 45 degree tilts), bounds and
units. The daemon's config validates ``[twin]`` straight into :class:`TwinStation`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from planning.mechanics.station import Belt, Fence, StationGeometry, check_quantities, quantity

__all__ = ["TwinStation"]

#: Geometry views of TwinStation -> (belt or fence, its field); see TwinStation.with_.
_VIEWS: dict[str, tuple[str, str]] = {
    "belt_speed_mm_s": ("belt", "speed_mm_s"),
    "belt_width_mm": ("belt", "width_mm"),
    "fence_length_mm": ("fence", "length_mm"),
    "push_speed_dps": ("fence", "push_speed_dps"),
    "tilt_speed_dps": ("fence", "tilt_speed_dps"),
    "drop_speed_dps": ("fence", "drop_speed_dps"),
    "fence_friction": ("fence", "friction"),
    "stop_height_mm": ("fence", "stop_height_mm"),
    "pivot_radius_mm": ("fence", "pivot_radius_mm"),
}


@dataclass(frozen=True, slots=True)
class TwinStation:
    """Everything about the station that shapes the physics.

    Attributes
    ----------
    belt : planning.mechanics.station.Belt
    fence : planning.mechanics.station.Fence
    tilt_deg : float
        Tilt angle used before pushes and at the end of a plan, in (0, 90) (§4.3: 45).
    belt_friction : float
        Belt-part Coulomb friction, > 0.
    friction_spread : float
        Relative standard deviation of the belt friction from one support to the next
        (0: uniform, the thesis's model). A real belt and part are not uniform; a
        spread moves the centre of friction off the centre of mass by a random
        amount per part (seeded), which is what widens the guard band around
        radius-function maxima.
    part_thickness_mm : float
        Extrusion height of the part, > 0.
    part_density_kg_m3 : float
        Density of the part material (delrin: 1410).
    supports : int
        Target number of support spheres under the part's footprint (3..2000).
    accel_dps2 : float
        Fence angular acceleration of the trapezoidal profile, > 0.
    timestep_s : float
        Physics step, in (0, 0.01] (1 ms works).

    The twin's modules read the geometry through the read-only views below
    (``belt_speed_mm_s``, ``fence_length_mm``, ``pivot_mm``, ...); they are not fields.
    """

    belt: Belt = field(default_factory=Belt)
    fence: Fence = field(default_factory=Fence)
    tilt_deg: float = quantity(45.0, gt=0.0, lt=90.0, unit="deg")
    belt_friction: float = quantity(0.3, gt=0.0)
    friction_spread: float = quantity(0.0, ge=0.0)
    part_thickness_mm: float = quantity(5.0, gt=0.0, unit="mm")
    part_density_kg_m3: float = quantity(1410.0, gt=0.0, unit="kg/m^3")
    supports: int = quantity(50, ge=3, le=2000)
    accel_dps2: float = quantity(300.0, gt=0.0, unit="deg/s^2")
    timestep_s: float = quantity(0.001, gt=0.0, le=0.01, unit="s")

    def __post_init__(self) -> None:
        check_quantities(self)
        if isinstance(self.supports, bool) or not isinstance(self.supports, int):
            raise ValueError(f"TwinStation.supports: expected an integer, got {self.supports!r}")

    def with_(self, **changes: Any) -> TwinStation:
        """A copy with some fields changed (validated again).

        Besides the fields, the geometry views may be given (``belt_speed_mm_s=10``,
        ``pivot_radius_mm=5``): they change the belt or the fence.
        """
        parts: dict[str, dict[str, Any]] = {"belt": {}, "fence": {}}
        own: dict[str, Any] = {}
        for name, value in changes.items():
            if name in _VIEWS:
                part, key = _VIEWS[name]
                parts[part][key] = value
            else:
                own[name] = value
        belt = replace(self.belt, **parts["belt"]) if parts["belt"] else self.belt
        fence = replace(self.fence, **parts["fence"]) if parts["fence"] else self.fence
        return replace(self, belt=belt, fence=fence, **own)

    @property
    def geometry(self) -> StationGeometry:
        """Belt and fence as :mod:`planning.mechanics` sees them (the twin builds exactly
        this station, in its station frame)."""
        return StationGeometry(self.belt, self.fence)

    # --- views of the geometry, in the station frame (planning.mechanics.station)

    @property
    def pivot_mm(self) -> tuple[float, float]:
        """The fence joint in the station frame (``[fence].pivot_mm``): the belt's centre
        line is x = 0; at fence angle 0 the fence face is the line y = ``pivot_mm[1]``."""
        return self.fence.pivot_mm

    @property
    def left_mm(self) -> float:
        """The left stop along the fence from the pivot (<= 0; ``Fence.left_mm``)."""
        return self.fence.left_mm

    @property
    def right_mm(self) -> float:
        """The right stop along the fence from the pivot (>= 0; ``Fence.right_mm``)."""
        return self.fence.right_mm

    @property
    def middle_mm(self) -> tuple[float, float]:
        """The middle of the fence face at fence angle 0, station frame."""
        px, py = self.fence.pivot_mm
        return (px + 0.5 * (self.left_mm + self.right_mm), py)

    @property
    def belt_speed_mm_s(self) -> float:
        return self.belt.speed_mm_s

    @property
    def belt_width_mm(self) -> float:
        return self.belt.width_mm

    @property
    def fence_length_mm(self) -> float:
        return self.fence.length_mm

    @property
    def half_length_mm(self) -> float:
        """Distance from the fence middle to each stop."""
        return self.fence.half_length_mm

    @property
    def push_speed_dps(self) -> float:
        return self.fence.push_speed_dps

    @property
    def tilt_speed_dps(self) -> float:
        return self.fence.tilt_speed_dps

    @property
    def drop_speed_dps(self) -> float:
        return self.fence.drop_speed_dps

    @property
    def fence_friction(self) -> float:
        return self.fence.friction

    @property
    def stop_height_mm(self) -> float:
        return self.fence.stop_height_mm

    @property
    def pivot_radius_mm(self) -> float:
        return self.fence.pivot_radius_mm
