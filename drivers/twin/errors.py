"""Errors of the physics twin.

::

    drivers.errors.DriverError
     └── TwinError
          └── TwinUnavailable (ImportError)   MuJoCo is not installed (``pip install '.[twin]'``)

A primitive that cannot go on (the part was lost) raises
:class:`drivers.primitives.PrimitiveFailed`, whichever world it runs on.
"""

from __future__ import annotations

from drivers.errors import DriverError

__all__ = ["TwinError", "TwinUnavailable"]


class TwinError(DriverError):
    """Base of every error raised by ``drivers.twin``."""


class TwinUnavailable(TwinError, ImportError):
    """MuJoCo cannot be imported."""
