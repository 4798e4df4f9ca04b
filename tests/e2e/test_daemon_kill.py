"""kill -9 with a part in hand loses nothing and reuses no number (issue 13, defect 5).

The real daemon on the full protocol stack is killed with SIGKILL while a part is in
hand; the persisted entry already counts that part, and the next daemon on the same
state directory counts it rejected (``lost: daemon restarted``, with its event) and
gives the next part the next number.
"""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest
from daemon_harness import DaemonProcess

from tests.e2e.test_daemon import start, wait_ready

pytestmark = pytest.mark.timeout(300)

IN_HAND = ("catching", "sensing", "acting", "ejecting", "rejecting", "recovering")


def test_sigkill_with_a_part_in_hand_loses_nothing(tmp_path: Path) -> None:
    """SIGKILL in a cycle: the file counts the part in hand; after a restart it is
    rejected as lost (once), the counters balance, and the next part gets the next seq."""
    d = start(tmp_path)
    try:
        wait_ready(d)
        d.wait_sample(lambda k, doc: k.endswith("/event"), 60.0)  # one part done
        _, st = d.wait_sample(lambda k, doc: k.endswith("/state")
                              and doc["phase"] in IN_HAND and doc["seq"] >= 2, 60.0)
        seq = st["seq"]
        d.proc.send_signal(signal.SIGKILL)
        assert d.proc.wait(10) == -signal.SIGKILL
    finally:
        d.close()
    saved = json.loads((tmp_path / "state" / "stations" / "s1.json").read_text())
    c = saved["counters"]
    assert c["parts_in"] == seq, saved
    assert saved["in_hand"] == {"seq": seq, "part": st["part"]}, saved
    finished = c["oriented"] + c["recovered"] + c["rejected"] + sum(c["recognized"].values())
    assert finished == seq - 1, saved

    (tmp_path / "notify.sock").unlink()
    d2: DaemonProcess = start(tmp_path)
    try:
        wait_ready(d2)
        status = d2.one("celld/c1/s1/status")
        c2 = status["counters"]
        assert c2["rejected"] == c["rejected"] + 1, status
        lines = [json.loads(x) for x in d2.log().splitlines() if x.startswith("{")]
        lost = [x for x in lines if x.get("event") == "part finished"
                and x.get("reason") == "lost: daemon restarted"]
        assert len(lost) == 1 and lost[0]["seq"] == seq and lost[0]["result"] == "rejected"
        # the next part's event (the lost part's own event may reach this session first:
        # the session may connect before the restarted loop publishes it)
        _, ev = d2.wait_sample(lambda k, doc: k.endswith("/event")
                               and doc.get("reason") != "lost: daemon restarted", 60.0)
        assert ev["seq"] == seq + 1, ev
        after = d2.one("celld/c1/s1/status")["counters"]
        assert after["parts_in"] >= seq + 1
        assert d2.terminate()[0] == 0
    finally:
        d2.close()
    final = json.loads((tmp_path / "state" / "stations" / "s1.json").read_text())
    fc = final["counters"]
    assert final["in_hand"] is None
    assert fc["parts_in"] == fc["oriented"] + fc["recovered"] + fc["rejected"] + sum(
        fc["recognized"].values())
