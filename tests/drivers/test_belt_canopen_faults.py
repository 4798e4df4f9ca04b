"""Faults of the ``canopen`` belt backend, injected through the virtual CAN bus."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

import pytest
from conftest import belt_pair, canopen_pair
from driver_fakes import KinematicBelt, KinematicFence

from drivers.cia402.belt import CanopenBelt
from drivers.cia402.emulator import Cia402BeltEmulator
from drivers.errors import DriverTimeout, ExternalFault, HeartbeatLost, OverCurrentFault

pytestmark = pytest.mark.timeout(10)


@pytest.fixture
async def running() -> AsyncIterator[tuple[CanopenBelt, Cia402BeltEmulator, KinematicBelt]]:
    """A canopen belt running at 20 mm/s on the belt-drive emulator."""
    plant = KinematicBelt()
    belt, emulator = belt_pair(plant)
    try:
        async with belt:
            await belt.start(20.0)
            yield belt, emulator, plant
    finally:
        emulator.close()


async def test_speed_crosses_the_bus_in_counts(
    running: tuple[CanopenBelt, Cia402BeltEmulator, KinematicBelt],
) -> None:
    """The plant runs at the commanded mm/s after the counts conversion both ways."""
    belt, emulator, plant = running
    assert plant.running and plant.belt_speed_mm_s() == pytest.approx(20.0, rel=1e-3)
    await belt.set_speed(35.5)
    assert plant.belt_speed_mm_s() == pytest.approx(35.5, rel=1e-3)
    assert emulator.state == "OPERATION ENABLED"
    await belt.stop()
    assert not plant.running
    assert (await belt.status()).actual_speed_mm_s == 0.0


async def test_drive_fault_stops_the_belt_and_raises_typed_fault(
    running: tuple[CanopenBelt, Cia402BeltEmulator, KinematicBelt],
) -> None:
    """A drive fault (EMCY 0x2310) stops the belt; calls raise OverCurrentFault until reset."""
    belt, emulator, plant = running
    emulator.inject_fault(0x2310)
    await asyncio.sleep(0.05)
    assert not plant.running
    with pytest.raises(OverCurrentFault):
        await belt.set_speed(30.0)
    await belt.fault_reset()
    assert emulator.state == "SWITCH ON DISABLED"
    await belt.start()
    assert plant.belt_speed_mm_s() == pytest.approx(20.0, rel=1e-3)


async def test_emergency_stop_chain_is_an_external_fault(
    running: tuple[CanopenBelt, Cia402BeltEmulator, KinematicBelt],
) -> None:
    """EMCY 0x9000 (external error, e.g. an e-stop chain) surfaces as ExternalFault."""
    belt, emulator, _ = running
    emulator.inject_fault(0x9000)
    await asyncio.sleep(0.05)
    with pytest.raises(ExternalFault):
        await belt.status()


async def test_lost_heartbeat(
    running: tuple[CanopenBelt, Cia402BeltEmulator, KinematicBelt],
) -> None:
    """A belt drive whose heartbeat stops is reported as HeartbeatLost."""
    belt, emulator, _ = running
    emulator.stop_heartbeat()
    await asyncio.sleep(0.45)
    with pytest.raises(HeartbeatLost):
        await belt.set_speed(25.0)


async def test_belt_that_never_reaches_speed_times_out(
    running: tuple[CanopenBelt, Cia402BeltEmulator, KinematicBelt],
) -> None:
    """A drive that never reaches the set speed gives DriverTimeout at the deadline."""
    belt, emulator, _ = running
    await belt.stop()
    emulator.refuse_target()
    with pytest.raises(DriverTimeout, match="start"):
        await belt.start(30.0, timeout=0.2)


async def test_fence_and_belt_drives_share_one_bus() -> None:
    """A fence drive (node 5) and a belt drive (node 2) on one channel work side by side,
    and a fault on one does not leak into the other."""
    fence_plant = KinematicFence(angle_deg=0.0)
    axis, fence_emulator = canopen_pair(fence_plant)
    belt_plant = KinematicBelt()
    belt, belt_emulator = belt_pair(belt_plant, axis.config.channel)
    try:
        async with axis, belt:
            await belt.start(20.0)
            await axis.enable()
            await axis.home()
            assert await axis.move_to(15.0, 300.0) == pytest.approx(15.0, abs=0.01)
            assert belt_plant.belt_speed_mm_s() == pytest.approx(20.0, rel=1e-3)
            belt_emulator.inject_fault(0x2310)
            await asyncio.sleep(0.05)
            with pytest.raises(OverCurrentFault):
                await belt.status()
            assert await axis.move_to(-15.0, 300.0) == pytest.approx(-15.0, abs=0.01)
    finally:
        belt_emulator.close()
        fence_emulator.close()
