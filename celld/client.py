"""The cell client: which stations are alive, and one query to many stations at once.

Every program that talks to a running cell (``celld ctl``, ``celld ctl top``, the cell
benchmark) goes through :class:`CellClient`; it speaks the keys of :mod:`celld.bus`
and nothing else::

    session = client_session(["tcp/127.0.0.1:7447"])
    cell = CellClient(session, "demo", timeout=3.0)
    names = cell.alive()                          # ["station-1", "station-2"]
    replies = cell.query(names, "cmd/part", {"part": "tab"})
    # {"station-1": {"ok": true, ...},
    #  "station-2": {"ok": false, "error": "no reply within 3 s", "timeout": true}}

A station that does not answer within the timeout (not running, stuck, or an unknown
name; Zenoh's own "Timeout" error reply counts as no answer) gets ``{"ok": false,
"error": "no reply within T s", "timeout": true}``; a reply
that is not JSON becomes ``{"ok": false, "error": "reply is not JSON"}`` and a Zenoh
error reply ``{"ok": false, "error": TEXT}``. The queries to all stations are sent
before any reply is read, so the whole call takes about the slowest station's time,
not the sum.

The session's threads block only the caller: nothing here needs an event loop.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import zenoh

from celld.bus import endpoint_config, key_prefix, open_session

__all__ = ["CellClient", "client_session", "station_name_problem"]

_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_")


def client_session(endpoints: Sequence[str]) -> zenoh.Session:
    """A client-mode session connected to ``endpoints``, listening nowhere, never scouting.

    Raises
    ------
    OSError
        Zenoh could not open the session (e.g. nothing answers at any endpoint).
    """
    if not endpoints:
        raise ValueError("a client session needs at least one endpoint")
    return open_session(endpoint_config("client", (), tuple(endpoints)))


def station_name_problem(name: str) -> str | None:
    """Why ``name`` cannot be a station's key chunk (a wildcard, a ``/``...), or None."""
    if not name or not set(name) <= _NAME_CHARS:
        return (f"a station name is letters, digits, '-' or '_' (a Zenoh key chunk), "
                f"got {name!r}")
    return None


def _answered(reply: zenoh.Reply) -> bool:
    """False for the error Zenoh gives a query nobody answered in time: payload
    ``Timeout``, from the querying session itself (no replier) or from a router on the
    way (measured with zenoh 1.10.2). celld's queryables never reply with a Zenoh error
    (they answer ``{"ok": false, ...}``), so the text cannot be a station's."""
    return reply.err is None or reply.err.payload.to_bytes() != b"Timeout"


def _reply_doc(reply: zenoh.Reply) -> dict[str, Any]:
    if reply.ok is not None:
        try:
            doc = json.loads(reply.ok.payload.to_bytes())
        except ValueError:
            return {"ok": False, "error": "reply is not JSON"}
        if not isinstance(doc, dict):
            return {"ok": False, "error": "reply is not a JSON object"}
        return doc
    assert reply.err is not None
    return {"ok": False, "error": reply.err.payload.to_string()}


class CellClient:
    """A cell's stations seen through one Zenoh session.

    Parameters
    ----------
    session : zenoh.Session
        Any session that reaches the cell (usually :func:`client_session`); the caller
        owns and closes it.
    cell : str
        The cell name (``[cell] name``).
    timeout : float, keyword-only
        Seconds to wait for replies unless a call says otherwise.
    """

    def __init__(self, session: zenoh.Session, cell: str, *, timeout: float = 3.0) -> None:
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        self.session = session
        self.cell = cell
        self.timeout = timeout

    def alive(self) -> list[str]:
        """Names of the stations with a liveliness token (``celld/<cell>/*/alive``), sorted."""
        names = set()
        for r in self.session.liveliness().get(f"{key_prefix(self.cell)}/*/alive",
                                               timeout=self.timeout):
            if r.ok is not None:
                names.add(str(r.ok.key_expr).split("/")[2])
        return sorted(names)

    def query(
        self,
        stations: Sequence[str],
        key: str,
        payload: Mapping[str, Any] | None = None,
        *,
        timeout: float | None = None,
    ) -> dict[str, dict[str, Any]]:
        """One reply document per station for a query on ``celld/<cell>/<station>/<key>``.

        Parameters
        ----------
        stations : sequence of str
            Station names (each a key chunk: no wildcards); duplicates are asked once.
        key : str
            Relative to the station: ``"status"``, ``"cmd/part"``, ``"alarms"`` ...
        payload : mapping, optional
            Sent as JSON; None sends no payload.
        timeout : float, optional
            Seconds (default: the client's).

        Returns
        -------
        dict
            ``{station: reply}`` in the order of ``stations``; a station without a reply
            within the timeout gets ``{"ok": false, "error": "no reply within T s",
            "timeout": true}``. Should several queryables answer for one station (two
            daemons claiming it), the first reply is kept.

        Raises
        ------
        ValueError
            A station name that is not a key chunk (it would address other stations).
        """
        for name in stations:
            problem = station_name_problem(name)
            if problem is not None:
                raise ValueError(problem)
        wait = self.timeout if timeout is None else timeout
        body = None if payload is None else json.dumps(dict(payload))
        # Every query is on the wire before the first reply is read: concurrent.
        pending = {name: self._get(f"{key_prefix(self.cell, name)}/{key}", body, wait)
                   for name in dict.fromkeys(stations)}
        out: dict[str, dict[str, Any]] = {}
        for name, replies in pending.items():
            docs = [_reply_doc(r) for r in replies if _answered(r)]
            out[name] = docs[0] if docs else {"ok": False, "timeout": True,
                                              "error": f"no reply within {wait:g} s"}
        return out

    def cell_query(self, key: str, payload: Mapping[str, Any] | None = None, *,
                   timeout: float | None = None) -> list[dict[str, Any]]:
        """Every reply to a query on ``celld/<cell>/<key>`` (e.g. ``cmd/reload``: one per
        daemon); an empty list when nothing answered within the timeout."""
        wait = self.timeout if timeout is None else timeout
        body = None if payload is None else json.dumps(dict(payload))
        return [_reply_doc(r) for r in self._get(f"{key_prefix(self.cell)}/{key}", body, wait)
                if _answered(r)]

    def _get(self, key: str, body: str | None, timeout: float) -> Any:
        kw: dict[str, Any] = {"timeout": timeout}
        if body is not None:
            kw["payload"] = body
        return self.session.get(key, **kw)
