"""The ``sim`` device backends (drivers.simdev) driving the real station simulator.

The simulator steps on its own thread on a scaled clock (drivers.stepper), as in the
daemon; the fence axis and curtain talk to it only through the plant protocols.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

import pytest

from drivers.errors import ImplausibleMask
from drivers.sim import ScaledClock, SimParams, StationSimulator
from drivers.simdev import SimCurtain, SimCurtainConfig, SimFenceAxis, SimFenceConfig
from drivers.stepper import start_stepper
from planning.mechanics import push as mechanics
from planning.mechanics.station import StationGeometry
from planning.part import make_part

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]])
SCALE = 50.0


@pytest.fixture
async def station() -> AsyncIterator[StationSimulator]:
    sim = StationSimulator(StationGeometry(), SimParams(), clock=ScaledClock(SCALE))
    stop = start_stepper(sim, tick_wall_s=sim.params.tick_wall_s)
    try:
        yield sim
    finally:
        stop()


async def test_curtain_backend_reads_the_caught_parts_diameter(
        station: StationSimulator) -> None:
    """A part drops onto the fence; the sim curtain reads its push-diameter."""
    theta = 40.0
    r = float(mechanics.radius_function(TRIANGLE, theta))
    station.feed(TRIANGLE, theta_deg=theta, x_mm=0.0, y_mm=r + 2.0)
    curtain = SimCurtain(SimCurtainConfig(beams=station.beams), station)
    expected = station.curtain.reading(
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


async def test_canopen_axis_over_the_virtual_bus_drives_the_simulator() -> None:
    """CiA 402 over python-can's virtual bus: the drive emulator moves the simulated fence."""
    import uuid

    from drivers.cia402.emulator import Cia402Emulator, Cia402EmulatorConfig
    from drivers.cia402.fence import CanopenFenceAxis, CanopenFenceConfig

    sim = StationSimulator(StationGeometry(), SimParams(), clock=ScaledClock(10.0))
    stop = start_stepper(sim, tick_wall_s=sim.params.tick_wall_s)
    channel = f"celld-sim-{uuid.uuid4().hex[:12]}"
    emulator = Cia402Emulator(
        Cia402EmulatorConfig(channel=channel, node_id=3, counts_per_rev=4096, gear_ratio=50.0,
                             home_switch_deg=0.0),
        sim,
    )
    axis = CanopenFenceAxis(CanopenFenceConfig(
        name="fence", channel=channel, node_id=3, counts_per_rev=4096, gear_ratio=50.0,
        homing_method=19, heartbeat_period_s=0.05, heartbeat_timeout_s=0.5,
        tpdo_period_s=0.01, max_velocity_dps=400.0, home_velocity_dps=200.0,
        position_tolerance_deg=0.05, default_timeout_s=3.0,
    ))
    emulator.start()
    try:
        sim.place_on_fence(TRIANGLE, (0, 1), s_mm=0.0)
        async with axis:
            await axis.enable()
            await axis.home()
            await axis.move_to(-30.0, 60.0)
            assert sim.true_fence_angle_deg() == pytest.approx(-30.0, abs=0.05)
            for _ in range(600):
                st = sim.part_state()
                if st is not None and st.stop == "right":
                    break
                await asyncio.sleep(0.01)
            st = sim.part_state()
            assert st is not None and st.stop == "right" and st.edge == (0, 1)
            await axis.move_to(0.0, 60.0)
            assert sim.true_fence_angle_deg() == pytest.approx(0.0, abs=0.05)
    finally:
        emulator.close()
        stop()
