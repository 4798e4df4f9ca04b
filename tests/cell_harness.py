"""A cell of real processes: ``celld router`` and several ``celld run`` daemons on free
127.0.0.1 ports, driven through ``celld ctl`` subprocesses.

Every process is a :class:`daemon_harness.DaemonProcess` (the one harness that starts a
celld process, appends its ``--listen`` endpoint, reads its notify socket and log, and
stops it); this module only composes them:

- :meth:`Cell.start_router` runs ``celld router --listen tcp/127.0.0.1:PORT`` (the same
  port again after :meth:`Cell.kill_router`, so the daemons' connect endpoint holds);
- :meth:`Cell.start_daemon` writes a daemon's directory (its station files, the packaged
  parts, a cell file joining the router, its own state directory) and runs ``celld run``
  on it, ``--connect ROUTER`` on the command line or ``[zenoh] connect`` in the file;
- :meth:`Cell.ctl` runs ``celld ctl --connect ROUTER --cell NAME ...`` and returns the
  exit code, the JSON lines of stdout and stderr;
- :attr:`Cell.events` collects every ``celld/<cell>/*/event`` publication through the
  test's own client session to the router (client mode, listening nowhere, scouting
  off), which reconnects by itself after a router restart; :meth:`Cell.alive_now` asks
  the same session which stations are alive (:class:`celld.client.CellClient`, the
  code behind ``ctl list``), for timings that must not include a process start (on a
  loaded 2-core machine starting ``celld ctl`` takes seconds);
- :attr:`Cell.watched` collects the same events through ``celld ctl watch event
  --history`` (a subprocess started with the router: ``zenoh.ext`` advanced subscribers
  that recover what a reconnect missed from the stations' caches), and
  :attr:`Cell.losses` its loss lines (publications lost beyond a cache).

:meth:`Cell.close` stops everything (SIGTERM, then SIGKILL) on every path; use it in a
fixture's ``finally``.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import zenoh
from daemon_harness import ROOT, DaemonProcess, client_config, free_port

__all__ = ["Cell", "DaemonSpec"]


class DaemonSpec:
    """What :meth:`Cell.start_daemon` needs to write a daemon's directory.

    Parameters
    ----------
    label : str
        The daemon's directory name (and key in :attr:`Cell.daemons`).
    stations : sequence of str
        Station names it runs.
    write_station : callable (directory, name) -> Path
        Writes one station file (and its parts) into ``directory``.
    mode : str
        ``[zenoh] mode`` (``client`` or ``peer``).
    connect_in_file : bool
        Put the router's endpoint in ``[zenoh] connect`` rather than ``--connect``.
    """

    def __init__(self, label: str, stations: Sequence[str],
                 write_station: Callable[[Path, str], Path], *, mode: str = "client",
                 connect_in_file: bool = False) -> None:
        self.label = label
        self.stations = tuple(stations)
        self.write_station = write_station
        self.mode = mode
        self.connect_in_file = connect_in_file


class Cell:
    """A router, daemons and the test's observer session, all on loopback.

    Parameters
    ----------
    tmp : Path
        One directory per process is made under it.
    name : str
        The cell's name.
    time_scale : float
        ``celld run --time-scale`` of every daemon.
    """

    def __init__(self, tmp: Path, *, name: str = "c1", time_scale: float = 20.0) -> None:
        self.dir = tmp
        self.name = name
        self.time_scale = time_scale
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.router: DaemonProcess | None = None
        self.daemons: dict[str, DaemonProcess] = {}
        self.specs: dict[str, DaemonSpec] = {}
        self._exited: list[DaemonProcess] = []
        self._router_runs = 0
        self._lock = threading.Lock()
        self.events: list[tuple[float, str, dict[str, Any]]] = []
        self._session: Any = None
        self._sub: Any = None
        self.watched: list[tuple[str, dict[str, Any]]] = []
        self.losses: list[dict[str, Any]] = []
        self._watcher: subprocess.Popen[str] | None = None

    # -- the router ------------------------------------------------------------------

    def start_router(self, timeout: float = 20.0) -> DaemonProcess:
        """``celld router`` on the cell's port; returns once it sent READY=1."""
        self._router_runs += 1
        d = self.dir / f"router-{self._router_runs}"
        d.mkdir()
        self.router = DaemonProcess(d, ["router"], port=self.port, notify=True)
        self.router.wait_notify("READY=1", timeout)
        if self._session is None:
            self._observe()
            self._watch()
        return self.router

    def kill_router(self) -> None:
        """SIGKILL the router (its port is reused by the next :meth:`start_router`)."""
        assert self.router is not None
        self.router.proc.send_signal(signal.SIGKILL)
        self.router.proc.wait(10)
        self._exited.append(self.router)
        self.router = None

    def _observe(self) -> None:
        self._session = zenoh.open(client_config(self.endpoint))

        def on_event(sample: zenoh.Sample) -> None:  # a Zenoh thread
            doc = json.loads(sample.payload.to_bytes())
            with self._lock:
                self.events.append((time.monotonic(), str(sample.key_expr).split("/")[2],
                                    doc))

        self._sub = self._session.declare_subscriber(f"celld/{self.name}/*/event", on_event)

    def _watch(self) -> None:
        log = (self.dir / "watch.stderr.log").open("w")
        self._watcher = subprocess.Popen(
            [sys.executable, "-m", "celld", "ctl", "--connect", self.endpoint, "--cell",
             self.name, "watch", "event", "--history"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=log, text=True, start_new_session=True)
        log.close()
        out = self._watcher.stdout
        assert out is not None

        def read() -> None:
            for line in out:
                doc = json.loads(line)
                with self._lock:
                    if "missed" in doc:
                        self.losses.append(doc)
                    else:
                        self.watched.append((doc["key"].split("/")[2], doc["payload"]))

        threading.Thread(target=read, name="watch-reader", daemon=True).start()

    def watched_of(self, station: str) -> list[dict[str, Any]]:
        """Every event document ``celld ctl watch`` printed for ``station``, in order."""
        with self._lock:
            return [doc for st, doc in self.watched if st == station]

    def events_of(self, station: str) -> list[dict[str, Any]]:
        """Every event document seen from ``station`` so far, in arrival order."""
        with self._lock:
            return [doc for _, st, doc in self.events if st == station]

    # -- daemons ---------------------------------------------------------------------

    def write_daemon(self, spec: DaemonSpec) -> Path:
        """Write (or rewrite) the daemon's directory; the cell file's path."""
        d = self.dir / spec.label
        d.mkdir(exist_ok=True)
        files = [spec.write_station(d, n) for n in spec.stations]
        connect = f'["{self.endpoint}"]' if spec.connect_in_file else "[]"
        cell = d / "cell.toml"
        cell.write_text(textwrap.dedent(f"""
            [cell]
            name = "{self.name}"
            state_dir = "state"
            stations = [{", ".join(f'"{p.name}"' for p in files)}]

            [zenoh]
            mode = "{spec.mode}"
            listen = []
            connect = {connect}
        """))
        return cell

    def start_daemon(self, spec: DaemonSpec) -> DaemonProcess:
        """Start ``celld run`` for ``spec`` (not waiting: see :meth:`wait_ready`)."""
        cell = self.write_daemon(spec)
        args = ["run", "--config", str(cell), "--time-scale", str(self.time_scale)]
        if not spec.connect_in_file:
            args += ["--connect", self.endpoint]
        runs = len(list((self.dir / spec.label).glob("run-*")))
        log_dir = self.dir / spec.label / f"run-{runs + 1}"  # stderr.log, notify.sock
        log_dir.mkdir()
        d = DaemonProcess(log_dir, args, notify=True)
        self.daemons[spec.label] = d
        self.specs[spec.label] = spec
        return d

    def wait_ready(self, label: str, timeout: float = 90.0) -> None:
        self.daemons[label].wait_notify("READY=1", timeout)

    def kill_daemon(self, label: str) -> int:
        """SIGKILL a daemon; its exit status."""
        d = self.daemons.pop(label)
        d.proc.send_signal(signal.SIGKILL)
        code = d.proc.wait(10)
        self._exited.append(d)
        return code

    # -- the client ------------------------------------------------------------------

    def ctl(self, *args: str, timeout: float = 60.0) -> tuple[int, list[Any], str]:
        """``celld ctl`` against the router: exit code, stdout's JSON lines, stderr."""
        r = subprocess.run([sys.executable, "-m", "celld", "ctl", "--connect", self.endpoint,
                            "--cell", self.name, *args],
                           cwd=ROOT, capture_output=True, text=True, timeout=timeout)
        lines = [json.loads(x) for x in r.stdout.splitlines() if x.strip()]
        return r.returncode, lines, r.stderr

    def alive(self) -> list[str]:
        """``celld ctl list``'s stations ([] when none, or no router)."""
        code, lines, _ = self.ctl("list", "--timeout", "2")
        return list(lines[0]["stations"]) if code == 0 and lines else []

    def alive_now(self) -> list[str]:
        """The stations alive, asked through the observer session (no process start)."""
        from celld.client import CellClient

        try:
            return CellClient(self._session, self.name, timeout=2.0).alive()
        except zenoh.ZError:  # no router at the moment
            return []

    def status(self, stations: Sequence[str]) -> dict[str, dict[str, Any]]:
        """``celld ctl status -s ...``, one document per station (asserting exit 0)."""
        args = [a for s in stations for a in ("-s", s)]
        code, lines, err = self.ctl("status", *args)
        assert code == 0, (code, lines, err, self.tails())
        return {doc["station"]: doc for doc in lines}

    @staticmethod
    def wait_for(what: Callable[[], bool], timeout_s: float, poll_s: float = 0.2) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if what():
                return True
            time.sleep(poll_s)
        return what()

    def tails(self, lines: int = 15) -> str:
        """The end of every running process's log, for failure messages."""
        out = []
        procs = dict(self.daemons)
        if self.router is not None:
            procs["router"] = self.router
        for label, d in procs.items():
            out.append(f"--- {label} (exit {d.proc.poll()}):\n{d.log_tail(lines)}")
        return "\n".join(out)

    def close(self) -> None:
        """Stop every daemon, then the router, then the observer session."""
        for d in list(self.daemons.values()) + self._exited:
            d.close()
        self.daemons.clear()
        if self._watcher is not None:
            self._watcher.terminate()
            try:
                self._watcher.wait(10)
            except subprocess.TimeoutExpired:
                self._watcher.kill()
                self._watcher.wait()
            if self._watcher.stdout is not None:
                self._watcher.stdout.close()
        if self._sub is not None:
            self._sub.undeclare()
        if self._session is not None:
            self._session.close()
        if self.router is not None:
            self.router.close()
            self.router = None
