"""The ``celld`` console script.

Each subcommand lives in its own module of this package and exposes two names:
``add_arguments(parser)`` and ``run(args) -> int`` (the exit code). Modules are
imported only when their subcommand runs, so ``celld plan`` never pays for Zenoh
or Rerun imports.

Exit codes shared by every subcommand: 0 success, 1 bad input (a message names
the file, the key and what was expected), 2 "no plan exists" (one line on stderr).

Every parser is a :class:`Parser`: an argument that starts with ``-`` and a digit (or
``-.`` and a digit) is a value, never an option, so coordinates and numbers work as
written: ``--start -12,40,0``, ``--kd -1e-3``, ``--guard-band -.5`` (and ``--start=...``).
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Sequence

__all__ = ["SUBCOMMANDS", "Parser", "main"]

#: subcommand name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("celld.cli.plan", "plan how to orient one or more parts"),
    "analyze": ("celld.cli.analyze", "report a part's stable states, class and symmetry; plots"),
    "run": ("celld.cli.run", "run the daemon (default: the embedded simulated station)"),
    "ctl": ("celld.cli.ctl", "talk to a running daemon over Zenoh"),
    "router": ("celld.cli.router", "run the cell's Zenoh router (daemons and clients connect "
                                   "to it)"),
    "transfer": ("celld.cli.transfer", "parts transfer planners: pose (ch. 2) and 1joc (ch. 3)"),
    "twin": ("celld.cli.twin", "try a part's plan in the MuJoCo physics twin"),
    "design": ("celld.cli.design", "design a station (belt, fence speeds, length, pivot) "
                                   "for the largest parts/min of a library"),
}


class Parser(argparse.ArgumentParser):
    """argparse where ``-<digit>...`` and ``-.<digit>...`` are values, never options.

    argparse takes a leading ``-`` for an option unless the whole argument is ``-5`` or
    ``-.5``; a pose ``-12,40,0`` or a number ``-1e-3`` then fails with "expected one
    argument". No celld option starts with a digit, so nothing is lost. Subparsers are of
    the parent's class, so every subcommand (and a module's own subclass) inherits this.
    """

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]  # argparse's own signature
        # argparse's hook for "looks like a negative number" (the same attribute since 2.7).
        self._negative_number_matcher = re.compile(r"^-\.?\d")


def _build_parser(argv: Sequence[str]) -> tuple[argparse.ArgumentParser, object | None]:
    parser = Parser(prog="celld", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    module = None
    chosen = next((a for a in argv if not a.startswith("-")), None)
    for name, (modname, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            try:
                module = importlib.import_module(modname)
            except ModuleNotFoundError as exc:
                if exc.name != modname:
                    raise
                parser.error(f"subcommand {name!r} is not available in this build")
            module.add_arguments(p)
    return parser, module


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser, module = _build_parser(argv)
    args = parser.parse_args(argv)
    assert module is not None
    return int(module.run(args))  # type: ignore[attr-defined]  # protocol of this package
