"""The simulation's own parameters (``[sim]`` of a station file): frozen, validated.

The station's geometry is :class:`planning.mechanics.station.StationGeometry` (belt and
fence, ``[belt]``, ``[fence]``) and its curtain :class:`planning.orienting.sensor.Curtain`
(``[sensor]``); what only a simulation has (arrivals, time step, seed, the imperfections
of a real station) is declared here, once, with its default, bounds and unit
(:func:`planning.mechanics.station.quantity`). The daemon's config validates ``[sim]``
straight into :class:`SimParams`; the simulator never reads files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from planning.mechanics.station import check_quantities, quantity

__all__ = ["KINEMATIC_IMPERFECTIONS", "Imperfections", "SimParams", "World"]

#: The simulated world behind a station's devices: the push-function simulator of
#: :mod:`drivers.sim` or the MuJoCo contact simulation of :mod:`drivers.twin`.
World = Literal["kinematic", "twin"]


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
        ``[sensor] noise_mm`` for the planners' reading ranges to hold. Not a station
        file key.
    """

    fence_angle_error_deg: float = quantity(0.0, ge=0.0, le=10.0, unit="deg")
    belt_ripple: float = quantity(0.0, ge=0.0, le=0.5)
    curtain_flicker_rate: float = quantity(0.0, ge=0.0, le=1.0)
    turn_away_rate: float = quantity(0.0, ge=0.0, le=1.0)
    short_catch_rate: float = quantity(0.0, ge=0.0, le=1.0)
    curtain_jitter_mm: float = quantity(0.0, ge=0.0, le=50.0, unit="mm")

    def __post_init__(self) -> None:
        check_quantities(self)

    @property
    def any(self) -> bool:
        """True when at least one imperfection is on."""
        return any(
            getattr(self, n) > 0
            for n in ("fence_angle_error_deg", "belt_ripple", "curtain_flicker_rate",
                      "turn_away_rate", "short_catch_rate", "curtain_jitter_mm")
        )


#: Imperfections that only the kinematic world models (the twin's contact physics
#: decides those itself).
KINEMATIC_IMPERFECTIONS = ("fence_angle_error_deg", "belt_ripple", "curtain_flicker_rate",
                           "turn_away_rate", "short_catch_rate")


@dataclass(frozen=True, slots=True)
class SimParams:
    """A simulated station (``[sim]`` in a station file).

    Attributes
    ----------
    world : {"kinematic", "twin"}
        The world behind the devices: the push-function simulator of
        :mod:`drivers.sim` (default) or the MuJoCo twin of :mod:`drivers.twin`.
    supply_interval_s : float
        Simulated seconds between part arrivals; a part is released (singulated) no
        sooner than this after the previous one and only once the station is clear (no
        part within the fence's reach, the fence near its home angle).
    supply : tuple of str or None
        None: the supply follows the selected part type. Otherwise a mixed supply of
        these part types (by name), oriented and recognised with one multi-part plan.
    seed : int
        Seed of the simulator's random generator (arrivals and imperfections).
    time_scale : float
        Simulated seconds per wall second (``celld run --time-scale`` overrides).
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
        Slowdown factor of a short catch (>= 1).
    belt_ripple_period_s : float
        Period of the belt speed ripple.
    tick_wall_s : float
        Wall seconds between iterations of the async loop in real or scaled time.
    stop_sensor_range_mm : float
        Detection distance of the simulated photo-eyes at the fence stops (a station
        with ``[stop_sensors]``): an eye sees a part at the fence whose hull is at most
        this far from its stop's face (:func:`drivers.world.stop_eye_sees`). A real
        eye's range is its own (set on the sensor), hence a ``[sim]`` key.
    fence_limit_deg : float
        The joint refuses targets outside [-fence_limit_deg, fence_limit_deg] (the
        daemon sets it from ``[fence_axis]``; not a ``[sim]`` key).
    imperfections : Imperfections
        Their keys sit in ``[sim]`` itself.
    """

    world: World = "kinematic"
    supply_interval_s: float = quantity(2.0, ge=0.0, unit="s")
    supply: tuple[str, ...] | None = None
    seed: int = quantity(0, ge=0)
    time_scale: float = quantity(1.0, gt=0.0, le=1000.0)
    step_s: float = quantity(0.005, gt=0.0, le=0.1, unit="s")
    spawn_distance_mm: float = quantity(120.0, gt=0.0, unit="mm")
    lateral_margin_mm: float = quantity(2.0, ge=0.0, unit="mm")
    nearly_unstable_deg: float = quantity(10.0, ge=0.0, le=90.0, unit="deg")
    short_catch_slowdown: float = quantity(4.0, ge=1.0)
    belt_ripple_period_s: float = quantity(1.7, gt=0.0, unit="s")
    tick_wall_s: float = quantity(0.01, gt=0.0, le=1.0, unit="s")
    stop_sensor_range_mm: float = quantity(0.5, ge=0.0, le=20.0, unit="mm")
    fence_limit_deg: float = quantity(180.0, gt=0.0, le=180.0, unit="deg")
    imperfections: Imperfections = field(default_factory=Imperfections)

    def __post_init__(self) -> None:
        check_quantities(self)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"SimParams.seed: expected an integer, got {self.seed!r}")
        if self.world not in ("kinematic", "twin"):
            raise ValueError(f"SimParams.world: expected 'kinematic' or 'twin', "
                             f"got {self.world!r}")
