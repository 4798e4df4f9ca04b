"""``celld ctl watch``: the stations' publications, with history, recovery and losses.

The client side of issue 12's "no event lost". One ``zenoh.ext`` advanced subscriber
per station (or every station of the cell, ``*``) and topic, paired with the stations'
advanced publishers (:mod:`celld.bus`):

* **recovery**: it follows each publisher's heartbeat (every
  :data:`celld.bus.HEARTBEAT_S`); when it sees a publisher's sequence number jump (a
  router restart, a network drop) it queries that publisher's cache for the samples it
  missed and delivers them in order. Zenoh 1.10.2 refuses periodic queries together with
  the heartbeat (``RecoveryConfig``: "invalid parameters"); the heartbeat is the one that
  also catches a lost *last* sample, so it is the one used.
* **losses**: what the cache no longer holds (more was published during the outage
  than :data:`celld.bus.CACHE_SAMPLES` keeps) is reported by Zenoh's sample-miss
  listener, as a :class:`Missed`.
* **history** (``history=True``, ``celld ctl watch --history``): on start, and for every
  publisher that appears later (a daemon started or restarted), its cache is delivered
  first. Off by default: ``watch`` prints what is published from now on, as it always
  has (``--count N`` waits for N new publications). Zenoh delivers a publisher's cache
  to a new subscriber on its first heartbeat whatever the history setting (measured,
  1.10.2), so without history the watcher drops what was published before it started,
  by the publication's Zenoh timestamp: the daemon's sessions stamp every sample,
  cached ones too (:func:`celld.bus.session_config`). That is the station's clock: one
  ahead of the watcher's by more than the time since the watcher started shows a few
  publications from just before; a sample without a timestamp is always printed.
* **duplicates**: the advanced subscriber drops what it already delivered from one
  publisher; on top of that a publication whose (station, topic, ``pub_seq``) was
  delivered in the last :data:`DEDUP_WINDOW` of its station and topic is dropped (a
  restarted daemon is a new publisher to Zenoh, never to ``pub_seq``).

Output of the command, one JSON line on stdout per publication and per loss::

    {"key": "celld/<cell>/<station>/<topic>", "t": UNIX_S, "payload": DOC}
    {"key": "celld/<cell>/<station>/<topic>", "t": UNIX_S, "missed": N,
     "source": "<zid>/<eid>"}

``payload`` is the publication's JSON document (a string if it is not JSON), ``t`` the
time it was received, rounded to ms. A loss line says that ``N`` consecutive
publications of that publisher (``source``: its Zenoh session id and entity id) are
lost for good; ``key`` is ``null`` in the rare case the watcher never learnt which key
that publisher has. Each loss also prints one line for a person on stderr. Counters in
``status`` stay authoritative.

Threading: Zenoh calls the callbacks on its threads; :class:`Watcher` only hands each
item to ``deliver`` (under a lock, in order), :func:`watch` queues them for the main
thread, which prints.
"""

from __future__ import annotations

import collections
import json
import queue
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TextIO

import zenoh
import zenoh.ext

from celld.bus import TOPICS, key_prefix, undeclare_all

__all__ = ["DEDUP_WINDOW", "Missed", "Publication", "Watcher", "watch"]

#: How many of the last ``pub_seq`` numbers per station and topic the watcher remembers
#: to drop duplicates (more than any cache holds: :data:`celld.bus.CACHE_SAMPLES`).
DEDUP_WINDOW = 4096

#: The chunk between a publisher's key and its ids in its liveliness token
#: (``<key>/@adv/pub/<zid>/<eid>/...``, zenoh-ext 1.x).
_ADV_PUB = "/@adv/pub/"


@dataclass(frozen=True, slots=True)
class Publication:
    """One publication as delivered (``payload``: the JSON document, or the text)."""

    key: str
    station: str
    topic: str
    payload: Any
    pub_seq: int | None
    t: float

    def to_dict(self) -> dict[str, Any]:
        return {"key": self.key, "t": round(self.t, 3), "payload": self.payload}


@dataclass(frozen=True, slots=True)
class Missed:
    """``missed`` consecutive publications of publisher ``source`` lost beyond its cache."""

    key: str | None
    missed: int
    source: str
    t: float

    def to_dict(self) -> dict[str, Any]:
        return {"key": self.key, "t": round(self.t, 3), "missed": self.missed,
                "source": self.source}

    def describe(self) -> str:
        where = self.key or "an unknown key"
        return (f"lost {self.missed} publication(s) on {where} beyond the publisher's "
                f"cache (publisher {self.source})")


def _source(gid: zenoh.EntityGlobalId) -> str:
    return f"{gid.zid}/{gid.eid}"


class _Seen:
    """The last :data:`DEDUP_WINDOW` ``pub_seq`` numbers of one station and topic."""

    __slots__ = ("order", "seqs")

    def __init__(self) -> None:
        self.order: collections.deque[int] = collections.deque()
        self.seqs: set[int] = set()

    def first_time(self, n: int) -> bool:
        if n in self.seqs:
            return False
        self.seqs.add(n)
        self.order.append(n)
        if len(self.order) > DEDUP_WINDOW:
            self.seqs.discard(self.order.popleft())
        return True


class Watcher:
    """Advanced subscribers on a cell's publications.

    Parameters
    ----------
    session : zenoh.Session
    cell : str
    deliver : callable (Publication | Missed) -> None
        Called on a Zenoh thread, one call at a time, in the order received.
    stations : sequence of str, optional
        Station names (default: every station of the cell).
    topics : sequence of str, optional
        Among :data:`celld.bus.TOPICS` (default: all).
    history : bool, keyword-only
        Deliver each publisher's cache first (on start and when it appears).
    """

    def __init__(
        self,
        session: zenoh.Session,
        cell: str,
        deliver: Callable[[Publication | Missed], None],
        *,
        stations: Sequence[str] = (),
        topics: Sequence[str] = TOPICS,
        history: bool = False,
    ) -> None:
        unknown = sorted(set(topics) - set(TOPICS))
        if unknown:
            raise ValueError(f"unknown topic {unknown[0]!r} (expected one of "
                             f"{', '.join(TOPICS)})")
        self._deliver = deliver
        self._lock = threading.Lock()
        self._seen: dict[tuple[str, str], _Seen] = {}
        self._keys: dict[str, str] = {}  # publisher "<zid>/<eid>" -> its key
        self._decls: list[Any] = []
        self._since = None if history else time.time()  # without history: newer only
        try:
            for station in stations or ("*",):
                for topic in topics:
                    self._subscribe(session, f"{key_prefix(cell, station)}/{topic}", history)
        except BaseException:
            self.close()
            raise

    def _subscribe(self, session: zenoh.Session, key: str, history: bool) -> None:
        sub = zenoh.ext.declare_advanced_subscriber(
            session, key, self._on_sample,
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True) if history else None,
            recovery=zenoh.ext.RecoveryConfig(periodic_queries=None, heartbeat=True),
        )
        self._decls.append(sub)
        self._decls.append(sub.sample_miss_listener(self._on_miss))
        # Which key each publisher has (its liveliness token), to name a loss's key
        # even when none of that publisher's samples arrived.
        self._decls.append(sub.detect_publishers(self._on_publisher, history=True))

    def _on_publisher(self, sample: zenoh.Sample) -> None:  # a Zenoh thread
        token = str(sample.key_expr)
        key, sep, ids = token.partition(_ADV_PUB)
        parts = ids.split("/")
        if sep and len(parts) >= 2:
            with self._lock:
                self._keys[f"{parts[0]}/{parts[1]}"] = key

    def _on_sample(self, sample: zenoh.Sample) -> None:  # a Zenoh thread
        stamp = sample.timestamp
        if (self._since is not None and stamp is not None
                and stamp.get_time().timestamp() < self._since):
            return  # published before the watch started (from the cache)
        key = str(sample.key_expr)
        chunks = key.split("/")
        station, topic = chunks[-2], chunks[-1]
        text = sample.payload.to_bytes().decode("utf-8", "replace")  # anyone may publish
        try:
            payload: Any = json.loads(text)
        except ValueError:
            payload = text
        n = payload.get("pub_seq") if isinstance(payload, dict) else None
        seq = n if isinstance(n, int) and not isinstance(n, bool) else None
        with self._lock:
            info = sample.source_info
            if info is not None:
                self._keys.setdefault(_source(info.source_id), key)
            if seq is not None and not self._seen.setdefault(
                    (station, topic), _Seen()).first_time(seq):
                return
            self._deliver(Publication(key, station, topic, payload, seq, time.time()))

    def _on_miss(self, miss: zenoh.ext.Miss) -> None:  # a Zenoh thread
        source = _source(miss.source)
        with self._lock:
            self._deliver(Missed(self._keys.get(source), miss.nb, source, time.time()))

    def close(self) -> None:
        """Undeclare the listeners, then the subscribers."""
        undeclare_all(reversed(self._decls))
        self._decls.clear()


def watch(
    session: zenoh.Session,
    cell: str,
    *,
    stations: Sequence[str] = (),
    topics: Sequence[str] = TOPICS,
    history: bool = False,
    count: int = 0,
    out: TextIO | None = None,
    err: TextIO | None = None,
) -> int:
    """Print publications and losses as JSON lines (module docstring) until ``count``
    publications were printed (0: until interrupted); the exit code (0)."""
    out = out or sys.stdout
    err = err or sys.stderr
    items: queue.Queue[Publication | Missed] = queue.Queue()
    watcher = Watcher(session, cell, items.put, stations=stations, topics=topics,
                      history=history)
    printed = 0
    try:
        while count == 0 or printed < count:
            try:
                item = items.get(timeout=0.5)
            except queue.Empty:
                continue
            print(json.dumps(item.to_dict()), file=out, flush=True)
            if isinstance(item, Missed):
                print(f"celld ctl watch: {item.describe()}", file=err, flush=True)
            else:
                printed += 1
    except KeyboardInterrupt:
        pass
    finally:
        watcher.close()
    return 0
