"""``celld analyze``: what a part does on a station, for the person designing it.

::

    celld analyze PART.toml --station STATION.toml [--out DIR] [--sensorless]
                  [--algorithm bfs|backchain|andor|bottom-up|greedy] [--goal any|edge]
                  [--no-plots]

Prints the part's stable states (resting orientation, edge on the fence, diameter,
curtain reading range, resting range), its unstable and metastable edges, its class in
Table 5.1 of the thesis with the plan-length bound, its symmetry ("orientable only up to
symmetry"), and the plan the station would run. Writes PNG plots to ``DIR`` (default:
the current directory), named after the part:

* ``NAME-part.png``           outline, hull edges by class, centre of mass;
* ``NAME-radius.png``         radius function with resting ranges and maxima;
* ``NAME-push.png``           push function;
* ``NAME-push-diameter.png``  push-diameter function with beam heights and readings;
* ``NAME-plan.png``           the plan tree (when a plan exists).

Planner options not given come from the station's ``[planner]`` table, as for
``celld plan``; a station goal ``edge`` falls back to ``any`` for a part without a
``goal_edge``. A part with ``[part.tolerance]`` is analysed for its nominal shape.

Exit codes: 0 analysed and a plan exists; 1 bad input (the message names the file and
key); 2 analysed but no plan exists (the reason is printed and repeated on stderr).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_arguments", "run"]

_ALGORITHMS = ("bfs", "backchain", "andor", "bottom-up", "greedy")
_SENSORLESS = ("bfs", "backchain")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``celld analyze``'s arguments to its subparser."""
    parser.add_argument("part", metavar="PART.toml", help="part file")
    parser.add_argument(
        "--station", required=True, metavar="STATION.toml", help="station file (curtain, planner)"
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        default=".",
        help="directory for the PNG plots (created if missing; default: current directory)",
    )
    parser.add_argument(
        "--sensorless",
        action="store_true",
        default=None,
        help="analyse and plan without the curtain (Table 5.1 cases 5 and 6)",
    )
    parser.add_argument("--algorithm", choices=_ALGORITHMS, default=None)
    parser.add_argument("--goal", choices=("any", "edge"), default=None)
    parser.add_argument("--no-plots", action="store_true", help="print only, write no PNG")


def _fail(code: int, message: str) -> int:
    print(f"celld analyze: {message}", file=sys.stderr)
    return code


def _fmt_range(r: tuple[int, int]) -> str:
    return f"{r[0]}" if r[0] == r[1] else f"{r[0]}..{r[1]}"


def _edge(e: tuple[int, int]) -> str:
    return f"({e[0]},{e[1]})"


def _report(part: Any, curtain: Any, sensorless: bool, min_range_deg: float) -> list[str]:
    """The text report (everything but the plan)."""
    from planning.build import readings, sensed_symmetry_shift
    from planning.classify import classify_part
    from planning.mechanics import EdgeClass, push_align, push_diameter_period_deg

    pa = push_align(part)
    rd = readings(pa, curtain)
    lines = [
        f"part {part.name!r}: {len(part.vertices)} vertices ({len(part.hull)} on the convex "
        f"hull), area {part.area_mm2:.1f} mm^2, centre of mass "
        f"({part.com[0]:.3f}, {part.com[1]:.3f}) mm" + (" (given)" if part.com_given else ""),
        f"curtain: {curtain.beams} beams, pitch {curtain.pitch_mm:g} mm, first beam "
        f"{curtain.first_beam_mm:g} mm, noise {curtain.noise_mm:g} mm; minimum action range "
        f"{min_range_deg:g} deg",
        "",
        f"stable states ({pa.n_states}):",
        "   #  edge       theta_deg  diameter_mm  reading  resting range (deg)   width_deg",
    ]
    for k, e in enumerate(pa.edges):
        lo, hi = float(pa.resting_lo_deg[k]), float(pa.resting_hi_deg[k])
        lines.append(
            f"  {k:2d}  {_edge(e):9s}  {pa.theta_deg[k]:9.3f}  {pa.diameter_mm[k]:11.3f}  "
            f"{_fmt_range((int(rd[k, 0]), int(rd[k, 1]))):>7s}  "
            f"({lo:8.3f}, {hi:8.3f})   {hi - lo:9.3f}"
        )
    unstable = [
        _edge(e)
        for e, c in zip(part.hull_edges, pa.edge_class, strict=True)
        if c is EdgeClass.UNSTABLE
    ]
    meta = [
        _edge(e)
        for e, c in zip(part.hull_edges, pa.edge_class, strict=True)
        if c is EdgeClass.METASTABLE
    ]
    lines.append(f"unstable edges: {', '.join(unstable) if unstable else 'none'}")
    lines.append(
        f"metastable edges: {', '.join(meta) if meta else 'none'}"
        + (
            " (never a resting state: the part rolls on to the next stable edge; "
            "no planned action aims at one)"
            if meta
            else ""
        )
    )
    narrow = [
        k for k in range(pa.n_states) if pa.resting_hi_deg[k] - pa.resting_lo_deg[k] < min_range_deg
    ]
    if narrow:
        lines.append(
            "narrow resting ranges (below the minimum action range, no action can aim at "
            f"them): {', '.join(_edge(pa.edges[k]) for k in narrow)}"
        )
    if part.goal_edge is not None:
        g = part.goal_edge
        where = next((k for k, e in enumerate(pa.edges) if e == g), None)
        lines.append(
            f"goal edge {_edge(g)}: "
            + (
                f"stable state {where}"
                if where is not None
                else "NOT a stable edge (the part never rests on it)"
            )
        )
    lines.append("")
    cls = classify_part(part, None if sensorless else curtain)
    lines.append(("sensorless: " if sensorless else "") + cls.summary())
    push_period = 360.0 * sensed_symmetry_shift(pa, None) / pa.n_states
    sensed = 360.0 * sensed_symmetry_shift(pa, curtain) / pa.n_states
    lines.append(
        f"symmetry: push function period {push_period:g} deg; push-diameter function period "
        f"{push_diameter_period_deg(part):g} deg (as sensed by this curtain: {sensed:g} deg)"
    )
    period = push_period if sensorless else sensed
    if period < 360.0:
        lines.append(
            f"orientable only up to symmetry: states {period:g} deg apart cannot be told "
            "apart by any action" + ("" if sensorless else " or reading")
        )
    else:
        lines.append("orientable uniquely (no symmetry)")
    return lines


def run(args: argparse.Namespace) -> int:
    """Run ``celld analyze``; returns the exit code."""
    from celld.config import ConfigError, load_part, load_station
    from planning.errors import NoPlanExists, PlanningError

    try:
        station = load_station(args.station, with_parts=False)
        pf = load_part(args.part)
    except ConfigError as exc:
        return _fail(1, str(exc))
    except OSError as exc:  # pragma: no cover - config reports missing files itself
        return _fail(1, f"{exc.filename}: {exc.strerror}")
    part, curtain, cfg = pf.part, station.sensor, station.planner

    algorithm: str | None = args.algorithm
    sensorless = bool(args.sensorless)
    if algorithm is None and not sensorless:
        algorithm = cfg.algorithm
    if algorithm in _SENSORLESS:
        sensorless = True
    elif sensorless and algorithm not in (None, *_SENSORLESS):
        return _fail(1, f"--algorithm {algorithm} plans with the curtain; drop --sensorless")
    goal = args.goal or cfg.goal or "any"
    if goal == "edge" and part.goal_edge is None:
        if args.goal is not None:
            return _fail(
                1,
                f"{pf.path}: [part].goal_edge is missing; --goal edge needs it (or use --goal any)",
            )
        goal = "any"

    out = Path(args.out)
    if not args.no_plots:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            return _fail(1, f"--out {args.out}: cannot create the directory ({exc.strerror})")

    try:
        lines = _report(part, curtain, sensorless, cfg.min_action_range_deg)
    except PlanningError as exc:
        return _fail(1, f"{pf.path}: {exc}")
    if pf.tolerance is not None:
        lines.append("note: [part.tolerance] is ignored here: this is the nominal shape")

    plan = None
    reason = None
    from planning.planner import plan_orienting

    try:
        plan = plan_orienting(
            part,
            curtain,
            sensorless=sensorless,
            algorithm=algorithm,
            goal=goal,
            min_action_range_deg=cfg.min_action_range_deg,
        )
    except NoPlanExists as exc:
        reason = exc.reason
    except PlanningError as exc:
        return _fail(1, str(exc))
    lines.append("")
    if plan is not None:
        lines.append(
            f"plan ({plan.mode}, {plan.algorithm}, goal {goal}): worst case "
            f"{plan.worst_case_actions} actions, expected {plan.expected_actions:.2f}, "
            f"planned in {plan.planning_ms:.1f} ms"
        )
        lines.extend("  " + ln for ln in plan.render().splitlines())
    elif reason is not None:
        lines.append(f"no plan: {reason}")

    if not args.no_plots:
        from celld import plots
        from planning.mechanics import push_align

        pa = push_align(part)
        stem = "".join(c if c.isalnum() or c in "-_." else "_" for c in part.name)
        written = [
            plots.plot_part(pa, out / f"{stem}-part.png"),
            plots.plot_radius_function(pa, out / f"{stem}-radius.png"),
            plots.plot_push_function(pa, out / f"{stem}-push.png"),
            plots.plot_push_diameter_function(
                pa, out / f"{stem}-push-diameter.png", curtain=None if sensorless else curtain
            ),
        ]
        if plan is not None:
            written.append(plots.plot_plan_tree(plan, out / f"{stem}-plan.png"))
        lines.append("")
        lines.append("plots: " + ", ".join(str(p) for p in written))
    sys.stdout.write("\n".join(lines) + "\n")
    if reason is not None:
        return _fail(2, f"no plan: {reason}")
    return 0
