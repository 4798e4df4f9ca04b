"""A station's publications through the daemon's own :class:`celld.bus.StationBus`, in
a process of its own, driven line by line (for ``tests/celld/test_watch.py``).

Usage: ``python -m tests.celld.bus_publisher ENDPOINT CELL STATION CACHE``: a peer
session connecting to ENDPOINT (the router) only (``listen=ENDPOINT``: listening there
instead, for clients that connect to it directly, as to a daemon), its advanced
publishers' caches set to CACHE samples per topic (the daemon's sizes are
:data:`celld.bus.CACHE_SAMPLES`; a small cache makes a loss cheap to provoke).
stdin: ``TOPIC N`` publishes N documents ``{"n": K}`` on TOPIC; stdout: ``ready``, then
``published TOPIC LAST_PUB_SEQ`` after each.
"""

from __future__ import annotations

import asyncio
import sys
from typing import Any

import celld.bus
from celld.bus import CellBus, open_session, session_config
from celld.config import ZenohConfig


async def main(endpoint: str, cell: str, station: str, cache: int) -> None:
    celld.bus.CACHE_SAMPLES = {t: cache for t in celld.bus.TOPICS}  # read at declaration
    listen = endpoint.removeprefix("listen=")
    zc = (ZenohConfig(mode="peer", listen=(listen,)) if listen != endpoint
          else ZenohConfig(mode="peer", listen=(), connect=(endpoint,)))
    session = open_session(session_config(zc))
    bus = CellBus(session, cell)
    last: dict[str, int] = {}

    def numbered(topic: str) -> int:
        last[topic] = last.get(topic, 0) + 1
        return last[topic]

    async def handler(cmd: str, args: Any) -> dict[str, Any]:
        return {}

    sb = bus.station(station, status=lambda: {"station": station}, handler=handler,
                     pub_seq=numbered)
    print("ready", flush=True)
    try:
        while True:
            line = await asyncio.to_thread(sys.stdin.readline)
            if not line or line.strip() == "quit":
                return
            topic, n = line.split()
            for _ in range(int(n)):
                sb.publish(topic, {"n": last.get(topic, 0) + 1})
            print(f"published {topic} {last.get(topic, 0)}", flush=True)
    finally:
        bus.close()


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])))
