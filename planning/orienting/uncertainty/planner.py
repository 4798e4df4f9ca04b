"""One call from toleranced parts to a plan for their whole classes (thesis §6.5-6.9).

:func:`plan_orienting_uncertain` is what ``celld plan`` calls for part files with a
``[part.tolerance]`` table. It builds the toleranced model of every part
(:func:`~planning.orienting.uncertainty.build.build_toleranced_model`; several parts side by side,
§6.9) and runs the ordinary planners of :mod:`planning.orienting.planner` on it: the AND/OR search
and the sensorless breadth-first search handle nondeterministic action ranges, so the
plan holds for every instance of every class.

Algorithms: ``andor`` (default with the curtain), ``bottom-up``, ``greedy``, ``bfs``
(default sensorless, complete on the model) and ``backchain``: §6.7's backchaining
(:mod:`planning.orienting.uncertainty.backchain`), polynomial, for one part whose condition holds.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from planning.errors import InvalidParameters, NoPlanExists, PlanningError
from planning.mechanics.station import StationGeometry
from planning.mechanics.timing import ACTION_ERROR_DEG
from planning.orienting.build import on_station
from planning.orienting.model import ACTION_MAX_DEG
from planning.orienting.plan import Plan
from planning.orienting.planner import plan_on_model, plan_orienting
from planning.orienting.sensor import Curtain
from planning.orienting.simulate import simulate_many
from planning.orienting.uncertainty.backchain import plan_backchain_uncertain
from planning.orienting.uncertainty.build import (
    TolerancedModel,
    build_toleranced_model,
    combine_toleranced_models,
    shape_tracked_model,
)
from planning.part import Part

__all__ = [
    "MAX_TRACKED_STATES",
    "build_toleranced_models",
    "plan_orienting_uncertain",
    "plan_toleranced_model",
]

#: Initial orientations per part when a class plan's expected length is measured on the
#: nominal shapes.
NOMINAL_GRID = 3600
#: Largest shape-tracked model searched when the composite one has no plan.
MAX_TRACKED_STATES = 16

Tolerance = tuple[float, float | None] | None


def build_toleranced_models(
    parts: Sequence[Part] | Part,
    curtain: Curtain,
    *,
    tolerances: Sequence[Tolerance],
    min_action_range_deg: float = 5.0,
    sharpen: bool = True,
) -> tuple[TolerancedModel, ...]:
    """Toleranced models of several parts; a None tolerance means an exact part."""
    plist = [parts] if isinstance(parts, Part) else list(parts)
    if not plist:
        raise InvalidParameters("parts: expected at least one part")
    if len(tolerances) != len(plist):
        raise InvalidParameters(
            f"tolerances: expected one per part ({len(plist)}), got {len(tolerances)}"
        )
    out = []
    for k, (part, tol) in enumerate(zip(plist, tolerances, strict=True)):
        vertex_mm, com_mm = (0.0, 0.0) if tol is None else tol
        out.append(
            build_toleranced_model(
                part,
                curtain,
                vertex_mm=vertex_mm,
                com_mm=com_mm,
                min_action_range_deg=min_action_range_deg,
                sharpen=sharpen,
                part_index=k,
            )
        )
    return tuple(out)


def plan_orienting_uncertain(
    parts: Sequence[Part] | Part,
    curtain: Curtain,
    *,
    tolerances: Sequence[Tolerance],
    sensorless: bool = False,
    algorithm: str | None = None,
    goal: str = "any",
    objective: str = "worst",
    min_action_range_deg: float = 5.0,
    sharpen: bool = True,
    track_shapes: bool = True,
    max_action_deg: float = ACTION_MAX_DEG,
    station: StationGeometry | None = None,
) -> Plan:
    """Plan for every instance of the parts' variational classes.

    Parameters
    ----------
    parts : Part or sequence of Part
        Nominal parts (convex).
    curtain : Curtain
    tolerances : sequence of (vertex_mm, com_mm or None) or None, keyword-only
        One per part, as ``celld.config`` loads ``[part.tolerance]``; ``com_mm`` None
        estimates the centre-of-mass locus (App. C); None is an exact part (zero
        tolerances; when every part is exact the exact planner runs instead).
    sensorless, algorithm, goal, objective, min_action_range_deg : keyword-only
        As for :func:`planning.orienting.planner.plan_orienting`.
    sharpen : bool, keyword-only
        Use the joint bounds of §6.6 (default) instead of the independence assumption.
    max_action_deg : float, keyword-only
        Largest rotation the fence executes (station ``[fence].max_action_deg``).
    track_shapes : bool, keyword-only
        When the composite model of a part with several qualitative shapes has no plan,
        search the shape-tracked model
        (:func:`~planning.orienting.uncertainty.build.shape_tracked_model`, at most
        :data:`MAX_TRACKED_STATES` states) before giving up.
    station : StationGeometry or None, keyword-only
        The station the plan is for (as for
        :func:`~planning.orienting.planner.plan_orienting`): every action is one its
        workspace executes for the nominal part, narrowed at both ends by each state's
        orientation tolerance.

    Returns
    -------
    Plan
        ``planning_ms`` covers building the models and planning.

    Raises
    ------
    planning.errors.NoPlanExists, planning.errors.SymmetricClass
    planning.errors.ToleranceModelInvalid, planning.errors.InvalidParameters
    """
    started = time.perf_counter()
    if len(tolerances) and all(t is None for t in tolerances):
        # no class at all: the exact planner (symmetric parts up to symmetry, §5.5.2)
        return plan_orienting(
            parts,
            curtain,
            sensorless=sensorless,
            algorithm=algorithm,
            goal=goal,
            objective=objective,
            min_action_range_deg=min_action_range_deg,
            max_action_deg=max_action_deg,
            station=station,
        )
    sensorless = sensorless or algorithm in ("bfs", "backchain")
    models = build_toleranced_models(
        parts,
        curtain,
        tolerances=tolerances,
        min_action_range_deg=min_action_range_deg,
        sharpen=sharpen,
    )
    plist = [parts] if isinstance(parts, Part) else list(parts)
    if station is not None:
        models = tuple(_on_station(m, station) for m in models)
    if algorithm == "backchain":
        if len(models) != 1:
            raise InvalidParameters("backchain plans for one part; use bfs for several")
        plan = plan_backchain_uncertain(models[0], goal=goal, max_action_deg=max_action_deg)
    else:
        algo = algorithm or ("bfs" if sensorless else "andor")
        if len(models) == 1:
            plan = plan_toleranced_model(
                models[0],
                sensorless=sensorless,
                algorithm=algo,
                goal=goal,
                objective=objective,
                track_shapes=track_shapes,
                max_action_deg=max_action_deg,
                station=station,
            )
        else:
            combined = combine_toleranced_models(models)
            if station is not None:
                combined = on_station(combined, station, margin_deg=[
                    m for tm in models for m in _orientation_margins(tm)])
            plan = plan_on_model(
                combined,
                sensorless=sensorless,
                algorithm=algo,
                goal=goal,
                objective=objective,
                max_action_deg=max_action_deg,
            )
    return replace(plan, expected_actions=_nominal_expected(plan, plist, curtain),
                   planning_ms=round((time.perf_counter() - started) * 1e3, 3))


def _orientation_margins(tmod: TolerancedModel) -> list[float]:
    """How far each state's executable actions are narrowed at both ends: its
    orientation tolerance (half its resting orientations' spread) plus the fence's
    angle error (:data:`~planning.mechanics.timing.ACTION_ERROR_DEG`), since the
    workspace is computed for the nominal part only."""
    return [0.5 * (s.theta_range_deg[1] - s.theta_range_deg[0]) + ACTION_ERROR_DEG
            for s in tmod.states]


def _on_station(tmod: TolerancedModel, station: StationGeometry) -> TolerancedModel:
    """The class's model restricted to the actions the station executes."""
    return replace(tmod, model=on_station(tmod.model, station,
                                          margin_deg=_orientation_margins(tmod)))


def _nominal_expected(plan: Plan, parts: Sequence[Part], curtain: Curtain) -> float:
    """The plan's expected number of actions on the nominal shapes.

    The class model's own expectation splits every nondeterministic outcome equally and
    weighs states by the class's resting ranges, which can be far from what any
    instance does (tab, greedy, vertex_mm 0.2: 0.82 against 1.28 executed). The plan
    holds for every instance, the nominal one included, so it is executed on each
    nominal part (exact mechanics, noise-free readings) from :data:`NOMINAL_GRID`
    initial orientations spread evenly over the circle, the parts weighted equally as
    for exact plans: the number a user can check by executing the plan. Its actions
    may land a nominal part right at a radius maximum (the class range straddles it),
    where only exact execution says which way it goes. Should the nominal execution
    fail (it cannot for a plan that holds on the class; kept as a guard) the class
    model's figure stays.
    """
    theta0 = (np.arange(NOMINAL_GRID) + 0.5) * (360.0 / NOMINAL_GRID)
    means = []
    for part in parts:
        try:
            runs = simulate_many(plan, parts, curtain, part=part.name, theta0_deg=theta0)
        except (PlanningError, RuntimeError):
            return plan.expected_actions
        means.append(float(runs.actions.mean()))
    return round(sum(means) / len(means), 9)


def plan_toleranced_model(
    tmod: TolerancedModel,
    *,
    sensorless: bool = False,
    algorithm: str | None = None,
    goal: str = "any",
    objective: str = "worst",
    track_shapes: bool = True,
    max_action_deg: float = ACTION_MAX_DEG,
    station: StationGeometry | None = None,
) -> Plan:
    """Plan on one class's model; with several qualitative shapes and no plan on the
    composite model, on the shape-tracked one (at most :data:`MAX_TRACKED_STATES`).

    Raises
    ------
    NoPlanExists
        With the composite model's reason.
    """
    algo = algorithm or ("bfs" if sensorless else "andor")
    try:
        return plan_on_model(
            tmod.model,
            sensorless=sensorless,
            algorithm=algo,
            goal=goal,
            objective=objective,
            max_action_deg=max_action_deg,
        )
    except NoPlanExists as composite:
        # §6.10, sharper: keep each instance's qualitative shape through the plan
        if not (track_shapes and len(tmod.shapes) > 1):
            raise
        tracked = shape_tracked_model(tmod)
        if len(tracked.states) > MAX_TRACKED_STATES:
            raise
        if station is not None:  # the shapes' states rest on the nominal edges
            tracked = on_station(tracked, station)
        try:
            return plan_on_model(
                tracked,
                sensorless=sensorless,
                algorithm=algo,
                goal=goal,
                objective=objective,
                max_action_deg=max_action_deg,
            )
        except NoPlanExists:
            raise composite from None  # the composite model's reason reads better
