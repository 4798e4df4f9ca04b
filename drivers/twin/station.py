"""The station parameters the twin needs, validated into one frozen object.

The twin reads the contract keys of the station file (``[belt]`` ``speed_mm_s``,
``width_mm``; ``[fence]`` ``length_mm``, ``pivot_mm``, ``push_speed_dps``,
``tilt_speed_dps``, ``drop_speed_dps``, ``friction``; ``[sensor]``) and adds the
physical quantities a contact simulation needs that a kinematic planner does not
(part thickness and density, belt friction, stop height, the optional rolling
pivot circle of thesis §4.1). Those come from an optional ``[twin]`` table of the
station file; every one has a default that matches the thesis set-up (§4.3:
delrin parts, 20 mm/s belt, 30 deg/s pushes, 6 deg/s tilts, 45 degree tilts).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from planning.mechanics.station import Belt, Fence, StationGeometry

__all__ = ["TwinStation", "twin_station_from_mapping"]


@dataclass(frozen=True, slots=True)
class TwinStation:
    """Everything about the station that shapes the physics.

    Attributes
    ----------
    belt_speed_mm_s : float
        Belt speed (the belt drives the part toward -y), > 0.
    belt_width_mm : float
        Width of the belt across x; the belt body is made this wide.
    fence_length_mm : float
        Length of the fence face between the two stops, > 0.
    pivot_mm : (float, float)
        Fixed pivot of the fence joint in the world frame at fence angle 0 (the
        fence face is y = 0, x = 0 its middle).
    pivot_radius_mm : float
        Radius of the rolling pivot circle of §4.1; 0 is the fixed pivot the
        thesis built (§4.3).
    push_speed_dps, tilt_speed_dps, drop_speed_dps : float
        Fence angular speeds for stable pushes, tilts and releases, > 0.
    accel_dps2 : float
        Fence angular acceleration of the trapezoidal profile, > 0.
    tilt_deg : float
        Tilt angle used before pushes and at the end of a plan (§4.3: 45).
    fence_friction : float
        Fence-part Coulomb friction, >= 0; 0 is the frictionless fence of ch. 4.
    belt_friction : float
        Belt-part Coulomb friction, > 0.
    stop_height_mm : float
        How far each stop reaches out of the fence face (into +y), > 0.
    part_thickness_mm : float
        Extrusion height of the part, > 0.
    part_density_kg_m3 : float
        Density of the part material (delrin: 1410).
    supports : int
        Target number of support spheres under the part's footprint (about 50).
    friction_spread : float
        Relative standard deviation of the belt friction from one support to the next
        (0: uniform, the thesis's model). A real belt and part are not uniform; a
        spread moves the centre of friction off the centre of mass by a random
        amount per part (seeded), which is what widens the guard band around
        radius-function maxima.
    timestep_s : float
        Physics step (1 ms works).
    """

    belt_speed_mm_s: float = 20.0
    belt_width_mm: float = 400.0
    fence_length_mm: float = 200.0
    pivot_mm: tuple[float, float] = (0.0, 0.0)
    pivot_radius_mm: float = 0.0
    push_speed_dps: float = 30.0
    tilt_speed_dps: float = 6.0
    drop_speed_dps: float = 30.0
    accel_dps2: float = 300.0
    tilt_deg: float = 45.0
    fence_friction: float = 0.0
    belt_friction: float = 0.3
    stop_height_mm: float = 15.0
    part_thickness_mm: float = 5.0
    part_density_kg_m3: float = 1410.0
    supports: int = 50
    friction_spread: float = 0.0
    timestep_s: float = 0.001

    def __post_init__(self) -> None:
        positive = (
            "belt_speed_mm_s", "belt_width_mm", "fence_length_mm", "push_speed_dps",
            "tilt_speed_dps", "drop_speed_dps", "accel_dps2", "tilt_deg", "belt_friction",
            "stop_height_mm", "part_thickness_mm", "part_density_kg_m3", "timestep_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
        for name in ("fence_friction", "pivot_radius_mm", "friction_spread"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
        if not (isinstance(self.supports, int) and 3 <= self.supports <= 2000):
            raise ValueError(f"supports: expected an integer in 3..2000, got {self.supports!r}")
        if self.tilt_deg >= 90.0:
            raise ValueError(f"tilt_deg: expected less than 90, got {self.tilt_deg!r}")
        px, py = self.pivot_mm
        if not (math.isfinite(px) and math.isfinite(py)):
            raise ValueError(f"pivot_mm: expected two finite numbers, got {self.pivot_mm!r}")

    @property
    def half_length_mm(self) -> float:
        """Distance from the fence middle to each stop."""
        return 0.5 * self.fence_length_mm

    @property
    def geometry(self) -> StationGeometry:
        """Belt and fence as :mod:`planning.mechanics` sees them (the fence's middle is
        x = 0 here, so the pivot lies ``half_length_mm + pivot_mm[0]`` from the left stop)."""
        return StationGeometry(
            belt=Belt(speed_mm_s=self.belt_speed_mm_s, width_mm=self.belt_width_mm),
            fence=Fence(length_mm=self.fence_length_mm, pivot_mm=self.pivot_mm,
                        push_speed_dps=self.push_speed_dps, tilt_speed_dps=self.tilt_speed_dps,
                        drop_speed_dps=self.drop_speed_dps, friction=self.fence_friction,
                        pivot_along_mm=self.half_length_mm + self.pivot_mm[0],
                        stop_height_mm=self.stop_height_mm,
                        pivot_radius_mm=self.pivot_radius_mm),
        )

    def with_(self, **changes: Any) -> TwinStation:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


# station-file key -> TwinStation field, per table
_KEYS: dict[str, dict[str, str]] = {
    "belt": {"speed_mm_s": "belt_speed_mm_s", "width_mm": "belt_width_mm"},
    "fence": {
        "length_mm": "fence_length_mm",
        "pivot_mm": "pivot_mm",
        "push_speed_dps": "push_speed_dps",
        "tilt_speed_dps": "tilt_speed_dps",
        "drop_speed_dps": "drop_speed_dps",
        "friction": "fence_friction",
    },
    "twin": {
        "pivot_radius_mm": "pivot_radius_mm",
        "accel_dps2": "accel_dps2",
        "tilt_deg": "tilt_deg",
        "belt_friction": "belt_friction",
        "stop_height_mm": "stop_height_mm",
        "part_thickness_mm": "part_thickness_mm",
        "part_density_kg_m3": "part_density_kg_m3",
        "supports": "supports",
        "friction_spread": "friction_spread",
        "timestep_s": "timestep_s",
    },
}


def twin_station_from_mapping(
    station: Mapping[str, Any], *, source: str = "station"
) -> TwinStation:
    """Build a :class:`TwinStation` from a parsed station file.

    Only the tables the twin reads are looked at (``[belt]``, ``[fence]``,
    ``[twin]``); keys of those tables that the twin does not use are ignored except
    in ``[twin]``, which the twin owns and where an unknown key is an error.

    Raises
    ------
    ValueError
        Naming ``source``, the table, the key and what was expected.
    """
    kwargs: dict[str, Any] = {}
    for table, keys in _KEYS.items():
        raw = station.get(table, {})
        if not isinstance(raw, Mapping):
            raise ValueError(f"{source}: [{table}] must be a table, got {type(raw).__name__}")
        if table == "twin":
            unknown = sorted(set(raw) - set(keys))
            if unknown:
                raise ValueError(
                    f"{source}: [twin] unknown key(s) {unknown}; known keys are {sorted(keys)}"
                )
        for key, field_name in keys.items():
            if key not in raw:
                continue
            value = raw[key]
            if field_name == "pivot_mm":
                if not (isinstance(value, list | tuple) and len(value) == 2
                        and all(isinstance(v, int | float) for v in value)):
                    raise ValueError(
                        f"{source}: [{table}] {key}: expected [x, y] in mm, got {value!r}"
                    )
                value = (float(value[0]), float(value[1]))
            elif field_name == "supports":
                if not isinstance(value, int) or isinstance(value, bool):
                    raise ValueError(
                        f"{source}: [{table}] {key}: expected an integer, got {value!r}"
                    )
            else:
                if not isinstance(value, int | float) or isinstance(value, bool):
                    raise ValueError(f"{source}: [{table}] {key}: expected a number, got {value!r}")
                value = float(value)
            kwargs[field_name] = value
    try:
        return TwinStation(**kwargs)
    except ValueError as exc:
        field_to_key = {f: (t, k) for t, ks in _KEYS.items() for k, f in ks.items()}
        name = str(exc).split(":", 1)[0]
        where = field_to_key.get(name)
        loc = f"[{where[0]}] {where[1]}" if where else name
        raise ValueError(f"{source}: {loc}: {str(exc).split(':', 1)[1].strip()}") from exc



