"""Orienting parts with shape uncertainty (thesis ch. 6 and App. C).

Modules, one concept each:

* :mod:`~planning.uncertainty.tolerance` - the variational class of §6.1, its assumption
  checks and the App. C centre-of-mass locus;
* :mod:`~planning.uncertainty.effects` - edge orientation, diameter and resting-limit
  bounds (§6.2);
* :mod:`~planning.uncertainty.stability` - shrunken / expanded stability regions and
  the always / sometimes / never stable classification (§6.3);
* :mod:`~planning.uncertainty.qualitative` - qualitative shapes (§6.10);
* :mod:`~planning.uncertainty.actions` - deterministic and nondeterministic action
  ranges, representative actions (§6.4);
* :mod:`~planning.uncertainty.sharpen` - joint bounds tighter than the independence
  assumption (§6.6);
* :mod:`~planning.uncertainty.symmetry` - symmetric instances (§6.6);
* :mod:`~planning.uncertainty.build` - the :class:`~planning.model.OrientingModel` of a
  class, searched by the ordinary planners;
* :mod:`~planning.uncertainty.analysis` - largest tolerance that still has a plan.

Entry points: :func:`plan_orienting_uncertain` (what ``celld plan`` calls) and
:func:`build_toleranced_model` (the model the planners search).
"""

from planning.uncertainty.build import (
    TolerancedModel,
    TolerancedState,
    build_toleranced_model,
    combine_toleranced_models,
)
from planning.uncertainty.planner import build_toleranced_models, plan_orienting_uncertain
from planning.uncertainty.stability import Stability
from planning.uncertainty.tolerance import ToleranceModel, make_tolerance_model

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
