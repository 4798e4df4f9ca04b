"""``celld run``: run the daemon (default: the embedded simulated station)."""

from __future__ import annotations

import argparse
import asyncio
import math
import sys

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE",
                   help="cell file (TOML); default: the packaged embedded default, one "
                        "simulated station cycling its part library")
    p.add_argument("--time-scale", type=float, metavar="X",
                   help="simulated seconds per wall second (simulated stations only)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="Zenoh listen endpoint, e.g. tcp/127.0.0.1:7447 (repeatable); "
                        "overrides the cell file; a loopback address, or one the cell "
                        "file lists in [zenoh] allow_listen")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to, e.g. the cell router "
                        "tcp/10.20.0.1:7447 (repeatable); overrides [zenoh] connect")
    p.add_argument("--state-dir", metavar="DIR",
                   help="plan cache and counters (overrides [cell].state_dir)")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from celld.config import ConfigError, default_cell_path, load_cell
    from celld.endpoints import endpoint_problem
    from celld.logs import configure_logging

    path = args.config or str(default_cell_path())
    for ep in args.connect or ():
        problem = endpoint_problem(ep, listen=False)
        if problem is not None:
            print(f"celld run: --connect: {problem}", file=sys.stderr)
            return 1
    try:
        cell = load_cell(path, connect=args.connect)
    except ConfigError as exc:
        print(f"celld run: {exc}", file=sys.stderr)
        return 1
    if args.state_dir:
        cell = replace(cell, state_dir=args.state_dir)
    if args.time_scale is not None and (not math.isfinite(args.time_scale)
                                        or not 0 < args.time_scale <= 1000):
        print(f"celld run: --time-scale: expected a number in (0, 1000], got {args.time_scale}",
              file=sys.stderr)
        return 1
    if args.listen:
        # [zenoh] allow_listen: the interface addresses the cell file allows.
        allow = cell.zenoh.allow_listen
        for ep in args.listen:
            problem = endpoint_problem(ep, listen=True, allow=allow)
            if problem is not None:
                print(f"celld run: --listen: {problem}", file=sys.stderr)
                return 1
    configure_logging(cell.log.level)
    from celld.daemon import Daemon

    try:
        daemon = Daemon(cell, time_scale=args.time_scale, listen=args.listen)
    except ConfigError as exc:
        print(f"celld run: {exc}", file=sys.stderr)
        return 1
    try:
        return asyncio.run(daemon.run())
    except OSError as exc:
        print(f"celld run: {exc}", file=sys.stderr)
        return 1
