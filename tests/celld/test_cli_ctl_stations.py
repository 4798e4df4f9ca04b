"""celld ctl over several stations: -s repeatable, --all, one line per station, exit codes.

The stations are bare queryables and liveliness tokens on a router session (free
127.0.0.1 port, scouting off); ``celld ctl`` connects to it as it would to a cell router.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh
from daemon_harness import free_port

from celld.bus import session_config
from celld.cli import main
from celld.config import ZenohConfig


class Cell:
    def __init__(self, session: zenoh.Session, endpoint: str) -> None:
        self.session = session
        self.endpoint = endpoint
        self.decls: list[Any] = []
        self.asked: list[tuple[str, Any]] = []

    def station(self, name: str, *, ok: bool = True, answers: bool = True) -> None:
        """A station ``name`` of cell c1: alive; answers status and cmd/* (or never)."""
        def answer(query: zenoh.Query) -> None:
            payload = None if query.payload is None else json.loads(query.payload.to_bytes())
            self.asked.append((str(query.key_expr), payload))
            doc = {"ok": True} if ok else {"ok": False, "error": "not allowed"}
            query.reply(query.key_expr, json.dumps(doc))

        self.decls.append(self.session.liveliness().declare_token(f"celld/c1/{name}/alive"))
        if answers:
            for key in ("status", "cmd/part", "cmd/hold"):
                self.decls.append(self.session.declare_queryable(f"celld/c1/{name}/{key}",
                                                                 answer))

    def ctl(self, capsys: pytest.CaptureFixture[str], *args: str
            ) -> tuple[int, list[dict[str, Any]], str]:
        code = main(["ctl", "--connect", self.endpoint, "--cell", "c1", "--timeout", "0.5",
                     *args])
        out, err = capsys.readouterr()
        return code, [json.loads(x) for x in out.splitlines() if x.strip()], err


@pytest.fixture
def cell() -> Iterator[Cell]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    s = zenoh.open(session_config(ZenohConfig(mode="router", listen=(ep,))))
    c = Cell(s, ep)
    try:
        yield c
    finally:
        for d in c.decls:
            d.undeclare()
        s.close()


def test_s_before_and_after_the_action_address_each_station_once(
        cell: Cell, capsys: pytest.CaptureFixture[str]) -> None:
    """-s a part tab -s b -s a: a and b each get one query and one line with "station"."""
    cell.station("a")
    cell.station("b")
    code, lines, _ = cell.ctl(capsys, "-s", "a", "part", "tab", "-s", "b", "-s", "a")
    assert code == 0
    assert lines == [{"station": "a", "ok": True}, {"station": "b", "ok": True}]
    assert sorted(cell.asked) == [("celld/c1/a/cmd/part", {"part": "tab"}),
                                  ("celld/c1/b/cmd/part", {"part": "tab"})]


def test_all_addresses_every_alive_station(cell: Cell,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    """--all hold: one query per alive station, sorted by name."""
    for n in ("c", "a", "b"):
        cell.station(n)
    code, lines, _ = cell.ctl(capsys, "--all", "hold")
    assert code == 0
    assert [x["station"] for x in lines] == ["a", "b", "c"]
    assert sorted(k for k, _ in cell.asked) == [f"celld/c1/{n}/cmd/hold" for n in "abc"]


def test_a_silent_station_gets_its_line_and_exit_3_over_a_refusal(
        cell: Cell, capsys: pytest.CaptureFixture[str]) -> None:
    """ok, refused and silent stations: three lines; exit 3 wins over 1; stderr names it."""
    cell.station("a")
    cell.station("b", ok=False)
    code, lines, err = cell.ctl(capsys, "status", "-s", "a", "-s", "b", "-s", "ghost")
    assert code == 3
    assert lines == [{"station": "a", "ok": True},
                     {"station": "b", "ok": False, "error": "not allowed"},
                     {"station": "ghost", "ok": False, "timeout": True,
                      "error": "no reply within 0.5 s"}]
    assert "station ghost: no reply within 0.5 s" in err
    code, lines, _ = cell.ctl(capsys, "status", "-s", "a", "-s", "b")
    assert code == 1 and len(lines) == 2


def test_several_alive_without_s_or_all_is_refused_and_bad_combinations_too(
        cell: Cell, capsys: pytest.CaptureFixture[str]) -> None:
    """Ambiguity and -s with --all exit 1 before any command is sent."""
    cell.station("a")
    cell.station("b")
    code, lines, err = cell.ctl(capsys, "hold")
    assert code == 1 and lines == [] and "--all" in err
    code, _, err = cell.ctl(capsys, "--all", "hold", "-s", "a")
    assert code == 1 and "not both" in err
    code, _, err = cell.ctl(capsys, "watch", "--all", "-s", "a")
    assert code == 1 and "not both" in err
    code, _, err = cell.ctl(capsys, "status", "-s", "*")
    assert code == 1 and "station name" in err
    assert cell.asked == []


def test_all_with_nothing_alive_exits_3(cell: Cell,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    """--all in an empty cell: no station alive, exit 3."""
    code, lines, err = cell.ctl(capsys, "--all", "status")
    assert code == 3 and lines == [] and "no station" in err
