"""Measured throughput per part type: parts/min and mean cycle, from the machine's steps;
persisted with the counters and reported in the runner's status."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from celld.machine import Event, EventType, StationState, initial_state, step
from celld.station.persistence import CounterStore
from celld.station.throughput import Throughput

E = EventType
LIB = ("bracket", "triangle")


class Feed:
    """A machine driven by timed events, with a Throughput observing every step."""

    def __init__(self) -> None:
        self.state: StationState = initial_state(LIB)
        self.tp = Throughput()

    def __call__(self, t: float, etype: EventType, **kw: object) -> None:
        self.state = step(self.state, Event(etype, t, **kw))
        self.tp.observe(self.state, t)


def test_parts_per_minute_and_mean_cycle_per_type() -> None:
    """Each finished part is charged the station time since the previous finish (or since
    the station began waiting); rejects take time but are not fed; a hold and the idle
    time after it are not charged; the types are kept apart."""
    f = Feed()
    f(0.0, E.RESET)
    f(1.0, E.RESET_DONE)
    f(2.0, E.START)  # waiting from t = 2
    f(4.0, E.PART_ARRIVED)
    f(8.0, E.CAUGHT)
    f(9.0, E.GOAL)
    f(12.0, E.EJECTED, edge=(0, 1))  # bracket fed: 10 s since waiting, cycle 8 s
    f(15.0, E.PART_ARRIVED)
    f(16.0, E.CAUGHT)
    f(17.0, E.REJECT, reason="x")
    assert f.state.phase.value == "rejecting"
    f(22.0, E.REJECTED, reason="x")  # bracket rejected: 10 s charged, not fed
    f(23.0, E.HOLD)
    f(50.0, E.START)  # 27 s held: not charged
    f(52.0, E.PART_ARRIVED)
    f(53.0, E.CAUGHT)
    f(54.0, E.GOAL)
    f(56.0, E.EJECTED, edge=(0, 1))  # bracket fed: 6 s since the restart, cycle 4 s
    f(57.0, E.SELECT_PART, part="triangle")
    f(60.0, E.PART_ARRIVED)
    f(62.0, E.CAUGHT)
    f(63.0, E.GOAL)
    f(65.0, E.EJECTED, edge=(0, 1))  # triangle fed: 9 s, cycle 5 s
    b, t = f.tp.parts["bracket"], f.tp.parts["triangle"]
    assert (b.fed, b.rejected, b.timed, b.timed_fed) == (2, 1, 3, 2)
    assert b.period_s == pytest.approx(10.0 + 10.0 + 6.0)
    assert b.parts_per_min == pytest.approx(60.0 * 2 / 26.0)
    assert b.mean_cycle_s == pytest.approx((8.0 + 4.0) / 2)
    assert t.parts_per_min == pytest.approx(60.0 / 9.0) and t.mean_cycle_s == pytest.approx(5.0)


def test_throughput_is_persisted_and_restored(tmp_path: Path) -> None:
    """The store writes the throughput beside the counters and restores it; an invalid
    document is ignored (measured from zero) without losing the counters."""
    f = Feed()
    for t, ev in ((0, E.RESET), (1, E.RESET_DONE), (2, E.START), (3, E.PART_ARRIVED),
                  (5, E.CAUGHT), (6, E.GOAL)):
        f(float(t), ev)
    f(8.0, E.EJECTED, edge=(0, 1))
    path = tmp_path / "s1.json"
    store = CounterStore(path, "s1")
    store.throughput = f.tp
    store.persist(f.state)
    doc = json.loads(path.read_text())
    assert doc["throughput"]["bracket"]["parts_per_min"] == pytest.approx(10.0)
    again = CounterStore(path, "s1")
    restored = again.restore(LIB)
    assert restored.counters is not None and restored.counters.oriented == 1
    assert again.throughput.to_dict() == f.tp.to_dict()
    doc["throughput"]["bracket"]["fed"] = -1
    path.write_text(json.dumps(doc))
    bad = CounterStore(path, "s1")
    restored = bad.restore(LIB)
    assert restored.counters is not None and restored.counters.oriented == 1
    assert bad.throughput.to_dict() == {}
