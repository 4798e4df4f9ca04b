"""Orienting parts with shape uncertainty (thesis ch. 6 and App. C).

Modules, one concept each:

* :mod:`~planning.orienting.uncertainty.tolerance` - the variational class of §6.1, its assumption
  checks and the App. C centre-of-mass locus;
* :mod:`~planning.orienting.uncertainty.effects` - edge orientation, diameter and resting-limit
  bounds (§6.2);
* :mod:`~planning.orienting.uncertainty.stability` - shrunken / expanded stability regions and
  the always / sometimes / never stable classification (§6.3);
* :mod:`~planning.orienting.uncertainty.qualitative` - qualitative shapes (§6.10);
* :mod:`~planning.orienting.uncertainty.actions` - deterministic and nondeterministic action
  ranges, representative actions (§6.4);
* :mod:`~planning.orienting.uncertainty.sharpen` - joint bounds tighter than the independence
  assumption (§6.6);
* :mod:`~planning.orienting.uncertainty.symmetry` - symmetric instances (§6.6);
* :mod:`~planning.orienting.uncertainty.build` - the
  :class:`~planning.orienting.model.OrientingModel` of a class, searched by the ordinary
  planners, and the shape-tracked model of §6.10;
* :mod:`~planning.orienting.uncertainty.planner` - :func:`plan_orienting_uncertain`, one call from
  toleranced parts to a plan;
* :mod:`~planning.orienting.uncertainty.backchain` - §6.7's backchaining condition and plan;
* :mod:`~planning.orienting.uncertainty.verify` - a plan executed on sampled instances;
* :mod:`~planning.orienting.uncertainty.analysis` - largest tolerance that still has a plan, and
  the designer's report.

What a user gets (``celld plan PART.toml --station STATION.toml`` with a
``[part.tolerance]`` table, ``vertex_mm`` and optionally ``com_mm``):

* a plan in the ordinary ``celld.plan/1`` format that ends on the goal edge for *every*
  instance of the class: every vertex anywhere in its ``vertex_mm`` disc, the centre of
  mass anywhere in its ``com_mm`` disc (estimated by App. C when ``com_mm`` is absent
  and the part gives no ``com``). Reading intervals cover the whole diameter range of a
  state plus the curtain noise; actions are the middles of overlap ranges at least
  ``min_action_range_deg`` wide, possibly nondeterministic (several outcomes, each
  handled by the tree);
* exit 2 and one line on stderr when no plan exists (``NoPlanExists.reason``), also for
  a class that holds a symmetric instance (``SymmetricClass``);
* nonconvex outlines (beyond the thesis) are modelled on their convex hull, which is all
  the mechanics see, as long as no other vertex can reach the hull and the outline
  cannot cross itself;
* exit 1 when the tolerance breaks an assumption of §6.1 (``ToleranceModelInvalid``,
  naming the vertices or edge) or ``com_mm`` is missing for a part with a given ``com``.

Entry points: :func:`plan_orienting_uncertain` (what ``celld plan`` calls) and
:func:`build_toleranced_model` (the model the planners search).
"""

from planning.orienting.uncertainty.build import (
    TolerancedModel,
    TolerancedState,
    build_toleranced_model,
    combine_toleranced_models,
)
from planning.orienting.uncertainty.planner import build_toleranced_models, plan_orienting_uncertain
from planning.orienting.uncertainty.stability import Stability
from planning.orienting.uncertainty.tolerance import ToleranceModel, make_tolerance_model

__all__ = [
    "Stability",
    "ToleranceModel",
    "TolerancedModel",
    "TolerancedState",
    "build_toleranced_model",
    "build_toleranced_models",
    "combine_toleranced_models",
    "make_tolerance_model",
    "plan_orienting_uncertain",
]
