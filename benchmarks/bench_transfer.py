"""Transfer planners benchmark: planning time of pose plans (ch. 2) and 1JOC plans (ch. 3).

Run: ``.venv/bin/python benchmarks/bench_transfer.py [--quick]`` (about a minute; ``--quick``
a few seconds). Prints markdown tables for the README. Numbers depend on the machine.

Measured, per part, over a fixed set of seeded random problems, as process CPU time (the
machines are shared; the planners are single-threaded):

- pose plans: wall time of :func:`planning.transfer.pose.planner.plan_pose` for
  ``objective="distance"`` (OSQP, with the HiGHS / two-push cross-check of the winning program) and
  ``objective="time"`` (milp, cross-checked by the two-push algorithm), median and max;
  pushes per plan; how often OSQP needed the certified crossover; the largest solver gap;
- 1JOC plans: wall time of :func:`planning.transfer.onejoc.planner.plan_onejoc` from random
  start to random goal configurations (every stable-edge pair), median and max, stages
  and execution time.

The thesis: pose plans 1-12 s on a SPARCstation IPX with LINDO; 1JOC plans 0.85-1.62 s on a
SPARCstation 20 with GINO (one and two stages).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from planning.errors import NoPlanExists
from planning.part import Part, make_part
from planning.transfer.onejoc.model import OneJocStation, joc_edges
from planning.transfer.onejoc.planner import plan_onejoc
from planning.transfer.pose.planner import plan_pose
from planning.transfer.pose.pushes import part_class, stable_push_edges


def _parts() -> list[Part]:
    rng = np.random.default_rng(7)
    out = [
        make_part("triangle", [[0, 0], [50, 0], [0, 30]]),
        make_part("rectangle", [[0, 0], [40, 0], [40, 20], [0, 20]]),
        make_part("pentagon", [[0, 0], [40, 0], [52, 25], [20, 45], [-12, 25]]),
        make_part("bracket", [[0, 0], [60, 0], [60, 12], [14, 12], [14, 35], [0, 35]]),
        make_part("uni-stable", [[13.8, 16.1], [0.7, 19.3], [-12.0, 7.7], [-5.6, -6.0],
                                 [3.6, -3.8]], com=[-8.4, 0.1]),
        make_part("biplus", [[0, 0], [40, 0], [44, 6], [20, 14], [-4, 6]], com=[5, 3]),
    ]
    for n in (8, 12, 20):
        ang = np.sort(rng.uniform(0, 2 * math.pi, n))
        rad = rng.uniform(15, 40, n)
        out.append(make_part(f"random {n}-gon", np.c_[rad * np.cos(ang), rad * np.sin(ang)]))
    return out


def _ms(values: list[float]) -> str:
    return f"{statistics.median(values):.0f} / {max(values):.0f}"


def bench_pose(parts: list[Part], problems: int) -> None:
    rng = np.random.default_rng(1)
    print("### Pose plans (thesis ch. 2)\n")
    print("| part | class | stable edges | distance: CPU ms (median / max) "
          "| time: CPU ms (median / max) "
          "| pushes (median) | OSQP crossover | max solver gap |")
    print("|---|---|---|---|---|---|---|---|")
    for part in parts:
        t_d: list[float] = []
        t_t: list[float] = []
        pushes: list[int] = []
        crossover = 0
        gap = 0.0
        for _ in range(problems):
            s = (0.0, 0.0, float(rng.uniform(0, 360)))
            g = (float(rng.uniform(-300, 300)), float(rng.uniform(-300, 300)),
                 float(rng.uniform(0, 360)))
            t0 = time.process_time()
            pd = plan_pose(part, s, g, objective="distance")
            t_d.append((time.process_time() - t0) * 1e3)
            t0 = time.process_time()
            pt = plan_pose(part, s, g, objective="time")
            t_t.append((time.process_time() - t0) * 1e3)
            pushes.append(len(pd.pushes))
            crossover += pd.solver == "osqp+crossover"
            gap = max(gap, pd.solver_gap or 0.0, pt.solver_gap or 0.0)
        print(f"| {part.name} | {part_class(part).value} | {len(stable_push_edges(part))} | "
              f"{_ms(t_d)} | {_ms(t_t)} | {statistics.median(pushes):.0f} | "
              f"{crossover}/{problems} | {gap:.1e} |")
    print()


def bench_onejoc(parts: list[Part], per_pair: int) -> None:
    station = OneJocStation(belt_speed_mm_s=20.0, fence_length_mm=400.0, push_speed_dps=30.0,
                            drop_speed_dps=60.0, friction=0.5, min_stable_radius_mm=40.0)
    rng = np.random.default_rng(2)
    print("### 1JOC plans (thesis ch. 3)\n")
    print("Station: belt 20 mm/s, fence 400 mm, 30 deg/s stable pushes, 60 deg/s drops, "
          "friction 0.5, minimum stable radius 40 mm.\n")
    print("| part | stable edges | plans | no plan | CPU ms (median / max) | stages (max) "
          "| execution s (median) |")
    print("|---|---|---|---|---|---|---|")
    for part in parts:
        edges = joc_edges(part, station)
        times: list[float] = []
        stages: list[int] = []
        exec_s: list[float] = []
        none = 0
        for es in edges:
            for eg in edges:
                for _ in range(per_pair):
                    r_s = float(rng.uniform(max(60.0, es.r_min_mm + 1), es.r_max_mm))
                    r_g = float(rng.uniform(max(60.0, eg.r_min_mm + 1), eg.r_max_mm))
                    t0 = time.process_time()
                    try:
                        plan = plan_onejoc(part, station, (es.edge, r_s), (eg.edge, r_g))
                    except NoPlanExists:
                        none += 1
                        continue
                    finally:
                        times.append((time.process_time() - t0) * 1e3)
                    stages.append(plan.stages)
                    exec_s.append(plan.time_s)
        if not stages:
            stages, exec_s = [0], [math.nan]
        print(f"| {part.name} | {len(edges)} | {len(times) - none} | {none} | {_ms(times)} | "
              f"{max(stages)} | {statistics.median(exec_s):.1f} |")
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer problems")
    args = ap.parse_args()
    parts = _parts()
    if args.quick:
        parts = parts[:3]
    bench_pose(parts, 3 if args.quick else 10)
    bench_onejoc(parts[:6] if not args.quick else parts, 1)


if __name__ == "__main__":
    main()
