"""Time-optimal plans: the least expected cycle time on a station (``objective="time"``).

The planners minimise the number of actions (worst case or expected); a station's cycle
is time (:mod:`planning.orienting.cycle`), and plans with the same actions can differ a
lot in it: a smaller push is a shorter push and a shorter return, and where a push
leaves the part decides how far the next tilt slides it. :func:`plan_time_optimal`

1. makes the worst-case plan and, where the algorithm allows it, the expected-actions
   plan (:func:`~planning.orienting.planner.plan_orienting`);
2. in each, chooses every action within its usable range (``Act.range_deg``, the
   interval for which the rest of the plan holds), keeping half the minimum action
   range (``min_action_range_deg / 2``, the tolerance every planned action has) from
   its ends: candidates on a grid, the smallest push included, one action at a time
   from the root down (coordinate descent), each candidate prepared for the station
   (:func:`~planning.orienting.execution.prepare_plan`: the tilt, its speed and its stop
   are those it chooses; a candidate the station cannot execute is dropped) and checked
   on the model (:func:`~planning.orienting.simulate.evaluate_on_model`);
3. keeps the plan of least expected cycle under the cycle model, and writes its
   expected and worst cycle into the plan (``expected_cycle_s``, ``worst_cycle_s``).

The candidates include the worst-case plan as planned, so the time plan's expected
cycle is never worse than it under the model. The eject's direction is the station's
(fed parts leave to the right, rejects to the left), not a choice of the plan.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from planning.errors import InvalidParameters
from planning.mechanics.station import StationGeometry
from planning.orienting.cycle import Arrival, Controller, cycle_estimates
from planning.orienting.execution import ExecutablePlan, NotExecutable, prepare_plan
from planning.orienting.plan import Act, Branch, EjectMode, Goal, Node, Plan
from planning.orienting.sensor import Curtain
from planning.orienting.simulate import evaluate_on_model
from planning.part import Part

__all__ = ["ACTION_STEP_DEG", "plan_time_optimal", "with_cycle"]

#: Spacing of the candidate actions within a range, deg.
ACTION_STEP_DEG = 10.0
#: The cycle model's resolution while choosing (the final figures use its defaults).
_SEARCH_GRID_DEG, _SEARCH_POSITIONS = 6.0, 3
_EXPECTED_ALGORITHMS = ("andor", "bottom-up")


def _acts(node: Node) -> list[Act]:
    """Every Act of the tree, pre-order."""
    out: list[Act] = []
    for b in node.branches:
        if isinstance(b.then, Act):
            out.append(b.then)
            out.extend(_acts(b.then.next))
    return out


def _rebuild(node: Node, actions: Sequence[float], k: list[int]) -> Node:
    """The tree with its Acts' actions (pre-order) replaced by ``actions``."""
    branches = []
    for b in node.branches:
        step: Act | Goal = b.then
        if isinstance(step, Act):
            a = actions[k[0]]
            k[0] += 1
            step = replace(step, action_deg=a, next=_rebuild(step.next, actions, k))
        branches.append(Branch(b.reading, step, states=b.states))
    return Node(tuple(branches))


def _candidates(act: Act, margin_deg: float) -> list[float]:
    """The actions tried for ``act``: its own, the smallest push in its range and a grid."""
    out = [act.action_deg]
    if act.range_deg is None:
        return out
    lo, hi = act.range_deg[0] + margin_deg, act.range_deg[1] - margin_deg
    if hi <= lo:
        return out
    n = max(1, math.ceil((hi - lo) / ACTION_STEP_DEG))
    out += [float(x) for x in np.linspace(lo, hi, n + 1)]
    if lo < 0.0 < hi:  # pragma: no cover - a range across 0 would hold a null action
        out.append(0.0)
    return out


def with_cycle(plan: Plan, ex: ExecutablePlan, curtain: Curtain, station: StationGeometry, *,
               controller: Controller | None = None, arrival: Arrival | None = None,
               supports: int = 50) -> Plan:
    """``plan`` with its expected and worst cycle under the cycle model (the mean over
    its part types, equally likely; the worst of them)."""
    est = cycle_estimates(ex, curtain, station, controller=controller, arrival=arrival,
                          supports=supports)
    expected = sum(e.expected.total_s for e in est.values()) / len(est)
    worst = max(e.worst.total_s for e in est.values())
    return replace(plan, expected_cycle_s=round(expected, 3), worst_cycle_s=round(worst, 3))


def plan_time_optimal(
    parts: Sequence[Part],
    curtain: Curtain,
    station: StationGeometry,
    *,
    sensorless: bool = False,
    algorithm: str | None = None,
    goal: str = "any",
    min_action_range_deg: float = 5.0,
    max_action_deg: float = 180.0,
    controller: Controller | None = None,
    arrival: Arrival | None = None,
    supports: int = 50,
    eject: EjectMode = "stop",
    **budget: float | int | None,
) -> Plan:
    """The plan of least expected cycle time on ``station`` (see the module docstring).

    Parameters are those of :func:`~planning.orienting.planner.plan_orienting` (``budget``:
    its ``max_nodes``, ``max_seconds``, ``max_memory_mb``, and the station's ``eject``
    mode), plus the cycle model's ``controller`` and ``arrival``.

    Returns
    -------
    Plan
        With ``expected_cycle_s`` and ``worst_cycle_s``; ``planning_ms`` covers the
        whole search.

    Raises
    ------
    planning.errors.NoPlanExists, planning.errors.SearchBudgetExceeded
        As the planners.
    planning.orienting.execution.NotExecutable
        No candidate plan runs on the station.
    """
    from planning.orienting.planner import plan_orienting

    started = time.perf_counter()
    if not parts:
        raise InvalidParameters("parts: expected at least one part")
    given = {k: v for k, v in budget.items() if v is not None}

    def planned(objective: str) -> Plan:
        return plan_orienting(list(parts), curtain, sensorless=sensorless, algorithm=algorithm,
                              goal=goal, objective=objective,
                              min_action_range_deg=min_action_range_deg,
                              max_action_deg=max_action_deg, station=station,
                              eject=eject,
                              # the budgets' own types are plan_orienting's to check
                              supports=supports, **given)  # type: ignore[arg-type]

    bases = [planned("worst")]
    if not (sensorless or bases[0].mode == "sensorless") and (
            algorithm or "andor") in _EXPECTED_ALGORITHMS:
        bases.append(planned("expected"))

    def cost(plan: Plan) -> tuple[float, ExecutablePlan] | None:
        try:
            ex = prepare_plan(plan, parts, curtain, station,
                              min_action_range_deg=min_action_range_deg, supports=supports,
                              eject=eject)
        except NotExecutable:
            return None
        if not evaluate_on_model(plan, ex.model).ok:
            return None
        est = cycle_estimates(ex, curtain, station, controller=controller, arrival=arrival,
                              grid_deg=_SEARCH_GRID_DEG, positions=_SEARCH_POSITIONS,
                              supports=supports)
        return sum(e.expected.total_s for e in est.values()) / len(est), ex

    finals: list[tuple[Plan, ExecutablePlan]] = []
    margin = 0.5 * min_action_range_deg
    for base in bases:
        got = cost(base)
        if got is None:
            continue
        here, ex = got
        ex_base = ex
        current = base
        acts = _acts(base.root)
        actions = [a.action_deg for a in acts]
        for k, act in enumerate(acts):
            for a in _candidates(act, margin)[1:]:
                if abs(a) >= max_action_deg:
                    continue
                trial = list(actions)
                trial[k] = a
                plan = replace(current, root=_rebuild(base.root, trial, [0]))
                got = cost(plan)
                if got is not None and got[0] < here - 1e-9:
                    here, ex = got
                    actions, current = trial, plan
        finals.append((current, ex))
        if current is not base:  # the plan as planned too (never worse than it)
            finals.append((base, ex_base))
    if not finals:
        raise NotExecutable("no plan of the planners runs on this station "
                            "(every candidate meets a station limit)")
    # The final figures at the cycle model's full resolution: the least of the refined
    # plans and the plans as planned (so never worse than the worst-case plan).
    timed = [with_cycle(p, e, curtain, station, controller=controller, arrival=arrival,
                        supports=supports) for p, e in finals]
    plan = min(timed, key=lambda p: p.expected_cycle_s or math.inf)
    return replace(plan, planning_ms=round((time.perf_counter() - started) * 1e3, 3))
