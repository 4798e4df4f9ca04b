"""Parameters of the station simulator: plain frozen dataclasses, validated on creation.

The daemon maps a station file onto these (``[belt]``, ``[fence]``, ``[sensor]`` and
``[sim]``); the simulator never reads files.

Station frame (mm): x across the belt, the belt's centre line at x = 0 (the belt spans
``-width_mm / 2 <= x <= width_mm / 2``), y along the belt, which drives parts toward -y.
The fence turns about ``pivot_mm``; at 0 degrees it lies along +x, and parts arrive
from +y (upstream). Fence angles are counter-clockwise positive, as in
``drivers.world``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from planning.orienting.sensor import Curtain

__all__ = ["BeltParams", "FenceParams", "Imperfections", "SimParams", "StationParams"]


def _finite(owner: str, name: str, value: object, *, lo: float | None = None,
            lo_open: bool = False, hi: float | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{owner}.{name}: expected a finite number, got {value!r}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise ValueError(f"{owner}.{name}: expected {'>' if lo_open else '>='} {lo}, got {value}")
    if hi is not None and value > hi:
        raise ValueError(f"{owner}.{name}: expected <= {hi}, got {value}")


@dataclass(frozen=True, slots=True)
class BeltParams:
    """``[belt]``: set speed (thesis: 20 mm/s) and width of the belt."""

    speed_mm_s: float = 20.0
    width_mm: float = 200.0

    def __post_init__(self) -> None:
        _finite("belt", "speed_mm_s", self.speed_mm_s, lo=0.0, lo_open=True)
        _finite("belt", "width_mm", self.width_mm, lo=0.0, lo_open=True)


@dataclass(frozen=True, slots=True)
class FenceParams:
    """``[fence]``: the fence on one revolute joint.

    Attributes
    ----------
    length_mm : float
        Distance between the two stops.
    pivot_mm : (float, float)
        Pivot position in the station frame.
    push_speed_dps, tilt_speed_dps, drop_speed_dps : float
        Angular speeds of stable pushes (thesis 30), tilts (thesis 6) and drops.
    friction : float
        Fence-part Coulomb coefficient. A part resting on a fence tilted by less than
        ``atan(friction)`` does not slide; tilted by tau beyond it, it slides at
        ``v (sin tau - friction cos tau)``. During a catch the contact vertex sticks while
        ``friction`` exceeds the tangential-to-normal force ratio that pivoting about it
        needs (``PartKinematics.stick_ratio``), else it slides.
    pivot_along_mm : float or None
        Distance of the pivot from the left stop along the fence; None puts the pivot at
        the middle of the fence (the sensorless 1JOC of thesis ch. 4); 0 puts it at the
        left end (the 1JOC of ch. 3, fence along +x from the pivot).
    """

    length_mm: float = 250.0
    pivot_mm: tuple[float, float] = (0.0, 0.0)
    push_speed_dps: float = 30.0
    tilt_speed_dps: float = 6.0
    drop_speed_dps: float = 30.0
    friction: float = 0.0
    pivot_along_mm: float | None = None

    def __post_init__(self) -> None:
        _finite("fence", "length_mm", self.length_mm, lo=0.0, lo_open=True)
        if len(self.pivot_mm) != 2:
            raise ValueError(f"fence.pivot_mm: expected [x, y], got {self.pivot_mm!r}")
        for v in self.pivot_mm:
            _finite("fence", "pivot_mm", v)
        for name in ("push_speed_dps", "tilt_speed_dps", "drop_speed_dps"):
            _finite("fence", name, getattr(self, name), lo=0.0, lo_open=True)
        _finite("fence", "friction", self.friction, lo=0.0)
        if self.pivot_along_mm is not None:
            _finite("fence", "pivot_along_mm", self.pivot_along_mm, lo=0.0, hi=self.length_mm)

    @property
    def left_mm(self) -> float:
        """Position of the left stop along the fence, measured from the pivot (<= 0)."""
        along = 0.5 * self.length_mm if self.pivot_along_mm is None else self.pivot_along_mm
        return -along

    @property
    def right_mm(self) -> float:
        """Position of the right stop along the fence, measured from the pivot (>= 0)."""
        return self.left_mm + self.length_mm


@dataclass(frozen=True, slots=True)
class Imperfections:
    """What goes wrong on a real station (thesis §4.3, §5.7.5); all off by default.

    Attributes
    ----------
    fence_angle_error_deg : float
        Standard deviation of the error of every fence move: the joint really stops at
        ``target + e`` while the encoder reports ``target``.
    belt_ripple : float
        Relative amplitude of a sinusoidal belt speed ripple (0.02 = +-2 %).
    curtain_flicker_rate : float
        Probability that one curtain read has one flickering beam (one random beam's bit
        inverted).
    turn_away_rate : float
        Probability that a tilt on a nearly unstable edge (one within
        ``SimParams.nearly_unstable_deg`` of tipping) rolls the part off that edge.
    short_catch_rate : float
        Probability that a catch turns the part ``SimParams.short_catch_slowdown`` times
        slower than the sticking-slowest (Peshkin) bound, so that a controller waiting
        for the Peshkin distance moves the fence before the part has settled.
    curtain_jitter_mm : float
        Each curtain read sees the part's top moved by a uniform amount in
        [-jitter, +jitter] (beam thresholds, vibration); keep it within the station's
        ``[sensor] noise_mm`` for the planners' reading ranges to hold.
    """

    fence_angle_error_deg: float = 0.0
    belt_ripple: float = 0.0
    curtain_flicker_rate: float = 0.0
    turn_away_rate: float = 0.0
    short_catch_rate: float = 0.0
    curtain_jitter_mm: float = 0.0

    def __post_init__(self) -> None:
        _finite("sim", "fence_angle_error_deg", self.fence_angle_error_deg, lo=0.0, hi=10.0)
        _finite("sim", "belt_ripple", self.belt_ripple, lo=0.0, hi=0.5)
        for name in ("curtain_flicker_rate", "turn_away_rate", "short_catch_rate"):
            _finite("sim", name, getattr(self, name), lo=0.0, hi=1.0)
        _finite("sim", "curtain_jitter_mm", self.curtain_jitter_mm, lo=0.0, hi=50.0)

    @property
    def any(self) -> bool:
        """True when at least one imperfection is on."""
        return any(
            getattr(self, n) > 0
            for n in ("fence_angle_error_deg", "belt_ripple", "curtain_flicker_rate",
                      "turn_away_rate", "short_catch_rate", "curtain_jitter_mm")
        )


@dataclass(frozen=True, slots=True)
class SimParams:
    """The simulator's own knobs (``[sim]`` in a station file).

    Attributes
    ----------
    supply_interval_s : float
        Simulated seconds between part arrivals; a part is released (singulated) no
        sooner than this after the previous one and only once the station is clear (no
        part within the fence's reach, the fence near its home angle).
    seed : int
        Seed of the simulator's random generator (arrivals and imperfections).
    step_s : float
        Time step, simulated seconds.
    spawn_distance_mm : float
        Parts appear with their centre of mass this far upstream of the pivot (at least
        the fence's reach plus the part's radius, so a swinging fence never meets an
        arriving part).
    lateral_margin_mm : float
        Arriving parts keep this clearance from the stops and the belt edges.
    nearly_unstable_deg : float
        An edge is nearly unstable when the part tips over a vertex after turning less
        than this from resting on it (used by ``turn_away_rate``).
    short_catch_slowdown : float
        Slowdown factor of a short catch (> 1).
    belt_ripple_period_s : float
        Period of the belt speed ripple.
    fence_limit_deg : float
        The joint refuses targets outside [-fence_limit_deg, fence_limit_deg].
    tick_wall_s : float
        Wall seconds between iterations of the async loop in real or scaled time.
    imperfections : Imperfections
    """

    supply_interval_s: float = 4.0
    seed: int = 0
    step_s: float = 0.005
    spawn_distance_mm: float = 120.0
    lateral_margin_mm: float = 2.0
    nearly_unstable_deg: float = 10.0
    short_catch_slowdown: float = 4.0
    belt_ripple_period_s: float = 1.7
    fence_limit_deg: float = 180.0
    tick_wall_s: float = 0.01
    imperfections: Imperfections = field(default_factory=Imperfections)

    def __post_init__(self) -> None:
        _finite("sim", "supply_interval_s", self.supply_interval_s, lo=0.0)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"sim.seed: expected an integer, got {self.seed!r}")
        _finite("sim", "step_s", self.step_s, lo=0.0, lo_open=True, hi=0.1)
        _finite("sim", "spawn_distance_mm", self.spawn_distance_mm, lo=0.0, lo_open=True)
        _finite("sim", "lateral_margin_mm", self.lateral_margin_mm, lo=0.0)
        _finite("sim", "nearly_unstable_deg", self.nearly_unstable_deg, lo=0.0, hi=90.0)
        _finite("sim", "short_catch_slowdown", self.short_catch_slowdown, lo=1.0)
        _finite("sim", "belt_ripple_period_s", self.belt_ripple_period_s, lo=0.0, lo_open=True)
        _finite("sim", "fence_limit_deg", self.fence_limit_deg, lo=0.0, lo_open=True, hi=180.0)
        _finite("sim", "tick_wall_s", self.tick_wall_s, lo=0.0, lo_open=True, hi=1.0)


@dataclass(frozen=True, slots=True)
class StationParams:
    """Geometry of one station: belt, fence and curtain (``planning.orienting.sensor.Curtain``)."""

    belt: BeltParams = field(default_factory=BeltParams)
    fence: FenceParams = field(default_factory=FenceParams)
    curtain: Curtain = field(default_factory=lambda: Curtain(2.0, 1.0, 48, 0.4))
