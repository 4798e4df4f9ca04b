"""1JOC feeding (thesis ch. 3): a fence on one revolute joint over a belt.

* :mod:`~planning.transfer.onejoc.model` -- the 1JOC model and its configurations (§3.2);
* :mod:`~planning.transfer.onejoc.planner` -- jogs and turns, :func:`plan_onejoc` (§3.3);
* :mod:`~planning.transfer.onejoc.simulate` -- an independent executor of 1JOC plans.
"""
