"""The cell client: alive stations, one reply document per station, queries in parallel.

The stations here are bare Zenoh queryables on a router session (free 127.0.0.1 port,
scouting off); the client is :func:`celld.client.client_session` connected to it.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh
from daemon_harness import free_port

from celld.bus import session_config
from celld.client import CellClient, client_session, station_name_problem
from celld.config import ZenohConfig


@pytest.fixture
def pair() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    station_side = zenoh.open(session_config(ZenohConfig(mode="router", listen=(endpoint,))))
    client = client_session([endpoint])
    try:
        yield station_side, client
    finally:
        client.close()
        station_side.close()


def _wait_tokens(cell: CellClient, n: int) -> list[str]:
    deadline = time.monotonic() + 5
    names = cell.alive()
    while len(names) < n and time.monotonic() < deadline:
        time.sleep(0.05)
        names = cell.alive()
    return names


def test_alive_lists_each_station_once_sorted_and_ignores_other_cells(
        pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    """alive() is the sorted station names with a token in this cell, nothing else."""
    side, client = pair
    tokens = [side.liveliness().declare_token(k) for k in
              ("celld/c1/zeta/alive", "celld/c1/alpha/alive", "celld/c2/other/alive",
               "celld/c1/alpha/notalive")]
    try:
        assert _wait_tokens(CellClient(client, "c1", timeout=1.0), 2) == ["alpha", "zeta"]
    finally:
        for t in tokens:
            t.undeclare()


def test_query_gives_one_doc_per_station_and_a_timeout_doc_for_a_silent_one(
        pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    """Answered stations get their reply; one nobody answers for gets the timeout doc."""
    side, client = pair
    got: list[tuple[str, Any]] = []

    def answer(query: zenoh.Query) -> None:
        payload = None if query.payload is None else json.loads(query.payload.to_bytes())
        got.append((str(query.key_expr), payload))
        name = str(query.key_expr).split("/")[2]
        query.reply(query.key_expr, json.dumps({"ok": True, "station": name}))

    held: list[zenoh.Query] = []  # a stuck station: its queries are never answered
    qs = [side.declare_queryable(f"celld/c1/{n}/cmd/part", answer) for n in ("a", "b")]
    qs.append(side.declare_queryable("celld/c1/stuck/cmd/part", held.append))
    try:
        out = CellClient(client, "c1", timeout=0.5).query(["b", "a", "ghost", "a", "stuck"],
                                                          "cmd/part", {"part": "tab"})
    finally:
        for q in qs:
            q.undeclare()
    assert list(out) == ["b", "a", "ghost", "stuck"]
    assert len(held) == 1
    assert out["stuck"] == {"ok": False, "timeout": True, "error": "no reply within 0.5 s"}
    assert out["a"] == {"ok": True, "station": "a"}
    assert out["b"] == {"ok": True, "station": "b"}
    assert out["ghost"] == {"ok": False, "timeout": True, "error": "no reply within 0.5 s"}
    assert sorted(got) == [("celld/c1/a/cmd/part", {"part": "tab"}),
                           ("celld/c1/b/cmd/part", {"part": "tab"})]


def test_queries_to_all_stations_are_in_flight_together(
        pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    """Each station answers only once the other's query has arrived: sequential queries
    would leave the first one unanswered (a timeout doc)."""
    side, client = pair
    arrived: list[zenoh.Query] = []
    both = threading.Event()
    lock = threading.Lock()

    def hold(query: zenoh.Query) -> None:  # a Zenoh thread: never block it
        with lock:
            arrived.append(query)
            if len(arrived) == 2:
                both.set()

    def replier() -> None:
        if both.wait(5):
            for q in arrived:
                q.reply(q.key_expr, json.dumps({"ok": True, "key": str(q.key_expr)}))
                q.drop()

    qs = [side.declare_queryable(f"celld/c1/{n}/status", hold) for n in ("a", "b")]
    t = threading.Thread(target=replier)
    t.start()
    try:
        out = CellClient(client, "c1", timeout=2.0).query(["a", "b"], "status")
    finally:
        both.set()
        t.join()
        for q in qs:
            q.undeclare()
    assert out == {"a": {"ok": True, "key": "celld/c1/a/status"},
                   "b": {"ok": True, "key": "celld/c1/b/status"}}


def test_bad_replies_become_error_docs_and_cell_query_collects_every_reply(
        pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    """A non-JSON reply and a Zenoh error reply are ok=false docs; cell_query lists all."""
    side, client = pair

    def garbage(query: zenoh.Query) -> None:
        query.reply(query.key_expr, "not json")

    def error(query: zenoh.Query) -> None:
        query.reply_err("broken")

    def reload_a(query: zenoh.Query) -> None:
        query.reply("celld/c1/cmd/reload", json.dumps({"ok": True, "daemon": "a"}))

    decls = [side.declare_queryable("celld/c1/x/status", garbage),
             side.declare_queryable("celld/c1/y/status", error),
             side.declare_queryable("celld/c1/cmd/reload", reload_a)]
    cell = CellClient(client, "c1", timeout=1.0)
    try:
        out = cell.query(["x", "y"], "status")
        reload = cell.cell_query("cmd/reload")
        nothing = cell.cell_query("cmd/none", timeout=0.2)
    finally:
        for d in decls:
            d.undeclare()
    assert out == {"x": {"ok": False, "error": "reply is not JSON"},
                   "y": {"ok": False, "error": "broken"}}
    assert reload == [{"ok": True, "daemon": "a"}]
    assert nothing == []


@pytest.mark.parametrize("name", ["*", "**", "a/b", "", "a b", "st$"])
def test_a_station_name_that_is_not_a_key_chunk_is_refused(
        name: str, pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    """A wildcard or a slash would address other stations: refused before any query."""
    assert station_name_problem(name) is not None
    with pytest.raises(ValueError, match="station name"):
        CellClient(pair[1], "c1").query([name], "status")
