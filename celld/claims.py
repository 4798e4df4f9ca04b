"""Station names are unique in a cell: a daemon claims its stations before it runs them.

A station is *alive* while its liveliness token ``celld/<cell>/<station>/alive`` is up
(:mod:`celld.bus`). Before a daemon declares any of a station's keys it checks, through
the session it has just opened (so through the cell router, when it connects to one):

1. **alive**: a liveliness query on ``celld/<cell>/<station>/alive``; if the token is
   present another daemon runs the station and this one refuses to start
   (:class:`DuplicateStation`, an ``OSError``: ``celld run`` exits 1 with one stderr line
   naming the station, the cell and the endpoint);
2. **claim**: it declares a second liveliness token, ``celld/<cell>/<station>/claim/<zid>``
   (``<zid>`` its Zenoh session id, hex), subscribes to ``celld/<cell>/<station>/claim/*``
   with history and queries the same key once. This closes the race of two daemons
   starting at once, both finding no ``alive`` token: tokens under the same key are
   merged by the router (a subscriber never sees the second ``alive``), but the claims
   have distinct keys. Whichever daemon's claim reached the router first is seen by the
   other's query or subscriber; the claims are ranked by session id and the higher id
   gives the station up: refused at start when it sees the lower one before declaring
   its keys, or, when the lower claim only arrives later, its daemon stops (exit 1, same
   stderr line) within the round trip through the router. The lower id runs on.

Why a claim and not only the ``alive`` token: Zenoh merges tokens of one key, so a
duplicate ``alive`` is invisible to every subscriber (measured with zenoh 1.10.2: the
second token gives no PUT; when it goes, subscribers even see a DELETE while the first
one is still up). The claim costs one token per station.

Limits (documented in the README, "Running a cell"):

- the check sees what the session reaches when it starts: a daemon in client mode
  (``[zenoh] mode = "client"``, the cell's daemons behind a router) opens only once it
  is connected, so its check is complete; two daemons in *peer* mode that reach each
  other only through a router do not see each other's tokens in zenoh 1.10 without
  gossip scouting (which celld keeps off), so their duplicate goes unnoticed: run the
  daemons of a routed cell as clients;
- a daemon killed by a power cut keeps its tokens alive until the router's lease on its
  session expires (``transport/link/tx/lease``, 10 s by default); a restart in that
  window is refused and systemd's ``Restart=on-failure`` tries again. A process killed
  on a running machine closes its socket, and its tokens go at once.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

import structlog
import zenoh

from celld.bus import key_prefix, undeclare_all

__all__ = ["DuplicateStation", "StationClaims", "claim_key", "duplicate_message"]

log = structlog.get_logger("celld.claims")

#: Seconds a liveliness query of the start-up check waits (answered by the router from
#: its token table, so well under a millisecond on loopback when nothing is lost).
CHECK_TIMEOUT_S = 2.0


class DuplicateStation(OSError):
    """A station of this daemon is alive, or claimed first, elsewhere in the cell."""


def claim_key(cell: str, station: str, zid: str) -> str:
    return f"{key_prefix(cell, station)}/claim/{zid}"


def duplicate_message(cell: str, station: str, endpoints: Sequence[str], *,
                      how: str = "is already alive") -> str:
    """The one stderr line of a refused station."""
    where = ", ".join(endpoints) or "this session"
    return (f"station {station!r} of cell {cell!r} {how} at {where} (another daemon runs "
            f"it); station names are unique in a cell: stop the other daemon or rename "
            f"the station")


def _is_zid(text: str) -> bool:
    return 0 < len(text) <= 32 and all(c in "0123456789abcdef" for c in text)


def _zid_rank(zid: str) -> int:
    return int(zid, 16)


class StationClaims:
    """This daemon's claims on its stations' names (see the module docstring).

    Parameters
    ----------
    session : zenoh.Session
    cell : str
    stations : sequence of str
    endpoints : sequence of str
        Where the session reaches the cell (for the error message).
    on_lost : callable (station, message) -> None
        Called on a Zenoh thread when a station is lost after :meth:`check` returned
        (a concurrent daemon with a lower session id claimed it).
    """

    def __init__(self, session: zenoh.Session, cell: str, stations: Sequence[str], *,
                 endpoints: Sequence[str],
                 on_lost: Callable[[str, str], None] | None = None) -> None:
        self._session = session
        self.cell = cell
        self.stations = tuple(stations)
        self.endpoints = tuple(endpoints)
        self.zid = str(session.zid())
        self._on_lost = on_lost
        self._decls: list[Any] = []
        self._lock = threading.Lock()
        self._checked = False
        self._lost: set[str] = set()
        self._early: dict[str, set[str]] = {}

    def check(self) -> None:
        """Refuse (raise :class:`DuplicateStation`) a station that is alive or claimed
        by a lower session id; otherwise leave this daemon's claims declared.

        Blocking (liveliness queries): call it off the event loop.
        """
        live = self._session.liveliness()
        for name in self.stations:
            alive = f"{key_prefix(self.cell, name)}/alive"
            if any(r.ok is not None for r in live.get(alive, timeout=CHECK_TIMEOUT_S)):
                self.close()
                raise DuplicateStation(duplicate_message(self.cell, name, self.endpoints))
        for name in self.stations:
            self._decls.append(live.declare_token(claim_key(self.cell, name, self.zid)))
            self._decls.append(live.declare_subscriber(
                f"{key_prefix(self.cell, name)}/claim/*", self._on_claim(name), history=True))
        queried = {name: self._other_claims(name) for name in self.stations}
        with self._lock:  # from here on the subscriber reports a late claim as a loss
            self._checked = True
            seen = {name: sorted(set(queried[name]) | self._early.pop(name, set()),
                                 key=_zid_rank) for name in self.stations}
        for name, others in seen.items():
            lower = [z for z in others if _zid_rank(z) < _zid_rank(self.zid)]
            if lower:
                self.close()
                raise DuplicateStation(duplicate_message(
                    self.cell, name, self.endpoints,
                    how=f"is being claimed at the same time by session {lower[0]}"))
            if others:
                log.warning("station claimed by another daemon at the same time; it has a "
                            "higher session id and gives the station up", station=name,
                            other=others[0], zid=self.zid)

    def _other_claims(self, station: str) -> list[str]:
        prefix = f"{key_prefix(self.cell, station)}/claim/"
        out = []
        for r in self._session.liveliness().get(f"{prefix}*", timeout=CHECK_TIMEOUT_S):
            if r.ok is not None:
                zid = str(r.ok.key_expr)[len(prefix):]
                if zid != self.zid and _is_zid(zid):
                    out.append(zid)
        return out

    def _on_claim(self, station: str) -> Callable[[zenoh.Sample], None]:
        prefix = f"{key_prefix(self.cell, station)}/claim/"

        def on_sample(sample: zenoh.Sample) -> None:  # a Zenoh thread
            zid = str(sample.key_expr)[len(prefix):]
            if sample.kind != zenoh.SampleKind.PUT or zid == self.zid or not _is_zid(zid):
                return
            with self._lock:
                if not self._checked:  # check() decides, on these and on its query
                    self._early.setdefault(station, set()).add(zid)
                    return
                if _zid_rank(zid) > _zid_rank(self.zid) or station in self._lost:
                    return  # the other daemon gives it up (or this one already did)
                self._lost.add(station)
            msg = duplicate_message(self.cell, station, self.endpoints,
                                    how=f"was claimed at the same time by session {zid}")
            if self._on_lost is not None:
                self._on_lost(station, msg)

        return on_sample

    def close(self) -> None:
        """Undeclare the claims and their subscribers."""
        undeclare_all(self._decls)
        self._decls.clear()
