"""What a stop can hold: the simulator's memoised view of the primitives' limits at a stop.

The kinematic simulator moves parts by its own contact law (:mod:`drivers.sim.kinematics`);
whether the stop holds a part during a tilt or a stable push is decided by the same
quasi-static wrench balance the twin's physics obeys (thesis §4.1,
:mod:`planning.mechanics.limits`), computed once per part, resting edge, stop and speeds
and memoised here, so the simulator stays fast:

* :func:`tilt_limits_deg` -- the largest tilt at which a part against a stop stays on its
  edge: while the fence still turns at the tilt speed (the moving-fence limit,
  ``limits.max_tilt_moving_deg``, §4.3: what the twin shows at 6 deg/s) and once it has
  stopped (Fig. 4.3, ``limits.max_tilt_deg``).
* :func:`push_hold` -- during a stable push at one fence angle: the fence and the stop hold
  the part (``"held"``), the belt pulls it away from the stop so that it slides along the
  fence, orientation kept (``"slides"``, Figs. 4.6-4.7), or it presses the part into the
  stop but the contacts cannot balance the turning moment (``"turns"``).

Both take the station as a :class:`~planning.mechanics.station.StationGeometry`; the stop
height is ``fence.stop_height_mm`` (the stop touches the part only within it).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from planning.mechanics import limits
from planning.mechanics.station import StationGeometry
from planning.mechanics.support import support_grid
from planning.part import Part

__all__ = ["SUPPORTS", "Hold", "push_hold", "tilt_limits_deg"]

Hold = Literal["held", "slides", "turns"]

#: Support points of the uniform pressure (the twin's default ``[twin] supports``).
SUPPORTS = 50


@lru_cache(maxsize=4096)
def tilt_limits_deg(part: Part, theta_deg: float, side: str,
                    station: StationGeometry) -> tuple[float, float]:
    """(moving, still): the largest tilt (deg) that keeps ``part`` resting at
    ``theta_deg`` on its edge against the ``side`` stop while the fence turns at
    ``station.fence.tilt_speed_dps`` on a belt at ``station.belt.speed_mm_s``, and once the
    fence is still (Fig. 4.3).

    The moving limit is the condition of ``limits.max_tilt_moving_deg`` (the stop holds
    the part at every fence angle up to the tilt), found by walking the fence angle up
    in whole degrees (the first angle that fails, less one degree) rather than by
    bisection, which re-checks every angle below each trial: within a degree of it at a
    fifth of the cost."""
    f = station.fence
    still = limits.max_tilt_deg(part, theta_deg, side, half_length_mm=f.half_length_mm,
                                stop_height_mm=f.stop_height_mm)
    geo, sf = _resting(part, theta_deg, side, station)
    omega = math.radians(f.tilt_speed_dps)
    sign = 1.0 if side == "right" else -1.0
    moving = still
    for a in range(1, int(still) + 1):
        if not limits.stable_push_feasible(
                geo, sf, fence_angle_deg=-sign * a,
                v_over_omega_mm=station.belt.speed_mm_s / omega,
                pivot_x_mm=limits.pivot_x_mm(station.fence), pivot_radius_mm=f.pivot_radius_mm,
                ccw=side == "left", only_when_pressed=True):
            moving = float(a - 1)
            break
    return moving, still


@lru_cache(maxsize=4096)
def _resting(part: Part, theta_deg: float, side: str, station: StationGeometry
             ) -> tuple[limits.RestingGeometry, NDArray[np.float64]]:
    f = station.fence
    geo = limits.resting_geometry(part, theta_deg, side, half_length_mm=f.half_length_mm,
                                  stop_height_mm=f.stop_height_mm)
    return geo, limits.support_grid_fence(part, theta_deg, geo, support_grid(part, SUPPORTS))


@lru_cache(maxsize=65536)
def push_hold(part: Part, theta_deg: float, side: str, station: StationGeometry,
              belt_speed_mm_s: float, fence_deg: int) -> Hold:
    """Whether the ``side`` stop holds ``part`` (resting at ``theta_deg``) during a
    stable push at the whole-degree fence angle ``fence_deg`` (CCW from the right stop,
    CW from the left one) at ``station.fence.push_speed_dps``."""
    geo, sf = _resting(part, theta_deg, side, station)
    f = station.fence
    omega = math.radians(f.push_speed_dps)

    def feasible(only_when_pressed: bool) -> bool:
        return limits.stable_push_feasible(
            geo, sf, fence_angle_deg=float(fence_deg), v_over_omega_mm=belt_speed_mm_s / omega,
            pivot_x_mm=limits.pivot_x_mm(station.fence), pivot_radius_mm=f.pivot_radius_mm,
            ccw=side == "right", only_when_pressed=only_when_pressed)

    if feasible(False):
        return "held"
    return "slides" if feasible(True) else "turns"
