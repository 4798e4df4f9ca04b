"""``celld twin``: try parts' orienting plans in the MuJoCo physics twin.

::

    celld twin PART.toml [MORE_PARTS.toml ...] --station STATION.toml [--trials N]
               [--seed S] [--min-success R] [--sensorless] [--algorithm NAME]
               [--goal any|edge] [--plan PLAN.json] [--rrd PATH | --no-rrd] [--limits]
               [--json]

Plans each part exactly as ``celld plan`` and the daemon do
(:func:`celld.cli.plan.plan_for_station`: the station's ``[planner]``, its
``[fence].max_action_deg`` and workspace, the class plan of a toleranced part; options
given here override the ``[planner]`` table), or takes a ``celld.plan/1`` document with
``--plan`` (one part only), then runs it ``N`` times (default 20) in the twin from
seeded random initial orientations and positions along the fence, and prints per plan
step and overall how often it succeeded and how it failed, like the thesis's
experiments (§4.3: 21/21, 16/20). Every failed trial is recorded to a Rerun file
(default ``twin-failures-<part>.rrd`` in the current directory; never a viewer or
server). ``--limits`` also measures the primitives' limits (max tilt angle, Fig. 4.3;
largest belt speed for stable pushes, Fig. 4.7; catch time, App. A) and the guard band
around radius-function maxima, against their analytic values.

With several parts (a library) each part's table is followed by a per-part-type table
and a summary: success rate, failure kinds and mean cycle time (simulated seconds of a
successful trial) per part type and overall (:func:`celld.qualify.library_table`). A
part with no plan is reported and the others are still tried. ``--json`` prints one
``celld.twin/1`` document for one part; for several, a ``celld.twin-library/1``
document: ``{"format", "station", "trials", "seed", "min_success", "parts": [celld.twin/1
per part, in the order given; a part without a plan: {"format", "part", "plan": null,
"no_plan_reason"}], "summary": {"part_types", "trials", "succeeded", "success_rate",
"failures", "cycle_s", "min_success", "below", "no_plan"}}``. Each ``celld.twin/1``
document also has ``success_rate`` and ``cycle_s``.

The twin takes belt, fence and curtain from the station file, and its physical
extras (part thickness, belt friction, stop height, tilt angle, rolling pivot
circle...) from an optional ``[twin]`` table, validated with the rest of the file by
``celld.config`` into one :class:`drivers.twin.station.TwinStation`
(``celld.devices.twin_station_for``, the same object a ``[sim] world = "twin"`` station
runs on).

Exit codes: 0 every part's success rate is at least ``--min-success`` (default 1: every
trial succeeded); 1 bad input; 2 a part has no plan (with several parts, after the
others were tried); 3 some part's success rate lies below ``--min-success`` (the table
says which step failed and how).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from celld.cli.plan import ALGORITHMS
from celld.qualify import Qualification, library_summary, library_table, qualification_of

if TYPE_CHECKING:  # the planners are imported only when the command runs
    from celld.cli.plan import PlanFailure
    from celld.config import PartFile, StationFile
    from planning.orienting.plan import Plan

__all__ = ["add_arguments", "run"]

EXIT_TRIALS_FAILED = 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``celld twin``'s arguments to its subparser."""
    parser.add_argument("parts", nargs="+", metavar="PART.toml",
                        help="part file(s): several try a whole library")
    parser.add_argument("--station", required=True, metavar="STATION.toml",
                        help="station file (belt, fence, curtain, planner; optional [twin])")
    parser.add_argument("--trials", type=int, default=20, metavar="N",
                        help="number of trials (default 20)")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="seed of the initial poses (default 0)")
    parser.add_argument("--min-success", type=float, default=1.0, metavar="R",
                        help="exit 0 only when every part's success rate is at least R, "
                             "in [0, 1] (default 1: every trial)")
    parser.add_argument("--sensorless", action="store_true", default=None,
                        help="plan without the curtain")
    parser.add_argument("--algorithm", choices=ALGORITHMS, default=None)
    parser.add_argument("--goal", choices=("any", "edge"), default=None)
    parser.add_argument("--plan", metavar="PLAN.json", default=None,
                        help="run this celld.plan/1 document instead of planning")
    parser.add_argument("--rrd", metavar="PATH", default=None,
                        help="Rerun recording of the failed trials "
                             "(default twin-failures-<part>.rrd)")
    parser.add_argument("--no-rrd", action="store_true", help="do not record failures")
    parser.add_argument("--limits", action="store_true",
                        help="also measure the primitives' limits and the guard band")
    parser.add_argument("--guard-band", type=float, default=None, metavar="DEG",
                        help="guard band (deg) around resting-range limits for flagging "
                             "actions (default: measured with --limits, else 1.0)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary")


def _fail(code: int, message: str) -> int:
    print(f"celld twin: {message}", file=sys.stderr)
    return code


def _plan_of(args: argparse.Namespace, pf: PartFile, station: StationFile) -> Plan:
    """The part's plan: ``--plan``'s document, or the one the daemon runs
    (:func:`celld.cli.plan.plan_for_station`, the station's ``[fence].max_action_deg``
    and workspace included).

    Raises
    ------
    PlanFailure
    """
    from celld.cli.plan import PlanFailure, plan_for_station, planner_config

    if args.plan is None:
        return plan_for_station(station, [pf], planner=planner_config(args, station, [pf]))
    from planning.orienting.plan import Plan

    try:
        plan = Plan.from_json(Path(args.plan).read_bytes())
    except OSError as exc:
        raise PlanFailure(1, f"{args.plan}: cannot read: {exc.strerror}") from None
    except (ValueError, RecursionError) as exc:  # a NUL byte; not a plan; too deep
        raise PlanFailure(1, f"{args.plan!r}: not a usable celld.plan/1 file: {exc}"[:500]
                          ) from None
    names = (plan.part,) if isinstance(plan.part, str) else plan.part
    if pf.name not in names:
        raise PlanFailure(1, f"{args.plan}: the plan is for {list(names)}, "
                             f"not for part {pf.name!r}")
    return plan


def run(args: argparse.Namespace) -> int:
    """Run ``celld twin``; returns the exit code."""
    from celld.cli.plan import PlanFailure
    from celld.config import ConfigError, load_part, load_station, repeated_part_name
    from celld.devices import twin_station_for

    if args.trials < 1:
        return _fail(1, f"--trials: expected at least 1, got {args.trials}")
    if not 0.0 <= args.min_success <= 1.0:
        return _fail(1, f"--min-success: expected a rate in [0, 1], got {args.min_success:g}")
    if args.guard_band is not None and not args.guard_band >= 0:
        return _fail(1, f"--guard-band: expected a number >= 0, got {args.guard_band}")
    library = len(args.parts) > 1
    if library and args.plan is not None:
        return _fail(1, "--plan runs one plan: give one PART.toml with it")
    if library and args.rrd is not None:
        return _fail(1, "--rrd names one file: with several parts the failed trials go to "
                        "twin-failures-<part>.rrd each (or --no-rrd)")
    try:
        station = load_station(args.station, with_parts=False)
        files = [load_part(p) for p in args.parts]
        tstation = twin_station_for(station)
    except (ConfigError, ValueError) as exc:
        return _fail(1, str(exc))
    repeated = repeated_part_name(args.parts, files)
    if repeated is not None:
        return _fail(1, repeated)
    plans: dict[str, Plan | PlanFailure] = {}
    for pf in files:
        try:
            plans[pf.name] = _plan_of(args, pf, station)
        except PlanFailure as exc:
            if not library or exc.code != 2:  # bad input stops a library run too
                return _fail(2 if exc.code == 2 else 1, exc.message)
            print(f"celld twin: {pf.name}: {exc.message}", file=sys.stderr)
            plans[pf.name] = exc
    try:  # is MuJoCo there?
        importlib.import_module("drivers.twin.world")
    except ImportError as exc:  # drivers.twin.errors.TwinUnavailable: no MuJoCo
        return _fail(1, str(exc))

    docs: list[dict[str, Any]] = []
    rows: list[tuple[str, Qualification | str]] = []
    for pf in files:
        plan = plans[pf.name]
        if isinstance(plan, PlanFailure):
            rows.append((pf.name, plan.message))
            docs.append({"format": "celld.twin/1", "part": pf.name, "plan": None,
                         "no_plan_reason": plan.reason})
            continue
        doc, q = _run_part(args, pf, plan, station, tstation, label=pf.name if library else None)
        docs.append(doc)
        rows.append((pf.name, q))

    below = [n for n, q in rows if isinstance(q, Qualification)
             and q.rate < args.min_success]
    unplanned = [n for n, q in rows if not isinstance(q, Qualification)]
    if library:
        summary = library_summary(rows, min_success=args.min_success)
        if args.json:
            out = {"format": "celld.twin-library/1", "station": args.station,
                   "trials": args.trials, "seed": args.seed,
                   "min_success": args.min_success, "parts": docs, "summary": summary}
            sys.stdout.write(json.dumps(out, indent=2) + "\n")
        else:
            sys.stdout.write(library_table(rows, min_success=args.min_success) + "\n")
    elif args.json:
        sys.stdout.write(json.dumps(docs[0], indent=2) + "\n")
    if unplanned:
        return 2
    return EXIT_TRIALS_FAILED if below else 0


def _run_part(args: argparse.Namespace, pf: PartFile, plan: Plan, station: StationFile,
              tstation: Any, *, label: str | None) -> tuple[dict[str, Any], Qualification]:
    """Run one part's trials; print its table (text mode); its celld.twin/1 document
    and its qualification record."""
    from drivers.twin.experiments.trials import (
        DEFAULT_GUARD_BAND_DEG,
        flag_plan_actions,
        run_plan_trials,
        station_motions,
    )
    from drivers.twin.world import TwinWorld

    part = pf.part
    world = TwinWorld(part, tstation, seed=args.seed)
    record = not args.no_rrd
    prefix = f"{label}: " if label else ""

    def progress(r: Any) -> None:
        where = "at the goal" if r.failed_step is None else f"at step {r.failed_step}"
        what = "ok" if r.success else f"FAILED: {r.failure} {where}"
        print(f"celld twin: {prefix}trial {r.index + 1}/{args.trials}: theta0 "
              f"{r.theta0_deg:6.1f} deg: {what} [{r.wall_s:.1f} s]", file=sys.stderr)

    # the daemon's motions (tilt angles and speeds per step), checked on this station
    motions = station_motions(plan, part, station.sensor, tstation,
                              min_action_range_deg=station.planner.min_action_range_deg)
    summary = run_plan_trials(part, plan, world, station.sensor, trials=args.trials,
                              seed=args.seed, keep_failed_traces=record,
                              progress=None if args.json else progress, motions=motions)
    q = qualification_of(summary)
    failed = [r for r in summary.results if not r.success]
    rrd_path: str | None = None
    if failed and record:
        rrd_path = args.rrd or f"twin-failures-{part.name}.rrd"
        _record_failures(rrd_path, part, tstation, failed)
    report = None
    if args.limits:
        from drivers.twin.experiments.measure import check_limits

        print("celld twin: measuring the primitives' limits and the guard band "
              "(a few minutes)...", file=sys.stderr)
        report = check_limits(part, tstation, seed=args.seed)

    band = args.guard_band
    if band is None:
        band = report.guard_band_deg if report is not None else DEFAULT_GUARD_BAND_DEG
    flags = flag_plan_actions(plan, band)

    doc = _summary_json(summary, rrd_path, report)
    doc["success_rate"] = round(q.rate, 4)
    doc["cycle_s"] = q.cycle_s
    doc["guard_band_deg"] = band
    doc["actions"] = [
        {"path": f.path, "action_deg": f.action_deg, "range_deg": list(f.range_deg),
         "margin_deg": round(f.margin_deg, 4), "flagged": f.flagged} for f in flags
    ]
    if not args.json:
        sys.stdout.write(summary.table() + "\n")
        if rrd_path:
            sys.stdout.write(f"  failed trials recorded to {rrd_path}\n")
        if report is not None:
            sys.stdout.write(report.table() + "\n")
        flagged = [f for f in flags if f.flagged]
        if flags:
            sys.stdout.write(
                f"  guard band {band:.2f} deg: {len(flagged)} of {len(flags)} action(s) lie "
                "within it of their range's ends"
                + ("".join(f"\n    {f.path}: {f.action_deg:+.2f} deg in "
                           f"({f.range_deg[0]:+.2f}, {f.range_deg[1]:+.2f}), margin "
                           f"{f.margin_deg:.2f} deg" for f in flagged))
                + f"\n  ([planner] min_action_range_deg >= {2 * band:.2f} keeps plans out "
                "of the band)\n")
    return doc, q


def _summary_json(summary: Any, rrd_path: str | None, report: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "format": "celld.twin/1",
        "part": summary.part,
        "mode": summary.plan.mode,
        "algorithm": summary.plan.algorithm,
        "trials": len(summary.results),
        "seed": summary.seed,
        "succeeded": summary.successes,
        "failures": dict(summary.failures()),
        "steps": [
            {"depth": d, "actions_deg": list(a), "tried": n, "succeeded": ok}
            for d, a, n, ok in summary.per_depth()
        ],
        "wall_s": round(sum(r.wall_s for r in summary.results), 3),
        "sim_s": round(sum(r.sim_s for r in summary.results), 3),
        "rrd": rrd_path,
        "results": [
            {"theta0_deg": round(r.theta0_deg, 3), "x0_mm": round(r.x0_mm, 3),
             "success": r.success, "failure": r.failure, "failed_step": r.failed_step}
            for r in summary.results
        ],
    }
    if report is not None:
        doc["limits"] = {
            "tilt": [{"theta_deg": t, "side": s, "analytic_still_deg": a,
                      "analytic_tilting_deg": m, "twin_deg": w}
                     for t, s, a, m, w in report.tilt],
            "push": [{"theta_deg": t, "alpha_deg": al, "analytic_mm_s": a, "twin_mm_s": w}
                     for t, al, a, w in report.push],
            "guard_band_deg": report.guard_band_deg,
        }
    return doc


def _record_failures(path: str, part: Any, station: Any, failed: list[Any]) -> None:
    """Write every failed trial to a Rerun file: fence, stops and part outline over
    simulated time, one entity tree per trial. File sink only (no viewer, no server)."""
    import math

    import numpy as np
    import rerun as rr

    from drivers.twin.mjcf import part_body

    rec = rr.RecordingStream("celld_twin")
    rec.save(path)
    hull = part_body(part, station).hull_mm
    stop_h = station.stop_height_mm
    # Fence face and stops in the fence frame (relative to the pivot).
    left, right = station.left_mm, station.right_mm
    face = np.array([[left, 0.0], [right, 0.0]])
    stops = [np.array([[x, 0.0], [x, stop_h]]) for x in (left, right)]
    for r in failed:
        root = f"trial_{r.index:03d}"
        where = f"step {r.failed_step}" if r.failed_step is not None else "goal"
        rec.set_time("sim_time", duration=0.0)
        rec.log(f"{root}/log", rr.TextLog(
            f"trial {r.index}: {r.failure} at {where}; start theta {r.theta0_deg:.2f} deg, "
            f"x {r.x0_mm:.1f} mm", level="WARN"))
        for s in r.steps:
            if s.failure:
                rec.log(f"{root}/log", rr.TextLog(
                    f"depth {s.depth}: action {s.action_deg}, from {s.from_deg}, expected "
                    f"{s.expected_deg:.2f}, got {s.theta_deg:.2f} ({s.failure})", level="WARN"))
        for t in r.trace:
            rec.set_time("sim_time", duration=t.time_s)
            c, s_ = math.cos(math.radians(t.fence_deg)), math.sin(math.radians(t.fence_deg))
            rot = np.array([[c, -s_], [s_, c]])
            origin = np.array([t.fence_x_mm, t.fence_y_mm])
            rec.log(f"{root}/fence", rr.LineStrips2D(
                [face @ rot.T + origin] + [st @ rot.T + origin for st in stops],
                colors=[[90, 160, 255], [255, 80, 80], [255, 80, 80]]))
            if t.part_present:
                cp, sp = math.cos(math.radians(t.theta_deg)), math.sin(math.radians(t.theta_deg))
                pts = hull @ np.array([[cp, -sp], [sp, cp]]).T + np.array([t.x_mm, t.y_mm])
                rec.log(f"{root}/part", rr.LineStrips2D([np.vstack([pts, pts[:1]])],
                                                         colors=[[240, 200, 60]]))
    rec.flush()
