"""Station name claims: an alive station is refused; of two daemons claiming a name at
once exactly one keeps it, the lower session id.

Sessions here are real: a router on a free 127.0.0.1 port and client sessions (the
cell's daemons) connected to it, scouting off.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest
import zenoh
from daemon_harness import free_port

from celld.bus import session_config
from celld.claims import DuplicateStation, StationClaims
from celld.client import client_session
from celld.config import ZenohConfig


@pytest.fixture
def endpoint() -> Iterator[str]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(session_config(ZenohConfig(mode="router", listen=(ep,))))
    try:
        yield ep
    finally:
        router.close()


def test_a_station_alive_elsewhere_is_refused_naming_station_cell_and_endpoint(
        endpoint: str) -> None:
    """An alive token for the station makes check() raise, with the three names."""
    other = client_session([endpoint])
    me = client_session([endpoint])
    token = other.liveliness().declare_token("celld/c1/s2/alive")
    try:
        claims = StationClaims(me, "c1", ["s1", "s2"], endpoints=[endpoint])
        with pytest.raises(DuplicateStation) as err:
            claims.check()
        assert "'s2'" in str(err.value) and "'c1'" in str(err.value)
        assert endpoint in str(err.value)
        # refused: nothing of it is left declared
        left = [str(r.ok.key_expr) for r in
                other.liveliness().get("celld/c1/*/claim/*", timeout=1) if r.ok is not None]
        assert left == []
    finally:
        token.undeclare()
        me.close()
        other.close()


def test_a_free_name_is_claimed_and_the_claim_is_visible(endpoint: str) -> None:
    """check() passes and leaves celld/<cell>/<station>/claim/<zid> declared."""
    me = client_session([endpoint])
    watcher = client_session([endpoint])
    try:
        claims = StationClaims(me, "c1", ["s1"], endpoints=[endpoint])
        claims.check()
        keys = [str(r.ok.key_expr) for r in
                watcher.liveliness().get("celld/c1/**", timeout=1) if r.ok is not None]
        assert keys == [f"celld/c1/s1/claim/{me.zid()}"]
        claims.close()
        time.sleep(0.2)
        assert [r for r in watcher.liveliness().get("celld/c1/**", timeout=1)
                if r.ok is not None] == []
    finally:
        me.close()
        watcher.close()


@pytest.mark.parametrize("together", [True, False], ids=["at-once", "one-after-other"])
def test_two_daemons_claiming_one_name_leave_exactly_the_lower_session_id(
        endpoint: str, together: bool) -> None:
    """Whether the two checks overlap or not, exactly one daemon keeps the station
    (refused at check, or told through on_lost), and it is the lower session id."""
    sessions = [client_session([endpoint]) for _ in range(2)]
    lost: dict[int, str] = {}
    refused: dict[int, str] = {}
    done = threading.Barrier(2) if together else None

    def claim(k: int) -> None:
        c = StationClaims(sessions[k], "c1", ["s1"], endpoints=[endpoint],
                          on_lost=lambda st, msg: lost.__setitem__(k, msg))
        if done is not None:
            done.wait(5)
        try:
            c.check()
        except DuplicateStation as exc:
            refused[k] = str(exc)

    try:
        if together:
            threads = [threading.Thread(target=claim, args=(k,)) for k in range(2)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(10)
        else:
            claim(0)
            claim(1)
        deadline = time.monotonic() + 3
        while len(lost) + len(refused) < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)  # a second loser would show up within this
        zids = [int(str(s.zid()), 16) for s in sessions]
        loser = 0 if zids[0] > zids[1] else 1
        assert set(lost) | set(refused) == {loser}, (lost, refused, zids)
        assert not set(lost) & set(refused)
        msg = (lost | refused)[loser]
        assert "'s1'" in msg and "'c1'" in msg and "at the same time" in msg
    finally:
        for s in sessions:
            s.close()
