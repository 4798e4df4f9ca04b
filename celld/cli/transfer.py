"""``celld transfer``: the parts transfer planners of the thesis.

::

    celld transfer pose PART.toml --start X,Y,THETA --goal X,Y,THETA
                        [--objective distance|time] [--json] [--plot FILE.png]
    celld transfer 1joc PART.toml --station STATION.toml --start I,J,R --goal I,J,R [--json]
                        [--twin [--trials N] [--seed S]]

``pose`` (thesis ch. 2) plans linear normal pushes by a fence in the open plane that take
the part's centre of mass and orientation from the start pose to the goal pose (mm, deg,
the frames of the plan contract); ``--plot`` draws the plan like the thesis's Fig. 2.1.
``1joc`` (ch. 3) plans jogs and turns of the station's fence over the belt that take the part
from one configuration to another: ``I,J`` a stable hull edge (i then j counter-clockwise,
indices into the part file's vertices) flush on the fence at 0 deg, ``R`` the distance (mm)
from the pivot to vertex i. Station parameters come from ``[belt] speed_mm_s, width_mm``,
``[fence] length_mm, pivot_mm, pivot_along_mm, push_speed_dps, drop_speed_dps, friction``
(:meth:`OneJocStation.from_geometry`: the fence from the pivot to its right stop, all of
it without ``pivot_along_mm``; the
belt's edges in the pivot's frame less the planners' 2 mm margin) and the optional
``[onejoc] min_stable_radius_mm`` (estimated per edge when absent). A start or goal on
the fence but off the belt is "no plan" (exit 2) naming the belt edge it passes.

Both print the plan as text, or with ``--json`` the ``celld.pose-plan/1`` /
``celld.1joc-plan/1`` document on stdout; both plans have been executed by the planners'
simulators before they are printed.

``--twin`` (1JOC only) then runs the plan ``N`` times in the MuJoCo twin of the station
(:mod:`drivers.twin.experiments.onejoc`) and prints per trial the final edge and radius
error and a summary, or with ``--json`` one ``celld.1joc-twin/1`` document (README); exit
3 when a trial does not end on the goal edge.

Exit codes: 0 plan printed; 1 bad input (the message names the file or flag, the key and
what was expected); 2 no plan exists (one line on stderr saying why).

Pose plan JSON (poses: centre of mass in mm, theta in degrees in [0, 360), the frames of
the plan contract: a part point p is at ``R(theta) (p - com) + (x, y)``)::

    {"format": "celld.pose-plan/1", "part": NAME, "start": [X, Y, THETA],
     "goal": [X, Y, THETA],
     "pushes": [{"kind": "translate"|"reorient", "edge": [i, j], "push_dir_deg": FLOAT,
                 "distance_mm": FLOAT, "pose_after": [X, Y, THETA]}, ...],
     "total_distance_mm": FLOAT, "execution_time_s": FLOAT}

``push_dir_deg`` is the world direction the fence moves in; ``edge`` the stable edge pushed
on (flush on the fence at the end of the push); ``distance_mm`` the distance the fence moves
in contact with the part (each push starts ``--push-offset-mm`` away from the part, part of
the set-up time); ``execution_time_s = kd * total_distance_mm + kp * pushes`` (§2.5).

1JOC plan JSON (a configuration: fence at 0 deg along +x from the pivot at the origin,
belt x > 0 drifting toward -y, edge i->j flush on the fence with i nearer the pivot, r the
pivot-to-vertex-i distance)::

    {"format": "celld.1joc-plan/1", "part": NAME,
     "start": {"edge": [i, j], "r_mm": R}, "goal": {"edge": [i, j], "r_mm": R},
     "steps": [{"kind": "jog", "angle_deg": A, "edge_after": [i, j], "r_after_mm": R}
             | {"kind": "turn", "raise_deg": P, "drop_deg": Q, "edge_after": [k, l],
                "r_after_mm": R}, ...],
     "stages": INT, "time_s": FLOAT,
     "sensitivity": [{"stage": N, "dr_dr": F, "dr_draise_mm_per_deg": F,
                      "dr_ddrop_mm_per_deg": F}, ...]}

A jog with A > 0 raises the fence to A and drops it to 0 (r becomes r cos A); with A < 0 it
lowers the fence to A and raises it back (r becomes r / cos A). A turn raises the fence to
P (0 <= P < 90) with the part, drops it to Q (-90 < Q <= 0) releasing the part, which
drifts with the belt onto the fence with edge k->l flush, and raises the fence back to 0
with the part. ``time_s`` is the executor's time (stable pushes at ``push_speed_dps``, drops
at ``drop_speed_dps``, drifts and settling at the belt speed). ``sensitivity`` (thesis
§3.5, eqs. 3.19-3.21, one entry per turn) is an addition to the issue's contract: how much
the radius after each turn moves per mm of radius before it and per degree of fence
angle error.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, NoReturn

if TYPE_CHECKING:  # the planners are imported only when a command runs
    from planning.part import Part
    from planning.transfer.onejoc.model import OneJocStation
    from planning.transfer.onejoc.planner import OneJocPlan
    from planning.transfer.pose.planner import PosePlan

from celld.cli import Parser

__all__ = ["add_arguments", "run"]


class _Parser(Parser):
    """Usage errors are bad input: exit 1 (argparse's own default, 2, means "no plan")."""

    def error(self, message: str) -> NoReturn:
        self.print_usage(sys.stderr)
        self.exit(1, f"{self.prog}: error: {message}\n")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``celld transfer``'s subcommands to its subparser."""
    sub = parser.add_subparsers(dest="transfer", metavar="PLANNER", parser_class=_Parser)
    sub.required = True
    pose = sub.add_parser("pose", help="posing parts by pushing (thesis ch. 2)",
                          description="plan linear normal pushes from a start to a goal pose")
    pose.add_argument("part", metavar="PART.toml", help="part file")
    pose.add_argument("--start", required=True, metavar="X,Y,THETA",
                      help="start pose: centre of mass (mm) and orientation (deg)")
    pose.add_argument("--goal", required=True, metavar="X,Y,THETA", help="goal pose")
    pose.add_argument("--objective", choices=("distance", "time"), default="distance",
                      help="minimise total push distance (LP) or execution time (MIP)")
    pose.add_argument("--json", action="store_true", help="print the celld.pose-plan/1 JSON")
    pose.add_argument("--plot", metavar="FILE.png", help="draw the plan (like Fig. 2.1)")
    pose.add_argument("--margin-deg", type=float, default=7.0,
                      help="margin below the maximum reorient angle (default 7)")
    pose.add_argument("--safety-factor", type=float, default=1.15,
                      help="factor on Peshkin distances (default 1.15)")
    pose.add_argument("--push-offset-mm", type=float, default=30.0,
                      help="fence start distance from the part (default 30)")
    pose.add_argument("--kd", type=float, default=0.025, metavar="S_PER_MM",
                      help="time per mm pushed (default 0.025)")
    pose.add_argument("--kp", type=float, default=3.0, metavar="S_PER_PUSH",
                      help="set-up time per push (default 3)")
    pose.add_argument("--solver", choices=("osqp", "highs", "two-push"), default="osqp",
                      help="solver of the distance LP (default osqp; the others cross-check)")
    joc = sub.add_parser("1joc", help="the one-joint robot over a conveyor (thesis ch. 3)",
                         description="plan jogs and turns between two fence configurations")
    joc.add_argument("part", metavar="PART.toml", help="part file")
    joc.add_argument("--station", required=True, metavar="STATION.toml",
                     help="station file ([belt], [fence], optional [onejoc])")
    joc.add_argument("--start", required=True, metavar="I,J,R",
                     help="start: edge i,j on the fence and radius r (mm) of vertex i")
    joc.add_argument("--goal", required=True, metavar="I,J,R", help="goal configuration")
    joc.add_argument("--json", action="store_true", help="print the celld.1joc-plan/1 JSON")
    joc.add_argument("--max-sensitivity", type=float, default=None, metavar="MM_PER_DEG",
                     help="bound every turn's radius sensitivity to fence angle errors "
                          "(3.20, 3.21); default: no bound, as in the thesis")
    joc.add_argument("--plot", metavar="FILE.png",
                     help="draw the plan: the part at the start, at each turn and at the goal")
    joc.add_argument("--twin", action="store_true",
                     help="also run the plan in the MuJoCo twin of the station (needs "
                          "[fence].pivot_along_mm = 0) and report the final edge and radius "
                          "error per trial")
    joc.add_argument("--trials", type=int, default=3, metavar="N",
                     help="twin trials (default 3; seeded SEED, SEED+1, ...)")
    joc.add_argument("--seed", type=int, default=0, help="seed of the first twin trial")


def _fail(code: int, message: str) -> int:
    print(f"celld transfer: {message}", file=sys.stderr)
    return code


class _BadInput(Exception):
    pass


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Send file descriptor 1 to stderr while planning.

    HiGHS (under ``scipy.optimize.milp``) occasionally prints diagnostics straight to the
    C-level stdout, which would corrupt ``--json`` output.
    """
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # pragma: no cover - no fd 1 (embedded interpreter)
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _numbers(flag: str, text: str, what: str) -> list[float]:
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise _BadInput(f"{flag}: expected {what} (three comma-separated numbers), got {text!r}")
    return values


def _config(flag: str, text: str) -> tuple[tuple[int, int], float]:
    i, j, r = _numbers(flag, text, "I,J,R")
    if not (i.is_integer() and j.is_integer() and i >= 0 and j >= 0):
        raise _BadInput(
            f"{flag}: expected I,J,R with vertex indices I, J >= 0 (integers), got {text!r}"
        )
    return (int(i), int(j)), r


def run(args: argparse.Namespace) -> int:
    """Run ``celld transfer pose`` or ``celld transfer 1joc``."""
    from celld.config import ConfigError, load_part, path_problem

    problem = path_problem(args.plot) if getattr(args, "plot", None) else None
    if problem is not None:
        return _fail(1, f"--plot {args.plot!r}: {problem}")
    try:
        part_file = load_part(args.part)
    except ConfigError as exc:
        return _fail(1, str(exc))
    except OSError as exc:  # pragma: no cover - load_part reports missing files itself
        return _fail(1, f"{args.part}: {exc.strerror}")
    try:
        if args.transfer == "pose":
            return _run_pose(args, part_file.part)
        return _run_onejoc(args, part_file.part)
    except _BadInput as exc:
        return _fail(1, str(exc))
    except BrokenPipeError:  # e.g. piped into head: not an error of ours
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


def _run_pose(args: argparse.Namespace, part: Part) -> int:
    from planning.errors import InvalidParameters, NoPlanExists, PlanningError
    from planning.transfer.pose.planner import PoseParameters, plan_pose

    start = _numbers("--start", args.start, "X,Y,THETA")
    goal = _numbers("--goal", args.goal, "X,Y,THETA")
    try:
        params = PoseParameters(
            margin_deg=args.margin_deg, safety_factor=args.safety_factor,
            push_offset_mm=args.push_offset_mm, k_d_s_per_mm=args.kd, k_p_s_per_push=args.kp,
            solver=args.solver,
        )
    except InvalidParameters as exc:
        return _fail(1, f"bad option: {exc}")
    try:
        with _stdout_to_stderr():
            plan = plan_pose(part, start, goal, objective=args.objective, params=params)
    except NoPlanExists as exc:
        return _fail(2, f"no plan: {exc.reason}")
    except PlanningError as exc:
        return _fail(1, str(exc))
    if plan.solver_gap is not None and plan.solver_gap > 1e-6 * max(1.0, plan.total_distance_mm):
        print(f"celld transfer: warning: the solvers disagree by {plan.solver_gap:.3g} on this "
              f"plan's program", file=sys.stderr)
    if args.plot:
        try:
            _plot_pose(part, plan, args.plot, params.push_offset_mm)
        except (OSError, ValueError) as exc:  # ValueError: a path open() refuses
            why = getattr(exc, "strerror", None) or exc
            return _fail(1, f"{args.plot}: cannot write the plot ({why})")
    if args.json:
        print(json.dumps(plan.to_json(), indent=2))
    else:
        print(plan.describe())
    return 0


def _plot_pose(part: Part, plan: PosePlan, path: str, offset_mm: float) -> None:
    """Draw the plan like the thesis's Fig. 2.1: the part at each pose, fences and pushes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from planning.mechanics.contact import rotation_matrix
    from planning.transfer.pose.pushes import unit

    def outline(pose: tuple[float, float, float]) -> Any:
        return (part.vertices - part.com) @ rotation_matrix(pose[2]).T + np.array(pose[:2])

    def hull(pose: tuple[float, float, float]) -> Any:
        return (part.hull_points - part.com) @ rotation_matrix(pose[2]).T + np.array(pose[:2])

    fig, ax = plt.subplots(figsize=(8, 8))
    poses = [plan.start] + [p.pose_after for p in plan.pushes]
    size = part.size_mm
    for n, pose in enumerate(poses):
        pts = outline(pose)
        closed = np.vstack([pts, pts[:1]])
        if n == 0:
            ax.fill(pts[:, 0], pts[:, 1], color="0.75", zorder=1)
        ax.plot(closed[:, 0], closed[:, 1], color="k" if n in (0, len(poses) - 1) else "0.45",
                lw=1.4 if n in (0, len(poses) - 1) else 0.9, zorder=2)
        ax.plot(*pose[:2], "k.", ms=4, zorder=3)
        ax.annotate(str(n), pose[:2], textcoords="offset points", xytext=(4, 4), fontsize=8)
    gp = outline(plan.goal)
    gc = np.vstack([gp, gp[:1]])
    ax.plot(gc[:, 0], gc[:, 1], "k--", lw=1.0, zorder=2)
    for n, push in enumerate(plan.pushes):
        before = poses[n]
        u = unit(push.push_dir_deg)
        perp = np.array([-u[1], u[0]])
        h = hull(before)
        d = h @ u
        contact = h[int(np.argmin(d))]
        # Fence at first contact (solid) and where the push starts (push offset, faint).
        half = 0.8 * size
        styles: tuple[tuple[float, dict[str, Any]], ...] = (
            (0.0, {"color": "k", "lw": 3.0}),
            (-offset_mm, {"color": "0.6", "lw": 1.0, "ls": ":"}),
        )
        for shift, style in styles:
            c = contact + shift * u
            seg = np.array([c - half * perp, c + half * perp])
            ax.plot(seg[:, 0], seg[:, 1], zorder=4, **style)
        length = min(push.distance_mm, 1.5 * size)
        ax.annotate("", xy=contact + length * u, xytext=contact,
                    arrowprops=dict(arrowstyle="->", lw=1.2, color="tab:red"), zorder=5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(
        f"{plan.part}: pose plan, {len(plan.pushes)} pushes, {plan.total_distance_mm:.0f} mm, "
        f"{plan.execution_time_s:.1f} s ({plan.objective})\n"
        f"start ({plan.start[2]:.1f} deg, {plan.start[0]:.1f}, {plan.start[1]:.1f}) -> "
        f"goal ({plan.goal[2]:.1f} deg, {plan.goal[0]:.1f}, {plan.goal[1]:.1f}), dashed"
    )
    ax.grid(True, lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _run_onejoc(args: argparse.Namespace, part: Part) -> int:
    from celld.config import ConfigError, load_station
    from planning.errors import InvalidParameters, NoPlanExists, PlanningError
    from planning.mechanics.station import StationGeometry
    from planning.transfer.onejoc.model import OneJocStation
    from planning.transfer.onejoc.planner import plan_onejoc

    start = _config("--start", args.start)
    goal = _config("--goal", args.goal)
    try:
        st = load_station(args.station, with_parts=False)
    except ConfigError as exc:
        return _fail(1, str(exc))
    if args.twin:
        problem = _twin_problem(args, st)
        if problem is not None:
            return _fail(1, problem)
    msr = st.onejoc.min_stable_radius_mm
    if msr is not None and not isinstance(msr, (int, float)):
        hull = set(part.hull_edges)
        for edge in msr:
            if edge not in hull:
                return _fail(1, f"{args.station}: [onejoc].min_stable_radius_mm.\"{edge[0]},"
                                f"{edge[1]}\": edge [{edge[0]}, {edge[1]}] is not a convex-hull "
                                f"edge of part {part.name!r} taken counter-clockwise; hull "
                                f"edges are {sorted(hull)}")
    try:
        station = OneJocStation.from_geometry(StationGeometry(st.belt, st.fence),
                                              min_stable_radius_mm=msr)
    except InvalidParameters as exc:
        return _fail(1, f"{args.station}: {exc}")
    try:
        with _stdout_to_stderr():
            plan = plan_onejoc(part, station, start, goal,
                               max_sensitivity_mm_per_deg=args.max_sensitivity)
    except NoPlanExists as exc:
        return _fail(2, f"no plan: {exc.reason}")
    except InvalidParameters as exc:
        text = str(exc)
        for which in ("start", "goal"):
            if text.startswith(f"{which}: "):
                return _fail(1, f"--{which} {getattr(args, which)}: {text[len(which) + 2:]}")
        return _fail(1, text)
    except PlanningError as exc:
        return _fail(1, str(exc))
    if getattr(args, "plot", None):
        try:
            _plot_onejoc(part, station, plan, args.plot)
        except (OSError, ValueError) as exc:  # ValueError: a path open() refuses
            why = getattr(exc, "strerror", None) or exc
            return _fail(1, f"{args.plot}: cannot write the plot ({why})")
    if args.twin:
        return _twin_onejoc(args, st, part, plan)
    if args.json:
        print(json.dumps(plan.to_json(), indent=2))
    else:
        print(plan.describe())
    return 0


def _twin_problem(args: argparse.Namespace, st: Any) -> str | None:
    """Why ``--twin`` cannot run the station's 1JOC, or None (checked before planning)."""
    if args.trials < 1:
        return f"--trials: expected at least 1, got {args.trials}"
    if st.fence.pivot_along_mm != 0.0:
        return (f"{args.station}: [fence].pivot_along_mm: --twin runs a 1JOC, whose pivot is "
                f"at the fence's left end: expected 0, got {st.fence.pivot_along_mm!r}")
    return None


def _twin_onejoc(args: argparse.Namespace, st: Any, part: Part, plan: OneJocPlan) -> int:
    """``--twin``: run the plan in the twin; exit 3 when a trial misses the goal edge."""
    from celld.devices import twin_station_for

    tstation = twin_station_for(st)
    try:
        from drivers.twin.experiments.onejoc import run_onejoc_trials
    except ImportError as exc:  # drivers.twin.errors.TwinUnavailable: no MuJoCo
        return _fail(1, str(exc))

    def progress(t: Any) -> None:
        what = "ok" if t.ok else f"FAILED: {t.failure}"
        print(f"celld transfer: twin trial {t.index + 1}/{args.trials}: {what} "
              f"[{t.wall_s:.1f} s]", file=sys.stderr)

    doc = plan.to_json()
    trials = run_onejoc_trials(tstation, part, doc, trials=args.trials,
                               seed=args.seed, progress=None if args.json else progress)
    if args.json:
        print(json.dumps({"format": "celld.1joc-twin/1", "plan": doc, **trials.to_json()},
                         indent=2))
    else:
        print(plan.describe())
        print(trials.table())
    return 0 if trials.on_goal_edge == len(trials.trials) else 3


def _plot_onejoc(part: Part, station: OneJocStation, plan: OneJocPlan, path: str) -> None:
    """Draw a 1JOC plan: belt, fence, the part at the start, each turn's raise and landing,
    and the goal (after the jogs)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from planning.mechanics.contact import rotation_matrix
    from planning.transfer.onejoc.simulate import execute_onejoc_plan

    run = execute_onejoc_plan(part, station, plan.start[0], plan.start[1], plan.steps)
    length = station.fence_length_mm

    def outline(pose: tuple[float, float, float]) -> Any:
        pts = (part.vertices - part.com) @ rotation_matrix(pose[2]).T + np.array(pose[:2])
        return np.vstack([pts, pts[:1]])

    def fence(angle: float, **style: Any) -> None:
        t = np.radians(angle)
        ax.plot([0, length * np.cos(t)], [0, length * np.sin(t)], **style)

    fig, ax = plt.subplots(figsize=(8, 8))
    ax.axvspan(0, length * 1.1, color="0.93", zorder=0)
    ax.annotate("", xy=(length * 1.02, -0.35 * length), xytext=(length * 1.02, -0.15 * length),
                arrowprops=dict(arrowstyle="->", color="0.4"))
    ax.text(length * 1.03, -0.25 * length, "belt", color="0.4", fontsize=8)
    fence(0.0, color="k", lw=3)
    start = outline(run.start_pose)
    ax.fill(start[:, 0], start[:, 1], color="0.7", zorder=2)
    turn_no = 0
    for step in run.steps:
        if step.kind != "turn":
            continue
        turn_no += 1
        (up, raised), (down, landed), (_, back) = step.snapshots
        fence(up, color="tab:blue", lw=1.2, ls="--")
        fence(down, color="tab:red", lw=1.2, ls="--")
        for pose, color in ((raised, "tab:blue"), (landed, "tab:red"), (back, "k")):
            o = outline(pose)
            ax.plot(o[:, 0], o[:, 1], color=color, lw=0.9, zorder=3)
        ax.annotate(f"turn {turn_no}: {up:.1f} / {down:.1f} deg", raised[:2], fontsize=8,
                    color="tab:blue")
    final = run.steps[-1].snapshots[-1][1] if run.steps else run.start_pose
    o = outline(final)
    ax.plot(o[:, 0], o[:, 1], color="k", lw=2.0, zorder=4)
    ax.plot([0], [0], "ko")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    (es, rs), (eg, rg) = plan.start, plan.goal
    ax.set_title(f"{plan.part}: 1JOC plan, {plan.stages} turn(s), {len(plan.steps)} steps, "
                 f"{plan.time_s:.1f} s\nstart edge {list(es)} r = {rs:.1f} mm (filled) -> "
                 f"goal edge {list(eg)} r = {rg:.1f} mm (bold)")
    ax.grid(True, lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
