"""Contract suite for :class:`drivers.belt.BeltDrive`, run against every backend.

``canopen`` talks to the CiA 402 belt-drive emulator (profile velocity mode) over a
virtual CAN bus; ``sim`` drives the plant directly.
"""

from __future__ import annotations

from collections.abc import AsyncIterator

import pytest
from conftest import unique_channel
from driver_fakes import KinematicBelt

from drivers.belt import BeltDrive
from drivers.cia402.emulator import Cia402BeltEmulator, Cia402BeltEmulatorConfig
from drivers.errors import DeviceNotReady, OutOfLimits
from drivers.registry import BELT_BACKENDS, create_belt

pytestmark = pytest.mark.timeout(10)


@pytest.fixture(params=sorted(BELT_BACKENDS))
async def belt(request: pytest.FixtureRequest) -> AsyncIterator[tuple[BeltDrive, KinematicBelt]]:
    plant = KinematicBelt()
    settings: dict[str, object] = {"name": "belt-under-test", "speed_mm_s": 20,
                                   "max_speed_mm_s": 100.0}
    emulator: Cia402BeltEmulator | None = None
    if request.param == "canopen":
        channel = unique_channel()
        settings.update(channel=channel, node_id=3, counts_per_rev=4096, mm_per_rev=80.0,
                        heartbeat_period_s=0.05, heartbeat_timeout_s=0.3)
        emulator = Cia402BeltEmulator(
            Cia402BeltEmulatorConfig(channel=channel, node_id=3, counts_per_rev=4096,
                                     mm_per_rev=80.0), plant)
        emulator.start()
        drive = create_belt("canopen", settings)
    else:
        drive = create_belt(request.param, settings, plant=plant)
    try:
        async with drive:
            yield drive, plant
    finally:
        if emulator is not None:
            emulator.close()


async def test_start_runs_at_the_configured_speed(belt: tuple[BeltDrive, KinematicBelt]) -> None:
    """start() without a speed runs the belt at the configured speed."""
    drive, plant = belt
    await drive.start()
    assert plant.running
    assert await drive.speed_mm_s() == pytest.approx(20.0)
    status = await drive.status()
    assert status.running and status.set_speed_mm_s == pytest.approx(20.0)


async def test_set_speed_applies_while_running_and_stop_stops(
    belt: tuple[BeltDrive, KinematicBelt],
) -> None:
    """set_speed() changes a running belt at once; stop() brings it to 0."""
    drive, plant = belt
    await drive.start(30.0)
    await drive.set_speed(45.0)
    assert plant.belt_speed_mm_s() == pytest.approx(45.0)
    await drive.stop()
    assert not plant.running
    assert await drive.speed_mm_s() == 0.0
    # The set speed survives a stop.
    await drive.start()
    assert plant.belt_speed_mm_s() == pytest.approx(45.0)


async def test_speed_limits(belt: tuple[BeltDrive, KinematicBelt]) -> None:
    """Speeds outside (0, max] raise OutOfLimits and change nothing."""
    drive, plant = belt
    for bad in (0.0, -5.0, 101.0, float("inf")):
        with pytest.raises(OutOfLimits):
            await drive.start(bad)
    assert not plant.running


async def test_fixed_speed_belt_refuses_other_speeds() -> None:
    """A fixed-speed belt (digital output) accepts only its one speed."""
    plant = KinematicBelt()
    drive = create_belt("sim", {"speed_mm_s": 20.0, "variable_speed": False}, plant=plant)
    async with drive:
        with pytest.raises(OutOfLimits, match="fixed speed"):
            await drive.set_speed(25.0)
        await drive.start()
        assert plant.belt_speed_mm_s() == pytest.approx(20.0)


async def test_closed_belt_refuses_calls() -> None:
    """Calls on a belt that is not open raise DeviceNotReady."""
    drive = create_belt("sim", {}, plant=KinematicBelt())
    with pytest.raises(DeviceNotReady):
        await drive.start()
