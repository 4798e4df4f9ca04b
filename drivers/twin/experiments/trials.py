"""Orienting plans run in the twin from random initial poses, step by step.

A trial runs the plan with the one plan executor (:func:`drivers.executor.run_plan`) on
a :class:`~drivers.twin.plant.TwinPlant` wrapped around the given world: catch, then at
each node read the curtain (the twin's part height through the station's curtain
model) and take the branch that holds the reading, then either stop at the goal or
apply the action -- tilt to the stop the push starts from, stable push through the
action, release, catch -- and go on. At the goal the part is tilted to the right
stop (the plan's final tilt, §4.2) and taken off the belt; with motions for
``[station] eject = "release"`` it is released instead (the goal's swing, at once or
after a short tilt) and judged by how it leaves (:func:`release_failure`).

Each step is judged against the push function *from the twin's own state before the
step* (``planning.mechanics.push.catch(part, theta + alpha)``), so a table says which
step failed and how, as in the thesis's experiments (§4.3: 21/21 and 16/20; the
8-gon's failures came from tilts). Failure kinds:

``tilt-turned``      the part turned more than ``turn_tol_deg`` during a tilt
``push-turned``      the part turned relative to the fence during a stable push
``wrong-edge``       a catch ended on a stable edge the push function did not predict
                     (``near-limit`` when theta + alpha was within the guard band of a
                     resting-range limit, where the outcome can go either way)
``no-settle``        a catch did not settle within its timeout
``unexpected-reading`` the curtain reading matched no branch of the plan node
``wrong-goal``       the plan ended but the part is not on the goal edge
``release-turned``   a released part left downstream turned by more than
                     ``TURN_TOL_DEG`` from its orientation on the fence
``lost``             the part left the belt (or a released part did not leave
                     downstream)
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from drivers.executor import PlanStep, run_plan
from drivers.primitives import EjectResult, TiltResult
from drivers.twin.plant import TwinPlant
from drivers.twin.station import TwinStation
from drivers.twin.world import TraceSample, TwinWorld
from drivers.world import PartState
from planning.mechanics import limits
from planning.mechanics import push as mechanics
from planning.orienting.execution import ExecutablePlan, prepare_plan
from planning.orienting.plan import Act, Goal, Node, Plan
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = [
    "DEFAULT_GUARD_BAND_DEG",
    "ActionFlag",
    "StepRecord",
    "TrialResult",
    "TrialSummary",
    "flag_plan_actions",
    "limit_distance_deg",
    "release_failure",
    "run_plan_trial",
    "run_plan_trials",
    "safe_tilt_deg",
    "station_motions",
]

#: Width (deg) either side of a resting-range limit inside which the twin's catch
#: outcome is uncertain (measured with ``celld twin --guard-band``, issue 7: about
#: 0.7 deg at 20 mm/s).
DEFAULT_GUARD_BAND_DEG = 1.0
#: A turn (deg) of the part relative to the fence above this fails a tilt or push.
TURN_TOL_DEG = 2.0
#: Resting orientations closer than this (deg) to a stable orientation are on that edge.
EDGE_TOL_DEG = 2.0


def _wrap180(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def limit_distance_deg(part: Part, theta_deg: float) -> float:
    """Angular distance (deg) from ``theta_deg`` to the nearest resting-range limit
    (a radius-function maximum: where a catch's outcome changes)."""
    lim = mechanics.resting_ranges(part)[:, 0]
    return float(np.min(np.abs((theta_deg - lim + 180.0) % 360.0 - 180.0)))


def _state_of(part: Part, theta_deg: float) -> int | None:
    """Index of the stable orientation the twin's resting ``theta_deg`` is on, or None."""
    st = mechanics.stable_orientations(part)
    d = np.abs((theta_deg - st + 180.0) % 360.0 - 180.0)
    k = int(np.argmin(d))
    return k if d[k] <= EDGE_TOL_DEG else None


@dataclass(frozen=True, slots=True)
class StepRecord:
    """One step of a trial: the initial catch (``depth`` 0) or an action and its catch.

    Attributes
    ----------
    depth : int
        0 for the first catch, k for the k-th action.
    action_deg : float or None
    reading : int or None
        Curtain reading taken before choosing the branch (None: sensorless).
    from_deg : float or None
        The twin's resting orientation before the action.
    expected_deg : float
        Resting orientation the push function predicts from the twin's own state.
    theta_deg : float
        The twin's resting orientation after the step's catch, [0, 360).
    limit_distance_deg : float
        Distance of the catch's start (theta + alpha) from the nearest resting-range
        limit; small values are the guard band where the outcome is uncertain.
    tilt_turn_deg, push_slip_deg : float
        The part's largest turn relative to the fence in the tilt and the push.
    slid_off_stop : bool
        The part slid along the fence away from the stop during the push.
    catch_time_s : float
        Simulated time the catch needed to settle.
    failure : str or None
    """

    depth: int
    action_deg: float | None
    reading: int | None
    from_deg: float | None
    expected_deg: float
    theta_deg: float
    limit_distance_deg: float
    tilt_turn_deg: float = 0.0
    push_slip_deg: float = 0.0
    slid_off_stop: bool = False
    catch_time_s: float = 0.0
    failure: str | None = None

    @property
    def ok(self) -> bool:
        return self.failure is None


@dataclass(frozen=True, slots=True)
class TrialResult:
    """One run of a plan from one initial pose."""

    index: int
    theta0_deg: float
    x0_mm: float
    steps: tuple[StepRecord, ...]
    success: bool
    failure: str | None
    final_theta_deg: float | None
    final_tilt_turn_deg: float
    sim_s: float
    wall_s: float
    trace: tuple[TraceSample, ...] = field(default=(), repr=False)

    @property
    def failed_step(self) -> int | None:
        for s in self.steps:
            if not s.ok:
                return s.depth
        return None


@dataclass(frozen=True, slots=True)
class ActionFlag:
    """One action of a plan and how far it is from the ends of its action range.

    ``margin_deg`` is the distance from the action to the nearer end of the range of
    actions with the same outcome (where theta + alpha meets a resting-range limit);
    ``flagged`` when that is within the twin's guard band, where the outcome can go
    either way. ``path`` names the action: branch indices from the root.
    """

    path: str
    action_deg: float
    range_deg: tuple[float, float]
    margin_deg: float
    flagged: bool


def flag_plan_actions(plan: Plan, band_deg: float) -> tuple[ActionFlag, ...]:
    """Every action of ``plan`` whose range is known (plans straight from a planner
    carry it; JSON documents do not), with its margin against ``band_deg``.

    A planner's ``min_action_range_deg`` of at least twice the band keeps every
    representative action (the middle of its range) out of the band."""
    out: list[ActionFlag] = []

    def walk(node: Node, path: str) -> None:
        for k, b in enumerate(node.branches):
            step = b.then
            if isinstance(step, Act):
                here = f"{path}/{k}"
                if step.range_deg is not None:
                    lo, hi = step.range_deg
                    m = min(step.action_deg - lo, hi - step.action_deg)
                    out.append(ActionFlag(here, step.action_deg, (lo, hi), m, m < band_deg))
                walk(step.next, here)

    walk(plan.root, "root")
    return tuple(out)


def station_motions(plan: Plan, part: Part, curtain: Curtain, station: TwinStation, *,
                    min_action_range_deg: float) -> ExecutablePlan:
    """The motions the daemon executes for ``plan`` on this station
    (:func:`planning.orienting.execution.prepare_plan`: every tilt's angle and speed)."""
    return prepare_plan(plan, [part], curtain, station.geometry,
                        min_action_range_deg=min_action_range_deg, supports=station.supports,
                        eject=plan.eject)


def safe_tilt_deg(part: Part, side: str, station: TwinStation, *, factor: float = 0.9) -> float:
    """Tilt angle (deg) for tilts to the ``side`` stop: the station's ``tilt_deg``, or
    less where some stable state of the part would turn at the stop mid-tilt
    (``factor`` times the smallest :func:`planning.mechanics.limits.max_tilt_moving_deg`
    over the part's stable states; §4.2.2: "the tilt angle is computed for the set of
    possible part orientations"), but at least 5 degrees."""
    lim = min(limits.max_tilt_moving_deg(part, float(th), side, station.geometry,
                                         supports=station.supports)
              for th in mechanics.stable_orientations(part))
    return max(5.0, min(station.tilt_deg, factor * lim))


def _goal_reached(part: Part, plan: Plan, goal: Goal, theta_deg: float) -> bool:
    d = abs(_wrap180(theta_deg - goal.theta_deg))
    if d <= EDGE_TOL_DEG:
        return True
    period = plan.symmetry_period_deg
    if period:
        k = (theta_deg - goal.theta_deg) / period
        return abs(k - round(k)) * period <= EDGE_TOL_DEG
    return False


def run_plan_trial(
    world: TwinWorld,
    plan: Plan,
    curtain: Curtain | None,
    *,
    theta0_deg: float,
    x0_mm: float,
    index: int = 0,
    guard_band_deg: float = DEFAULT_GUARD_BAND_DEG,
    keep_trace: bool = False,
    tilt_deg: dict[str, float] | None = None,
    motions: ExecutablePlan | None = None,
) -> TrialResult:
    """Run ``plan`` once in ``world`` from the part at ``theta0_deg`` above the fence.

    The world is reset first. ``curtain`` is needed for sensor-based plans.
    ``motions`` (:func:`planning.orienting.execution.prepare_plan` on the station) gives
    every tilt's angle and speed as the daemon executes them; without it, ``tilt_deg``
    gives the tilt angle per side (``{"right": .., "left": ..}``), default
    :func:`safe_tilt_deg` for each side, at the station's tilt speed.
    """
    if plan.mode == "sensor" and curtain is None:
        raise ValueError("a sensor-based plan needs the station's curtain")
    part = world.part
    if tilt_deg is None:
        tilt_deg = {side: safe_tilt_deg(part, side, world.station) for side in ("right", "left")}
    wall0 = time.perf_counter()
    world.reset()
    world.trace_every_s = 0.05 if keep_trace else 0.0
    # A release is judged by how the part leaves: the plant lets it pass the fence.
    release = motions is not None and motions.eject == "release"
    plant = TwinPlant(world.station, curtain, world=world, spawn_distance_mm=2.0,
                      exit_downstream=release)
    plant.feed(part, theta_deg=theta0_deg, x_mm=x0_mm)
    records: list[StepRecord] = []

    def judge(step: PlanStep) -> str | None:
        c = step.catch
        if step.action is None:
            expected = float(mechanics.catch(part, theta0_deg))
            # The first catch starts from an unknown pose: only failing to settle fails it.
            fail = None if c.settled else "no-settle"
            records.append(StepRecord(
                depth=0, action_deg=None, reading=None, from_deg=None, expected_deg=expected,
                theta_deg=c.theta_deg, limit_distance_deg=limit_distance_deg(part, theta0_deg),
                catch_time_s=c.settle_time_s, failure=fail,
            ))
            return fail
        a = step.action
        assert step.from_theta_deg is not None
        start = step.from_theta_deg + a.alpha_deg
        expected = float(mechanics.catch(part, start))
        if abs(a.tilt.rotated_deg) > TURN_TOL_DEG:
            fail = "tilt-turned"
        elif a.push.max_slip_deg > TURN_TOL_DEG:
            fail = "push-turned"
        elif not c.settled:
            fail = "no-settle"
        else:
            got = _state_of(part, c.theta_deg)
            fail = None
            if got is None or got != _state_of(part, expected):
                fail = "near-limit" if limit_distance_deg(part, start) < guard_band_deg \
                    else "wrong-edge"
        records.append(StepRecord(
            depth=step.depth, action_deg=a.alpha_deg, reading=step.reading,
            from_deg=step.from_theta_deg, expected_deg=expected, theta_deg=c.theta_deg,
            limit_distance_deg=limit_distance_deg(part, start),
            tilt_turn_deg=a.tilt.rotated_deg, push_slip_deg=a.push.max_slip_deg,
            slid_off_stop=a.push.left_stop, catch_time_s=c.settle_time_s, failure=fail,
        ))
        return fail

    def judge_goal(goal: Goal, state: PartState, t: TiltResult | None) -> str | None:
        if not _goal_reached(part, plan, goal, state.theta_deg):
            return "wrong-goal"
        return "tilt-turned" if t is not None and abs(t.rotated_deg) > TURN_TOL_DEG else None

    run = run_plan(plant, plan, judge=judge, judge_goal=judge_goal,
                   tilt_deg=tilt_deg, final_tilt=True, motions=motions,
                   eject_at_goal=release)
    failure = run.failure
    if release and failure is None and run.goal is not None:
        assert motions is not None
        failure = release_failure(part, plan, run.goal, run.ejected)
    elif run.goal is not None and run.failure is None:
        plant.remove_part()
    return TrialResult(
        index=index, theta0_deg=theta0_deg, x0_mm=x0_mm, steps=tuple(records),
        success=failure is None, failure=failure,
        final_theta_deg=None if run.goal is None else run.final.theta_deg,
        final_tilt_turn_deg=0.0 if run.final_tilt is None else run.final_tilt.rotated_deg,
        sim_s=world.time_s, wall_s=time.perf_counter() - wall0,
        trace=tuple(world.trace) if keep_trace else (),
    )


def release_failure(part: Part, plan: Plan, goal: Goal,
                    ejected: EjectResult | None) -> str | None:
    """How a release at the goal failed, or None: the part must leave downstream
    (``"lost"`` otherwise), on the goal edge when the swing started
    (``"tilt-turned"``: the release's tilt turned it) and with the orientation it had on
    the fence then (``"release-turned"``: the swing turned it by more than
    :data:`TURN_TOL_DEG`)."""
    if ejected is None or ejected.exit is None or ejected.exit.reason != "downstream":
        return "lost"
    if not _goal_reached(part, plan, goal, ejected.theta_deg):
        return "tilt-turned"
    turn = _wrap180(ejected.exit.theta_deg - ejected.world_theta_deg)
    return "release-turned" if abs(turn) > TURN_TOL_DEG else None


@dataclass(frozen=True, slots=True)
class TrialSummary:
    """Many trials of one plan: per-step and overall counts, and the table."""

    part: str
    plan: Plan
    results: tuple[TrialResult, ...]
    seed: int
    tilt_deg: dict[str, float] = field(default_factory=dict)

    @property
    def successes(self) -> int:
        return sum(r.success for r in self.results)

    def failures(self) -> Counter[str]:
        return Counter(r.failure for r in self.results if r.failure is not None)

    def per_depth(self) -> list[tuple[int, tuple[float, ...], int, int]]:
        """(depth, actions taken at that depth, tried, succeeded) for depth 0..."""
        rows: dict[int, list[StepRecord]] = {}
        for r in self.results:
            for s in r.steps:
                rows.setdefault(s.depth, []).append(s)
        out = []
        for d in sorted(rows):
            acts = tuple(
                sorted({round(s.action_deg, 2) for s in rows[d] if s.action_deg is not None})
            )
            out.append((d, acts, len(rows[d]), sum(s.ok for s in rows[d])))
        return out

    def table(self) -> str:
        """A short text table like the thesis's experiments (§4.3, §5.7.5)."""
        n = len(self.results)
        lines = [
            f"part {self.part}: {self.plan.mode} plan ({self.plan.algorithm}), "
            f"{self.plan.worst_case_actions} action(s) worst case; {n} trials, seed {self.seed}",
            "  tilts: " + ", ".join(f"{k} {v:.1f} deg" for k, v in sorted(self.tilt_deg.items())),
            f"  {'step':<12}{'action(s) deg':<22}{'succeeded':>12}",
        ]
        for d, acts, tried, ok in self.per_depth():
            name = "catch" if d == 0 else f"action {d}"
            a = ", ".join(f"{x:+.1f}" for x in acts) if acts else "-"
            lines.append(f"  {name:<12}{a:<22}{f'{ok}/{tried}':>12}")
        finals = [r for r in self.results if r.final_theta_deg is not None]
        ok_final = sum(r.success for r in finals)
        lines.append(f"  {'final tilt':<12}{'right stop':<22}{f'{ok_final}/{len(finals)}':>12}")
        lines.append(f"  {'overall':<34}{f'{self.successes}/{n}':>12}")
        fails = self.failures()
        if fails:
            lines.append("  failures: " + ", ".join(f"{k} {v}" for k, v in sorted(fails.items())))
        slid = sum(s.slid_off_stop for r in self.results for s in r.steps)
        pushes = sum(1 for r in self.results for s in r.steps if s.action_deg is not None)
        if pushes:
            lines.append(f"  pushes that slid off the stop (orientation kept): {slid}/{pushes}")
        near = [s.limit_distance_deg for r in self.results for s in r.steps if s.depth > 0]
        if near:
            lines.append(f"  closest approach of theta + alpha to a resting-range limit: "
                         f"{min(near):.2f} deg")
        wall = sum(r.wall_s for r in self.results)
        sim = sum(r.sim_s for r in self.results)
        lines.append(f"  {sim:.0f} s simulated in {wall:.1f} s wall "
                     f"({60.0 * n / wall if wall else float('inf'):.1f} trials/min)")
        return "\n".join(lines)


def run_plan_trials(
    part: Part,
    plan: Plan,
    world: TwinWorld,
    curtain: Curtain | None,
    *,
    trials: int,
    seed: int = 0,
    guard_band_deg: float = DEFAULT_GUARD_BAND_DEG,
    keep_failed_traces: bool = False,
    progress: Callable[[TrialResult], None] | None = None,
    motions: ExecutablePlan | None = None,
) -> TrialSummary:
    """Run ``trials`` trials from seeded random initial orientations and positions
    along the fence (uniform theta; x uniform over the middle of the fence).

    ``motions``: the daemon's motions for the plan on this station (as for
    :func:`run_plan_trial`); the summary's ``tilt_deg`` then holds the steepest tilt
    to each stop the plan makes."""
    if trials < 1:
        raise ValueError(f"trials: expected at least 1, got {trials}")
    rng = np.random.default_rng(seed)
    tilt_deg = {side: safe_tilt_deg(part, side, world.station) for side in ("right", "left")}
    margin = world.station.half_length_mm - 1.2 * part.size_mm
    mid = world.station.middle_mm[0]  # station frame: x0 about the fence's middle
    results: list[TrialResult] = []
    for i in range(trials):
        theta0 = float(rng.uniform(0.0, 360.0))
        x0 = mid + (float(rng.uniform(-margin, margin)) if margin > 0 else 0.0)
        r = run_plan_trial(world, plan, curtain, theta0_deg=theta0, x0_mm=x0, index=i,
                           guard_band_deg=guard_band_deg, keep_trace=keep_failed_traces,
                           tilt_deg=tilt_deg, motions=motions)
        if r.success and r.trace:
            r = TrialResult(r.index, r.theta0_deg, r.x0_mm, r.steps, r.success, r.failure,
                            r.final_theta_deg, r.final_tilt_turn_deg, r.sim_s, r.wall_s)
        results.append(r)
        if progress is not None:
            progress(r)
    if motions is not None:
        tilt_deg = {}
        for m in motions.motions.values():
            if m.action_deg is not None:
                side = "right" if m.action_deg >= 0 else "left"
            else:  # an eject tilts to the right stop
                side = "right"
            tilt_deg[side] = max(tilt_deg.get(side, 0.0), abs(m.tilt_deg))
    return TrialSummary(part=part.name, plan=plan, results=tuple(results), seed=seed,
                        tilt_deg=tilt_deg)


