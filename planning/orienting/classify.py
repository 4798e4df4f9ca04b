"""A part's class in Table 5.1 of the thesis (§5.5.2) and its plan-length bound.

The six cases, from the *sensed* stable diameters (reading ranges on this curtain):

1. all states have unique diameter values                       bound 1
2. some states have unique diameter values                      bound m
3. several values, none unique, asymmetric push-diameter fn.    bound m
4. several values, none unique, symmetric push-diameter fn.     bound m / p
5. a single value, asymmetric push function (sensorless)        bound 2n - 1
6. a single value, symmetric push function (sensorless)         bound 2n / p - 1

``n`` is the number of stable states, ``m`` the size of the largest indistinguishable
set, ``p`` the number of periods of the push-diameter function (cases 1-4) or of the
push function (cases 5, 6) in 360 degrees.

Sensed values with noise (§5.3). A state's value is *unique* when its reading range
overlaps no other state's; indistinguishable sets are the chains of overlapping reading
ranges (the grouping of §5.5.1, not transitive); there is a *single value* when every
state has the same reading range. Without a curtain (sensorless) every part is case 5
or 6.

Units of the bound. The thesis counts push-align operations, the first catch included
(a case-1 part is oriented by one operation: catch and read). A plan's
``worst_case_actions`` counts the actions between catches, so it is at most
``bound_operations - 1``: :attr:`PartClass.bound_actions`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from planning.mechanics.push import push_align, symmetry_shift
from planning.orienting.build import readings, sensed_symmetry_shift
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = ["CASE_TEXT", "PartClass", "classify_part", "indistinguishable_sets"]

#: Table 5.1's wording of each case.
CASE_TEXT = {
    1: "all unique diameter values",
    2: "some unique diameter values",
    3: "multiple diameter values, none unique, asymmetric push-diameter function",
    4: "multiple diameter values, none unique, symmetric push-diameter function",
    5: "single diameter value, asymmetric push function (sensorless case)",
    6: "single diameter value, symmetric push function (sensorless case)",
}

_BOUND_TEXT = {1: "1", 2: "m", 3: "m", 4: "m/p", 5: "2n - 1", 6: "2n/p - 1"}


@dataclass(frozen=True, slots=True)
class PartClass:
    """Where a part falls in Table 5.1.

    Attributes
    ----------
    case : int
        1..6, see the module docstring.
    n : int
        Number of stable states.
    m : int
        Size of the largest indistinguishable set of states.
    p : int
        Number of periods (1 when asymmetric) of the function the case is about.
    period_deg : float
        360 / p.
    bound_operations : int
        Table 5.1's worst-case plan length, in push-align operations (first catch
        included).
    """

    part: str
    case: int
    n: int
    m: int
    p: int
    period_deg: float
    bound_operations: int

    @property
    def bound_actions(self) -> int:
        """Largest ``worst_case_actions`` the bound allows (operations minus the first catch)."""
        return self.bound_operations - 1

    @property
    def up_to_symmetry(self) -> bool:
        """True when the part can be oriented only up to symmetry (cases 4 and 6)."""
        return self.p > 1

    @property
    def description(self) -> str:
        return CASE_TEXT[self.case]

    @property
    def bound_formula(self) -> str:
        return _BOUND_TEXT[self.case]

    def summary(self) -> str:
        """One line: case, wording, bound with its numbers."""
        sym = (
            f", orientable only up to symmetry (period {self.period_deg:g} deg)"
            if (self.up_to_symmetry)
            else ""
        )
        return (
            f"Table 5.1 case {self.case}: {self.description}; worst case "
            f"{self.bound_formula} = {self.bound_operations} push-align operation"
            f"{'s' if self.bound_operations != 1 else ''} "
            f"(n={self.n}, m={self.m}, p={self.p}){sym}"
        )


def indistinguishable_sets(reading_ranges: ArrayLike) -> list[list[int]]:
    """Chains of overlapping inclusive reading ranges (§5.3, §5.5.1), as state lists.

    Parameters
    ----------
    reading_ranges : array_like of int, shape (n, 2)
    """
    r = np.asarray(reading_ranges, dtype=np.int64).reshape(-1, 2)
    order = np.lexsort((r[:, 1], r[:, 0]))
    sets: list[list[int]] = []
    reach = -(2**62)
    for s in order.tolist():
        lo, hi = int(r[s, 0]), int(r[s, 1])
        if sets and lo <= reach:
            sets[-1].append(s)
            reach = max(reach, hi)
        else:
            sets.append([s])
            reach = hi
    return [sorted(x) for x in sets]


def classify_part(part: Part, curtain: Curtain | None) -> PartClass:
    """The part's case in Table 5.1 and its bound.

    Parameters
    ----------
    part : Part
    curtain : Curtain or None
        The station's curtain; None classifies for sensorless orienting (case 5 or 6).
    """
    pa = push_align(part)
    n = pa.n_states
    rd = np.zeros((n, 2), dtype=np.int64) if curtain is None else readings(pa, curtain)
    sets = indistinguishable_sets(rd)
    m = max(len(s) for s in sets)
    single = len({tuple(x) for x in rd.tolist()}) == 1
    if single:
        k = symmetry_shift(pa)
        p = n // k
        case = 5 if p == 1 else 6
        bound = 2 * n - 1 if p == 1 else math.ceil(2 * n / p) - 1
    else:
        unique = sum(1 for s in sets if len(s) == 1)
        k = sensed_symmetry_shift(pa, curtain)
        p = n // k
        if unique == len(sets):
            case, bound = 1, 1
        elif unique > 0:
            case, bound = 2, m
        elif p == 1:
            case, bound = 3, m
        else:
            case, bound = 4, math.ceil(m / p)
    return PartClass(
        part=part.name,
        case=case,
        n=n,
        m=m,
        p=p,
        period_deg=360.0 / p,
        bound_operations=max(1, bound),
    )
