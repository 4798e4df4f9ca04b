"""celld.logs: console lines on a terminal (a real pty), JSON lines on a pipe, under
systemd's journal stream, and when the format is forced either way."""

from __future__ import annotations

import json
import logging
import os
import pty
import re
import select
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

import pytest
import structlog
from structlog.contextvars import bound_contextvars

from celld.config import ConfigError, load_cell
from celld.logs import configure_logging, on_journal

ANSI = re.compile(r"\x1b\[[0-9;]*m")


@pytest.fixture(autouse=True)
def _reset_logging() -> Iterator[None]:
    yield
    structlog.reset_defaults()
    logging.getLogger().handlers.clear()


@pytest.fixture
def terminal() -> Iterator[tuple[TextIO, int]]:
    """A pty: the writer (the slave side, a terminal) and the master fd to read."""
    master, slave = pty.openpty()
    stream = os.fdopen(slave, "w", buffering=1)
    try:
        yield stream, master
    finally:
        stream.close()
        os.close(master)


@pytest.fixture
def pipe() -> Iterator[tuple[TextIO, int]]:
    r, w = os.pipe()
    stream = os.fdopen(w, "w", buffering=1)
    try:
        yield stream, r
    finally:
        stream.close()
        os.close(r)


def emit() -> None:
    log = structlog.get_logger("celld.test")
    with bound_contextvars(station="s1", cycle=7):
        log.info("part finished", result="oriented")
        logging.getLogger("drivers.test").warning("fence %s slow", "s1/fence")


def read(fd: int, stream: TextIO) -> list[str]:
    """Every line written to the terminal so far (a pty may hand its bytes over in
    several reads: read until nothing more comes for 0.2 s)."""
    stream.flush()
    raw = b""
    while select.select([fd], [], [], 0.2)[0]:
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        raw += chunk
    text = raw.decode()
    return [x for x in text.replace("\r\n", "\n").split("\n") if x]


def test_terminal_gets_coloured_console_lines(terminal: tuple[TextIO, int]) -> None:
    """On a terminal, auto is structlog's console renderer, in colour, context as key=value."""
    stream, master = terminal
    assert configure_logging("info", stream=stream, environ={}) == "console"
    emit()
    lines = read(master, stream)
    assert len(lines) == 2, lines
    assert ANSI.search(lines[0]), lines[0]
    plain = [ANSI.sub("", x) for x in lines]
    assert re.search(r"\[info\s*\] part finished", plain[0]), plain[0]
    assert "station=s1" in plain[0] and "cycle=7" in plain[0] and "result=oriented" in plain[0]
    assert re.search(r"\[warning\s*\] fence s1/fence slow", plain[1]), plain[1]
    for x in plain:
        with pytest.raises(json.JSONDecodeError):
            json.loads(x)


def test_pipe_gets_json_lines(pipe: tuple[TextIO, int]) -> None:
    """Redirected to a pipe, auto is one JSON object a line, without escapes."""
    stream, r = pipe
    assert configure_logging("info", stream=stream, environ={}) == "json"
    emit()
    lines = read(r, stream)
    docs = [json.loads(x) for x in lines]
    assert docs[0]["event"] == "part finished" and docs[0]["station"] == "s1"
    assert docs[1]["level"] == "warning" and docs[1]["logger"] == "drivers.test"
    assert not any(ANSI.search(x) for x in lines)


def test_journal_stream_is_json_even_on_a_terminal(terminal: tuple[TextIO, int]) -> None:
    """Under systemd (JOURNAL_STREAM naming this very stream), JSON lines."""
    stream, master = terminal
    st = os.fstat(stream.fileno())
    env = {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"}
    assert on_journal(stream, env)
    assert configure_logging("info", stream=stream, environ=env) == "json"
    emit()
    assert json.loads(read(master, stream)[0])["event"] == "part finished"


def test_inherited_journal_stream_naming_another_file_is_ignored(
        terminal: tuple[TextIO, int], tmp_path: Path) -> None:
    """A JOURNAL_STREAM inherited by a shell (it names another file) leaves the terminal
    its console lines, as systemd.exec(5) says to check."""
    stream, _master = terminal
    other = os.stat(tmp_path)
    env = {"JOURNAL_STREAM": f"{other.st_dev}:{other.st_ino}"}
    assert not on_journal(stream, env)
    assert not on_journal(stream, {"JOURNAL_STREAM": "garbage"})
    assert configure_logging("info", stream=stream, environ=env) == "console"


def test_forced_formats(terminal: tuple[TextIO, int], pipe: tuple[TextIO, int]) -> None:
    """format=json on a terminal is JSON; format=console into a pipe is console lines
    without colour escapes; NO_COLOR turns colours off on a terminal."""
    tty, master = terminal
    assert configure_logging("info", format="json", stream=tty, environ={}) == "json"
    emit()
    assert json.loads(read(master, tty)[0])["station"] == "s1"

    out, r = pipe
    assert configure_logging("info", format="console", stream=out, environ={}) == "console"
    emit()
    lines = read(r, out)
    assert "part finished" in lines[0] and "station=s1" in lines[0]
    assert not any(ANSI.search(x) for x in lines), lines

    assert configure_logging("info", stream=tty, environ={"NO_COLOR": "1"}) == "console"
    emit()
    lines = read(master, tty)
    assert "part finished" in lines[0] and not ANSI.search(lines[0]), lines


def test_unknown_format_is_refused(tmp_path: Path) -> None:
    """configure_logging refuses an unknown format; a cell file's [log].format too,
    naming the file and the key."""
    with pytest.raises(ValueError, match="auto, json, console"):
        configure_logging("info", format="xml")
    from tests.celld.conftest import write_station

    st = write_station(tmp_path)
    (tmp_path / "cell.toml").write_text(
        f'[cell]\nname = "c1"\nstations = ["{st.name}"]\n[log]\nformat = "xml"\n')
    with pytest.raises(ConfigError, match=r"\[log\]\.format") as info:
        load_cell(tmp_path / "cell.toml")
    assert "cell.toml" in str(info.value)
    (tmp_path / "cell.toml").write_text(
        f'[cell]\nname = "c1"\nstations = ["{st.name}"]\n[log]\nformat = "console"\n')
    assert load_cell(tmp_path / "cell.toml").log.format == "console"
