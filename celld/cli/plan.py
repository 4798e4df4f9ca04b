"""``celld plan``: plan how to orient one or more parts on a station.

::

    celld plan PART.toml [MORE_PARTS.toml ...] --station STATION.toml [--sensorless]
               [--algorithm bfs|backchain|andor|bottom-up|greedy] [--goal any|edge]
               [--objective worst|expected|time] [--json] [--nominal] [--max-nodes N]
               [--max-seconds S] [--max-memory-mb MB]

Prints the plan as text (the tree with readings, actions, goal edges and why) or, with
``--json``, the ``celld.plan/1`` document on stdout. Options not given come from the
station's ``[planner]`` table; a station goal ``edge`` falls back to ``any`` for parts
without a ``goal_edge``. The plan shown is the one the daemon runs: both make it with
:func:`plan_for_station` (:func:`celld.cache.plan_request` and
:func:`celld.cache.default_planner`): every action inside ``[fence].max_action_deg``
(a file without a ``[fence]`` table: inside the contract's (-180, 180)) and executable
on the station's workspace (its ``[belt]`` and ``[fence]``).

Exit codes: 0 plan printed; 1 bad input (a message names the file and key); 2 no plan
exists (one line on stderr saying why); 3 planning gave up at one of its budgets
(``planning.errors.SearchBudgetExceeded``: not a verdict, a plan may exist): state sets
(``--max-nodes``, default 300,000), time (``--max-seconds``, default 60 s: building the
model and searching) or memory (``--max-memory-mb``, default 1024: the model and the
stored state sets, accounted); the line names the budget that ran out and says what to
try, e.g. ``--algorithm greedy``.

Parts with a ``[part.tolerance]`` table are planned for their whole variational class
(thesis ch. 6) by the shape-uncertainty planner; ``--nominal`` plans for the nominal
shape only.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any, cast

if TYPE_CHECKING:  # the planners are imported only when the command runs
    from celld.config import PartFile, PlannerConfig, StationFile
    from celld.config.station import Algorithm
    from planning.orienting.plan import Plan

__all__ = ["ALGORITHMS", "SENSORLESS_ALGORITHMS", "PlanFailure", "add_arguments",
           "plan_for_station", "planner_config", "run"]

#: ``--algorithm``'s choices in every command that plans (plan, analyze, twin):
#: :data:`planning.orienting.planner.ALGORITHMS` and ``SENSORLESS_ALGORITHMS``, written
#: out here because importing the planners takes 0.6 s and building the parser
#: (``--help``, a bad flag) must not; tests/celld/test_cli_plan.py checks they agree.
ALGORITHMS = ("bfs", "backchain", "andor", "bottom-up", "greedy")
SENSORLESS_ALGORITHMS = ("bfs", "backchain")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``celld plan``'s arguments to its subparser."""
    parser.add_argument("parts", nargs="+", metavar="PART.toml", help="part file(s)")
    parser.add_argument(
        "--station", required=True, metavar="STATION.toml", help="station file (curtain, planner)"
    )
    parser.add_argument(
        "--sensorless", action="store_true", default=None, help="plan without the curtain"
    )
    parser.add_argument("--algorithm", choices=ALGORITHMS, default=None)
    parser.add_argument("--goal", choices=("any", "edge"), default=None)
    parser.add_argument("--objective", choices=("worst", "expected", "time"), default=None,
                        help="least worst-case or expected number of actions, or least "
                        "expected cycle time on the station (the plan then carries "
                        "expected_cycle_s and worst_cycle_s)")
    parser.add_argument("--json", action="store_true", help="print the celld.plan/1 JSON")
    parser.add_argument(
        "--nominal",
        action="store_true",
        help="ignore [part.tolerance]: plan for the nominal shape only",
    )
    parser.add_argument(
        "--max-nodes",
        type=int,
        default=None,
        metavar="N",
        help="search budget of the exact planners, in generated state sets "
        "(default: planning's DEFAULT_MAX_NODES); over it, exit 3",
    )
    parser.add_argument(
        "--max-seconds",
        type=float,
        default=None,
        metavar="S",
        help="time budget of building the model and planning, wall seconds (default: "
        "planning's DEFAULT_MAX_SECONDS, 60); over it, exit 3",
    )
    parser.add_argument(
        "--max-memory-mb",
        type=float,
        default=None,
        metavar="MB",
        help="memory budget of the model and the search's stored state sets, MB "
        "(default: planning's DEFAULT_MAX_MEMORY_MB, 1024); over it, exit 3",
    )


def _fail(code: int, message: str) -> int:
    print(f"celld plan: {message}", file=sys.stderr)
    return code


class PlanFailure(Exception):
    """A command cannot plan: ``code`` is its exit code, ``message`` the one line;
    ``reason`` is planning's own reason when no plan exists (code 2)."""

    def __init__(self, code: int, message: str, *, reason: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.reason = reason


def planner_config(args: argparse.Namespace, station: StationFile,
                   files: Sequence[PartFile]) -> PlannerConfig:
    """The station's ``[planner]`` with the command line's ``--algorithm``,
    ``--sensorless``, ``--goal`` and ``--objective`` over it (a command without one of
    these options takes the station's).

    Raises
    ------
    PlanFailure
        Exit 1: ``--goal edge`` for a part without a goal edge, or ``--sensorless``
        with a sensor-based ``--algorithm``.
    """
    cfg = station.planner
    algorithm: str | None = getattr(args, "algorithm", None)
    if getattr(args, "sensorless", None):
        if algorithm is None:  # planning's own choice without the curtain: backchaining
            # for one exact part; bfs for several, and for a class of shapes (§6.7's
            # backchaining condition holds for few classes; bfs plans whenever one exists)
            exact = all(f.tolerance is None for f in files)
            algorithm = "backchain" if len(files) == 1 and exact else "bfs"
        elif algorithm not in SENSORLESS_ALGORITHMS:
            raise PlanFailure(1, f"--algorithm {algorithm} plans with the curtain; with "
                              "--sensorless use bfs or backchain")
    goal = getattr(args, "goal", None) or cfg.goal
    missing = [f for f in files if f.part.goal_edge is None]
    if getattr(args, "goal", None) == "edge" and missing:
        raise PlanFailure(1, f"{missing[0].path}: [part].goal_edge is missing; --goal edge "
                          "needs it (or plan with --goal any)")
    objective = getattr(args, "objective", None) or cfg.objective
    chosen = cast("Algorithm", algorithm or cfg.algorithm)  # argparse's choices
    return replace(cfg, algorithm=chosen, goal=goal, objective=objective)


def plan_for_station(
    station: StationFile,
    files: Sequence[PartFile],
    *,
    planner: PlannerConfig | None = None,
    nominal: bool = False,
    **budget: Any,
) -> Plan:
    """The plan the daemon runs for ``files`` on ``station``
    (:func:`celld.cache.plan_request`, :func:`celld.cache.default_planner`), with
    ``planner`` over the station's ``[planner]``, planning's errors turned into exit
    codes.

    Raises
    ------
    PlanFailure
        Exit 2 no plan exists; 3 a budget ran out; 1 bad parameters or a
        ``[part.tolerance]`` outside the model (naming the part file).
    """
    from celld.cache import default_planner, plan_request
    from celld.config.parts import tolerance_error
    from planning.errors import (
        NoPlanExists,
        PlanningError,
        SearchBudgetExceeded,
        ToleranceModelInvalid,
    )

    request = plan_request(station, files, planner=planner, nominal=nominal)
    try:
        return default_planner(request, **budget)
    except NoPlanExists as exc:
        raise PlanFailure(2, f"no plan: {exc.reason}", reason=exc.reason) from None
    except SearchBudgetExceeded as exc:
        raise PlanFailure(3, f"search budget exhausted: {exc}") from None
    except ToleranceModelInvalid as exc:
        # With the estimated com_mm (App. C): the file's [part.tolerance] is at fault.
        held = [f for f in files if f.tolerance is not None]
        named = [f for f in held if f"part {f.name!r}" in str(exc)]
        f = (named or held)[0]
        assert f.tolerance is not None
        raise PlanFailure(1, str(tolerance_error(f.path, f.tolerance[1], exc))) from None
    except (PlanningError, ValueError) as exc:
        raise PlanFailure(1, str(exc)) from None


def run(args: argparse.Namespace) -> int:
    """Run ``celld plan``; returns the exit code."""
    from celld.config import ConfigError, load_part, load_station, repeated_part_name

    try:
        station = load_station(args.station, with_parts=False)
        files = [load_part(p) for p in args.parts]
    except ConfigError as exc:
        return _fail(1, str(exc))
    except OSError as exc:  # pragma: no cover - config reports missing files itself
        return _fail(1, f"{exc.filename}: {exc.strerror}")
    repeated = repeated_part_name(args.parts, files)
    if repeated is not None:
        return _fail(1, repeated)
    try:
        plan = plan_for_station(station, files, planner=planner_config(args, station, files),
                                nominal=args.nominal, **_budget(args))
    except PlanFailure as exc:
        return _fail(exc.code, exc.message)
    _print(plan, args.json)
    return 0


def _budget(args: argparse.Namespace) -> dict[str, Any]:
    """The budget options (None: not given, planning's default)."""
    return {"max_nodes": args.max_nodes, "max_seconds": args.max_seconds,
            "max_memory_mb": args.max_memory_mb}


def _print(plan: Any, as_json: bool) -> None:
    if as_json:
        sys.stdout.write(plan.to_json(indent=2) + "\n")
    else:
        sys.stdout.write(plan.render() + "\n")
