"""Hand-built orienting models for the planner tests (and a test of the builder itself).

``synthetic_model`` turns a list of resting ranges into an :class:`OrientingModel` the
way the thesis describes (§5.2.5): the action range from state i to state j is
``(lambda_j - psi_i, rho_j - psi_i)``. This is written independently of
``planning.mechanics.push`` on purpose, so the planners can be checked against models whose
answer is known by construction, including nondeterministic outcomes (ch. 6).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planning.orienting.model import ActionRange, OrientingModel, StableState, overlap_ranges
from planning.part import Part, make_part


@dataclass(frozen=True)
class SynthState:
    theta_deg: float
    lo_deg: float
    hi_deg: float
    reading: tuple[int, int]
    symmetry_class: int | None = None


def _polygon(n: int, name: str, goal_edge: tuple[int, int] | None) -> Part:
    k = max(n, 3)
    ang = np.linspace(0.0, 2 * math.pi, k, endpoint=False)
    pts = np.stack([np.cos(ang) * 10.0, np.sin(ang) * 10.0], axis=1)
    return make_part(name, pts, goal_edge=goal_edge)


def synthetic_model(
    parts: Sequence[Sequence[SynthState]],
    *,
    names: Sequence[str] | None = None,
    periods: Sequence[float | None] | None = None,
    goal_state: Sequence[int | None] | None = None,
    min_action_range_deg: float = 5.0,
    nondeterministic_deg: float = 0.0,
) -> OrientingModel:
    """Build a model from per-part resting ranges (open intervals, mod 360).

    ``nondeterministic_deg`` > 0 puts a range of that width around every boundary whose
    outcome is both neighbours (shape uncertainty).
    """
    names = list(names or [f"P{k}" for k in range(len(parts))])
    periods = list(periods or [None] * len(parts))
    goal_state = list(goal_state or [None] * len(parts))
    plist: list[Part] = []
    states: list[StableState] = []
    for p, sts in enumerate(parts):
        part = _polygon(len(sts), names[p], None)
        edges = part.hull_edges
        if goal_state[p] is not None:
            part = _polygon(len(sts), names[p], edges[goal_state[p]])
        plist.append(part)
        for k, s in enumerate(sts):
            states.append(
                StableState(
                    part=names[p],
                    part_index=p,
                    edge=edges[k],
                    theta_deg=s.theta_deg % 360.0,
                    diameter_mm=float(s.reading[0]),
                    resting_range_deg=(s.lo_deg, s.hi_deg),
                    reading=s.reading,
                    symmetry_class=k if s.symmetry_class is None else s.symmetry_class,
                )
            )
    ranges = []
    for _i, si in enumerate(states):
        mine = [j for j, sj in enumerate(states) if sj.part_index == si.part_index]
        bounds = []
        for j in mine:
            lo = states[j].resting_range_deg[0]
            bounds.append(((lo - si.theta_deg + 180.0) % 360.0) - 180.0)
        bounds = sorted(set(b for b in bounds if -180.0 < b < 180.0))
        cuts = [-180.0, *bounds, 180.0]
        out: list[ActionRange] = []
        for a, b in itertools.pairwise(cuts):
            mid = si.theta_deg + 0.5 * (a + b)
            out.append(ActionRange(a, b, frozenset({_resting(states, mine, mid)})))
        if nondeterministic_deg > 0.0:
            out = _blur(out, nondeterministic_deg)
        ranges.append(tuple(out))
    return OrientingModel(
        parts=tuple(plist),
        states=tuple(states),
        action_ranges=tuple(ranges),
        min_action_range_deg=min_action_range_deg,
        symmetry_period_deg=tuple(periods),
    )


def _resting(states: Sequence[StableState], mine: Sequence[int], theta: float) -> int:
    for j in mine:
        lo, hi = states[j].resting_range_deg
        if (theta - lo) % 360.0 < (hi - lo) % 360.0 or hi - lo >= 360.0:
            return j
    raise AssertionError(f"no resting range holds {theta}")


def _blur(ranges: list[ActionRange], w: float) -> list[ActionRange]:
    """Outcome at alpha = every deterministic outcome within w/2 of alpha."""
    h = w / 2

    def at(x: float) -> frozenset[int]:
        x = min(max(x, -179.999999), 179.999999)
        return next(r.outcome for r in ranges if r.lo_deg <= x <= r.hi_deg)

    cuts = {-180.0, 180.0}
    for r in ranges[:-1]:
        for c in (r.hi_deg - h, r.hi_deg + h):
            if -180.0 < c < 180.0:
                cuts.add(c)
    pts = sorted(cuts)
    out: list[ActionRange] = []
    for a, b in itertools.pairwise(pts):
        m = 0.5 * (a + b)
        o = at(m) | at(m - h) | at(m + h)
        if out and out[-1].outcome == o:
            out[-1] = ActionRange(out[-1].lo_deg, b, o)
        else:
            out.append(ActionRange(a, b, o))
    return out


def ring(
    thetas: Sequence[float], readings: Sequence[int], *, noise: int = 0
) -> list[SynthState]:
    """States at ``thetas`` with resting ranges bounded halfway between neighbours."""
    th = sorted(t % 360.0 for t in thetas)
    n = len(th)
    out = []
    for k in range(n):
        prev = th[k - 1] - (360.0 if k == 0 else 0.0)
        nxt = th[(k + 1) % n] + (360.0 if k == n - 1 else 0.0)
        lo = 0.5 * (prev + th[k]) if n > 1 else th[k] - 180.0
        hi = 0.5 * (th[k] + nxt) if n > 1 else th[k] + 180.0
        r = readings[k]
        out.append(SynthState(th[k], lo, hi, (max(0, r - noise), r + noise)))
    return out


def test_synthetic_ranges_partition_the_action_interval() -> None:
    """Every state's action ranges cover (-180, 180) without gaps and lead to states of
    its own part."""
    m = synthetic_model([ring([0, 80, 200], [1, 1, 2]), ring([10, 190], [1, 1])])
    for s, rs in enumerate(m.action_ranges):
        assert rs[0].lo_deg == -180.0 and rs[-1].hi_deg == 180.0
        for a, b in itertools.pairwise(rs):
            assert a.hi_deg == b.lo_deg
        for r in rs:
            assert all(m.states[t].part_index == m.states[s].part_index for t in r.outcome)


def test_synthetic_identity_action_keeps_the_state() -> None:
    """A zero rotation leaves every state where it is (psi_i lies in its own range)."""
    m = synthetic_model([ring([0, 80, 200, 300], [1, 2, 3, 4])])
    for s, rs in enumerate(m.action_ranges):
        (hit,) = [r for r in rs if r.lo_deg < 0.0 < r.hi_deg]
        assert hit.outcome == frozenset({s})


# ------------------------------------------------------------------ brute force


def goal_sets(model: OrientingModel, goal: str) -> list[frozenset[int]]:
    """The sets of states a plan may end in (written from the contract, not the planner)."""
    out: dict[object, set[int]] = {}
    for s, st in enumerate(model.states):
        if goal == "any":
            out.setdefault((st.part_index, st.symmetry_class), set()).add(s)
    if goal == "edge":
        for p, part in enumerate(model.parts):
            g = next(
                s
                for s, st in enumerate(model.states)
                if st.part_index == p and st.edge == part.goal_edge
            )
            cls = model.states[g].symmetry_class
            out[p] = {
                s
                for s, st in enumerate(model.states)
                if st.part_index == p and st.symmetry_class == cls
            }
    return [frozenset(v) for v in out.values()]


def consistent_sets(
    model: OrientingModel, states: frozenset[int], sensorless: bool
) -> set[frozenset[int]]:
    """Every distinct set of states consistent with one reading."""
    if sensorless:
        return {states}
    out = set()
    lo = min(model.states[s].reading[0] for s in states)
    hi = max(model.states[s].reading[1] for s in states)
    for r in range(lo, hi + 1):
        c = frozenset(
            s for s in states if model.states[s].reading[0] <= r <= model.states[s].reading[1]
        )
        if c:
            out.add(c)
    return out


def usable_results(model: OrientingModel, states: frozenset[int]) -> set[frozenset[int]]:
    """Result sets of every usable action: any window of at least the minimum width, its
    result the union of the overlap ranges it meets (the contract of the planners)."""
    ovs = overlap_ranges(model, states)
    out = set()
    for i in range(len(ovs)):
        acc: frozenset[int] = frozenset()
        for k in range(i, len(ovs)):
            acc = acc | ovs[k].result
            if ovs[k].hi_deg - ovs[i].lo_deg >= model.min_action_range_deg - 1e-9:
                out.add(acc)
                break
    return out


def brute_force_worst(
    model: OrientingModel, *, goal: str = "any", sensorless: bool = False, max_depth: int = 6
) -> int | None:
    """Smallest worst-case number of actions by exhaustive depth-limited minimax."""
    goals = goal_sets(model, goal)
    memo: dict[tuple[frozenset[int], int], bool] = {}

    def solvable(states: frozenset[int], depth: int) -> bool:
        if any(states <= g for g in goals):
            return True
        if depth == 0:
            return False
        key = (states, depth)
        if key in memo:
            return memo[key]
        ok = False
        for res in usable_results(model, states):
            if all(solvable(c, depth - 1) for c in consistent_sets(model, res, sensorless)):
                ok = True
                break
        memo[key] = ok
        return ok

    start = consistent_sets(model, model.all_states, sensorless)
    for d in range(max_depth + 1):
        if all(solvable(c, d) for c in start):
            return d
    return None
