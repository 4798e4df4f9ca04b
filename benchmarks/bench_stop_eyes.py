"""Benchmark the stop photo-eyes: when they fire against when the part touches the stop.

On the packaged default station (``configs/station.toml``: belt 20 mm/s, fence 250 mm,
tilt 6 deg/s), for every packaged part type, its first ``--states`` stable states and
both stops, tilted as the daemon tilts them (:func:`planning.mechanics.timing.choose_tilt`
over the moving-fence tilt limit), with the default eye range (``[sim]
stop_sensor_range_mm``):

1. **Twin**: the first MuJoCo contact between the part's hull and the stop (ground
   truth) against the first tick the eye sees the part
   (:func:`drivers.twin.experiments.eyes.measure_eye_latency`; resolution 20 ms).
2. **Kinematic simulator**: its contact law's ``at_stop`` event against the eye's first
   tick (manual clock, resolution ``step_s``).
3. **Protocol latency**: on the full stack (CiA 402 emulator on a virtual CAN bus, the
   ``canopen`` backend, the kinematic world stepping on its own thread at 20x), the wall
   time from the first sample in which the simulated eye sees the part to the return
   of ``FenceAxis.wait_stop`` (TPDO, notifier thread, event loop), over ``--waits``
   tilts; and the same for the ``sim`` backend (its poll interval).

Run: ``.venv/bin/python benchmarks/bench_stop_eyes.py [--states 2] [--waits 10]``.
Prints Markdown tables for the README.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import time
import uuid
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from celld.config import load_station  # noqa: E402
from celld.devices import twin_station_for  # noqa: E402
from drivers import primitives  # noqa: E402
from drivers.cia402.emulator import Cia402Emulator, Cia402EmulatorConfig  # noqa: E402
from drivers.cia402.fence import CanopenFenceAxis, CanopenFenceConfig  # noqa: E402
from drivers.eyes import StopEyes  # noqa: E402
from drivers.fence import FenceAxis, StopSensors  # noqa: E402
from drivers.sim import ScaledClock, StationSimulator  # noqa: E402
from drivers.sim.clock import ManualClock  # noqa: E402
from drivers.simdev import SimFenceAxis, SimFenceConfig  # noqa: E402
from drivers.stepper import start_stepper  # noqa: E402
from drivers.world import Stop, stop_eye_sees  # noqa: E402
from planning.mechanics import push as mechanics  # noqa: E402
from planning.mechanics.limits import max_tilt_moving_deg  # noqa: E402
from planning.mechanics.station import StationGeometry  # noqa: E402
from planning.mechanics.timing import Tilt, choose_tilt, safe_tilt_deg  # noqa: E402
from planning.part import Part  # noqa: E402

STATION = ROOT / "configs" / "station.toml"
SIDES: tuple[tuple[Stop, int], ...] = (("right", -1), ("left", 1))


def daemon_tilt(part: Part, theta_deg: float, side: Stop, direction: int,
                geo: StationGeometry) -> Tilt | None:
    def limit(speed_dps: float) -> float:
        g = replace(geo, fence=replace(geo.fence, tilt_speed_dps=speed_dps))
        return safe_tilt_deg([max_tilt_moving_deg(part, theta_deg, side, g)])

    return choose_tilt(limit, geo, direction=direction)


def cases(sf, states: int):  # type: ignore[no-untyped-def]
    geo = sf.geometry
    for pf in sf.station.parts:
        part = pf.part
        pa = mechanics.push_align(part)
        for k in range(min(states, len(pa.theta_deg))):
            edge = part.hull_edges[int(pa.stable_hull_edge[k])]
            theta = float(pa.theta_deg[k])
            for side, direction in SIDES:
                tilt = daemon_tilt(part, theta, side, direction, geo)
                if tilt is not None:
                    yield part, (int(edge[0]), int(edge[1])), side, tilt


def kinematic_latency(sf, part: Part, edge: tuple[int, int], side: Stop,  # type: ignore[no-untyped-def]
                      tilt: Tilt, range_mm: float) -> tuple[float | None, float | None, float]:
    sim = StationSimulator(sf.geometry, sf.sim, curtain=sf.sensor, clock=ManualClock(),
                           supply=None)
    sim.place_on_fence(part, edge, s_mm=0.0)
    primitives.catch(sim)
    sim.clear_events()
    t0 = sim.time_s
    sim.command_fence(tilt.tilt_deg, tilt.tilt_speed_dps)
    touch = seen = None
    while sim.time_s - t0 < 60.0 and (touch is None or seen is None):
        sim.tick()
        if touch is None and any(e.kind == "at_stop" for e in sim.events("at_stop")):
            touch = sim.events("at_stop")[0].time_s - t0
        if seen is None and stop_eye_sees(sim, side, range_mm):
            seen = sim.time_s - t0
    return touch, seen, sim.tick_s


class _StampedEyes(StopEyes):
    """StopEyes that remember (wall clock) when each eye first saw the part."""

    def __init__(self, *args, **kw) -> None:  # type: ignore[no-untyped-def]
        super().__init__(*args, **kw)
        self.first_seen: dict[str, float] = {}

    def sees(self, side: Stop) -> bool:
        seen = super().sees(side)
        if seen and side not in self.first_seen:
            self.first_seen[side] = time.monotonic()
        return seen


async def protocol_latency(sf, backend: str, waits: int,  # type: ignore[no-untyped-def]
                           scale: float) -> tuple[list[float], list[float]]:
    from planning.part import make_part

    tri = make_part("tri", [[0, 0], [50, 0], [0, 30]])
    sensors = StopSensors()
    out: list[float] = []
    station: list[float] = []
    for i in range(waits):
        sim = StationSimulator(sf.geometry, sf.sim, curtain=sf.sensor,
                               clock=ScaledClock(scale), supply=None)
        stop = start_stepper(sim, tick_wall_s=sf.sim.tick_wall_s)
        eyes = _StampedEyes(sim, sensors, range_mm=sf.sim.stop_sensor_range_mm)
        common = dict(name="bench", min_deg=-90.0, max_deg=90.0, max_velocity_dps=200.0,
                      home_velocity_dps=100.0, default_timeout_s=5.0, stop_sensors=sensors)
        emulator = None
        axis: FenceAxis
        if backend == "canopen":
            channel = f"bench-eyes-{uuid.uuid4().hex[:8]}"
            emulator = Cia402Emulator(Cia402EmulatorConfig(channel=channel, node_id=1), eyes)
            axis = CanopenFenceAxis(CanopenFenceConfig(channel=channel, node_id=1,
                                                       homing_method=35, **common))
            emulator.start()
        else:
            axis = SimFenceAxis(SimFenceConfig(**common), eyes)
        side: Stop = "right" if i % 2 == 0 else "left"
        try:
            async with axis:
                await axis.enable()
                await axis.home()
                sim.place_on_fence(tri, (0, 1), s_mm=0.0)
                await axis.move_to(-40.0 if side == "right" else 40.0, 60.0, timeout=5.0)
                await axis.wait_stop(side, timeout=30.0)
                back_s = sim.clock.now()
                out.append(time.monotonic() - eyes.first_seen[side])
                for _ in range(200):  # the eye may fire before the contact law's clamp
                    if sim.events("at_stop"):
                        break
                    await asyncio.sleep(0.005)
                station.append(back_s - sim.events("at_stop")[0].time_s)
        finally:
            if emulator is not None:
                emulator.close()
            stop()
    return out, station


def _ms(x: float | None) -> str:
    return "-" if x is None else f"{1000 * x:+.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=2, help="stable states per part type")
    ap.add_argument("--waits", type=int, default=10, help="protocol-latency waits per backend")
    args = ap.parse_args()
    sf = load_station(STATION)
    assert sf.sim is not None
    range_mm = sf.sim.stop_sensor_range_mm
    from drivers.twin.experiments.eyes import measure_eye_latency

    twin = twin_station_for(sf)
    print(f"Eye range {range_mm} mm; latency = eye fires - part touches the stop "
          "(negative: before).\n")
    print("| part | edge | stop | tilt | twin touch s | twin latency ms | kinematic touch s "
          "| kinematic latency ms |")
    print("|---|---|---|---|---|---|---|---|")
    twin_lat: list[float] = []
    kin_lat: list[float] = []
    for part, edge, side, tilt in cases(sf, args.states):
        r = measure_eye_latency(part, edge, side, twin, tilt_deg=abs(tilt.tilt_deg),
                                tilt_speed_dps=tilt.tilt_speed_dps, range_mm=range_mm)
        k_touch, k_seen, _ = kinematic_latency(sf, part, edge, side, tilt, range_mm)
        k_lat = None if k_touch is None or k_seen is None else k_seen - k_touch
        if r.latency_s is not None:
            twin_lat.append(r.latency_s)
        if k_lat is not None:
            kin_lat.append(k_lat)
        touch = "-" if r.touch_s is None else f"{r.touch_s:.2f}"
        ktouch = "-" if k_touch is None else f"{k_touch:.2f}"
        print(f"| {part.name} | {edge} | {side} | {abs(tilt.tilt_deg):.1f} deg @ "
              f"{tilt.tilt_speed_dps:g} deg/s | {touch} | {_ms(r.latency_s)} | {ktouch} "
              f"| {_ms(k_lat)} |", flush=True)
    for name, lat in (("twin", twin_lat), ("kinematic", kin_lat)):
        if lat:
            print(f"\n{name}: {len(lat)} slides, latency min {_ms(min(lat))} ms, median "
                  f"{_ms(statistics.median(lat))} ms, max {_ms(max(lat))} ms")
    print("\nFull stack at 20x (world stepped every tick_wall_s = "
          f"{sf.sim.tick_wall_s} s wall = {20 * sf.sim.tick_wall_s:.2f} s station time):\n")
    print("| backend | waits | sample to wait_stop return, wall ms (median / max) | "
          "wait_stop return - at_stop, station ms (median / min / max) |")
    print("|---|---|---|---|")
    for backend in ("canopen", "sim"):
        lat, st = asyncio.run(protocol_latency(sf, backend, args.waits, 20.0))
        print(f"| {backend} | {len(lat)} | {1000 * statistics.median(lat):.1f} / "
              f"{1000 * max(lat):.1f} | {_ms(statistics.median(st))} / {_ms(min(st))} / "
              f"{_ms(max(st))} |", flush=True)


if __name__ == "__main__":
    main()
