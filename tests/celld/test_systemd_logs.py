"""sd_notify over a real unix datagram socket; JSON log lines bound with context."""

from __future__ import annotations

import io
import json
import logging
import os
import socket
from pathlib import Path

import structlog
from structlog.contextvars import bound_contextvars

from celld.logs import configure_logging
from celld.systemd import Notifier, watchdog_period_s


def test_notify_sends_datagrams(tmp_path: Path) -> None:
    """READY, WATCHDOG and STOPPING arrive on $NOTIFY_SOCKET as systemd expects."""
    path = str(tmp_path / "n.sock")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(path)
    srv.settimeout(2.0)
    try:
        n = Notifier(path)
        assert n.ready("1 station(s) running")
        assert n.watchdog()
        assert n.stopping()
        got = [srv.recv(1024).decode() for _ in range(3)]
        assert got == ["READY=1\nSTATUS=1 station(s) running", "WATCHDOG=1", "STOPPING=1"]
        n.close()
    finally:
        srv.close()


def test_notify_abstract_socket() -> None:
    """An abstract socket name (@...) is addressed with a leading NUL."""
    name = f"@celld-test-{os.getpid()}"
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind("\0" + name[1:])
    srv.settimeout(2.0)
    try:
        n = Notifier(name)
        assert n.ready()
        assert srv.recv(64) == b"READY=1"
        n.close()
    finally:
        srv.close()


def test_notify_without_systemd_is_silent(monkeypatch) -> None:
    """Without $NOTIFY_SOCKET nothing is sent and nothing fails."""
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    n = Notifier()
    assert not n.enabled and n.ready() is False


def test_watchdog_period() -> None:
    """Half of WATCHDOG_USEC, only for this process."""
    assert watchdog_period_s({"WATCHDOG_USEC": "10000000"}) == 5.0
    assert watchdog_period_s({}) is None
    assert watchdog_period_s({"WATCHDOG_USEC": "10000000", "WATCHDOG_PID": "1"}) is None
    assert watchdog_period_s({"WATCHDOG_USEC": "x"}) is None


def test_json_logs_bound_with_station_and_cycle() -> None:
    """structlog and stdlib records become one JSON object per line with the context."""
    buf = io.StringIO()
    configure_logging("info", stream=buf)
    try:
        log = structlog.get_logger("celld.test")
        with bound_contextvars(station="s1", cycle=7):
            log.info("part finished", result="oriented")
            logging.getLogger("drivers.test").warning("fence %s slow", "s1/fence")
        log.debug("hidden")
        lines = [json.loads(x) for x in buf.getvalue().splitlines()]
        assert lines[0]["event"] == "part finished" and lines[0]["station"] == "s1"
        assert lines[0]["cycle"] == 7 and lines[0]["level"] == "info"
        assert "timestamp" in lines[0] and lines[0]["logger"] == "celld.test"
        assert lines[1]["event"] == "fence s1/fence slow" and lines[1]["station"] == "s1"
        assert len(lines) == 2
    finally:
        structlog.reset_defaults()
        logging.getLogger().handlers.clear()
