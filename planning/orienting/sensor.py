"""The LED light curtain beside the fence (thesis §5.3, Appendix B).

Beam ``k`` (``0 <= k < beams``) lies at height ``first_beam_mm + k * pitch_mm`` above
the fence. A beam is blocked when it lies below the top of the resting part, i.e.
strictly below the part's diameter (its height above the fence). The reading is
the number of blocked beams; a healthy curtain's mask is therefore always a run of
ones from beam 0 (a gap inside the blocked beams is an implausible reading).

``noise_mm`` widens each diameter ``d`` into ``[d - noise, d + noise]`` and so into
an inclusive range of readings. Two states are indistinguishable when their
reading ranges overlap; that relation is not transitive (§5.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planning.errors import InvalidParameters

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

    pitch_mm: float
    first_beam_mm: float
    beams: int
    noise_mm: float = 0.0

    def __post_init__(self) -> None:
        for name in ("pitch_mm", "first_beam_mm", "noise_mm"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise InvalidParameters(f"{name}: expected a finite number, got {value!r}")
        if self.pitch_mm <= 0:
            raise InvalidParameters(f"pitch_mm: expected > 0, got {self.pitch_mm}")
        if self.first_beam_mm < 0:
            raise InvalidParameters(f"first_beam_mm: expected >= 0, got {self.first_beam_mm}")
        if self.noise_mm < 0:
            raise InvalidParameters(f"noise_mm: expected >= 0, got {self.noise_mm}")
        if isinstance(self.beams, bool) or not isinstance(self.beams, int) or not (
            1 <= self.beams <= 4096
        ):
            raise InvalidParameters(f"beams: expected an integer in 1..4096, got {self.beams!r}")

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

    def reading_range(self, lo_mm: float, hi_mm: float | None = None) -> tuple[int, int]:
        """Inclusive reading range of a part whose height lies in [lo_mm, hi_mm].

        With one argument, the range of the nominal height widened by ``noise_mm``.
        """
        if hi_mm is None:
            lo_mm, hi_mm = lo_mm - self.noise_mm, lo_mm + self.noise_mm
        else:
            lo_mm, hi_mm = lo_mm - self.noise_mm, hi_mm + self.noise_mm
        return int(self.reading(lo_mm)), int(self.reading(hi_mm))

    def mask(self, diameter_mm: float) -> int:
        """Blocked-beam bit mask (bit k = beam k) of a part of this height."""
        return (1 << int(self.reading(diameter_mm))) - 1


def distinguishable(a: tuple[int, int], b: tuple[int, int]) -> bool:
    """True when two inclusive reading ranges cannot produce the same reading."""
    return a[1] < b[0] or b[1] < a[0]
