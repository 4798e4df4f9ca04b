"""Backchaining for a toleranced class (thesis §6.7): a polynomial sensorless planner.

For a class with one qualitative shape the push function keeps its steps, which only
change in width and height. Every instance then maps an orientation ``phi`` in the
*guaranteed* range of a run of consecutive states ``C = (s, ..., t)``,
``(max lambda_s', min rho_t')``, to a state of the run (the instance's resting ranges
are contiguous and ordered the same way). A run ``R = (u, ..., v)`` rests within
``[psi_u - epsilon_u, psi_v + epsilon_v]``; when that *spread* plus the minimum action
range fits into the guaranteed range of ``C``, one action sends every instance of
every state of ``R`` into ``C``.

:func:`backchain_condition` starts from the goal state (or the state with the widest
guaranteed range) and repeatedly takes the longest run that fits into the current one,
as in Goldberg's algorithm (§5.4.2), preferring the run whose own guaranteed range is
widest; it holds when the chain reaches all states, which
is §6.7's sufficient condition for a sensorless plan. :func:`plan_backchain_uncertain`
turns the chain into a :class:`~planning.orienting.plan.Plan`, checked on the model by
:func:`planning.orienting.search.problem.finish_plan`. The breadth-first sensorless planner is
complete on the model; this one is polynomial and may need more actions or fail where
breadth-first search succeeds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from planning.errors import InvalidParameters, NoPlanExists
from planning.orienting.model import ACTION_MAX_DEG
from planning.orienting.plan import Act, Branch, Goal, Node, Plan
from planning.orienting.search.problem import SearchProblem, finish_plan
from planning.orienting.uncertainty.actions import RestingLimits
from planning.orienting.uncertainty.build import TolerancedModel

__all__ = ["BackchainStage", "backchain_condition", "plan_backchain_uncertain"]


@dataclass(frozen=True, slots=True)
class BackchainStage:
    """One action of the chain: the run of states it gathers and the action.

    ``states`` are model state indices (consecutive in orientation); ``action_deg`` and
    ``range_deg`` take every instance resting in one of them into the previous stage.
    """

    states: tuple[int, ...]
    action_deg: float
    range_deg: tuple[float, float]


@dataclass(frozen=True, slots=True)
class BackchainResult:
    """Outcome of the §6.7 test: ``holds`` and the chain from the goal outwards."""

    holds: bool
    goal_state: int
    stages: tuple[BackchainStage, ...]
    reason: str


def _guaranteed(tmod: TolerancedModel) -> tuple[list[float], list[float], list[float]]:
    """Per state: guaranteed resting range (lo, hi) unwrapped at its theta, and epsilon."""
    fx = tmod.effects
    lim = RestingLimits(fx, False)
    shape = tmod.shapes[0]
    lo, hi, eps = [], [], []
    for ts in tmod.states:
        k = ts.hull_index
        idx = shape.stable.index(k)
        theta = float(fx.theta_deg[k])
        lo.append(
            theta
            + max(
                lim.lo_offset(k, p) + float(fx.delta_deg[p % fx.m])
                for p in shape.lo_candidates[idx]
            )
        )
        hi.append(
            theta
            + min(
                lim.hi_offset(k, p) - float(fx.delta_deg[p % fx.m])
                for p in shape.hi_candidates[idx]
            )
        )
        eps.append(float(fx.epsilon_deg[k]))
    return lo, hi, eps


def backchain_condition(
    tmod: TolerancedModel, *, goal: str = "any", max_action_deg: float = ACTION_MAX_DEG
) -> BackchainResult:
    """Test §6.7's backchaining condition and build the chain of runs.

    Parameters
    ----------
    tmod : TolerancedModel
        One qualitative shape (no sometimes-stable edge).
    goal : {"any", "edge"}, keyword-only
        ``"edge"`` starts from the part's goal edge.
    max_action_deg : float, keyword-only
        Largest rotation the fence executes; every action stays strictly inside it.
    """
    model = tmod.model
    n = len(model.states)
    m_deg = model.min_action_range_deg
    if len(tmod.shapes) != 1 or tmod.sometimes_stable:
        return BackchainResult(False, -1, (), "the class has several qualitative shapes (§6.10)")
    lo, hi, eps = _guaranteed(tmod)
    theta = [s.theta_deg for s in model.states]
    width = [h - lo_ for lo_, h in zip(lo, hi, strict=True)]
    if goal == "edge":
        ge = model.parts[0].goal_edge
        cand = [s for s, st in enumerate(model.states) if st.edge == ge]
        if not cand:
            raise InvalidParameters(f"goal edge {ge} is not a stable edge of the class")
        start = cand[0]
    elif goal == "any":
        start = max(range(n), key=lambda s: width[s])
    else:
        raise InvalidParameters(f"goal: expected 'any' or 'edge', got {goal!r}")

    def run_theta(first: int, k: int) -> list[float]:
        """Thetas of the run first..first+k-1, unwrapped increasing."""
        out = [theta[first]]
        for j in range(1, k):
            s = (first + j) % n
            t = theta[s]
            while t <= out[-1]:
                t += 360.0
            out.append(t)
        return out

    def guaranteed(first: int, k: int) -> tuple[float, float]:
        th = run_theta(first, k)
        last = (first + k - 1) % n
        return lo[first], hi[last] + (th[-1] - theta[last])

    current = (start, 1)
    c_lo, c_hi = guaranteed(*current)
    if c_hi - c_lo <= 0:
        return BackchainResult(
            False, start, (), f"state {model.states[start].edge} has no guaranteed resting range"
        )
    stages: list[BackchainStage] = []
    while current[1] < n:
        best: tuple[int, int, float, float, float] | None = None
        best_key = (0.0, 0.0)
        for k in range(n, current[1], -1):
            for first in range(n):
                th = run_theta(first, k)
                spread_lo = th[0] - eps[first]
                spread_hi = th[-1] + eps[(first + k - 1) % n]
                # shift the target range near the run (any multiple of 360 is the same)
                room = (c_hi - c_lo) - (spread_hi - spread_lo)
                if room < m_deg:
                    continue
                a_lo = c_lo - spread_lo
                a_hi = c_hi - spread_hi
                # the actions, moved by a multiple of 360, within the fence's limits
                base = 360.0 * round(0.5 * (a_lo + a_hi) / 360.0)
                act_lo, act_hi = max(
                    (
                        (max(a_lo - sh, -max_action_deg), min(a_hi - sh, max_action_deg))
                        for sh in (base - 360.0, base, base + 360.0)
                    ),
                    key=lambda iv: iv[1] - iv[0],
                )
                if act_hi - act_lo < m_deg:
                    continue
                g_lo, g_hi = guaranteed(first, k)
                # Goldberg: keep the run whose own guaranteed range is widest
                key = (g_hi - g_lo, act_hi - act_lo)
                if best is None or key > best_key:
                    best, best_key = (first, k, 0.5 * (act_lo + act_hi), act_lo, act_hi), key
            if best is not None:
                break
        if best is None:
            return BackchainResult(
                False,
                start,
                tuple(stages),
                f"no run of more than {current[1]} states fits into the guaranteed range "
                f"of {c_hi - c_lo:.3g} deg with a {m_deg:g} deg margin (§6.7)",
            )
        first, k, action, act_lo, act_hi = best
        stages.append(
            BackchainStage(
                states=tuple((first + j) % n for j in range(k)),
                action_deg=action,
                range_deg=(act_lo, act_hi),
            )
        )
        current = (first, k)
        c_lo, c_hi = guaranteed(first, k)
    return BackchainResult(True, start, tuple(stages), "")


def plan_backchain_uncertain(
    tmod: TolerancedModel, *, goal: str = "any", max_action_deg: float = ACTION_MAX_DEG
) -> Plan:
    """Sensorless plan from §6.7 backchaining, checked on the model.

    Raises
    ------
    NoPlanExists
        The condition does not hold (a breadth-first plan may still exist).
    """
    started = time.perf_counter()
    res = backchain_condition(tmod, goal=goal, max_action_deg=max_action_deg)
    if not res.holds:
        raise NoPlanExists(f"the backchaining condition of §6.7 does not hold: {res.reason}")
    model = tmod.model
    st = model.states[res.goal_state]
    step: Goal | Act = Goal(st.part, st.edge, st.theta_deg)
    # the chain runs goal-outwards; execution runs it from the last stage inwards
    for stage in res.stages:
        step = Act(stage.action_deg, Node((Branch(None, step),)), range_deg=stage.range_deg)
    root = Node((Branch(None, step),))
    problem = SearchProblem(model, sensorless=True, goal=goal, max_action_deg=max_action_deg)
    return finish_plan(problem, root, algorithm="backchain", started=started)
