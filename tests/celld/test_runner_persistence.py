"""A part's entry is on disk before it is in hand, and an unclean stop loses nothing
(issue 13, defect 5: ``kill -9`` lost the part in hand and reused its number)."""

from __future__ import annotations

import asyncio
import contextlib
import json
from pathlib import Path
from typing import Any

import structlog
from structlog.testing import capture_logs

from celld.machine import Event, EventType, Phase, initial_state, step
from celld.station.persistence import CounterStore, OrderedWriter
from tests.celld.scripted_station import Rig

E = EventType
P = Phase
LOST = "lost: daemon restarted"


def _in_hand_state() -> Any:
    s = initial_state(("triangle", "bracket"))
    for etype in (E.RESET, E.RESET_DONE, E.START, E.PART_ARRIVED):
        s = step(s, Event(etype, 1.0))
    return s


def test_counter_store_keeps_the_part_in_hand(tmp_path: Path) -> None:
    """The document of a station with a part in hand names its seq and part type;
    restore() returns it, and a finished part clears it."""
    store = CounterStore(tmp_path / "s1.json", "s1")
    s = _in_hand_state()
    store.persist(s)
    doc = json.loads((tmp_path / "s1.json").read_text())
    assert doc["in_hand"] == {"seq": 1, "part": "triangle"}
    restored = store.restore(("triangle", "bracket"))
    assert restored.in_hand is not None and restored.in_hand.seq == 1
    assert restored.in_hand.part == "triangle"
    assert restored.counters is not None and restored.counters.parts_in == 1
    s = step(s, Event(E.STOP, 2.0, reason="stopped"))
    store.persist(s)
    assert json.loads((tmp_path / "s1.json").read_text())["in_hand"] is None
    assert store.restore(("triangle",)).in_hand is None


def test_counter_store_older_document_never_overwrites_a_newer_one(tmp_path: Path) -> None:
    """Documents are written in the order they were made: a coalesced write of an older
    state that lands after the synchronous arrival write is dropped."""
    store = CounterStore(tmp_path / "s1.json", "s1")
    old = store.document(initial_state(("triangle",)))
    store.persist(_in_hand_state())
    store.write(old)
    assert json.loads((tmp_path / "s1.json").read_text())["in_hand"]["seq"] == 1


def test_ordered_writer_drops_an_older_document_and_runs_then_only_on_success(
        tmp_path: Path) -> None:
    """The one writer of station files (counters, alarms): a document made earlier that
    lands later is dropped, an unnumbered one is always written, ``then`` runs only after
    a write that happened, and a failed write is logged, never raised."""
    path = tmp_path / "s1.json"
    w = OrderedWriter(path, structlog.get_logger("test"), "cannot persist things")
    old, new = w.number(), w.number()
    done: list[str] = []
    w.write(new, "new", then=lambda: done.append("new"))
    w.write(old, "old", then=lambda: done.append("old"))
    assert path.read_text() == "new" and done == ["new"]
    w.write(0, "unnumbered")
    assert path.read_text() == "unnumbered"
    (tmp_path / "blocker").write_text("a file, not a directory")
    broken = OrderedWriter(tmp_path / "blocker" / "s1.json", structlog.get_logger("test"),
                           "cannot persist things")
    with capture_logs() as logs:
        broken.write(broken.number(), "x", then=lambda: done.append("broken"))
    assert done == ["new"]
    assert [e["event"] for e in logs if e["log_level"] == "error"] == ["cannot persist things"]


async def test_ordered_writer_coalesces_writes_soon_and_the_latest_wins(
        tmp_path: Path) -> None:
    """Writes asked for while one is in progress are coalesced into one more write, of
    the document made last; without a running loop the write happens at once."""
    path = tmp_path / "s1.json"
    w = OrderedWriter(path, structlog.get_logger("test"), "cannot persist things")
    made: list[int] = []
    state = {"n": 0}

    def make() -> Any:
        made.append(state["n"])
        n, text = w.number(), str(state["n"])
        return lambda: w.write(n, text)

    for k in range(1, 6):
        state["n"] = k
        w.write_soon(make)
    await w.flush()
    assert path.read_text() == "5" and len(made) <= 2 and made[-1] == 5

    def without_a_loop() -> None:
        w.write_soon(lambda: lambda: w.write(0, "now"))

    await asyncio.to_thread(without_a_loop)  # a thread has no running loop
    assert path.read_text() == "now"


async def test_arrival_is_on_disk_before_the_part_is_in_hand(rig: Rig) -> None:
    """When a part arrives its entry (parts_in, the in-hand seq) is written at once,
    before the cycle makes its first device call with the part in hand."""
    path = rig.runner.store.path
    rig.world.queue(13, 15)
    rig.world.hold_in(P.CATCHING)
    rig.runner.start_loop()
    await rig.until(lambda: rig.runner.state.phase is P.IDLE)
    await rig.runner.command("start", {})
    await rig.world.held()
    doc = json.loads(path.read_text())
    assert doc["counters"]["parts_in"] == 1 == rig.runner.state.seq
    assert doc["in_hand"] == {"seq": 1, "part": "triangle"}
    rig.world.release()


async def test_unclean_stop_counts_the_part_in_hand_lost(rig: Rig, tmp_path: Path) -> None:
    """A runner that dies with a part in hand (no shutdown) leaves its entry on disk;
    the next runner on that state directory counts it rejected, ``lost: daemon
    restarted``, publishes its event once its loop runs, and numbers on after it."""
    r = rig.runner
    rig.world.queue(13, 15)
    rig.world.hold_in(P.SENSING)
    r.start_loop()
    await rig.until(lambda: r.state.phase is P.IDLE)
    await r.command("start", {})
    await rig.world.held()
    lost_seq = r.state.seq
    assert r._loop_task is not None
    r._loop_task.cancel()  # killed: nothing runs on the way out
    with contextlib.suppress(BaseException):
        await r._loop_task
    r._loop_task = None
    rig.world.heal()
    rig.world.release()

    again = Rig(r.sf, rig.reload_sf, r.cache.directory, r.store.path.parents[1])
    await again.start()
    try:
        assert again.runner.state.counters.rejected == 0  # counted once the loop runs
        again.world.queue(15)
        again.runner.start_loop()
        await again.until(lambda: len(again.recorder.events) >= 1)
        lost = again.recorder.events[0]
        assert set(lost) == {"seq", "part", "result", "actions", "cycle_s", "final_edge",
                             "recoveries", "reason"}
        assert (lost["seq"], lost["part"], lost["result"], lost["reason"]) == (
            lost_seq, "triangle", "rejected", LOST)
        c = again.runner.state.counters
        assert c.rejected == 1 and c.parts_in == lost_seq
        doc = json.loads(again.runner.store.path.read_text())
        assert doc["in_hand"] is None and doc["counters"]["rejected"] == 1
        await again.until(lambda: again.runner.state.phase is P.IDLE)
        await again.runner.command("start", {})
        await again.until(lambda: len(again.recorder.events) >= 2)
        assert again.recorder.events[1]["seq"] == lost_seq + 1
        await asyncio.sleep(0)
    finally:
        await again.close()
