"""The daemon's station runner on the MuJoCo twin: a thesis-like part, end to end.

The station file says ``[sim] world = "twin"``; the runner (state machine, plan cache,
motions of ``planning.orienting.execution``) opens its devices through
``celld.devices.open_devices`` as the daemon does, so the twin is driven through the
simulated CiA 402 drive on the virtual CAN bus and the curtain firmware emulator on a
pty; ground truth (the edge each part rested on when it left) comes from the twin's
contact physics, the expected goal edge from the part file. One short case: contact
physics is slow (issue 7).
"""

from __future__ import annotations

import asyncio
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

from celld.cache import PlanCache
from celld.config import load_station
from celld.station import StationRunner
from drivers.twin.plant import TwinPlant
from tests.celld.conftest import SENSOR_AND_PLANNER
from tests.celld.scripted_station import Recorder

pytestmark = [pytest.mark.twin, pytest.mark.slow, pytest.mark.timeout(180)]

STATION = """
[station]
name = "twin1"
parts = ["rect.toml"]
part = "rect"
""" + SENSOR_AND_PLANNER + """algorithm = "andor"
goal = "edge"

[belt]
speed_mm_s = 20.0
width_mm = 300.0

[fence]
length_mm = 250.0
pivot_mm = [0.0, 0.0]
push_speed_dps = 30.0
tilt_speed_dps = 6.0
drop_speed_dps = 150.0

# Device deadlines looser than a real station's (2 s, 1 s): MuJoCo steps on a thread of
# this test process on two shared cores and can stall the emulators' threads for seconds.
[fence_axis]
backend = "canopen"
channel = "celld-twin-e2e"
timeout_s = 5.0

[curtain_device]
backend = "serial"
port = "emulated"
timeout_s = 5.0

[belt_device]
backend = "sim"

[sim]
world = "twin"
supply_interval_s = 1.0
spawn_distance_mm = 40.0
seed = 3

[twin]
tilt_deg = 45.0
belt_friction = 0.3
"""


async def test_daemon_orients_a_thesis_part_on_the_twin(tmp_path: Path) -> None:
    """Two 40 x 20 mm rectangles (the thesis's four-state example) arrive at random; the
    daemon orients both onto a long side (goal edge (0, 1), or (2, 3) by symmetry) and
    the twin's physics confirms the edge each left on.

    Tilts at the thesis's 6 deg/s: a rectangle standing on a short side that meets the
    stop mid-tilt tips at 45 deg (§4.3); the daemon tilts within 90 % of
    :func:`planning.mechanics.limits.max_tilt_moving_deg` (35 deg), so it does not."""
    (tmp_path / "rect.toml").write_text(textwrap.dedent("""
        [part]
        name = "rect"
        vertices = [[0, 0], [40, 0], [40, 20], [0, 20]]
        goal_edge = [0, 1]
    """))
    path = tmp_path / "station.toml"
    path.write_text(STATION)
    sf = load_station(path)
    rec = Recorder()
    runner = StationRunner(sf, PlanCache(tmp_path / "plans"), state_dir=tmp_path / "state",
                           cell="c1", time_scale=8.0, telemetry=[rec])
    await runner.prepare_plans()
    await runner.open()
    runner.start_loop()
    try:
        async with asyncio.timeout(150.0):
            while len(rec.events) < 2:
                await asyncio.sleep(0.05)
    finally:
        await runner.shutdown()
    done = rec.events[:2]
    plant = runner.devices.sim if runner.devices is not None else None
    assert isinstance(plant, TwinPlant)
    truth = [(round(e.time_s, 1), e.kind, e.edge) for e in plant.events()]
    assert all(e["result"] in ("oriented", "recovered") for e in done), (done, truth,
                                                                          plant.exits())
    long_sides = ([0, 1], [2, 3])
    assert all(e["final_edge"] in long_sides for e in done), done
    left = [x for x in plant.exits() if x.reason == "downstream"]
    assert len(left) >= 1
    assert all(x.last_edge in ((0, 1), (2, 3)) for x in left), left
