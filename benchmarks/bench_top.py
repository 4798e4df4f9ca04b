"""Benchmark the live cell view (``celld ctl top``): how fast it absorbs publications.

A scripted cell on one Zenoh router session (free 127.0.0.1 port, scouting off):
``--stations`` stations, each a liveliness token, a ``status`` and an ``alarms``
queryable and a ``state`` publisher. :class:`celld.top.CellTop` runs headless (textual's
Pilot) on :func:`celld.client.client_session`, polling every ``--poll`` s as
``celld ctl top`` does. Once every station has its row, ``--burst`` transitions per
station are published as fast as the publishers take them; the result is the time until
the view has applied the last one of every station (its ``state_t_s``), and the rate.

For scale: the 4 x 8 cell of ``benchmarks/bench_cell.py`` at 20x publishes some tens of
``state`` samples per second in all.

Run: ``.venv/bin/python benchmarks/bench_top.py [--stations 32] [--burst 100]
[--poll 2]``. Prints one Markdown table row for the README.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from celld.bus import session_config  # noqa: E402
from celld.client import client_session  # noqa: E402
from celld.config import ZenohConfig  # noqa: E402
from celld.top import CellTop  # noqa: E402

PHASES = ("waiting", "catching", "sensing", "acting", "ejecting")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _answer(doc: dict[str, Any]) -> Any:
    def on_query(query: zenoh.Query) -> None:  # a Zenoh thread
        query.reply(str(query.key_expr), json.dumps(doc))
        query.drop()

    return on_query


def _station(side: zenoh.Session, name: str) -> tuple[list[Any], Any]:
    prefix = f"celld/c1/{name}"
    status = {"ok": True, "station": name, "state": "Execute", "phase": "waiting",
              "part": "bracket", "parts": ["bracket"], "t_s": 0.0,
              "counters": {"parts_in": 0, "oriented": 0, "recovered": 0, "rejected": 0,
                           "faults": 0}, "alarms_active": 0}
    decls = [side.declare_queryable(f"{prefix}/status", _answer(status)),
             side.declare_queryable(f"{prefix}/alarms",
                                    _answer({"ok": True, "active": [], "history": []})),
             side.liveliness().declare_token(f"{prefix}/alive")]
    pub = side.declare_publisher(f"{prefix}/state")
    return [*decls, pub], pub


async def _run(stations: int, burst: int, poll_s: float) -> dict[str, float]:
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    side = zenoh.open(session_config(ZenohConfig(mode="router", listen=(endpoint,))))
    decls: list[Any] = []
    pubs = []
    try:
        for i in range(stations):
            d, pub = _station(side, f"s{i:02d}")
            decls += d
            pubs.append(pub)
        session = client_session([endpoint])
        try:
            app = CellTop(session, "c1", poll_s=poll_s)
            async with app.run_test(size=(160, 12 + stations)) as pilot:
                t0 = time.monotonic()
                while len(app.views) < stations or any(
                        v.status is None for v in app.views.values()):
                    await pilot.pause(0.02)
                rows_s = time.monotonic() - t0
                last = 1.0 + burst - 1
                t0 = time.monotonic()
                for k in range(burst):
                    for i, pub in enumerate(pubs):
                        pub.put(json.dumps({"station": f"s{i:02d}", "state": "Execute",
                                            "phase": PHASES[k % len(PHASES)],
                                            "part": "bracket", "t_s": 1.0 + k}))
                put_s = time.monotonic() - t0
                while not all(v.state_t_s == last for v in app.views.values()):
                    await pilot.pause(0.01)
                applied_s = time.monotonic() - t0
        finally:
            session.close()
    finally:
        for d in decls:
            d.undeclare()
        side.close()
    return {"rows_s": rows_s, "put_s": put_s, "applied_s": applied_s,
            "rate": stations * burst / applied_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stations", type=int, default=32)
    ap.add_argument("--burst", type=int, default=100, help="transitions per station")
    ap.add_argument("--poll", type=float, default=2.0, help="the view's status poll (s)")
    args = ap.parse_args()
    r = asyncio.run(_run(args.stations, args.burst, args.poll))
    print("| stations | publications | rows shown after | all applied after | rate | load |")
    print("|---|---|---|---|---|---|")
    print(f"| {args.stations} | {args.stations * args.burst} | {r['rows_s']:.2f} s "
          f"| {r['applied_s']:.2f} s | {r['rate']:.0f}/s | {os.getloadavg()[0]:.1f} |")


if __name__ == "__main__":
    main()
