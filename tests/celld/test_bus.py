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

from celld.bus import CellBus, CommandError, parse_command, session_config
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


def test_parse_command_accepts() -> None:
    """Empty and {} payloads are fine for plain commands; part needs a name."""
    assert parse_command("start", None) == {}
    assert parse_command("stop", b"{}") == {}
    assert parse_command("part", b'{"part": "bracket"}') == {"part": "bracket"}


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

        bus.publish("event", {"seq": 1, "result": "oriented"})
        await asyncio.wait_for(got.wait(), 3.0)
        assert received == [("celld/c1/s1/event", {"seq": 1, "result": "oriented"})]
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
