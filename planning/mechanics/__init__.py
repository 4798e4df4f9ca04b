"""Mechanics of pushing a polygonal part with a fence over a belt (thesis ch. 2-4, App. A).

* :mod:`~planning.mechanics.push` -- radius, push and push-diameter functions, stable
  edges, the catch, resting and action ranges (§5.2);
* :mod:`~planning.mechanics.contact` -- no-slip settling onto a fence (§2.1, §3.3.2);
* :mod:`~planning.mechanics.peshkin` -- the Peshkin distance and catch bounds (App. A).
"""
