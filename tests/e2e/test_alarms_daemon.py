"""End to end: a station's alarms through the real daemon (``celld run``) and ``celld ctl``.

A dead stop sensor injected over Zenoh (``sim/fault dead_eye``) raises a
``stop_signal_missed`` alarm, published on ``.../alarm`` and listed by the ``alarms``
queryable (its own key and a wildcard); bad acknowledgements are refused; ``celld ctl
ack`` acknowledges it; the acknowledgement survives a restart of the daemon.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from daemon_harness import ROOT, DaemonProcess, free_port

from tests.celld.conftest import write_cell, write_station
from tests.celld.test_station_stop_sensors import EYES


class Cell:
    """The station files of one test and the daemon running them (one at a time)."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.port = free_port()
        st = write_station(tmp, part="triangle", extra=EYES)
        self.cell = write_cell(tmp, [st], port=self.port)
        self.runs = 0
        self.daemon: DaemonProcess | None = None

    def start(self) -> DaemonProcess:
        self.runs += 1
        logs = self.tmp / f"run{self.runs}"
        logs.mkdir()
        self.daemon = DaemonProcess(logs, ["run", "--config", str(self.cell),
                                           "--time-scale", "40"], port=self.port,
                                    notify=True)
        self.daemon.wait_notify("READY=1", 30.0)
        self.daemon.connect()
        return self.daemon

    def ctl(self, *args: str) -> tuple[int, list[dict]]:
        out = subprocess.run(
            [sys.executable, "-m", "celld", "ctl", "--connect", f"tcp/127.0.0.1:{self.port}",
             "--cell", "c1", "-s", "s1", *args],
            cwd=ROOT, capture_output=True, text=True, timeout=60)
        return out.returncode, [json.loads(line) for line in out.stdout.splitlines()]


@pytest.fixture
def cell(tmp_path: Path) -> Iterator[Cell]:
    c = Cell(tmp_path)
    try:
        yield c
    finally:
        if c.daemon is not None:
            c.daemon.close()


def test_alarms_queryable_ack_and_restart(cell: Cell) -> None:
    """dead_eye -> a stop_signal_missed alarm published and listed; status counts it;
    refused acks change nothing; ctl ack acknowledges it (published, ack_time set) and
    ctl alarms shows it so; after a restart the history still holds it acknowledged,
    and ids go on."""
    d = cell.start()
    d.subscribe("celld/c1/s1/alarm")
    st = d.one("celld/c1/s1/status")
    assert st["alarms_active"] == 0 and st["stop_reason"] is None, st
    assert d.one("celld/c1/s1/sim/fault", {"fault": "dead_eye"})["ok"] is True
    _, raised = d.wait_sample(lambda k, doc: doc.get("kind") == "stop_signal_missed", 60.0)
    assert raised["station"] == "s1" and raised["category"] == "fault"
    assert raised["ack_time"] is None and "StopSignalMissed" in raised["message"]

    listed = d.one("celld/c1/s1/alarms")
    assert listed["ok"] is True and listed["station"] == "s1"
    mine = [a for a in listed["active"] if a["id"] == raised["id"]]
    assert len(mine) == 1 and mine[0]["kind"] == "stop_signal_missed"
    assert [a["id"] for a in listed["history"]] == sorted(
        (a["id"] for a in listed["history"]), reverse=True)
    assert d.one("celld/c1/*/alarms")["station"] == "s1"  # a wildcard, like status
    # (a recovery may be raised between the two queries)
    assert d.one("celld/c1/s1/status")["alarms_active"] >= len(listed["active"]) >= 1

    for payload, words in [({"id": 10_000}, "no alarm with id 10000"),
                           ({"id": "1"}, 'expected {"id": N}'),
                           ({"all": False}, 'or {"all": true}'),
                           ({"id": 1, "now": True}, "unknown key 'now'")]:
        r = d.one("celld/c1/s1/cmd/ack", payload)
        assert r["ok"] is False and words in r["error"], (payload, r)
    assert raised["id"] in [a["id"] for a in d.one("celld/c1/s1/alarms")["active"]]

    code, replies = cell.ctl("ack", str(raised["id"]))
    assert code == 0 and replies[0]["acknowledged"] == [raised["id"]], replies
    _, acked = d.wait_sample(lambda k, doc: doc.get("id") == raised["id"]
                             and doc.get("ack_time") is not None, 10.0)
    code, replies = cell.ctl("alarms")
    assert code == 0
    (after,) = [a for a in replies[0]["history"] if a["id"] == raised["id"]]
    assert after["ack_time"] == acked["ack_time"]
    assert raised["id"] not in [a["id"] for a in replies[0]["active"]]
    again = d.one("celld/c1/s1/cmd/ack", {"id": raised["id"]})
    assert again["ok"] is False and "already acknowledged" in again["error"], again
    every = d.one("celld/c1/s1/cmd/ack", {"all": True})
    assert every["ok"] is True and raised["id"] not in every["acknowledged"], every
    before = {a["id"] for a in d.one("celld/c1/s1/alarms")["history"]}

    code, _ = d.terminate()
    assert code == 0
    d.close()
    d = cell.start()
    listed = d.one("celld/c1/s1/alarms")
    (kept,) = [a for a in listed["history"] if a["id"] == raised["id"]]
    assert kept["ack_time"] == acked["ack_time"] and kept["kind"] == "stop_signal_missed"
    # an alarm raised after the last query (before or after the restart) has a new id
    assert all(a["id"] > max(before) for a in listed["history"] if a["id"] not in before)
