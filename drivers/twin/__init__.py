"""The physics twin of the feeder station (MuJoCo), issue 7.

Modules, one concept each:

* :mod:`drivers.twin.station`    -- :class:`TwinStation`, the physical station parameters
* :mod:`drivers.twin.mjcf`       -- the MJCF builder (belt, hinge-driven fence with stops, part)
* :mod:`drivers.twin.world`      -- :class:`TwinWorld`, the stepped simulation
* :mod:`drivers.twin.plant`      -- :class:`TwinPlant`, a :class:`drivers.world.World` on
  the twin (the primitives of :mod:`drivers.primitives` run on it)
* :mod:`drivers.twin.experiments` -- experiments, not backends: ``measure`` (the primitives'
  limits, analytic ones in :mod:`planning.mechanics.limits`, catch agreement and guard
  band, as measured) and ``trials`` (orienting plans from random poses, per-step tables)

Importing this package does not import MuJoCo; the modules that need it raise
:class:`~drivers.twin.errors.TwinUnavailable` when it is missing.
"""

from drivers.twin.errors import TwinError, TwinUnavailable
from drivers.twin.station import TwinStation

__all__ = [
    "TwinError",
    "TwinStation",
    "TwinUnavailable",
]
