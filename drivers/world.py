"""The simulated world: what simulated devices, primitives and steppers need from it.

The kinematic station simulator (:class:`drivers.sim.station.StationSimulator`) and the
MuJoCo twin (:class:`drivers.twin.plant.TwinPlant`) both implement :class:`World`:

* the **plant** protocols the simulated devices use (the CiA 402 drive emulator on the
  virtual CAN bus, the curtain firmware emulator on a pty, the direct ``sim``
  backends): :class:`FencePlant`, :class:`CurtainPlant`, :class:`BeltPlant`,
  together :class:`StationPlant`;
* **time**: ``clock``, ``time_s``, ``step_to`` (catch up with a clock: the threaded
  stepper of :mod:`drivers.stepper`), ``tick`` / ``tick_s`` / ``advance`` /
  ``run_until`` on a manual clock (the primitives of :mod:`drivers.primitives`);
* the **supply**: ``set_supply``, ``feed``, ``place_on_fence`` (a part resting on an
  edge at a given place along the fence: the 1JOC executor's start);
* **ground truth** the primitives need: ``part_state()`` (the part at the fence:
  resting or not, its edge, theta relative to the fence, position along the fence,
  the stop it touches), ``part_uid()``, ``part_theta_deg()``, ``stop_gap_mm(side)``,
  ``watch_rest(at_stop=None)`` (each world's own rule for "the part has settled"),
  ``clear_of_fence(uid)``, ``curtain_reading()``,
  ``exits()`` (which parts left, and how);
* **events** with listeners (:class:`EventLog`, the one implementation both use);
* the **rules both worlds share**, written once here: when a part is off the belt
  (:func:`belt_edge_crossed`: its centre of mass beyond an edge) and where a stop
  touches it (:func:`stop_reach_mm`: the stop reaches ``stop_height_mm`` out of the
  fence face, so only the part of the hull within that strip meets it), and when the
  photo-eye in a stop sees the part (:func:`stop_eye_sees`, read by
  :class:`drivers.eyes.StopEyes`, the :class:`InputPlant` of a fence drive).

Every method is thread-safe: the CAN emulator calls the plant from python-can's notifier
thread while a stepper thread steps the world.

Units: fence angles in degrees (counter-clockwise positive, 0 = fence along +x,
perpendicular to the belt motion), angular velocities in degrees per second,
lengths in mm, times in simulated seconds.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

from planning.mechanics.station import Stop

if TYPE_CHECKING:
    from drivers.sim.clock import Clock
    from drivers.sim.supply import Supply
    from planning.part import Part

__all__ = [
    "BeltPlant",
    "CurtainPlant",
    "EventLog",
    "Exit",
    "FencePlant",
    "InputPlant",
    "Mode",
    "PartState",
    "RestWatch",
    "SimEvent",
    "StationPlant",
    "Stop",
    "World",
    "belt_edge_crossed",
    "check_plant",
    "run_until",
    "stop_eye_sees",
    "stop_reach_mm",
]

log = logging.getLogger(__name__)

Mode = Literal["free", "catching", "resting"]

_MAX_EVENTS = 10_000


@runtime_checkable
class FencePlant(Protocol):
    """The fence's revolute joint as a position-controlled axis."""

    def fence_angle_deg(self) -> float:
        """Actual joint angle."""
        ...

    def fence_moving(self) -> bool:
        """True while the joint has not reached its last commanded target."""
        ...

    def command_fence(self, target_deg: float, velocity_dps: float) -> None:
        """Start a profile move to ``target_deg`` at ``velocity_dps`` (> 0)."""
        ...

    def halt_fence(self) -> None:
        """Quick stop: decelerate and hold the current angle."""
        ...


@runtime_checkable
class CurtainPlant(Protocol):
    """The LED curtain's optics: which beams the part blocks right now."""

    @property
    def beams(self) -> int:
        """Number of beams in the curtain."""
        ...

    def curtain_mask(self) -> int:
        """Blocked-beam bit mask (bit k = beam k), including simulated noise."""
        ...


@runtime_checkable
class BeltPlant(Protocol):
    """The belt drive."""

    def set_belt(self, running: bool, speed_mm_s: float | None = None) -> None:
        """Start or stop the belt; ``speed_mm_s`` changes the set speed when given."""
        ...

    def belt_speed_mm_s(self) -> float:
        """Actual belt speed (0 when stopped)."""
        ...


class StationPlant(FencePlant, CurtainPlant, BeltPlant, Protocol):
    """A whole simulated station, as its devices see it."""


@runtime_checkable
class InputPlant(Protocol):
    """What is wired to a drive's digital inputs (the stop photo-eyes)."""

    def digital_inputs(self) -> int:
        """The CiA 402 digital inputs word (object 0x60FD) the drive reports now."""
        ...


def check_plant(plant: Any, protocol: type) -> None:
    """Raise ``TypeError`` unless ``plant`` implements ``protocol`` (one of the plant
    protocols above)."""
    if not isinstance(plant, protocol):
        raise TypeError(f"plant must implement drivers.world.{protocol.__name__}, got {plant!r}")



@dataclass(frozen=True, slots=True)
class SimEvent:
    """Something that happened in a simulated world (ground truth, for tests and logs).

    ``kind`` is one of ``"arrived"``, ``"contact"``, ``"rested"``, ``"released"``,
    ``"short_catch"``, ``"turned_away"``, ``"tipped_at_stop"``, ``"turned_at_stop"``
    (a stable push the stop could not hold, the part pressed into it),
    ``"slid_off_stop"`` (a stable push the stop could not hold, the part pulled away
    from it), ``"at_stop"``, ``"exited"`` (the twin emits ``arrived``,
    ``contact``, ``rested`` and ``exited``).
    """

    time_s: float
    kind: str
    part: str
    uid: int
    edge: tuple[int, int] | None = None
    theta_deg: float | None = None


def belt_edge_crossed(com_x_mm: float, belt_width_mm: float) -> Stop | None:
    """The belt edge a part whose centre of mass is at ``com_x_mm`` (station frame, the
    belt's centre line x = 0) has crossed: ``"left"`` (x < -width/2), ``"right"``, or None.

    The one loss rule of both simulated worlds: a part whose centre of mass is beyond an
    edge tips over it and falls off the belt (the twin also loses a part that has
    fallen or flown off the belt's top)."""
    half = 0.5 * belt_width_mm
    if com_x_mm > half:
        return "right"
    if com_x_mm < -half:
        return "left"
    return None


def stop_reach_mm(xs: Sequence[float], ys: Sequence[float],
                  stop_height_mm: float) -> tuple[float, float]:
    """(min x, max x) of the part of a convex hull that a stop can touch.

    ``xs``, ``ys``: the hull's vertices in order, in the fence frame (x along the fence,
    y out of its face, any origin along x; y measured from the face). A stop reaches
    ``stop_height_mm`` out of the face: a part whose extreme point lies higher overhangs
    the stop and touches it lower down, where the hull clipped to the strip
    ``y <= stop_height_mm`` ends. A hull entirely above the strip is not clipped.
    """
    h = stop_height_mm
    n = len(xs)
    lo, hi = math.inf, -math.inf
    for i in range(n):
        x0, y0 = xs[i], ys[i]
        if y0 <= h:
            lo, hi = min(lo, x0), max(hi, x0)
        j = i + 1 if i + 1 < n else 0
        x1, y1 = xs[j], ys[j]
        if (y0 - h) * (y1 - h) < 0.0:  # the edge crosses the stop's top
            x = x0 + (h - y0) * (x1 - x0) / (y1 - y0)
            lo, hi = min(lo, x), max(hi, x)
    if lo > hi:
        return min(xs), max(xs)
    return lo, hi


def stop_eye_sees(world: World, side: Stop, range_mm: float) -> bool:
    """Whether the photo-eye in the stop on ``side`` sees the part: the one rule of
    every simulated world.

    The eye sits in the stop's face and looks along the fence within the stop's height
    (a diffuse sensor with a short, sharp range): it sees a part at the fence (not
    drifting free) whose hull, where the stop can touch it (:func:`stop_reach_mm`), is
    within ``range_mm`` of the stop face (``world.stop_gap_mm(side)``). A part in contact
    with the stop has a gap of about 0 and is seen; ``range_mm`` is the detection
    distance (``[sim] stop_sensor_range_mm``).
    """
    gap = world.stop_gap_mm(side)
    if gap is None or gap > range_mm:
        return False
    state = world.part_state()  # only now: the twin's ground truth costs more
    return state is not None and state.mode != "free" and not state.leaving


@dataclass(frozen=True, slots=True)
class Exit:
    """A part that left the station.

    Attributes
    ----------
    time_s : float
    part : str
    uid : int
    com_mm : (float, float)
        Centre of mass in the station frame when it left.
    theta_deg : float
        Orientation relative to the belt's x axis (the fence at 0 degrees), [0, 360).
    last_edge : (int, int) or None
        The last edge it rested on at the fence; None if it was never caught.
    reason : str
        ``"downstream"`` (drifted past the fence) or ``"off_belt"``.
    belt_edge : {"left", "right"} or None
        ``"off_belt"``: the belt edge its centre of mass crossed (None: it fell off the
        belt's top, or it left downstream).
    at_fence : bool
        It left while in contact with the fence (caught, resting or pushed): the
        station lost it mid-plan, rather than letting it go.
    """

    time_s: float
    part: str
    uid: int
    com_mm: tuple[float, float]
    theta_deg: float
    last_edge: tuple[int, int] | None
    reason: str
    belt_edge: Stop | None = None
    at_fence: bool = False

    @property
    def what(self) -> str:
        """How it left, in words (``"off the belt's right edge"``)."""
        if self.reason == "off_belt":
            if self.belt_edge is None:
                return "off the belt"
            return f"off the belt's {self.belt_edge} edge"
        if self.reason == "downstream":
            return "past the fence downstream"
        return self.reason


@dataclass(frozen=True, slots=True)
class PartState:
    """Ground truth about the part at the fence.

    Attributes
    ----------
    part : Part
    uid : int
        Serial number of the part since the world started (1, 2, ...).
    mode : {"free", "catching", "resting"}
        Drifting, turning against the fence, or resting on a stable edge (by the
        world's own rule: the kinematic simulator's contact law, the twin's settle
        rule).
    com_mm : (float, float)
        Centre of mass in the station frame.
    world_theta_deg : float
        Orientation relative to the station's x axis, [0, 360).
    theta_deg : float
        Orientation relative to the fence (its true angle), [0, 360): the plan's theta.
    edge : (int, int) or None
        The stable edge it rests on (vertex indices as given), when resting.
    s_mm : float
        Centre of mass along the fence from the pivot.
    r_mm : float or None
        Distance along the fence from the pivot to the edge's first vertex i (the 1JOC
        contact radius), when resting (None where the world does not model it).
    diameter_mm : float or None
        Height above the fence, when resting.
    stop : {"left", "right"} or None
        The stop the part touches, if any.
    leaving : bool
        Free and entirely below the fence's zero line: on its way out downstream.
    """

    part: Part
    uid: int
    mode: Mode
    com_mm: tuple[float, float]
    world_theta_deg: float
    theta_deg: float
    edge: tuple[int, int] | None
    s_mm: float
    r_mm: float | None
    diameter_mm: float | None
    stop: Stop | None
    leaving: bool = False

    @property
    def outline_mm(self) -> tuple[tuple[float, float], ...]:
        """The part's convex hull in the station frame, counter-clockwise (telemetry)."""
        th = math.radians(self.world_theta_deg)
        c, s = math.cos(th), math.sin(th)
        q = self.part.hull_points - self.part.com
        x0, y0 = self.com_mm
        return tuple((x0 + c * float(x) - s * float(y), y0 + s * float(x) + c * float(y))
                     for x, y in q)


class RestWatch(Protocol):
    """A world's settle rule, started at one moment: call it once per tick.

    It answers whether the part has come to rest on the fence (against the stop it was
    asked about) by the world's own rule; ``window_s`` is how long the part must have
    been still for that answer (0 where the world knows at once).
    """

    @property
    def window_s(self) -> float: ...

    def __call__(self) -> bool: ...


class EventLog:
    """Recorded events, exits and listeners: the plumbing every simulated world shares.

    Subclasses pass the lock that guards their state; :meth:`_publish` and
    :meth:`_record_exit` are called with that lock held.
    """

    def __init__(self, lock: threading.RLock) -> None:
        self._lock = lock
        self._events: deque[SimEvent] = deque(maxlen=_MAX_EVENTS)
        self._exits: deque[Exit] = deque(maxlen=_MAX_EVENTS)
        self._listeners: list[Callable[[SimEvent], None]] = []

    def events(self, kind: str | None = None) -> tuple[SimEvent, ...]:
        """Recorded events (the last 10,000), optionally of one kind."""
        with self._lock:
            return tuple(e for e in self._events if kind is None or e.kind == kind)

    def clear_events(self) -> None:
        with self._lock:
            self._events.clear()

    def exits(self) -> tuple[Exit, ...]:
        """Parts that left the station (the last 10,000)."""
        with self._lock:
            return tuple(self._exits)

    def add_listener(self, fn: Callable[[SimEvent], None]) -> None:
        """Call ``fn(event)`` for every event (under the world's lock: keep it short)."""
        with self._lock:
            self._listeners.append(fn)

    def remove_listener(self, fn: Callable[[SimEvent], None]) -> None:
        """Stop calling ``fn`` (no error if it was not registered)."""
        with self._lock:
            if fn in self._listeners:
                self._listeners.remove(fn)

    def _publish(self, ev: SimEvent) -> None:
        self._events.append(ev)
        for fn in list(self._listeners):
            try:
                fn(ev)
            except Exception:  # a listener must not stop the world
                log.exception("world event listener failed")

    def _record_exit(self, ex: Exit) -> None:
        self._exits.append(ex)


@runtime_checkable
class World(StationPlant, Protocol):
    """A simulated station: plant, time, supply, ground truth and events."""

    @property
    def clock(self) -> Clock: ...

    @property
    def time_s(self) -> float:
        """Simulated time of the world's state."""
        ...

    @property
    def tick_s(self) -> float:
        """Simulated seconds one :meth:`tick` advances (the world's check period)."""
        ...

    def step_to(self, t_s: float) -> int:
        """Step until the world's time reaches ``t_s``; return the steps taken."""
        ...

    def tick(self) -> None:
        """Advance one tick (manual clock only)."""
        ...

    def advance(self, dt_s: float) -> None:
        """Run ``dt_s`` simulated seconds forward (manual clock only)."""
        ...

    def run_until(self, predicate: Callable[[World], bool], *, timeout_s: float) -> bool:
        """Tick (manual clock) until ``predicate(self)`` holds; False on timeout."""
        ...

    def set_supply(self, supply: Supply | Part | None) -> None: ...

    def feed(self, part: Part, *, theta_deg: float | None = None,
             x_mm: float | None = None) -> int:
        """Put a part upstream now (replacing any part at the fence); return its uid."""
        ...

    def place_on_fence(self, part: Part, edge: tuple[int, int], *,
                       r_mm: float | None = None, s_mm: float | None = None) -> int:
        """Put ``part`` resting on stable ``edge`` against the fence at its current angle
        (replacing any part at the fence); return its uid. ``r_mm``: the pivot-to-vertex-i
        distance along the fence (the 1JOC configuration); ``s_mm`` instead the centre of
        mass along the fence from the pivot; default the centre of mass above the pivot."""
        ...

    def remove_part(self) -> None:
        """Take the part at the fence out of the station (no exit is recorded)."""
        ...

    def part_state(self) -> PartState | None:
        """Ground truth about the part at the fence, or None when none is."""
        ...

    def part_uid(self) -> int | None:
        """The uid of the part at the fence (cheap), or None."""
        ...

    def part_theta_deg(self) -> float | None:
        """The part's orientation relative to the fence, degrees (continuous where the
        world tracks it, else in [0, 360)), or None."""
        ...

    def stop_gap_mm(self, side: Stop) -> float | None:
        """Gap between the part and the stop on ``side``, mm, or None."""
        ...

    def clear_of_fence(self, uid: int) -> bool:
        """The part ``uid`` is beyond the fence's reach (or gone): an eject may swing back."""
        ...

    def curtain_reading(self) -> int:
        """The curtain reading a plan branches on (number of blocked beams)."""
        ...

    def watch_rest(self, at_stop: Stop | None = None) -> RestWatch:
        """Start this world's settle rule now (against ``at_stop`` if given)."""
        ...

    def max_tilt_deg(self, part: Part, edge: tuple[int, int], side: Stop) -> float:
        """The largest tilt toward ``side`` that keeps ``part`` on ``edge`` at the stop."""
        ...

    def primitive_timeout_s(self, primitive: str, angle_deg: float = 0.0) -> float:
        """Default deadline (simulated s) of a primitive (``"catch"``, ``"tilt"``,
        ``"move"``) in this world."""
        ...

    @property
    def tilt_speed_dps(self) -> float: ...

    @property
    def push_speed_dps(self) -> float: ...

    @property
    def drop_speed_dps(self) -> float: ...

    @property
    def default_tilt_deg(self) -> float | None:
        """The station's tilt angle, or None to tilt by the part's limit."""
        ...

    def events(self, kind: str | None = None) -> tuple[SimEvent, ...]: ...

    def exits(self) -> tuple[Exit, ...]: ...

    def add_listener(self, fn: Callable[[SimEvent], None]) -> None: ...

    def remove_listener(self, fn: Callable[[SimEvent], None]) -> None: ...


def run_until(world: World, predicate: Callable[[World], bool], *, timeout_s: float) -> bool:
    """Tick ``world`` (manual clock) until ``predicate(world)`` holds; False on timeout.

    The predicate is checked before every tick and once at the end.
    """
    end = world.time_s + timeout_s
    while world.time_s < end - 1e-12:
        if predicate(world):
            return True
        world.tick()
    return predicate(world)
