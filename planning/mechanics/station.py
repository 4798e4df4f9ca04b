"""The station's geometry and speeds as the mechanics see them: belt, fence, stops.

One frozen value per station, built from the station file by the daemon's config and
handed to every computation that depends on the hardware (the primitives' analytic
limits, motion timing, the simulated worlds), so that none of them keeps its own copy.

Station frame (mm): x across the belt, the belt's centre line at x = 0 (the belt spans
``-width_mm / 2 <= x <= width_mm / 2``), y along the belt, which drives parts toward -y.
The fence turns about ``pivot_mm``; at 0 degrees it lies along +x, from its left stop
at ``pivot_mm + left_mm`` to its right stop at ``pivot_mm + right_mm`` (along the fence),
and parts arrive from +y (upstream). Fence angles are counter-clockwise positive.

Declared quantities
-------------------
Every field is declared once, with its default, its bounds and its unit, by
:func:`quantity` (``dataclasses.field`` metadata: ``gt``, ``ge``, ``lt``, ``le``,
``unit``). :func:`check_quantities` enforces them when a value is made; the daemon's
config schema (``celld.config``) reads the same metadata to validate station files, so
a bound is written in one place.
"""

from __future__ import annotations

import dataclasses
import math
import operator
from dataclasses import dataclass, field
from typing import Any, Literal

__all__ = ["Belt", "Fence", "StationGeometry", "Stop", "check_quantities", "quantity"]

#: A fence stop: at the fence's left or right end (seen looking downstream).
Stop = Literal["left", "right"]

_BOUNDS = (("gt", ">", operator.gt), ("ge", ">=", operator.ge),
           ("lt", "<", operator.lt), ("le", "<=", operator.le))


def quantity(default: Any = dataclasses.MISSING, *, gt: float | None = None,
             ge: float | None = None, lt: float | None = None, le: float | None = None,
             unit: str = "") -> Any:
    """A dataclass field with its default, bounds and unit (all keyword-only).

    ``unit`` is how the quantity is written (``"mm"``, ``"deg/s"``; ``""`` for pure
    numbers); the bounds are open (``gt``, ``lt``) or closed (``ge``, ``le``). Without a
    ``default`` the field is required (and so is its key in a station file).
    """
    bounds = {k: v for k, v in (("gt", gt), ("ge", ge), ("lt", lt), ("le", le))
              if v is not None}
    return field(default=default, metadata={"unit": unit, **bounds})


def check_quantities(obj: Any) -> None:
    """Check every :func:`quantity` field of the dataclass ``obj`` against its bounds.

    Numbers must be finite (bool is not a number); ``None`` passes where the default is
    ``None``; a tuple (a point) is checked element by element for finiteness.

    Raises
    ------
    ValueError
        ``"<class>.<field>: expected ..."``.
    """
    owner = type(obj).__name__
    for f in dataclasses.fields(obj):
        if "unit" not in f.metadata:
            continue
        value = getattr(obj, f.name)
        if value is None and f.default is None:
            continue
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{owner}.{f.name}: expected a finite number, got {value!r}")
        for key, word, ok in _BOUNDS:
            bound = f.metadata.get(key)
            if bound is not None and not ok(value, bound):
                raise ValueError(f"{owner}.{f.name}: expected {word} {bound:g}, got {value!r}")


@dataclass(frozen=True, slots=True)
class Belt:
    """The conveyor belt (``[belt]``).

    Attributes
    ----------
    speed_mm_s : float
        Set speed, mm/s (thesis: 20).
    width_mm : float
        Width across x, mm (300: room for the default fence's stops, 125 mm either side
        of its pivot, and the part resting against them).
    """

    speed_mm_s: float = quantity(20.0, gt=0.0, unit="mm/s")
    width_mm: float = quantity(300.0, gt=0.0, unit="mm")

    def __post_init__(self) -> None:
        check_quantities(self)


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
        Fence-part Coulomb coefficient (0: frictionless). A part resting on a fence
        tilted by less than ``atan(friction)`` does not slide; tilted by tau beyond it,
        it slides at ``v (sin tau - friction cos tau)``.
    pivot_along_mm : float or None
        Distance of the pivot from the left stop along the fence, at most ``length_mm``;
        None puts the pivot at the middle (the sensorless 1JOC of ch. 4); 0 at the left
        end (ch. 3).
    home_deg : float
        Angle the fence returns to when stopping, in (-90, 90).
    max_action_deg : float
        Largest stable push the station executes, in (0, 180].
    stop_height_mm : float
        How far each stop reaches out of the fence face.
    pivot_radius_mm : float
        Rolling pivot circle of §4.1 (0: the fixed pivot of §4.3).
    """

    length_mm: float = quantity(250.0, gt=0.0, unit="mm")
    pivot_mm: tuple[float, float] = quantity((0.0, 0.0), unit="mm")
    push_speed_dps: float = quantity(30.0, gt=0.0, unit="deg/s")
    tilt_speed_dps: float = quantity(6.0, gt=0.0, unit="deg/s")
    drop_speed_dps: float = quantity(30.0, gt=0.0, unit="deg/s")
    friction: float = quantity(0.0, ge=0.0)
    pivot_along_mm: float | None = quantity(None, ge=0.0, unit="mm")
    home_deg: float = quantity(0.0, gt=-90.0, lt=90.0, unit="deg")
    max_action_deg: float = quantity(150.0, gt=0.0, le=180.0, unit="deg")
    stop_height_mm: float = quantity(15.0, gt=0.0, unit="mm")
    pivot_radius_mm: float = quantity(0.0, ge=0.0, unit="mm")

    def __post_init__(self) -> None:
        if len(self.pivot_mm) != 2:
            raise ValueError(f"Fence.pivot_mm: expected (x, y), got {self.pivot_mm!r}")
        check_quantities(self)
        if self.pivot_along_mm is not None and self.pivot_along_mm > self.length_mm:
            raise ValueError(f"Fence.pivot_along_mm: expected at most length_mm "
                             f"({self.length_mm:g}), got {self.pivot_along_mm:g}")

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
