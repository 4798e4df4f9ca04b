"""The Zenoh layer: keys, payloads, replies, liveliness, scouting off, loopback only.

Each test opens its own sessions on a free 127.0.0.1 port, multicast and gossip off.
"""

from __future__ import annotations

import asyncio
import json
import socket
from collections.abc import AsyncIterator, Mapping
from typing import Any

import pytest
import zenoh

from celld.bus import CellBus, CommandError, parse_command, session_config, undeclare_all
from celld.config import ZenohConfig


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
async def sessions(endpoint: str) -> AsyncIterator[tuple[zenoh.Session, zenoh.Session]]:
    daemon = zenoh.open(session_config(ZenohConfig(mode="router", listen=(endpoint,))))
    client = zenoh.open(session_config(ZenohConfig(mode="client", listen=(),
                                                   connect=(endpoint,))))
    try:
        yield daemon, client
    finally:
        client.close()
        daemon.close()


async def query(session: zenoh.Session, key: str, payload: str | bytes | None = None
                ) -> list[dict[str, Any]]:
    def get() -> list[dict[str, Any]]:
        kw: dict[str, Any] = {"timeout": 3.0}
        if payload is not None:
            kw["payload"] = payload
        out = []
        for r in session.get(key, **kw):
            assert r.ok is not None, r.err
            out.append(json.loads(r.ok.payload.to_bytes()))
        return out

    return await asyncio.to_thread(get)


def test_session_config_is_loopback_without_scouting() -> None:
    """The session config has explicit endpoints and both scouting kinds off."""
    conf = session_config(ZenohConfig(), listen=["tcp/127.0.0.1:9999"])
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:9999"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False
    assert json.loads(conf.get_json("mode")) == "peer"


def test_shipped_json5_cannot_turn_scouting_on(tmp_path) -> None:
    """A JSON5 file that enables scouting is overridden: scouting stays off."""
    f = tmp_path / "z.json5"
    f.write_text('{ scouting: { multicast: { enabled: true }, gossip: { enabled: true } } }')
    conf = session_config(ZenohConfig(), config_file=str(f))
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False


@pytest.mark.parametrize(
    ("cmd", "payload", "words"),
    [
        ("part", b"", "expected {\"part\": NAME}"),
        ("part", b"{\"part\": 3}", "expected {\"part\": NAME}"),
        ("part", b"{\"part\": \"a\", \"x\": 1}", "unknown key 'x'"),
        ("part", b"not json", "not JSON"),
        ("part", b"\xff\xfe", "not JSON"),
        ("start", b"[1]", "expected a JSON object"),
        ("start", b"{\"now\": true}", "expected no arguments"),
    ],
)
def test_parse_command_refuses_malformed(cmd: str, payload: bytes, words: str) -> None:
    """Malformed payloads are refused with an error naming the problem."""
    with pytest.raises(CommandError, match=None) as info:
        parse_command(cmd, payload)
    assert words in str(info.value)


@pytest.mark.parametrize(
    ("payload", "words"),
    [
        (b"", 'expected {"id": N}'),
        (b"{}", 'expected {"id": N}'),
        (b'{"id": 0}', 'expected {"id": N}'),
        (b'{"id": -3}', 'expected {"id": N}'),
        (b'{"id": true}', 'expected {"id": N}'),
        (b'{"id": 2.0}', 'expected {"id": N}'),
        (b'{"id": "2"}', 'expected {"id": N}'),
        (b'{"all": false}', 'or {"all": true}'),
        (b'{"all": 1}', 'or {"all": true}'),
        (b'{"id": 1, "all": true}', 'expected {"id": N}'),
        (b'{"id": 1, "every": true}', "unknown key 'every' (expected ['all', 'id'])"),
        (b"[1]", "expected a JSON object"),
    ],
)
def test_parse_command_refuses_malformed_acks(payload: bytes, words: str) -> None:
    """cmd/ack takes exactly {"id": N} (N >= 1, not a bool) or {"all": true}."""
    with pytest.raises(CommandError) as info:
        parse_command("ack", payload)
    assert words in str(info.value) and str(info.value).startswith("cmd/ack: ")


def test_parse_command_accepts() -> None:
    """Empty and {} payloads are fine for plain commands; part needs a name."""
    assert parse_command("start", None) == {}
    assert parse_command("stop", b"{}") == {}
    assert parse_command("part", b'{"part": "bracket"}') == {"part": "bracket"}
    assert parse_command("ack", b'{"id": 3}') == {"id": 3}
    assert parse_command("ack", b'{"all": true}') == {"all": True}


async def test_alarms_queryable_answers_wildcards_and_ack_is_a_command(
        sessions: tuple[zenoh.Session, zenoh.Session]) -> None:
    """alarms is read-only: it answers its key and wildcards (celld/c1/*/alarms);
    cmd/ack runs the handler with the parsed payload on its exact key only; the alarm
    publication is a topic of the station."""
    daemon, client = sessions
    calls: list[tuple[str, dict[str, Any]]] = []

    async def handler(cmd: str, args: Mapping[str, Any]) -> Mapping[str, Any]:
        calls.append((cmd, dict(args)))
        return {"acknowledged": [args.get("id")]}

    doc = {"station": "s1", "active": [], "history": []}
    cell = CellBus(daemon, "c1")
    bus = cell.station("s1", status=lambda: {}, handler=handler, alarms=lambda: doc)
    got: list[tuple[str, dict[str, Any]]] = []
    sub = client.declare_subscriber("celld/c1/s1/alarm", lambda sample: got.append(
        (str(sample.key_expr), json.loads(sample.payload.to_bytes()))))
    try:
        await asyncio.sleep(0.3)
        assert await query(client, "celld/c1/s1/alarms") == [{"ok": True, **doc}]
        assert await replies_by_key(client, "celld/c1/*/alarms") == [
            ("celld/c1/s1/alarms", {"ok": True, **doc})]
        assert await query(client, "celld/c1/s1/cmd/ack", '{"id": 4}') == [
            {"ok": True, "acknowledged": [4]}]
        wild = await query(client, "celld/c1/s1/cmd/a$*", '{"id": 5}')
        assert wild[0]["ok"] is False and "exact key" in wild[0]["error"]
        bad = await query(client, "celld/c1/s1/cmd/ack", '{"id": "4"}')
        assert bad[0]["ok"] is False and "cmd/ack" in bad[0]["error"]
        assert calls == [("ack", {"id": 4})]
        bus.publish("alarm", {"id": 1, "kind": "recovery"})
        for _ in range(100):
            if got:
                break
            await asyncio.sleep(0.03)
        assert got == [("celld/c1/s1/alarm", {"id": 1, "kind": "recovery", "pub_seq": 1})]
    finally:
        sub.undeclare()
        cell.close()


async def test_station_keys_end_to_end(sessions: tuple[zenoh.Session, zenoh.Session]) -> None:
    """Status and commands reply {"ok": ...}; publications and liveliness are visible."""
    daemon, client = sessions
    calls: list[tuple[str, dict[str, Any]]] = []

    async def handler(cmd: str, args: Mapping[str, Any]) -> Mapping[str, Any]:
        calls.append((cmd, dict(args)))
        if cmd == "part" and args["part"] != "bracket":
            raise CommandError(f"unknown part type {args['part']!r}")
        if cmd == "fault":
            return {"injected": args["fault"]}
        return {"state": "Execute"}

    cell = CellBus(daemon, "c1", reload=None)
    bus = cell.station("s1", status=lambda: {"station": "s1", "state": "Idle"},
                       handler=handler, simulated=True)
    received: list[tuple[str, dict[str, Any]]] = []
    loop = asyncio.get_running_loop()
    got = asyncio.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        received.append((str(sample.key_expr), json.loads(sample.payload.to_bytes())))
        loop.call_soon_threadsafe(got.set)

    sub = client.declare_subscriber("celld/c1/s1/*", on_sample)
    try:
        await asyncio.sleep(0.3)
        assert await query(client, "celld/c1/s1/status") == [
            {"ok": True, "station": "s1", "state": "Idle"}
        ]
        assert await query(client, "celld/c1/s1/cmd/start") == [{"ok": True, "state": "Execute"}]
        ok = await query(client, "celld/c1/s1/cmd/part", '{"part": "bracket"}')
        assert ok == [{"ok": True, "state": "Execute"}]
        bad = await query(client, "celld/c1/s1/cmd/part", '{"part": "widget"}')
        assert bad == [{"ok": False, "error": "unknown part type 'widget'"}]
        bad = await query(client, "celld/c1/s1/cmd/hold", "{oops")
        assert bad[0]["ok"] is False and "not JSON" in bad[0]["error"]
        assert await query(client, "celld/c1/s1/sim/fault", '{"fault": "emcy"}') == [
            {"ok": True, "injected": "emcy"}
        ]
        assert calls == [("start", {}), ("part", {"part": "bracket"}),
                         ("part", {"part": "widget"}), ("fault", {"fault": "emcy"})]

        tokens = await asyncio.to_thread(
            lambda: [str(r.ok.key_expr) for r in client.liveliness().get("celld/c1/**",
                                                                          timeout=2.0)])
        assert tokens == ["celld/c1/s1/alive"]

        # Without a store, pub_seq counts 1, 2, 3 ... per topic in memory.
        bus.publish("event", {"seq": 1, "result": "oriented"})
        bus.publish("sensor", {"seq": 2, "reading": 13})
        bus.publish("event", {"seq": 2, "result": "rejected"})
        async with asyncio.timeout(3.0):
            while len(received) < 3:
                await got.wait()
                got.clear()
        assert received == [
            ("celld/c1/s1/event", {"seq": 1, "result": "oriented", "pub_seq": 1}),
            ("celld/c1/s1/sensor", {"seq": 2, "reading": 13, "pub_seq": 1}),
            ("celld/c1/s1/event", {"seq": 2, "result": "rejected", "pub_seq": 2}),
        ]
    finally:
        sub.undeclare()
        bus.close()

    tokens = await asyncio.to_thread(
        lambda: [str(r.ok.key_expr) for r in client.liveliness().get("celld/c1/**", timeout=1.0)])
    assert tokens == []


async def test_handler_bug_still_replies(sessions: tuple[zenoh.Session, zenoh.Session]) -> None:
    """An exception in a handler becomes an {"ok": false} reply, not a hung query."""
    daemon, client = sessions

    async def handler(cmd: str, args: Mapping[str, Any]) -> Mapping[str, Any]:
        raise RuntimeError("boom")

    cell = CellBus(daemon, "c1")
    bus = cell.station("s1", status=lambda: {}, handler=handler)
    try:
        await asyncio.sleep(0.2)
        reply = await query(client, "celld/c1/s1/cmd/stop")
        assert reply[0]["ok"] is False and "boom" in reply[0]["error"]
    finally:
        bus.close()


async def test_cell_reload_key(sessions: tuple[zenoh.Session, zenoh.Session]) -> None:
    """celld/<cell>/cmd/reload runs the reload callback and replies with its result."""
    daemon, client = sessions
    runs = []

    async def reload() -> Mapping[str, Any]:
        runs.append(1)
        return {"replanned": 2}

    cell = CellBus(daemon, "c1", reload=reload)
    try:
        await asyncio.sleep(0.2)
        assert await query(client, "celld/c1/cmd/reload") == [{"ok": True, "replanned": 2}]
        assert runs == [1]
    finally:
        cell._q.close()


async def replies_by_key(session: zenoh.Session, key: str, payload: str | bytes | None = None,
                         timeout: float = 3.0) -> list[tuple[str, dict[str, Any]]]:
    """Every reply to one query as (reply key, JSON document), sorted by key."""
    def get() -> list[tuple[str, dict[str, Any]]]:
        kw: dict[str, Any] = {"timeout": timeout}
        if payload is not None:
            kw["payload"] = payload
        out = []
        for r in session.get(key, **kw):
            assert r.ok is not None, r.err
            out.append((str(r.ok.key_expr), json.loads(r.ok.payload.to_bytes())))
        return sorted(out, key=lambda kv: kv[0])

    return await asyncio.to_thread(get)


@pytest.mark.parametrize("wildcard", [
    "celld/c1/**", "celld/c1/s1/cmd/*", "celld/c1/s1/cmd/st$*", "celld/*/s1/cmd/stop",
    "celld/**/stop", "**", "celld/c1/*/reload", "celld/c1/s1/sim/*",
])
async def test_wildcard_queries_run_no_command(
        sessions: tuple[zenoh.Session, zenoh.Session], wildcard: str) -> None:
    """A wildcard query runs no command (each command key refuses it); status still answers."""
    daemon, client = sessions
    calls: list[str] = []

    async def handler(cmd: str, args: Mapping[str, Any]) -> Mapping[str, Any]:
        calls.append(cmd)
        return {"state": "Stopped"}

    async def reload() -> Mapping[str, Any]:
        calls.append("reload")
        return {}

    cell = CellBus(daemon, "c1", reload=reload)
    cell.station("s1", status=lambda: {"station": "s1", "state": "Execute"},
                 handler=handler, simulated=True)
    try:
        await asyncio.sleep(0.3)
        replies = await replies_by_key(client, wildcard, payload=b'{"part": "bracket"}'
                                       if wildcard.endswith("*") else None)
        assert calls == []
        assert replies, "the query reached no queryable"
        for key, doc in replies:
            if key.endswith("/status"):
                assert doc == {"ok": True, "station": "s1", "state": "Execute"}
            else:
                assert doc["ok"] is False
                assert "exact key" in doc["error"] and key in doc["error"]
        status = [k for k, _ in replies if k.endswith("/status")]
        assert status == (["celld/c1/s1/status"] if wildcard in ("celld/c1/**", "**") else [])
        # The exact key still runs its command, once.
        assert await query(client, "celld/c1/s1/cmd/stop") == [{"ok": True, "state": "Stopped"}]
        assert calls == ["stop"]
    finally:
        cell.close()


@pytest.mark.parametrize(
    ("payload", "words"),
    [
        (b'{"part": ' + b"[" * 100_000 + b"]" * 100_000 + b"}", "payload"),
        (b'{"part": ' + b"[" * 500 + b"]" * 500 + b"}", 'expected {"part": NAME}'),
        (b'{"part": ' + b"7" * 5000 + b"}", "payload is not JSON"),
        (b'{"part": 1' + b"0" * 400 + b".5}", 'expected {"part": NAME}'),
        (b'{"part": "' + b"x" * 10_000 + b'"}', "at most"),
        (b'{"' + b"k" * 10_000 + b'": 1}', "unknown key"),
    ],
)
def test_parse_command_refuses_hostile_payloads(payload: bytes, words: str) -> None:
    """Deep nesting, huge numbers and huge names are bad input, echoed at most ~200 chars."""
    with pytest.raises(CommandError) as info:
        parse_command("part", payload)
    text = str(info.value)
    assert words in text
    assert len(text) < 600, text[:300]


def test_clip_names_the_original_length() -> None:
    """Long echoes end with an ellipsis and the original length."""
    from celld.bus import clip

    assert clip("short") == "short"
    long = clip("x" * 10_000)
    assert long.startswith("x" * 200) and long.endswith("… (10000 characters)")


def test_session_config_caps_message_size() -> None:
    """Every celld session drops messages over MAX_MESSAGE_BYTES, whatever the JSON5 says."""
    from celld.bus import MAX_MESSAGE_BYTES, MAX_PAYLOAD_BYTES

    conf = session_config(ZenohConfig())
    assert json.loads(conf.get_json("transport/link/rx/max_message_size")) == MAX_MESSAGE_BYTES
    assert json.loads(conf.get_json("transport/shared_memory/enabled")) is False
    assert MAX_PAYLOAD_BYTES < MAX_MESSAGE_BYTES <= 1 << 20


async def test_oversized_payloads_are_refused_before_parsing(
        sessions: tuple[zenoh.Session, zenoh.Session]) -> None:
    """A payload over MAX_PAYLOAD_BYTES is refused unread; one over the session cap is dropped."""
    from celld.bus import MAX_MESSAGE_BYTES, MAX_PAYLOAD_BYTES

    daemon, client = sessions
    calls: list[str] = []

    async def handler(cmd: str, args: Mapping[str, Any]) -> Mapping[str, Any]:
        calls.append(cmd)
        return {}

    cell = CellBus(daemon, "c1")
    cell.station("s1", status=lambda: {"station": "s1"}, handler=handler)
    try:
        await asyncio.sleep(0.3)
        big = b'{"part": "' + b"x" * (MAX_PAYLOAD_BYTES + 1) + b'"}'
        reply = await query(client, "celld/c1/s1/cmd/part", big)
        assert reply[0]["ok"] is False
        assert f"{len(big)} bytes" in reply[0]["error"]
        assert str(MAX_PAYLOAD_BYTES) in reply[0]["error"]
        assert len(json.dumps(reply)) < 600
        huge = b"x" * (2 * MAX_MESSAGE_BYTES)
        dropped = await asyncio.to_thread(
            lambda: [r.ok for r in client.get("celld/c1/s1/cmd/part", payload=huge,
                                              timeout=1.5)])
        assert [r for r in dropped if r is not None] == []  # no reply: Zenoh dropped it
        assert calls == []
        assert await query(client, "celld/c1/s1/status") == [{"ok": True, "station": "s1"}]
    finally:
        cell.close()


class _Gone:
    """A declaration whose session has gone: undeclaring it raises zenoh.ZError."""

    def __init__(self, done: list[str], name: str) -> None:
        self.done, self.name = done, name

    def undeclare(self) -> None:
        self.done.append(self.name)
        raise zenoh.ZError(f"{self.name}: session closed")


class _Live(_Gone):
    def undeclare(self) -> None:
        self.done.append(self.name)


def test_undeclare_all_goes_on_past_a_dropped_declaration() -> None:
    """Closing undeclares every declaration in order; one the closed session already
    dropped (ZError) is skipped, and nothing raises."""
    done: list[str] = []
    undeclare_all([_Live(done, "a"), _Gone(done, "b"), _Live(done, "c")])
    assert done == ["a", "b", "c"]
    with pytest.raises(AttributeError):  # anything but a ZError is a bug, not hidden
        undeclare_all([object()])  # type: ignore[list-item]  # not a declaration
