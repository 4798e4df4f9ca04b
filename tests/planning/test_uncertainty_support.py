"""Toleranced test parts and a sampler of instances with their exact mechanics (no tests).

Each instance is a real :class:`~planning.part.Part` (vertices and centre of mass
drawn from the class, seeded) whose mechanics come from :mod:`planning.mechanics.push`,
independently of :mod:`planning.orienting.uncertainty`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from planning.mechanics.push import PushAlign, push_align
from planning.orienting.sensor import Curtain
from planning.orienting.uncertainty.tolerance import sample_instances
from planning.part import Part, make_part

CURTAIN = Curtain(pitch_mm=1.0, first_beam_mm=0.5, beams=80, noise_mm=0.2)

#: Isosceles right triangle, hypotenuse 22.63 mm (Fig. 6.4, 6.13, 6.15).
ISO = make_part("iso", [[0, 0], [22.63, 0], [11.315, 11.315]], goal_edge=[0, 1])
#: A scalene triangle with a 63.2 mm longest edge (Figs. 6.16, 6.19, 6.20).
TRI63 = make_part("tri63", [[0, 0], [63.2, 0], [40, 30]], goal_edge=[0, 1])
#: A flat triangle whose long upper edge is sometimes stable at 1 mm (like Fig. 6.21).
SKEW = make_part("skew", [[0, 0], [30, 0], [2.0, 7.5]], goal_edge=[0, 1])
#: A pentagon, all edges stable, given clockwise.
PENTA = make_part("penta", [[0, 0], [-6, 12], [8, 20], [22, 13], [18, 0]], goal_edge=[0, 4])

#: A quadrilateral (longest edge 13.93 mm, like Fig. 6.14) planned at 0.5 mm.
QUAD = make_part("quad", [[6.45, 1.57], [0.47, 7.05], [-4.98, 3.12], [5.79, -5.7]])
#: An obtuse triangle whose edge (2, 0) is unstable nominally, stable for some instances.
FIG621 = make_part("fig621", [[0, 0], [26.81, 0], [-2.25, 6.96]], goal_edge=[0, 1])
#: A pentagon with always-unstable, sometimes-stable and always-stable edges at 0.3 mm.
MIXED = make_part("mixed", [[0, 0], [20, 0], [24, 3], [22, 8], [5, 6]])

#: The L-shaped bracket of the shipped part library (nonconvex: modelled on its hull).
BRACKET = make_part(
    "bracket", [[0, 0], [60, 0], [60, 12], [14, 12], [14, 35], [0, 35]], goal_edge=[0, 1]
)

#: (part, vertex_mm, com_mm) classes checked against sampled instances.
CLASSES = [
    (ISO, 0.1, 0.1),
    (ISO, 0.4, 0.4),
    (TRI63, 1.0, 1.0),
    (TRI63, 2.0, 2.0),
    (SKEW, 1.0, 1.0),
    (PENTA, 0.5, 0.3),
    (QUAD, 0.5, 0.5),
    (FIG621, 1.0, 1.0),
    (MIXED, 0.3, 0.3),
    (BRACKET, 0.3, 0.3),
]


@dataclass(frozen=True, slots=True, eq=False)
class Instance:
    """One sampled member of a class with its exact push-align mechanics."""

    part: Part
    mech: PushAlign

    def state_edges(self) -> list[tuple[int, int]]:
        """Stable edges (vertex indices) in the mechanics' state order."""
        return list(self.mech.edges)


def sample(part: Part, vertex_mm: float, com_mm: float, count: int, seed: int) -> list[Instance]:
    """``count`` instances, half of their offsets on the disc boundaries (extremes)."""
    return list(_sample(part, vertex_mm, com_mm, count, seed))


@functools.lru_cache(maxsize=64)
def _sample(
    part: Part, vertex_mm: float, com_mm: float, count: int, seed: int
) -> tuple[Instance, ...]:
    """``count`` instances, half of their offsets on the disc boundaries (extremes)."""
    rng = np.random.default_rng(seed)
    verts, coms = sample_instances(part, vertex_mm, com_mm, count, rng=rng, boundary_fraction=0.5)
    out = []
    for k in range(count):
        inst = make_part(part.name, verts[k], com=coms[k], goal_edge=part.goal_edge)
        out.append(Instance(inst, push_align(inst)))
    return tuple(out)
