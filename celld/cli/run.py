"""``celld run``: run the daemon (default: the embedded simulated station)."""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import multiprocessing
import os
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
    p.add_argument("--rerun", action="append", metavar="TARGET",
                   help="record Rerun telemetry to FILE.rrd or stream it to a viewer's "
                        "loopback address rerun+http://127.0.0.1:PORT/proxy (repeatable, "
                        "one of each at most); overrides the cell file's [rerun] table")
    from celld.logs import LOG_FORMATS

    p.add_argument("--log-format", choices=LOG_FORMATS,
                   help="log lines: console (for a person; colours on a terminal), json "
                        "(one object a line), or auto: console on a terminal, json "
                        "under systemd or when redirected (overrides [log].format)")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from celld.config import ConfigError, default_cell_path, load_cell, rerun_targets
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
    if args.rerun:
        try:
            cell = replace(cell, rerun=rerun_targets(args.rerun))
        except ValueError as exc:
            print(f"celld run: --rerun: {exc}", file=sys.stderr)
            return 1
    configure_logging(cell.log.level, format=args.log_format or cell.log.format)
    from celld.daemon import Daemon

    try:
        daemon = Daemon(cell, time_scale=args.time_scale, listen=args.listen)
    except ConfigError as exc:
        print(f"celld run: {exc}", file=sys.stderr)
        return 1
    try:
        code = asyncio.run(daemon.run())
    except OSError as exc:
        print(f"celld run: {exc}", file=sys.stderr)
        return 1
    if daemon.rerun_stuck:  # the SDK's exit hook would wait on its sinks forever
        # os._exit skips multiprocessing's exit hook, which kills a planner process
        # whose start raced the shutdown: kill what is left here.
        for child in multiprocessing.active_children():
            child.kill()
        logging.shutdown()
        sys.stderr.flush()
        os._exit(code)
    return code
