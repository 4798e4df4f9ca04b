"""The sensorless 1JOC primitives (thesis §4.1.1) acted out on a :class:`TwinWorld`.

* :func:`catch` -- fence held still; wait until the part settles on an edge.
* :func:`tilt` -- rotate the fence slightly CW (CCW) so the part slides to the right
  (left) stop without turning.
* :func:`stable_push` -- from a stop, rotate the fence so that the part turns with it.
* :func:`release` -- rotate the fence back to 0; the part is caught again by the next
  :func:`catch` (an action ``alpha`` turns theta into theta + alpha).
* :func:`eject` -- the oriented part leaves at the stop it rests against.

Each returns a frozen result describing what physically happened; none decides
whether that is what a plan wanted (:mod:`drivers.twin.trials` does).

Settle rule (measured on MuJoCo 4.0.1, issue 7): a part held against the fence by
the belt chatters by about 0.05 degrees, so it has settled when its yaw relative to
the fence stays within ``tol_deg`` (0.2) for ``window_s`` (1 s) while it touches the
fence; a sliding part has also stopped sliding (position along the fence within
``tol_mm`` over the window).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.twin.errors import PrimitiveFailed
from drivers.twin.world import TwinWorld

__all__ = [
    "CONTACT_MM",
    "CatchResult",
    "PushResult",
    "ReleaseResult",
    "TiltResult",
    "catch",
    "eject",
    "release",
    "side_for_action",
    "stable_push",
    "tilt",
]

#: A hull vertex this close to the fence face (mm) touches it.
CONTACT_MM = 0.1
_CHUNK = 20  # physics steps between checks (20 ms)


@dataclass(frozen=True, slots=True)
class CatchResult:
    """How a catch ended.

    Attributes
    ----------
    theta_deg : float
        Part orientation relative to the fence at the end, in [0, 360).
    settled : bool
        False when the part did not settle within the timeout.
    settle_time_s : float
        Simulated time from the start of the catch until the part stopped turning
        (the start of the settle window); the timeout when not settled.
    contact_time_s : float or None
        Simulated time from the start until the part first touched the fence.
    x_mm : float
        Position of the centre of mass along the fence face (fence frame).
    wall_s : float
        Wall time the catch took to simulate.
    """

    theta_deg: float
    settled: bool
    settle_time_s: float
    contact_time_s: float | None
    x_mm: float
    wall_s: float


@dataclass(frozen=True, slots=True)
class TiltResult:
    """How a tilt ended: ``rotated_deg`` is the part's turn relative to the fence
    (0 for a good tilt), ``at_stop`` whether the part rests against the stop."""

    side: str
    angle_deg: float
    rotated_deg: float
    at_stop: bool
    settled: bool
    time_s: float


@dataclass(frozen=True, slots=True)
class PushResult:
    """How a stable push went: ``max_slip_deg`` is the largest turn of the part
    relative to the fence during the push (0 for a stable push), ``left_stop`` whether
    it lost the stop, ``theta_deg`` its world orientation at the end."""

    alpha_deg: float
    max_slip_deg: float
    left_stop: bool
    theta_deg: float
    time_s: float


@dataclass(frozen=True, slots=True)
class ReleaseResult:
    """The fence is back at 0; ``theta_deg`` is the part's world orientation then."""

    theta_deg: float
    time_s: float


def side_for_action(alpha_deg: float) -> str:
    """The stop a stable push of ``alpha_deg`` starts from (§4.2.2): a CCW push
    (alpha >= 0) from the right stop, a CW push from the left."""
    return "right" if alpha_deg >= 0 else "left"


def _require_part(world: TwinWorld, what: str) -> None:
    if not world.part_on_belt():
        raise PrimitiveFailed(f"{what}: the part is not on the belt any more (it was lost)")


def catch(
    world: TwinWorld,
    *,
    timeout_s: float | None = None,
    window_s: float = 1.0,
    tol_deg: float = 0.2,
) -> CatchResult:
    """Hold the fence still and wait until the part settles on the fence.

    ``timeout_s`` defaults to 15 s plus the time the belt needs to bring the part
    to the fence from where it is.
    """
    import time as _time

    _require_part(world, "catch")
    wall0 = _time.perf_counter()
    t0 = world.time_s
    if timeout_s is None:
        gap = max(0.0, world.part_clearance_mm())
        timeout_s = 15.0 + gap / max(world.belt_speed_mm_s(), 1e-6)
    n_win = max(2, round(window_s / (_CHUNK * world.dt_s)))
    yaw: deque[float] = deque(maxlen=n_win)
    touching: deque[bool] = deque(maxlen=n_win)
    contact_t: float | None = None
    settled = False
    while world.time_s - t0 < timeout_s:
        world.step(_CHUNK)
        if not world.part_on_belt():
            raise PrimitiveFailed("catch: the part left the belt")
        touch = world.part_clearance_mm() < CONTACT_MM
        if touch and contact_t is None:
            contact_t = world.time_s - t0
        yaw.append(world.relative_theta_deg())
        touching.append(touch)
        if len(yaw) == n_win and all(touching) and max(yaw) - min(yaw) < tol_deg:
            settled = True
            break
    elapsed = world.time_s - t0
    settle_t = max(0.0, elapsed - window_s) if settled else elapsed
    com = world.to_fence_frame(_com_world(world))[0]
    return CatchResult(
        theta_deg=world.relative_theta_deg() % 360.0,
        settled=settled,
        settle_time_s=settle_t,
        contact_time_s=contact_t,
        x_mm=float(com[0]),
        wall_s=_time.perf_counter() - wall0,
    )


def _com_world(world: TwinWorld) -> NDArray[np.float64]:
    p = world.part_pose()
    return np.array([[p.x_mm, p.y_mm]])


def _stop_gap_mm(world: TwinWorld, side: str) -> float:
    """Distance from the part's hull to the stop face on ``side`` (fence frame)."""
    h = world.part_in_fence_frame()
    half = world.station.half_length_mm
    if side == "right":
        return float(half - h[:, 0].max())
    return float(h[:, 0].min() + half)


def tilt(
    world: TwinWorld,
    side: str,
    *,
    angle_deg: float | None = None,
    speed_dps: float | None = None,
    timeout_s: float | None = None,
    window_s: float = 0.5,
    tol_deg: float = 0.2,
    tol_mm: float = 0.05,
) -> TiltResult:
    """Tilt the fence so the part slides to the ``side`` ("right": CW, "left": CCW)
    stop, then wait until it rests there.

    ``timeout_s`` defaults to the tilt's own duration plus the time a part sliding at
    the terminal speed (belt speed times the sine of the tilt) needs for the whole
    fence, plus 5 s."""
    if side not in ("right", "left"):
        raise ValueError(f"side: expected 'right' or 'left', got {side!r}")
    _require_part(world, "tilt")
    st = world.station
    angle = st.tilt_deg if angle_deg is None else float(angle_deg)
    speed = st.tilt_speed_dps if speed_dps is None else float(speed_dps)
    target = -angle if side == "right" else angle
    if timeout_s is None:
        slide = st.belt_speed_mm_s * math.sin(math.radians(max(angle, 1.0)))
        timeout_s = angle / speed + st.fence_length_mm / slide + 5.0
    t0 = world.time_s
    rel0 = world.relative_theta_deg()
    world.command_fence(target, speed)
    n_win = max(2, round(window_s / (_CHUNK * world.dt_s)))
    yaw: deque[float] = deque(maxlen=n_win)
    xs: deque[float] = deque(maxlen=n_win)
    settled = False
    max_rot = 0.0
    while world.time_s - t0 < timeout_s:
        world.step(_CHUNK)
        if not world.part_on_belt():
            raise PrimitiveFailed(f"tilt {side}: the part left the belt")
        rel = world.relative_theta_deg()
        max_rot = max(max_rot, abs(rel - rel0))
        if world.fence_moving():
            continue
        yaw.append(rel)
        xs.append(float(world.part_in_fence_frame()[:, 0].mean()))
        if (len(yaw) == n_win and max(yaw) - min(yaw) < tol_deg
                and max(xs) - min(xs) < tol_mm):
            settled = True
            break
    rot = world.relative_theta_deg() - rel0
    return TiltResult(
        side=side,
        angle_deg=angle,
        rotated_deg=rot if abs(rot) >= max_rot - 1e-9 else math.copysign(max_rot, rot),
        at_stop=_stop_gap_mm(world, side) < 0.5,
        settled=settled,
        time_s=world.time_s - t0,
    )


def stable_push(
    world: TwinWorld, alpha_deg: float, *, speed_dps: float | None = None
) -> PushResult:
    """Rotate the fence from where it is (a tilt) to ``alpha_deg`` at push speed."""
    if not (math.isfinite(alpha_deg) and -180.0 < alpha_deg < 180.0):
        raise ValueError(f"alpha_deg: expected a finite angle in (-180, 180), got {alpha_deg!r}")
    _require_part(world, "stable push")
    st = world.station
    speed = st.push_speed_dps if speed_dps is None else float(speed_dps)
    side = side_for_action(alpha_deg)
    t0 = world.time_s
    rel0 = world.relative_theta_deg()
    world.command_fence(float(alpha_deg), speed)
    max_slip = 0.0
    left_stop = False
    while world.fence_moving():
        world.step(_CHUNK)
        if not world.part_on_belt():
            raise PrimitiveFailed(f"stable push {alpha_deg:+.1f}: the part left the belt")
        max_slip = max(max_slip, abs(world.relative_theta_deg() - rel0))
        if _stop_gap_mm(world, side) > 1.0:
            left_stop = True
    return PushResult(
        alpha_deg=float(alpha_deg),
        max_slip_deg=max_slip,
        left_stop=left_stop,
        theta_deg=world.part_pose().theta_deg,
        time_s=world.time_s - t0,
    )


def release(world: TwinWorld, *, speed_dps: float | None = None) -> ReleaseResult:
    """Rotate the fence back to 0 at drop speed (the part is left behind)."""
    _require_part(world, "release")
    st = world.station
    t0 = world.time_s
    world.command_fence(0.0, st.drop_speed_dps if speed_dps is None else float(speed_dps))
    while world.fence_moving():
        world.step(_CHUNK)
        if not world.part_on_belt():
            raise PrimitiveFailed("release: the part left the belt")
    return ReleaseResult(theta_deg=world.part_pose().theta_deg, time_s=world.time_s - t0)


def eject(world: TwinWorld) -> tuple[float, float]:
    """The oriented part leaves the station: returns its (theta relative to the
    fence in [0, 360), position of its centre of mass along the fence, mm) and
    takes it off the belt."""
    _require_part(world, "eject")
    theta = world.relative_theta_deg() % 360.0
    x = float(world.to_fence_frame(_com_world(world))[0][0])
    world.remove_part()
    return theta, x
