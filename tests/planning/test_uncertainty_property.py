"""Property: for random polygons and tolerances, every prediction holds instances.

Hypothesis draws the nominal polygon and the radii; instances are sampled (seeded) and
run through their own exact mechanics (:mod:`planning.mechanics.push`).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, assume, event, given, seed, settings
from hypothesis import strategies as st
from test_uncertainty_support import CURTAIN, sample

from planning.errors import InvalidPart, SymmetricClass
from planning.orienting.uncertainty import Stability, build_toleranced_model
from planning.part import make_part


@st.composite
def convex_classes(draw: st.DrawFn) -> tuple[list[list[float]], float, float]:
    n = draw(st.integers(3, 9))
    gaps = np.array(draw(st.lists(st.floats(0.3, 1.0), min_size=n, max_size=n)))
    ang = np.cumsum(gaps / gaps.sum() * 2 * math.pi)
    ax = draw(st.floats(10.0, 40.0))
    ay = draw(st.floats(6.0, 40.0))
    low = draw(st.sampled_from([0.85, 0.5]))  # 0.5: star-shaped, usually nonconvex
    wobble = np.array(draw(st.lists(st.floats(low, 1.15), min_size=n, max_size=n)))
    pts = np.stack([ax * wobble * np.cos(ang), ay * wobble * np.sin(ang)], axis=1)
    edges = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    rv = draw(st.floats(0.002, 0.05)) * float(edges.min())
    rc = draw(st.floats(0.0, 1.5)) * rv
    return np.round(pts, 3).tolist(), rv, rc


@seed(20261213)
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(convex_classes())
def test_random_classes_predict_every_instance(cls: tuple[list[list[float]], float, float]) -> None:
    """Classification, orientation, diameter and action outcomes hold sampled instances."""
    pts, rv, rc = cls
    try:
        part = make_part("rand", pts)
        tmod = build_toleranced_model(part, CURTAIN, vertex_mm=rv, com_mm=rc)
    except (InvalidPart, SymmetricClass):
        assume(False)
        return
    event("nonconvex" if len(part.hull) < len(part.vertices) else "convex")
    model = tmod.model
    index = {s.edge: k for k, s in enumerate(model.states)}
    by_edge = {ts.edge: ts for ts in tmod.states}
    never = {es.edge for es in tmod.stability if es.stability is Stability.NEVER}
    always = {es.edge for es in tmod.stability if es.stability is Stability.ALWAYS}
    alphas = np.linspace(-179.3, 179.3, 97)
    for inst in sample(part, rv, rc, 30, seed=7):
        edges = inst.state_edges()
        assert always <= set(edges) and not (never & set(edges))
        for k, edge in enumerate(edges):
            ts = by_edge[edge]
            lo, hi = ts.theta_range_deg
            d_theta = (float(inst.mech.theta_deg[k]) - 0.5 * (lo + hi) + 180.0) % 360.0 - 180.0
            assert abs(d_theta) <= 0.5 * (hi - lo) + 1e-9
            d = float(inst.mech.diameter_mm[k])
            assert ts.diameter_range_mm[0] - 1e-9 <= d <= ts.diameter_range_mm[1] + 1e-9
            theta = float(inst.mech.theta_deg[k])
            outcome = inst.mech.state_of(theta + alphas)
            ranges = model.action_ranges[index[edge]]
            for alpha, r in zip(alphas.tolist(), outcome.tolist(), strict=True):
                for ar in ranges:
                    if ar.lo_deg + 1e-7 < alpha < ar.hi_deg - 1e-7:
                        assert index[edges[r]] in ar.outcome, (edge, alpha)
                        break
