"""Zenoh: the daemon's control and telemetry interface (key expressions and payloads).

Key expressions (``<cell>`` and ``<station>`` are the names from the config files);
every payload is UTF-8 JSON:

===========================================  ===========  ======================================
key expression                               kind         payload
===========================================  ===========  ======================================
``celld/<cell>/<station>/alive``             liveliness   (token; present while the station runs)
``celld/<cell>/<station>/status``            queryable    ``{"ok": true, "station", "state",
                                                          "phase", "part", "pending_part",
                                                          "parts", "mixed", "counters", ...}``
``celld/<cell>/<station>/cmd/part``          queryable    query ``{"part": NAME}``
``celld/<cell>/<station>/cmd/start``         queryable    query empty or ``{}``
``celld/<cell>/<station>/cmd/stop``          queryable    query empty or ``{}``
``celld/<cell>/<station>/cmd/hold``          queryable    query empty or ``{}``
``celld/<cell>/<station>/cmd/reset``         queryable    query empty or ``{}``
``celld/<cell>/<station>/sim/fault``         queryable    simulated stations only:
                                                          ``{"fault": KIND}`` (see the README)
``celld/<cell>/cmd/reload``                  queryable    re-read the part libraries, replan
``celld/<cell>/<station>/state``             publication each transition: ``{"station",
                                                          "state", "phase", "previous",
                                                          "event", "part", "seq", "t_s"}``
``celld/<cell>/<station>/event``             publication each finished part: ``{"seq", "part",
                                                          "result", "actions", "cycle_s",
                                                          "final_edge", ...}``
``celld/<cell>/<station>/sensor``            publication each reading: ``{"seq", "mask",
                                                          "reading", "beams", "t_s"}``
===========================================  ===========  ======================================

Every query is answered with exactly one reply, ``{"ok": true, ...}`` or
``{"ok": false, "error": "..."}``; malformed payloads, unknown part types and commands
that the station's state does not allow are refused and change nothing.

Threading (STYLE.md example 5): Zenoh calls the query callbacks on its own threads.
The callback only hands the query to the event loop with
``loop.call_soon_threadsafe``; parsing, the command and the reply run on the loop, so
the station state is only ever touched from one thread.

Network rules: every session gets explicit listen endpoints (default
``tcp/127.0.0.1:7447``) and multicast and gossip scouting turned off, whatever the
optional JSON5 file says.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Awaitable, Callable, Mapping, Sequence
from typing import Any

import structlog
import zenoh

from celld.config import ZenohConfig

__all__ = [
    "COMMANDS",
    "CellBus",
    "CommandError",
    "StationBus",
    "key_prefix",
    "open_session",
    "parse_command",
    "session_config",
]

log = structlog.get_logger("celld.bus")

#: Commands a station answers under ``cmd/``.
COMMANDS = ("part", "start", "stop", "hold", "reset")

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
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen if listen is not None
                                                          else cfg.listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    # Never discover or announce beyond the configured endpoints (network rule).
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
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


def parse_command(command: str, payload: bytes | None) -> dict[str, Any]:
    """Validate a command's payload; raise :class:`CommandError` naming what is wrong."""
    text = b"" if payload is None else payload
    if text.strip() == b"":
        doc: Any = {}
    else:
        try:
            doc = json.loads(text.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise CommandError(f"cmd/{command}: payload is not JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise CommandError(f"cmd/{command}: expected a JSON object, got {type(doc).__name__}")
    allowed = {"part": {"part"}, "fault": {"fault"}}.get(command, set())
    unknown = sorted(set(doc) - allowed)
    if unknown:
        raise CommandError(
            f"cmd/{command}: unknown key {unknown[0]!r}"
            + (f" (expected {sorted(allowed)})" if allowed else " (expected no arguments)")
        )
    if command in ("part", "fault"):
        value = doc.get(command)
        if not isinstance(value, str) or not value:
            raise CommandError(f'cmd/{command}: expected {{"{command}": NAME}}, got {doc!r}')
    return doc


class _Queryables:
    """Queryables whose queries are answered on the event loop."""

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop) -> None:
        self._session = session
        self._loop = loop
        self._decls: list[Any] = []
        self._tasks: set[asyncio.Task[None]] = set()

    def declare(self, key: str, answer: Callable[[bytes | None], Awaitable[Mapping[str, Any]]]
                ) -> None:
        loop = self._loop

        def on_query(query: zenoh.Query) -> None:  # a Zenoh thread
            payload = query.payload.to_bytes() if query.payload is not None else None
            try:
                loop.call_soon_threadsafe(self._spawn, query, payload, answer)
            except RuntimeError:  # loop closed: the daemon is exiting
                query.drop()  # type: ignore[no-untyped-call]  # zenoh stub lacks types

        self._decls.append(self._session.declare_queryable(key, on_query))

    def _spawn(self, query: zenoh.Query, payload: bytes | None,
               answer: Callable[[bytes | None], Awaitable[Mapping[str, Any]]]) -> None:
        task = self._loop.create_task(self._answer(query, payload, answer))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _answer(self, query: zenoh.Query, payload: bytes | None,
                      answer: Callable[[bytes | None], Awaitable[Mapping[str, Any]]]) -> None:
        key = str(query.key_expr)
        try:
            fields = await answer(payload)
            reply: Mapping[str, Any] = {"ok": True, **fields}
        except CommandError as exc:
            reply = {"ok": False, "error": str(exc)}
            log.info("command refused", key=key, error=str(exc))
        except Exception as exc:  # a bug must answer, not hang the caller or kill the loop
            log.exception("command failed", key=key)
            reply = {"ok": False, "error": f"internal error: {type(exc).__name__}: {exc}"}
        try:
            query.reply(query.key_expr, _dumps(reply))
        except zenoh.ZError as exc:
            log.warning("reply failed", key=key, error=str(exc))
        finally:
            query.drop()  # type: ignore[no-untyped-call]  # zenoh stub lacks types

    def close(self) -> None:
        for d in self._decls:
            with contextlib.suppress(zenoh.ZError):
                d.undeclare()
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
        loop: asyncio.AbstractEventLoop | None = None,
    ) -> None:
        self.prefix = key_prefix(cell, station)
        self._session = session
        self._q = _Queryables(session, loop or asyncio.get_running_loop())
        self._status = status
        self._handler = handler

        async def answer_status(payload: bytes | None) -> Mapping[str, Any]:
            return self._status()

        self._q.declare(f"{self.prefix}/status", answer_status)
        for cmd in COMMANDS:
            self._q.declare(f"{self.prefix}/cmd/{cmd}", self._command_answer(cmd))
        if simulated:
            self._q.declare(f"{self.prefix}/sim/fault", self._command_answer("fault"))
        self._pub = {
            name: session.declare_publisher(f"{self.prefix}/{name}")
            for name in ("state", "event", "sensor")
        }
        self._token = session.liveliness().declare_token(f"{self.prefix}/alive")

    def _command_answer(self, cmd: str) -> Callable[[bytes | None], Awaitable[Mapping[str, Any]]]:
        async def answer(payload: bytes | None) -> Mapping[str, Any]:
            args = parse_command(cmd, payload)
            return await self._handler(cmd, args)

        return answer

    def publish(self, topic: str, doc: Mapping[str, Any]) -> None:
        """Publish on ``state``, ``event`` or ``sensor`` (never raises: telemetry)."""
        try:
            self._pub[topic].put(_dumps(doc))
        except zenoh.ZError as exc:
            log.warning("publish failed", topic=topic, error=str(exc))

    def close(self) -> None:
        """Undeclare everything; the liveliness token goes first."""
        with contextlib.suppress(zenoh.ZError):
            self._token.undeclare()  # type: ignore[no-untyped-call]  # zenoh stub
        self._q.close()
        for p in self._pub.values():
            with contextlib.suppress(zenoh.ZError):
                p.undeclare()  # type: ignore[no-untyped-call]  # zenoh stub lacks types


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

            self._q.declare(f"{key_prefix(cell)}/cmd/reload", answer)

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
