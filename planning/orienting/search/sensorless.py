"""Sensorless orienting planners (§5.4): breadth-first search and Goldberg's backchaining.

A sensorless plan is one sequence of actions that brings every initial orientation to
one stable state (up to the push function's symmetry). Build the model with
``sensorless=True`` so that its symmetry classes come from the push function.

* :func:`plan_sensorless_bfs`: breadth-first search over sets of states (§5.4.1), the
  AND/OR search of :mod:`planning.orienting.search.graph` with the curtain ignored.
  Shortest plan, complete, exponential in the worst case.
* :func:`plan_sensorless_backchain`: Goldberg's backchaining (§5.4.2, [76]; Chen and
  Ierardi: at most 2n - 1 actions). Written here because no library has it. It works on
  the push function directly: a run of consecutive states whose stable orientations span
  ``D`` degrees can be rotated into the union of the resting ranges of another run of
  width ``W`` whenever ``D + min_action_range <= W``; since the push function is
  monotone the whole run lands inside the other run. Starting from the widest resting
  range (or the goal edge's), it repeatedly takes the widest run that fits into the
  current one, until the run is every state. Each level is one vectorised pass over the
  n runs of maximal length, so the whole plan costs O(n^2 log n) at worst.

  The margin: the action is the middle of the interval of rotations that keeps the run
  inside the target, so every action tolerates an error of half that interval (at least
  ``min_action_range_deg / 2``). Landing on an internal boundary of the target run is
  harmless (both neighbours belong to it).
"""

from __future__ import annotations

import time

import numpy as np

from planning.errors import InvalidParameters, NoPlanExists, PlanningError
from planning.orienting.model import ACTION_MAX_DEG, OrientingModel, mask_states
from planning.orienting.plan import Act, Branch, Node, Plan, Step
from planning.orienting.search.diagnosis import diagnose, refuse_unrecognisable
from planning.orienting.search.problem import (
    DEFAULT_MAX_MEMORY_MB,
    DEFAULT_MAX_NODES,
    DEFAULT_MAX_SECONDS,
    SearchAction,
    SearchProblem,
    finish_plan,
)

__all__ = ["plan_sensorless_backchain", "plan_sensorless_bfs"]

_EPS = 1e-9


def plan_sensorless_bfs(
    model: OrientingModel,
    *,
    goal: str = "any",
    max_action_deg: float = ACTION_MAX_DEG,
    max_nodes: int = DEFAULT_MAX_NODES,
    max_seconds: float | None = DEFAULT_MAX_SECONDS,
    max_memory_mb: float = DEFAULT_MAX_MEMORY_MB,
) -> Plan:
    """Shortest sensorless plan by breadth-first search over state sets (§5.4.1).

    Layer by layer from the set of all states; an action's result that contains its
    set, or contains another set of the same or the previous layer, is dropped (any
    plan for it also works for the smaller set, so the smaller one is never farther from
    the goal). Complete: it fails only when no new set is reachable.

    ``max_nodes`` bounds the state sets generated (every expanded set and every action
    result counted, see :data:`planning.orienting.search.problem.DEFAULT_MAX_NODES`);
    ``max_seconds`` and ``max_memory_mb`` its time and memory.

    Raises
    ------
    NoPlanExists, NotRecognizable
    SearchBudgetExceeded
        More than ``max_nodes`` state sets generated; try backchaining.
    """
    started = time.perf_counter()
    problem = SearchProblem(
        model,
        sensorless=True,
        goal=goal,
        max_action_deg=max_action_deg,
        max_nodes=max_nodes,
        max_seconds=max_seconds,
        max_memory_mb=max_memory_mb,
        algorithm="bfs",
    )
    refuse_unrecognisable(problem)
    start = problem.all_mask
    parent: dict[int, tuple[int, SearchAction] | None] = {start: None}
    frontier = [start]
    previous: list[int] = []
    end = start if problem.terminal(start) else None
    while end is None and frontier:
        found: list[int] = []
        for m in frontier:
            acts = problem.actions(m)
            problem.spend(1 + len(acts))
            for act in acts:
                r = act.result
                if r in parent or r & m == m:
                    continue
                parent[r] = (m, act)
                if problem.terminal(r):
                    end = r
                    break
                found.append(r)
            if end is not None:
                break
        if end is not None:
            break
        found.sort(key=int.bit_count)
        kept: list[int] = []
        pool = previous if len(previous) * len(found) <= 4_000_000 else []
        for r in found:
            problem.tick()  # quadratic in the layer's size
            if len(kept) * len(found) <= 4_000_000 and any(k & r == k for k in kept):
                continue
            if any(k & r == k for k in pool):
                continue
            kept.append(r)
        previous, frontier = kept, kept
    if end is None:
        raise NoPlanExists(diagnose(problem))
    chain: list[tuple[int, SearchAction]] = []
    cur = end
    while (link := parent[cur]) is not None:
        chain.append((cur, link[1]))
        cur = link[0]
    step: Step = problem.goal_step(end)
    for res, act in chain:  # last action first
        step = problem.act_step(act, Node((Branch(None, step, states=problem.labels(res)),)))
    root = Node((Branch(None, step, states=problem.labels(start)),))
    return finish_plan(problem, root, algorithm="bfs", started=started)


def _result(model: OrientingModel, mask: int, action_deg: float) -> int:
    out = 0
    for m in model.outcome_masks_at(mask_states(mask), action_deg):
        out |= m
    return out


def plan_sensorless_backchain(
    model: OrientingModel, *, goal: str = "any", max_action_deg: float = ACTION_MAX_DEG
) -> Plan:
    """Shortest sensorless plan by Goldberg's backchaining (§5.4.2), polynomial time.

    Parameters
    ----------
    model : OrientingModel
        One part (backchaining works on one push function).
    goal : {"any", "edge"}, keyword-only
        With ``"edge"`` the chain starts from the goal edge's resting range, so the
        plan ends on it (or an edge congruent to it).

    Raises
    ------
    InvalidParameters
        More than one part.
    NoPlanExists
        When no run of states fits into the widest run reached (the reason says which
        resting range is too narrow for the minimum action range).
    """
    started = time.perf_counter()
    problem = SearchProblem(model, sensorless=True, goal=goal, max_action_deg=max_action_deg)
    refuse_unrecognisable(problem)
    if len(model.parts) != 1:
        raise InvalidParameters("backchain plans for one part; use bfs for several")
    if not model.deterministic:
        # Backchaining reasons on the push function alone; nondeterministic ranges (shape
        # uncertainty) need the search, or planning.orienting.uncertainty's own backchaining.
        raise InvalidParameters(
            "backchain needs deterministic action ranges (an exact part); use bfs"
        )
    period = model.symmetry_period_deg[0] or 360.0
    m_deg = model.min_action_range_deg
    n = len(model.states)

    # one entry per symmetry class, on the quotient circle of length `period`
    reps: dict[int, int] = {}
    for s, st in enumerate(model.states):
        r = reps.get(st.symmetry_class)
        if r is None or st.theta_deg < model.states[r].theta_deg:
            reps[st.symmetry_class] = s
    cls = sorted(reps.values(), key=lambda s: model.states[s].theta_deg % period)
    phi = np.array([model.states[s].theta_deg % period for s in cls])
    lam = np.array(
        [phi[k] - (model.states[s].theta_deg - model.states[s].resting_range_deg[0])
         for k, s in enumerate(cls)]
    )
    rho = np.array(
        [phi[k] + (model.states[s].resting_range_deg[1] - model.states[s].theta_deg)
         for k, s in enumerate(cls)]
    )
    nc = len(cls)
    phi_x = np.concatenate([phi, phi + period])
    lam_x = np.concatenate([lam, lam + period])
    rho_x = np.concatenate([rho, rho + period])

    if nc == 1:
        chain: list[tuple[int, int]] = [(0, 1)]
    else:
        if goal == "edge":
            g = problem.goal_state[0]
            gcls = model.states[g].symmetry_class
            start = next(k for k, s in enumerate(cls) if model.states[s].symmetry_class == gcls)
        else:
            start = int(np.argmax(rho - lam))
        chain = [(start, 1)]
        width = float(rho[start] - lam[start])
        while chain[-1][1] < nc:
            t = width - m_deg
            if t < 0:
                raise NoPlanExists(_narrow_reason(model, cls[chain[-1][0]], width, m_deg))
            i = np.arange(nc)
            ell = np.searchsorted(phi_x, phi_x[i] + t + _EPS, side="right") - i
            ell = np.clip(ell, 1, nc)
            w = rho_x[i + ell - 1] - lam_x[i]
            w[ell == nc] = period
            best = int(np.lexsort((phi_x[i + ell - 1] - phi_x[i], -w))[0])
            if ell[best] < nc and w[best] <= width + _EPS:
                raise NoPlanExists(_stuck_reason(model, width, m_deg))
            chain.append((best, int(ell[best])))
            width = float(w[best])

    # actions, last link first: run chain[k] is rotated into run chain[k-1]
    actions: list[tuple[float, tuple[float, float]]] = []
    for k in range(len(chain) - 1, 0, -1):
        si, sl = chain[k]
        ti, tl = chain[k - 1]
        lo_t, hi_t = lam_x[ti], rho_x[ti + tl - 1]
        first, last = phi_x[si], phi_x[si + sl - 1]
        a_lo, a_hi = lo_t - first, hi_t - last  # rotations keeping the run inside
        # Prefer a sub-interval in which no state meets an internal boundary of the
        # target run (an outcome that is then one state, not "either neighbour").
        cuts = np.subtract.outer(lam_x[ti + 1 : ti + tl], phi_x[si : si + sl]).ravel()
        cuts = np.sort(cuts[(cuts > a_lo) & (cuts < a_hi)])
        pts = np.concatenate(([a_lo], cuts, [a_hi]))
        g = int(np.argmax(np.diff(pts)))
        lim = max_action_deg
        try:
            actions.append(_fit_action(float(pts[g]), float(pts[g + 1]), period, m_deg, lim))
        except NoPlanExists:
            actions.append(_fit_action(float(a_lo), float(a_hi), period, m_deg, lim))

    # the plan as a tree of single null branches, with the tracked state sets
    masks = [problem.all_mask]
    for a, _ in actions:
        masks.append(_result(model, masks[-1], a))
    if not problem.terminal(masks[-1]):
        raise PlanningError(
            "internal error: the backchaining plan does not collapse the states "
            f"(ends on {problem.labels(masks[-1])}); please report with the part file"
        )
    step: Step = problem.goal_step(masks[-1])
    for k in range(len(actions) - 1, -1, -1):
        a, rng = actions[k]
        node = Node((Branch(None, step, states=problem.labels(masks[k + 1])),))
        here = mask_states(masks[k])
        lab = problem.label
        moves = tuple(
            f"{lab(s)} -> "
            + (lab(om.bit_length() - 1) if om & (om - 1) == 0
               else " | ".join(lab(t) for t in mask_states(om)))
            for s, om in zip(here, model.outcome_masks_at(here, a), strict=True)
        )
        step = Act(a, node, range_deg=rng, transitions=moves)
    root = Node((Branch(None, step, states=problem.labels(problem.all_mask)),))
    del n
    return finish_plan(problem, root, algorithm="backchain", started=started)


def _fit_action(
    lo: float, hi: float, period: float, m_deg: float, lim: float = ACTION_MAX_DEG
) -> tuple[float, tuple[float, float]]:
    """The middle of the widest part of (lo, hi) + k * period inside (-lim, lim)."""
    best: tuple[float, float, float] | None = None
    for k in range(-int(720 // period) - 2, int(720 // period) + 3):
        a, b = max(lo + k * period, -lim), min(hi + k * period, lim)
        if b - a <= 0:
            continue
        c = 0.5 * (a + b)
        if best is None or (b - a, -abs(c)) > (best[1] - best[0], -abs(best[2])):
            best = (a, b, c)
    if best is None or best[1] - best[0] < m_deg - _EPS:
        raise NoPlanExists(
            f"backchaining needs an action beyond +-{lim:g} deg (or a range narrower than "
            f"{m_deg:g} deg there); use --algorithm bfs"
        )
    return best[2], (best[0], best[1])


def _narrow_reason(model: OrientingModel, s: int, width: float, m_deg: float) -> str:
    st = model.states[s]
    return (
        f"the widest resting range (edge ({st.edge[0]},{st.edge[1]}), {width:.2f} deg) is "
        f"narrower than the minimum action range of {m_deg:g} deg; lower [planner] "
        "min_action_range_deg"
    )


def _stuck_reason(model: OrientingModel, width: float, m_deg: float) -> str:
    name = model.parts[0].name
    return (
        f"no sensorless plan for part {name!r} with action ranges of at least {m_deg:g} deg: "
        f"no run of stable orientations fits into the widest collapsible range "
        f"({width:.2f} deg)"
    )
