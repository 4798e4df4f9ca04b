"""Benchmark the station publications (issue 12, "no event lost"): what a ``zenoh.ext``
advanced publisher costs per publication, and how long an outage its cache covers.

1. **Cost per publication** (the hot path: the event loop's thread, wall time of
   ``put`` / ``StationBus.publish``, median and p99 over batches): a plain
   ``declare_publisher`` against :func:`celld.bus.advanced_publisher` (cache, heartbeat
   miss detection, publisher detection), each with no subscriber and with one client
   subscriber through a router (a router-mode session in this process, peers and
   client on loopback); then the daemon's whole path, ``StationBus.publish`` (JSON,
   ``pub_seq`` from a :class:`celld.station.persistence.CounterStore` with its
   reservations on disk). Payload: a sensor document of the usual size.
2. **Recovery after a router restart**: a publishing peer (``StationBus``) and a
   :class:`celld.watch.Watcher` on a client, both through a router-mode session that is
   closed, ``--outage`` events are published, and a new router opens on the same port:
   the wall time from the new router's start to the watcher holding every event
   published during the outage (``--trials`` times).
3. **Publication rates at 20x**: one simulated station (the packaged station,
   ``sim`` backends) at ``--scale`` counts its ``state``, ``event`` and ``sensor``
   publications per wall second; the seconds of outage each topic's cache
   (:data:`celld.bus.CACHE_SAMPLES`) then covers, per station.

Run: ``.venv/bin/python benchmarks/bench_publish.py [--n 20000] [--seconds 60]
[--scale 20] [--trials 5] [--outage 20]``. Prints a Markdown table for the README.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import zenoh  # noqa: E402
import zenoh.ext  # noqa: E402
from bench_daemon import _station, free_port  # noqa: E402

from celld.bus import CACHE_SAMPLES, CellBus, advanced_publisher, session_config  # noqa: E402
from celld.cache import PlanCache  # noqa: E402
from celld.config import ZenohConfig  # noqa: E402
from celld.logs import configure_logging  # noqa: E402
from celld.machine import initial_state  # noqa: E402
from celld.station import StationRunner  # noqa: E402
from celld.station.persistence import CounterStore  # noqa: E402
from celld.telemetry import NullTelemetry  # noqa: E402

SENSOR = {"seq": 1234, "reading": 17, "mask": 131071, "beams": 48, "samples": 3,
          "implausible": False, "t_s": 1234.5678}


class CountingStore(CounterStore):
    """Counts the files it writes (pub_seq reservations here)."""

    writes = 0

    def write(self, text: str) -> None:
        self.writes += 1
        super().write(text)


def _batches(put: Callable[[], None], n: int, batch: int = 100) -> dict[str, float]:
    """Median and p99 of the per-publication time (us) over batches of ``batch``."""
    per: list[float] = []
    for _ in range(max(1, n // batch)):
        t0 = time.perf_counter()
        for _ in range(batch):
            put()
        per.append((time.perf_counter() - t0) / batch * 1e6)
    per.sort()
    return {"median_us": statistics.median(per), "p99_us": per[int(0.99 * (len(per) - 1))]}


async def publish_cost(n: int) -> list[tuple[str, dict[str, float]]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(session_config(ZenohConfig(mode="router", listen=(endpoint,))))
    peer = zenoh.open(session_config(ZenohConfig(mode="peer", listen=(),
                                                 connect=(endpoint,))))
    client = zenoh.open(session_config(ZenohConfig(mode="client", listen=(),
                                                   connect=(endpoint,))))
    text = json.dumps(SENSOR, separators=(",", ":"))
    received = [0]

    def on_sample(sample: zenoh.Sample) -> None:
        received[0] += 1

    out: list[tuple[str, dict[str, float]]] = []
    try:
        for subscribed in (False, True):
            sub: Any = None
            if subscribed:
                sub = zenoh.ext.declare_advanced_subscriber(
                    client, "bench/**", on_sample,
                    recovery=zenoh.ext.RecoveryConfig(periodic_queries=None, heartbeat=True))
                await asyncio.sleep(0.5)
            pubs = {"plain publisher": peer.declare_publisher("bench/plain"),
                    "advanced publisher": advanced_publisher(peer, "bench/advanced",
                                                             CACHE_SAMPLES["sensor"])}
            await asyncio.sleep(0.5)
            received[0] = 0
            per: dict[str, list[float]] = {name: [] for name in pubs}
            for _ in range(max(1, n // 100)):  # alternate batches: the same load for both
                for name, pub in pubs.items():
                    per[name].append(_batches(lambda p=pub: p.put(text), 100)["median_us"])
            await asyncio.sleep(1.0)
            for name, pub in pubs.items():
                xs = sorted(per[name])
                out.append((f"{name}, {'one subscriber' if subscribed else 'no subscriber'}",
                            {"median_us": statistics.median(xs),
                             "p99_us": xs[int(0.99 * (len(xs) - 1))]}))
                pub.undeclare()
            if sub is not None:
                sent = 2 * 100 * max(1, n // 100)
                out.append((f"(delivered to the subscriber within 1 s: {received[0]} of "
                            f"{sent}, back-to-back)", {}))
                sub.undeclare()
        doc = dict(SENSOR, pub_seq=1)
        out.append(("json.dumps of the document alone",
                    _batches(lambda: json.dumps(doc, separators=(",", ":"), default=str), n)))

        with tempfile.TemporaryDirectory() as tmp:
            store = CountingStore(Path(tmp) / "s1.json", "s1")
            state = initial_state(("triangle",))
            store.track(lambda: state)
            bus = CellBus(peer, "bench")

            async def handler(cmd: str, args: Any) -> dict[str, Any]:
                return {}

            sb = bus.station("s1", status=dict, handler=handler, pub_seq=store.next_pub_seq)
            sub = zenoh.ext.declare_advanced_subscriber(
                client, "celld/bench/s1/sensor", on_sample,
                recovery=zenoh.ext.RecoveryConfig(periodic_queries=None, heartbeat=True))
            await asyncio.sleep(0.5)
            one: list[float] = []  # each call timed: the reservations' writes show in p99
            for k in range(n):
                t0 = time.perf_counter()
                sb.publish("sensor", SENSOR)
                one.append((time.perf_counter() - t0) * 1e6)
                if k % 10 == 0:
                    await asyncio.sleep(0)  # the loop turns: background reservations land
            mean = statistics.fmean(one)
            one.sort()
            out.append((f"StationBus.publish (JSON, pub_seq, advanced), one subscriber, "
                        f"each call (mean {mean:.1f} us; {store.writes} file writes)",
                        {"median_us": statistics.median(one),
                         "p99_us": one[int(0.99 * (len(one) - 1))]}))
            await store.flush()
            sub.undeclare()
            sb.close()
    finally:
        client.close()
        peer.close()
        router.close()
    return out


async def recovery_after_router_restart(trials: int, outage: int) -> list[float]:
    """Seconds from a new router's start to the watcher holding every event published
    while there was none."""
    from celld.watch import Publication, Watcher

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"

    def router() -> zenoh.Session:
        deadline = time.monotonic() + 10
        while True:
            try:
                return zenoh.open(session_config(ZenohConfig(mode="router",
                                                             listen=(endpoint,))))
            except zenoh.ZError:  # the port may linger a moment
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    r = router()
    peer = zenoh.open(session_config(ZenohConfig(mode="peer", listen=(),
                                                 connect=(endpoint,))))
    client = zenoh.open(session_config(ZenohConfig(mode="client", listen=(),
                                                   connect=(endpoint,))))
    bus = CellBus(peer, "bench")
    got: set[int] = set()

    def deliver(item: Any) -> None:
        if isinstance(item, Publication) and item.pub_seq is not None:
            got.add(item.pub_seq)

    async def handler(cmd: str, args: Any) -> dict[str, Any]:
        return {}

    sb = bus.station("s1", status=dict, handler=handler)
    w = Watcher(client, "bench", deliver, stations=["s1"], topics=["event"])
    out: list[float] = []
    n = 0
    try:
        await asyncio.sleep(1.0)
        for _ in range(trials):
            n += 1
            sb.publish("event", {"n": n})
            while n not in got:
                await asyncio.sleep(0.01)
            r.close()
            await asyncio.sleep(0.5)
            want = set(range(n + 1, n + outage + 1))
            for _ in range(outage):
                n += 1
                sb.publish("event", {"n": n})
            t0 = time.perf_counter()
            r = await asyncio.to_thread(router)
            while not want <= got:
                if time.perf_counter() - t0 > 60:
                    raise RuntimeError(f"not recovered within 60 s: {sorted(want - got)}")
                await asyncio.sleep(0.01)
            out.append(time.perf_counter() - t0)
    finally:
        w.close()
        sb.close()
        client.close()
        peer.close()
        r.close()
    return out


class Rates(NullTelemetry):
    def __init__(self) -> None:
        self.n = {"state": 0, "event": 0, "sensor": 0}

    def state(self, station: str, doc: Any) -> None:
        self.n["state"] += 1

    def event(self, station: str, doc: Any) -> None:
        self.n["event"] += 1

    def sensor(self, station: str, doc: Any) -> None:
        self.n["sensor"] += 1


async def publication_rates(seconds: float, scale: float) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        state_dir = Path(tmp)
        sink = Rates()
        r = StationRunner(_station(0, full_stack=False), PlanCache(state_dir / "plans"),
                          state_dir=state_dir, cell="bench", time_scale=scale,
                          telemetry=[sink])
        await r.prepare_plans()
        await r.open()
        r.start_loop()
        await asyncio.sleep(2.0)
        n0 = dict(sink.n)
        t0 = time.perf_counter()
        await asyncio.sleep(seconds)
        wall = time.perf_counter() - t0
        rates = {t: (sink.n[t] - n0[t]) / wall for t in sink.n}
        await r.shutdown()
    return rates


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000, help="publications per configuration")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--scale", type=float, default=20.0)
    ap.add_argument("--trials", type=int, default=5, help="router restarts")
    ap.add_argument("--outage", type=int, default=20, help="events published per outage")
    args = ap.parse_args()
    configure_logging("warning")
    cost = asyncio.run(publish_cost(args.n))
    print("| publication path | median us | p99 us |")
    print("|---|---|---|")
    for name, r in cost:
        if r:
            print(f"| {name} | {r['median_us']:.1f} | {r['p99_us']:.1f} |")
        else:
            print(f"| {name} | | |")
    rec = asyncio.run(recovery_after_router_restart(args.trials, args.outage))
    print()
    print(f"Recovery of {args.outage} events published while the router was down, from "
          f"the new router's start: median {statistics.median(rec):.2f} s, max "
          f"{max(rec):.2f} s ({len(rec)} trials: "
          f"{', '.join(f'{x:.2f}' for x in rec)}).")
    rates = asyncio.run(publication_rates(args.seconds, args.scale))
    print()
    print(f"| topic | publications/s per station at {args.scale:g}x | cache | "
          "outage covered (s) |")
    print("|---|---|---|---|")
    for topic, rate in rates.items():
        cache = CACHE_SAMPLES[topic]
        covered = cache / rate if rate else float("inf")
        print(f"| {topic} | {rate:.2f} | {cache} | {covered:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
