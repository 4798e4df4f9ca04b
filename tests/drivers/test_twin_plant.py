"""The twin as a station backend: the CiA 402 drive emulator over a virtual CAN bus and
the curtain firmware emulator over a pty, both on a :class:`TwinPlant`.

Expected values come from ``planning.mechanics.push`` and ``planning.orienting.sensor``,
not from the twin. One short scenario (contact physics is slow; issue 7 keeps these few).
"""

from __future__ import annotations

import asyncio
import uuid
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

from drivers.cia402.emulator import Cia402Emulator, Cia402EmulatorConfig
from drivers.cia402.fence import CanopenFenceAxis, CanopenFenceConfig
from drivers.curtain.emulator import CurtainEmulator, CurtainEmulatorConfig
from drivers.curtain.serial_link import SerialCurtain, SerialCurtainConfig
from drivers.sim.clock import ScaledClock
from drivers.stepper import start_stepper
from drivers.twin.plant import TwinPlant
from drivers.twin.station import TwinStation
from drivers.world import StationPlant, World
from planning.mechanics import push as mechanics
from planning.mechanics.station import Belt, Fence
from planning.orienting.sensor import Curtain
from planning.part import make_part

pytestmark = [pytest.mark.twin, pytest.mark.timeout(60)]

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]], goal_edge=(0, 1))
CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)


async def _wait_for(pred, timeout_s: float) -> None:  # type: ignore[no-untyped-def]
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not pred():
        if loop.time() > end:
            raise AssertionError("condition not reached in time")
        await asyncio.sleep(0.02)


async def test_daemon_devices_drive_the_twin(tmp_path: Path) -> None:
    """Over CAN and the pty: the part rests where the push function says, the curtain
    reads its diameter, and a commanded tilt turns the twin's fence."""
    plant = TwinPlant(TwinStation(belt=Belt(width_mm=300.0), fence=Fence(length_mm=250.0)), CURTAIN,
                      clock=ScaledClock(3.0), spawn_distance_mm=5.0, seed=4)
    assert isinstance(plant, StationPlant)
    assert isinstance(plant, World)
    stop = start_stepper(plant, tick_wall_s=plant.tick_wall_s)
    channel = f"celld-twin-{uuid.uuid4().hex[:10]}"
    drive = Cia402Emulator(Cia402EmulatorConfig(channel=channel, node_id=3,
                                                counts_per_rev=4096, gear_ratio=10.0), plant)
    link = tmp_path / "curtain0"
    curtain_emu = CurtainEmulator(CurtainEmulatorConfig(link_path=str(link),
                                                        frame_interval_s=0.005), plant)
    drive.start()
    curtain_emu.start()
    axis = CanopenFenceAxis(CanopenFenceConfig(
        name="twin-fence", min_deg=-90.0, max_deg=90.0, max_velocity_dps=200.0,
        home_velocity_dps=100.0, default_timeout_s=5.0, channel=channel, node_id=3,
        counts_per_rev=4096, gear_ratio=10.0, heartbeat_period_s=0.05,
        heartbeat_timeout_s=0.5,
    ))
    curtain = SerialCurtain(SerialCurtainConfig(name="twin-curtain", beams=CURTAIN.beams,
                                                port=str(link), reconnect_interval_s=0.05))
    try:
        async with axis, curtain:
            await axis.enable()
            await axis.home()
            theta0 = 20.0
            plant.feed(TRIANGLE, theta_deg=theta0, x_mm=0.0)
            await _wait_for(lambda: bool(plant.events("rested")), 20.0)
            expected = float(mechanics.catch(TRIANGLE, theta0))
            got = plant.part_theta_deg()
            assert got is not None
            assert abs((got - expected + 180) % 360 - 180) < 1.0
            reading = await curtain.read(timeout=2.0)
            diameter = float(mechanics.push_align(TRIANGLE).diameter_mm[
                mechanics.catch_state(TRIANGLE, theta0)])
            assert bin(reading.mask).count("1") == int(CURTAIN.reading(diameter))
            await axis.move_to(-10.0, 60.0, timeout=10.0)
            assert plant.fence_angle_deg() == pytest.approx(-10.0, abs=0.1)
    finally:
        curtain_emu.close()
        drive.close()
        stop()
