"""``celld ctl``: talk to a running cell over Zenoh (a daemon, or the cell's router).

Examples::

    celld ctl list                               # stations alive in the cell
    celld ctl status                             # the only station, or -s NAME
    celld ctl status -s station-1 -s station-2   # several stations (-s repeatable)
    celld ctl --all hold                         # every station alive in the cell
    celld ctl part triangle -s station-1         # switch part type
    celld ctl part tab --override                # ... even below [qualify] min_success
    celld ctl start | stop | hold | reset
    celld ctl reload                             # re-read part libraries, replan
    celld ctl fault drive_fault                  # simulated stations: inject a fault
    celld ctl watch event --count 5              # print publications as JSON lines
    celld ctl alarms                             # active alarms and the history
    celld ctl ack 7 | celld ctl ack all          # acknowledge alarm 7, or every active one
    celld ctl top                                # live view of the cell (celld.top)
    celld ctl watch --history -s station-1       # ... the station's cache first

Replies are printed as JSON, one line per station addressed, each with ``"station"``;
the queries to all the stations run at once (:class:`celld.client.CellClient`). A
station that does not answer within ``--timeout`` gets the line ``{"station": NAME,
"ok": false, "error": "no reply within T s", "timeout": true}`` and a line on stderr.
``status``, ``part``, ``start``, ``stop``, ``hold``, ``reset`` and ``fault`` take ``-s``
(repeatable) or ``--all``; without either, the only station alive. ``reload`` is
cell-wide (one reply per daemon); ``watch`` follows every station of the cell, or the
``-s`` ones (:mod:`celld.watch`).

Exit codes: 0 every reply ``{"ok": true}``; 1 any ``{"ok": false}`` (refused) or bad
arguments; 3 any station did not answer (daemon not running, wrong cell or station,
wrong endpoint), which wins over 1.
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
    # -s given before and after the action lands in two lists (argparse's subparser
    # would replace the first one), joined by _stations().
    p.add_argument("-s", "--station", action="append", metavar="NAME",
                   dest="station" if defaults else "station_after", default=d(None),
                   help="station name, repeatable (default: the only one alive)")
    p.add_argument("--all", action="store_true", default=d(False),
                   help="every station alive in the cell")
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
    # alarms (celld.station.alarms): "ack all" is a word, not "--all", which addresses
    # every station alive
    sub.add_parser("alarms", parents=[common], help="the station's active alarms and history")
    sa = sub.add_parser("ack", parents=[common], help="acknowledge an alarm (or all)")
    sa.add_argument("target", metavar="ID|all", type=_ack_target,
                    help="an alarm id, or 'all' for every active alarm")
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
    # the live view (celld.top)
    st = sub.add_parser("top", parents=[common],
                        help="live view of every station alive in the cell (q quits)")
    st.add_argument("--poll", type=float, default=2.0, metavar="S",
                    help="seconds between status polls of every station (default 2)")


def _ack_target(text: str) -> dict[str, Any]:
    """``cmd/ack``'s payload for ``celld ctl ack ID|all``."""
    if text == "all":
        return {"all": True}
    if text.isdigit() and int(text) >= 1:
        return {"id": int(text)}
    raise argparse.ArgumentTypeError(f"expected an alarm id (an integer >= 1) or 'all', "
                                     f"got {text!r}")


def run(args: argparse.Namespace) -> int:
    from celld.endpoints import endpoint_problem

    problem = endpoint_problem(args.connect, listen=False)
    if problem is not None:
        print(f"celld ctl: --connect: {problem}", file=sys.stderr)
        return 1
    from celld.client import client_session

    try:
        session = client_session([args.connect])
    except OSError as exc:
        print(f"celld ctl: {exc}", file=sys.stderr)
        return 3
    try:
        return _run(session, args)
    finally:
        session.close()  # type: ignore[no-untyped-call]  # zenoh stub lacks types


def _run(session: Any, args: argparse.Namespace) -> int:
    from celld.client import CellClient

    cell, timeout = args.cell, args.timeout
    client = CellClient(session, cell, timeout=timeout)
    if args.action == "list":
        names = client.alive()
        print(json.dumps({"ok": True, "cell": cell, "stations": names}))
        return 0 if names else 3
    if args.action == "top":  # every station alive, live
        from celld.top import run_top

        return run_top(session, cell, timeout=timeout, poll_s=args.poll)
    if args.action == "reload":
        return _print(client.cell_query("cmd/reload", timeout=max(timeout, 30.0)))
    stations = _stations(args)
    if args.all and stations:
        print("celld ctl: give -s NAME or --all, not both", file=sys.stderr)
        return 1
    if args.action == "watch":  # every station of the cell unless -s
        from celld.bus import TOPICS
        from celld.watch import watch

        alive = client.alive()
        missing = [s for s in stations if s not in alive]
        if not alive or missing:  # a note, not an error: a station may come up later
            what = (f"station {', '.join(missing)} of cell {cell!r} is" if missing
                    else f"no station of cell {cell!r} is")
            print(f"celld ctl watch: {what} alive at {args.connect} yet; watching",
                  file=sys.stderr, flush=True)
        return watch(session, cell, stations=stations,
                     topics=TOPICS if args.topic == "all" else (args.topic,),
                     history=args.history, count=args.count)
    if not stations:
        names = client.alive()
        if not names or (len(names) > 1 and not args.all):
            msg = (f"no station of cell {cell!r} is alive at {args.connect}" if not names
                   else f"several stations are alive ({', '.join(names)}): choose with -s "
                        "NAME (repeatable) or --all")
            print(f"celld ctl: {msg}", file=sys.stderr)
            return 3 if not names else 1
        stations = names
    key, payload = _request(args)
    try:
        replies = client.query(stations, key, payload)
    except ValueError as exc:  # a station name that is not a key chunk
        print(f"celld ctl: -s: {exc}", file=sys.stderr)
        return 1
    return _print_stations(replies, args.connect)


def _stations(args: argparse.Namespace) -> list[str]:
    """The -s names, before and after the action, in order, each once."""
    names = (args.station or []) + (getattr(args, "station_after", None) or [])
    return list(dict.fromkeys(names))


def _print_stations(replies: dict[str, dict[str, Any]], endpoint: str) -> int:
    """One JSON line per station; the exit code (0 ok, 1 any refused, 3 any silent)."""
    code = 0
    for name, reply in replies.items():
        print(json.dumps({"station": name, **reply}), flush=True)
        if reply.get("timeout") is True:
            print(f"celld ctl: station {name}: {reply.get('error')} (is its daemon running, "
                  f"and are --connect {endpoint}, --cell and -s right?)", file=sys.stderr)
            code = 3
        elif reply.get("ok") is not True and code == 0:
            code = 1
    return code


def _request(args: argparse.Namespace) -> tuple[str, dict[str, Any] | None]:
    """The station-relative key and payload of a station action."""
    if args.action == "part":
        doc: dict[str, Any] = {"part": args.part}
        if args.override:
            doc["override"] = True
        return "cmd/part", doc
    if args.action == "alarms":
        return "alarms", None
    if args.action == "ack":
        return "cmd/ack", args.target
    if args.action == "fault":
        return "sim/fault", {"fault": args.fault}
    if args.action == "status":
        return "status", None
    return f"cmd/{args.action}", None


def _print(replies: list[dict[str, Any]]) -> int:
    """Cell-wide replies (reload), one line each, as they came."""
    if not replies:
        print("celld ctl: no reply (is the daemon running, and are --connect and --cell "
              "right?)", file=sys.stderr)
        return 3
    for r in replies:
        print(json.dumps(r))
    return 0 if all(r.get("ok") is True for r in replies) else 1
