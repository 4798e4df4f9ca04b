"""1JOC transfer plans in the MuJoCo twin (issue 14): final edge and radius error.

Run: ``.venv/bin/python benchmarks/bench_transfer_twin.py [--quick]``.

* **Planned plans**: the triangle from edge [0, 1] at 90 mm to edge [2, 0] at 100 mm
  (jogs and an ordinary turn), planned on the twin's 1JOC station at each fence friction
  (0.15: the packaged fence; 0.3; 0.5) with a given minimum stable radius of 40 mm (the
  planner's own estimate is longer than the fence at these frictions) and run there with
  the one 1JOC executor.
* **Convergent turns** (the planner assumed a no-slip pivot, thesis §3.2.2): the turn the
  planner used to make for the flat part ``[[0,0],[60,0],[80,10],[20,10]]`` (edge [0, 1]
  at 59.94 mm, raise 74.15 deg, drop -84.60 deg, planned to land on [2, 3] at 69.93 mm)
  run alone in the twin at fence friction 0, 0.15, 0.3 and 1.0. The planner now refuses
  it (the pivot lies beyond the friction angle).

One trial each (the twin is deterministic without ``friction_spread``).
"""

from __future__ import annotations

import argparse
import time

from drivers.twin.experiments.onejoc import run_onejoc_trials
from drivers.twin.station import TwinStation
from planning.errors import NoPlanExists
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.part import make_part
from planning.transfer.onejoc.model import OneJocStation
from planning.transfer.onejoc.planner import plan_onejoc

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]])
FLAT = make_part("flat", [[0, 0], [60, 0], [80, 10], [20, 10]])
FLAT_TURN = {
    "format": "celld.1joc-plan/1", "part": "flat",
    "start": {"edge": [0, 1], "r_mm": 59.94191222932341},
    "goal": {"edge": [2, 3], "r_mm": 69.92986572637915},
    "steps": [{"kind": "turn", "raise_deg": 74.14501950534137,
               "drop_deg": -84.60293955299625, "edge_after": [2, 3],
               "r_after_mm": 69.92986572637915}],
}


def _station(friction: float, drop_dps: float) -> TwinStation:
    return TwinStation(belt=Belt(width_mm=400.0), fence=Fence(
        length_mm=250.0, pivot_mm=(-125.0, 0.0), pivot_along_mm=0.0, push_speed_dps=30.0,
        drop_speed_dps=drop_dps, friction=friction))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="the packaged friction only")
    args = ap.parse_args()
    print("planned plans: triangle [0, 1] r 90 -> [2, 0] r 100")
    for mu in (0.15,) if args.quick else (0.15, 0.3, 0.5):
        ts = _station(mu, 60.0)
        st = OneJocStation.from_geometry(StationGeometry(ts.belt, ts.fence),
                                         min_stable_radius_mm=40.0)
        try:
            plan = plan_onejoc(TRIANGLE, st, ((0, 1), 90.0), ((2, 0), 100.0), starts=2)
        except NoPlanExists as exc:
            print(f"  friction {mu}: no plan: {exc.reason}")
            continue
        w = time.perf_counter()
        t = run_onejoc_trials(ts, TRIANGLE, plan.to_json()).trials[0]
        print(f"  friction {mu}: {len(plan.steps)} steps, edge {t.edge}, radius error "
              f"{t.r_error_mm:+.2f} mm, failure {t.failure} [{time.perf_counter() - w:.0f} s]")
    print("convergent turn (the old plan, turn alone): flat [0, 1] r 59.94 -> [2, 3] r 69.93")
    for mu in (0.15,) if args.quick else (0.0, 0.15, 0.3, 1.0):
        w = time.perf_counter()
        t = run_onejoc_trials(_station(mu, 180.0), FLAT, FLAT_TURN).trials[0]
        print(f"  friction {mu}: edge {t.edge}, r {t.r_mm:.2f} mm, radius error "
              f"{t.r_error_mm:+.2f} mm, failure {t.failure} [{time.perf_counter() - w:.0f} s]")


if __name__ == "__main__":
    main()
