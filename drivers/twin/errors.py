"""Errors of the physics twin.

::

    drivers.errors.DriverError
     └── TwinError
          ├── TwinUnavailable (ImportError)   MuJoCo is not installed (``pip install '.[twin]'``)
          └── PrimitiveFailed                 a primitive could not complete (part lost)

A primitive that runs but ends somewhere the plan did not expect is *not* an
error: it is a result (``settled=False``, ``rotated_deg`` large, ...) that the trial
runner counts. ``PrimitiveFailed`` is for states where continuing makes no sense.
"""

from __future__ import annotations

from drivers.errors import DriverError

__all__ = ["PrimitiveFailed", "TwinError", "TwinUnavailable"]


class TwinError(DriverError):
    """Base of every error raised by ``drivers.twin``."""


class TwinUnavailable(TwinError, ImportError):
    """MuJoCo cannot be imported."""


class PrimitiveFailed(TwinError):
    """A primitive could not complete; the message says which and why."""
