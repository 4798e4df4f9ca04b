"""The part supply upstream of a simulated station: one part type or a mix."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from planning.part import Part

__all__ = ["Supply"]


class Supply:
    """Singulated parts of one or several types, drawn at random with weights.

    Parameters
    ----------
    parts : sequence of Part
        Part types; names must be distinct.
    weights : sequence of float, optional
        Relative frequencies (>= 0, not all 0); default equal.
    orientations_deg : sequence of (float, float), keyword-only, optional
        Arrival orientations (world frame, as ``theta`` with the fence at 0) drawn
        uniformly from the union of these ranges ``(lo, hi)``, ``lo < hi``, e.g. parts
        coming off a track in a few poses; default the whole circle.
    """

    __slots__ = ("_cum", "_p", "_ranges", "parts")

    def __init__(self, parts: Sequence[Part], weights: Sequence[float] | None = None, *,
                 orientations_deg: Sequence[tuple[float, float]] | None = None) -> None:
        if not parts:
            raise ValueError("supply: expected at least one part type")
        names = [p.name for p in parts]
        if len(set(names)) != len(names):
            raise ValueError(f"supply: part names must be distinct, got {names}")
        if weights is None:
            w = [1.0] * len(parts)
        else:
            w = [float(x) for x in weights]
            if len(w) != len(parts):
                raise ValueError(f"supply: {len(parts)} parts but {len(w)} weights")
            if any(not math.isfinite(x) or x < 0 for x in w) or sum(w) <= 0:
                raise ValueError(f"supply: weights must be finite, >= 0, not all 0; got {w}")
        total = sum(w)
        self.parts: tuple[Part, ...] = tuple(parts)
        self._p = tuple(x / total for x in w)
        ranges = [(0.0, 360.0)] if orientations_deg is None else [
            (float(lo), float(hi)) for lo, hi in orientations_deg]
        if not ranges or any(not (math.isfinite(lo) and math.isfinite(hi) and lo < hi)
                             for lo, hi in ranges):
            raise ValueError("supply: orientations_deg must be finite (lo, hi) ranges with "
                             f"lo < hi; got {orientations_deg!r}")
        self._ranges = tuple(ranges)
        self._cum = np.cumsum([hi - lo for lo, hi in ranges])

    @classmethod
    def single(cls, part: Part) -> Supply:
        """A supply of one part type."""
        return cls([part])

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parts)

    def draw(self, rng: np.random.Generator) -> Part:
        """Next part type."""
        if len(self.parts) == 1:
            return self.parts[0]
        return self.parts[int(rng.choice(len(self.parts), p=self._p))]

    def draw_theta_deg(self, rng: np.random.Generator) -> float:
        """Next arrival orientation, degrees in [0, 360)."""
        u = float(rng.uniform(0.0, float(self._cum[-1])))
        k = min(int(np.searchsorted(self._cum, u, side="right")), len(self._ranges) - 1)
        lo = self._ranges[k][0]
        start = float(self._cum[k - 1]) if k else 0.0
        return (lo + (u - start)) % 360.0

    def __repr__(self) -> str:
        mix = ", ".join(f"{n}:{p:.2f}" for n, p in zip(self.names, self._p, strict=True))
        return f"Supply({mix})"
