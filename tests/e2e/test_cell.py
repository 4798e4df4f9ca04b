"""End to end: a cell of separate processes, a router and three daemons, driven only
through ``celld ctl`` (issue 12, "Done means").

``celld router`` on a free 127.0.0.1 port; daemon ``a`` runs station s1 in peer mode
(``[zenoh] connect`` in its file), ``b`` runs s2 in client mode (``celld run
--connect``), ``c`` runs s3 and s4 in client mode (``connect`` in its file): simulated
stations at 20x with two part types each (triangle, tab: quick to plan). The tests
share the cell and run in file order (each leaves it whole): list, a duplicate station
refused, a cell-wide part switch, events from every station, a flooding client,
SIGKILL and restart of a daemon, SIGKILL and restart of the router, and at the end
every part accounted for exactly once (counters, and the events ``celld ctl watch``
printed: none lost).
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import pytest
import zenoh
from cell_harness import Cell, DaemonSpec
from daemon_harness import client_config

from tests.celld.conftest import write_station

pytestmark = pytest.mark.timeout(240)

STATIONS = ["s1", "s2", "s3", "s4"]
SEEDS = {"s1": 11, "s2": 12, "s3": 13, "s4": 14}
LIBRARY = '["parts/triangle.toml", "parts/tab.toml"]'


def _station(directory: Path, name: str) -> Path:
    """The fast test station with a two-part library (triangle selected)."""
    path = write_station(directory, name=name, part="triangle", seed=SEEDS.get(name, 5))
    text = path.read_text().replace(
        'parts = ["parts/bracket.toml", "parts/triangle.toml", "parts/tab.toml"]',
        f"parts = {LIBRARY}")
    assert LIBRARY in text
    path.write_text(text)
    return path


SPECS = [
    DaemonSpec("a", ["s1"], _station, mode="peer", connect_in_file=True),
    DaemonSpec("b", ["s2"], _station),
    DaemonSpec("c", ["s3", "s4"], _station, connect_in_file=True),
]


def _finished(c: dict[str, Any]) -> int:
    return int(c["oriented"] + c["recovered"] + c["rejected"] + sum(c["recognized"].values()))


@pytest.fixture(scope="module")
def cell(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cell]:
    c = Cell(tmp_path_factory.mktemp("cell"))
    try:
        c.start_router()
        for spec in SPECS:
            c.start_daemon(spec)
        for spec in SPECS:
            c.wait_ready(spec.label)
        # every station has planned and finished a part
        assert c.wait_for(lambda: all(c.events_of(s) for s in STATIONS), 60), (
            {s: len(c.events_of(s)) for s in STATIONS}, c.tails())
        yield c
    finally:
        c.close()


def test_list_and_all_status_show_the_four_stations(cell: Cell) -> None:
    """ctl list: the four stations of three daemons; ctl --all status: a line each."""
    assert cell.alive() == STATIONS
    code, lines, err = cell.ctl("--all", "status")
    assert code == 0, err
    assert [x["station"] for x in lines] == STATIONS
    assert all(x["ok"] is True and x["cell"] == "c1" and x["part"] == "triangle"
               for x in lines), lines
    # the peer daemon behind the router is told its name check cannot see other peers
    warning = "cannot see the station names of other peer daemons"
    assert warning in cell.daemons["a"].log()
    assert warning not in cell.daemons["b"].log() + cell.daemons["c"].log()


def test_a_daemon_with_a_station_name_already_alive_is_refused(cell: Cell) -> None:
    """A fourth daemon announcing s3 (alive in daemon c) exits 1 naming the station, the
    cell and the router's endpoint; s3 stays with daemon c."""
    before = cell.status(["s3"])["s3"]["seq"]
    d = cell.start_daemon(DaemonSpec("dup", ["s3"], _station))
    try:
        code = d.proc.wait(40)
        log = d.log()
    finally:
        cell.daemons.pop("dup").close()
    assert code == 1, log
    refusal = [x for x in log.splitlines() if x.startswith("celld run:")]
    assert len(refusal) == 1, log
    assert "'s3'" in refusal[0] and "'c1'" in refusal[0] and cell.endpoint in refusal[0]
    assert "already alive" in refusal[0]
    assert cell.alive() == STATIONS
    assert cell.status(["s3"])["s3"]["seq"] >= before


def test_all_part_switches_every_station_and_events_come_from_each(cell: Cell) -> None:
    """ctl --all part tab: four ok lines; then every station finishes tab parts, seen
    as events from each of them."""
    n0 = {s: len(cell.events_of(s)) for s in STATIONS}
    code, lines, err = cell.ctl("--all", "part", "tab")
    assert code == 0, (lines, err)
    assert [x["station"] for x in lines] == STATIONS and all(x["ok"] for x in lines)
    assert cell.wait_for(lambda: all(any(e["part"] == "tab" for e in cell.events_of(s)[n0[s]:])
                                     for s in STATIONS), 40), (
        {s: [e["part"] for e in cell.events_of(s)[n0[s]:]] for s in STATIONS}, cell.tails())
    status = cell.status(STATIONS)
    assert all(status[s]["part"] == "tab" for s in STATIONS), status


def test_a_client_flooding_one_station_leaves_the_others_answering(cell: Cell) -> None:
    """Two threads flood s1 with refused commands through the router (as fast as it
    answers: hundreds a second); two ctl status of s2, s3 and s4 meanwhile all answer
    (exit 0, no timeout line) within their 2 s timeout, and s1 still answers after."""
    stop = threading.Event()
    answered = [0]
    lock = threading.Lock()
    session = zenoh.open(client_config(cell.endpoint))

    def flood() -> None:
        while not stop.is_set():
            for r in session.get("celld/c1/s1/cmd/part", payload='{"part": "nope"}',
                                 timeout=2.0):
                if r.ok is not None:
                    with lock:
                        answered[0] += 1

    threads = [threading.Thread(target=flood) for _ in range(2)]
    for t in threads:
        t.start()
    rounds: list[tuple[int, float, str]] = []
    try:
        while len(rounds) < 2:
            t0 = time.monotonic()
            code, lines, err = cell.ctl("status", "-s", "s2", "-s", "s3", "-s", "s4",
                                        "--timeout", "2")
            rounds.append((code, time.monotonic() - t0, err))
            assert code == 0 and len(lines) == 3 and all(x["ok"] for x in lines), (
                rounds, lines, cell.tails())
    finally:
        stop.set()
        for t in threads:
            t.join(10)
        session.close()
    print(f"flood: {answered[0]} replies from s1; ctl rounds {rounds}")
    assert answered[0] > 100, f"not a flood: {answered[0]} replies"
    assert cell.status(["s1"])["s1"]["ok"] is True


def test_sigkill_of_a_daemon_and_its_restart(cell: Cell) -> None:
    """SIGKILL of daemon b: its station s2 is gone from the cell within 5 s (the time is
    taken on the observer's session, then ctl list confirms); restarted, s2 rejoins with
    its persisted counters and part type (tab, switched by ctl, not its file's)."""
    assert cell.kill_daemon("b") == -signal.SIGKILL
    t0 = time.monotonic()
    try:
        assert cell.wait_for(lambda: "s2" not in cell.alive_now(), 5.0, poll_s=0.05), (
            cell.tails())
        gone_s = time.monotonic() - t0
        print(f"s2 gone from the cell {gone_s:.2f} s after SIGKILL")
        assert gone_s < 5.0
        assert cell.alive() == ["s1", "s3", "s4"]
        saved = json.loads((cell.dir / "b" / "state" / "stations" / "s2.json").read_text())
    finally:  # the later tests need the whole cell
        cell.start_daemon(SPECS[1])
        cell.wait_ready("b")
    assert cell.wait_for(lambda: cell.alive_now() == STATIONS, 10), cell.tails()
    assert cell.alive() == STATIONS
    st = cell.status(["s2"])["s2"]
    assert st["part"] == "tab", st
    assert st["counters"]["parts_in"] >= saved["counters"]["parts_in"], (st, saved)
    assert st["seq"] >= saved["counters"]["parts_in"], (st, saved)


def _finished_between(log: str, t0: float, t1: float) -> int:
    n = 0
    for line in log.splitlines():
        if not line.startswith("{"):
            continue
        doc = json.loads(line)
        if doc.get("event") == "part finished":
            t = datetime.fromisoformat(doc["timestamp"]).timestamp()
            n += t0 <= t <= t1
    return n


def test_router_killed_and_restarted(cell: Cell) -> None:
    """SIGKILL of the router: every station keeps orienting meanwhile (parts finished in
    each daemon's log during the outage); restarted on its port, the observer's client
    session sees the four stations and events from each again within 10 s, and ctl list
    shows the four."""
    before = cell.status(STATIONS)
    cell.kill_router()
    killed = time.time()
    time.sleep(3.0)
    cell.start_router()
    restarted_wall, restarted = time.time(), time.monotonic()
    assert cell.wait_for(lambda: cell.alive_now() == STATIONS, 10, poll_s=0.1), cell.tails()
    rejoined_s = time.monotonic() - restarted
    print(f"four stations alive again {rejoined_s:.2f} s after the router's READY")
    assert rejoined_s < 10.0

    def fresh(station: str) -> bool:
        with cell._lock:
            return any(t > restarted and st == station for t, st, _ in cell.events)

    assert cell.wait_for(lambda: all(fresh(s) for s in STATIONS),
                         10.0 - (time.monotonic() - restarted)), cell.tails()
    assert cell.alive() == STATIONS
    for label, spec in (("a", SPECS[0]), ("b", SPECS[1]), ("c", SPECS[2])):
        log = cell.daemons[label].log()
        assert _finished_between(log, killed, restarted_wall) >= len(spec.stations), (
            label, cell.tails())
    after = cell.status(STATIONS)
    for s in STATIONS:
        assert after[s]["counters"]["parts_in"] > before[s]["counters"]["parts_in"], s


def test_every_part_is_accounted_for_exactly_once(cell: Cell) -> None:
    """ctl --all stop: every station stops with balanced counters (each part entered is
    finished once); no part number is published twice, none beyond the counters; and
    ``celld ctl watch event --history``, running since the router first started, printed
    every part's event exactly once, through the daemon's SIGKILL and the router's
    restart, and reported no loss."""
    code, lines, err = cell.ctl("--all", "stop")
    assert code == 0, (lines, err)

    def stopped() -> bool:
        return all(st["state"] == "Stopped" for st in cell.status(STATIONS).values())

    assert cell.wait_for(stopped, 40), (cell.status(STATIONS), cell.tails())
    time.sleep(0.5)  # the last events reach the observer
    for s, st in cell.status(STATIONS).items():
        c = st["counters"]
        assert c["parts_in"] == _finished(c), (s, c)
        seqs = [e["seq"] for e in cell.events_of(s)]
        assert len(seqs) == len(set(seqs)), (s, sorted(seqs))
        assert set(seqs) <= set(range(1, c["parts_in"] + 1)), (s, sorted(seqs), c)
    # No event lost: `celld ctl watch event --history` (advanced subscribers) printed
    # every part's event exactly once, those published while the router was down and
    # while daemon b was restarting included (recovered from the stations' caches).
    def all_watched() -> bool:
        return all(sorted(e["seq"] for e in cell.watched_of(s)) == list(
            range(1, st["counters"]["parts_in"] + 1)) for s, st in final.items())

    final = cell.status(STATIONS)
    assert cell.wait_for(all_watched, 15), (
        {s: sorted(e["seq"] for e in cell.watched_of(s)) for s in STATIONS},
        {s: st["counters"]["parts_in"] for s, st in final.items()}, cell.losses)
    assert cell.losses == []
