"""End to end: the real daemon process on a simulated station in scaled time.

The daemon runs the full protocol stack (simulated CiA 402 drive on python-can's
virtual bus, curtain firmware emulator on a pty). The test talks to it only through
Zenoh (its own free port on 127.0.0.1, multicast and gossip scouting off), systemd's
notify socket and signals.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from celld.bus import session_config
from celld.config import ZenohConfig
from tests.celld.conftest import write_cell, write_station

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Daemon:
    """A celld run process with a notify socket and a Zenoh client session."""

    def __init__(self, tmp: Path, *, scale: float = 40.0, extra_args: tuple[str, ...] = ()
                 ) -> None:
        self.port = free_port()
        self.dir = tmp
        st = write_station(tmp, fence="canopen", curtain="serial", seed=3)
        self.cell = write_cell(tmp, [st], port=self.port)
        self.notify_path = str(tmp / "notify.sock")
        self.notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.notify.bind(self.notify_path)
        self.notify.settimeout(0.2)
        env = dict(os.environ, NOTIFY_SOCKET=self.notify_path, WATCHDOG_USEC="2000000")
        env["WATCHDOG_PID"] = ""  # the child's pid is unknown before it starts
        self.stderr = open(tmp / "stderr.log", "w+")  # noqa: SIM115 - closed in close()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "celld", "run", "--config", str(self.cell),
             "--time-scale", str(scale), "--listen", f"tcp/127.0.0.1:{self.port}",
             *extra_args],
            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=self.stderr,
        )
        self.session: Any = None
        self.notes: list[str] = []
        self.samples: queue.Queue[tuple[str, dict[str, Any]]] = queue.Queue()
        self._sub: Any = None

    def wait_notify(self, word: str, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(word in n for n in self.notes):
                return
            try:
                self.notes.append(self.notify.recv(4096).decode())
            except TimeoutError:
                assert self.proc.poll() is None, self.log()
        raise AssertionError(f"no {word} from the daemon; got {self.notes}\n{self.log()}")

    def wait_ready(self, timeout: float = 30.0, *, subscribe: bool = True) -> None:
        """READY=1 from the notify socket, then a client session (and subscription)."""
        self.wait_notify("READY=1", timeout)
        conf = session_config(ZenohConfig(mode="client", listen=(),
                                          connect=(f"tcp/127.0.0.1:{self.port}",)))
        self.session = zenoh.open(conf)
        if subscribe:
            self.subscribe()

    def subscribe(self) -> None:
        def on_sample(s: zenoh.Sample) -> None:
            self.samples.put((str(s.key_expr), json.loads(s.payload.to_bytes())))

        self._sub = self.session.declare_subscriber("celld/c1/s1/*", on_sample)

    def query(self, key: str, payload: Any = None) -> dict[str, Any]:
        kw: dict[str, Any] = {"timeout": 5.0}
        if payload is not None:
            kw["payload"] = payload if isinstance(payload, str) else json.dumps(payload)
        replies = [json.loads(r.ok.payload.to_bytes()) for r in self.session.get(key, **kw)
                   if r.ok is not None]
        assert len(replies) == 1, (key, replies, self.log())
        return replies[0]

    def wait_sample(self, pred: Any, timeout: float) -> tuple[str, dict[str, Any]]:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                key, doc = self.samples.get(timeout=0.2)
            except queue.Empty:
                assert self.proc.poll() is None, self.log()
                continue
            if pred(key, doc):
                return key, doc
        raise AssertionError(f"no matching publication within {timeout} s\n{self.log()}")

    def log(self) -> str:
        """The daemon's stderr so far (the whole of it)."""
        self.stderr.flush()
        return (self.dir / "stderr.log").read_text()

    def terminate(self, timeout: float = 10.0) -> tuple[int, float]:
        t0 = time.monotonic()
        self.proc.send_signal(signal.SIGTERM)
        code = self.proc.wait(timeout=timeout)
        return code, time.monotonic() - t0

    def close(self) -> None:
        if self._sub is not None:
            self._sub.undeclare()
        if self.session is not None:
            self.session.close()
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.notify.close()
        self.stderr.close()


@pytest.fixture
def daemon(tmp_path: Path) -> Iterator[Daemon]:
    d = Daemon(tmp_path)
    try:
        yield d
    finally:
        d.close()


def test_daemon_lifecycle_over_zenoh(daemon: Daemon) -> None:
    """READY after devices open; events flow; part switch; bad commands refused;
    a drive fault is recovered; SIGTERM exits 0 fast with counters persisted."""
    d = daemon
    d.wait_ready()
    tokens = [str(r.ok.key_expr) for r in d.session.liveliness().get("celld/c1/**", timeout=3)
              if r.ok is not None]
    assert tokens == ["celld/c1/s1/alive"]
    st = d.query("celld/c1/s1/status")
    assert st["ok"] is True and st["station"] == "s1"
    assert st["parts"] == ["bracket", "triangle", "tab"] and st["part"] == "bracket"

    # A finished part is published with the contract's fields.
    _, ev = d.wait_sample(lambda k, doc: k.endswith("/event"), 30.0)
    assert set(ev) >= {"seq", "part", "result", "actions", "cycle_s", "final_edge"}
    assert ev["result"] in ("oriented", "recovered", "rejected")

    # Bad commands change nothing.
    before = d.query("celld/c1/s1/status")
    for key, payload, words in [
        ("cmd/part", {"part": "widget"}, "unknown part type 'widget'"),
        ("cmd/part", "not json", "not JSON"),
        ("cmd/part", {"name": "triangle"}, "unknown key 'name'"),
        ("cmd/start", None, "'start' is not allowed"),
        ("cmd/reset", {"now": 1}, "expected no arguments"),
        ("sim/fault", {"fault": "meteor"}, "unknown fault 'meteor'"),
    ]:
        r = d.query(f"celld/c1/s1/{key}", payload)
        assert r["ok"] is False and words in r["error"], (key, r)
    after = d.query("celld/c1/s1/status")
    assert after["part"] == before["part"] and after["pending_part"] is None

    # The command-line client speaks the same keys.
    def ctl(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "celld", "ctl", "--connect",
                               f"tcp/127.0.0.1:{d.port}", "--cell", "c1", *args],
                              cwd=ROOT, capture_output=True, text=True, timeout=60)

    r = ctl("status")
    assert r.returncode == 0 and json.loads(r.stdout)["station"] == "s1", r.stderr
    r = ctl("part", "widget", "-s", "s1")
    assert r.returncode == 1 and "unknown part type 'widget'" in r.stdout
    r = ctl("-s", "nope", "status", "--timeout", "1")
    assert r.returncode == 3 and "no reply" in r.stderr
    r = ctl("list")
    assert r.returncode == 0 and json.loads(r.stdout)["stations"] == ["s1"]

    # Switch part type: the next parts are triangles.
    r = d.query("celld/c1/s1/cmd/part", {"part": "triangle"})
    assert r["ok"] is True
    d.wait_sample(lambda k, doc: k.endswith("/event") and doc["part"] == "triangle", 60.0)

    # A drive fault (EMCY over the virtual CAN bus) is detected and recovered.
    assert d.query("celld/c1/s1/sim/fault", {"fault": "drive_fault"})["ok"] is True
    d.wait_sample(lambda k, doc: k.endswith("/state") and doc["phase"] in ("recovering",
                                                                          "faulted"), 20.0)
    d.wait_sample(lambda k, doc: k.endswith("/event"), 60.0)
    st = d.query("celld/c1/s1/status")
    assert st["counters"]["faults"] >= 1
    assert st["state"] in ("Execute", "Holding")

    d.wait_notify("WATCHDOG=1", 5.0)
    code, took = d.terminate()
    assert code == 0, d.log()
    assert took < 10.0
    d.wait_notify("STOPPING=1", 2.0)
    saved = json.loads((d.dir / "state" / "stations" / "s1.json").read_text())
    c = saved["counters"]
    assert c["parts_in"] >= 3 and c["faults"] >= 1
    assert c["parts_in"] == c["oriented"] + c["recovered"] + c["rejected"] + sum(
        c["recognized"].values())
    # Logs are JSON lines bound with the station and cycle.
    lines = [json.loads(x) for x in d.log().splitlines() if x.startswith("{")]
    assert any(x.get("station") == "s1" and "cycle" in x for x in lines)


def test_restart_reuses_plan_cache_and_counters(tmp_path: Path) -> None:
    """A second start loads every plan from disk and continues the counters."""
    d = Daemon(tmp_path)
    try:
        d.wait_ready()
        d.wait_sample(lambda k, doc: k.endswith("/event"), 40.0)
        assert d.terminate()[0] == 0
    finally:
        d.close()
    first = json.loads((tmp_path / "state" / "stations" / "s1.json").read_text())
    (tmp_path / "notify.sock").unlink()
    d2 = Daemon(tmp_path)
    try:
        d2.wait_ready(subscribe=False)
        end = time.monotonic() + 20
        while "all plans ready" not in d2.log() and time.monotonic() < end:
            time.sleep(0.1)
        st = d2.query("celld/c1/s1/status")
        assert st["counters"]["parts_in"] >= first["counters"]["parts_in"]
        # The library changes: SIGHUP (systemctl reload) and cmd/reload replan it.
        tri = tmp_path / "parts" / "triangle.toml"
        tri.write_text(tri.read_text().replace("[0, 30]", "[0, 32]"))
        d2.proc.send_signal(signal.SIGHUP)
        end = time.monotonic() + 20
        while "reloading part libraries" not in d2.log() and time.monotonic() < end:
            time.sleep(0.1)
        r = d2.query("celld/c1/cmd/reload")
        assert r["ok"] is True and r["stations"]["s1"]["ok"] is True
        assert sorted(r["stations"]["s1"]["ready"]) == ["bracket", "tab", "triangle"]
        tri.write_text("[part]\nname = 'triangle'\n")
        bad = d2.query("celld/c1/cmd/reload")
        assert bad["stations"]["s1"]["ok"] is False
        assert "[part].vertices" in bad["stations"]["s1"]["error"]
        assert d2.query("celld/c1/s1/status")["plans"]["triangle"]["ok"] is True
        assert d2.terminate()[0] == 0
        ready = [json.loads(x) for x in d2.log().splitlines()
                 if x.startswith("{") and '"all plans ready"' in x]
        assert ready and ready[0]["computed"] == 0 and ready[0]["from_disk"] == 3
        replanned = [json.loads(x) for x in d2.log().splitlines()
                     if x.startswith("{") and '"plan ready"' in x and '"computed"' in x]
        assert {x["part"] for x in replanned} == {"triangle"}
    finally:
        d2.close()


def test_bad_config_exits_1_naming_file_and_key(tmp_path: Path) -> None:
    """A bad station file stops the daemon before it starts, naming file and key."""
    st = write_station(tmp_path)
    st.write_text(st.read_text().replace("pitch_mm = 2.0", "pitch_mm = -2.0"))
    cell = write_cell(tmp_path, [st], port=free_port())
    r = subprocess.run([sys.executable, "-m", "celld", "run", "--config", str(cell)],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert str(st) in r.stderr and "[sensor].pitch_mm" in r.stderr and "> 0" in r.stderr


def test_time_scale_refused_for_hardware_station(tmp_path: Path) -> None:
    """--time-scale is refused when a station is not simulated."""
    st = write_station(tmp_path, fence="canopen", curtain="serial")
    st.write_text(st.read_text().split("[sim]")[0].replace('port = "emulated"',
                                                           'port = "/dev/ttyUSB9"'))
    cell = write_cell(tmp_path, [st], port=free_port())
    r = subprocess.run([sys.executable, "-m", "celld", "run", "--config", str(cell),
                        "--time-scale", "20"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 1 and "--time-scale applies to simulated stations only" in r.stderr
