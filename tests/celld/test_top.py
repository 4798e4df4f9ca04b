"""The live cell view (``celld.top``) on scripted stations: the alarms contract, a
station that does not answer a command, and the model's rules.

The scripted stations are bare Zenoh declarations on a router session (free 127.0.0.1
port, scouting off) speaking the keys of the shared contract (``alive``, ``status``,
``alarms``, the ``alarm`` publication); the view is :class:`celld.top.CellTop` on
:func:`celld.client.client_session`, headless under textual's Pilot. The real daemon
is exercised in ``tests/e2e/test_top_daemon.py``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import pytest
import zenoh
import zenoh.ext
from daemon_harness import free_port
from textual.pilot import Pilot
from textual.widgets import DataTable, Static

from celld.bus import session_config
from celld.client import client_session
from celld.config import ZenohConfig
from celld.top import (
    LAST_EVENTS,
    CellTop,
    PartChoice,
    Publication,
    StationView,
    apply_alarm,
    apply_alarms,
    apply_state,
    apply_status,
    command_text,
    detail_text,
    row_cells,
)


def alarm(ident: int, *, ack_time: float | None = None, kind: str = "device_fault") -> dict[
        str, Any]:
    return {"id": ident, "kind": kind, "category": "fault", "message": f"alarm {ident}",
            "time": 1_800_000_000.0 + ident, "ack_time": ack_time}


class ScriptedStation:
    """One station's keys on ``side``: token, status, optionally ``alarms``."""

    def __init__(self, side: zenoh.Session, name: str, *, alarms: list[dict[str, Any]] | None,
                 ) -> None:
        self.prefix = f"celld/c1/{name}"
        self.status: dict[str, Any] = {
            "ok": True, "station": name, "state": "Execute", "phase": "waiting",
            "part": "bracket", "pending_part": None, "parts": ["bracket", "tab"],
            "counters": {"parts_in": 7, "oriented": 5, "recovered": 1, "rejected": 1,
                         "faults": 0},
            "throughput": {"bracket": {"parts_per_min": 2.5}},
        }
        self.alarms = alarms
        self._decls: list[Any] = [side.declare_queryable(f"{self.prefix}/status",
                                                         self._answer(lambda: self.status))]
        if alarms is not None:
            self.status["alarms_active"] = len(alarms)
            self._decls.append(side.declare_queryable(
                f"{self.prefix}/alarms",
                self._answer(lambda: {"ok": True, "station": name, "active": self.alarms,
                                      "history": self.alarms})))
        self.pub = side.declare_publisher(f"{self.prefix}/alarm")
        self._decls.append(self.pub)
        self._decls.append(side.liveliness().declare_token(f"{self.prefix}/alive"))

    def _answer(self, doc: Callable[[], Mapping[str, Any]]) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:  # a Zenoh thread
            query.reply(str(query.key_expr), json.dumps(doc()))
            query.drop()

        return on_query

    def close(self) -> None:
        for d in self._decls:
            d.undeclare()


@pytest.fixture
def side_and_endpoint() -> Iterator[tuple[zenoh.Session, str]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    side = zenoh.open(session_config(ZenohConfig(mode="router", listen=(endpoint,))))
    try:
        yield side, endpoint
    finally:
        side.close()


async def until(pilot: Pilot[None], pred: Callable[[], bool], timeout: float) -> bool:
    """Let the app run until ``pred()`` holds (True) or ``timeout`` s pass (False)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        await pilot.pause(0.05)
    return pred()


def cell(app: CellTop, station: str, column: str) -> str | None:
    """The text the table shows for ``station`` in ``column`` (None: no such row)."""
    table: DataTable[object] = app.query_one("#stations", DataTable)
    return str(table.get_cell(station, column)) if station in table.rows else None


def text(app: CellTop, widget: str) -> str:
    return str(app.query_one(widget, Static).render())


async def test_alarms_count_follows_the_query_and_the_alarm_publications(
        side_and_endpoint: tuple[zenoh.Session, str]) -> None:
    """A station answering ``alarms`` shows its active alarms (count in the row, messages
    in the detail pane); an ``alarm`` raise adds one, an acknowledgement removes one; a
    station that answers no ``alarms`` query shows ``-``; a command to a station without
    the command's queryable says no reply."""
    side, endpoint = side_and_endpoint
    f1 = ScriptedStation(side, "f1", alarms=[alarm(1)])
    f2 = ScriptedStation(side, "f2", alarms=None)
    session = client_session([endpoint])
    try:
        app = CellTop(session, "c1", timeout=1.0, poll_s=30.0)
        async with app.run_test(size=(160, 30)) as pilot:
            assert await until(pilot, lambda: cell(app, "f1", "alarms") == "1", 10.0), \
                cell(app, "f1", "alarms")
            assert await until(pilot, lambda: cell(app, "f2", "in") == "7", 10.0)
            assert cell(app, "f2", "alarms") == "-"
            assert cell(app, "f1", "rate") == "2.5"
            assert (cell(app, "f1", "oriented"), cell(app, "f1", "rejected")) == ("5", "1")
            assert app.selected() == "f1"
            assert "[1]" in text(app, "#detail") and "alarm 1" in text(app, "#detail")

            f1.pub.put(json.dumps({"station": "f1", **alarm(2, kind="reject_rate")}))
            assert await until(pilot, lambda: cell(app, "f1", "alarms") == "2", 10.0)
            assert "reject_rate: alarm 2" in text(app, "#detail")
            f1.pub.put(json.dumps({"station": "f1", **alarm(1, ack_time=time.time())}))
            assert await until(pilot, lambda: cell(app, "f1", "alarms") == "1", 10.0)
            assert "alarm 1" not in text(app, "#detail")

            await pilot.press("down")
            assert app.selected() == "f2"
            await pilot.press("h")
            assert await until(pilot, lambda: "f2: hold: no reply within 1 s"
                               in text(app, "#message"), 10.0), text(app, "#message")
    finally:
        session.close()
        f1.close()
        f2.close()


async def test_the_view_keeps_updating_while_the_part_choice_is_open(
        side_and_endpoint: tuple[zenoh.Session, str]) -> None:
    """With the part choice on top (``p``), a publication still updates the table below
    it; Escape closes the choice without a command."""
    side, endpoint = side_and_endpoint
    f1 = ScriptedStation(side, "f1", alarms=[])
    session = client_session([endpoint])
    try:
        app = CellTop(session, "c1", timeout=1.0, poll_s=30.0)
        async with app.run_test(size=(160, 30)) as pilot:
            assert await until(pilot, lambda: cell(app, "f1", "alarms") == "0", 10.0)
            await pilot.press("p")
            assert await until(pilot, lambda: isinstance(app.screen, PartChoice), 10.0)
            f1.pub.put(json.dumps({"station": "f1", **alarm(9)}))
            assert await until(pilot, lambda: cell(app, "f1", "alarms") == "1", 10.0)
            assert isinstance(app.screen, PartChoice)
            await pilot.press("escape")
            assert await until(pilot, lambda: not isinstance(app.screen, PartChoice), 10.0)
            assert "part" not in text(app, "#message")
    finally:
        session.close()
        f1.close()


async def test_a_reply_that_comes_in_after_the_app_exited_is_dropped(
        side_and_endpoint: tuple[zenoh.Session, str]) -> None:
    """A query's result or a publication handled while (or after) the app exits, its
    widgets gone, is dropped without an error (a worker's error would end the app with
    WorkerFailed)."""
    side, endpoint = side_and_endpoint
    f1 = ScriptedStation(side, "f1", alarms=None)
    session = client_session([endpoint])
    try:
        app = CellTop(session, "c1", timeout=1.0, poll_s=30.0)
        async with app.run_test(size=(160, 30)) as pilot:
            assert await until(pilot, lambda: cell(app, "f1", "in") == "7", 10.0)
            await pilot.press("q")
        app.on_publication(Publication("f1", "state", {"state": "Held", "phase": "held"}))
        app.message("late")
        assert app.views["f1"].state == "Held"
    finally:
        session.close()
        f1.close()


async def test_a_station_appears_goes_and_comes_back_with_its_token(
        side_and_endpoint: tuple[zenoh.Session, str]) -> None:
    """A station whose token appears while the view runs gets a row; the token undeclared,
    the row says gone (and the station is no longer polled); declared again, it is
    back with its status."""
    side, endpoint = side_and_endpoint
    session = client_session([endpoint])
    f1 = None
    try:
        app = CellTop(session, "c1", timeout=1.0, poll_s=0.2)
        async with app.run_test(size=(160, 30)) as pilot:
            await pilot.pause(0.3)
            assert cell(app, "f1", "state") is None
            f1 = ScriptedStation(side, "f1", alarms=None)
            assert await until(pilot, lambda: cell(app, "f1", "state") == "Execute", 10.0)
            f1.close()
            assert await until(pilot, lambda: cell(app, "f1", "state") == "gone", 5.0)
            assert "f1: gone" in text(app, "#message")
            await pilot.pause(0.5)  # polls go by: a gone station stays gone
            assert cell(app, "f1", "state") == "gone"
            await pilot.press("h")
            assert "f1: gone: hold not sent" in text(app, "#message")
            f1 = ScriptedStation(side, "f1", alarms=None)
            f1.status["state"] = "Held"
            assert await until(pilot, lambda: cell(app, "f1", "state") == "Held", 10.0)
    finally:
        session.close()
        if f1 is not None:
            f1.close()


async def test_a_token_or_sample_on_a_wildcard_key_is_no_station(
        side_and_endpoint: tuple[zenoh.Session, str]) -> None:
    """A liveliness token declared on ``celld/c1/*/alive`` names no station: no row, no
    query on it (a wildcard would reach every station), and the view goes on."""
    side, endpoint = side_and_endpoint
    wild = side.liveliness().declare_token("celld/c1/*/alive")
    f1 = ScriptedStation(side, "f1", alarms=None)
    session = client_session([endpoint])
    try:
        app = CellTop(session, "c1", timeout=1.0, poll_s=0.2)
        async with app.run_test(size=(160, 30)) as pilot:
            assert await until(pilot, lambda: cell(app, "f1", "in") == "7", 10.0)
            await pilot.pause(0.5)  # polls go by
            table: DataTable[object] = app.query_one("#stations", DataTable)
            assert list(app.views) == ["f1"] and table.row_count == 1
    finally:
        session.close()
        f1.close()
        wild.undeclare()


def event(seq: int) -> dict[str, Any]:
    return {"seq": seq, "part": "bracket", "result": "oriented", "actions": 1,
            "cycle_s": 10.0 + seq, "final_edge": [0, 1], "recoveries": 0, "reason": None}


async def test_last_events_come_from_the_publishers_cache(
        side_and_endpoint: tuple[zenoh.Session, str]) -> None:
    """Events published before the view started (kept in the station's advanced
    publisher's cache) are shown at once, for a station alive at the start and for one
    that appears later; the cache's older events beyond the pane's length are not."""
    side, endpoint = side_and_endpoint
    pubs: list[Any] = []
    stations: list[ScriptedStation] = []

    def station_with_events(name: str, n: int) -> None:
        pub = zenoh.ext.declare_advanced_publisher(
            side, f"celld/c1/{name}/event", cache=zenoh.ext.CacheConfig(100),
            publisher_detection=True)
        pubs.append(pub)
        for k in range(1, n + 1):
            pub.put(json.dumps(event(k)))
        stations.append(ScriptedStation(side, name, alarms=None))

    station_with_events("f1", LAST_EVENTS + 4)
    session = client_session([endpoint])
    try:
        app = CellTop(session, "c1", timeout=1.0, poll_s=30.0)
        async with app.run_test(size=(160, 40)) as pilot:
            newest = f"#{LAST_EVENTS + 4} bracket oriented"
            assert await until(pilot, lambda: cell(app, "f1", "last") == newest, 10.0), \
                cell(app, "f1", "last")
            assert [e["seq"] for e in app.views["f1"].events] == list(
                range(LAST_EVENTS + 4, 4, -1))
            assert "#5 bracket oriented, 1 action, 15.0 s" in text(app, "#detail")
            station_with_events("f2", 2)
            assert await until(pilot, lambda: cell(app, "f2", "last") == "#2 bracket oriented",
                               10.0), cell(app, "f2", "last")
    finally:
        session.close()
        for st in stations:
            st.close()
        for p in pubs:
            p.undeclare()


def test_an_acknowledged_alarm_leaves_the_active_ones() -> None:
    """``alarm`` publications: a raise is active, its acknowledgement (ack_time set) is
    not; an unrelated acknowledgement leaves the others."""
    v = StationView("s")
    assert row_cells(v)["alarms"] == "-"
    v = apply_alarm(v, alarm(3))
    v = apply_alarm(v, alarm(4))
    assert [a["id"] for a in v.alarms or ()] == [4, 3] and row_cells(v)["alarms"] == "2"
    v = apply_alarm(v, alarm(3, ack_time=5.0))
    assert [a["id"] for a in v.alarms or ()] == [4]
    v = apply_alarms(v, {"ok": False, "error": "no reply within 3 s", "timeout": True})
    assert [a["id"] for a in v.alarms or ()] == [4]
    v = apply_alarms(v, {"ok": True, "active": [], "history": [alarm(4, ack_time=6.0)]})
    assert row_cells(v)["alarms"] == "0"


def test_row_of_a_station_gone_pending_part_and_status_alarm_count() -> None:
    """A status without an alarms answer gives the row ``alarms_active``; a pending part
    shows after an arrow; a refused status changes nothing; a station gone says gone."""
    v = apply_status(StationView("s"), {"ok": True, "state": "Execute", "phase": "acting",
                                         "part": "tab", "pending_part": "bracket",
                                         "alarms_active": 3})
    row = row_cells(v)
    assert (row["state"], row["phase"], row["part"], row["alarms"]) == (
        "Execute", "acting", "tab -> bracket", "3")
    assert row_cells(apply_status(v, {"ok": False, "error": "x"})) == row
    gone = row_cells(StationView("s", alive=False, state="Execute"))
    assert gone["state"] == "gone"


def test_a_status_older_than_the_last_transition_keeps_the_published_state() -> None:
    """A status reply sent before the last ``state`` publication (station time ``t_s``)
    updates the counters but not the state; a later one sets both."""
    v = apply_state(StationView("s"), {"state": "Execute", "phase": "acting",
                                       "part": "tab", "t_s": 10.0})
    old = {"ok": True, "state": "Execute", "phase": "waiting", "part": "tab", "t_s": 9.5,
           "counters": {"parts_in": 4}}
    v = apply_status(v, old)
    assert (v.phase, row_cells(v)["in"]) == ("acting", "4")
    v = apply_status(v, {**old, "phase": "sensing", "t_s": 10.5,
                         "counters": {"parts_in": 5}})
    assert (v.phase, row_cells(v)["in"]) == ("sensing", "5")


def test_detail_pane_lists_active_alarms_with_their_repeats() -> None:
    """The detail pane names each active alarm (id, category, kind, message) and, for
    one raised again while active, how often and its latest message."""
    v = apply_alarms(StationView("s"), {"ok": True, "active": [
        {**alarm(2), "count": 3, "last_message": "again"}, alarm(1, kind="plan_failed")]})
    pane = detail_text(v).splitlines()
    assert pane[-3] == "active alarms:"
    assert pane[-2].startswith("  [2] ") and pane[-2].endswith(
        "fault device_fault: alarm 2 (x3, last: again)")
    assert pane[-1].endswith("fault plan_failed: alarm 1")
    assert detail_text(StationView("s")).splitlines()[-1] == "active alarms: -"


def test_command_message_says_ok_refused_or_no_reply() -> None:
    """The message line of each kind of reply."""
    assert command_text("s1", "hold", {"ok": True, "state": "Holding"}) == \
        "s1: hold: ok (state Holding)"
    assert command_text("s1", "reset", {"ok": False, "error": "'reset' is not allowed"}) \
        == "s1: reset: refused: 'reset' is not allowed"
    assert command_text("s1", "start", {"ok": False, "timeout": True,
                                        "error": "no reply within 3 s"}) == \
        "s1: start: no reply within 3 s"
