"""The LED light curtain beside the fence (thesis §5.3, Appendix B).

Beam ``k`` (``0 <= k < beams``) lies at height ``first_beam_mm + k * pitch_mm`` above
the fence. A beam is blocked when it lies below the top of the resting part, i.e.
strictly below the part's diameter (its height above the fence). The reading is
the number of blocked beams; a healthy curtain's mask is therefore always a run of
ones from beam 0 (a gap inside the blocked beams is an implausible reading).

``noise_mm`` widens each diameter ``d`` into ``[d - noise, d + noise]`` and so into
an inclusive range of readings. Two states are indistinguishable when their
reading ranges overlap; that relation is not transitive (§5.3).

A diameter is known only to a numerical tolerance (the mechanics snap diameters to
``DIAMETER_REL_TOL`` times the part size): where ``d - noise`` or ``d + noise`` lies
within ``tol_mm`` of a beam, the beam may or may not be blocked, so the range holds
both readings (:meth:`Curtain.reading_range`'s ``tol_mm``) instead of snapping to one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planning.errors import InvalidParameters
from planning.mechanics.station import check_quantities, quantity

__all__ = ["Curtain", "distinguishable"]


@dataclass(frozen=True, slots=True)
class Curtain:
    """Geometry and noise of the LED curtain.

    Attributes
    ----------
    pitch_mm : float
        Spacing between beams, > 0.
    first_beam_mm : float
        Height of beam 0 above the fence, >= 0.
    beams : int
        Number of beams, 1..4096.
    noise_mm : float
        Half-width of the diameter uncertainty, >= 0.
    """

    pitch_mm: float = quantity(gt=0.0, unit="mm")
    first_beam_mm: float = quantity(ge=0.0, unit="mm")
    beams: int = quantity(ge=1, le=4096)
    noise_mm: float = quantity(0.0, ge=0.0, unit="mm")

    def __post_init__(self) -> None:
        # The bounds are declared once, on the fields (celld's [sensor] schema reads them).
        try:
            check_quantities(self)
        except ValueError as exc:
            raise InvalidParameters(str(exc)) from exc
        if isinstance(self.beams, bool) or not isinstance(self.beams, int):
            raise InvalidParameters(f"Curtain.beams: expected an integer, got {self.beams!r}")

    @property
    def heights_mm(self) -> NDArray[np.float64]:
        """Beam heights above the fence, shape (beams,), mm."""
        return self.first_beam_mm + self.pitch_mm * np.arange(self.beams, dtype=np.float64)

    @property
    def top_mm(self) -> float:
        """Height of the highest beam; taller parts saturate the reading."""
        return self.first_beam_mm + self.pitch_mm * (self.beams - 1)

    def reading(self, diameter_mm: ArrayLike) -> NDArray[np.int64]:
        """Number of blocked beams for a part of this height (vectorised)."""
        d = np.asarray(diameter_mm, dtype=np.float64)
        # beams strictly below d: k with first + k*pitch < d
        k = np.ceil((d - self.first_beam_mm) / self.pitch_mm)
        return np.clip(k, 0, self.beams).astype(np.int64)

    def reading_range(
        self, lo_mm: float, hi_mm: float | None = None, *, tol_mm: float = 0.0
    ) -> tuple[int, int]:
        """Inclusive reading range of a part whose height lies in [lo_mm, hi_mm].

        With one argument, the range of the nominal height widened by ``noise_mm``.
        ``tol_mm`` (>= 0) is how well the height is known: a beam within ``tol_mm`` of
        either end counts both ways, so the range holds both readings.
        """
        if hi_mm is None:
            hi_mm = lo_mm
        lo, hi = self.readings(np.array([[lo_mm, hi_mm]], dtype=np.float64), tol_mm=tol_mm)[0]
        return int(lo), int(hi)

    def readings(self, heights_mm: ArrayLike, *, tol_mm: float = 0.0) -> NDArray[np.int64]:
        """Inclusive reading ranges of parts whose heights lie in ``[lo, hi]``.

        Parameters
        ----------
        heights_mm : array_like, shape (n, 2) or (n,), mm
            ``[lo, hi]`` per part, or one nominal height per part.
        tol_mm : float, keyword-only
            Numerical tolerance of the heights (>= 0); see the module docstring.

        Returns
        -------
        ndarray of int, shape (n, 2)
            ``reading(lo - noise - tol)``, ``reading(hi + noise + tol)``.
        """
        if not (tol_mm >= 0.0 and math.isfinite(tol_mm)):
            raise InvalidParameters(f"tol_mm: expected a finite number >= 0, got {tol_mm!r}")
        h = np.asarray(heights_mm, dtype=np.float64)
        if h.ndim == 1:
            h = np.stack([h, h], axis=1)
        widen = self.noise_mm + tol_mm
        lo = self.reading(h[:, 0] - widen)
        hi = self.reading(h[:, 1] + widen)
        return np.stack([lo, hi], axis=1).reshape(-1, 2).astype(np.int64)

    def mask(self, diameter_mm: float) -> int:
        """Blocked-beam bit mask (bit k = beam k) of a part of this height."""
        return (1 << int(self.reading(diameter_mm))) - 1


def distinguishable(a: tuple[int, int], b: tuple[int, int]) -> bool:
    """True when two inclusive reading ranges cannot produce the same reading."""
    return a[1] < b[0] or b[1] < a[0]
