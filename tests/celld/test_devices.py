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
