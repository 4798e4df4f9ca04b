"""One call from parts and a curtain to an orienting plan: :func:`plan_orienting`.

Algorithms (``algorithm=``):

============  ==========  ===========================================================
name          mode        what it is
============  ==========  ===========================================================
bfs           sensorless  breadth-first search over state sets, shortest (§5.4.1)
backchain     sensorless  Goldberg's backchaining, polynomial (§5.4.2); never shorter
                          than bfs, equal on every thesis-like part tested
andor         sensor      breadth-first AND/OR search, optimal worst case (§5.5.1)
bottom-up     sensor      bottom-to-top over all indistinguishable subsets, optimal
greedy        sensor      greedy heuristic, polynomial, not always shortest (§5.5.4)
============  ==========  ===========================================================

Defaults: ``andor`` with the curtain, ``backchain`` without it (``bfs`` for several
parts, which then fails with the reason that a sensorless plan cannot recognise parts).

Every plan's actions lie strictly inside ``(-max_action_deg, max_action_deg)`` (the
station's fence limit, default 180) and in a usable range at least
``min_action_range_deg`` wide with the action in its middle; every plan is walked over
the whole model before it is returned (:func:`planning.orienting.simulate.evaluate_on_model`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace

from planning.errors import InvalidParameters, NoPlanExists, SearchBudgetExceeded
from planning.mechanics.station import StationGeometry
from planning.orienting.model import ACTION_MAX_DEG, OrientingModel
from planning.orienting.plan import EjectMode, Goal, Plan
from planning.orienting.search.andor import plan_andor
from planning.orienting.search.bottom_up import plan_bottom_up
from planning.orienting.search.greedy import plan_greedy
from planning.orienting.search.problem import (
    DEFAULT_MAX_MEMORY_MB,
    DEFAULT_MAX_NODES,
    DEFAULT_MAX_SECONDS,
    GOALS,
    check_budget,
    check_model_size,
    check_objective,
)
from planning.orienting.search.sensorless import plan_sensorless_backchain, plan_sensorless_bfs
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = ["ALGORITHMS", "SENSORLESS_ALGORITHMS", "plan_on_model", "plan_orienting"]

SENSORLESS_ALGORITHMS = ("bfs", "backchain")
#: Every algorithm name accepted by :func:`plan_orienting`.
ALGORITHMS = ("bfs", "backchain", "andor", "bottom-up", "greedy")


def _default_algorithm(sensorless: bool, nparts: int) -> str:
    if sensorless:
        return "backchain" if nparts == 1 else "bfs"
    return "andor"


def plan_on_model(
    model: OrientingModel,
    *,
    sensorless: bool = False,
    algorithm: str | None = None,
    goal: str = "any",
    objective: str = "worst",
    max_action_deg: float = ACTION_MAX_DEG,
    max_nodes: int = DEFAULT_MAX_NODES,
    max_seconds: float | None = DEFAULT_MAX_SECONDS,
    max_memory_mb: float = DEFAULT_MAX_MEMORY_MB,
) -> Plan:
    """Run one planner on an already built model (see :func:`plan_orienting`)."""
    algo = algorithm or _default_algorithm(sensorless, len(model.parts))
    # bfs and backchain are sensorless by definition
    if algo not in ALGORITHMS:
        raise InvalidParameters(f"algorithm: expected one of {list(ALGORITHMS)}, got {algo!r}")
    if goal not in GOALS:
        raise InvalidParameters(f"goal: expected one of {list(GOALS)}, got {goal!r}")
    check_objective(objective)
    if sensorless and algo not in SENSORLESS_ALGORITHMS:
        raise InvalidParameters(
            f"algorithm {algo!r} plans with the curtain; without it use bfs or backchain"
        )
    if objective == "expected" and algo == "greedy":
        raise InvalidParameters(
            "objective 'expected' needs an optimal planner: use andor or bottom-up"
        )
    # A sensorless plan runs every action whatever the initial state: expected == worst.
    check_budget(max_nodes, max_seconds, max_memory_mb)
    lim, nodes, secs, mb = max_action_deg, max_nodes, max_seconds, max_memory_mb
    run: dict[str, Callable[[], Plan]] = {
        "bfs": lambda: plan_sensorless_bfs(
            model, goal=goal, max_action_deg=lim, max_nodes=nodes, max_seconds=secs,
            max_memory_mb=mb,
        ),
        "backchain": lambda: plan_sensorless_backchain(model, goal=goal, max_action_deg=lim),
        "andor": lambda: plan_andor(
            model, goal=goal, objective=objective, max_action_deg=lim, max_nodes=nodes,
            max_seconds=secs, max_memory_mb=mb,
        ),
        "bottom-up": lambda: plan_bottom_up(
            model, goal=goal, objective=objective, max_action_deg=lim, max_nodes=nodes,
            max_seconds=secs, max_memory_mb=mb,
        ),
        "greedy": lambda: plan_greedy(
            model, goal=goal, max_action_deg=lim, max_nodes=nodes, max_seconds=secs,
            max_memory_mb=mb,
        ),
    }
    return run[algo]()


def plan_orienting(
    parts: Sequence[Part] | Part,
    curtain: Curtain,
    *,
    sensorless: bool = False,
    algorithm: str | None = None,
    goal: str = "any",
    objective: str = "worst",
    min_action_range_deg: float = 5.0,
    max_action_deg: float = ACTION_MAX_DEG,
    max_nodes: int = DEFAULT_MAX_NODES,
    max_seconds: float | None = DEFAULT_MAX_SECONDS,
    max_memory_mb: float = DEFAULT_MAX_MEMORY_MB,
    station: StationGeometry | None = None,
    supports: int = 50,
    eject: EjectMode = "stop",
) -> Plan:
    """Build the orienting model of ``parts`` and plan with the chosen algorithm.

    Parameters
    ----------
    parts : Part or sequence of Part
        One part, or several: the plan then orients and recognises any of them (§5.7).
    curtain : Curtain
    sensorless : bool, keyword-only
        Plan without the curtain.
    algorithm : str, keyword-only
        One of :data:`ALGORITHMS` (default ``andor``, or ``backchain`` sensorless).
    goal : {"any", "edge"}, keyword-only
        ``"any"``: end in a known orientation (up to symmetry); ``"edge"``: end on each
        part's ``goal_edge`` (or an edge congruent to it), transfer actions included.
    objective : {"worst", "expected"}, keyword-only
        Minimise the worst-case or the expected number of actions.
    min_action_range_deg : float, keyword-only
        Narrowest usable action range (station ``[planner]``).
    max_action_deg : float, keyword-only
        Largest rotation the fence executes (station ``[fence].max_action_deg``); every
        action of the plan lies strictly inside (-max, max). Default 180.
    max_nodes : int, keyword-only
        Budget of the exact searches (andor, bottom-up, bfs, greedy's backtracking) in
        generated state sets; see :data:`planning.orienting.search.problem.DEFAULT_MAX_NODES`.
    max_seconds : float or None, keyword-only
        Time budget of building the model and planning, wall seconds (default
        :data:`~planning.orienting.search.problem.DEFAULT_MAX_SECONDS`, 60); None for no
        limit.
    max_memory_mb : float, keyword-only
        Memory budget of the model and the stored state sets (default
        :data:`~planning.orienting.search.problem.DEFAULT_MAX_MEMORY_MB`, 1024); a part
        whose model would exceed it is refused before the model is built.
    station : StationGeometry or None, keyword-only
        The station the plan is for: every action is one its workspace executes from
        every state possible there (:mod:`planning.mechanics.workspace`: on the belt,
        held on the fence, clear of the returning fence, re-caught between the stops),
        and every goal state can be ejected. None: the push-align model alone.
    supports : int, keyword-only
        Support points of the uniform pressure for the stable-push condition.
    eject : {"stop", "release"}, keyword-only
        The station's eject mode (``[station] eject``): every goal state's eject is
        checked for it, and the plan records it (``Plan.eject``).

    Returns
    -------
    Plan
        ``planning_ms`` covers building the model and planning.

    Raises
    ------
    planning.errors.NoPlanExists, planning.errors.NotRecognizable
        No plan exists; ``reason`` says what to change (with a station: the binding
        limit of the station, when a plan exists without its workspace).
    planning.errors.SearchBudgetExceeded
        A budget ran out: ``max_nodes``, ``max_seconds`` or ``max_memory_mb`` (no
        verdict; the message names the budget and says what to try).
    planning.errors.InvalidParameters
        Unknown algorithm, goal or objective, or a combination that makes no sense.
    """
    from planning.orienting.build import build_model

    started = time.perf_counter()
    started_mono = time.monotonic()
    sensorless = sensorless or algorithm in SENSORLESS_ALGORITHMS
    plist = [parts] if isinstance(parts, Part) else list(parts)
    if not plist:
        raise InvalidParameters("parts: expected at least one part")
    check_budget(max_nodes, max_seconds, max_memory_mb)
    model_mb = check_model_size([len(p.hull) for p in plist if isinstance(p, Part)],
                                max_memory_mb)
    model = build_model(
        plist, curtain, min_action_range_deg=min_action_range_deg, sensorless=sensorless,
        station=station, supports=supports,
        deadline=None if max_seconds is None else started_mono + max_seconds,
    )
    left = None if max_seconds is None else max_seconds - (time.perf_counter() - started)
    if left is not None and left <= 0:
        raise SearchBudgetExceeded(
            f"model: building the model of {len(model.states)} stable states took longer "
            f"than the time budget max_seconds={max_seconds:g}; simplify the outline "
            "(fewer hull vertices), or raise --max-seconds",
            nodes=0,
            max_nodes=max_nodes,
            budget="max_seconds",
        )
    def run(m: OrientingModel, seconds: float | None) -> Plan:
        return plan_on_model(
            m,
            sensorless=sensorless,
            algorithm=algorithm,
            goal=goal,
            objective=objective,
            max_action_deg=max_action_deg,
            max_nodes=max_nodes,
            max_seconds=seconds,
            max_memory_mb=max(max_memory_mb - model_mb, 1.0),
        )

    try:
        plan = run(model, left)
    except NoPlanExists as err:
        if model.station is None:
            raise
        raise _station_binds(err, model, run, started, max_seconds) from err
    if model.station is not None:
        _check_exits(plan, model, supports, eject)
    return replace(plan, planning_ms=round((time.perf_counter() - started) * 1e3, 3),
                   eject=eject)


def _check_exits(plan: Plan, model: OrientingModel, supports: int, eject: EjectMode) -> None:
    """Every goal state of the plan can be ejected on the model's station (the planners
    choose actions, not goals: a goal state whose eject leaves the belt fails here)."""
    from planning.orienting.execution import station_limits, walk_plan

    assert model.station is not None
    walked = walk_plan(plan, model)
    goals = replace(walked, steps=[(s, st) for s, st in walked.steps if isinstance(s, Goal)])
    limits = station_limits(goals, model, model.station, supports=supports, eject=eject)
    if limits:
        raise NoPlanExists(f"no plan executes on this station: {limits[0].message}")


def _station_binds(err: NoPlanExists, model: OrientingModel,
                   run: Callable[[OrientingModel, float | None], Plan], started: float,
                   max_seconds: float | None) -> NoPlanExists:
    """Why no plan exists on the station: plan again without its workspace; when that
    succeeds, the station is what binds, and the first limit the free plan meets says
    what to change."""
    from planning.orienting.execution import station_limits, walk_plan

    assert model.station is not None
    free = replace(model, executable=None, station=None)
    left = None if max_seconds is None else max_seconds - (time.perf_counter() - started)
    if left is not None and left <= 0:
        return err
    try:
        plan = run(free, left)
    except (NoPlanExists, SearchBudgetExceeded):
        return err  # not the station: the push-align model alone has no plan
    limits = station_limits(walk_plan(plan, free), free, model.station)
    what = limits[0].message if limits else "its workspace forbids every action a plan needs"
    return NoPlanExists(f"no plan executes on this station: {what}")
