"""A station's files on disk: its counters, selected part and part in hand
(``state_dir/stations/<name>.json``), and the one writer of a station file.

:class:`OrderedWriter` writes one file's documents atomically
(:func:`celld.cache.atomic_write_text`), now or coalesced on a worker thread, never an
older document over a newer one; the counters here and the alarm history
(:mod:`celld.station.alarms`) are written through it.

The counters are written atomically (temp file, fsync, rename) synchronously when a
part arrives, so a part's entry (``parts_in`` and the ``in_hand`` marker with its
``seq``) is on disk before the part is in hand; after every finished part from a worker
thread (the marker is then gone); and on exit. The measured throughput per part type
(:mod:`celld.station.throughput`, key ``throughput``) is written and restored with the
counters (an invalid one is logged and measured again from zero). Restored at start: a
marker left on disk means the daemon stopped with that part in hand without counting
it (``kill -9``, a power cut), and the runner counts it rejected (``lost: daemon
restarted``). A missing file starts from zero; an unreadable or invalid one is logged
and ignored.

Documents are written in the order they were made: a coalesced write of an older
state never lands after a newer one (the synchronous arrival write).

Publication numbers (key ``pub_seq``, ``{topic: int}``; :meth:`CounterStore.next_pub_seq`)
are persisted with the counters as *reservations*, never one write per publication: the
file always holds, per topic, a number at least as high as any ``pub_seq`` already
handed out. A topic reserves :data:`PUB_SEQ_RESERVE` numbers ahead; once half of them
are used the next reservation is written in the background (the counters' coalesced
worker thread), and only if a topic runs out before that write lands is one written
synchronously (the first publication after a start does, once per topic). A clean stop
(:meth:`CounterStore.persist` with ``final=True``) writes the exact last numbers, so the
next start continues with the next one; after ``kill -9`` it continues after the
reservation: a gap of fewer than :data:`PUB_SEQ_RESERVE`, never a number twice. A
write that fails is logged and treated as written (the counters are not on disk
either): the hot path never retries a broken disk on every publication.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import itertools
import json
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import structlog

from celld.cache import atomic_write_text
from celld.machine import Counters, StationState
from celld.station.throughput import Throughput

__all__ = ["PUB_SEQ_RESERVE", "CounterStore", "InHand", "OrderedWriter", "Restored"]

log = structlog.get_logger("celld.station")

#: How many ``pub_seq`` numbers per topic each reservation on disk covers.
PUB_SEQ_RESERVE = 1000


@dataclass(frozen=True, slots=True)
class InHand:
    """The part that was in hand when the document was written."""

    seq: int
    part: str | None


@dataclass(frozen=True, slots=True)
class Restored:
    """What :meth:`CounterStore.restore` found (None where nothing valid was there)."""

    counters: Counters | None = None
    part: str | None = None
    in_hand: InHand | None = None


class OrderedWriter:
    """One file's documents, written atomically in the order they were made.

    A document is numbered when it is made (:meth:`number`, on the event loop);
    :meth:`write` drops a document older than the one already on disk, so a coalesced
    write of an older state that lands (from its worker thread) after a synchronous
    write of a newer one never overwrites it. :meth:`write_soon` writes from a worker
    thread, one write at a time, coalesced: the latest document always wins.

    Parameters
    ----------
    path : Path
        The file.
    log : structlog logger
        Where a failed write is logged (``failure``, with the path and the error).
    failure : str
        The log event of a failed write (``"cannot persist counters"``).
    """

    def __init__(self, path: Path, log: Any, failure: str) -> None:
        self.path = path
        self.log = log
        self.failure = failure
        #: Held while a document is written; what a write updates (``then``) is too.
        self.lock = threading.Lock()
        self._order = itertools.count(1)
        self._written = 0
        self._dirty = False
        self._task: asyncio.Task[None] | None = None

    def number(self) -> int:
        """The number of a document made now (a later one gets a higher number)."""
        return next(self._order)

    def write(self, made: int, text: str, *, then: Callable[[], None] | None = None) -> None:
        """Write ``text``, document number ``made`` (0: unnumbered, always written),
        atomically, unless a newer document is already on disk; ``then`` runs after a
        successful write, under :attr:`lock`. Never raises: a failure is logged."""
        with self.lock:
            if made and made < self._written:
                return
            try:
                atomic_write_text(self.path, text)
            except OSError as exc:
                self.log.error(self.failure, path=str(self.path), error=str(exc))
                return
            self._written = max(self._written, made)
            if then is not None:
                then()

    def write_soon(self, make: Callable[[], Callable[[], None]]) -> None:
        """Write from a worker thread (an fsync must not stall the event loop),
        coalesced: each time the worker is free, ``make`` is called on the loop to make
        the latest document and returns the call that writes it (run on the thread).
        Without a running loop, now."""
        self._dirty = True
        if self._task is not None and not self._task.done():
            return
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            self._dirty = False
            make()()
            return
        self._task = loop.create_task(self._worker(make))

    async def flush(self) -> None:
        """Wait for a write in progress (never raises)."""
        if self._task is not None:
            with contextlib.suppress(BaseException):  # a failed write was logged
                await self._task

    async def _worker(self, make: Callable[[], Callable[[], None]]) -> None:
        while self._dirty:
            self._dirty = False
            await asyncio.to_thread(make())


class CounterStore:
    """Persisted counters of one station.

    Parameters
    ----------
    path : Path
        The station's JSON file.
    station : str
        Station name (logged, and written in the file).
    """

    def __init__(self, path: Path, station: str) -> None:
        self.path = path
        self.station = station
        self.log = log.bind(station=station)
        self._writer = OrderedWriter(path, self.log, "cannot persist counters")
        self._made: dict[str, tuple[int, dict[str, int]]] = {}  # document -> when, pub_seq
        #: Measured throughput per part type (restored with the counters, written with them).
        self.throughput = Throughput()
        self._current: Callable[[], StationState] | None = None
        self._pub_last: dict[str, int] = {}  # the last pub_seq handed out, per topic
        self._pub_reserved: dict[str, int] = {}  # what the next document reserves
        self._pub_durable: dict[str, int] = {}  # what the file on disk reserves

    def track(self, current: Callable[[], StationState]) -> None:
        """The station's current state, written with a ``pub_seq`` reservation."""
        self._current = current

    def next_pub_seq(self, topic: str) -> int:
        """The next ``pub_seq`` of ``topic``: 1, 2, 3 ... continuing across restarts
        (see the module docstring; call :meth:`track` first). Thread: the event loop."""
        n = self._pub_last.get(topic, 0) + 1
        self._pub_last[topic] = n
        durable = self._pub_durable.get(topic, 0)
        if n > durable:  # not covered on disk: reserve now, before it is published
            self._pub_reserved[topic] = n + PUB_SEQ_RESERVE - 1
            if self._current is None:
                raise RuntimeError("CounterStore.next_pub_seq before track()")
            self.persist(self._current())
            with self._writer.lock:  # a failed write was logged; never retry it per publication
                self._pub_durable[topic] = max(self._pub_durable.get(topic, 0),
                                               self._pub_reserved[topic])
        elif self._pub_reserved.get(topic, 0) <= durable and durable - n < PUB_SEQ_RESERVE // 2:
            self._pub_reserved[topic] = n + PUB_SEQ_RESERVE - 1  # ahead, in the background
            if self._current is not None:
                self.persist_soon(self._current)
        return n

    @property
    def pub_seq(self) -> dict[str, int]:
        """The last ``pub_seq`` handed out per topic."""
        return dict(self._pub_last)

    def restore(self, labels: tuple[str, ...]) -> Restored:
        """Counters, selected part (not restored if no longer among ``labels``) and the
        part in hand at the last write."""
        try:
            doc = json.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return Restored()
        except (OSError, ValueError) as exc:
            log.warning("persisted station state unreadable; starting from zero",
                        station=self.station, path=str(self.path), error=str(exc))
            return Restored()
        if isinstance(doc, dict) and "pub_seq" in doc:
            try:
                seqs = _pub_seq(doc["pub_seq"])
            except ValueError as exc:
                log.warning("persisted pub_seq invalid; numbering publications from 1",
                            station=self.station, error=str(exc))
            else:
                self._pub_last, self._pub_reserved = dict(seqs), dict(seqs)
                self._pub_durable = dict(seqs)
        try:
            counters = Counters.from_dict(doc["counters"])
            in_hand = _in_hand(doc.get("in_hand"))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            log.warning("persisted counters invalid; starting from zero",
                        station=self.station, error=str(exc))
            return Restored()
        if in_hand is not None and in_hand.seq > counters.parts_in:
            # The entry counts the part; never hand its number out again.
            counters = Counters.from_dict({**counters.to_dict(), "parts_in": in_hand.seq})
        part = doc.get("part")
        if "throughput" in doc:
            try:
                self.throughput = Throughput.from_dict(doc["throughput"])
            except ValueError as exc:
                log.warning("persisted throughput invalid; measuring it from zero",
                            station=self.station, error=str(exc))
        return Restored(counters, part if part in labels else None, in_hand)

    def document(self, state: StationState, *, final: bool = False) -> str:
        """The file's text for ``state``; ``final``: with the exact last ``pub_seq``
        numbers instead of the reservations (nothing is published after it)."""
        in_hand = {"seq": state.seq, "part": state.part} if state.in_cycle else None
        pub_seq = dict(self._pub_last if final else
                       {t: max(n, self._pub_reserved.get(t, 0))
                        for t, n in self._pub_last.items()})
        text = json.dumps({"station": self.station, "part": state.part,
                           "counters": state.counters.to_dict(), "in_hand": in_hand,
                           "throughput": self.throughput.to_dict(), "pub_seq": pub_seq},
                          indent=1)
        self._made[text] = (self._writer.number(), pub_seq)
        return text

    def write(self, text: str) -> None:
        """Write ``text`` atomically, unless a newer document is already on disk (never
        raises: a failure is logged)."""
        made, pub_seq = self._made.pop(text, (0, {}))

        def durable() -> None:
            self._pub_durable = pub_seq

        self._writer.write(made, text, then=durable if made else None)

    def persist(self, state: StationState, *, final: bool = False) -> None:
        """Write counters, the selected part and the part in hand atomically, now
        (fsync before it returns; never raises). ``final``: the last write before the
        station's publications stop (a clean exit): the exact ``pub_seq`` numbers."""
        self.write(self.document(state, final=final))

    def persist_soon(self, current: Callable[[], StationState]) -> None:
        """Persist from a worker thread (an fsync must not stall the event loop);
        writes are serialised and coalesced, the latest state always wins."""
        self._writer.write_soon(lambda: functools.partial(self.write, self.document(current())))

    async def flush(self) -> None:
        """Wait for a write in progress (never raises)."""
        await self._writer.flush()


def _pub_seq(value: object) -> dict[str, int]:
    if not isinstance(value, dict):
        raise ValueError(f"pub_seq: expected an object, got {value!r}")
    for topic, n in value.items():
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ValueError(f"pub_seq.{topic}: expected an integer >= 0, got {n!r}")
    return dict(value)


def _in_hand(value: object) -> InHand | None:
    if value is None:
        return None
    if not isinstance(value, dict):
        raise ValueError(f"in_hand: expected an object or null, got {value!r}")
    seq, part = value.get("seq"), value.get("part")
    if isinstance(seq, bool) or not isinstance(seq, int) or seq < 1:
        raise ValueError(f"in_hand.seq: expected an integer >= 1, got {seq!r}")
    if part is not None and not isinstance(part, str):
        raise ValueError(f"in_hand.part: expected a string, got {part!r}")
    return InHand(seq, part)
