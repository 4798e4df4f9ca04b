"""No event lost (issue 12): ``celld ctl watch`` through a router that is killed and
restarted gets every publication made during the outage that the publisher's cache
still holds, in order, once; and reports the ones beyond it as lost.

Real processes throughout: a router (:class:`events_harness.RouterProcess`), a station
publishing (the daemon's own :class:`celld.bus.StationBus` in a process of its own,
:mod:`tests.celld.bus_publisher`, or ``celld run`` itself) and ``celld ctl watch``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import pytest
from daemon_harness import ROOT, DaemonProcess, free_port
from events_harness import RouterProcess, WatchProcess

from tests.celld.conftest import write_station

pytestmark = pytest.mark.timeout(180)


class Publisher:
    """:mod:`tests.celld.bus_publisher` in a subprocess."""

    def __init__(self, endpoint: str, cache: int) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tests.celld.bus_publisher", endpoint, "c1", "s1",
             str(cache)],
            cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self._line() == "ready"

    def _line(self) -> str:
        assert self.proc.stdout is not None
        return self.proc.stdout.readline().strip()

    def publish(self, topic: str, n: int) -> int:
        """Publish n documents; the last pub_seq."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(f"{topic} {n}\n")
        self.proc.stdin.flush()
        word, got, last = self._line().split()
        assert (word, got) == ("published", topic)
        return int(last)

    def close(self) -> None:
        if self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        if self.proc.stdout is not None:
            self.proc.stdout.close()


@pytest.fixture
def router() -> Iterator[RouterProcess]:
    r = RouterProcess()
    try:
        yield r
    finally:
        r.close()


def seqs(w: WatchProcess, topic: str) -> list[int]:
    return [int(p["pub_seq"]) for p in w.publications(topic)]


def test_watch_recovers_within_the_cache_and_reports_losses_beyond_it(
        router: RouterProcess, tmp_path: Path) -> None:
    """Router killed while 4 events are published (cache 5): after its restart the
    watcher prints all 4, in order, no loss line. Killed again while 12 are published:
    it prints the 5 the cache holds and one line {"key", "t", "missed": 7, "source"}
    (and a line on stderr); no pub_seq is printed twice."""
    pub = Publisher(router.endpoint, cache=5)
    watch = WatchProcess(tmp_path, router.endpoint, "c1", ["event"])
    try:
        # until the watcher's subscription is in place (what came before is not a loss)
        deadline = time.monotonic() + 20
        while not watch.publications("event"):
            assert time.monotonic() < deadline, watch.stderr()
            pub.publish("event", 1)
            time.sleep(0.2)
        last = pub.publish("event", 3)
        watch.wait(lambda: seqs(watch, "event")[-1:] == [last], 10, f"pub_seq {last}")
        first = seqs(watch, "event")[0]

        router.kill()
        last = pub.publish("event", 4)  # within the cache of 5
        router.start()
        watch.wait(lambda: seqs(watch, "event")[-1:] == [last], 20,
                   f"the 4 events published while the router was down (up to {last})")
        assert seqs(watch, "event") == list(range(first, last + 1))
        assert watch.misses() == []

        router.kill()
        before = last
        last = pub.publish("event", 12)  # 7 more than the cache holds
        router.start()
        watch.wait(lambda: bool(watch.misses()), 20, "a loss line")
        last = pub.publish("event", 1)
        watch.wait(lambda: seqs(watch, "event")[-1:] == [last], 20, f"pub_seq {last}")
        assert seqs(watch, "event") == [*range(first, before + 1),
                                        *range(before + 8, last + 1)]
        (miss,) = watch.misses()
        assert set(miss) == {"key", "t", "missed", "source"}
        assert (miss["key"], miss["missed"]) == ("celld/c1/s1/event", 7)
        zid, eid = miss["source"].split("/")
        assert int(zid, 16) > 0 and int(eid) >= 0
        assert "lost 7 publication(s) on celld/c1/s1/event" in watch.stderr()
    finally:
        code = watch.close()
        pub.close()
    assert code == 0


def test_watch_history_prints_the_cache_first(router: RouterProcess, tmp_path: Path) -> None:
    """With --history a watcher started after the publications prints what the cache
    holds (the last 5 of 8) before anything new; without it, only what is new."""
    pub = Publisher(router.endpoint, cache=5)
    with_history = without = None
    try:
        time.sleep(0.5)
        assert pub.publish("event", 8) == 8
        with_history = WatchProcess(tmp_path, router.endpoint, "c1",
                                    ["event", "--history", "-s", "s1"])
        (tmp_path / "plain").mkdir()
        without = WatchProcess(tmp_path / "plain", router.endpoint, "c1", ["event"])
        with_history.wait(lambda: len(seqs(with_history, "event")) >= 5, 20, "the cache")
        time.sleep(1.0)  # without --history: nothing of the cache arrives
        assert without.publications() == []
        pub.publish("event", 1)
        for w in (with_history, without):
            w.wait(lambda w=w: seqs(w, "event")[-1:] == [9], 20, "pub_seq 9")
        assert seqs(with_history, "event") == [4, 5, 6, 7, 8, 9]
        assert seqs(without, "event") == [9]
        assert with_history.misses() == [] == without.misses()
    finally:
        for w in (with_history, without):
            if w is not None:
                w.close()
        pub.close()


def test_watch_without_history_connected_straight_to_a_station(tmp_path: Path) -> None:
    """A watcher connected to the publishing peer itself (no router, as ``celld ctl`` to
    a lone daemon) prints new publications and none of the cache (the publisher's
    timestamps say which were published before it started)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    pub = Publisher(f"listen={endpoint}", cache=5)
    watch = None
    try:
        assert pub.publish("event", 8) == 8
        watch = WatchProcess(tmp_path, endpoint, "c1", ["event", "-s", "s1"])
        w = watch
        deadline = time.monotonic() + 20
        while not w.publications():
            assert time.monotonic() < deadline, w.stderr()
            pub.publish("event", 1)
            time.sleep(1.5)  # more than a heartbeat: the cache would have come by now
        got = seqs(w, "event")
        assert got[0] > 8 and got == list(range(got[0], got[0] + len(got))), got
        assert w.misses() == []
    finally:
        if watch is not None:
            watch.close()
        pub.close()


# -- the daemon -----------------------------------------------------------------------


def _utc(stamp: str) -> float:
    return datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()


def cell_daemon(tmp: Path, router: RouterProcess, log_dir: Path | None = None
                ) -> DaemonProcess:
    """``celld run`` (one fast simulated station, 40x) joined to ``router``; the cell
    file and state directory in ``tmp`` (written once), its log in ``log_dir``."""
    cell = tmp / "cell.toml"
    if not cell.exists():
        st = write_station(tmp, seed=5)
        cell.write_text(textwrap.dedent(f"""
            [cell]
            name = "c1"
            state_dir = "state"
            stations = ["{st.name}"]

            [zenoh]
            mode = "peer"
            listen = ["tcp/127.0.0.1:{free_port()}"]
            connect = ["{router.endpoint}"]
        """))
    d = DaemonProcess(log_dir or tmp, ["run", "--config", str(cell), "--time-scale", "40"],
                      notify=True)
    d.wait_notify("READY=1", 30)
    return d


def test_daemon_publications_survive_a_router_restart(router: RouterProcess,
                                                      tmp_path: Path) -> None:
    """``celld run`` joined to a router, ``celld ctl watch --history`` on the router:
    the router is killed while the station works and restarted 3 s later. The watcher
    prints every state and event publication since the daemon started exactly once
    (pub_seq 1, 2, 3 ... up to the numbers the daemon persisted at its clean stop), no
    loss, although transitions were made during the outage (the daemon's log)."""
    d = cell_daemon(tmp_path, router)
    watch = None
    try:
        (tmp_path / "w").mkdir()
        watch = WatchProcess(tmp_path / "w", router.endpoint, "c1", ["--history"])
        watch.wait(lambda: len(watch.publications("event")) >= 2, 60, "two events")

        router.kill()
        down = time.time()
        time.sleep(3.0)
        up = time.time()
        router.start()
        seen = len(watch.publications("event"))
        watch.wait(lambda: len(watch.publications("event")) >= seen + 2, 60,
                   "two more events after the router restart")
        assert d.terminate()[0] == 0
        persisted = json.loads((tmp_path / "state" / "stations" / "s1.json").read_text())
        final: dict[str, int] = persisted["pub_seq"]
        for topic in ("state", "event"):
            watch.wait(lambda t=topic: seqs(watch, t)[-1:] == [final[t]], 20,
                       f"the last {topic} pub_seq the daemon persisted ({final[topic]})")
            assert seqs(watch, topic) == list(range(1, final[topic] + 1)), topic
        sensor = seqs(watch, "sensor")
        assert sensor == sorted(set(sensor))  # no duplicate (the cache holds fewer)
        assert [m for m in watch.misses() if not m["key"].endswith("/sensor")] == []

        during: list[dict[str, Any]] = []
        for line in d.log().splitlines():
            if line.startswith("{"):
                rec = json.loads(line)
                if rec.get("event") == "transition" and down < _utc(rec["timestamp"]) < up:
                    during.append(rec)
        assert during, "no transition during the outage: the test proved nothing"
    finally:
        if watch is not None:
            watch.close()
        d.close()


def test_watch_across_a_daemon_killed_and_restarted(router: RouterProcess,
                                                   tmp_path: Path) -> None:
    """The daemon is killed with SIGKILL and started again on its state directory: the
    watcher goes on printing its publications, the restarted daemon's numbers above the
    killed one's (pub_seq continues across the restart; a gap, never a repeat)."""
    from celld.station.persistence import PUB_SEQ_RESERVE

    for sub in ("d1", "d2", "w"):
        (tmp_path / sub).mkdir()
    d1 = cell_daemon(tmp_path, router, tmp_path / "d1")
    d2 = watch = None
    try:
        watch = WatchProcess(tmp_path / "w", router.endpoint, "c1", ["-s", "s1"])
        w = watch
        w.wait(lambda: len(w.publications("event")) >= 2, 60, "two events")
        d1.proc.kill()
        d1.proc.wait(10)
        before = {t: seqs(w, t)[-1] for t in ("state", "event")}
        events = len(seqs(w, "event"))
        d2 = cell_daemon(tmp_path, router, tmp_path / "d2")
        w.wait(lambda: len(seqs(w, "event")) >= events + 2, 60,
               "two events of the restarted daemon")
        for topic in ("state", "event"):
            got = seqs(w, topic)
            assert got == sorted(set(got)), (topic, got)  # increasing: no repeat
            after = got[got.index(before[topic]) + 1]
            assert before[topic] < after <= before[topic] + PUB_SEQ_RESERVE, (topic, got)
    finally:
        if watch is not None:
            watch.close()
        for d in (d1, d2):
            if d is not None:
                d.close()


# -- in one process -------------------------------------------------------------------


async def test_watcher_drops_a_pub_seq_it_already_delivered() -> None:
    """Two subscriptions that overlap (``-s s1 -s s1``) deliver each sample twice; the
    watcher prints each (station, topic, pub_seq) once, and refuses an unknown topic."""
    import asyncio

    import zenoh

    from celld.bus import CellBus, session_config
    from celld.config import ZenohConfig
    from celld.watch import Publication, Watcher

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    daemon = zenoh.open(session_config(ZenohConfig(mode="peer", listen=(endpoint,))))
    client = zenoh.open(session_config(ZenohConfig(mode="client", listen=(),
                                                   connect=(endpoint,))))
    bus = CellBus(daemon, "c1")
    got: list[Any] = []

    async def handler(cmd: str, args: Any) -> dict[str, Any]:
        return {}

    try:
        with pytest.raises(ValueError, match="unknown topic 'alarms'"):
            Watcher(client, "c1", got.append, topics=["alarms"])
        sb = bus.station("s1", status=dict, handler=handler)
        w = Watcher(client, "c1", got.append, stations=["s1", "s1"], topics=["event"])
        try:
            await asyncio.sleep(0.5)
            for k in range(5):
                sb.publish("event", {"seq": k + 1})
            async with asyncio.timeout(10):
                while len(got) < 5:
                    await asyncio.sleep(0.05)
            await asyncio.sleep(0.5)  # the second copies have arrived, and were dropped
        finally:
            w.close()
        assert all(isinstance(p, Publication) for p in got)
        assert [(p.station, p.topic, p.pub_seq, p.payload["seq"]) for p in got] == [
            ("s1", "event", k, k) for k in range(1, 6)]
    finally:
        client.close()
        bus.close()
