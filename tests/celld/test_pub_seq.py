"""``pub_seq``: every publication's number per station and topic, 1, 2, 3 ... continuing
across restarts, persisted with the counters as reservations (issue 12, "no event
lost"; :mod:`celld.station.persistence`)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh

from celld.bus import CellBus, session_config
from celld.config import ZenohConfig
from celld.daemon import ZenohTelemetry
from celld.machine import Phase, initial_state
from celld.station.persistence import PUB_SEQ_RESERVE, CounterStore
from tests.celld.scripted_station import Rig
from tests.daemon_harness import free_port

P = Phase


class CountingStore(CounterStore):
    """A store that counts the files it writes (a scripted fake, not a mock)."""

    def __init__(self, path: Path, station: str) -> None:
        super().__init__(path, station)
        self.writes = 0

    def write(self, text: str) -> None:
        self.writes += 1
        super().write(text)


def on_disk(path: Path) -> dict[str, int]:
    return dict(json.loads(path.read_text())["pub_seq"])


def tracked(path: Path, cls: type[CounterStore] = CounterStore) -> CounterStore:
    store = cls(path, "s1")
    store.restore(("triangle",))
    state = initial_state(("triangle",))
    store.track(lambda: state)
    return store


async def test_pub_seq_counts_per_topic_and_continues_after_a_clean_stop(
        tmp_path: Path) -> None:
    """Each topic counts 1, 2, 3 ... on its own; after the final write of a clean stop
    the next store on that file continues with the very next number (no gap)."""
    path = tmp_path / "s1.json"
    store = tracked(path)
    got = [(t, store.next_pub_seq(t)) for t in ("state", "sensor", "state", "event",
                                                "sensor", "sensor")]
    assert got == [("state", 1), ("sensor", 1), ("state", 2), ("event", 1), ("sensor", 2),
                   ("sensor", 3)]
    await store.flush()
    store.persist(initial_state(("triangle",)), final=True)
    assert on_disk(path) == {"state": 2, "sensor": 3, "event": 1}
    again = tracked(path)
    assert [again.next_pub_seq(t) for t in ("sensor", "event", "alarm")] == [4, 2, 1]


async def test_pub_seq_on_disk_always_covers_what_was_handed_out(tmp_path: Path) -> None:
    """Whenever a number has been handed out, the file already holds one at least as
    high (a kill at any moment never reuses a number); after a kill the next start
    continues above everything handed out, with a gap under PUB_SEQ_RESERVE; and
    3,000 publications cost a handful of file writes, not one each."""
    path = tmp_path / "s1.json"
    store = tracked(path, CountingStore)
    assert isinstance(store, CountingStore)
    n = 3 * PUB_SEQ_RESERVE
    for k in range(1, n + 1):
        assert store.next_pub_seq("sensor") == k
        assert on_disk(path)["sensor"] >= k, f"pub_seq {k} handed out before it was on disk"
        if k % 97 == 0:
            await asyncio.sleep(0.01)  # the loop turns: background reservations land
    assert store.writes <= 2 * n // PUB_SEQ_RESERVE + 2
    # kill -9: no final write
    again = tracked(path)
    first = again.next_pub_seq("sensor")
    assert n < first <= n + PUB_SEQ_RESERVE


async def test_pub_seq_restored_from_files_with_and_without_it(tmp_path: Path) -> None:
    """A persisted file without pub_seq (written before issue 12) or with an invalid one
    numbers from 1; a valid one is restored with the counters."""
    path = tmp_path / "s1.json"
    store = tracked(path)
    store.persist(initial_state(("triangle",)))
    doc = json.loads(path.read_text())
    del doc["pub_seq"]
    path.write_text(json.dumps(doc))
    assert tracked(path).next_pub_seq("event") == 1
    path.write_text(json.dumps({**doc, "pub_seq": {"event": -3}}))
    assert tracked(path).next_pub_seq("event") == 1
    path.write_text(json.dumps({**doc, "pub_seq": {"event": 41}}))
    assert tracked(path).next_pub_seq("event") == 42


# -- the runner: its publications through the real bus, across restarts ---------------


class Published:
    """Every publication of cell ``c1`` a client session receives, in order."""

    def __init__(self, client: zenoh.Session) -> None:
        self.docs: list[tuple[str, dict[str, Any]]] = []
        self.lock = threading.Lock()
        self.sub = client.declare_subscriber("celld/c1/s1/*", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.docs.append((str(sample.key_expr).rsplit("/", 1)[1],
                              json.loads(sample.payload.to_bytes())))

    def seqs(self, topic: str) -> list[int]:
        with self.lock:
            return [d["pub_seq"] for t, d in self.docs if t == topic]

    async def wait(self, pred: Callable[[], bool], timeout: float = 10.0) -> None:
        async with asyncio.timeout(timeout):
            while not pred():
                await asyncio.sleep(0.01)


@pytest.fixture
async def cell() -> AsyncIterator[tuple[CellBus, zenoh.Session]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    daemon = zenoh.open(session_config(ZenohConfig(mode="peer", listen=(endpoint,))))
    client = zenoh.open(session_config(ZenohConfig(mode="client", listen=(),
                                                   connect=(endpoint,))))
    bus = CellBus(daemon, "c1")
    try:
        yield bus, client
    finally:
        client.close()
        bus.close()


def on_bus(rig: Rig, bus: CellBus) -> None:
    """Publish the rig runner's telemetry on the bus, numbered by its store (as the
    daemon does)."""
    r = rig.runner
    old = bus.stations.pop(r.name, None)
    if old is not None:
        old.close()
    bus.station(r.name, status=r.status, handler=r.command, pub_seq=r.store.next_pub_seq)
    r.telemetry.append(ZenohTelemetry(bus))


async def one_part(rig: Rig, events: int) -> None:
    rig.world.queue(15)
    await rig.until(lambda: len(rig.recorder.events) >= events)


async def test_runner_pub_seq_continues_after_restarts(
        rig: Rig, cell: tuple[CellBus, zenoh.Session]) -> None:
    """A runner's state and event publications are numbered 1, 2, 3 ...; after a clean
    shutdown the next runner continues with the next number, and after one dropped
    without a shutdown (kill -9) it continues above every number published, never
    repeating one."""
    bus, client = cell
    seen = Published(client)
    await asyncio.sleep(0.3)  # the subscription reaches the publishers
    on_bus(rig, bus)
    r = rig.runner
    r.start_loop()
    await rig.until(lambda: r.state.phase is P.IDLE)
    await r.command("start", {})
    await one_part(rig, 1)
    await one_part(rig, 2)
    await seen.wait(lambda: len(seen.seqs("event")) == 2)
    states = seen.seqs("state")
    assert seen.seqs("event") == [1, 2]
    assert states == list(range(1, len(states) + 1))

    await rig.close()  # clean: stop, final write
    await seen.wait(lambda: r.state.phase is P.STOPPED and seen.seqs("state")[-1] > states[-1])
    last_state = seen.seqs("state")[-1]
    again = Rig(r.sf, rig.reload_sf, r.cache.directory, r.store.path.parents[1])
    await again.start()
    on_bus(again, bus)
    try:
        again.runner.start_loop()
        await again.until(lambda: again.runner.state.phase is P.IDLE)
        await again.runner.command("start", {})
        await one_part(again, 1)
        await seen.wait(lambda: len(seen.seqs("event")) == 3)
        assert seen.seqs("event") == [1, 2, 3]
        states = seen.seqs("state")
        assert states == list(range(1, len(states) + 1)), "a clean restart leaves no gap"
        assert states[-1] > last_state

        # kill -9: the runner is dropped, nothing runs on the way out
        killed = again.runner
        assert killed._loop_task is not None
        killed._loop_task.cancel()
        with contextlib.suppress(BaseException):
            await killed._loop_task
        killed._loop_task = None
        before = {t: seen.seqs(t)[-1] for t in ("state", "event")}
        await again.restart()
        on_bus(again, bus)
        again.runner.start_loop()
        await again.until(lambda: again.runner.state.phase is P.IDLE)
        await again.runner.command("start", {})
        await one_part(again, 2)
        await seen.wait(lambda: len(seen.seqs("event")) == 4)
        for topic in ("state", "event"):
            seqs = seen.seqs(topic)
            assert len(set(seqs)) == len(seqs) and seqs == sorted(seqs), (topic, seqs)
            after = seqs[seqs.index(before[topic]) + 1]
            assert before[topic] < after <= before[topic] + PUB_SEQ_RESERVE, (topic, seqs)
    finally:
        seen.sub.undeclare()
        await again.close()
