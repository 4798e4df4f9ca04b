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
    """

    __slots__ = ("_p", "parts")

    def __init__(self, parts: Sequence[Part], weights: Sequence[float] | None = None) -> None:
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

    def __repr__(self) -> str:
        mix = ", ".join(f"{n}:{p:.2f}" for n, p in zip(self.names, self._p, strict=True))
        return f"Supply({mix})"
