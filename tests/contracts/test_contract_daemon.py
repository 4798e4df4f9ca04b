"""Black-box contract tests of the daemon (issue 4): Zenoh keys, payloads, ctl, SIGTERM.

``celld run`` (the packaged embedded default, scaled time) runs in a subprocess
(``daemon_harness``, shared with the end-to-end tests); the test talks to it with its
own Zenoh client session (client mode, connecting only to the daemon's 127.0.0.1
endpoint, listening nowhere, multicast and gossip scouting off) and with ``celld ctl``.
The cell, station and part names come from the packaged config files (read as files;
nothing of the project is imported).
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from contract_sim import CELLD, Curtain, Part, run_celld
from daemon_harness import DaemonProcess

DATA = Path(__file__).resolve().parents[2] / "celld" / "data"
CELL = tomllib.loads((DATA / "cell.toml").read_text())
STATION_FILE = DATA / CELL["cell"]["stations"][0]
STATION = tomllib.loads(STATION_FILE.read_text())
CELL_NAME = CELL["cell"]["name"]
STATION_NAME = STATION["station"]["name"]
PARTS = {}
for _rel in STATION["station"]["parts"]:
    _doc = tomllib.loads((STATION_FILE.parent / _rel).read_text())["part"]
    PARTS[_doc["name"]] = _doc
PREFIX = f"celld/{CELL_NAME}/{STATION_NAME}"
PACKML = {"Stopped", "Resetting", "Idle", "Starting", "Execute", "Holding", "Held",
          "Unholding", "Stopping", "Aborting", "Aborted", "Clearing", "Suspended",
          "Complete"}
RESULTS = {"oriented", "recognized", "rejected", "recovered"}


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DaemonProcess]:
    """The packaged default daemon at 20x with its alive token up."""
    tmp = tmp_path_factory.mktemp("daemon")
    d = DaemonProcess(tmp, ["run", "--time-scale", "20", "--state-dir", str(tmp / "state")],
                      command=CELLD, cwd=None)
    try:
        d.connect(timeout=20)
        for topic in ("state", "event", "sensor"):
            d.subscribe(f"{PREFIX}/{topic}")
        assert d.wait_for(lambda: f"{PREFIX}/alive" in d.tokens(), 25), (
            f"no alive token; the daemon's log ends:\n{d.log_tail()}")
        yield d
    finally:
        d.close()


def test_liveliness_token_and_status(daemon: DaemonProcess) -> None:
    """The alive token exists; status gives station, state, part, parts, counters."""
    assert f"{PREFIX}/alive" in daemon.tokens()
    st = daemon.one(f"{PREFIX}/status")
    assert st["ok"] is True
    assert st["station"] == STATION_NAME
    assert st["state"] in PACKML
    assert sorted(st["parts"]) == sorted(PARTS)
    assert st["part"] in PARTS
    assert isinstance(st["counters"], dict)
    for k in ("parts_in", "oriented", "rejected", "recovered"):
        v = st["counters"][k]
        assert isinstance(v, int) and not isinstance(v, bool) and v >= 0, (k, v)


def test_events_state_and_sensor_publications(daemon: DaemonProcess) -> None:
    """Parts publish events, transitions publish state, sensings publish sensor."""
    # Two whole cycles: at 20x a cycle of the packaged library takes up to about 10 s
    # of wall time (two pushes with their tilts and slides, an eject).
    assert daemon.wait_for(lambda: len(daemon.published("event")) >= 2, 60), (
        f"fewer than 2 events; the daemon's log ends:\n{daemon.log_tail()}")
    events = daemon.published("event")
    seqs = []
    for ev in events:
        assert {"seq", "part", "result", "actions", "cycle_s", "final_edge"} <= set(ev), ev
        assert ev["result"] in RESULTS
        assert ev["part"] in PARTS
        assert isinstance(ev["seq"], int) and isinstance(ev["actions"], int)
        assert ev["actions"] >= 0
        assert isinstance(ev["cycle_s"], (int, float)) and math.isfinite(ev["cycle_s"])
        assert ev["cycle_s"] > 0
        if ev["result"] in ("oriented", "recognized"):
            goal = PARTS[ev["part"]].get("goal_edge")
            assert ev["final_edge"] is not None
            if goal is not None and STATION["planner"].get("goal", "edge") == "edge":
                assert ev["final_edge"] == goal, ev
        seqs.append(ev["seq"])
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    states, sensors = daemon.published("state"), daemon.published("sensor")
    assert states and sensors
    for s in states:
        assert s["station"] == STATION_NAME and s["state"] in PACKML, s
    for s in sensors:
        assert {"seq", "reading"} <= set(s), s
        assert isinstance(s["reading"], int) and 0 <= s["reading"] <= STATION["sensor"]["beams"]
    st = daemon.one(f"{PREFIX}/status")
    c = st["counters"]
    assert c["oriented"] + c["rejected"] + c["recovered"] + sum(
        c.get("recognized", {}).values()) >= len(events)


def test_goal_reading_matches_own_curtain_model(daemon: DaemonProcess) -> None:
    """Each oriented nominal part's last reading is one its goal edge can produce."""
    sens = STATION["sensor"]
    curtain = Curtain(sens["pitch_mm"], sens["first_beam_mm"], sens["beams"],
                      sens.get("noise_mm", 0.0))
    sensors = daemon.published("sensor")
    checked = 0
    for ev in daemon.published("event"):
        doc = PARTS[ev["part"]]
        if ev["result"] != "oriented" or "tolerance" in doc or ev.get("recoveries"):
            continue
        readings = [s["reading"] for s in sensors if s["seq"] == ev["seq"]]
        if not readings:
            continue
        part = Part(doc["name"], doc["vertices"], tuple(doc["goal_edge"]))
        d = part.diameter_mm(part.flush_theta_deg(tuple(ev["final_edge"])))
        assert readings[-1] in curtain.readings(d), (ev, readings, d)
        checked += 1
    assert checked >= 1


def test_bad_commands_refused_and_change_nothing(daemon: DaemonProcess) -> None:
    """Unknown parts, bad payloads, illegal commands: ok false, error, no change."""
    before = daemon.one(f"{PREFIX}/status")
    assert before["state"] == "Execute"
    bad = [
        ("cmd/part", json.dumps({"part": "no-such-part"})),
        ("cmd/part", "this is not json{"),
        ("cmd/part", json.dumps(["bracket"])),
        ("cmd/part", json.dumps({"part": 3})),
        ("cmd/part", json.dumps({})),
        ("cmd/reset", None),  # illegal while executing (PackML: reset from Stopped/Aborted)
        ("cmd/hold", "garbage"),
        ("cmd/stop", json.dumps([1])),
        ("cmd/hold", json.dumps({"now": True})),
        ("cmd/part", json.dumps({"part": "bracket", "extra": 1})),
    ]
    for key, payload in bad:
        reply = daemon.one(f"{PREFIX}/{key}", payload)
        assert reply.get("ok") is False, (key, payload, reply)
        assert isinstance(reply.get("error"), str) and reply["error"], reply
    after = daemon.one(f"{PREFIX}/status")
    for k in ("station", "state", "part", "pending_part", "parts"):
        assert after.get(k) == before.get(k), (k, before.get(k), after.get(k))


def test_part_command_switches_part_type(daemon: DaemonProcess) -> None:
    """cmd/part with a library part is accepted and later parts are of that type."""
    current = daemon.one(f"{PREFIX}/status")["part"]
    target = next(n for n in PARTS if n != current)
    reply = daemon.one(f"{PREFIX}/cmd/part", json.dumps({"part": target}))
    assert reply["ok"] is True, reply
    n0 = len(daemon.published("event"))
    switched = daemon.wait_for(
        lambda: any(e["part"] == target for e in daemon.published("event")[n0:]), 40)
    assert switched, (target, daemon.published("event")[n0:], daemon.one(f"{PREFIX}/status"),
                      daemon.log_tail())


def _ctl(daemon: DaemonProcess, *args: str) -> subprocess.CompletedProcess[str]:
    return run_celld("ctl", "--connect", daemon.endpoint, "--cell", CELL_NAME, *args,
                     timeout_s=40)


def test_ctl_equivalents(daemon: DaemonProcess) -> None:
    """celld ctl lists, reports status, refuses bad commands (exit != 0), watches."""
    proc = _ctl(daemon, "list")
    assert proc.returncode == 0, proc.stderr
    assert STATION_NAME in proc.stdout
    proc = _ctl(daemon, "-s", STATION_NAME, "status")
    assert proc.returncode == 0, proc.stderr
    st = json.loads(proc.stdout)
    assert st["ok"] is True and st["station"] == STATION_NAME and st["part"] in PARTS
    proc = _ctl(daemon, "-s", STATION_NAME, "part", "no-such-part")
    assert proc.returncode != 0
    assert json.loads(proc.stdout)["ok"] is False
    proc = _ctl(daemon, "-s", STATION_NAME, "reset")
    assert proc.returncode != 0 and json.loads(proc.stdout)["ok"] is False
    proc = _ctl(daemon, "-s", STATION_NAME, "watch", "event", "--count", "1")
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1
    ev = json.loads(lines[0])
    ev = ev.get("payload", ev) if isinstance(ev, dict) else ev
    assert ev["result"] in RESULTS and ev["part"] in PARTS


def _wait_state(daemon: DaemonProcess, states: set[str], timeout_s: float) -> dict[str, Any]:
    found: dict[str, Any] = {}

    def check() -> bool:
        found.update(daemon.one(f"{PREFIX}/status"))
        return found["state"] in states
    assert daemon.wait_for(check, timeout_s), (states, found.get("state"), daemon.log_tail())
    return found


def test_hold_start_stop_reset_flow(daemon: DaemonProcess) -> None:
    """hold, start, stop and reset move through PackML states; illegal ones change nothing."""
    assert daemon.one(f"{PREFIX}/cmd/hold")["ok"] is True
    _wait_state(daemon, {"Held"}, 40)
    reply = daemon.one(f"{PREFIX}/cmd/hold")
    assert reply["ok"] is False and reply["error"]
    assert daemon.one(f"{PREFIX}/status")["state"] == "Held"
    assert daemon.one(f"{PREFIX}/cmd/start")["ok"] is True
    _wait_state(daemon, {"Execute"}, 10)
    assert daemon.one(f"{PREFIX}/cmd/stop")["ok"] is True
    st = _wait_state(daemon, {"Stopped"}, 40)
    c = st["counters"]
    # every part that entered is counted exactly once (a part in hand counts rejected)
    assert c["parts_in"] == (c["oriented"] + c["recovered"] + c["rejected"]
                             + sum(c.get("recognized", {}).values())), c
    reply = daemon.one(f"{PREFIX}/cmd/start")  # PackML: Stopped needs a reset first
    assert reply["ok"] is False and reply["error"], reply
    assert daemon.one(f"{PREFIX}/status")["state"] == "Stopped"
    assert daemon.one(f"{PREFIX}/cmd/reset")["ok"] is True
    st = _wait_state(daemon, {"Idle", "Execute"}, 15)
    if st["state"] == "Idle":
        assert daemon.one(f"{PREFIX}/cmd/start")["ok"] is True
    _wait_state(daemon, {"Execute"}, 10)


def test_sigterm_exits_zero_within_10_s(daemon: DaemonProcess) -> None:
    """SIGTERM stops the daemon with exit 0 within 10 s and its alive token disappears."""
    t0 = time.monotonic()
    daemon.proc.send_signal(signal.SIGTERM)
    rc = daemon.proc.wait(12)
    assert rc == 0
    assert time.monotonic() - t0 < 10.0
    assert daemon.wait_for(lambda: f"{PREFIX}/alive" not in daemon.tokens(), 5)
