"""``celld ctl``: talk to a running daemon over Zenoh.

Examples::

    celld ctl list                               # stations alive in the cell
    celld ctl status                             # the only station, or -s NAME
    celld ctl part triangle -s station-1         # switch part type
    celld ctl part tab --override                # ... even below [qualify] min_success
    celld ctl start | stop | hold | reset
    celld ctl reload                             # re-read part libraries, replan
    celld ctl fault drive_fault                  # simulated stations: inject a fault
    celld ctl watch event --count 5              # print publications as JSON lines
    celld ctl watch --history -s station-1       # ... the station's cache first

Replies are printed as JSON. Exit codes: 0 ``{"ok": true}``, 1 ``{"ok": false}`` or bad
arguments, 3 no reply (daemon not running, wrong cell or station, wrong endpoint).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

__all__ = ["add_arguments", "run"]

_SIMPLE = ("status", "start", "stop", "hold", "reset")


def _common(p: argparse.ArgumentParser, *, defaults: bool) -> None:
    def d(value: Any) -> Any:
        return value if defaults else argparse.SUPPRESS

    p.add_argument("--connect", default=d("tcp/127.0.0.1:7447"), metavar="ENDPOINT",
                   help="the daemon's (or the cell router's) Zenoh endpoint "
                        "(default tcp/127.0.0.1:7447)")
    p.add_argument("--cell", default=d("demo"), help="cell name (default: demo)")
    p.add_argument("-s", "--station", default=d(None),
                   help="station name (default: the only one alive)")
    p.add_argument("--timeout", type=float, default=d(3.0), metavar="S",
                   help="seconds to wait for replies (default 3)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    _common(p, defaults=True)
    common = argparse.ArgumentParser(add_help=False)
    _common(common, defaults=False)  # the options also work after the action
    sub = p.add_subparsers(dest="action", metavar="ACTION")
    sub.required = True
    sub.add_parser("list", parents=[common],
                   help="stations alive in the cell (liveliness tokens)")
    for name in _SIMPLE:
        sub.add_parser(name, parents=[common],
                       help=f"{name} the station" if name != "status" else
                       "the station's state, part, library and counters")
    sp = sub.add_parser("part", parents=[common], help="switch the part type")
    sp.add_argument("part", help="part type name from the station's library")
    sp.add_argument("--override", action="store_true",
                    help="run it even when its qualification in the twin is below the "
                         "station's [qualify] min_success")
    sub.add_parser("reload", parents=[common],
                   help="re-read the part libraries and replan (whole cell)")
    sf = sub.add_parser("fault", parents=[common],
                        help="inject a fault into a simulated station")
    sf.add_argument("fault", help="drive_fault, heartbeat, freeze, refuse_target, "
                                  "dead_eye, dead_eye_once, curtain_garbage, "
                                  "curtain_vanish, foreign_part")
    from celld.bus import TOPICS

    sw = sub.add_parser("watch", parents=[common],
                        help="print publications as JSON lines (every station of the cell "
                             "unless -s), recovering what a reconnect missed and reporting "
                             "losses beyond the stations' caches (celld.watch)")
    sw.add_argument("topic", nargs="?", default="all", choices=("all", *TOPICS))
    sw.add_argument("--count", type=int, default=0,
                    help="stop after N publications (0: never); loss lines do not count")
    sw.add_argument("--history", action=argparse.BooleanOptionalAction, default=False,
                    help="first print what each station's publication cache holds (and a "
                         "station's cache when it appears later); default: only what is "
                         "published from now on")


def _session(endpoint: str) -> Any:
    from celld.bus import open_session, session_config
    from celld.config import ZenohConfig

    return open_session(session_config(ZenohConfig(mode="client", listen=(),
                                                   connect=(endpoint,))))


def _alive(session: Any, cell: str, timeout: float) -> list[str]:
    out = []
    for r in session.liveliness().get(f"celld/{cell}/*/alive", timeout=timeout):
        if r.ok is not None:
            out.append(str(r.ok.key_expr).split("/")[2])
    return sorted(set(out))


def _query(session: Any, key: str, payload: str | None, timeout: float) -> list[dict[str, Any]]:
    kw: dict[str, Any] = {"timeout": timeout}
    if payload is not None:
        kw["payload"] = payload
    replies = []
    for r in session.get(key, **kw):
        if r.ok is not None:
            try:
                replies.append(json.loads(r.ok.payload.to_bytes()))
            except ValueError:
                replies.append({"ok": False, "error": "reply is not JSON"})
        else:
            replies.append({"ok": False, "error": r.err.payload.to_string()})
    return replies


def run(args: argparse.Namespace) -> int:
    from celld.endpoints import endpoint_problem

    problem = endpoint_problem(args.connect, listen=False)
    if problem is not None:
        print(f"celld ctl: --connect: {problem}", file=sys.stderr)
        return 1
    try:
        session = _session(args.connect)
    except OSError as exc:
        print(f"celld ctl: {exc}", file=sys.stderr)
        return 3
    try:
        return _run(session, args)
    finally:
        session.close()


def _run(session: Any, args: argparse.Namespace) -> int:
    cell, timeout = args.cell, args.timeout
    if args.action == "list":
        names = _alive(session, cell, timeout)
        print(json.dumps({"ok": True, "cell": cell, "stations": names}))
        return 0 if names else 3
    if args.action == "reload":
        return _print(_query(session, f"celld/{cell}/cmd/reload", None, max(timeout, 30.0)))
    if args.action == "watch":
        from celld.bus import TOPICS
        from celld.watch import watch

        chosen = args.station  # one name, or a list once -s is repeatable
        stations = [] if chosen is None else [chosen] if isinstance(chosen, str) else chosen
        alive = _alive(session, cell, min(timeout, 1.0))
        missing = [s for s in stations if s not in alive]
        if not alive or missing:  # a note, not an error: a station may come up later
            what = (f"station {', '.join(missing)} of cell {cell!r} is" if missing
                    else f"no station of cell {cell!r} is")
            print(f"celld ctl watch: {what} alive at {args.connect} yet; watching",
                  file=sys.stderr, flush=True)
        return watch(session, cell, stations=stations,
                     topics=TOPICS if args.topic == "all" else (args.topic,),
                     history=args.history, count=args.count)
    station = args.station
    if station is None:
        names = _alive(session, cell, timeout)
        if len(names) != 1:
            msg = (f"no station of cell {cell!r} is alive at {args.connect}" if not names
                   else f"several stations are alive ({', '.join(names)}): choose one with -s")
            print(f"celld ctl: {msg}", file=sys.stderr)
            return 3 if not names else 1
        station = names[0]
    prefix = f"celld/{cell}/{station}"
    if args.action == "status":
        return _print(_query(session, f"{prefix}/status", None, timeout))
    if args.action == "part":
        doc = {"part": args.part, "override": True} if args.override else {"part": args.part}
        return _print(_query(session, f"{prefix}/cmd/part", json.dumps(doc), timeout))
    if args.action == "fault":
        return _print(_query(session, f"{prefix}/sim/fault",
                             json.dumps({"fault": args.fault}), timeout))
    return _print(_query(session, f"{prefix}/cmd/{args.action}", None, timeout))


def _print(replies: list[dict[str, Any]]) -> int:
    if not replies:
        print("celld ctl: no reply (is the daemon running, and are --connect, --cell and "
              "--station right?)", file=sys.stderr)
        return 3
    for r in replies:
        print(json.dumps(r))
    return 0 if all(r.get("ok") is True for r in replies) else 1
