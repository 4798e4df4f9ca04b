"""``celld router``: run the cell's Zenoh router (:mod:`celld.router`).

Examples::

    celld router                                   # tcp/127.0.0.1:7447
    celld router --listen tcp/127.0.0.1:7500       # repeatable
    celld router --config /etc/celld/cell.toml     # its [router] table

``--config`` reads a cell file's ``[router]`` table (``listen``, ``config_file``: a Zenoh
JSON5 file for TLS and access control), ``[zenoh] allow_listen`` (the interface
addresses a listen endpoint may name besides loopback) and ``[log] level``; ``--listen``
overrides ``[router] listen``. Exit codes: 0 after SIGTERM / SIGINT, 1 bad input (a
message names the file, the key and what was expected) or a session that cannot be
opened (an endpoint in use).
"""

from __future__ import annotations

import argparse
import signal
import sys

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="listen endpoint, e.g. tcp/127.0.0.1:7447 (repeatable; default the "
                        "file's [router] listen, else tcp/127.0.0.1:7447); a loopback "
                        "address, or one the file lists in [zenoh] allow_listen")
    p.add_argument("--config", metavar="CELL.toml",
                   help="cell file: its [router], [zenoh] allow_listen and [log] tables")


def run(args: argparse.Namespace) -> int:
    from celld.config import ConfigError, RouterFile, load_router
    from celld.endpoints import endpoint_problem
    from celld.logs import configure_logging

    try:
        rf = load_router(args.config) if args.config else RouterFile(path="")
    except ConfigError as exc:
        print(f"celld router: {exc}", file=sys.stderr)
        return 1
    listen = tuple(args.listen) if args.listen else rf.router.listen
    for ep in args.listen or ():
        problem = endpoint_problem(ep, listen=True, allow=rf.allow_listen)
        if problem is not None:
            print(f"celld router: --listen: {problem}", file=sys.stderr)
            return 1
    configure_logging(rf.log.level, format=rf.log.format)
    from celld.router import Router

    router = Router(listen, config_file=rf.router.config_file)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: router.stop())
    try:
        return router.run()
    except OSError as exc:
        print(f"celld router: {exc}", file=sys.stderr)
        return 1
