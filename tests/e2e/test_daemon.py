"""End to end: the real daemon process on a simulated station in scaled time.

The daemon runs the full protocol stack (simulated CiA 402 drive on python-can's
virtual bus, curtain firmware emulator on a pty). The test talks to it only through
Zenoh (its own free port on 127.0.0.1, multicast and gossip scouting off), systemd's
notify socket and signals.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from daemon_harness import ROOT, DaemonProcess, free_port

from tests.celld.conftest import write_cell, write_station


def start(tmp: Path, *, scale: float = 40.0) -> DaemonProcess:
    """``celld run`` on the full protocol stack, with a notify socket and a watchdog."""
    port = free_port()
    st = write_station(tmp, fence="canopen", curtain="serial", seed=3)
    cell = write_cell(tmp, [st], port=port)
    # WATCHDOG_PID empty: the child's pid is unknown before it starts
    return DaemonProcess(
        tmp, ["run", "--config", str(cell), "--time-scale", str(scale)],
        port=port, notify=True, env={"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": ""},
    )


def wait_ready(d: DaemonProcess, timeout: float = 30.0, *, subscribe: bool = True) -> None:
    """READY=1 from the notify socket, then a client session (and subscription)."""
    d.wait_notify("READY=1", timeout)
    d.connect()
    if subscribe:
        d.subscribe("celld/c1/s1/*")


@pytest.fixture
def daemon(tmp_path: Path) -> Iterator[DaemonProcess]:
    d = start(tmp_path)
    try:
        yield d
    finally:
        d.close()


def test_daemon_lifecycle_over_zenoh(daemon: DaemonProcess) -> None:
    """READY after devices open; events flow; part switch; bad commands refused;
    a drive fault is recovered; SIGTERM exits 0 fast with counters persisted."""
    d = daemon
    wait_ready(d)
    # the station is alive; its name claim (celld.claims) is the only other token
    tokens = d.tokens("celld/c1/**", timeout=3)
    assert [t for t in tokens if "/claim/" not in t] == ["celld/c1/s1/alive"], tokens
    assert [t.rsplit("/", 1)[0] for t in tokens if "/claim/" in t] == ["celld/c1/s1/claim"]
    st = d.one("celld/c1/s1/status")
    assert st["ok"] is True and st["station"] == "s1"
    assert st["parts"] == ["bracket", "triangle", "tab"] and st["part"] == "bracket"

    # A finished part is published with the contract's fields.
    _, ev = d.wait_sample(lambda k, doc: k.endswith("/event"), 30.0)
    assert set(ev) >= {"seq", "part", "result", "actions", "cycle_s", "final_edge"}
    assert ev["result"] in ("oriented", "recovered", "rejected")

    # Bad commands change nothing.
    before = d.one("celld/c1/s1/status")
    for key, payload, words in [
        ("cmd/part", {"part": "widget"}, "unknown part type 'widget'"),
        ("cmd/part", "not json", "not JSON"),
        ("cmd/part", {"name": "triangle"}, "unknown key 'name'"),
        ("cmd/start", None, "'start' is not allowed"),
        ("cmd/reset", {"now": 1}, "expected no arguments"),
        ("sim/fault", {"fault": "meteor"}, "unknown fault 'meteor'"),
    ]:
        r = d.one(f"celld/c1/s1/{key}", payload)
        assert r["ok"] is False and words in r["error"], (key, r)
    after = d.one("celld/c1/s1/status")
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
    r = d.one("celld/c1/s1/cmd/part", {"part": "triangle"})
    assert r["ok"] is True
    d.wait_sample(lambda k, doc: k.endswith("/event") and doc["part"] == "triangle", 60.0)

    # A drive fault (EMCY over the virtual CAN bus) is detected and recovered.
    assert d.one("celld/c1/s1/sim/fault", {"fault": "drive_fault"})["ok"] is True
    d.wait_sample(lambda k, doc: k.endswith("/state") and doc["phase"] in ("recovering",
                                                                          "faulted"), 20.0)
    d.wait_sample(lambda k, doc: k.endswith("/event"), 60.0)
    st = d.one("celld/c1/s1/status")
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
    d = start(tmp_path)
    try:
        wait_ready(d)
        d.wait_sample(lambda k, doc: k.endswith("/event"), 40.0)
        # a station starts on its selected part's plan; the others may still be planning
        end = time.monotonic() + 60
        while "all plans ready" not in d.log() and time.monotonic() < end:
            time.sleep(0.1)
        assert d.terminate()[0] == 0
    finally:
        d.close()
    first = json.loads((tmp_path / "state" / "stations" / "s1.json").read_text())
    (tmp_path / "notify.sock").unlink()
    d2 = start(tmp_path)
    try:
        wait_ready(d2, subscribe=False)
        end = time.monotonic() + 20
        while "all plans ready" not in d2.log() and time.monotonic() < end:
            time.sleep(0.1)
        st = d2.one("celld/c1/s1/status")
        assert st["counters"]["parts_in"] >= first["counters"]["parts_in"]
        # The library changes: SIGHUP (systemctl reload) and cmd/reload replan it.
        tri = tmp_path / "parts" / "triangle.toml"
        tri.write_text(tri.read_text().replace("[0, 30]", "[0, 32]"))
        d2.proc.send_signal(signal.SIGHUP)
        end = time.monotonic() + 20
        while "reloading part libraries" not in d2.log() and time.monotonic() < end:
            time.sleep(0.1)
        r = d2.one("celld/c1/cmd/reload")
        assert r["ok"] is True and r["stations"]["s1"]["ok"] is True
        # the answer comes at once: the changed triangle may still be replanning
        s1 = r["stations"]["s1"]
        assert sorted(s1["ready"] + s1["replanning"]) == ["bracket", "tab", "triangle"]
        assert set(s1["ready"]) >= {"bracket", "tab"} and s1["failed"] == {}
        end = time.monotonic() + 60
        while time.monotonic() < end and not any(
                '"plan ready"' in x and '"triangle"' in x and '"computed"' in x
                for x in d2.log().splitlines()):
            time.sleep(0.2)
        tri.write_text("[part]\nname = 'triangle'\n")
        bad = d2.one("celld/c1/cmd/reload")
        assert bad["stations"]["s1"]["ok"] is False
        assert "[part].vertices" in bad["stations"]["s1"]["error"]
        assert d2.one("celld/c1/s1/status")["plans"]["triangle"]["ok"] is True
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


def _parents() -> dict[int, int]:
    """pid -> parent pid of every process, from /proc."""
    out: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            out[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    return out


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (children, their children, ...)."""
    parents = _parents()
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - found
        found |= frontier
    return found


def _running(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_sigterm_during_planning_exits_within_10_s(tmp_path: Path) -> None:
    """A 1,000-gon in the library keeps the planner busy for a minute or more (issue 13
    #3: SIGTERM left the daemon alive for minutes): the other part types are ready
    meanwhile, status says the 1,000-gon is planning, cmd/reload answers at once, and
    SIGTERM exits 0 within 10 s, the planner process killed."""
    import numpy as np

    a = np.sort(np.random.default_rng(0).uniform(0.0, 2 * np.pi, 1000))
    port = free_port()
    st = write_station(tmp_path, fence="canopen", curtain="serial", seed=3)
    (tmp_path / "parts" / "gon.toml").write_text(
        '[part]\nname = "gon"\nvertices = '
        + json.dumps(np.round(np.c_[40 * np.cos(a), 40 * np.sin(a)], 6).tolist()) + "\n")
    st.write_text(st.read_text().replace('"parts/tab.toml"]',
                                         '"parts/tab.toml", "parts/gon.toml"]'))
    cell = write_cell(tmp_path, [st], port=port)
    d = DaemonProcess(tmp_path, ["run", "--config", str(cell), "--time-scale", "40"],
                      port=port, notify=True)
    try:
        wait_ready(d, subscribe=False)
        end = time.monotonic() + 60
        plans: dict = {}
        while time.monotonic() < end:
            plans = d.one("celld/c1/s1/status")["plans"]
            if all(plans[p]["ok"] is True for p in ("bracket", "triangle", "tab")):
                break
            time.sleep(0.3)
        assert all(plans[p]["ok"] is True for p in ("bracket", "triangle", "tab")), plans
        assert plans["gon"]["ok"] is None and plans["gon"]["error"] == "planning"
        t0 = time.monotonic()
        r = d.one("celld/c1/cmd/reload")
        assert time.monotonic() - t0 < 5.0
        assert r["ok"] is True and "gon" in r["replanning"], r
        assert sorted(r["stations"]["s1"]["ready"]) == ["bracket", "tab", "triangle"]
        time.sleep(1.0)  # the planner process is busy with the 1,000-gon
        children = _descendants(d.proc.pid)  # the daemon's own, not this process's
        assert children, "no planner process while the 1,000-gon is being planned"
        code, seconds = d.terminate(timeout=15.0)
        assert code == 0 and seconds < 10.0, (code, seconds, d.log_tail())
        time.sleep(0.5)
        still = {pid for pid in children if _running(pid)}
        assert not still, "a planner process outlived the daemon"
    finally:
        d.close()
