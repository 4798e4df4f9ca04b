"""End to end: the daemon qualifies its plans in the physics twin ([qualify]).

Real twin trials, kept few (each costs seconds of CPU): the result shows in status per
part type, the station runs once its part type is qualified, a restart reuses the
stored qualification, and SIGTERM while qualifying exits 0 within 10 s with the
worker killed.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
from daemon_harness import DaemonProcess, free_port

from tests.celld.conftest import write_cell, write_station
from tests.e2e.test_daemon import _descendants, _running

pytestmark = [pytest.mark.twin, pytest.mark.slow, pytest.mark.timeout(300)]


def _start(tmp: Path, trials: int) -> DaemonProcess:
    """A one-part-type (triangle) station with [qualify] trials = ``trials``."""
    pytest.importorskip("mujoco")
    port = free_port()
    st = write_station(tmp, part="triangle", seed=3,
                       extra=f"\n[qualify]\ntrials = {trials}\nmin_success = 0.0\n")
    st.write_text(st.read_text().replace(
        'parts = ["parts/bracket.toml", "parts/triangle.toml", "parts/tab.toml"]',
        'parts = ["parts/triangle.toml"]'))
    cell = write_cell(tmp, [st], port=port)
    d = DaemonProcess(tmp, ["run", "--config", str(cell), "--time-scale", "40"],
                      port=port, notify=True)
    d.wait_notify("READY=1", 30.0)
    d.connect()
    return d


def _plans(d: DaemonProcess) -> dict[str, Any]:
    plans: dict[str, Any] = d.one("celld/c1/s1/status")["plans"]
    return plans


def test_qualification_shows_in_status_and_survives_a_restart(tmp_path: Path) -> None:
    """With [qualify] trials = 1 the triangle's plan is tried once in the twin; status
    shows the result (trials, rate, failure kinds, cycle time, passed); the station
    then runs; a restart shows the stored result without running the twin again."""
    d = _start(tmp_path, trials=1)
    try:
        def done() -> bool:
            tri = _plans(d)["triangle"]
            q = tri.get("qualification")
            return q is not None and q["state"] == "done" and tri["ok"] is not None

        assert d.wait_for(done, 180.0), d.log_tail()
        tri = _plans(d)["triangle"]
        q = tri["qualification"]
        assert q["trials"] == 1 and q["succeeded"] in (0, 1) and q["min_success"] == 0.0
        assert q["success_rate"] == q["succeeded"] and q["passed"] is True
        assert sum(q["failures"].values()) == 1 - q["succeeded"]
        assert (q["cycle_s"] is None) == (q["succeeded"] == 0) and q["error"] is None
        assert tri["ok"] is True  # min_success 0: it runs
        d.subscribe("celld/c1/s1/event")
        d.wait_sample(lambda k, doc: k.endswith("/event"), 60.0)
        assert "plan qualified in the twin" in d.log()
        code, took = d.terminate()
        assert code == 0 and took < 10.0
    finally:
        d.close()
    (tmp_path / "notify.sock").unlink()
    d2 = _start(tmp_path, trials=1)
    try:
        assert d2.wait_for(lambda: _plans(d2)["triangle"]["ok"] is True, 30.0)
        again = _plans(d2)["triangle"]["qualification"]
        assert again == q
        assert "plan qualified in the twin" not in d2.log()  # stored with the plan
        assert d2.terminate()[0] == 0
    finally:
        d2.close()


def test_sigterm_while_qualifying_exits_within_10_s(tmp_path: Path) -> None:
    """200 trials keep the twin busy for minutes: status says qualifying, the station
    waits (no plan in force), and SIGTERM exits 0 within 10 s, the worker killed."""
    d = _start(tmp_path, trials=200)
    try:
        def qualifying() -> bool:
            q = _plans(d)["triangle"].get("qualification")
            return q is not None and q["state"] == "qualifying"

        assert d.wait_for(qualifying, 60.0), d.log_tail()
        tri = _plans(d)["triangle"]
        assert tri["ok"] is None and tri["error"] == "qualifying"
        assert tri["qualification"]["trials"] == 200
        time.sleep(1.0)
        children = _descendants(d.proc.pid)
        assert children, "no worker process while qualifying"
        code, seconds = d.terminate(timeout=15.0)
        assert code == 0 and seconds < 10.0, (code, seconds, d.log_tail())
        time.sleep(0.5)
        assert not {pid for pid in children if _running(pid)}, "a worker outlived the daemon"
    finally:
        d.close()
