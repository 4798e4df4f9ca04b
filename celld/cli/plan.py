"""``celld plan``: plan how to orient one or more parts on a station.

::

    celld plan PART.toml [MORE_PARTS.toml ...] --station STATION.toml [--sensorless]
               [--algorithm bfs|backchain|andor|bottom-up|greedy] [--goal any|edge]
               [--objective worst|expected] [--json] [--nominal] [--max-nodes N]
               [--max-seconds S] [--max-memory-mb MB]

Prints the plan as text (the tree with readings, actions, goal edges and why) or, with
``--json``, the ``celld.plan/1`` document on stdout. Options not given come from the
station's ``[planner]`` table (so the plan shown is the one the daemon runs); a station
goal ``edge`` falls back to ``any`` for parts without a ``goal_edge``, as in the daemon.
When the station has a ``[fence]`` table every action stays inside its
``max_action_deg``; without one, inside the contract's (-180, 180).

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
import importlib
import sys
from collections.abc import Sequence
from typing import Any

__all__ = ["add_arguments", "run", "station_action_limit_deg"]

_ALGORITHMS = ("bfs", "backchain", "andor", "bottom-up", "greedy")
_SENSORLESS = ("bfs", "backchain")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``celld plan``'s arguments to its subparser."""
    parser.add_argument("parts", nargs="+", metavar="PART.toml", help="part file(s)")
    parser.add_argument(
        "--station", required=True, metavar="STATION.toml", help="station file (curtain, planner)"
    )
    parser.add_argument(
        "--sensorless", action="store_true", default=None, help="plan without the curtain"
    )
    parser.add_argument("--algorithm", choices=_ALGORITHMS, default=None)
    parser.add_argument("--goal", choices=("any", "edge"), default=None)
    parser.add_argument("--objective", choices=("worst", "expected"), default=None)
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


def _uncertainty_planner() -> Any | None:
    """The shape-uncertainty planner's entry point, when this build has one."""
    try:
        mod = importlib.import_module("planning.orienting.uncertainty")
    except ImportError:
        return None
    for name in ("plan_orienting_uncertain", "plan_uncertain", "plan_toleranced"):
        fn = getattr(mod, name, None)
        if callable(fn):
            return fn
    return None


def _settings(args: argparse.Namespace, planner_cfg: Any) -> tuple[bool, str | None, str, str]:
    algorithm: str | None = args.algorithm
    sensorless = bool(args.sensorless)
    if algorithm is None and not sensorless:
        algorithm = getattr(planner_cfg, "algorithm", None)
    if algorithm in _SENSORLESS:
        sensorless = True
    goal = args.goal or getattr(planner_cfg, "goal", None) or "any"
    objective = args.objective or getattr(planner_cfg, "objective", None) or "worst"
    return sensorless, algorithm, goal, objective


def run(args: argparse.Namespace) -> int:
    """Run ``celld plan``; returns the exit code."""
    from celld.config import ConfigError, load_part, load_station
    from planning.errors import (
        InvalidParameters,
        NoPlanExists,
        PlanningError,
        SearchBudgetExceeded,
    )
    from planning.orienting.planner import plan_orienting

    try:
        station = load_station(args.station, with_parts=False)
        files = [load_part(p) for p in args.parts]
    except ConfigError as exc:
        return _fail(1, str(exc))
    except OSError as exc:  # pragma: no cover - config reports missing files itself
        return _fail(1, f"{exc.filename}: {exc.strerror}")
    names = [f.part.name for f in files]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        return _fail(1, f"{args.parts[names.index(dup[0])]}: [part].name {dup[0]!r} is used by "
                        "more than one part file; part names must be unique")

    sensorless, algorithm, goal, objective = _settings(args, station.planner)
    explicit_goal = args.goal is not None
    parts = [f.part for f in files]
    if goal == "edge":
        missing = [f for f in files if f.part.goal_edge is None]
        if missing and explicit_goal:
            return _fail(1, f"{missing[0].path}: [part].goal_edge is missing; --goal edge "
                            "needs it (or plan with --goal any)")
        if missing:
            goal = "any"  # the station's default goal: same fallback as the daemon

    toleranced = [f for f in files if f.tolerance is not None]
    if toleranced and not args.nominal:
        planner = _uncertainty_planner()
        if planner is None:
            return _fail(
                1,
                f"{toleranced[0].path}: [part.tolerance] asks for a plan that holds for every "
                "instance of the part, but this build has no shape-uncertainty planner; "
                "use --nominal to plan for the nominal shape",
            )
        return _run_uncertain(planner, files, station, args, sensorless, algorithm, goal,
                              objective)

    try:
        plan = plan_orienting(
            parts,
            station.sensor,
            sensorless=sensorless,
            algorithm=algorithm,
            goal=goal,
            objective=objective,
            min_action_range_deg=station.planner.min_action_range_deg,
            max_action_deg=station_action_limit_deg(args.station, station),
            **_budget(args),
        )
    except NoPlanExists as exc:
        return _fail(2, f"no plan: {exc.reason}")
    except SearchBudgetExceeded as exc:
        return _fail(3, f"search budget exhausted: {exc}")
    except InvalidParameters as exc:
        return _fail(1, str(exc))
    except PlanningError as exc:
        return _fail(1, str(exc))
    _print(plan, args.json)
    return 0


def _budget(args: argparse.Namespace) -> dict[str, Any]:
    """The budget options given (planning's defaults for the others)."""
    given = {"max_nodes": args.max_nodes, "max_seconds": args.max_seconds,
             "max_memory_mb": args.max_memory_mb}
    return {k: v for k, v in given.items() if v is not None}


def station_action_limit_deg(path: str, station: Any) -> float:
    """``[fence].max_action_deg`` when the station file has a ``[fence]`` table; without
    one the plan contract's own range (-180, 180) applies."""
    import tomllib

    try:
        with open(path, "rb") as fh:
            has_fence = "fence" in tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError):  # already validated by load_station
        has_fence = True
    return float(station.fence.max_action_deg) if has_fence else 180.0


def _print(plan: Any, as_json: bool) -> None:
    if as_json:
        sys.stdout.write(plan.to_json(indent=2) + "\n")
    else:
        sys.stdout.write(plan.render() + "\n")


def _run_uncertain(
    planner: Any,
    files: Sequence[Any],
    station: Any,
    args: argparse.Namespace,
    sensorless: bool,
    algorithm: str | None,
    goal: str,
    objective: str,
) -> int:
    """Hand toleranced parts to the shape-uncertainty planner (issue 5)."""
    import inspect

    from celld.config.parts import tolerance_error
    from planning.errors import (
        NoPlanExists,
        PlanningError,
        SearchBudgetExceeded,
        ToleranceModelInvalid,
    )

    extra: dict[str, Any] = {}
    if "max_action_deg" in inspect.signature(planner).parameters:
        extra["max_action_deg"] = station_action_limit_deg(args.station, station)
    try:
        plan = planner(
            [f.part for f in files],
            station.sensor,
            tolerances=[f.tolerance for f in files],
            sensorless=sensorless,
            algorithm=algorithm,
            goal=goal,
            objective=objective,
            min_action_range_deg=station.planner.min_action_range_deg,
            **extra,
        )
    except NoPlanExists as exc:
        return _fail(2, f"no plan: {exc.reason}")
    except SearchBudgetExceeded as exc:
        return _fail(3, f"search budget exhausted: {exc}")
    except ToleranceModelInvalid as exc:
        # With the estimated com_mm (App. C): the file's [part.tolerance] is at fault.
        named = [f for f in files if f.tolerance is not None and f"part {f.name!r}" in str(exc)]
        f = (named or [f for f in files if f.tolerance is not None])[0]
        return _fail(1, str(tolerance_error(f.path, f.tolerance[1], exc)))
    except (PlanningError, ValueError) as exc:
        return _fail(1, str(exc))
    _print(plan, args.json)
    return 0
