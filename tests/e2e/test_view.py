"""What a newcomer sees: ``celld run`` on a terminal prints console lines, redirected it
prints JSON lines; ``--rerun FILE.rrd`` records telemetry with a blueprint whose views
show recorded entities; ``--rerun rerun+http://127.0.0.1:PORT/proxy`` connects to that
address (a plain TCP listener here: no Rerun server or viewer is ever started) and the
daemon still stops within its 10 s budget when that peer never answers.
"""

from __future__ import annotations

import contextlib
import json
import os
import pty
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from daemon_harness import ROOT, DaemonProcess, free_port

from tests.celld.conftest import write_cell, write_station

ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _blueprint_views(rrd: Path) -> list[dict[str, Any]]:
    """Every view of the file's blueprint: class, name, origin and content queries."""
    from rerun.chunk import RrdReader

    reader = RrdReader(rrd)
    stores = reader.blueprints()
    assert len(stores) == 1, stores
    views: dict[str, dict[str, Any]] = {}
    for chunk in reader.stream(store=stores[0]):
        path = chunk.entity_path
        if not path.startswith("/view/"):
            continue
        batch = chunk.to_record_batch()
        cols = {n: batch.column(n).to_pylist()[-1] for n in batch.schema.names
                if n.startswith(("ViewBlueprint:", "ViewContents:"))}
        view = views.setdefault(path.removesuffix("/ViewContents"), {})
        for k, v in cols.items():
            view[k.partition(":")[2]] = v[0] if k.startswith("ViewBlueprint:") else v
    return list(views.values())


def _recorded_entities(rrd: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return {c.entity_path.lstrip("/") for c in RrdReader(rrd).stream()}


def _shows(query: str, origin: str, entities: set[str]) -> bool:
    """Whether a view content query (``$origin/**``, ``a/**``, ``a/b``) matches a
    recorded entity."""
    q = query.replace("$origin", origin).lstrip("/")
    if q.endswith("/**"):
        base = q[:-3]
        return any(e == base or e.startswith(base + "/") for e in entities)
    return q in entities


def test_terminal_console_logs_and_rerun_recording_with_blueprint(tmp_path: Path) -> None:
    """On a pty, celld run logs console lines (colours, no JSON); --rerun FILE.rrd
    (no [rerun] table in the cell file) records the expected entities and a blueprint of
    a fence and part view, the curtain reading, the plan tree, counters and events, each
    view showing entities that were recorded."""
    port = free_port()
    st = write_station(tmp_path, seed=3)
    cell = write_cell(tmp_path, [st], port=port)
    assert "[rerun]" not in cell.read_text()
    rrd = tmp_path / "cell.rrd"
    master, slave = pty.openpty()
    env = {k: v for k, v in os.environ.items() if k not in ("JOURNAL_STREAM", "NO_COLOR")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "celld", "run", "--config", str(cell), "--time-scale", "40",
         "--listen", f"tcp/127.0.0.1:{port}", "--rerun", str(rrd)],
        cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    chunks: list[bytes] = []

    def pump() -> None:  # keep the pty drained, or the daemon blocks writing its log
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the daemon closed its end
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=pump, name="pty-reader", daemon=True)
    reader.start()

    def text() -> str:
        return ANSI.sub("", b"".join(chunks).decode(errors="replace"))

    try:
        deadline = time.monotonic() + 90
        while "part finished" not in text():
            assert proc.poll() is None, f"exited {proc.returncode}:\n{text()[-3000:]}"
            assert time.monotonic() < deadline, f"no part finished:\n{text()[-3000:]}"
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(15) == 0, text()[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        reader.join(5)
        os.close(master)

    raw = b"".join(chunks).decode(errors="replace")
    assert ANSI.search(raw), raw[:500]
    lines = [x for x in text().replace("\r\n", "\n").split("\n") if x.strip()]
    assert any(re.search(r"\[info\s*\] starting", x) for x in lines), lines[:10]
    assert any(re.search(r"\[info\s*\] ready", x) for x in lines), lines[:10]
    assert any("part finished" in x and "station=s1" in x for x in lines)
    assert not any(x.lstrip().startswith("{") for x in lines), lines[:10]

    entities = _recorded_entities(rrd)
    for e in ("s1/fence/angle_deg", "s1/fence/line", "s1/belt/speed_mm_s",
              "s1/curtain/reading", "s1/curtain/beams", "s1/part/candidates", "s1/plan",
              "s1/events", "s1/counters/parts"):
        assert e in entities, (e, sorted(entities))
    assert any(e.startswith("s1/counters/") and e != "s1/counters/parts" for e in entities)

    views = _blueprint_views(rrd)
    kinds = {(v["class_identifier"], v["space_origin"]) for v in views}
    assert {("2D", "s1"), ("TimeSeries", "s1/curtain/reading"), ("Graph", "s1/plan"),
            ("TimeSeries", "s1/counters"), ("TextLog", "s1/events")} <= kinds, kinds
    for v in views:
        assert any(_shows(q, v["space_origin"], entities) for q in v["query"]), (v, entities)


def test_json_logs_when_redirected_and_streaming_to_a_loopback_viewer(tmp_path: Path) -> None:
    """Redirected to a file, every log line is JSON; --rerun rerun+http://127.0.0.1:PORT
    /proxy connects there (an HTTP/2 gRPC client preface arrives) and SIGTERM still
    exits 0 within 10 s although the peer never answers."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    srv.settimeout(30)
    url = f"rerun+http://127.0.0.1:{srv.getsockname()[1]}/proxy"
    st = write_station(tmp_path, seed=3)
    port = free_port()
    cell = write_cell(tmp_path, [st], port=port)
    d = DaemonProcess(tmp_path, ["run", "--config", str(cell), "--time-scale", "40",
                                 "--rerun", url], port=port, notify=True)
    conn = None
    try:
        conn, addr = srv.accept()
        assert addr[0] == "127.0.0.1"
        conn.settimeout(10)
        preface = b""
        while len(preface) < 24:
            got = conn.recv(24 - len(preface))
            assert got, preface
            preface += got
        assert preface == b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"
        d.wait_notify("READY=1", 30)
        code, seconds = d.terminate(timeout=15)
        assert code == 0 and seconds < 10, (code, seconds, d.log_tail())
        # the peer never answered: rerun-sdk 0.41's disconnect waits on it for good, so
        # the daemon took the bounded path (RerunTelemetry.close -> os._exit)
        assert "did not close in time" in d.log()
    finally:
        d.close()
        if conn is not None:
            with contextlib.suppress(OSError):
                conn.close()
        srv.close()
    lines = [x for x in d.log_path.read_text().splitlines() if x.strip()]
    docs = [json.loads(x) for x in lines]
    assert any(doc["event"] == "ready" for doc in docs)
    assert not any(ANSI.search(x) for x in lines)


def test_viewer_address_nobody_serves_neither_blocks_start_nor_stop(tmp_path: Path) -> None:
    """--rerun to a loopback address where nothing listens: the daemon still becomes
    ready, and SIGTERM exits 0 within 10 s without a traceback (before, the SDK's failed
    flush was raised out of the shutdown: exit 1)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        url = f"rerun+http://127.0.0.1:{s.getsockname()[1]}/proxy"  # closed again: nobody
    st = write_station(tmp_path, seed=3)
    port = free_port()
    cell = write_cell(tmp_path, [st], port=port)
    d = DaemonProcess(tmp_path, ["run", "--config", str(cell), "--time-scale", "40",
                                 "--rerun", url], port=port, notify=True)
    try:
        d.wait_notify("READY=1", 40)
        code, seconds = d.terminate(timeout=15)
        assert code == 0 and seconds < 10, (code, seconds, d.log_tail())
        assert "Traceback" not in d.log(), d.log_tail()
    finally:
        d.close()
