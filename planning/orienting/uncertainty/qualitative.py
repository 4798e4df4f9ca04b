"""Qualitative shapes of a variational class (thesis §6.10).

A *qualitative shape* is a set of stable edges: every always-stable edge plus a subset
of the sometimes-stable ones (§6.10.1). There are at most ``2**s`` of them for ``s``
sometimes-stable edges; :func:`qualitative_shapes` enumerates the subsets and keeps
those the mechanics allow.

Within a shape, the resting range of a stable edge ends at the *transition vertices*
between it and its neighbouring stable edges: the radius maximum on the chain of
unstable edges between two consecutive stable edges is at the vertex where the chain's
roll direction flips (edges before it roll back, edges after it roll on; it cannot flip
the other way, that vertex would be a radius minimum). A vertex is a *candidate* when
every chain edge before it can roll back and every chain edge after it can roll on
(:attr:`EdgeStability.rolls`). With one qualitative shape every chain edge is always
unstable and rolls one way only, so there is exactly one candidate per chain; a shape
whose chain has no candidate cannot occur and is dropped (a sound pruning).

The composite action ranges of §6.10.2 are then the union, over the shapes in which a
state is stable, of its possible transitions (:mod:`planning.orienting.uncertainty.actions`);
the model that keeps each instance's shape instead is
:func:`planning.orienting.uncertainty.build.shape_tracked_model`.
"""

from __future__ import annotations

from dataclasses import dataclass

from planning.errors import InvalidParameters
from planning.orienting.uncertainty.stability import (
    ROLL_NEXT,
    ROLL_PREVIOUS,
    EdgeStability,
    Stability,
)

__all__ = ["DEFAULT_MAX_SHAPES", "QualitativeShape", "qualitative_shapes"]

#: Refuse classes with more qualitative shapes than this (2**12).
DEFAULT_MAX_SHAPES = 4096


@dataclass(frozen=True, slots=True)
class QualitativeShape:
    """One set of stable edges and the candidate transition vertices of each.

    Attributes
    ----------
    stable : tuple of int
        Hull indices of the stable edges, ascending.
    lo_candidates : tuple of tuple of int
        Per stable edge ``j`` (same order): unwrapped hull positions ``p`` in
        ``[j + 1, j + m]`` of the vertices that can bound its resting range on the low
        side (towards the next hull edges). Hull vertex ``p mod m``.
    hi_candidates : tuple of tuple of int
        Likewise on the high side, positions in ``[j - m + 1, j]``.
    """

    stable: tuple[int, ...]
    lo_candidates: tuple[tuple[int, ...], ...]
    hi_candidates: tuple[tuple[int, ...], ...]


def _chain_candidates(k: int, n: int, m: int, rolls: list[frozenset[int]]) -> tuple[int, ...]:
    """Candidate positions p in [k + 1, n] between stable edges k and n (unwrapped)."""
    out = []
    for p in range(k + 1, n + 1):
        back = all(ROLL_PREVIOUS in rolls[q % m] for q in range(k + 1, p))
        on = all(ROLL_NEXT in rolls[q % m] for q in range(p, n))
        if back and on:
            out.append(p)
    return tuple(out)


def _shape(stable: tuple[int, ...], m: int, rolls: list[frozenset[int]]) -> QualitativeShape | None:
    lo: dict[int, tuple[int, ...]] = {}
    hi: dict[int, tuple[int, ...]] = {}
    for idx, k in enumerate(stable):
        n = stable[(idx + 1) % len(stable)]
        n_u = n if n > k else n + m
        cands = _chain_candidates(k, n_u, m, rolls)
        if not cands:
            return None
        lo[k] = cands
        shift = n_u - n
        hi[n] = tuple(p - shift for p in cands)
    return QualitativeShape(
        stable=stable,
        lo_candidates=tuple(lo[k] for k in stable),
        hi_candidates=tuple(hi[k] for k in stable),
    )


def qualitative_shapes(
    stability: tuple[EdgeStability, ...], *, max_shapes: int = DEFAULT_MAX_SHAPES
) -> tuple[QualitativeShape, ...]:
    """Enumerate the qualitative shapes of a class (§6.10.1).

    Parameters
    ----------
    stability : tuple of EdgeStability
        From :func:`~planning.orienting.uncertainty.stability.stability_regions`, hull order.
    max_shapes : int, keyword-only
        Refuse when ``2**s`` exceeds this.

    Returns
    -------
    tuple of QualitativeShape
        Feasible shapes; the first has no sometimes-stable edge stable.

    Raises
    ------
    InvalidParameters
        Too many sometimes-stable edges for ``max_shapes``.
    """
    m = len(stability)
    always = [s.hull_index for s in stability if s.stability is Stability.ALWAYS]
    sometimes = [s.hull_index for s in stability if s.stability is Stability.SOMETIMES]
    if 2 ** len(sometimes) > max_shapes:
        raise InvalidParameters(
            f"{len(sometimes)} sometimes-stable edges give {2 ** len(sometimes)} qualitative "
            f"shapes, more than max_shapes = {max_shapes}; reduce the tolerances"
        )
    rolls = [s.rolls for s in stability]
    out: list[QualitativeShape] = []
    for mask in range(2 ** len(sometimes)):
        chosen = [e for b, e in enumerate(sometimes) if mask >> b & 1]
        stable = tuple(sorted(always + chosen))
        if not stable:
            continue
        shape = _shape(stable, m, rolls)
        if shape is not None:
            out.append(shape)
    return tuple(out)
