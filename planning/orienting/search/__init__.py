"""The orienting planners: sensor-based (§5.5) and sensorless (§5.4) search.

Modules, one concept each:

* :mod:`~planning.orienting.search.problem` -- the AND/OR search space of an orienting
  model, its budget, and :func:`~planning.orienting.search.problem.finish_plan`;
* :mod:`~planning.orienting.search.graph` -- the AND/OR graph: expansion, worst-case
  labelling, layered exploration;
* :mod:`~planning.orienting.search.andor` -- breadth-first AND/OR search, optimal
  (§5.5.1, §5.5.3);
* :mod:`~planning.orienting.search.expected` -- the least expected number of actions;
* :mod:`~planning.orienting.search.bottom_up` -- the bottom-to-top algorithm (§5.5.5);
* :mod:`~planning.orienting.search.greedy` -- the greedy heuristic (§5.5.4);
* :mod:`~planning.orienting.search.sensorless` -- breadth-first search and backchaining
  without the curtain (§5.4);
* :mod:`~planning.orienting.search.diagnosis` -- why no plan exists: unrecognisable
  parts (Lemma 5.7, Theorem 5.8) and the smallest obstruction.

:func:`planning.orienting.planner.plan_orienting` picks one of them by name.
"""
