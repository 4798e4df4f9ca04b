"""Benchmark a station's throughput: parts/min, the cycle by phase, against its bound.

Runs one station through the daemon's runner, as ``celld run`` does: by default the
embedded default station (``celld/data/station.toml``: the full protocol stack, a
CiA 402 drive emulated on python-can's virtual bus and the curtain's firmware on a pty,
the kinematic simulator's imperfections on, part types changing every 10 parts) at 20x.
It reports

* parts/min (parts fed over the station time from the first wait for a part to the
  last part done) and the mean cycle per part type (the daemon's ``cycle_s``: from the
  part's arrival on the curtain to the next wait);
* where the station's time goes: the share of each phase of the state machine;
* rejects with their reasons, and mis-feeds: parts the daemon reported fed whose edge
  the simulator's ground truth (the edge the part last rested on when it left) does not
  confirm;
* the cycle model's expected cycle and physical bound for the same plans
  (:mod:`planning.orienting.cycle`, the same cycle span: arrival on the curtain to the
  next wait is the model's cycle without its arrival phase), weighted by the parts fed
  of each type, and the measured cycle over the bound.

Run: ``.venv/bin/python benchmarks/bench_throughput.py [--minutes 60] [--scale 20]
[--station FILE] [--no-stop-sensors] [--objective time] [--json]``. Prints a Markdown
table for the README. Station minutes, not wall: 60 station minutes at 20x take 3 wall
minutes, plus planning.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import statistics
import sys
import tempfile
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from celld.cache import PlanCache  # noqa: E402
from celld.config import load_station  # noqa: E402
from celld.cyclemodel import estimates_for  # noqa: E402
from celld.logs import configure_logging  # noqa: E402
from celld.station import StationRunner  # noqa: E402
from celld.telemetry import NullTelemetry  # noqa: E402

DATA = ROOT / "celld" / "data"


class Sink(NullTelemetry):
    """Keeps every state and event document."""

    def __init__(self) -> None:
        self.states: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []

    def state(self, station: str, doc: Any) -> None:
        self.states.append(dict(doc))

    def event(self, station: str, doc: Any) -> None:
        self.events.append(dict(doc))


def phase_seconds(states: list[dict[str, Any]]) -> Counter[str]:
    """Station seconds spent in each phase, from the state documents' times."""
    out: Counter[str] = Counter()
    for a, b in itertools.pairwise(states):
        out[a["phase"]] += b["t_s"] - a["t_s"]
    return out


def misfeeds(events: list[dict[str, Any]], exits: Any) -> int:
    """Parts reported fed whose ground-truth exit edge differs (paired in order, as the
    daemon handles one part at a time)."""
    gone = [e for e in exits if e.last_edge is not None or e.reason == "downstream"]
    bad = 0
    for ev, ex in zip(events, gone, strict=False):
        if ev["result"] in ("oriented", "recovered", "recognized") and (
                ex.part != ev["part"] or list(ex.last_edge or ()) != ev["final_edge"]):
            bad += 1
    return bad


async def run(station: Path, minutes: float, scale: float, *, stop_sensors: bool,
              objective: str | None) -> dict[str, Any]:
    sf = load_station(station)
    if not stop_sensors:
        sf = replace(sf, stop_sensors=None)
    if objective is not None:
        sf = replace(sf, planner=replace(sf.planner, objective=objective))
    with tempfile.TemporaryDirectory() as tmp:
        sink = Sink()
        runner = StationRunner(sf, PlanCache(Path(tmp) / "plans"), state_dir=Path(tmp),
                               cell="bench", time_scale=scale, telemetry=[sink])
        prepared = await runner.prepare_plans()
        await runner.open()
        runner.start_loop()
        await asyncio.sleep(minutes * 60.0 / scale)
        sim = runner.devices.sim if runner.devices is not None else None
        exits = list(sim.exits()) if sim is not None else []
        await runner.shutdown()
        plans = {name: runner.plan_for(name) for name in runner.library}
    events = [e for e in sink.events if e.get("reason") != "daemon stopping"]
    fed = [e for e in events if e["result"] != "rejected"]
    waiting = next(d["t_s"] for d in sink.states if d["phase"] == "waiting")
    done = [d["t_s"] for d in sink.states if d["event"] in ("ejected", "rejected", "lost")]
    span_min = (done[-1] - waiting) / 60.0 if done else float("nan")
    phases = phase_seconds([d for d in sink.states if d["t_s"] >= waiting])
    total = sum(phases.values())
    per_type: dict[str, Any] = {}
    weighted = {"expected": 0.0, "bound": 0.0}
    for name in sorted({e["part"] for e in fed}):
        cycles = [e["cycle_s"] for e in fed if e["part"] == name]
        ex = plans.get(name)
        est = estimates_for(sf, ex, controller=None)[name] if ex is not None else None
        row: dict[str, Any] = {"fed": len(cycles), "mean_cycle_s": statistics.mean(cycles)}
        if est is not None:
            # the daemon's cycle_s starts when the curtain sees the part: drop the model's
            # arrival phase
            row["model_expected_s"] = est.expected.total_s - est.expected.phases_s["arrival"]
            row["model_bound_s"] = est.bound.total_s - est.bound.phases_s["arrival"]
            weighted["expected"] += row["model_expected_s"] * len(cycles)
            weighted["bound"] += row["model_bound_s"] * len(cycles)
        per_type[name] = row
    mean_cycle = statistics.mean(e["cycle_s"] for e in fed) if fed else float("nan")
    n = len(fed)
    reasons = Counter((e["reason"] or "?").split(" (")[0][:70]
                      for e in events if e["result"] == "rejected")
    return {
        "station": str(station), "scale": scale, "minutes": minutes,
        "stop_sensors": sf.stop_sensors is not None, "eject": sf.station.eject,
        "objective": sf.planner.objective,
        "parts": len(events), "fed": n, "rejected": len(events) - n,
        "misfeeds": misfeeds(events, exits),
        "parts_per_min": n / span_min if done else float("nan"),
        "mean_cycle_s": mean_cycle,
        "model_expected_s": weighted["expected"] / n if n else float("nan"),
        "model_bound_s": weighted["bound"] / n if n else float("nan"),
        "over_bound": mean_cycle / (weighted["bound"] / n) if n else float("nan"),
        "phases_pct": {k: round(100.0 * v / total, 1) for k, v in phases.most_common()},
        "per_type": per_type, "reject_reasons": dict(reasons),
        "no_plan": prepared["failed"],
    }


def markdown(r: dict[str, Any]) -> str:
    lines = [
        f"{r['station']} at {r['scale']:g}x, {r['minutes']:g} station minutes "
        f"(stop sensors: {'yes' if r['stop_sensors'] else 'no'}, eject {r['eject']}, "
        f"objective {r['objective']}):",
        "",
        "| parts | fed | rejected | mis-feeds | parts/min | mean cycle (s) | model expected (s) "
        "| physical bound (s) | measured / bound |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| {r['parts']} | {r['fed']} | {r['rejected']} | {r['misfeeds']} | "
        f"{r['parts_per_min']:.2f} | {r['mean_cycle_s']:.1f} | {r['model_expected_s']:.1f} | "
        f"{r['model_bound_s']:.1f} | {r['over_bound']:.2f} |",
        "",
        "| part type | fed | mean cycle (s) | model expected (s) | physical bound (s) |",
        "|---|---|---|---|---|",
    ]
    for name, row in r["per_type"].items():
        lines.append(f"| {name} | {row['fed']} | {row['mean_cycle_s']:.1f} | "
                     f"{row.get('model_expected_s', float('nan')):.1f} | "
                     f"{row.get('model_bound_s', float('nan')):.1f} |")
    lines += ["", "Station time by phase: " + ", ".join(
        f"{k} {v:g} %" for k, v in r["phases_pct"].items())]
    for name, why in r["no_plan"].items():
        lines.append(f"No plan for {name} (not fed): {why}")
    if r["reject_reasons"]:
        lines.append("Rejects: " + "; ".join(f"{k} ({v})" for k, v in
                                             r["reject_reasons"].items()))
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--station", type=Path, default=DATA / "station.toml")
    ap.add_argument("--minutes", type=float, default=60.0, help="station minutes")
    ap.add_argument("--scale", type=float, default=20.0)
    ap.add_argument("--no-stop-sensors", action="store_true",
                    help="run without the station file's [stop_sensors]")
    ap.add_argument("--objective", choices=("worst", "expected", "time"), default=None,
                    help="in place of the station's [planner] objective")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    configure_logging("error")
    r = asyncio.run(run(args.station, args.minutes, args.scale,
                        stop_sensors=not args.no_stop_sensors, objective=args.objective))
    print(json.dumps(r, indent=2) if args.json else markdown(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
