"""The orienting model of a toleranced part class (thesis §6.4-6.5, 6.9, 6.10).

:func:`build_toleranced_model` turns a nominal part, its tolerances and the curtain into
the same :class:`~planning.orienting.model.OrientingModel` the exact planners search, so the
sensor-based AND/OR search and the sensorless search plan for the whole class:

* **states**: every hull edge that is stable for some instance (always or sometimes
  stable, §6.3), sorted by nominal resting orientation; ``theta_deg`` and
  ``diameter_mm`` are nominal, ``reading`` is the curtain's range over the whole
  diameter range (widened by the curtain noise, §6.5);
* **action ranges**: per state, the deterministic and nondeterministic (several
  outcomes) ranges of §6.4, composite over the qualitative shapes (§6.10), optionally
  sharpened (§6.6);
* :func:`shape_tracked_model`: the sharper model whose states are (qualitative shape,
  edge) pairs (§6.10);
* refusals: assumptions of §6.1 (:class:`~planning.errors.ToleranceModelInvalid`), a
  symmetric nominal shape or a class containing a symmetric instance
  (:class:`~planning.errors.SymmetricClass`).

A plan found on this model works for every instance: every instance's outcome is in
the predicted outcome set of every action and its reading in the predicted range.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planning.errors import InvalidParameters, SymmetricClass
from planning.mechanics.push import DIAMETER_REL_TOL, push_diameter_period_deg
from planning.orienting.model import ActionRange, OrientingModel, StableState
from planning.orienting.sensor import Curtain
from planning.orienting.uncertainty.actions import (
    RestingLimits,
    action_ranges_from_possible,
    possible_ranges,
)
from planning.orienting.uncertainty.effects import ClassEffects, class_effects
from planning.orienting.uncertainty.qualitative import (
    DEFAULT_MAX_SHAPES,
    QualitativeShape,
    qualitative_shapes,
)
from planning.orienting.uncertainty.stability import EdgeStability, Stability, stability_regions
from planning.orienting.uncertainty.symmetry import symmetric_instance
from planning.orienting.uncertainty.tolerance import (
    DEFAULT_COM_SAMPLES,
    DEFAULT_SAFETY_FACTOR,
    ToleranceModel,
    make_tolerance_model,
)
from planning.part import Part

__all__ = [
    "TolerancedModel",
    "TolerancedState",
    "build_toleranced_model",
    "combine_toleranced_models",
    "shape_tracked_model",
]

_log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class TolerancedState:
    """What the class knows about one state beyond :class:`~planning.orienting.model.StableState`.

    Attributes
    ----------
    hull_index : int
    edge : (int, int)
    stability : Stability
        ALWAYS or SOMETIMES (never-stable edges are no state).
    theta_range_deg : (float, float)
        Resting orientation over the class, ``theta +- epsilon`` (unwrapped around theta).
    diameter_range_mm : (float, float)
        Height over the class.
    reading : (int, int)
        Curtain readings over the class, noise included.
    """

    hull_index: int
    edge: tuple[int, int]
    stability: Stability
    theta_range_deg: tuple[float, float]
    diameter_range_mm: tuple[float, float]
    reading: tuple[int, int]


@dataclass(frozen=True, slots=True, eq=False)
class TolerancedModel:
    """A toleranced class ready to plan: the model and everything behind it.

    Attributes
    ----------
    model : OrientingModel
        What the planners search.
    tolerance : ToleranceModel
    effects : ClassEffects
    stability : tuple of EdgeStability
        Hull order.
    shapes : tuple of QualitativeShape
        One for a single-qualitative-shape class.
    states : tuple of TolerancedState
        Same order as ``model.states``.
    sharpened : bool
    """

    model: OrientingModel
    tolerance: ToleranceModel
    effects: ClassEffects
    stability: tuple[EdgeStability, ...]
    shapes: tuple[QualitativeShape, ...]
    states: tuple[TolerancedState, ...]
    sharpened: bool

    @property
    def sometimes_stable(self) -> tuple[int, ...]:
        """Hull indices of the sometimes-stable edges."""
        return tuple(s.hull_index for s in self.stability if s.stability is Stability.SOMETIMES)

    @property
    def nondeterministic(self) -> bool:
        """Some action range has several outcomes."""
        return any(len(r.outcome) > 1 for rs in self.model.action_ranges for r in rs)


def _check_symmetry(tm: ToleranceModel) -> None:
    part = tm.part
    period = push_diameter_period_deg(part)
    if period < 360.0 - 1e-9:
        raise SymmetricClass(
            f"part {part.name!r}: the nominal shape is symmetric (push-diameter period "
            f"{period:g} deg), so its class contains a symmetric instance and no plan can "
            "orient every instance uniquely; plan the nominal shape up to symmetry instead"
        )
    witness = symmetric_instance(tm)
    if witness is not None:
        x, y = witness.com_mm
        raise SymmetricClass(
            f"part {part.name!r}: the class contains an instance with {witness.order}-fold "
            f"rotational symmetry about its centre of mass (at [{x:.4g}, {y:.4g}] mm); no plan "
            f"can orient that instance uniquely (§6.6); reduce vertex_mm or com_mm"
        )


def build_toleranced_model(
    part: Part,
    curtain: Curtain,
    *,
    vertex_mm: float,
    com_mm: float | None = None,
    min_action_range_deg: float = 5.0,
    sharpen: bool = True,
    max_shapes: int = DEFAULT_MAX_SHAPES,
    com_samples: int = DEFAULT_COM_SAMPLES,
    safety_factor: float = DEFAULT_SAFETY_FACTOR,
    rng: np.random.Generator | int | None = 0,
    part_index: int = 0,
) -> TolerancedModel:
    """Build the orienting model of a toleranced part class.

    Parameters
    ----------
    part : Part
        Nominal part (convex).
    curtain : Curtain
    vertex_mm : float, keyword-only
        Vertex disc radius (``[part.tolerance].vertex_mm``).
    com_mm : float or None, keyword-only
        Centre-of-mass disc radius; None estimates it (App. C, uniform density only).
    min_action_range_deg : float, keyword-only
        Overlap ranges narrower than this are not used (§4.3).
    sharpen : bool, keyword-only
        Use the joint bounds of §6.6 for transitions to adjacent edges (default); False
        reproduces the thesis's independence assumption.
    max_shapes : int, keyword-only
        Largest number of qualitative shapes to enumerate.
    com_samples, safety_factor, rng : keyword-only
        For the centre-of-mass estimate.
    part_index : int, keyword-only
        Index of the part in the model (for several part shapes, §6.9).

    Raises
    ------
    InvalidParameters, ToleranceModelInvalid, SymmetricClass
    """
    if not (min_action_range_deg >= 0.0):
        raise InvalidParameters(f"min_action_range_deg: expected >= 0, got {min_action_range_deg}")
    tm = make_tolerance_model(
        part,
        vertex_mm=vertex_mm,
        com_mm=com_mm,
        samples=com_samples,
        safety_factor=safety_factor,
        rng=rng,
    )
    _check_symmetry(tm)
    fx: ClassEffects = class_effects(tm)
    stab = stability_regions(fx)
    shapes = qualitative_shapes(stab, max_shapes=max_shapes)
    edges = [s.hull_index for s in stab if s.stability is not Stability.NEVER]
    edges.sort(key=lambda k: float(fx.theta_deg[k]))
    state_of_edge = {k: idx for idx, k in enumerate(edges)}
    limits = RestingLimits(fx, sharpen)
    ranges: list[tuple[ActionRange, ...]] = []
    for k in edges:
        pr = possible_ranges(fx, shapes, k, sharpen=sharpen, limits=limits)
        ranges.append(action_ranges_from_possible(pr, state_of_edge))
    states: list[StableState] = []
    extra: list[TolerancedState] = []
    for idx, k in enumerate(edges):
        theta = float(fx.theta_deg[k])
        lo_off = [
            limits.lo_offset(k, p)
            for sh in shapes
            if k in sh.stable
            for p in sh.lo_candidates[sh.stable.index(k)]
        ]
        hi_off = [
            limits.hi_offset(k, p)
            for sh in shapes
            if k in sh.stable
            for p in sh.hi_candidates[sh.stable.index(k)]
        ]
        lo = theta + min(-1e-6, float(np.mean(lo_off)))
        hi = theta + max(1e-6, float(np.mean(hi_off)))
        d_lo, d_hi = float(fx.diameter_lo_mm[k]), float(fx.diameter_hi_mm[k])
        # a beam within numerical tolerance of either extreme counts both ways, as in
        # the nominal build (planning.orienting.build)
        reading = curtain.reading_range(d_lo, d_hi, tol_mm=DIAMETER_REL_TOL * part.size_mm)
        states.append(
            StableState(
                part=part.name,
                part_index=part_index,
                edge=fx.edges[k],
                theta_deg=theta,
                diameter_mm=float(fx.diameter_mm[k]),
                resting_range_deg=(lo, hi),
                reading=reading,
                symmetry_class=idx,
            )
        )
        eps = float(fx.epsilon_deg[k])
        extra.append(
            TolerancedState(
                hull_index=k,
                edge=fx.edges[k],
                stability=stab[k].stability,
                theta_range_deg=(theta - eps, theta + eps),
                diameter_range_mm=(d_lo, d_hi),
                reading=reading,
            )
        )
    model = OrientingModel(
        parts=(part,),
        states=tuple(states),
        action_ranges=tuple(ranges),
        min_action_range_deg=float(min_action_range_deg),
        symmetry_period_deg=(None,),
    )
    _log.debug(
        "toleranced model of %s: %d states, %d shapes, vertex_mm=%g com_mm=%g",
        part.name,
        len(states),
        len(shapes),
        tm.vertex_mm,
        tm.com_mm,
    )
    return TolerancedModel(
        model=model,
        tolerance=tm,
        effects=fx,
        stability=stab,
        shapes=shapes,
        states=tuple(extra),
        sharpened=sharpen,
    )


def combine_toleranced_models(models: Sequence[TolerancedModel]) -> OrientingModel:
    """One model for several toleranced part shapes (§6.9): states side by side.

    Actions of one part never lead to another part's states; the planners' recognition
    of several parts (§5.7) then applies unchanged.
    """
    if not models:
        raise InvalidParameters("combine_toleranced_models: expected at least one model")
    states: list[StableState] = []
    ranges: list[tuple[ActionRange, ...]] = []
    parts: list[Part] = []
    offset = 0
    for pi, tm in enumerate(models):
        m = tm.model
        parts.append(m.parts[0])
        for s in m.states:
            states.append(
                StableState(
                    part=s.part,
                    part_index=pi,
                    edge=s.edge,
                    theta_deg=s.theta_deg,
                    diameter_mm=s.diameter_mm,
                    resting_range_deg=s.resting_range_deg,
                    reading=s.reading,
                    symmetry_class=s.symmetry_class + offset,
                )
            )
        for rs in m.action_ranges:
            ranges.append(
                tuple(
                    ActionRange(r.lo_deg, r.hi_deg, frozenset(o + offset for o in r.outcome))
                    for r in rs
                )
            )
        offset += len(m.states)
    return OrientingModel(
        parts=tuple(parts),
        states=tuple(states),
        action_ranges=tuple(ranges),
        min_action_range_deg=min(tm.model.min_action_range_deg for tm in models),
        symmetry_period_deg=tuple(None for _ in models),
    )


def shape_tracked_model(tmod: TolerancedModel, *, sharpen: bool | None = None) -> OrientingModel:
    """A model whose states are (qualitative shape, edge) pairs (§6.10, sharper).

    The composite ranges of :func:`~planning.orienting.uncertainty.build.build_toleranced_model`
    forget which shape the part has: an action from an edge may lead to any outcome of
    any shape in which the edge is stable. A real instance keeps its shape, so here
    every state carries its shape, outcomes stay within it, and readings (which do not
    depend on the shape) are the edge's. States of one edge in different shapes share a
    ``symmetry_class`` (the edge), so a belief is *known* once the edge is, whatever the
    shape: the planners then end on the goal edge without recognising the shape. The
    model is as sound as the composite one and never coarser, at the price of up to
    ``shapes x edges`` states.
    """
    fx = tmod.effects
    use = tmod.sharpened if sharpen is None else sharpen
    limits = RestingLimits(fx, use)
    base = {ts.hull_index: (st, ts) for st, ts in zip(tmod.model.states, tmod.states, strict=True)}
    edge_class = {k: i for i, k in enumerate(base)}
    states: list[StableState] = []
    index: list[dict[int, int]] = []
    for shape in tmod.shapes:
        mine: dict[int, int] = {}
        for k in sorted(shape.stable, key=lambda e: float(fx.theta_deg[e])):
            st, _ = base[k]
            mine[k] = len(states)
            states.append(
                StableState(
                    part=st.part,
                    part_index=st.part_index,
                    edge=st.edge,
                    theta_deg=st.theta_deg,
                    diameter_mm=st.diameter_mm,
                    resting_range_deg=st.resting_range_deg,
                    reading=st.reading,
                    symmetry_class=edge_class[k],
                )
            )
        index.append(mine)
    ranges = []
    for shape, mine in zip(tmod.shapes, index, strict=True):
        for k in sorted(shape.stable, key=lambda e: float(fx.theta_deg[e])):
            pr = possible_ranges(fx, [shape], k, sharpen=use, limits=limits)
            ranges.append(action_ranges_from_possible(pr, mine))
    return OrientingModel(
        parts=tmod.model.parts,
        states=tuple(states),
        action_ranges=tuple(ranges),
        min_action_range_deg=tmod.model.min_action_range_deg,
        symmetry_period_deg=tmod.model.symmetry_period_deg,
    )
