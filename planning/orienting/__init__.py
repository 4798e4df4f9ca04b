"""Orienting polygonal parts with a fence and a light curtain (thesis ch. 5-6).

* :mod:`~planning.orienting.sensor` -- the LED curtain model (§5.3, App. B);
* :mod:`~planning.orienting.model` -- the orienting problem as data (§5.2.6);
* :mod:`~planning.orienting.build` -- building that model from parts (§5.2);
* :mod:`~planning.orienting.classify` -- a part's class in Table 5.1 (§5.5.2);
* :mod:`~planning.orienting.plan` -- plans as immutable data (``celld.plan/1``);
* :mod:`~planning.orienting.search` -- the planners (§5.4, §5.5);
* :mod:`~planning.orienting.simulate` -- plans executed on the exact mechanics;
* :mod:`~planning.orienting.planner` -- one call from parts to a plan;
* :mod:`~planning.orienting.execution` -- a plan's motions and waits on one station;
* :mod:`~planning.orienting.uncertainty` -- parts with shape uncertainty (ch. 6).
"""
