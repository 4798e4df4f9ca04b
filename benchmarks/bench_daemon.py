"""Benchmark the daemon: CPU per oriented part, part-switch latency with a warm cache.

1. **16 simulated stations at 20x in one process** (the embedded default station's
   geometry; ``sim`` device backends so that the only simulation cost is the
   simulators' own stepping threads, whose CPU time is measured and subtracted). The
   daemon's CPU per fed part is compared with the simulated cycle time
   (target: under 0.1 %). The same is measured for stations on the full protocol stack
   (CiA 402 over the virtual CAN bus, pty curtain), where the emulators' threads run in
   the same process and cannot be separated: that number is an upper bound.
2. **Part-type switch to first action, warm cache**: a station waiting for a part is
   switched over Zenoh (``cmd/part`` query to reply), and the daemon's own latency from
   the switch to the first fence command for the new type is measured: the Zenoh round
   trip, plus the decision latency from the sensing that selects the first action to
   that action's fence command (physical waits excluded: the part still has to arrive).
   Target: under 20 ms.

Run: ``.venv/bin/python benchmarks/bench_daemon.py [--seconds 60] [--stations 16]``.
Prints a Markdown table for the README.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from celld.cache import PlanCache  # noqa: E402
from celld.config import (  # noqa: E402
    StationInfo,
    load_station,
)
from celld.logs import configure_logging  # noqa: E402
from celld.station import StationRunner  # noqa: E402
from celld.telemetry import NullTelemetry  # noqa: E402

DATA = ROOT / "celld" / "data"


class Counter(NullTelemetry):
    """Telemetry sink counting finished parts and timing decisions."""

    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []
        self.sense_at: float | None = None
        self.decisions: list[float] = []
        self.first_move_after_sense: float | None = None

    def state(self, station: str, doc: Any) -> None:
        if doc.get("event") == "act" and self.sense_at is not None:
            self.decisions.append(time.perf_counter() - self.sense_at)
            self.sense_at = None

    def event(self, station: str, doc: Any) -> None:
        self.events.append(dict(doc))

    def sensor(self, station: str, doc: Any) -> None:
        self.sense_at = time.perf_counter()


def _station(k: int, *, full_stack: bool) -> Any:
    sf = load_station(DATA / "station.toml")
    assert sf.sim is not None
    return replace(
        sf,
        station=StationInfo(name=f"station-{k + 1}", parts=sf.station.parts,
                            part=sf.station.parts[k % len(sf.station.parts)].name,
                            autostart=True, changeover_every=0),
        fence_axis=replace(sf.fence_axis, backend="canopen" if full_stack else "sim",
                           channel=f"bench-{os.getpid()}-{k}"),
        curtain_device=replace(sf.curtain_device,
                               backend="serial" if full_stack else "sim"),
        sim=replace(sf.sim, seed=100 + k),
    )


async def run_stations(n: int, seconds: float, scale: float, *, full_stack: bool,
                       state_dir: Path) -> dict[str, Any]:
    cache = PlanCache(state_dir / "plans")
    runners, sinks = [], []
    for k in range(n):
        sink = Counter()
        r = StationRunner(_station(k, full_stack=full_stack), cache, state_dir=state_dir,
                          cell="bench", time_scale=scale, telemetry=[sink])
        runners.append(r)
        sinks.append(sink)
    for r in runners:
        await r.prepare_plans()
    await asyncio.gather(*(r.open() for r in runners))
    for r in runners:
        r.start_loop()
    await asyncio.sleep(2.0)  # settle: resets done, first parts arriving
    cpu0 = time.process_time()
    sim0 = sum(r.devices.sim_cpu.cpu_s for r in runners)
    fed0 = sum(sum(e["result"] != "rejected" for e in s.events) for s in sinks)
    wall0 = time.perf_counter()
    await asyncio.sleep(seconds)
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    sim = sum(r.devices.sim_cpu.cpu_s for r in runners) - sim0
    fed = sum(sum(e["result"] != "rejected" for e in s.events) for s in sinks) - fed0
    await asyncio.gather(*(r.shutdown() for r in runners))
    cycles = [e["cycle_s"] for s in sinks for e in s.events if e["result"] != "rejected"]
    # Parts in hand when the benchmark stops the stations are counted rejected with the
    # reason "daemon stopping" (never lost); they are not rejects of the process.
    rejected = sum(e["result"] == "rejected" and e["reason"] != "daemon stopping"
                   for s in sinks for e in s.events)
    reasons: dict[str, int] = {}
    for s in sinks:
        for e in s.events:
            if e["result"] == "rejected" and e["reason"] != "daemon stopping":
                key = (e["reason"] or "?").split(" (")[0].split(":")[0][:60]
                reasons[key] = reasons.get(key, 0) + 1
    daemon_cpu = cpu - sim
    per_part = daemon_cpu / fed if fed else float("nan")
    cycle = statistics.mean(cycles) if cycles else float("nan")
    return {
        "stations": n, "scale": scale, "full_stack": full_stack, "wall_s": wall,
        "fed": fed, "rejected": rejected, "process_cpu_s": cpu, "simulator_cpu_s": sim,
        "daemon_cpu_s": daemon_cpu, "daemon_cpu_per_part_ms": per_part * 1e3,
        "mean_cycle_s": cycle, "ratio_pct": 100 * per_part / cycle if fed else float("nan"),
        "daemon_cores": daemon_cpu / wall,
        "reject_reasons": reasons,
        "recovered": sum(e["result"] == "recovered" for s in sinks for e in s.events),
    }


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def switch_latency(state_dir: Path, trials: int) -> dict[str, Any]:
    """Zenoh cmd/part round trips (warm cache) and the decision latency to first act."""
    import zenoh

    from celld.bus import session_config
    from celld.config import CellFile, ZenohConfig
    from celld.daemon import Daemon

    sf = _station(0, full_stack=False)
    port = free_port()
    cell = CellFile(path=str(DATA / "cell.toml"), name="bench", state_dir=str(state_dir),
                    stations=(sf,), zenoh=ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",)))
    d = Daemon(cell, time_scale=20.0)
    task = asyncio.ensure_future(d.run())
    client = None
    try:
        # every part type prepared: a warm switch never waits on planning
        while not d.bus or not d.bus.stations or (
                len(d.runners[0]._exec) < len(d.runners[0].library)):
            await asyncio.sleep(0.05)
        runner = d.runners[0]
        sink = Counter()
        runner.telemetry.append(sink)
        client = zenoh.open(session_config(ZenohConfig(mode="client", listen=(),
                                                       connect=(f"tcp/127.0.0.1:{port}",))))
        await asyncio.sleep(0.5)
        names = list(runner.library)

        def query(part: str) -> float:
            t0 = time.perf_counter()
            replies = list(client.get("celld/bench/station-1/cmd/part",
                                      payload=json.dumps({"part": part}), timeout=5.0))
            dt = time.perf_counter() - t0
            doc = json.loads(replies[0].ok.payload.to_bytes())
            assert doc["ok"] and doc["planned"], doc
            return dt

        rtts = []
        for k in range(trials):
            rtts.append(await asyncio.to_thread(query, names[(k + 1) % len(names)]))
        # decisions: from the sensing that picks an action to the act transition
        t_end = time.monotonic() + 30.0
        while len(sink.decisions) < 5 and time.monotonic() < t_end:
            await asyncio.sleep(0.1)
        return {"switch_rtt_ms": [x * 1e3 for x in rtts],
                "decision_ms": [x * 1e3 for x in sink.decisions]}
    finally:
        if client is not None:
            client.close()
        d.request_stop()
        await task


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--stations", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--scale", type=float, default=20.0)
    ap.add_argument("--full-stack-stations", type=int, default=4)
    ap.add_argument("--trials", type=int, default=30)
    args = ap.parse_args()
    configure_logging("error")
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        out.append(asyncio.run(run_stations(args.stations, args.seconds, args.scale,
                                            full_stack=False, state_dir=Path(tmp) / "a")))
        if args.full_stack_stations:
            out.append(asyncio.run(run_stations(args.full_stack_stations, args.seconds,
                                                args.scale, full_stack=True,
                                                state_dir=Path(tmp) / "b")))
        lat = asyncio.run(switch_latency(Path(tmp) / "c", args.trials))
    print("| stations | devices | scale | wall s | parts fed | rejected | daemon CPU s | "
          "simulator CPU s | daemon CPU / part | mean cycle (sim s) | CPU / cycle | "
          "daemon cores |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in out:
        dev = "canopen+serial (emulators in process)" if r["full_stack"] else "sim"
        print(f"| {r['stations']} | {dev} | {r['scale']:g}x | {r['wall_s']:.0f} | {r['fed']} | "
              f"{r['rejected']} | {r['daemon_cpu_s']:.2f} | {r['simulator_cpu_s']:.2f} | "
              f"{r['daemon_cpu_per_part_ms']:.1f} ms | {r['mean_cycle_s']:.1f} | "
              f"{r['ratio_pct']:.3f} % | {r['daemon_cores']:.2f} |")
    for r in out:
        print(f"\n{r['stations']} stations ({'full stack' if r['full_stack'] else 'sim'}): "
              f"recovered {r['recovered']}, rejected by reason: {r['reject_reasons']}")
    rtt, dec = lat["switch_rtt_ms"], lat["decision_ms"]
    print()
    print("| part switch, warm cache | median | p95 | max |")
    print("|---|---|---|---|")
    def q(xs: list[float], n: int) -> list[float]:
        return statistics.quantiles(xs, n=n, method="inclusive")
    print(f"| Zenoh cmd/part query -> reply (n={len(rtt)}) | {statistics.median(rtt):.2f} ms | "
          f"{q(rtt, n=20)[-1]:.2f} ms | {max(rtt):.2f} ms |")
    if len(dec) >= 2:
        print(f"| sensing -> first action command (n={len(dec)}) | "
              f"{statistics.median(dec):.2f} ms | {q(dec, n=20)[-1]:.2f} ms | "
              f"{max(dec):.2f} ms |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
