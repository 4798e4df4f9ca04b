"""One harness for the tests that run the real daemon: ``celld run`` as a subprocess.

:class:`DaemonProcess` starts ``celld run`` on its own free port on 127.0.0.1 (optionally
with a systemd notify socket), opens the test's own Zenoh client session (client mode,
connecting only to the daemon's endpoint, listening nowhere, multicast and gossip
scouting off), collects publications, answers queries, and stops the daemon; every
failure message ends with the tail of the daemon's log.

It imports nothing of the project (the black-box contract tests use it too): the
daemon is reached only through its command line, its notify socket, signals and Zenoh.
Imported as ``daemon_harness`` (``tests/`` is on ``sys.path`` through its conftest, as
``contract_sim`` is for ``tests/contracts``).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import zenoh

__all__ = ["ROOT", "DaemonProcess", "client_config", "free_port"]

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def client_config(endpoint: str) -> zenoh.Config:
    """A Zenoh client session that connects to ``endpoint`` only and never scouts."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


class DaemonProcess:
    """A ``celld run`` process, its log, and the test's own Zenoh client session.

    Parameters
    ----------
    tmp : Path
        Directory for the daemon's stderr log (``stderr.log``) and notify socket.
    args : sequence of str
        Arguments after ``celld`` (``run`` and its options); ``--listen`` on the
        harness's port is appended.
    command : sequence of str, keyword-only
        How to start celld (default ``python -m celld`` from the checkout).
    port : int, keyword-only
        The port to listen on (default: a free one).
    notify : bool, keyword-only
        Give the daemon a systemd notify socket (``NOTIFY_SOCKET``), read by
        :meth:`wait_notify`.
    env : mapping, keyword-only
        Extra environment variables for the daemon.
    cwd : Path or None, keyword-only
        Working directory of the daemon (default the checkout's root).
    """

    def __init__(
        self,
        tmp: Path,
        args: Sequence[str],
        *,
        command: Sequence[str] = (sys.executable, "-m", "celld"),
        port: int | None = None,
        notify: bool = False,
        env: Mapping[str, str] | None = None,
        cwd: Path | None = ROOT,
    ) -> None:
        self.dir = tmp
        self.port = free_port() if port is None else port
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        full_env = dict(os.environ, **(env or {}))
        self.notify: socket.socket | None = None
        self.notes: list[str] = []
        self.lock = threading.Lock()
        if notify:
            path = str(tmp / "notify.sock")
            self.notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self.notify.bind(path)
            self.notify.settimeout(0.2)
            full_env["NOTIFY_SOCKET"] = path
            # Read every message as systemd does: a datagram queue left full (10 on
            # Linux) would block the daemon's event loop in sendto.
            threading.Thread(target=self._read_notify, args=(self.notify,),
                             name="notify-reader", daemon=True).start()
        self.log_path = tmp / "stderr.log"
        self.stderr = self.log_path.open("w")
        self.proc = subprocess.Popen(
            [*command, *args, "--listen", self.endpoint],
            cwd=cwd, env=full_env, stdout=subprocess.DEVNULL, stderr=self.stderr,
        )
        self.session: Any = None
        self.samples: list[tuple[str, dict[str, Any]]] = []
        self._cursor = 0
        self._subs: list[Any] = []

    # -- the daemon's side -----------------------------------------------------------

    def log(self) -> str:
        """The daemon's stderr so far (the whole of it)."""
        self.stderr.flush()
        return self.log_path.read_text(errors="replace")

    def log_tail(self, lines: int = 40) -> str:
        """The daemon's last log lines, for failure messages."""
        return "\n".join(self.log().splitlines()[-lines:])

    def _alive(self) -> None:
        assert self.proc.poll() is None, (
            f"the daemon exited with {self.proc.returncode}; its log ends:\n{self.log_tail()}")

    def _read_notify(self, sock: socket.socket) -> None:
        while True:
            try:
                note = sock.recv(4096).decode()
            except TimeoutError:
                continue
            except OSError:  # closed by close()
                return
            with self.lock:
                self.notes.append(note)

    def wait_notify(self, word: str, timeout: float) -> None:
        """Wait until the daemon has sent a notify message containing ``word``
        (e.g. ``READY=1``) since it started."""
        assert self.notify is not None, "started without a notify socket"
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if any(word in n for n in self.notes):
                    return
            time.sleep(0.05)
        raise AssertionError(
            f"no {word} from the daemon (exit code {self.proc.poll()}); got {self.notes}; "
            f"its log ends:\n{self.log_tail()}")

    def terminate(self, timeout: float = 10.0) -> tuple[int, float]:
        """SIGTERM; the exit code and how long the daemon took to exit (s)."""
        t0 = time.monotonic()
        self.proc.send_signal(signal.SIGTERM)
        code = self.proc.wait(timeout=timeout)
        return code, time.monotonic() - t0

    # -- the test's Zenoh session ----------------------------------------------------

    def connect(self, timeout: float = 20.0) -> None:
        """Open the client session, retrying while the daemon comes up."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.session = zenoh.open(client_config(self.endpoint))
                return
            except zenoh.ZError:
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise
                time.sleep(0.2)

    def subscribe(self, keyexpr: str) -> None:
        """Collect every JSON publication on ``keyexpr`` into :attr:`samples`."""
        def on_sample(sample: zenoh.Sample) -> None:
            doc = json.loads(sample.payload.to_bytes())
            with self.lock:
                self.samples.append((str(sample.key_expr), doc))

        self._subs.append(self.session.declare_subscriber(keyexpr, on_sample))

    def published(self, topic: str) -> list[dict[str, Any]]:
        """Every document published so far on a key ending in ``/topic``."""
        with self.lock:
            return [doc for key, doc in self.samples if key.endswith(f"/{topic}")]

    def wait_sample(
        self, pred: Callable[[str, dict[str, Any]], bool], timeout: float
    ) -> tuple[str, dict[str, Any]]:
        """The next publication (after the last one this returned) matching ``pred``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                fresh = self.samples[self._cursor:]
            for k, (key, doc) in enumerate(fresh):
                if pred(key, doc):
                    self._cursor += k + 1
                    return key, doc
            self._cursor += len(fresh)
            self._alive()
            time.sleep(0.05)
        raise AssertionError(
            f"no matching publication within {timeout} s; the daemon's log ends:\n"
            f"{self.log_tail()}")

    def query(self, key: str, payload: Any = None) -> list[dict[str, Any]]:
        """Every reply to a query on ``key``, JSON-decoded (errors as ``zenoh_error``).

        ``payload``: None, a string sent as it is, or a value sent as JSON.
        """
        kw: dict[str, Any] = {"timeout": 5.0}
        if payload is not None:
            kw["payload"] = payload if isinstance(payload, str) else json.dumps(payload)
        out = []
        for reply in self.session.get(key, **kw):
            if reply.ok is not None:
                out.append(json.loads(reply.ok.payload.to_bytes()))
            else:
                out.append({"zenoh_error": reply.err.payload.to_string()})
        return out

    def one(self, key: str, payload: Any = None) -> dict[str, Any]:
        """The single reply to a query on ``key``."""
        replies = self.query(key, payload)
        assert len(replies) == 1, (key, replies, self.log_tail())
        return replies[0]

    def tokens(self, keyexpr: str = "celld/**", timeout: float = 2.0) -> list[str]:
        """Liveliness tokens alive under ``keyexpr``."""
        return [str(r.ok.key_expr) for r in
                self.session.liveliness().get(keyexpr, timeout=timeout) if r.ok is not None]

    @staticmethod
    def wait_for(what: Callable[[], bool], timeout_s: float) -> bool:
        """Poll ``what`` every 0.1 s until it holds or ``timeout_s`` passes."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if what():
                return True
            time.sleep(0.1)
        return what()

    def close(self) -> None:
        """Undeclare, close the session, stop the daemon (SIGTERM, then kill)."""
        for s in self._subs:
            s.undeclare()
        self._subs.clear()
        if self.session is not None:
            self.session.close()
            self.session = None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        if self.notify is not None:
            self.notify.close()
        self.stderr.close()
