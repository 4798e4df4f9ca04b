"""Benchmark the station simulator (not a test: these machines are shared and noisy).

1. Steps per second of the bare simulator on a manual clock: a catch-heavy load (parts
   arriving, drifting and turning on the fence), the same with every imperfection on,
   and per state (a part resting, a part drifting, no part).
2. One full station cycle in scaled time (20x by default), the world stepped on its own
   thread (drivers.stepper) and driven from an asyncio loop: a part
   arrives, is caught, tilted to the right stop, pushed by a stable push, released,
   caught again, tilted and ejected, driven through the plant interface only. Reports
   the wall time, the simulated time and the CPU used (must be well under one core).

Run: ``.venv/bin/python benchmarks/bench_sim.py [--scale 20] [--cycles 3]``
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import resource
import time

from drivers.sim import (
    Imperfections,
    ManualClock,
    ScaledClock,
    SimParams,
    StationSimulator,
)
from drivers.stepper import start_stepper
from planning.mechanics.station import StationGeometry
from planning.part import make_part

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]])
BRACKET = make_part("bracket", [[0, 0], [60, 0], [60, 12], [14, 12], [14, 35], [0, 35]])


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def steps_per_second(imperfections: Imperfections, *, sim_seconds: float = 400.0) -> dict[
        str, float]:
    """Parts arrive, drift, get caught and are removed once resting: a catch-heavy load."""
    sim = StationSimulator(StationGeometry(), SimParams(supply_interval_s=0.0,
                                                      imperfections=imperfections),
                           clock=ManualClock(), supply=BRACKET)
    catches = 0
    t0 = time.perf_counter()
    while sim.time_s < sim_seconds:
        sim.advance(0.5)
        st = sim.part_state()
        if st is not None and st.mode == "resting":
            catches += 1
            sim.remove_part()
    wall = time.perf_counter() - t0
    return {"steps": sim.steps, "wall_s": wall, "steps_per_s": sim.steps / wall,
            "catches": catches, "realtime_factor": sim.time_s / wall}


def steps_per_second_by_mode(n: int = 20_000) -> dict[str, float]:
    """Steps/s with one part resting on the fence, and with one drifting far upstream."""
    out: dict[str, float] = {}
    for mode in ("resting", "drifting", "empty"):
        sim = StationSimulator(clock=ManualClock())
        if mode == "resting":
            sim.place_on_fence(BRACKET, (0, 1))
        elif mode == "drifting":
            sim.feed(BRACKET, theta_deg=10.0, x_mm=0.0, y_mm=1e6)
        t0 = time.perf_counter()
        sim.advance(n * sim.params.step_s)
        out[mode] = sim.steps / (time.perf_counter() - t0)
    return out


async def _wait(sim: StationSimulator, pred: object, clock: ScaledClock, timeout_s: float,
                what: str) -> None:
    assert callable(pred)
    end = clock.now() + timeout_s
    while not pred():
        if clock.now() > end:
            raise TimeoutError(what)
        await clock.sleep(0.05)


async def _move(sim: StationSimulator, clock: ScaledClock, deg: float, dps: float) -> None:
    sim.command_fence(deg, dps)
    await _wait(sim, lambda: not sim.fence_moving(), clock, 60.0, f"fence to {deg}")


async def one_cycle(sim: StationSimulator, clock: ScaledClock) -> None:
    """Arrival, catch, tilt, stable push 60 deg, drop, catch, tilt, eject."""
    f = sim.station.fence

    def resting() -> bool:
        st = sim.part_state()
        return st is not None and st.mode == "resting"

    def at_right() -> bool:
        st = sim.part_state()
        return st is not None and st.mode == "resting" and st.stop == "right"

    n_exits = len(sim.exits())
    await _wait(sim, resting, clock, 120.0, "first catch")
    await _move(sim, clock, -45.0, f.tilt_speed_dps)
    await _wait(sim, at_right, clock, 60.0, "tilt")
    await _move(sim, clock, 60.0, f.push_speed_dps)
    await _move(sim, clock, 0.0, f.drop_speed_dps)
    await _wait(sim, resting, clock, 120.0, "second catch")
    await _move(sim, clock, -45.0, f.tilt_speed_dps)
    await _wait(sim, at_right, clock, 60.0, "final tilt")
    sim.command_fence(-90.0, f.drop_speed_dps)
    await _wait(sim, lambda: len(sim.exits()) > n_exits, clock, 60.0, "eject")
    await _move(sim, clock, 0.0, f.drop_speed_dps)


async def scaled_cycles(scale: float, cycles: int) -> dict[str, float]:
    clock = ScaledClock(scale)
    sim = StationSimulator(StationGeometry(), SimParams(supply_interval_s=1.0),
                           clock=clock, supply=TRIANGLE)
    stop = start_stepper(sim, tick_wall_s=sim.params.tick_wall_s)
    cpu0, wall0, sim0 = _cpu_s(), time.perf_counter(), clock.now()
    try:
        for _ in range(cycles):
            await one_cycle(sim, clock)
    finally:
        stop()
    wall = time.perf_counter() - wall0
    cpu = _cpu_s() - cpu0
    simulated = clock.now() - sim0
    return {"scale": scale, "cycles": cycles, "wall_s": wall, "simulated_s": simulated,
            "cycle_simulated_s": simulated / cycles, "cpu_s": cpu,
            "cpu_fraction_of_one_core": cpu / wall, "exits": len(sim.exits())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=20.0)
    ap.add_argument("--cycles", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    perfect = steps_per_second(Imperfections())
    noisy = steps_per_second(Imperfections(fence_angle_error_deg=0.3, belt_ripple=0.02,
                                           curtain_flicker_rate=0.01, turn_away_rate=0.1,
                                           short_catch_rate=0.05))
    by_mode = steps_per_second_by_mode()
    cyc = asyncio.run(scaled_cycles(args.scale, args.cycles))
    out = {"steps_perfect": perfect, "steps_imperfect": noisy, "steps_by_mode": by_mode,
           "cycle": cyc}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print("station simulator (drivers.sim), step 5 ms simulated")
    for name, r in (("perfect", perfect), ("imperfections on", noisy)):
        print(f"  steps/s ({name}): {r['steps_per_s']:,.0f}  ({r['catches']} catches, "
              f"{r['realtime_factor']:,.0f}x real time)")
    print("  steps/s by state: " + ", ".join(f"{k} {v:,.0f}" for k, v in by_mode.items()))
    print(f"  full cycle at {cyc['scale']:g}x: {cyc['cycle_simulated_s']:.1f} s simulated, "
          f"{cyc['wall_s'] / cyc['cycles']:.2f} s wall per cycle; CPU "
          f"{100 * cyc['cpu_fraction_of_one_core']:.1f} % of one core")
    if not math.isfinite(cyc["cpu_fraction_of_one_core"]):
        raise SystemExit(1)


if __name__ == "__main__":
    main()
