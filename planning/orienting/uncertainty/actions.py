"""Deterministic and nondeterministic action ranges over a variational class (§6.4).

For start state ``i`` and target ``j`` of a qualitative shape, an instance goes to ``j``
exactly for the actions in ``(lambda_j' - psi_i', rho_j' - psi_i')``. Bounding each
term over the class (:mod:`planning.orienting.uncertainty.effects`) gives the *possible* range

    P_ij = (min lambda_j' - max psi_i', max rho_j' - min psi_i')

(the thesis's ``[lambda_j^min - psi_i^max, ...]``), which contains every instance's
range. Cutting (-180, 180) at every end of every ``P_ij`` gives pieces whose outcome
set is ``{j : piece inside P_ij}``: one element is a *deterministic* action range (the
thesis's ``(lambda_j^max - psi_i^min, rho_j^min - psi_i^max)``), several a
*nondeterministic* one. This generalises §6.4.2, where a nondeterministic range holds a
state and one neighbour: when a deterministic range vanishes (§6.4.1, uncertainty of
the start orientation larger than a resting range) the possible ranges of three or more
states overlap and the piece lists them all. Every piece has at least one outcome,
since every instance's resting ranges cover the circle.

For a state that is stable only in some qualitative shapes (§6.10.2) the *composite*
ranges take the union over the shapes containing it. With ``sharpen=True`` the limits
at the start edge's own endpoints use the joint bounds of
:mod:`planning.orienting.uncertainty.sharpen` instead of the independence assumption.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass

from planning.orienting.model import ACTION_MAX_DEG, ActionRange, OrientingModel
from planning.orienting.uncertainty.effects import ClassEffects
from planning.orienting.uncertainty.qualitative import QualitativeShape
from planning.orienting.uncertainty.sharpen import shared_vertex_deviation

__all__ = [
    "PossibleRange",
    "RepresentativeAction",
    "RestingLimits",
    "action_ranges_from_possible",
    "deterministic_only",
    "possible_ranges",
    "representative_actions",
]

_CUT_TOL_DEG = 1e-9


@dataclass(frozen=True, slots=True)
class PossibleRange:
    """Actions (open interval, deg, unwrapped) that may take the start state to ``target``.

    ``target`` is a hull-edge index; ``hi_deg - lo_deg >= 360`` means every action.
    """

    target: int
    lo_deg: float
    hi_deg: float


@dataclass(frozen=True, slots=True)
class RepresentativeAction:
    """The middle of an overlap range of a set of states (§6.4.3).

    Attributes
    ----------
    action_deg : float
    lo_deg, hi_deg : float
        The overlap range.
    outcomes : tuple of frozenset of int
        Per member state (sorted), its possible resulting states.
    deterministic : bool
        Every member has a single outcome.
    """

    action_deg: float
    lo_deg: float
    hi_deg: float
    outcomes: tuple[frozenset[int], ...]
    deterministic: bool


def _wrap180(x: float) -> float:
    return (x + 180.0) % 360.0 - 180.0


class RestingLimits:
    """The resting-range limits of a class: nominal limit offsets and deviation bounds.

    Built once per class (``sharpen``: the joint bounds of
    :mod:`planning.orienting.uncertainty.sharpen` at the start edge's own endpoints) and
    passed to :func:`possible_ranges` for every start state; deviation bounds are cached.
    """

    def __init__(self, fx: ClassEffects, sharpen: bool) -> None:
        self.fx = fx
        self.m = fx.m
        self.sharpen = sharpen
        self._dev: dict[tuple[int, int], tuple[float, float]] = {}

    def angle(self, p: int) -> float:
        """Unwrapped direction of hull vertex position p from the com (deg)."""
        return float(self.fx.vertex_angle_deg[p % self.m]) + 360.0 * (p // self.m)

    def lo_offset(self, j: int, p: int) -> float:
        """Nominal lo limit of edge j at vertex position p in [j+1, j+m], minus theta_j."""
        fx = self.fx
        first = _wrap180(float(fx.peak_deg[(j + 1) % self.m] - fx.theta_deg[j]))
        return first - (self.angle(p) - self.angle(j + 1))

    def hi_offset(self, j: int, p: int) -> float:
        """Nominal hi limit of edge j at vertex position p in [j-m+1, j], minus theta_j."""
        fx = self.fx
        first = _wrap180(float(fx.peak_deg[j] - fx.theta_deg[j]))
        return first + (self.angle(j) - self.angle(p))

    def deviation(self, i: int, p: int) -> tuple[float, float]:
        """Bounds of (limit' - limit) - (theta_i' - theta_i) at vertex p from edge i."""
        t = p % self.m
        key = (i, t)
        if key not in self._dev:
            if self.sharpen and t in (i, (i + 1) % self.m):
                self._dev[key] = shared_vertex_deviation(self.fx, i, t)
            else:
                w = float(self.fx.delta_deg[t] + self.fx.epsilon_deg[i])
                self._dev[key] = (-w, w)
        return self._dev[key]


def possible_ranges(
    fx: ClassEffects,
    shapes: Iterable[QualitativeShape],
    start: int,
    *,
    sharpen: bool = False,
    limits: RestingLimits | None = None,
) -> tuple[PossibleRange, ...]:
    """Possible ranges of every target from hull edge ``start`` over the given shapes.

    Only shapes in which ``start`` is stable contribute (composite ranges, §6.10.2).
    Identical ranges are listed once. ``limits``: the class's :class:`RestingLimits`
    (built from ``fx`` and ``sharpen`` when None), to share its cache between states.
    """
    lim = limits if limits is not None else RestingLimits(fx, sharpen)
    theta_i = float(fx.theta_deg[start])
    out: dict[tuple[int, float, float], PossibleRange] = {}
    seen: set[tuple[int, tuple[int, ...], tuple[int, ...]]] = set()
    for shape in shapes:
        if start not in shape.stable:
            continue
        for j, lo_c, hi_c in zip(
            shape.stable, shape.lo_candidates, shape.hi_candidates, strict=True
        ):
            if (j, lo_c, hi_c) in seen:  # many shapes share a target's limits
                continue
            seen.add((j, lo_c, hi_c))
            base = float(fx.theta_deg[j]) - theta_i
            lo = min(base + lim.lo_offset(j, p) + lim.deviation(start, p)[0] for p in lo_c)
            hi = max(base + lim.hi_offset(j, p) + lim.deviation(start, p)[1] for p in hi_c)
            shift = 360.0 * math.floor((lo + 180.0) / 360.0)
            key = (j, round(lo - shift, 9), round(hi - shift, 9))
            if key not in out:
                out[key] = PossibleRange(j, lo - shift, hi - shift)
    return tuple(out.values())


def action_ranges_from_possible(
    possible: Iterable[PossibleRange], state_of_edge: dict[int, int]
) -> tuple[ActionRange, ...]:
    """Cut (-180, 180) into action ranges with one outcome set each (§6.4.1-6.4.2).

    Parameters
    ----------
    possible : iterable of PossibleRange
        Lower ends already in [-180, 180).
    state_of_edge : dict
        Hull-edge index -> state index in the model.

    Returns
    -------
    tuple of ActionRange, sorted, covering (-180, 180) up to the cut points; adjacent
    pieces with equal outcome sets are merged.
    """
    full: set[int] = set()
    segs: list[tuple[float, float, int]] = []
    cuts = [-ACTION_MAX_DEG, ACTION_MAX_DEG]
    for pr in possible:
        s = state_of_edge[pr.target]
        if pr.hi_deg - pr.lo_deg >= 360.0:
            full.add(s)
            continue
        lo, hi = pr.lo_deg, pr.hi_deg
        if hi <= ACTION_MAX_DEG:
            segs.append((lo, hi, s))
            cuts += [lo, hi]
        else:
            segs.append((lo, ACTION_MAX_DEG, s))
            segs.append((-ACTION_MAX_DEG, hi - 360.0, s))
            cuts += [lo, hi - 360.0]
    cuts.sort()
    pts = [cuts[0]]
    for x in cuts[1:]:
        if x - pts[-1] > _CUT_TOL_DEG:
            pts.append(x)
    out: list[ActionRange] = []
    for x0, x1 in itertools.pairwise(pts):
        mid = 0.5 * (x0 + x1)
        outcome = frozenset(full | {s for lo, hi, s in segs if lo < mid < hi})
        if not outcome:
            raise RuntimeError(  # a bug, never bad input: instances' ranges cover the circle
                f"action range ({x0:.6g}, {x1:.6g}) has no possible outcome"
            )
        if out and out[-1].outcome == outcome:
            out[-1] = ActionRange(out[-1].lo_deg, x1, outcome)
        else:
            out.append(ActionRange(x0, x1, outcome))
    return tuple(out)


def representative_actions(
    model: OrientingModel, states: Iterable[int]
) -> tuple[RepresentativeAction, ...]:
    """Representative actions of a set of states: the middle of each usable overlap range."""
    return tuple(
        RepresentativeAction(
            action_deg=o.representative_deg,
            lo_deg=o.lo_deg,
            hi_deg=o.hi_deg,
            outcomes=o.outcomes,
            deterministic=all(len(x) == 1 for x in o.outcomes),
        )
        for o in model.overlaps(states)
    )


def deterministic_only(model: OrientingModel) -> OrientingModel:
    """The model with every nondeterministic action made useless (its outcome: every state).

    A plan exists on the result iff one exists using deterministic actions only: an
    action that may lead anywhere restarts the problem, so the subtree after the last
    such action in any plan is a plan without them. Used to show where
    nondeterministic actions are needed (Fig. 6.14).
    """
    every = model.all_states
    ranges = tuple(
        tuple(r if len(r.outcome) == 1 else ActionRange(r.lo_deg, r.hi_deg, every) for r in rs)
        for rs in model.action_ranges
    )
    return OrientingModel(
        parts=model.parts,
        states=model.states,
        action_ranges=ranges,
        min_action_range_deg=model.min_action_range_deg,
        symmetry_period_deg=model.symmetry_period_deg,
    )
