"""Benchmark of station design (issue 11, item 5): the designed station for the packaged
library, its parts/min in the twin, its success rate per part type, and the search's cost.

Run: ``.venv/bin/python benchmarks/bench_design.py [--quick] [--out DIR]``. Runs
``celld design station configs/parts/*.toml --station configs/station.toml`` (the
default design space of :mod:`planning.orienting.design`; twin screens of
``--screen-trials`` per part type, confirmation of ``--trials`` per part type) and
prints the report, the target (6 parts/min, 95 % twin success per part type) and the
wall time of the search and of the twin. ``--quick``: a smaller grid, fewer trials.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from celld.config import load_part, load_station
from celld.design import design_station, design_text, write_design
from celld.devices import twin_station_for
from planning.orienting.design import DesignSpace

ROOT = Path(__file__).resolve().parents[1]
TARGET_PPM = 6.0
MIN_SUCCESS = 0.95


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="/tmp/celld-bench-design", metavar="DIR")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--screen-trials", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    sf = load_station(ROOT / "configs" / "station.toml", with_parts=False)
    files = [load_part(p) for p in sorted((ROOT / "configs" / "parts").glob("*.toml"))]
    space = DesignSpace(belt_friction=twin_station_for(sf).belt_friction)
    trials, screen = args.trials, args.screen_trials
    if args.quick:
        space = replace(space, belt_speeds_mm_s=(20.0, 80.0, 120.0), push_per_belt=(1.5,),
                        lengths_mm=(250.0,))
        trials, screen = 4, 2
    t0 = time.perf_counter()
    search_s: float | None = None

    def progress(msg: str) -> None:
        nonlocal search_s
        if msg.startswith("twin") and search_s is None:
            search_s = time.perf_counter() - t0
        print(f"  [{time.perf_counter() - t0:6.1f} s] {msg}", flush=True)

    d = design_station(sf, files, space, screen_trials=screen, trials=trials, seed=args.seed,
                       min_success=MIN_SUCCESS, progress=progress)
    total = time.perf_counter() - t0
    doc = write_design(d, sf, files, Path(args.out), target_parts_per_min=TARGET_PPM)
    print(design_text(doc))
    search = total if search_s is None else search_s
    runs = len(d.screened) + (d.confirmation is not None)
    print(f"\nsearch: {space.size} candidates x {len(files)} part types in {search:.0f} s wall; "
          f"twin: {runs} run(s) in {total - search:.0f} s; total {total:.0f} s")
    conf = d.confirmation
    if conf is None:
        print("target: NOT MET (no confirmed design)")
        return
    ppm = conf.parts_per_min or 0.0
    ok = conf.passed and ppm >= TARGET_PPM
    rates = ", ".join(f"{n} {q.rate:.0%}" for n, q in conf.results)
    print(f"target {TARGET_PPM:g} parts/min at >= {MIN_SUCCESS:.0%} per part type: "
          f"{'MET' if ok else 'NOT MET'} ({ppm:.2f} parts/min; {rates})")


if __name__ == "__main__":
    main()
