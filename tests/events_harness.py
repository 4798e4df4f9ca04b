"""Processes for the "no event lost" tests (issue 12): a cell router, ``celld ctl watch``.

:class:`RouterProcess` runs ``celld router --listen tcp/127.0.0.1:PORT`` (one loopback
port only, multicast and gossip scouting off, as every celld session), that can be
killed (SIGKILL) and started again on the same port. :class:`WatchProcess` runs
``celld ctl watch`` and collects its JSON lines. Both are killed on every path by
:meth:`close` (use them in ``try``/``finally`` or a fixture).

Imported as ``events_harness`` (``tests/`` is on ``sys.path`` through its conftest, like
``daemon_harness``); it imports nothing of the project.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from daemon_harness import ROOT, free_port

__all__ = ["RouterProcess", "WatchProcess"]

class RouterProcess:
    """A Zenoh router on ``tcp/127.0.0.1:<port>`` in a subprocess (started at once)."""

    def __init__(self, port: int | None = None) -> None:
        self.port = free_port() if port is None else port
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.proc: subprocess.Popen[str] | None = None
        self._log: Any = None
        self.start()

    def start(self, timeout: float = 20.0) -> None:
        """Start it (again, on the same port) and wait until it logs ``router ready``."""
        assert self.proc is None or self.proc.poll() is not None, "already running"
        deadline = time.monotonic() + timeout
        while True:  # the port may linger for a moment after a kill
            self._close_pipes()
            self._log = tempfile.TemporaryFile("w+")  # noqa: SIM115 (closed by _close_pipes)
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "celld", "router", "--listen", self.endpoint],
                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=self._log, text=True)
            while self.proc.poll() is None and time.monotonic() < deadline:
                self._log.seek(0)
                if "router ready" in self._log.read():
                    return
                time.sleep(0.05)
            self.proc.kill()
            self.proc.wait(5)
            if time.monotonic() > deadline:
                self._log.seek(0)
                raise AssertionError(f"the router did not start on {self.endpoint}: "
                                     f"{self._log.read()[-2000:]}")
            time.sleep(0.2)

    def kill(self) -> None:
        """SIGKILL, as a crash: no goodbye to the sessions connected to it."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(10)

    def _close_pipes(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._close_pipes()


class WatchProcess:
    """``celld ctl --connect ENDPOINT --cell CELL watch ARGS...``, its lines collected.

    stdout lines are JSON-decoded into :attr:`lines` as they come; stderr goes to
    ``tmp / "watch.stderr"``.
    """

    def __init__(self, tmp: Path, endpoint: str, cell: str, args: Sequence[str]) -> None:
        self.err_path = tmp / "watch.stderr"
        self._err = self.err_path.open("w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "celld", "ctl", "--connect", endpoint, "--cell", cell,
             "watch", *args],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=self._err, text=True,
        )
        self.lines: list[dict[str, Any]] = []
        self.lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, name="watch-reader", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.strip():
                doc = json.loads(line)
                with self.lock:
                    self.lines.append(doc)

    def stderr(self) -> str:
        self._err.flush()
        return self.err_path.read_text()

    def publications(self, topic: str | None = None) -> list[dict[str, Any]]:
        """The payloads of the publication lines (of keys ending in ``/topic``)."""
        with self.lock:
            return [d["payload"] for d in self.lines if "payload" in d
                    and (topic is None or d["key"].endswith(f"/{topic}"))]

    def misses(self) -> list[dict[str, Any]]:
        with self.lock:
            return [d for d in self.lines if "missed" in d]

    def wait(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        if pred():
            return
        with self.lock:
            tail = self.lines[-10:]
        raise AssertionError(f"watch: no {what} within {timeout} s (exit code "
                             f"{self.proc.poll()}); last lines {tail}; stderr:\n"
                             f"{self.stderr()[-2000:]}")

    def close(self) -> int | None:
        """SIGINT (the watcher's own clean exit), then kill; its exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._reader.join(5)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self._err.close()
        return self.proc.returncode
