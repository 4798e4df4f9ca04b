"""Experiments on the twin (not device backends): what the twin measures and plan trials.

* :mod:`drivers.twin.experiments.measure` -- the primitives' limits, catch agreement and
  the guard band, as measured in the twin
* :mod:`drivers.twin.experiments.trials`  -- orienting plans run from random poses, with
  per-step tables judged against the push function

Both run the one set of primitives (:mod:`drivers.primitives`) and the one plan executor
(:mod:`drivers.executor`) on a :class:`~drivers.twin.plant.TwinPlant`. Importing this
package does not import MuJoCo.
"""
