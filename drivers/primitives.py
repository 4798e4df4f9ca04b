"""The sensorless 1JOC primitives (thesis §4.1.1), written once against a World.

Every simulated world (the kinematic :class:`~drivers.sim.station.StationSimulator`, the
MuJoCo :class:`~drivers.twin.plant.TwinPlant`) runs these through
:class:`drivers.world.World` on a manual clock, one tick at a time:

* :func:`move_fence` -- move the fence and wait until it has stopped.
* :func:`catch` -- fence held still; wait until the part rests on a stable edge (or
  arrives and then rests).
* :func:`tilt` -- rotate the fence slightly CW (``"right"``) or CCW (``"left"``) so the
  part slides to that stop without turning, and wait until it rests there.
* :func:`stable_push` -- from a stop, rotate the fence so that the part turns with it.
* :func:`release` -- rotate the fence back to 0 at drop speed (the part is left behind;
  the next :func:`catch` catches it again: an action alpha turns theta into
  push(theta + alpha)).
* :func:`apply_action` -- one stage of a plan: tilt toward the stop the push starts from
  (§4.2.2), stable push, release, catch.
* :func:`eject` -- swing the fence away from the part (at a stop, or wherever it lies:
  a release), let it drift off and swing back; a release may tilt first and swing away
  after a fixed slide, not at the stop.

Each returns a frozen result describing what physically happened; none decides whether
that is what a plan wanted (:mod:`drivers.executor` and the twin's trials do). When the
part has settled is the world's own rule (:meth:`drivers.world.World.watch_rest`): the
kinematic simulator's contact law knows at once, the twin waits until the part's yaw is
steady over a window.

Errors::

    drivers.errors.DriverError
     └── PrimitiveFailed                 a primitive could not go on (the part was lost)
          └── PrimitiveTimeout (TimeoutError)  a fence motion did not finish in time

A primitive that runs but ends where a plan did not expect (``settled=False``, a large
``rotated_deg``) is a result, not an error.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from drivers.errors import DriverError
from drivers.world import Exit, PartState, Stop, World

__all__ = [
    "ActionResult",
    "CatchResult",
    "EjectResult",
    "PrimitiveFailed",
    "PrimitiveTimeout",
    "PushResult",
    "ReleaseResult",
    "TiltResult",
    "apply_action",
    "catch",
    "eject",
    "move_fence",
    "release",
    "side_for_action",
    "stable_push",
    "tilt",
]

#: A tilt never goes beyond this unless asked (degrees), nor beyond 90 % of the part's
#: limit when the world leaves the angle to the part.
MAX_AUTO_TILT_DEG = 45.0


class PrimitiveFailed(DriverError):
    """A primitive could not complete; the message says which and why."""


class PrimitiveTimeout(PrimitiveFailed, TimeoutError):
    """A fence motion did not finish within its simulated deadline."""


@dataclass(frozen=True, slots=True)
class CatchResult:
    """How a catch ended.

    Attributes
    ----------
    state : PartState
        The part at the end.
    settled : bool
        False when the part did not settle within the timeout.
    settle_time_s : float
        Simulated time from the start of the catch until the part stopped turning (the
        start of the world's settle window); the timeout when not settled.
    wall_s : float
        Wall time the catch took to simulate.
    """

    state: PartState
    settled: bool
    settle_time_s: float
    wall_s: float

    @property
    def theta_deg(self) -> float:
        """Orientation relative to the fence at the end, [0, 360)."""
        return self.state.theta_deg

    @property
    def x_mm(self) -> float:
        """Centre of mass along the fence."""
        return self.state.s_mm

    @property
    def edge(self) -> tuple[int, int] | None:
        return self.state.edge


@dataclass(frozen=True, slots=True)
class TiltResult:
    """How a tilt ended: ``rotated_deg`` is the part's largest turn relative to the
    fence (0 for a good tilt, signed as its turn at the end), ``at_stop`` whether the
    part lies against the stop, ``settled`` whether it came to rest there in time."""

    side: Stop
    angle_deg: float
    rotated_deg: float
    at_stop: bool
    settled: bool
    time_s: float
    state: PartState


@dataclass(frozen=True, slots=True)
class PushResult:
    """How a stable push went: ``max_slip_deg`` is the largest turn of the part relative
    to the fence during the push (0 for a stable push), ``left_stop`` whether it lost
    the stop on the way."""

    alpha_deg: float
    max_slip_deg: float
    left_stop: bool
    time_s: float
    state: PartState


@dataclass(frozen=True, slots=True)
class ReleaseResult:
    """The fence is back at 0."""

    time_s: float


@dataclass(frozen=True, slots=True)
class ActionResult:
    """One stage of a plan: the tilt, the push, the release and the catch after it."""

    alpha_deg: float
    tilt: TiltResult
    push: PushResult
    release: ReleaseResult
    catch: CatchResult


@dataclass(frozen=True, slots=True)
class EjectResult:
    """The part that was ejected, as it lay at the fence before the swing (``theta_deg``
    relative to the fence, ``world_theta_deg`` to the belt's x axis, ``s_mm`` along the
    fence, ``stop`` the stop it touched, ``swing_deg``
    where the fence swung), and how it left (``exit``: the world's exit record, None
    while it is still on its way out)."""

    uid: int
    theta_deg: float
    s_mm: float
    time_s: float
    world_theta_deg: float = 0.0
    stop: Stop | None = None
    swing_deg: float = 0.0
    exit: Exit | None = None


def side_for_action(alpha_deg: float) -> Stop:
    """The stop a stable push of ``alpha_deg`` starts from (§4.2.2): a CCW push
    (alpha >= 0) from the right stop, a CW push from the left."""
    return "right" if alpha_deg >= 0 else "left"


def _turn_deg(a: float, b: float) -> float:
    """a - b, wrapped into [-180, 180) only when it is not already there."""
    d = a - b
    return d if -180.0 <= d < 180.0 else (d + 180.0) % 360.0 - 180.0


def _uid(world: World, what: str) -> int:
    uid = world.part_uid()
    if uid is None:
        raise PrimitiveFailed(f"{what}: no part at the fence")
    return uid


def _state(world: World, what: str) -> PartState:
    st = world.part_state()
    if st is None:
        raise PrimitiveFailed(f"{what}: no part at the fence (it was lost)")
    return st


def _wait(world: World, done: Callable[[], bool], timeout_s: float, what: str,
          uid: int | None, each: Callable[[], None] | None = None) -> bool:
    """Tick until ``done()`` (checked before every tick and once at the end); False on
    timeout. After every tick: the part ``uid`` must still be at the fence, then
    ``each()`` runs."""
    end = world.time_s + timeout_s
    while world.time_s < end - 1e-12:
        if done():
            return True
        world.tick()
        if uid is not None and world.part_uid() != uid:
            raise PrimitiveFailed(f"{what}: the part left the fence (it was lost)")
        if each is not None:
            each()
    return done()


def move_fence(world: World, target_deg: float, velocity_dps: float, *,
               timeout_s: float | None = None, what: str = "move",
               uid: int | None = None) -> None:
    """Move the fence and wait until it has stopped (whatever the part does; with
    ``uid``, the part must stay at the fence meanwhile, or PrimitiveFailed says ``what``
    lost it)."""
    if timeout_s is None:
        timeout_s = world.primitive_timeout_s("move")
    world.command_fence(target_deg, velocity_dps)
    if not _wait(world, lambda: not world.fence_moving(), timeout_s, what, uid):
        raise PrimitiveTimeout(f"{what}: the fence did not reach {target_deg:+.1f} deg "
                               f"within {timeout_s} s")


def catch(world: World, *, timeout_s: float | None = None) -> CatchResult:
    """Hold the fence still and wait until the part rests on the fence.

    With no part at the fence yet, waits for one to arrive and rest. ``timeout_s``
    defaults to the world's (the twin: 15 s plus the time the belt needs to bring the
    part to the fence).

    Raises
    ------
    PrimitiveFailed
        The part left the fence, or no part came at all.
    """
    wall0 = time.perf_counter()
    t0 = world.time_s
    if timeout_s is None:
        timeout_s = world.primitive_timeout_s("catch")
    uid = world.part_uid()
    watch = world.watch_rest()

    def follow() -> None:  # a part that arrives during the catch is the one caught
        nonlocal uid
        now = world.part_uid()
        if uid is None:
            uid = now
        elif now != uid:
            raise PrimitiveFailed("catch: the part left the fence (it was lost)")

    settled = _wait(world, watch, timeout_s, "catch", None, follow)
    elapsed = world.time_s - t0
    settle_t = max(0.0, elapsed - watch.window_s) if settled else elapsed
    return CatchResult(state=_state(world, "catch"), settled=settled,
                       settle_time_s=settle_t, wall_s=time.perf_counter() - wall0)


def tilt(world: World, side: Stop, *, angle_deg: float | None = None,
         speed_dps: float | None = None, timeout_s: float | None = None) -> TiltResult:
    """Tilt the fence so the part slides to the ``side`` stop (``"right"``: CW,
    ``"left"``: CCW), then wait until it rests there.

    ``angle_deg`` (> 0) defaults to the world's tilt angle, or where it has none to
    45 degrees or 90 % of the part's maximum tilt angle (Fig. 4.3), whichever is smaller.
    """
    if side not in ("right", "left"):
        raise ValueError(f"side: expected 'right' or 'left', got {side!r}")
    what = f"tilt {side}"
    uid = _uid(world, what)
    if angle_deg is None:
        angle_deg = world.default_tilt_deg
    if angle_deg is None:
        st = _state(world, what)
        if st.edge is None:
            raise PrimitiveFailed(f"{what}: needs a part resting on a stable edge")
        angle_deg = min(MAX_AUTO_TILT_DEG, 0.9 * world.max_tilt_deg(st.part, st.edge, side))
    angle = float(angle_deg)
    speed = world.tilt_speed_dps if speed_dps is None else float(speed_dps)
    if timeout_s is None:
        timeout_s = world.primitive_timeout_s("tilt", angle)
    t0 = world.time_s
    rel0 = _theta(world, what)
    world.command_fence(-angle if side == "right" else angle, speed)
    watch = world.watch_rest(at_stop=side)
    max_rot = 0.0

    def each() -> None:
        nonlocal max_rot
        max_rot = max(max_rot, abs(_turn_deg(_theta(world, what), rel0)))

    settled = _wait(world, watch, timeout_s, what, uid, each)
    rot = _turn_deg(_theta(world, what), rel0)
    gap = world.stop_gap_mm(side)
    return TiltResult(
        side=side, angle_deg=angle,
        rotated_deg=rot if abs(rot) >= max_rot - 1e-9 else math.copysign(max_rot, rot),
        at_stop=gap is not None and gap < 0.5, settled=settled,
        time_s=world.time_s - t0, state=_state(world, what),
    )


def _theta(world: World, what: str) -> float:
    th = world.part_theta_deg()
    if th is None:
        raise PrimitiveFailed(f"{what}: no part at the fence (it was lost)")
    return th


def stable_push(world: World, alpha_deg: float, *, speed_dps: float | None = None,
                timeout_s: float | None = None) -> PushResult:
    """Rotate the fence from where it is (a tilt) to ``alpha_deg`` at push speed."""
    if not (math.isfinite(alpha_deg) and -180.0 < alpha_deg < 180.0):
        raise ValueError(f"alpha_deg: expected a finite angle in (-180, 180), got {alpha_deg!r}")
    what = f"stable push {alpha_deg:+.1f}"
    uid = _uid(world, what)
    speed = world.push_speed_dps if speed_dps is None else float(speed_dps)
    if timeout_s is None:
        timeout_s = world.primitive_timeout_s("move")
    side = side_for_action(alpha_deg)
    t0 = world.time_s
    rel0 = _theta(world, what)
    world.command_fence(float(alpha_deg), speed)
    max_slip = 0.0
    left_stop = False

    def each() -> None:
        nonlocal max_slip, left_stop
        max_slip = max(max_slip, abs(_turn_deg(_theta(world, what), rel0)))
        gap = world.stop_gap_mm(side)
        if gap is not None and gap > 1.0:
            left_stop = True

    if not _wait(world, lambda: not world.fence_moving(), timeout_s, what, uid, each):
        raise PrimitiveTimeout(f"{what}: the fence did not reach {alpha_deg} deg within "
                               f"{timeout_s} s")
    return PushResult(alpha_deg=float(alpha_deg), max_slip_deg=max_slip, left_stop=left_stop,
                      time_s=world.time_s - t0, state=_state(world, what))


def release(world: World, *, speed_dps: float | None = None,
            timeout_s: float | None = None) -> ReleaseResult:
    """Rotate the fence back to 0 at drop speed (the part is left behind)."""
    uid = _uid(world, "release")
    if timeout_s is None:
        timeout_s = world.primitive_timeout_s("move")
    t0 = world.time_s
    move_fence(world, 0.0, world.drop_speed_dps if speed_dps is None else float(speed_dps),
               timeout_s=timeout_s, what="release", uid=uid)
    return ReleaseResult(time_s=world.time_s - t0)


def apply_action(world: World, alpha_deg: float, *, tilt_deg: float | None = None,
                 tilt_speed_dps: float | None = None,
                 timeout_s: float | None = None) -> ActionResult:
    """One stage of a plan: tilt to the stop the push starts from (``tilt_deg`` at
    ``tilt_speed_dps``, defaults as for :func:`tilt`), stable push by ``alpha_deg``,
    release, catch (the part ends on push(theta + alpha))."""
    if not -180.0 < alpha_deg < 180.0:
        raise ValueError(f"alpha_deg: expected a value in (-180, 180), got {alpha_deg}")
    t = tilt(world, side_for_action(alpha_deg), angle_deg=tilt_deg, speed_dps=tilt_speed_dps,
             timeout_s=timeout_s)
    p = stable_push(world, alpha_deg, timeout_s=timeout_s)
    r = release(world, timeout_s=timeout_s)
    c = catch(world, timeout_s=timeout_s)
    return ActionResult(alpha_deg=float(alpha_deg), tilt=t, push=p, release=r, catch=c)


def eject(world: World, *, swing_deg: float | None = None, tilt_deg: float = 0.0,
          tilt_speed_dps: float | None = None, slide_s: float = 0.0,
          return_dps: float | None = None, timeout_s: float | None = None) -> EjectResult:
    """Swing the fence away from the part to ``swing_deg`` (-90: the part leaves beside
    the right arm, +90: the left) at drop speed and let it go with the belt.

    ``swing_deg`` None swings away from the side the part is on (the stop it rests at).
    A release that does not know where the part lies tilts first: ``tilt_deg`` (signed
    fence angle, < 0 toward the right stop) at ``tilt_speed_dps`` (default the world's),
    then ``slide_s`` of slide, and with ``return_dps`` back to 0 at that speed (the part
    held on its edge), before the swing, wherever the part is then. The fence
    swings back once the part is out of its reach (or has left), so the return sweep
    cannot catch it again; the next part may already be on its way.
    """
    if timeout_s is None:
        timeout_s = world.primitive_timeout_s("move")
    t0 = world.time_s
    if tilt_deg:
        uid = _uid(world, "eject tilt")
        speed = world.tilt_speed_dps if tilt_speed_dps is None else float(tilt_speed_dps)
        move_fence(world, float(tilt_deg), speed, timeout_s=timeout_s, what="eject tilt",
                   uid=uid)
        _wait(world, lambda: False, slide_s, "eject slide", uid)
        if return_dps is not None:
            move_fence(world, 0.0, float(return_dps), timeout_s=timeout_s,
                       what="eject return", uid=uid)
    st = _state(world, "eject")
    if swing_deg is None:
        swing_deg = -90.0 if st.s_mm >= 0 else 90.0
    world.command_fence(float(swing_deg), world.drop_speed_dps)
    if not _wait(world, lambda: world.clear_of_fence(st.uid), timeout_s, "eject", None):
        raise PrimitiveTimeout(f"eject: the part did not clear the fence within {timeout_s} s")
    move_fence(world, 0.0, world.drop_speed_dps, timeout_s=timeout_s)
    left = [e for e in world.exits() if e.uid == st.uid]
    return EjectResult(uid=st.uid, theta_deg=st.theta_deg, s_mm=st.s_mm,
                       time_s=world.time_s - t0, world_theta_deg=st.world_theta_deg,
                       stop=st.stop, swing_deg=float(swing_deg),
                       exit=left[-1] if left else None)
