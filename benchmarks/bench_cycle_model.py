"""Benchmark the cycle model against the daemon on the packaged station, per part type.

One station per part type of the embedded default station (its geometry and plans,
imperfections off, no changeover), run by the daemon's :class:`StationRunner` on the
simulated devices at ``--scale`` (default 20x): the ``sim`` backends, or with
``--full-stack`` the CiA 402 drive emulator on the virtual CAN bus and the curtain
firmware emulator on a pty. For every arrival (the simulator's ground truth: orientation
and place across the belt) the cycle model (:mod:`planning.orienting.cycle`) predicts
that arrival's cycle, release to eject done; the table gives the measured and predicted
mean, the mean error per arrival, the model's expected / worst / physical bound and the
measured parts/min the station's status reports. The first part of each station (it
arrives while the stations start) and parts the simulator reports doing what the plan's
model does not (tipped or turned at a stop) are left out of the comparison.

The controller's timing the model is given: a curtain read is its scan interval times
the time scale, a fence move is seen done half a poll interval plus half a simulator
tick late (``sim`` fence backend).

Run: ``.venv/bin/python benchmarks/bench_cycle_model.py [--parts 4] [--scale 20]
[--full-stack]``. Prints a Markdown table for the README.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from celld.cache import PlanCache  # noqa: E402
from celld.config import StationInfo, load_station  # noqa: E402
from celld.cyclemodel import ArrivalLog, estimates_for, sim_controller_for  # noqa: E402
from celld.logs import configure_logging  # noqa: E402
from celld.station import StationRunner  # noqa: E402
from drivers.sim.params import Imperfections  # noqa: E402

DATA = ROOT / "celld" / "data"


def _station(name: str, k: int, full_stack: bool) -> Any:
    sf = load_station(DATA / "station.toml")
    assert sf.sim is not None
    return replace(
        sf,
        station=StationInfo(name=f"cm-{name}", parts=sf.station.parts, part=name,
                            autostart=True, changeover_every=0),
        fence_axis=replace(sf.fence_axis, backend="canopen" if full_stack else "sim",
                           channel=f"bench-cm-{os.getpid()}-{k}"),
        curtain_device=replace(sf.curtain_device, backend="serial" if full_stack else "sim"),
        sim=replace(sf.sim, seed=200 + k, imperfections=Imperfections()),
    )


async def _run(runner: StationRunner, parts: int) -> dict[str, Any]:
    events: list[dict[str, Any]] = []
    states: list[dict[str, Any]] = []

    class Sink:
        def state(self, station: str, doc: Any) -> None:
            states.append(dict(doc))

        def event(self, station: str, doc: Any) -> None:
            events.append(dict(doc))

        def sensor(self, station: str, doc: Any) -> None: ...
        def motion(self, station: str, fence_deg: float, t_s: float) -> None: ...
        def plan(self, station: str, ex: Any, node: Any) -> None: ...

    runner.telemetry.append(Sink())
    await runner.open()
    assert runner.devices is not None and runner.devices.sim is not None
    log = ArrivalLog(runner.devices.sim)
    runner.start_loop()
    while len(events) < parts + 1:
        await asyncio.sleep(0.1)
    status = runner.status()
    await runner.shutdown()
    seen = [d["t_s"] for d in states if d["event"] == "part_arrived"]
    return {"events": events, "log": log, "seen": seen, "status": status}


async def bench(parts: int, scale: float, full_stack: bool, tmp: Path) -> list[dict[str, Any]]:
    sf0 = load_station(DATA / "station.toml")
    names = list(sf0.station.part_names)
    runners = []
    for k, name in enumerate(names):
        r = StationRunner(_station(name, k, full_stack), PlanCache(tmp / "plans"),
                          state_dir=tmp / "state", cell="bench", time_scale=scale)
        await r.prepare_plans()
        runners.append(r)
    runs = await asyncio.gather(*(_run(r, parts) for r in runners))
    out = []
    for name, r, run in zip(names, runners, runs, strict=True):
        sf, log = r.sf, run["log"]
        ex = r.plan_for(name)
        assert ex is not None
        ctl = sim_controller_for(sf, time_scale=scale)
        measured, predicted, errors = [], [], []
        left_out = 0
        for ev, seen in zip(run["events"][1:parts + 1], run["seen"][1:parts + 1],
                            strict=False):
            if log.disturbed(ev["seq"]):
                left_out += 1
                continue
            if ev["result"] == "rejected":
                continue
            cycle, pred = log.cycles(sf, ex, ev, seen, ctl)
            measured.append(cycle)
            predicted.append(pred)
            errors.append(abs(pred / cycle - 1.0))
        est = estimates_for(sf, ex, controller=ctl)[name]
        tp = run["status"]["throughput"].get(name, {})
        out.append({"part": name, "n": len(measured),
                    "measured_s": statistics.mean(measured) if measured else float("nan"),
                    "predicted_s": statistics.mean(predicted) if predicted else float("nan"),
                    "error_pct": 100 * statistics.mean(errors) if errors else float("nan"),
                    "expected_s": est.expected.total_s, "worst_s": est.worst.total_s,
                    "bound_s": est.bound.total_s, "ppm": tp.get("parts_per_min"),
                    "left_out": left_out})
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", type=int, default=4)
    ap.add_argument("--scale", type=float, default=20.0)
    ap.add_argument("--full-stack", action="store_true")
    args = ap.parse_args()
    configure_logging("error")
    with tempfile.TemporaryDirectory() as tmp:
        rows = asyncio.run(bench(args.parts, args.scale, args.full_stack, Path(tmp)))
    dev = "canopen+serial" if args.full_stack else "sim"
    print(f"Cycle model vs daemon, packaged station, {dev} backends, {args.scale:g}x, "
          "imperfections off (s)")
    print()
    print("| part | arrivals | measured mean | predicted mean | mean error per arrival | "
          "model expected | model worst | physical bound | measured parts/min |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ppm = "-" if r["ppm"] is None else f"{r['ppm']:.2f}"
        left = f" (+{r['left_out']} left out)" if r["left_out"] else ""
        print(f"| {r['part']} | {r['n']}{left} | {r['measured_s']:.1f} | "
              f"{r['predicted_s']:.1f} | {r['error_pct']:.1f} % | {r['expected_s']:.1f} | "
              f"{r['worst_s']:.1f} | {r['bound_s']:.1f} | {ppm} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
