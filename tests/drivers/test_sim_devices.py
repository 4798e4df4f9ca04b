"""The ``sim`` device backends (drivers.simdev) driving the real station simulator.

The simulator runs in its own async loop on a scaled clock, as in the daemon; the fence
axis and curtain talk to it only through the plant protocols.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator

import pytest

from drivers.errors import ImplausibleMask
from drivers.sim import ScaledClock, SimParams, StationParams, StationSimulator
from drivers.simdev import SimCurtain, SimCurtainConfig, SimFenceAxis, SimFenceConfig
from planning import mechanics
from planning.part import make_part

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]])
SCALE = 50.0


@pytest.fixture
async def station() -> AsyncIterator[StationSimulator]:
    sim = StationSimulator(StationParams(), SimParams(), clock=ScaledClock(SCALE))
    task = asyncio.create_task(sim.run())
    try:
        yield sim
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def test_curtain_backend_reads_the_caught_parts_diameter(
        station: StationSimulator) -> None:
    """A part drops onto the fence; the sim curtain reads its push-diameter."""
    theta = 40.0
    r = float(mechanics.radius_function(TRIANGLE, theta))
    station.feed(TRIANGLE, theta_deg=theta, x_mm=0.0, y_mm=r + 2.0)
    curtain = SimCurtain(SimCurtainConfig(beams=station.beams), station)
    expected = station.station.curtain.reading(
        float(mechanics.push_diameter_function(TRIANGLE, theta)))
    async with curtain:
        count = -1
        for _ in range(400):
            try:
                reading = await curtain.read()
            except ImplausibleMask:  # still above beam 0: not yet on the fence
                continue
            st = station.part_state()
            if st is not None and st.mode == "resting":
                count = bin(reading.mask).count("1")
                break
        assert count == int(expected)


async def test_fence_backend_tilts_the_part_to_the_stop(station: StationSimulator) -> None:
    """move_to through the sim axis tilts the simulated fence; the part slides to the stop."""
    station.place_on_fence(TRIANGLE, (0, 1), s_mm=0.0)
    axis = SimFenceAxis(SimFenceConfig(max_velocity_dps=400.0, default_timeout_s=5.0), station)
    async with axis:
        await axis.enable()
        await axis.home()
        angle = await axis.move_to(-45.0, 30.0)
        assert angle == pytest.approx(-45.0)
        assert station.true_fence_angle_deg() == pytest.approx(-45.0)
        for _ in range(500):
            st = station.part_state()
            if st is not None and st.stop == "right":
                break
            await asyncio.sleep(0.005)
        st = station.part_state()
        assert st is not None and st.stop == "right" and st.edge == (0, 1)
        await axis.move_to(0.0, 30.0)
