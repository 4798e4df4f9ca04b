"""The Pose Planner (thesis ch. 2): move a part from a start pose to a goal pose by pushing.

Plans are sequences of linear normal pushes (:mod:`planning.transfer.pose.pushes`). For every stable
edge and both rotation directions the planner chooses the intermediate orientations with
the angle-eating heuristic (step angle = maximum reorient angle less the margin angle,
§2.2.4), sets up the pose vector equation (§2.3.1) with translation pushes on every stable
edge at every orientation, and solves it (:mod:`planning.transfer.pose.lp`):

* ``objective="distance"``: the LP of §2.3.2 (total push distance), solved with OSQP and
  cross-checked against HiGHS and the exact two-push enumeration; a disagreement is
  logged and recorded in the plan (``solver_gap``);
* ``objective="time"``: the MIP of §2.5 (``k_d`` s/mm, ``k_p`` s/push), solved with
  ``scipy.optimize.milp`` and cross-checked against the polynomial "at most two
  translation pushes" algorithm.

When start and goal orientations agree a translation-only plan is tried too, and full
turns (360 deg) are tried when it fails. A uni-stable part turned by exactly 180 deg may
have no CW or CCW plan (§2.4): then *singularity plans* are tried, with one reorient in
the opposite direction first (by the smaller step angle of the edge). If that fails too
(never seen; kept for completeness on degenerate inputs) a further 360 deg is added. The
best plan over all candidates is returned, after it has been executed push by push by the
exact simulator (:func:`planning.transfer.pose.simulate.simulate_pose_plan`).

Poses are ``(x_mm, y_mm, theta_deg)``: the centre of mass and the orientation (a part point
p is at ``R(theta) (p - com) + (x, y)``). Push distances are the distances the fence moves
in contact with the part; each push starts ``push_offset_mm`` away from the part (thesis:
30 mm, to absorb pose errors), a fence approach that does not move the part and belongs to
the set-up time of the push. Execution time is the thesis's (§2.5)

    execution_time_s = k_d * total_distance_mm + k_p * pushes.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from planning.errors import InvalidParameters, InvalidPlan, NoPlanExists
from planning.mechanics.contact import rotation_matrix
from planning.mechanics.peshkin import SAFETY_FACTOR
from planning.part import Part
from planning.transfer.pose.lp import (
    PushLP,
    PushSolution,
    is_feasible,
    solve_distance_lp,
    solve_time_mip,
    solve_two_push,
    time_objective,
)
from planning.transfer.pose.pushes import (
    MARGIN_DEG,
    PartClass,
    PushEdge,
    part_class,
    reorient_peshkin_mm,
    reorient_sequence,
    stable_push_edges,
    step_angle_deg,
)
from planning.transfer.pose.simulate import simulate_pose_plan

__all__ = [
    "MILP_MAX_BINARIES",
    "POSE_PLAN_FORMAT",
    "PoseCandidate",
    "PoseParameters",
    "PosePlan",
    "PosePush",
    "plan_pose",
    "pose_candidates",
    "pose_program",
]

log = logging.getLogger(__name__)

#: The ``format`` of a pose plan's JSON.
POSE_PLAN_FORMAT = "celld.pose-plan/1"

_ANGLE_EPS_DEG = 1e-9

#: Largest number of binary variables the "auto" time solver gives to milp.
MILP_MAX_BINARIES = 300


@dataclass(frozen=True, slots=True)
class PoseParameters:
    """Knobs of the pose planner (defaults: the thesis's values, §2.5-2.6).

    Attributes
    ----------
    margin_deg : float
        Step angle = maximum reorient angle less this (7 deg).
    safety_factor : float
        Reorient pushes are at least this times the Peshkin distance (1.15).
    push_offset_mm : float
        Distance from the part at which each push starts (30 mm); part of the set-up time
        ``k_p``, it does not enter the programs (plots draw it).
    k_d_s_per_mm : float
        Time per mm pushed (0.025 s/mm: a fence speed of 40 mm/s).
    k_p_s_per_push : float
        Set-up time per push (3 s).
    solver : {"osqp", "highs", "two-push"}
        Solver of the distance LP.
    time_solver : {"auto", "milp", "two-push"}
        Solver of the time MIP. "auto": ``milp`` up to ``MILP_MAX_BINARIES`` translation
        pushes, beyond that the exact two-push algorithm (branch and cut on thousands of
        binaries takes seconds; the enumeration is exact and O(k^2)).
    cross_check : bool
        Also solve every program with the other solvers and record the largest
        disagreement of their objectives (``PosePlan.solver_gap``).
    max_reorients : int
        Reorient sequences longer than this are not tried (an edge whose maximum reorient
        angle is tiny, e.g. between nearly collinear vertices, would need millions).
    """

    margin_deg: float = MARGIN_DEG
    safety_factor: float = SAFETY_FACTOR
    push_offset_mm: float = 30.0
    k_d_s_per_mm: float = 0.025
    k_p_s_per_push: float = 3.0
    solver: str = "osqp"
    time_solver: str = "auto"
    cross_check: bool = True
    max_reorients: int = 2000

    def __post_init__(self) -> None:
        for name, lo in (("margin_deg", 0.0), ("push_offset_mm", 0.0), ("k_p_s_per_push", 0.0)):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= lo):
                raise InvalidParameters(f"{name}: expected a finite number >= {lo}, got {v!r}")
        if not (math.isfinite(self.safety_factor) and self.safety_factor >= 1.0):
            raise InvalidParameters(
                f"safety_factor: expected a number >= 1, got {self.safety_factor!r}"
            )
        if not (math.isfinite(self.k_d_s_per_mm) and self.k_d_s_per_mm > 0.0):
            raise InvalidParameters(
                f"k_d_s_per_mm: expected a number > 0, got {self.k_d_s_per_mm!r}"
            )
        if not (isinstance(self.max_reorients, int) and self.max_reorients >= 1):
            raise InvalidParameters(
                f"max_reorients: expected an integer >= 1, got {self.max_reorients!r}"
            )
        if self.solver not in ("osqp", "highs", "two-push"):
            raise InvalidParameters(
                f"solver: expected 'osqp', 'highs' or 'two-push', got {self.solver!r}"
            )
        if self.time_solver not in ("auto", "milp", "two-push"):
            raise InvalidParameters(
                f"time_solver: expected 'auto', 'milp' or 'two-push', got {self.time_solver!r}"
            )


@dataclass(frozen=True, slots=True)
class PosePush:
    """One push of a pose plan.

    Attributes
    ----------
    kind : {"translate", "reorient"}
    edge : (int, int)
        The stable edge pushed on (flush on the fence at the end of the push).
    push_dir_deg : float
        World direction of the fence's motion, deg, [0, 360).
    distance_mm : float
        Distance the fence moves in contact with the part.
    pose_after : (float, float, float)
        ``(x_mm, y_mm, theta_deg)`` after the push, theta in [0, 360).
    rotation_deg : float
        Signed rotation of the part (counter-clockwise positive; 0 for translations).
    min_distance_mm : float
        Peshkin distance times the safety factor (0 for translations).
    """

    kind: str
    edge: tuple[int, int]
    push_dir_deg: float
    distance_mm: float
    pose_after: tuple[float, float, float]
    rotation_deg: float = 0.0
    min_distance_mm: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "edge": list(self.edge),
            "push_dir_deg": self.push_dir_deg,
            "distance_mm": self.distance_mm,
            "pose_after": list(self.pose_after),
        }


@dataclass(frozen=True, slots=True)
class PoseCandidate:
    """A reorient sequence the planner tries.

    Attributes
    ----------
    strategy : str
        "translation", "cw", "ccw", "cw-singularity", "ccw-singularity" (with "+360"
        appended when a full extra turn was added).
    edge : PushEdge or None
        The stable edge reoriented on (None for translation-only).
    angles_deg : tuple of float
        Signed reorient angles in order (negative: clockwise).
    """

    strategy: str
    edge: PushEdge | None
    angles_deg: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class PosePlan:
    """A pose plan and how it was found.

    Attributes
    ----------
    part : str
    start, goal : (float, float, float)
        ``(x_mm, y_mm, theta_deg)``, theta in [0, 360).
    pushes : tuple of PosePush
    total_distance_mm : float
    execution_time_s : float
        ``k_d * total_distance_mm + k_p * pushes`` (§2.5).
    objective : {"distance", "time"}
    strategy : str
        The winning candidate's strategy (see :class:`PoseCandidate`).
    reorient_edge : (int, int) or None
    part_class : PartClass
    solver : str
    solver_gap : float or None
        Largest difference between the objectives the cross-check solvers found for the
        winning candidate (None without cross-check).
    candidates : int
        Number of reorient sequences with a feasible program.
    planning_ms : float
    """

    part: str
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    pushes: tuple[PosePush, ...]
    total_distance_mm: float
    execution_time_s: float
    objective: str
    strategy: str
    reorient_edge: tuple[int, int] | None
    part_class: PartClass
    solver: str
    solver_gap: float | None = None
    candidates: int = 0
    planning_ms: float = field(default=0.0, compare=False)

    def to_json(self) -> dict[str, Any]:
        """The ``celld.pose-plan/1`` JSON object."""
        return {
            "format": POSE_PLAN_FORMAT,
            "part": self.part,
            "start": list(self.start),
            "goal": list(self.goal),
            "pushes": [p.to_json() for p in self.pushes],
            "total_distance_mm": self.total_distance_mm,
            "execution_time_s": self.execution_time_s,
        }

    def describe(self) -> str:
        """A text rendering a person can read."""
        lines = [
            f"pose plan for {self.part!r} ({self.part_class.value}): "
            f"[{_fmt_pose(self.start)}] -> [{_fmt_pose(self.goal)}]",
            f"  strategy {self.strategy}"
            + (f" on edge {list(self.reorient_edge)}" if self.reorient_edge else "")
            + f", objective {self.objective}, solver {self.solver}"
            + ("" if self.solver_gap is None else f" (cross-check gap {self.solver_gap:.1e})"),
        ]
        for n, p in enumerate(self.pushes, 1):
            turn = f", turns {p.rotation_deg:+.2f} deg" if p.kind == "reorient" else ""
            lines.append(
                f"  {n:2d}. {p.kind:9s} edge {list(p.edge)} along {p.push_dir_deg:7.2f} deg "
                f"for {p.distance_mm:8.2f} mm{turn} -> [{_fmt_pose(p.pose_after)}]"
            )
        lines.append(
            f"  {len(self.pushes)} pushes, {self.total_distance_mm:.2f} mm, "
            f"{self.execution_time_s:.2f} s"
        )
        return "\n".join(lines)


def _fmt_pose(p: tuple[float, float, float]) -> str:
    return f"{p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}"


def _norm_pose(p: Sequence[float], what: str) -> tuple[float, float, float]:
    if len(p) != 3:
        raise InvalidParameters(f"{what}: expected (x_mm, y_mm, theta_deg), got {list(p)!r}")
    x, y, th = (float(v) for v in p)
    if not all(math.isfinite(v) for v in (x, y, th)):
        raise InvalidParameters(f"{what}: expected finite numbers, got {list(p)!r}")
    return (x, y, th % 360.0)


def _ccw_delta(a_deg: float, b_deg: float) -> float:
    """Counter-clockwise turn from a to b, deg, [0, 360); 0 within the angle epsilon."""
    d = (b_deg - a_deg) % 360.0
    return 0.0 if d < _ANGLE_EPS_DEG or d > 360.0 - _ANGLE_EPS_DEG else d


def _sequence(
    edge: PushEdge, direction: str, total: float, params: PoseParameters
) -> list[float] | None:
    """Signed reorient angles, or None when longer than ``params.max_reorients``."""
    step = step_angle_deg(edge.max_deg(direction), params.margin_deg)
    if total / step > params.max_reorients:
        return None
    sign = -1.0 if direction == "cw" else 1.0
    return [sign * a for a in reorient_sequence(total, step)]


def pose_candidates(
    part: Part,
    start_theta_deg: float,
    goal_theta_deg: float,
    params: PoseParameters | None = None,
    *,
    stage: int = 0,
) -> list[PoseCandidate]:
    """Reorient sequences the planner tries, by stage.

    Stage 0: translation-only (equal orientations), CW and CCW per stable edge (a full turn
    when the orientations are equal). Stage 1: the singularity plans of §2.4. Stage 2:
    stage 0 plus a full extra turn.
    """
    params = params or PoseParameters()
    edges = stable_push_edges(part)
    ccw = _ccw_delta(start_theta_deg, goal_theta_deg)
    cw = 0.0 if ccw == 0.0 else 360.0 - ccw
    out: list[PoseCandidate] = []
    if stage == 0 and ccw == 0.0:
        out.append(PoseCandidate("translation", None, ()))
    extra = 360.0 if stage == 2 else 0.0
    for e in edges:
        if stage in (0, 2):
            for direction, total in (("cw", cw), ("ccw", ccw)):
                t = total + extra if total > 0.0 else 360.0 + extra
                name = direction + ("+360" if stage == 2 else "")
                seq = _sequence(e, direction, t, params)
                if seq is not None:
                    out.append(PoseCandidate(name, e, tuple(seq)))
        elif stage == 1:
            sigma = min(
                step_angle_deg(e.cw_max_deg, params.margin_deg),
                step_angle_deg(e.ccw_max_deg, params.margin_deg),
            )
            for direction, total in (("cw", cw), ("ccw", ccw)):
                back = sigma if direction == "cw" else -sigma
                main = _sequence(e, direction, (total if total > 0.0 else 360.0) + sigma, params)
                if main is not None:
                    out.append(PoseCandidate(f"{direction}-singularity", e, (back, *main)))
    return out


@dataclass(frozen=True, slots=True, eq=False)
class _Program:
    lp: PushLP
    # Per variable: ("t", orientation index, edge) or ("r", reorient index (1-based), edge).
    layout: tuple[tuple[str, int, PushEdge], ...]
    thetas: tuple[float, ...]
    com_shift: tuple[tuple[float, float], ...]  # c_i for i = 1..r
    min_mm: tuple[float, ...]  # Peshkin x safety for i = 1..r


def _build_program(
    part: Part,
    start: tuple[float, float, float],
    goal: tuple[float, float, float],
    cand: PoseCandidate,
    params: PoseParameters,
) -> _Program:
    edges = stable_push_edges(part)
    thetas = [start[2]]
    for a in cand.angles_deg:
        thetas.append(thetas[-1] + a)
    th = np.asarray(thetas)
    normals = np.array([e.normal_deg for e in edges])
    grid = np.radians(th[:, None] + normals[None, :]).ravel()  # orientation-major
    n_t = len(grid)
    layout: list[tuple[str, int, PushEdge]] = [
        ("t", i, e) for i in range(len(thetas)) for e in edges
    ]
    shifts: list[tuple[float, float]] = []
    mins: list[float] = []
    total_shift = np.zeros(2)
    r_dirs: list[float] = []
    peshkin: dict[tuple[str, float], float] = {}
    for i, a in enumerate(cand.angles_deg, 1):
        assert cand.edge is not None
        e = cand.edge
        direction = "cw" if a < 0.0 else "ccw"
        v = part.vertices[e.pivot(direction)] - part.com
        c = (rotation_matrix(thetas[i - 1]) - rotation_matrix(thetas[i])) @ v
        total_shift += c
        shifts.append((float(c[0]), float(c[1])))
        key = (direction, abs(a))
        if key not in peshkin:
            peshkin[key] = reorient_peshkin_mm(
                part, e, direction, abs(a), safety_factor=params.safety_factor
            )
        mins.append(peshkin[key])
        r_dirs.append(math.radians(e.normal_deg + thetas[i]))
        layout.append(("r", i, e))
    ang = np.concatenate([grid, np.asarray(r_dirs)])
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    lower = np.concatenate([np.zeros(n_t), np.asarray(mins)])
    trans = np.concatenate([np.ones(n_t, dtype=bool), np.zeros(len(mins), dtype=bool)])
    target = np.array([goal[0] - start[0], goal[1] - start[1]]) - total_shift
    lp = PushLP(directions=dirs, lower_mm=lower, translation=trans, target_mm=target)
    return _Program(lp, tuple(layout), tuple(thetas), tuple(shifts), tuple(mins))


def pose_program(
    part: Part,
    start: Sequence[float],
    goal: Sequence[float],
    candidate: PoseCandidate,
    params: PoseParameters | None = None,
) -> PushLP:
    """The pose vector equation (§2.3.1) of one candidate reorient sequence, as a PushLP."""
    s = _norm_pose(start, "start")
    g = _norm_pose(goal, "goal")
    return _build_program(part, s, g, candidate, params or PoseParameters()).lp


def _solve(
    prog: _Program, objective: str, params: PoseParameters
) -> tuple[PushSolution, float | None] | None:
    lp = prog.lp
    if not is_feasible(lp):
        return None
    k_d = params.k_d_s_per_mm
    k_p = params.k_p_s_per_push
    n_bin = int(np.count_nonzero(lp.translation))
    if objective == "distance":
        sol = (
            solve_two_push(lp)
            if params.solver == "two-push"
            else solve_distance_lp(lp, solver=params.solver)
        )
        if sol is None:  # a solver's infeasibility test disagrees with the exact one
            log.warning("%s found a pose LP infeasible that the exact cone test finds "
                        "feasible; using the two-push algorithm", params.solver)
            sol = solve_two_push(lp)
            assert sol is not None
        others: tuple[str, ...] = ("osqp", "highs", "two-push")
    else:
        sol = (
            solve_two_push(lp, k_d=k_d, k_p=k_p)
            if params.time_solver == "two-push"
            or (params.time_solver == "auto" and n_bin > MILP_MAX_BINARIES)
            else solve_time_mip(lp, k_d=k_d, k_p=k_p)
        )
        if sol is None:
            log.warning("milp found a pose MIP infeasible that the exact cone test finds "
                        "feasible; using the two-push algorithm")
            sol = solve_two_push(lp, k_d=k_d, k_p=k_p)
            assert sol is not None
        others = ("milp", "two-push") if n_bin <= MILP_MAX_BINARIES else ("two-push",)
    gap: float | None = None
    if params.cross_check:
        gap = 0.0
        for name in others:
            if sol.solver.split("+")[0] == name:
                continue
            if objective == "distance":
                other = (
                    solve_two_push(lp) if name == "two-push" else solve_distance_lp(lp, solver=name)
                )
            else:
                other = (
                    solve_two_push(lp, k_d=k_d, k_p=k_p)
                    if name == "two-push"
                    else solve_time_mip(lp, k_d=k_d, k_p=k_p)
                )
            if other is None:
                gap = math.inf
                log.warning("pose program: %s says infeasible, %s solved it", name, sol.solver)
                continue
            d = abs(other.objective - sol.objective)
            if d > 1e-6 * max(1.0, abs(sol.objective)):
                log.warning(
                    "pose program: %s and %s disagree: objectives %.9g and %.9g",
                    sol.solver, name, sol.objective, other.objective,
                )
            gap = max(gap, d)
    return sol, gap


def _lower_bound(prog: _Program, objective: str, k_d: float, k_p: float) -> float:
    forced = float(np.sum(prog.min_mm))
    if objective == "distance":
        return forced
    return k_d * forced + k_p * len(prog.min_mm)


def _pushes(prog: _Program, sol: PushSolution, start: tuple[float, float, float]) -> list[PosePush]:
    lp = prog.lp
    scale = max(1.0, float(np.abs(lp.target_mm).max()))
    pos = np.array(start[:2], dtype=np.float64)
    out: list[PosePush] = []
    n_orient = len(prog.thetas)
    by_orient: list[list[int]] = [[] for _ in range(n_orient)]
    reorient_var: dict[int, int] = {}
    for k, (kind, i, _e) in enumerate(prog.layout):
        if kind == "t":
            by_orient[i].append(k)
        else:
            reorient_var[i] = k
    for i in range(n_orient):
        th = prog.thetas[i]
        for k in by_orient[i]:
            x = float(sol.x_mm[k])
            if x <= 1e-9 * scale:
                continue
            e = prog.layout[k][2]
            pos = pos + x * lp.directions[k]
            out.append(PosePush(
                kind="translate", edge=e.edge, push_dir_deg=(e.normal_deg + th) % 360.0,
                distance_mm=x, pose_after=(float(pos[0]), float(pos[1]), th % 360.0),
            ))
        if i + 1 < n_orient:
            k = reorient_var[i + 1]
            e = prog.layout[k][2]
            b = float(sol.x_mm[k])
            th1 = prog.thetas[i + 1]
            pos = pos + np.array(prog.com_shift[i]) + b * lp.directions[k]
            out.append(PosePush(
                kind="reorient", edge=e.edge, push_dir_deg=(e.normal_deg + th1) % 360.0,
                distance_mm=b, pose_after=(float(pos[0]), float(pos[1]), th1 % 360.0),
                rotation_deg=th1 - th, min_distance_mm=prog.min_mm[i],
            ))
    return out


def plan_pose(
    part: Part,
    start: Sequence[float],
    goal: Sequence[float],
    *,
    objective: Literal["distance", "time"] | str = "distance",
    params: PoseParameters | None = None,
) -> PosePlan:
    """Plan pushes that move ``part`` from ``start`` to ``goal``.

    Parameters
    ----------
    part : Part
    start, goal : (x_mm, y_mm, theta_deg)
        Poses of the centre of mass and orientation.
    objective : {"distance", "time"}, keyword-only
        Minimise the total push distance (LP, §2.3.2) or the execution time (MIP, §2.5).
    params : PoseParameters, keyword-only, optional

    Returns
    -------
    PosePlan
        Already executed by the exact push simulator and found to reach the goal.

    Raises
    ------
    InvalidParameters
        Bad poses, objective or parameters.
    NoPlanExists
        Never for a valid part (the planner is complete, §2.4.1); kept for safety.
    """
    t0 = time.perf_counter()
    params = params or PoseParameters()
    if objective not in ("distance", "time"):
        raise InvalidParameters(f"objective: expected 'distance' or 'time', got {objective!r}")
    s = _norm_pose(start, "start")
    g = _norm_pose(goal, "goal")
    k_d = params.k_d_s_per_mm
    k_p = params.k_p_s_per_push
    best: tuple[float, PoseCandidate, _Program, PushSolution] | None = None
    feasible = 0
    no_check = dataclasses.replace(params, cross_check=False)
    for stage in (0, 1, 2):
        cands = pose_candidates(part, s[2], g[2], params, stage=stage)
        progs = [_build_program(part, s, g, cand, params) for cand in cands]
        # Branch and bound: the forced part of the reorient pushes bounds a candidate's
        # objective from below, so candidates are solved cheapest bound first and skipped
        # once the bound reaches the best plan (exact: never prunes a better plan).
        bounds = [_lower_bound(prog, objective, k_d, k_p) for prog in progs]
        for n in np.argsort(bounds, kind="stable"):
            if best is not None and bounds[n] >= best[0] - 1e-9 * max(1.0, abs(best[0])):
                break
            prog, cand = progs[n], cands[n]
            solved = _solve(prog, objective, no_check)
            if solved is None:
                continue
            feasible += 1
            sol, _gap = solved
            score = sol.objective if objective == "distance" else time_objective(
                prog.lp, sol.x_mm, k_d=k_d, k_p=k_p
            )
            if best is None or score < best[0] - 1e-9 * max(1.0, abs(score)):
                best = (score, cand, prog, sol)
        if best is not None:
            break
    if best is None:
        widest = max(
            (max(e.cw_max_deg, e.ccw_max_deg) for e in stable_push_edges(part)), default=0.0
        )
        raise NoPlanExists(
            f"part {part.name!r}: no push sequence of at most {params.max_reorients} "
            f"reorients reaches the goal pose (the largest maximum reorient angle of its "
            f"stable edges is {widest:.3g} deg)"
        )
    gap: float | None = None
    if params.cross_check:
        checked = _solve(best[2], objective, params)
        assert checked is not None
        gap = checked[1]
    _score, cand, prog, sol = best
    pushes = _pushes(prog, sol, s)
    total = float(sum(p.distance_mm for p in pushes))
    exec_s = k_d * total + k_p * len(pushes)
    try:
        simulate_pose_plan(part, s, g, pushes)
    except InvalidPlan as exc:
        raise InvalidPlan(
            f"part {part.name!r}: the planned pushes fail in simulation: {exc}"
        ) from exc
    return PosePlan(
        part=part.name,
        start=s,
        goal=g,
        pushes=tuple(pushes),
        total_distance_mm=total,
        execution_time_s=float(exec_s),
        objective=objective,
        strategy=cand.strategy,
        reorient_edge=cand.edge.edge if cand.edge is not None else None,
        part_class=part_class(part),
        solver=sol.solver,
        solver_gap=gap,
        candidates=feasible,
        planning_ms=(time.perf_counter() - t0) * 1e3,
    )
