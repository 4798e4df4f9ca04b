"""``celld analyze``: what a part does on a station, for the person designing it.

::

    celld analyze PART.toml --station STATION.toml [--out DIR] [--sensorless]
                  [--algorithm bfs|backchain|andor|bottom-up|greedy] [--goal any|edge]
                  [--no-plots] [--no-plan] [--qualify N] [--json]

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
``goal_edge``. A part with ``[part.tolerance]`` is analysed for its nominal shape and
then for its whole class: edge classification (always / sometimes / never stable), the
reading ranges, the class plan checked on sampled instances and the largest
``vertex_mm`` that still gets a plan.

With ``--qualify N``, or when the station has ``[qualify] trials = N`` (N > 0), the plan
the daemon runs is tried N times in the physics twin as the daemon qualifies it
(:mod:`celld.qualify`): the success rate, failure kinds, mean cycle time and whether it
reaches ``[qualify] min_success`` are printed (``--qualify 0``: not tried).

With ``--json`` the same content is printed as one JSON document (``"format":
"celld.analysis/1"``: ``states`` with ``edge``, ``theta_deg``, ``diameter_mm``,
``reading``, ``resting_range_deg``; ``unstable_edges``, ``metastable_edges``, ``goal``,
``table_5_1``, ``symmetry``, ``plan`` (the ``celld.plan/1`` document or null),
``no_plan_reason``, ``plots``, ``qualification`` (the status document of
:func:`celld.qualify.qualification_status`, or null when not tried) and ``cycle``
(null without a plan; ``{"error"}`` when the plan cannot run on the station; otherwise
``expected``, ``worst`` and ``bound``, each ``{"cycle_s", "parts_per_min", "phases_s":
{arrival, catch, settle, sensing, tilt, slide, push, drop, eject, reject}}``, and
``reject_s``, ``stop_sensors``, ``eject``: :mod:`planning.orienting.cycle`)).

The cycle (text and JSON) is the plan's cycle time under the cycle model: the expected
and worst cycle of today's controller on this station, and the physical lower bound of
the same plan (no controller dead time, slides as long as the part needs), with the
parts per minute each implies.

Exit codes: 0 analysed and a plan exists; 1 bad input (the message names the file and
key); 2 analysed but no plan exists (the reason is printed and repeated on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from celld.cli.plan import ALGORITHMS, SENSORLESS_ALGORITHMS

__all__ = ["add_arguments", "run"]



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
    parser.add_argument("--algorithm", choices=ALGORITHMS, default=None)
    parser.add_argument("--goal", choices=("any", "edge"), default=None)
    parser.add_argument("--no-plots", action="store_true", help="print only, write no PNG")
    parser.add_argument(
        "--no-plan",
        action="store_true",
        help="skip planning (the optimal planners are exponential: parts with many "
        "indistinguishable states can take long)",
    )
    parser.add_argument(
        "--qualify",
        type=int,
        default=None,
        metavar="N",
        help="try the plan N times in the physics twin and show the success rate and "
        "failure kinds (default: the station's [qualify] trials; 0: do not)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print the analysis as a celld.analysis/1 JSON document"
    )


def _fail(code: int, message: str) -> int:
    print(f"celld analyze: {message}", file=sys.stderr)
    return code


def _fmt_range(r: tuple[int, int]) -> str:
    return f"{r[0]}" if r[0] == r[1] else f"{r[0]}..{r[1]}"


def _edge(e: tuple[int, int]) -> str:
    return f"({e[0]},{e[1]})"


def _edge_list(edges: list[list[int]], *, most: int = 12) -> str:
    """Edges for a person: all of them, or the first few and how many in all."""
    if not edges:
        return "none"
    shown = ", ".join(_edge((e[0], e[1])) for e in edges[:most])
    return shown if len(edges) <= most else f"{shown}, ... ({len(edges)} in all)"


def _analysis(part: Any, curtain: Any, sensorless: bool, min_range_deg: float) -> dict[str, Any]:
    """Everything but the plan, as plain data (the ``--json`` document's body)."""
    from planning.mechanics.push import (
        EdgeClass,
        metastable_edges,
        push_align,
        push_diameter_period_deg,
    )
    from planning.orienting.build import readings, sensed_symmetry_shift
    from planning.orienting.classify import classify_part

    pa = push_align(part)
    rd = readings(pa, curtain)
    states = [
        {
            "index": k,
            "edge": list(e),
            "theta_deg": float(pa.theta_deg[k]),
            "diameter_mm": float(pa.diameter_mm[k]),
            "reading": [int(rd[k, 0]), int(rd[k, 1])],
            "resting_range_deg": [float(pa.resting_lo_deg[k]), float(pa.resting_hi_deg[k])],
        }
        for k, e in enumerate(pa.edges)
    ]
    by_class = {
        c: [list(e) for e, ec in zip(part.hull_edges, pa.edge_class, strict=True) if ec is c]
        for c in EdgeClass
    }
    cls = classify_part(part, None if sensorless else curtain)
    push_period = 360.0 * sensed_symmetry_shift(pa, None) / pa.n_states
    sensed = 360.0 * sensed_symmetry_shift(pa, curtain) / pa.n_states
    goal = None
    if part.goal_edge is not None:
        where = next((k for k, e in enumerate(pa.edges) if e == part.goal_edge), None)
        goal = {"edge": list(part.goal_edge), "state": where}
    return {
        "format": "celld.analysis/1",
        "part": part.name,
        "vertices": len(part.vertices),
        "hull_vertices": len(part.hull),
        "area_mm2": float(part.area_mm2),
        "com": [float(part.com[0]), float(part.com[1])],
        "com_given": bool(part.com_given),
        "curtain": {
            "beams": curtain.beams,
            "pitch_mm": curtain.pitch_mm,
            "first_beam_mm": curtain.first_beam_mm,
            "noise_mm": curtain.noise_mm,
        },
        "min_action_range_deg": float(min_range_deg),
        "mode": "sensorless" if sensorless else "sensor",
        "states": states,
        "unstable_edges": by_class[EdgeClass.UNSTABLE],
        "metastable_edges": by_class[EdgeClass.METASTABLE],
        "metastable": [
            {
                "edge": list(me.edge),
                "theta_deg": me.theta_deg,
                "roll_sign": me.roll_sign,
                "approach_deg": list(me.approach_deg),
                "rolls_to_state": me.state,
            }
            for me in metastable_edges(part)
        ],
        "goal": goal,
        "table_5_1": {
            "case": cls.case,
            "description": cls.description,
            "bound": cls.bound_formula,
            "bound_operations": cls.bound_operations,
            "bound_actions": cls.bound_actions,
            "n": cls.n,
            "m": cls.m,
            "p": cls.p,
            "summary": cls.summary(),
        },
        "symmetry": {
            "push_period_deg": push_period,
            "push_diameter_period_deg": push_diameter_period_deg(part),
            "sensed_push_diameter_period_deg": sensed,
            "up_to_symmetry": (push_period if sensorless else sensed) < 360.0,
        },
    }


def _render(a: dict[str, Any]) -> list[str]:
    """The text report of an analysis (everything but the plan)."""
    c = a["curtain"]
    lines = [
        f"part {a['part']!r}: {a['vertices']} vertices ({a['hull_vertices']} on the convex "
        f"hull), area {a['area_mm2']:.1f} mm^2, centre of mass "
        f"({a['com'][0]:.3f}, {a['com'][1]:.3f}) mm" + (" (given)" if a["com_given"] else ""),
        f"curtain: {c['beams']} beams, pitch {c['pitch_mm']:g} mm, first beam "
        f"{c['first_beam_mm']:g} mm, noise {c['noise_mm']:g} mm; minimum action range "
        f"{a['min_action_range_deg']:g} deg",
        "",
        f"stable states ({len(a['states'])}):",
        "   #  edge       theta_deg  diameter_mm  reading  resting range (deg)   width_deg",
    ]
    for s in a["states"]:
        lo, hi = s["resting_range_deg"]
        lines.append(
            f"  {s['index']:2d}  {_edge(tuple(s['edge'])):9s}  {s['theta_deg']:9.3f}  "
            f"{s['diameter_mm']:11.3f}  {_fmt_range(tuple(s['reading'])):>7s}  "
            f"({lo:8.3f}, {hi:8.3f})   {hi - lo:9.3f}"
        )
    unstable = _edge_list(a["unstable_edges"])
    meta = _edge_list(a["metastable_edges"])
    lines.append(f"unstable edges: {unstable}")
    lines.append(
        f"metastable edges: {meta}"
        + (
            " (the centre of mass projects onto a vertex: never a resting state; the part is "
            "taken to roll on to the next stable edge, which a small perturbing turn after "
            "the catch ensures (thesis 5.2.1); a part that stays on one reads as a fault; "
            "better: move the centre of mass clearly inside or outside the edge)"
            if a["metastable_edges"]
            else ""
        )
    )
    narrow = [
        _edge(tuple(s["edge"]))
        for s in a["states"]
        if s["resting_range_deg"][1] - s["resting_range_deg"][0] < a["min_action_range_deg"]
    ]
    for me in a["metastable"]:
        to = a["states"][me["rolls_to_state"]]
        lo, hi = me["approach_deg"]
        lines.append(
            f"  metastable {_edge(tuple(me['edge']))} at {me['theta_deg']:.3f} deg: reached "
            f"from ({lo:.3f}, {hi:.3f}), rolls on "
            f"{'counter-clockwise' if me['roll_sign'] > 0 else 'clockwise'} to "
            f"{_edge(tuple(to['edge']))}"
        )
    if narrow:
        lines.append(
            "resting ranges narrower than the minimum action range (no action can aim at "
            f"them): {', '.join(narrow)}"
        )
    if a["goal"] is not None:
        g, where = a["goal"]["edge"], a["goal"]["state"]
        lines.append(
            f"goal edge {_edge(tuple(g))}: "
            + (
                f"stable state {where}"
                if where is not None
                else "NOT a stable edge (the part never rests on it)"
            )
        )
    lines.append("")
    t = a["table_5_1"]
    lines.append(("sensorless: " if a["mode"] == "sensorless" else "") + t["summary"])
    y = a["symmetry"]
    lines.append(
        f"symmetry: push function period {y['push_period_deg']:g} deg; push-diameter function "
        f"period {y['push_diameter_period_deg']:g} deg (as sensed by this curtain: "
        f"{y['sensed_push_diameter_period_deg']:g} deg)"
    )
    if y["up_to_symmetry"]:
        period = (
            y["push_period_deg"]
            if a["mode"] == "sensorless"
            else y["sensed_push_diameter_period_deg"]
        )
        lines.append(
            f"orientable only up to symmetry: states {period:g} deg apart cannot be told "
            "apart by any action" + ("" if a["mode"] == "sensorless" else " or reading")
        )
    else:
        lines.append("orientable uniquely (no symmetry)")
    return lines


def _qualify(args: argparse.Namespace, station: Any, pf: Any, trials: int
             ) -> tuple[dict[str, Any] | None, str]:
    """The part's qualification in the twin as the daemon runs it (:mod:`celld.qualify`:
    the plan the daemon runs, the station's [qualify] seed and min_success), as a
    status document and a line of text."""
    from dataclasses import replace

    from celld.cli.plan import PlanFailure, plan_for_station, planner_config
    from celld.qualify import QualifyJob, QualifySpec, qualification_status, run_qualification

    try:  # the daemon's plan: a toleranced part's class plan, not the nominal one
        plan = plan_for_station(station, [pf], planner=planner_config(args, station, [pf]))
    except PlanFailure as exc:
        return None, f"qualification in the twin: not run ({exc.message})"
    from celld.devices import twin_station_for

    config = replace(station.qualify, trials=trials)
    spec = QualifySpec(twin_station_for(station), station.sensor, trials, config.seed)
    print(f"celld analyze: qualifying the plan in the twin ({trials} trial(s), a few "
          "seconds each)...", file=sys.stderr)
    try:
        q = run_qualification(QualifyJob(spec, pf.part, plan))
    except ImportError as exc:  # drivers.twin.errors.TwinUnavailable: no MuJoCo
        return None, f"qualification in the twin: not run ({exc})"
    doc = qualification_status(pf.name, q, config)
    cycle = "-" if q.cycle_s is None else f"{q.cycle_s:.1f} s"
    verdict = ("passes" if doc is not None and doc["passed"] else
               "below: the daemon will not run it without an override")
    return doc, (f"qualification in the twin ({trials} trials, seed {config.seed}): "
                 f"{q.succeeded}/{q.trials} ({q.rate:.0%}), failures: {q.failure_text()}; "
                 f"mean cycle {cycle}; [qualify] min_success {config.min_success:g}: "
                 f"{verdict}")


def _cycle(station: Any, pf: Any, plan: Any) -> tuple[dict[str, Any], list[str]]:
    """The plan's cycle on the station (:mod:`planning.orienting.cycle`): the ``cycle``
    document and its text."""
    from celld.cyclemodel import controller_for, estimates_for
    from celld.devices import twin_station_for
    from planning.errors import PlanningError
    from planning.orienting.execution import NotExecutable, prepare_plan

    try:
        ex = prepare_plan(plan, [pf.part], station.sensor, station.geometry,
                          min_action_range_deg=station.planner.min_action_range_deg,
                          supports=twin_station_for(station).supports,
                          eject=station.station.eject)
        ctl = controller_for(station)
        est = estimates_for(station, ex, controller=ctl)[pf.part.name]
    except NotExecutable as exc:
        return {"error": str(exc)}, [f"cycle: the plan cannot run on this station: {exc}"]
    except PlanningError as exc:
        return {"error": str(exc)}, [f"cycle: not modelled: {exc}"]
    doc = est.to_dict()
    e, w, b = est.expected, est.worst, est.bound
    lines = [
        f"cycle on this station (model; stop sensors: {'yes' if ctl.stop_sensors else 'no'}, "
        f"eject {est.eject}; a cycle runs from one part's release to the next one's):",
        f"  expected {e.total_s:.1f} s ({e.parts_per_min:.2f} parts/min), worst "
        f"{w.total_s:.1f} s ({w.parts_per_min:.2f} parts/min), physical bound "
        f"{b.total_s:.1f} s ({b.parts_per_min:.2f} parts/min)",
        f"  {'phase':<10}{'expected':>10}{'worst':>10}{'bound':>10}   (s)",
    ]
    for name in e.phases_s:
        lines.append(f"  {name:<10}{e.phases_s[name]:>10.1f}{w.phases_s[name]:>10.1f}"
                     f"{b.phases_s[name]:>10.1f}")
    lines.append(f"  a reject (reject lane) takes up to {est.reject_s:.1f} s")
    return doc, lines


def run(args: argparse.Namespace) -> int:
    """Run ``celld analyze``; returns the exit code."""
    from celld.config import ConfigError, load_part, load_station, path_problem
    from planning.errors import PlanningError

    try:
        station = load_station(args.station, with_parts=False)
        pf = load_part(args.part)
    except ConfigError as exc:
        return _fail(1, str(exc))
    except OSError as exc:  # pragma: no cover - config reports missing files itself
        return _fail(1, f"{exc.filename}: {exc.strerror}")
    if args.qualify is not None and not 0 <= args.qualify <= 1000:
        return _fail(1, f"--qualify: expected a number of trials in 0..1000, got {args.qualify}")
    part, curtain, cfg = pf.part, station.sensor, station.planner

    algorithm: str | None = args.algorithm
    sensorless = bool(args.sensorless)
    if algorithm is None and not sensorless:
        algorithm = cfg.algorithm
    if algorithm in SENSORLESS_ALGORITHMS:
        sensorless = True
    elif sensorless and algorithm not in (None, *SENSORLESS_ALGORITHMS):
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
        problem = path_problem(args.out)
        if problem is not None:
            return _fail(1, f"--out {args.out!r}: {problem}")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            return _fail(1, f"--out {args.out}: cannot create the directory ({exc.strerror})")

    try:
        analysis = _analysis(part, curtain, sensorless, cfg.min_action_range_deg)
    except PlanningError as exc:
        return _fail(1, f"{pf.path}: {exc}")
    lines = _render(analysis)

    if pf.tolerance is not None:
        # The class of the part (thesis ch. 6): edge classification, reading ranges,
        # the class plan checked on sampled instances, and the largest vertex_mm that
        # still gets a plan (bisection, §6.11).
        from planning.orienting.uncertainty.analysis import tolerance_report

        lines += ["", "the stable states above are the nominal shape's; its class "
                  "([part.tolerance]):"]
        try:
            report = tolerance_report(
                part, curtain, vertex_mm=pf.tolerance[0], com_mm=pf.tolerance[1],
                sensorless=sensorless, goal=goal,
                min_action_range_deg=cfg.min_action_range_deg,
                max_action_deg=station.action_limit_deg,
            )
        except PlanningError as exc:
            lines.append(f"  the class cannot be planned for: {exc}")
            analysis["tolerance"] = {"error": str(exc)}
        else:
            text = report.render()
            lines += ["  " + ln for ln in text.splitlines()]
            analysis["tolerance"] = {"report": text}

    def emit(chunk: list[str]) -> None:
        # Text goes out as soon as it is known: planning a large part can take long.
        if not args.json:
            sys.stdout.write("\n".join(chunk) + "\n")
            sys.stdout.flush()

    emit(lines)
    plots_written: list[Path] = []
    if not args.no_plots:
        from celld import plots
        from planning.mechanics.push import push_align

        pa = push_align(part)
        stem = "".join(c if c.isalnum() or c in "-_." else "_" for c in part.name)
        plots_written = [
            plots.plot_part(pa, out / f"{stem}-part.png"),
            plots.plot_radius_function(pa, out / f"{stem}-radius.png"),
            plots.plot_push_function(pa, out / f"{stem}-push.png"),
            plots.plot_push_diameter_function(
                pa, out / f"{stem}-push-diameter.png", curtain=None if sensorless else curtain
            ),
        ]

    plan = None
    reason = None
    tail: list[str] = [""]
    if args.no_plan:
        tail.append("plan: not computed (--no-plan)")
    else:
        from celld.cli.plan import PlanFailure, plan_for_station, planner_config

        try:  # the nominal shape's plan, as `celld plan --nominal` makes it
            plan = plan_for_station(station, [pf], planner=planner_config(args, station, [pf]),
                                    nominal=True)
        except PlanFailure as exc:
            if exc.reason is None:
                return _fail(1, exc.message)
            reason = exc.reason
    if plan is not None:
        which = "nominal-shape plan" if pf.tolerance is not None else "plan"
        tail.append(
            f"{which} ({plan.mode}, {plan.algorithm}, goal {goal}): worst case "
            f"{plan.worst_case_actions} action{'' if plan.worst_case_actions == 1 else 's'}, "
            f"expected {plan.expected_actions:.2f}, "
            f"planned in {plan.planning_ms:.1f} ms"
        )
        tail.extend("  " + ln for ln in plan.render().splitlines())
        if not args.no_plots:
            from celld import plots

            plots_written.append(plots.plot_plan_tree(plan, out / f"{stem}-plan.png"))
    elif reason is not None:
        tail.append(f"no plan: {reason}")
    cycle: dict[str, Any] | None = None
    if plan is not None:
        cycle, text_lines = _cycle(station, pf, plan)
        tail += ["", *text_lines]
    qualification = None
    trials = station.qualify.trials if args.qualify is None else args.qualify
    if plan is not None and trials > 0:
        qualification, text = _qualify(args, station, pf, trials)
        tail += ["", text]
    if plots_written:
        tail += ["", "plots: " + ", ".join(str(p) for p in plots_written)]
    emit(tail)
    if args.json:
        analysis["qualification"] = qualification
        analysis["plots"] = [str(p) for p in plots_written]
        analysis["goal_mode"] = goal
        analysis["plan"] = None if plan is None else plan.to_dict()
        analysis["no_plan_reason"] = reason
        analysis["cycle"] = cycle
        sys.stdout.write(json.dumps(analysis, indent=2) + "\n")
    if reason is not None:
        return _fail(2, f"no plan: {reason}")
    return 0
