"""After a swing, the drift past the curtain that the daemon waits holds for any part."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.mechanics.timing import DRIFT_SAFETY, drift_clear_s
from planning.orienting.sensor import Curtain

CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48)


@pytest.mark.parametrize(("left", "right", "pivot"), [(-125.0, 125.0, (0.0, 0.0)),
                                                       (-50.0, 200.0, (-40.0, 10.0)),
                                                       (-210.0, 40.0, (30.0, -5.0))])
def test_whatever_the_curtain_no_longer_sees_leaves_both_arms_reach(
        left: float, right: float, pivot: tuple[float, float]) -> None:
    """Every point that lies below the curtain's first beam plus a pitch (what a clear
    curtain says, a flicker included), carried downstream by a belt running 10 % slow
    for the drift's time, is out of the circle the longer arm sweeps about the pivot;
    and a shorter wait leaves the worst point inside it."""
    v = 20.0
    station = StationGeometry(Belt(speed_mm_s=v, width_mm=600.0),
                              Fence(length_mm=right - left, pivot_along_mm=-left,
                                    pivot_mm=pivot))
    assert (station.fence.left_mm, station.fence.right_mm) == (left, right)
    t = drift_clear_s(station, CURTAIN)
    reach = max(-left, right)
    px, py = pivot
    rng = np.random.default_rng(5)
    x = px + rng.uniform(-reach, reach, 2000)
    y = py + CURTAIN.first_beam_mm + CURTAIN.pitch_mm - rng.uniform(0.0, 50.0, 2000)
    y[0], x[0] = py + CURTAIN.first_beam_mm + CURTAIN.pitch_mm, px  # the worst point
    slow = v / DRIFT_SAFETY
    after = np.hypot(x - px, y - slow * t - py)
    assert after.min() >= reach - 1e-9
    short = np.hypot(x[0] - px, y[0] - slow * 0.95 * t - py)
    assert short < reach
    assert t == pytest.approx(DRIFT_SAFETY * (reach + 3.0) / v)
    assert math.isfinite(t)
