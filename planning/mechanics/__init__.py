"""Mechanics of pushing a polygonal part with a fence over a belt (thesis ch. 2-4, App. A).

* :mod:`~planning.mechanics.push` -- radius, push and push-diameter functions, stable
  edges, the catch, resting and action ranges (§5.2);
* :mod:`~planning.mechanics.edges` -- a part on a stable edge, in the edge's frame: the
  centre of mass, the pivot and exterior angles both transfer planners push with (§2.2);
* :mod:`~planning.mechanics.contact` -- no-slip settling onto a fence (§2.1, §3.3.2);
* :mod:`~planning.mechanics.peshkin` -- the Peshkin distance and catch bounds (App. A);
* :mod:`~planning.mechanics.station` -- a station's belt and fence, as every computation
  below sees them;
* :mod:`~planning.mechanics.support` -- the uniform support pressure as a point grid;
* :mod:`~planning.mechanics.limits` -- the primitives' analytic limits: max tilt
  (Fig. 4.3), stable pushes (Fig. 4.6-4.7), catch time (§4.1, App. A);
* :mod:`~planning.mechanics.timing` -- a station's motion timing: catch waits, tilts and
  slides, slow readings (§4.2).
"""
