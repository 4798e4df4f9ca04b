"""Zenoh: the daemon's control and telemetry interface (key expressions and payloads).

Key expressions (``<cell>`` and ``<station>`` are the names from the config files);
every payload is UTF-8 JSON:

===========================================  ===========  ======================================
key expression                               kind         payload
===========================================  ===========  ======================================
``celld/<cell>/<station>/alive``             liveliness   (token; present while the station runs)
``celld/<cell>/<station>/claim/<zid>``       liveliness   (token; the daemon's claim on the name,
                                                          :mod:`celld.claims`)
``celld/<cell>/<station>/status``            queryable    ``{"ok": true, "station", "state",
                                                          "phase", "part", "pending_part",
                                                          "parts", "mixed", "counters", ...}``
``celld/<cell>/<station>/cmd/part``          queryable    query ``{"part": NAME}`` (and
                                                          ``"override": true`` to run a
                                                          part type below its
                                                          ``[qualify] min_success``)
``celld/<cell>/<station>/cmd/start``         queryable    query empty or ``{}``
``celld/<cell>/<station>/cmd/stop``          queryable    query empty or ``{}``
``celld/<cell>/<station>/cmd/hold``          queryable    query empty or ``{}``
``celld/<cell>/<station>/cmd/reset``         queryable    query empty or ``{}``
``celld/<cell>/<station>/cmd/ack``           queryable    query ``{"id": N}`` or ``{"all": true}``:
                                                          acknowledge alarms
``celld/<cell>/<station>/alarms``            queryable    ``{"ok": true, "station", "active":
                                                          [ALARM...], "history": [ALARM...]}``
                                                          (:mod:`celld.station.alarms`)
``celld/<cell>/<station>/sim/fault``         queryable    simulated stations only:
                                                          ``{"fault": KIND}`` (see the README)
``celld/<cell>/cmd/reload``                  queryable    re-read the part libraries, replan
``celld/<cell>/<station>/state``             publication each transition: ``{"station",
                                                          "state", "phase", "previous",
                                                          "event", "part", "seq", "t_s",
                                                          "pub_seq"}``; cache 500
``celld/<cell>/<station>/event``             publication each finished part: ``{"seq", "part",
                                                          "result", "actions", "cycle_s",
                                                          "final_edge", ..., "pub_seq"}``;
                                                          cache 1000
``celld/<cell>/<station>/sensor``            publication each reading: ``{"seq", "mask",
                                                          "reading", "beams", "t_s",
                                                          "pub_seq"}``; cache 200
``celld/<cell>/<station>/alarm``             publication each alarm raised or acknowledged:
                                                          ``{"station", ALARM fields,
                                                          "pub_seq"}``; cache 500
``celld/<cell>/<station>/<topic>/@adv/**``   (zenoh.ext)  the advanced publishers' own keys:
                                                          publisher liveliness, heartbeat,
                                                          cache queryable (``@adv`` is a
                                                          verbatim chunk: no wildcard reaches
                                                          it)
===========================================  ===========  ======================================

Every query is answered with exactly one reply per queryable it reaches, ``{"ok": true,
...}`` or ``{"ok": false, "error": "..."}``, on that queryable's own key; malformed
payloads, unknown part types and commands that the station's state does not allow are
refused and change nothing.

Commands (``cmd/*``, ``sim/fault``, ``cmd/reload``) run only for a query on their exact
key: a wildcard query that reaches them (``celld/<cell>/**``, ``.../cmd/*``) gets a refusal
from each and runs nothing. ``status`` and ``alarms`` are read-only and answer wildcard
queries too.

Hostile input: a query payload over :data:`MAX_PAYLOAD_BYTES` is refused before it is
read; JSON nested too deeply or with numbers too long for Python is refused as bad input;
a name (part type, fault) is at most :data:`MAX_NAME_CHARS` characters; whatever a reply
or a log line echoes is clipped by :func:`clip`. Each session's receive buffer drops
messages over :data:`MAX_MESSAGE_BYTES` (``transport/link/rx/max_message_size``; shared
memory is off, as it would bypass that cap), so the library never assembles a huge query
(a dropped query gets no reply; the caller times out).

Publications (:data:`TOPICS`) go out through ``zenoh.ext`` advanced publishers (issue
12, "no event lost"): each keeps its last :data:`CACHE_SAMPLES` ``[topic]`` samples (per
station and topic, in the daemon's memory) for advanced subscribers' history and
recovery queries, sends a heartbeat with its last sequence number every
:data:`HEARTBEAT_S` so a subscriber detects samples it missed (even the last ones), and
announces itself with a liveliness token (publisher detection: a subscriber started
later, or a router restarted, finds it and queries its cache). ``celld ctl watch``
(:mod:`celld.watch`) is the matching subscriber. Every payload also carries
``"pub_seq"``: 1, 2, 3 ... per station and topic in publication order, continuing across
daemon restarts (:meth:`celld.station.persistence.CounterStore.next_pub_seq`), so a
client tells a gap from a restart; the publishers' own sequence numbers start again with
each process.

Threading (STYLE.md example 5): Zenoh calls the query callbacks on its own threads.
The callback only hands the query to the event loop with
``loop.call_soon_threadsafe``; parsing, the command and the reply run on the loop, so
the station state is only ever touched from one thread.

Network rules: every session gets explicit listen endpoints (default
``tcp/127.0.0.1:7447``), multicast and gossip scouting turned off, the message size
cap and timestamping on (every sample carries its publisher's time, a cached one too),
whatever the optional JSON5 file says.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Awaitable, Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import structlog
import zenoh
import zenoh.ext

if TYPE_CHECKING:  # only a type here: a client (celld ctl) never imports the config loaders
    from celld.config import ZenohConfig

__all__ = [
    "CACHE_SAMPLES",
    "COMMANDS",
    "HEARTBEAT_S",
    "MAX_MESSAGE_BYTES",
    "MAX_NAME_CHARS",
    "MAX_PAYLOAD_BYTES",
    "TOPICS",
    "CellBus",
    "CommandError",
    "Declared",
    "StationBus",
    "advanced_publisher",
    "clip",
    "endpoint_config",
    "key_prefix",
    "open_session",
    "parse_command",
    "session_config",
    "undeclare_all",
]

log = structlog.get_logger("celld.bus")

#: Commands a station answers under ``cmd/``.
COMMANDS = ("part", "start", "stop", "hold", "reset", "ack")

#: A station's publications: topic -> how many of its last samples the station's advanced
#: publisher keeps for late and recovering subscribers (the publication cache, per station
#: and topic, in the daemon's memory: a few hundred bytes a sample). Measured at 20x
#: (``benchmarks/bench_publish.py``, README "No event lost"): a station publishes about
#: 2.0 ``state``, 0.57 ``sensor`` and 0.37 ``event`` documents a second, so these cover
#: outages of about 250 s, 350 s and 45 min at 20x (20 times longer at 1x), far beyond
#: the 10 s a reconnect takes (alarms are rare: 500 of them cover days). Events are the
#: most precious, readings the least; a watcher started with ``--history`` prints all of
#: it. A new topic is one entry here.
CACHE_SAMPLES: Mapping[str, int] = {"state": 500, "event": 1000, "sensor": 200,
                                    "alarm": 500}

#: The topics a station publishes on (``celld/<cell>/<station>/<topic>``).
TOPICS: tuple[str, ...] = tuple(CACHE_SAMPLES)

#: Period of the advanced publishers' heartbeat (s): a subscriber learns the last sequence
#: number within this long and recovers the samples it missed from the cache.
HEARTBEAT_S = 1.0

#: The largest query payload the daemon reads (bytes); larger ones are refused unread.
#: A command is ``{"part": NAME}`` at most, so 16 KiB leaves ample room.
MAX_PAYLOAD_BYTES = 16 * 1024

#: The largest message a celld session assembles (bytes): Zenoh drops bigger ones.
MAX_MESSAGE_BYTES = 1024 * 1024

#: The longest part type or fault name a command accepts (characters).
MAX_NAME_CHARS = 200

#: What a reply or a log line echoes of a caller's input (characters), see clip().
ECHO_CHARS = 200

#: A command handler: ``(command, arguments) -> reply fields``; raises CommandError.
Handler = Callable[[str, Mapping[str, Any]], Awaitable[Mapping[str, Any]]]


class CommandError(ValueError):
    """A refused command; the message is the reply's ``error``."""


def session_config(
    cfg: ZenohConfig,
    *,
    listen: Sequence[str] | None = None,
    config_file: str | None = None,
) -> zenoh.Config:
    """The Zenoh configuration of a daemon or client session.

    Parameters
    ----------
    cfg : ZenohConfig
        Mode, listen and connect endpoints.
    listen : sequence of str, optional
        Overrides ``cfg.listen`` (``celld run --listen``).
    config_file : str, optional
        A Zenoh JSON5 file applied first (advanced settings); mode, endpoints and
        scouting are then set from ``cfg`` over it.
    """
    return endpoint_config(cfg.mode, listen if listen is not None else cfg.listen,
                           cfg.connect, config_file=config_file)


def endpoint_config(mode: str, listen: Sequence[str], connect: Sequence[str], *,
                    config_file: str | None = None) -> zenoh.Config:
    """:func:`session_config` from its three values (what a client that reads no cell
    file uses: :func:`celld.client.client_session`)."""
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    # Never discover or announce beyond the configured endpoints (network rule).
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    # Never assemble a huge message (a 5 MB query grows the process for good). Shared
    # memory is off: a local peer's SHM buffer would bypass the receive-size cap.
    conf.insert_json5("transport/link/rx/max_message_size", str(MAX_MESSAGE_BYTES))
    conf.insert_json5("transport/shared_memory/enabled", "false")
    # Every sample gets its publisher's timestamp, the cached ones too (an advanced
    # publisher's cache keeps none otherwise): ``celld ctl watch`` without history tells
    # what was published before it started by it (celld.watch).
    conf.insert_json5("timestamping/enabled", "true")
    return conf


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """Open a session; Zenoh errors become ``OSError`` naming the endpoints."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise OSError(f"cannot open the Zenoh session: {exc}") from exc


def key_prefix(cell: str, station: str | None = None) -> str:
    return f"celld/{cell}" if station is None else f"celld/{cell}/{station}"


def _dumps(doc: Mapping[str, Any]) -> str:
    return json.dumps(doc, separators=(",", ":"), default=str)


def clip(text: str, limit: int = ECHO_CHARS) -> str:
    """``text`` cut to ``limit`` characters, with an ellipsis and the original length."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}… ({len(text)} characters)"


def parse_command(command: str, payload: bytes | None) -> dict[str, Any]:
    """Validate a command's payload; raise :class:`CommandError` naming what is wrong.

    Every refusal is bad input (never an internal error) and echoes at most
    :data:`ECHO_CHARS` characters of the payload.
    """
    text = b"" if payload is None else payload
    if len(text) > MAX_PAYLOAD_BYTES:
        raise CommandError(f"cmd/{command}: payload of {len(text)} bytes is over the "
                           f"limit of {MAX_PAYLOAD_BYTES} bytes")
    if text.strip() == b"":
        doc: Any = {}
    else:
        try:
            doc = json.loads(text.decode("utf-8"))
        except RecursionError:
            raise CommandError(f"cmd/{command}: payload is not JSON (nested too deeply)"
                               ) from None
        except ValueError as exc:  # bad UTF-8, bad JSON, a number over Python's digit limit
            raise CommandError(f"cmd/{command}: payload is not JSON ({clip(str(exc))})"
                               ) from None
    echo = clip(text.decode("utf-8", "replace"))
    if not isinstance(doc, dict):
        raise CommandError(f"cmd/{command}: expected a JSON object, got {type(doc).__name__}")
    allowed = {"part": {"part", "override"}, "fault": {"fault"},
               "ack": {"id", "all"}}.get(command, set())
    unknown = sorted(set(doc) - allowed)
    if unknown:
        raise CommandError(
            f"cmd/{command}: unknown key {clip(repr(unknown[0]))}"
            + (f" (expected {sorted(allowed)})" if allowed else " (expected no arguments)")
        )
    if command in ("part", "fault"):
        value = doc.get(command)
        if not isinstance(value, str) or not value:
            raise CommandError(f'cmd/{command}: expected {{"{command}": NAME}}, got {echo}')
        if len(value) > MAX_NAME_CHARS:
            raise CommandError(f"cmd/{command}: a name is at most {MAX_NAME_CHARS} "
                               f"characters, got {clip(repr(value))}")
    if command == "ack":
        ident, every = doc.get("id"), doc.get("all")
        if len(doc) != 1 or not (every is True or (
                isinstance(ident, int) and not isinstance(ident, bool) and ident >= 1)):
            raise CommandError('cmd/ack: expected {"id": N} (an alarm id, an integer >= 1) '
                               f'or {{"all": true}}, got {echo}')
    if "override" in doc and not isinstance(doc["override"], bool):
        raise CommandError(f"cmd/{command}: 'override' must be true or false, got "
                           f"{clip(repr(doc['override']))}")
    return doc


#: A queryable's answer: ``(payload) -> reply fields``; raises CommandError to refuse.
Answer = Callable[[bytes | None], Awaitable[Mapping[str, Any]]]


class _Queryables:
    """Queryables whose queries are answered on the event loop.

    ``exact=True`` (commands): only a query on the queryable's own key runs ``answer``;
    any other query that reaches it (a wildcard) is refused and runs nothing.
    """

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop) -> None:
        self._session = session
        self._loop = loop
        self._decls: list[Any] = []
        self._tasks: set[asyncio.Task[None]] = set()

    def declare(self, key: str, answer: Answer, *, exact: bool) -> None:
        loop = self._loop

        def on_query(query: zenoh.Query) -> None:  # a Zenoh thread
            asked = str(query.key_expr)
            size = len(query.payload) if query.payload is not None else 0
            refusal = None
            if exact and asked != key:
                refusal = (f"{key} runs only for a query on its exact key, not "
                           f"{clip(asked)!r}; nothing was done")
            elif size > MAX_PAYLOAD_BYTES:  # refused unread: never copy a huge payload
                refusal = (f"{key}: payload of {size} bytes is over the limit of "
                           f"{MAX_PAYLOAD_BYTES} bytes")
            payload = (query.payload.to_bytes() if query.payload is not None
                       and refusal is None else None)
            try:
                loop.call_soon_threadsafe(self._spawn, query, key, payload, answer, refusal)
            except RuntimeError:  # loop closed: the daemon is exiting
                query.drop()  # type: ignore[no-untyped-call]  # zenoh stub lacks types

        self._decls.append(self._session.declare_queryable(key, on_query))

    def _spawn(self, query: zenoh.Query, key: str, payload: bytes | None, answer: Answer,
               refusal: str | None) -> None:
        task = self._loop.create_task(self._answer(query, key, payload, answer, refusal))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _answer(self, query: zenoh.Query, key: str, payload: bytes | None,
                      answer: Answer, refusal: str | None) -> None:
        asked = clip(str(query.key_expr))
        try:
            if refusal is not None:
                raise CommandError(refusal)
            fields = await answer(payload)
            reply: Mapping[str, Any] = {"ok": True, **fields}
        except CommandError as exc:
            error = clip(str(exc), 4 * ECHO_CHARS)  # a backstop: handlers echo input too
            reply = {"ok": False, "error": error}
            log.info("command refused", key=key, query=asked, error=error)
        except Exception as exc:  # a bug must answer, not hang the caller or kill the loop
            log.exception("command failed", key=key, query=asked)
            reply = {"ok": False,
                     "error": f"internal error: {type(exc).__name__}: {clip(str(exc))}"}
        try:
            query.reply(key, _dumps(reply))
        except zenoh.ZError as exc:
            log.warning("reply failed", key=key, error=str(exc))
        finally:
            query.drop()  # type: ignore[no-untyped-call]  # zenoh stub lacks types

    def close(self) -> None:
        undeclare_all(self._decls)
        self._decls.clear()
        for t in self._tasks:
            t.cancel()


class StationBus:
    """One station's keys: liveliness token, status and command queryables, publishers.

    Parameters
    ----------
    session : zenoh.Session
    cell, station : str
    status : callable () -> mapping
        The status document (without ``ok``).
    handler : Handler
        Runs a command on the loop; raises :class:`CommandError` to refuse it.
    simulated : bool
        Also declare ``sim/fault`` (handled by ``handler`` as command ``fault``).
    alarms : callable () -> mapping, optional
        The ``alarms`` document (without ``ok``); declares the ``alarms`` queryable.
    pub_seq : callable (topic) -> int, optional
        Hands out each publication's ``pub_seq`` (the daemon: the station's
        :meth:`~celld.station.persistence.CounterStore.next_pub_seq`, persisted);
        default 1, 2, 3 ... per topic in memory.
    """

    def __init__(
        self,
        session: zenoh.Session,
        cell: str,
        station: str,
        *,
        status: Callable[[], Mapping[str, Any]],
        handler: Handler,
        simulated: bool = False,
        alarms: Callable[[], Mapping[str, Any]] | None = None,
        pub_seq: Callable[[str], int] | None = None,
        loop: asyncio.AbstractEventLoop | None = None,
    ) -> None:
        self.prefix = key_prefix(cell, station)
        self._session = session
        self._q = _Queryables(session, loop or asyncio.get_running_loop())
        self._status = status
        self._handler = handler

        async def answer_status(payload: bytes | None) -> Mapping[str, Any]:
            return self._status()

        self._q.declare(f"{self.prefix}/status", answer_status, exact=False)
        for cmd in COMMANDS:
            self._q.declare(f"{self.prefix}/cmd/{cmd}", self._command_answer(cmd), exact=True)
        if simulated:
            self._q.declare(f"{self.prefix}/sim/fault", self._command_answer("fault"),
                            exact=True)
        if alarms is not None:
            async def answer_alarms(payload: bytes | None) -> Mapping[str, Any]:
                return alarms()

            self._q.declare(f"{self.prefix}/alarms", answer_alarms, exact=False)
        self._pub_seq = pub_seq if pub_seq is not None else _counting()
        self._pub = {name: advanced_publisher(session, f"{self.prefix}/{name}",
                                              CACHE_SAMPLES[name])
                     for name in TOPICS}
        self._token = session.liveliness().declare_token(f"{self.prefix}/alive")

    def _command_answer(self, cmd: str) -> Answer:
        async def answer(payload: bytes | None) -> Mapping[str, Any]:
            args = parse_command(cmd, payload)
            return await self._handler(cmd, args)

        return answer

    def publish(self, topic: str, doc: Mapping[str, Any]) -> None:
        """Publish ``doc`` with its ``pub_seq`` on one of :data:`TOPICS` (never raises:
        telemetry; a failed put leaves its ``pub_seq`` unused, a gap)."""
        try:
            self._pub[topic].put(_dumps({**doc, "pub_seq": self._pub_seq(topic)}))
        except zenoh.ZError as exc:
            log.warning("publish failed", topic=topic, error=str(exc))

    def close(self) -> None:
        """Undeclare everything; the liveliness token goes first."""
        undeclare_all((self._token,))
        self._q.close()
        undeclare_all(self._pub.values())


class Declared(Protocol):
    """A Zenoh declaration: subscriber, queryable, publisher, liveliness token, listener."""

    def undeclare(self) -> Any: ...


def undeclare_all(decls: Iterable[Declared]) -> None:
    """Undeclare each of ``decls``, in order; one the session has already dropped (a
    closed session raises ``zenoh.ZError``) is skipped, so closing never raises."""
    for d in decls:
        with contextlib.suppress(zenoh.ZError):
            d.undeclare()


def advanced_publisher(session: zenoh.Session, key: str,
                       cache_samples: int) -> zenoh.ext.AdvancedPublisher:
    """A ``zenoh.ext`` advanced publisher on ``key``: a cache of its last
    ``cache_samples`` samples, sample-miss detection with a heartbeat every
    :data:`HEARTBEAT_S`, publisher detection (a liveliness token)."""
    return zenoh.ext.declare_advanced_publisher(
        session, key,
        cache=zenoh.ext.CacheConfig(cache_samples),
        sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=HEARTBEAT_S,
                                                            sporadic_heartbeat=None),
        publisher_detection=True,
    )


def _counting() -> Callable[[str], int]:
    """1, 2, 3 ... per topic, in memory (a :class:`StationBus` without a store)."""
    last: dict[str, int] = {}

    def next_seq(topic: str) -> int:
        last[topic] = last.get(topic, 0) + 1
        return last[topic]

    return next_seq


class CellBus:
    """The daemon's session and its cell-level keys (``cmd/reload``)."""

    def __init__(self, session: zenoh.Session, cell: str, *,
                 reload: Callable[[], Awaitable[Mapping[str, Any]]] | None = None) -> None:
        self.session = session
        self.cell = cell
        self._loop = asyncio.get_running_loop()
        self._q = _Queryables(session, self._loop)
        self.stations: dict[str, StationBus] = {}
        if reload is not None:
            async def answer(payload: bytes | None) -> Mapping[str, Any]:
                parse_command("reload", payload)
                return await reload()

            self._q.declare(f"{key_prefix(cell)}/cmd/reload", answer, exact=True)

    def station(self, name: str, **kwargs: Any) -> StationBus:
        bus = StationBus(self.session, self.cell, name, loop=self._loop, **kwargs)
        self.stations[name] = bus
        return bus

    def close(self) -> None:
        for b in self.stations.values():
            b.close()
        self._q.close()
        with contextlib.suppress(zenoh.ZError):
            self.session.close()  # type: ignore[no-untyped-call]  # zenoh stub lacks types
