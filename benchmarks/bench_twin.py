"""Benchmark of the MuJoCo twin (issue 7): wall time per catch and per plan, trials/min.

Run: ``.venv/bin/python benchmarks/bench_twin.py [--quick]``. Reports wall and CPU time
(this machine is shared: CPU time is the steadier number), the simulated-to-wall time
ratio, and trials per minute on one core and on two cores (two worker processes).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time

import numpy as np

from drivers import primitives
from drivers.twin.experiments.trials import run_plan_trials
from drivers.twin.plant import TwinPlant
from drivers.twin.station import TwinStation
from drivers.twin.world import TwinWorld
from planning.mechanics.station import Belt, Fence
from planning.orienting.planner import plan_orienting
from planning.orienting.sensor import Curtain
from planning.part import make_part

PARTS = {
    "triangle": make_part("triangle", [[0, 0], [50, 0], [0, 30]], goal_edge=(0, 1)),
    "bracket": make_part("bracket", [[0, 0], [60, 0], [60, 12], [14, 12], [14, 35], [0, 35]],
                         goal_edge=(0, 1)),
    "trapezoid": make_part("trapezoid", [[0, 0], [56, 0], [42, 22], [14, 22]],
                           goal_edge=(0, 1)),
}
CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)
STATION = TwinStation(belt=Belt(width_mm=300.0),
                      fence=Fence(length_mm=250.0, drop_speed_dps=150.0))


def bench_catches(name: str, n: int) -> dict[str, float]:
    part = PARTS[name]
    world = TwinWorld(part, STATION)
    rng = np.random.default_rng(0)
    walls, cpus, sims = [], [], []
    for th in rng.uniform(0, 360, n):
        world.reset()
        world.drop_part(float(th), 0.0)
        plant = TwinPlant(STATION, None, world=world)
        w0, c0 = time.perf_counter(), time.process_time()
        c = primitives.catch(plant)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
        sims.append(world.time_s)
        del c
    return {"wall_ms": 1e3 * statistics.median(walls), "cpu_ms": 1e3 * statistics.median(cpus),
            "sim_s": statistics.median(sims),
            "realtime_x": sum(sims) / sum(cpus)}


def _trials(args: tuple[str, int, int]) -> tuple[int, int, float, float, float]:
    name, n, seed = args
    part = PARTS[name]
    plan = plan_orienting(part, CURTAIN, goal="edge")
    world = TwinWorld(part, STATION, seed=seed)
    w0, c0 = time.perf_counter(), time.process_time()
    s = run_plan_trials(part, plan, world, CURTAIN, trials=n, seed=seed)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    sim = sum(r.sim_s for r in s.results)
    return s.successes, n, wall, cpu, sim


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer samples")
    a = ap.parse_args()
    n_catch = 10 if a.quick else 40
    n_trials = 3 if a.quick else 10
    print(f"MuJoCo twin benchmark ({'quick' if a.quick else 'full'}); station: belt "
          f"{STATION.belt_speed_mm_s:g} mm/s, 1 ms steps")
    print(f"{'part':<10} {'catch wall ms':>14} {'catch cpu ms':>13} {'catch sim s':>12} "
          f"{'sim/cpu':>8}")
    for name in PARTS:
        r = bench_catches(name, n_catch)
        print(f"{name:<10} {r['wall_ms']:14.1f} {r['cpu_ms']:13.1f} {r['sim_s']:12.2f} "
              f"{r['realtime_x']:8.1f}")
    print(f"\n{'part':<10} {'ok/trials':>10} {'s/trial wall':>13} {'s/trial cpu':>12} "
          f"{'trials/min (1 core, cpu)':>25}")
    for name in PARTS:
        ok, n, wall, cpu, sim = _trials((name, n_trials, 0))
        print(f"{name:<10} {f'{ok}/{n}':>10} {wall / n:13.2f} {cpu / n:12.2f} "
              f"{60.0 * n / cpu:25.1f}   ({sim / cpu:.1f}x real time)")
    w0 = time.perf_counter()
    with mp.get_context("spawn").Pool(2) as pool:
        res = pool.map(_trials, [("triangle", n_trials, 1), ("triangle", n_trials, 2)])
    wall = time.perf_counter() - w0
    total = sum(r[1] for r in res)
    print(f"\n2 worker processes, triangle: {total} trials in {wall:.1f} s wall = "
          f"{60.0 * total / wall:.1f} trials/min (includes start-up)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
