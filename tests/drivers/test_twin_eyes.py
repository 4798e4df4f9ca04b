"""The stop photo-eye in the MuJoCo twin fires when the part physically touches the stop.

Ground truth is MuJoCo's contact list (the part's hull against the stop's geom), not
the eye's own geometry; the tilt is the one the daemon chooses for that state on the
packaged default station (``planning.mechanics.timing.choose_tilt`` over the
moving-fence tilt limit). ``benchmarks/bench_stop_eyes.py`` measures every packaged
part type; this is one state, both stops.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

pytest.importorskip("mujoco")  # the optional twin dependency, not our code

from celld.config import load_station
from celld.devices import twin_station_for
from drivers.twin.experiments.eyes import measure_eye_latency
from planning.mechanics import push as mechanics
from planning.mechanics.limits import max_tilt_moving_deg
from planning.mechanics.timing import choose_tilt, safe_tilt_deg

pytestmark = [pytest.mark.twin, pytest.mark.timeout(120)]

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("side", ["right", "left"])
def test_the_eye_fires_within_a_few_ticks_of_the_physical_contact(side: str) -> None:
    """Triangle resting on its first stable edge, tilted as the daemon tilts it on the
    default station: the eye (default range) fires no earlier than 0.1 s before and no
    later than one tick after the first MuJoCo contact with the stop."""
    sf = load_station(ROOT / "configs" / "station.toml")
    assert sf.sim is not None
    geo = sf.geometry
    part = next(p.part for p in sf.station.parts if p.name == "triangle")
    pa = mechanics.push_align(part)
    edge = part.hull_edges[int(pa.stable_hull_edge[0])]
    theta = float(pa.theta_deg[0])

    def limit(speed_dps: float) -> float:
        g = replace(geo, fence=replace(geo.fence, tilt_speed_dps=speed_dps))
        return safe_tilt_deg([max_tilt_moving_deg(part, theta, side, g)])

    tilt = choose_tilt(limit, geo, direction=-1 if side == "right" else 1)
    assert tilt is not None
    r = measure_eye_latency(part, (int(edge[0]), int(edge[1])), side, twin_station_for(sf),
                            tilt_deg=abs(tilt.tilt_deg), tilt_speed_dps=tilt.tilt_speed_dps,
                            range_mm=sf.sim.stop_sensor_range_mm)
    assert r.touch_s is not None, "the part never touched the stop"
    assert r.seen_s is not None, "the eye never fired"
    assert r.touch_s > 1.0  # a real slide, not a part placed at the stop
    latency = r.latency_s
    assert latency is not None and -0.1 <= latency <= r.tick_s + 1e-9, r


async def test_the_twin_drives_the_drive_emulators_eyes_over_can() -> None:
    """The twin behind the CiA 402 emulator's StopEyes: the canopen backend's wait_stop
    returns once the twin's part is against the right stop (MuJoCo contact within a
    few ticks), and not while it is still sliding."""
    import asyncio
    import uuid

    from drivers.cia402.emulator import Cia402Emulator, Cia402EmulatorConfig
    from drivers.cia402.fence import CanopenFenceAxis, CanopenFenceConfig
    from drivers.errors import StopSignalMissed
    from drivers.eyes import StopEyes
    from drivers.fence import StopSensors
    from drivers.sim.clock import ScaledClock
    from drivers.stepper import start_stepper
    from drivers.twin.experiments.eyes import touches_stop
    from drivers.twin.plant import TwinPlant

    sf = load_station(ROOT / "configs" / "station.toml")
    assert sf.sim is not None
    part = next(p.part for p in sf.station.parts if p.name == "triangle")
    plant = TwinPlant(twin_station_for(sf), None, clock=ScaledClock(5.0))
    stop = start_stepper(plant, tick_wall_s=plant.tick_wall_s)
    sensors = StopSensors()
    eyes = StopEyes(plant, sensors, range_mm=sf.sim.stop_sensor_range_mm)
    channel = f"celld-twin-eyes-{uuid.uuid4().hex[:8]}"
    emulator = Cia402Emulator(Cia402EmulatorConfig(channel=channel, node_id=4), eyes)
    axis = CanopenFenceAxis(CanopenFenceConfig(
        name="twin-eyes", min_deg=-90.0, max_deg=90.0, max_velocity_dps=200.0,
        home_velocity_dps=100.0, default_timeout_s=5.0, channel=channel, node_id=4,
        homing_method=35, heartbeat_period_s=0.05, heartbeat_timeout_s=0.5,
        stop_sensors=sensors))
    emulator.start()
    try:
        async with axis:
            await axis.enable()
            await axis.home()
            pa = mechanics.push_align(part)
            edge = part.hull_edges[int(pa.stable_hull_edge[0])]
            plant.place_on_fence(part, (int(edge[0]), int(edge[1])), s_mm=60.0)
            await asyncio.sleep(0.3)  # let it settle on the fence
            with pytest.raises(StopSignalMissed):  # 30 mm and more from the stop
                await axis.wait_stop("right", timeout=0.2)
            await axis.move_to(-40.0, 60.0, timeout=5.0)
            await axis.wait_stop("right", timeout=20.0)
            gap = plant.stop_gap_mm("right")
            assert gap is not None and gap <= sf.sim.stop_sensor_range_mm
            # The eye may fire just before the contact (within its range: checked
            # above); the contact follows within a few twin ticks, which a loaded
            # machine can stretch to a second or more of wall time (a full suite beside
            # a soak failed at 0.5 s).
            for _ in range(300):
                if touches_stop(plant.world, "right"):
                    break
                await asyncio.sleep(0.01)
            assert touches_stop(plant.world, "right")
    finally:
        emulator.close()
        stop()
