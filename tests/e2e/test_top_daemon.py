"""``celld ctl top`` headless (textual's Pilot) against a real ``celld run`` process.

The daemon is a simulated station at a high time scale (a part about every second);
the view is :class:`celld.top.CellTop` on its own Zenoh client session, exactly as
``celld ctl top`` runs it. What a key does is checked through the daemon's own status
(the test's session), not only through the view's text. Also: a cell of two daemons
through a router (marked slow), and the command line itself on a pseudo-terminal and
without one.
"""

from __future__ import annotations

import os
import pty
import re
import select
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import pytest
import zenoh
from daemon_harness import ROOT, DaemonProcess, free_port
from textual.pilot import Pilot
from textual.widgets import DataTable, OptionList, Static

from celld.bus import session_config
from celld.client import CellClient, client_session
from celld.config import ZenohConfig
from celld.top import CellTop
from tests.celld.conftest import write_cell, write_station
from tests.celld.test_top import cell, until  # the Pilot helpers, written once

SCALE = 50.0


def start(tmp: Path, port: int | None = None) -> DaemonProcess:
    port = free_port() if port is None else port
    st = write_station(tmp, seed=3)
    cell = write_cell(tmp, [st], port=port)
    return DaemonProcess(tmp, ["run", "--config", str(cell), "--time-scale", str(SCALE)],
                         port=port)


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DaemonProcess]:
    d = start(tmp_path_factory.mktemp("top"))
    try:
        d.connect()
        d.subscribe("celld/c1/s1/event")
        running(d)
        yield d
    finally:
        d.close()


def running(d: DaemonProcess) -> None:
    """Wait until the daemon's station runs (planned and started: Execute), so that
    the tests time the view, not the daemon's start on a loaded machine."""
    assert d.wait_for(lambda: any(r.get("state") == "Execute"
                                  for r in d.query("celld/c1/s1/status")), 120.0), \
        d.log_tail()


def message(app: CellTop) -> str:
    return str(app.query_one("#message", Static).render())


def detail(app: CellTop) -> str:
    return str(app.query_one("#detail", Static).render())


@pytest.fixture
async def top(daemon: DaemonProcess) -> AsyncIterator[CellTop]:
    session = client_session([daemon.endpoint])
    try:
        yield CellTop(session, "c1", poll_s=0.5)
    finally:
        session.close()


async def test_top_shows_the_station_its_state_and_part(top: CellTop) -> None:
    """The station alive in the cell has a row with its PackML state (it autostarts:
    Execute) and the station file's part type."""
    async with top.run_test(size=(160, 30)) as pilot:
        assert await until(pilot, lambda: cell(top, "s1", "state") == "Execute", 20.0), \
            (cell(top, "s1", "state"), message(top))
        assert cell(top, "s1", "part") == "bracket"
        assert cell(top, "s1", "station") == "s1"
        assert top.selected() == "s1"


async def test_a_published_event_changes_the_counters_shown(daemon: DaemonProcess) -> None:
    """With the status poll slowed to a minute, a finished part still updates the counters
    at once: the row's parts in reaches the seq of a part published after the first
    counters were shown, and the last event column names it."""
    session = client_session([daemon.endpoint])
    try:
        app = CellTop(session, "c1", poll_s=60.0)
        async with app.run_test(size=(160, 30)) as pilot:
            assert await until(pilot, lambda: (cell(app, "s1", "in") or "-") != "-", 10.0)
            shown = int(cell(app, "s1", "in") or 0)

            def later() -> int | None:
                seqs = [ev["seq"] for ev in daemon.published("event") if ev["seq"] > shown]
                return max(seqs) if seqs else None

            assert await until(pilot, lambda: later() is not None, 20.0)
            seq = later()
            assert seq is not None
            assert await until(pilot, lambda: int(cell(app, "s1", "in") or 0) >= seq, 3.0), \
                (cell(app, "s1", "in"), seq)
            last = cell(app, "s1", "last") or ""
            assert last.startswith("#") and int(last[1:].split()[0]) >= seq, last
            assert "bracket" in last
    finally:
        session.close()


async def test_keys_hold_start_and_a_refused_reset(top: CellTop,
                                                   daemon: DaemonProcess) -> None:
    """``h`` holds the station (its status says Held), ``r`` from Held is refused with the
    station's error in the message line, ``s`` starts it again (status: Execute)."""
    async with top.run_test(size=(160, 30)) as pilot:
        assert await until(pilot, lambda: cell(top, "s1", "state") == "Execute", 20.0)
        await pilot.press("h")
        assert await until(pilot, lambda: "s1: hold: ok" in message(top), 5.0), message(top)
        assert await until(pilot, lambda: daemon.one("celld/c1/s1/status")["state"] == "Held",
                           30.0)
        assert await until(pilot, lambda: cell(top, "s1", "state") == "Held", 3.0)
        await pilot.press("r")
        assert await until(pilot, lambda: "s1: reset: refused:" in message(top), 5.0), \
            message(top)
        assert "reset" in message(top) and "not allowed" in message(top)
        assert daemon.one("celld/c1/s1/status")["state"] == "Held"
        await pilot.press("s")
        assert await until(pilot, lambda: "s1: start: ok" in message(top), 5.0), message(top)
        assert daemon.one("celld/c1/s1/status")["state"] == "Execute"


async def switch_part(pilot: Pilot[None], top: CellTop, daemon: DaemonProcess,
                      target: str) -> None:
    """Press ``p``, move to ``target`` in the offered part types, Enter; check the
    station's status and the row."""
    def planned() -> bool:
        return daemon.one("celld/c1/s1/status")["plans"][target]["ok"] is True

    assert await until(pilot, planned, 60.0)
    current = daemon.one("celld/c1/s1/status")["part"]
    await pilot.press("p")
    await pilot.pause(0.2)
    options = top.screen.query_one(OptionList)
    parts = [options.get_option_at_index(i).id for i in range(options.option_count)]
    assert parts == ["bracket", "triangle", "tab"]
    step = parts.index(target) - parts.index(current)
    for _ in range(abs(step)):
        await pilot.press("down" if step > 0 else "up")
    await pilot.press("enter")
    assert await until(pilot, lambda: f"s1: part {target}: ok" in message(top), 5.0), \
        message(top)
    st = daemon.one("celld/c1/s1/status")
    assert target in (st["part"], st["pending_part"]), st
    assert await until(pilot, lambda: target in (cell(top, "s1", "part") or ""), 3.0)


async def test_key_p_switches_the_part_type(top: CellTop, daemon: DaemonProcess) -> None:
    """``p`` offers the station's part types; choosing one switches the station (its
    status names it as the part or the pending part) and the row shows it."""
    async with top.run_test(size=(160, 30)) as pilot:
        assert await until(pilot, lambda: cell(top, "s1", "state") == "Execute", 20.0)
        await switch_part(pilot, top, daemon, "triangle")
        await switch_part(pilot, top, daemon, "bracket")


async def test_a_killed_daemon_s_station_is_shown_gone_within_5_s(tmp_path: Path) -> None:
    """SIGKILL the daemon: its row says gone within 5 s (the token's disappearance; the
    station coming back is tested on scripted stations in tests/celld/test_top.py)."""
    d = start(tmp_path)
    wait_up(d)
    session = client_session([d.endpoint])
    try:
        app = CellTop(session, "c1", poll_s=0.5)
        async with app.run_test(size=(160, 30)) as pilot:
            assert await until(pilot, lambda: cell(app, "s1", "state") not in (None, "gone"),
                               20.0)
            d.proc.kill()
            t0 = time.monotonic()
            assert await until(pilot, lambda: cell(app, "s1", "state") == "gone", 5.0)
            assert time.monotonic() - t0 < 5.0
            assert "s1: gone" in message(app)
            assert "gone since" in detail(app)
    finally:
        session.close()
        d.close()


def start_joining(tmp: Path, router: str, names: list[str]) -> DaemonProcess:
    """A daemon of the stations ``names`` joining the cell's router ``router``."""
    tmp.mkdir()
    files = [write_station(tmp, name=n, seed=3 + k) for k, n in enumerate(names)]
    cell = tmp / "cell.toml"
    listed = ", ".join(f'"{f.name}"' for f in files)
    cell.write_text(f"""
[cell]
name = "c1"
state_dir = "state"
stations = [{listed}]

[zenoh]
mode = "peer"
connect = ["{router}"]
""")
    return DaemonProcess(tmp, ["run", "--config", str(cell), "--time-scale", str(SCALE)])


@pytest.mark.slow  # two daemons plan their three stations: 13 s, 45 s on a loaded machine
async def test_a_cell_of_two_daemons_through_a_router(tmp_path: Path) -> None:
    """Through the cell's router the view shows the stations of two daemons (one with
    two stations); SIGKILL one daemon: its station is gone within 5 s, the other two
    stay alive, and a hold on one of them holds it alone (their status)."""
    router_ep = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(session_config(ZenohConfig(mode="router", listen=(router_ep,))))
    daemons: list[DaemonProcess] = []
    session = None
    try:
        daemons.append(start_joining(tmp_path / "a", router_ep, ["a1"]))
        daemons.append(start_joining(tmp_path / "b", router_ep, ["b1", "b2"]))
        session = client_session([router_ep])
        app = CellTop(session, "c1", poll_s=0.5)
        async with app.run_test(size=(160, 30)) as pilot:
            def states() -> list[str | None]:
                return [cell(app, n, "state") for n in ("a1", "b1", "b2")]

            assert await until(pilot, lambda: states() == ["Execute"] * 3, 120.0), \
                (states(), daemons[0].log_tail(5), daemons[1].log_tail(5))
            assert top_rows(app) == ["a1", "b1", "b2"]
            daemons[0].proc.kill()
            t0 = time.monotonic()
            assert await until(pilot, lambda: cell(app, "a1", "state") == "gone", 5.0)
            assert time.monotonic() - t0 < 5.0
            await pilot.pause(1.0)  # polls go by: the others are still alive
            assert [cell(app, n, "state") for n in ("b1", "b2")] == ["Execute"] * 2
            await pilot.press("down")
            assert app.selected() == "b1"
            await pilot.press("h")
            assert await until(pilot, lambda: "b1: hold: ok" in message(app), 10.0), \
                message(app)
            client = CellClient(session, "c1")
            assert await until(pilot, lambda: client.query(["b1"], "status")["b1"].get(
                "state") == "Held", 30.0)
            assert client.query(["b2"], "status")["b2"]["state"] == "Execute"
    finally:
        if session is not None:
            session.close()
        for d in daemons:
            d.close()
        router.close()


def top_rows(app: CellTop) -> list[str]:
    """The stations of the table's rows, top to bottom."""
    table: DataTable[object] = app.query_one("#stations", DataTable)
    return [str(table.get_row_at(i)[0]) for i in range(table.row_count)]


def wait_up(d: DaemonProcess) -> None:
    """Wait until the daemon's station token is there (the harness's own session,
    closed again)."""
    d.connect()
    assert d.wait_for(lambda: d.tokens("celld/c1/s1/alive", 1.0) != [], 60.0), \
        d.log_tail()
    d.session.close()
    d.session = None


def test_celld_ctl_top_runs_on_a_terminal_and_q_quits(daemon: DaemonProcess) -> None:
    """``celld ctl top`` on a pseudo-terminal draws the station's row and exits 0 on ``q``."""
    main, sub = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "celld", "ctl", "--connect", daemon.endpoint, "--cell", "c1",
         "top"], cwd=ROOT, stdin=sub, stdout=sub, stderr=sub, start_new_session=True,
        env=dict(os.environ, TERM="xterm-256color", COLUMNS="140", LINES="30"))
    os.close(sub)
    seen = b""
    try:
        def read(timeout: float) -> None:
            nonlocal seen
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                if select.select([main], [], [], 0.1)[0]:
                    try:
                        chunk = os.read(main, 65536)
                    except OSError:  # the terminal closed: the app exited
                        return
                    seen += chunk
                    text = re.sub(rb"\x1b\[[0-9;?]*[A-Za-z]", b" ", seen)
                    if b"s1" in text and b"bracket" in text and b"Execute" in text:
                        return

        read(20.0)
        text = re.sub(rb"\x1b\[[0-9;?]*[A-Za-z]", b" ", seen)
        assert b"bracket" in text and b"Execute" in text, text[-2000:]
        os.write(main, b"q")
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        os.close(main)


@pytest.mark.parametrize(("extra", "words"), [
    ((), "needs a terminal on stdin and stdout"),
    (("--poll", "0"), "--poll must be a positive number of seconds, got 0.0"),
])
def test_celld_ctl_top_refuses_without_a_terminal_or_with_a_bad_poll(
        daemon: DaemonProcess, extra: tuple[str, ...], words: str) -> None:
    """Piped (no terminal) or with ``--poll 0``, ``celld ctl top`` exits 1 saying why."""
    r = subprocess.run([sys.executable, "-m", "celld", "ctl", "--connect", daemon.endpoint,
                        "--cell", "c1", "top", *extra], cwd=ROOT, capture_output=True,
                       text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 1 and words in r.stderr, (r.returncode, r.stderr)
