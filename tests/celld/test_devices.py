"""celld.devices: the station's devices built from its file, for every backend."""

from __future__ import annotations

from pathlib import Path

import pytest

from celld.config import load_station
from celld.devices import open_devices
from tests.celld.conftest import write_station

HOME_DEG = 12.0


@pytest.mark.parametrize("backend", ["sim", "canopen"])
async def test_fence_frame_matches_the_plant_on_every_backend(
    tmp_path: Path, backend: str
) -> None:
    """After homing, the angle the backend reports is the simulated fence's angle, moves
    land where commanded, and the station's homing sequence (home, then move to
    [fence].home_deg) leaves the fence at home_deg, for the sim backend and for the
    canopen backend talking to the CiA 402 drive emulator (homing on its switch)."""
    path = write_station(tmp_path, fence=backend)
    path.write_text(path.read_text().replace("friction = 0.1\n",
                                             f"friction = 0.1\nhome_deg = {HOME_DEG}\n"))
    sf = load_station(path)
    dev = await open_devices(sf, time_scale=20.0)
    try:
        assert dev.sim is not None
        fence = dev.fence
        await fence.enable(timeout=5.0)
        await fence.home(timeout=10.0)
        assert await fence.position_deg(timeout=2.0) == pytest.approx(
            dev.sim.fence_angle_deg(), abs=0.1)
        for target in (-20.0, 35.0):
            await fence.move_to(target, 60.0, timeout=10.0)
            assert dev.sim.fence_angle_deg() == pytest.approx(target, abs=0.1)
            assert await fence.position_deg(timeout=2.0) == pytest.approx(target, abs=0.1)
        await fence.home(timeout=10.0)
        await fence.move_to(sf.fence.home_deg, 60.0, timeout=10.0)
        assert dev.sim.fence_angle_deg() == pytest.approx(HOME_DEG, abs=0.1)
    finally:
        await dev.aclose()


def test_twin_station_from_the_station_file(tmp_path: Path) -> None:
    """The twin's parameters come from [belt], [fence] and [twin] of the station file
    (the pivot's x from pivot_along_mm, measured from the left stop)."""
    from celld.devices import twin_station_for

    path = write_station(tmp_path, extra="""
        [twin]
        tilt_deg = 30.0
        supports = 40
        part_thickness_mm = 4.0
    """)
    path.write_text(path.read_text().replace("friction = 0.1\n",
                                             "friction = 0.1\npivot_along_mm = 25.0\n"))
    sf = load_station(path)
    ts = twin_station_for(sf)
    assert (ts.tilt_deg, ts.supports, ts.part_thickness_mm) == (30.0, 40, 4.0)
    assert ts.belt_speed_mm_s == sf.belt.speed_mm_s and ts.fence_friction == sf.fence.friction
    assert ts.fence_length_mm == 200.0 and ts.pivot_mm == (0.0, 0.0) and ts.left_mm == -25.0
    assert ts.belt_friction == 0.3  # [twin] default


async def test_twin_world_behind_the_protocol_backends(tmp_path: Path) -> None:
    """[sim] world = "twin": the devices drive the MuJoCo twin through the CiA 402 drive
    emulator and the curtain emulator; homing and a move reach the twin's fence."""
    pytest.importorskip("mujoco")
    from drivers.twin.plant import TwinPlant

    path = write_station(tmp_path, fence="canopen", curtain="serial")
    path.write_text(path.read_text().replace("[sim]\n", '[sim]\nworld = "twin"\n'))
    sf = load_station(path)
    dev = await open_devices(sf, time_scale=10.0)
    try:
        assert isinstance(dev.sim, TwinPlant) and dev.drive_emulator is not None
        await dev.fence.enable(timeout=5.0)
        await dev.fence.home(timeout=10.0)
        await dev.fence.move_to(-15.0, 60.0, timeout=10.0)
        assert dev.sim.fence_angle_deg() == pytest.approx(-15.0, abs=0.2)
        reading = await dev.curtain.read(timeout=5.0)
        assert reading.beams == sf.sensor.beams
    finally:
        await dev.aclose()


async def test_canopen_home_alone_reaches_home_deg(tmp_path: Path) -> None:
    """home() by itself leaves the canopen-driven fence at [fence].home_deg, as the sim
    backend's does."""
    path = write_station(tmp_path, fence="canopen")
    path.write_text(path.read_text().replace("friction = 0.1\n",
                                             f"friction = 0.1\nhome_deg = {HOME_DEG}\n"))
    dev = await open_devices(load_station(path), time_scale=20.0)
    try:
        assert dev.sim is not None
        await dev.fence.enable(timeout=5.0)
        await dev.fence.home(timeout=10.0)
        assert dev.sim.fence_angle_deg() == pytest.approx(HOME_DEG, abs=0.1)
        assert await dev.fence.position_deg(timeout=2.0) == pytest.approx(HOME_DEG, abs=0.1)
    finally:
        await dev.aclose()
