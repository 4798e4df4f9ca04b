"""Every predicted range of a toleranced model holds each sampled instance's exact value.

Instances come from :mod:`test_uncertainty_support` (seeded, half the offsets on the
disc boundaries); their mechanics are :mod:`planning.mechanics.push` on the instance itself.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from test_uncertainty_support import CLASSES, CURTAIN, ISO, SKEW, TRI63, sample

from planning.orienting.model import ActionRange
from planning.orienting.uncertainty import Stability, build_toleranced_model
from planning.orienting.uncertainty.effects import class_effects
from planning.orienting.uncertainty.tolerance import make_tolerance_model
from planning.part import Part, make_part

_IDS = [f"{p.name}-{rv:g}-{rc:g}" for p, rv, rc in CLASSES]


def _wrap(x: float) -> float:
    return (x + 180.0) % 360.0 - 180.0


def _range_at(ranges: tuple[ActionRange, ...], alpha: float) -> ActionRange | None:
    for r in ranges:
        if r.lo_deg + 1e-7 < alpha < r.hi_deg - 1e-7:
            return r
    return None  # on a boundary: no plan acts there


@pytest.mark.parametrize(("part", "rv", "rc"), CLASSES, ids=_IDS)
def test_classification_agrees_with_instances(part: Part, rv: float, rc: float) -> None:
    """Always-stable edges are stable and always-unstable ones unstable on every instance."""
    tmod = build_toleranced_model(part, CURTAIN, vertex_mm=rv, com_mm=rc)
    insts = sample(part, rv, rc, 300, seed=1)
    for es in tmod.stability:
        stable_on = [es.edge in inst.state_edges() for inst in insts]
        if es.stability is Stability.ALWAYS:
            assert all(stable_on), es.edge
        elif es.stability is Stability.NEVER:
            assert not any(stable_on), es.edge


def test_sometimes_stable_edge_is_seen_both_ways() -> None:
    """The skew triangle's sometimes-stable edge is stable on some instances, not on others."""
    tmod = build_toleranced_model(SKEW, CURTAIN, vertex_mm=1.0, com_mm=1.0)
    sometimes = [es for es in tmod.stability if es.stability is Stability.SOMETIMES]
    assert len(sometimes) == 1
    assert len(tmod.shapes) == 2
    insts = sample(SKEW, 1.0, 1.0, 400, seed=2)
    seen = {sometimes[0].edge in inst.state_edges() for inst in insts}
    assert seen == {True, False}


@pytest.mark.parametrize(("part", "rv", "rc"), CLASSES, ids=_IDS)
def test_orientation_diameter_reading_ranges_hold_instances(
    part: Part, rv: float, rc: float
) -> None:
    """Each instance's resting orientation, height and reading lie in its state's ranges."""
    tmod = build_toleranced_model(part, CURTAIN, vertex_mm=rv, com_mm=rc)
    by_edge = {ts.edge: ts for ts in tmod.states}
    for inst in sample(part, rv, rc, 300, seed=1):
        for k, edge in enumerate(inst.state_edges()):
            ts = by_edge[edge]
            theta = float(inst.mech.theta_deg[k])
            lo, hi = ts.theta_range_deg
            mid = 0.5 * (lo + hi)
            assert abs(_wrap(theta - mid)) <= 0.5 * (hi - lo) + 1e-9, (edge, theta, ts)
            d = float(inst.mech.diameter_mm[k])
            assert ts.diameter_range_mm[0] - 1e-9 <= d <= ts.diameter_range_mm[1] + 1e-9
            r_lo, r_hi = CURTAIN.reading_range(d)
            assert ts.reading[0] <= r_lo and r_hi <= ts.reading[1]


# the sharpened ranges everywhere; the thesis's independence ranges on a few classes
_OUTCOME_CASES = [(*c, True) for c in CLASSES] + [
    (*c, False) for c in CLASSES if c[0].name in ("iso", "tri63", "skew", "quad")
]


@pytest.mark.parametrize(
    ("part", "rv", "rc", "sharpen"),
    _OUTCOME_CASES,
    ids=[f"{p.name}-{rv:g}-{'sharp' if sh else 'indep'}" for p, rv, _, sh in _OUTCOME_CASES],
)
def test_action_outcomes_are_in_predicted_sets(
    part: Part, rv: float, rc: float, sharpen: bool
) -> None:
    """From every instance state, the outcome of every sampled action is a predicted outcome."""
    tmod = build_toleranced_model(part, CURTAIN, vertex_mm=rv, com_mm=rc, sharpen=sharpen)
    model = tmod.model
    index = {st.edge: s for s, st in enumerate(model.states)}
    rng = np.random.default_rng(4)
    alphas = np.concatenate([np.linspace(-179.5, 179.5, 181), rng.uniform(-180, 180, 60)])
    # and actions right next to every predicted boundary, where errors would show first
    cuts = sorted({r.lo_deg for rs in model.action_ranges for r in rs} - {-180.0})
    near = np.array([c + s for c in cuts for s in (-0.05, 0.05)])
    alphas = np.concatenate([alphas, near[(near > -180) & (near < 180)]])
    checked = 0
    for inst in sample(part, rv, rc, 300, seed=1)[:120]:
        edges = inst.state_edges()
        for k, edge in enumerate(edges):
            s = index[edge]
            theta = float(inst.mech.theta_deg[k])
            result = inst.mech.state_of(theta + alphas)
            for alpha, r_state in zip(alphas.tolist(), result.tolist(), strict=True):
                rng_ = _range_at(model.action_ranges[s], alpha)
                if rng_ is None:
                    continue
                assert index[edges[r_state]] in rng_.outcome, (edge, alpha, edges[r_state])
                checked += 1
    assert checked > 10_000


@pytest.mark.parametrize(("part", "rv", "rc"), CLASSES, ids=_IDS)
def test_action_ranges_partition_the_action_interval(part: Part, rv: float, rc: float) -> None:
    """Each state's ranges tile (-180, 180) with non-empty outcome sets."""
    model = build_toleranced_model(part, CURTAIN, vertex_mm=rv, com_mm=rc).model
    for rs in model.action_ranges:
        assert rs[0].lo_deg == -180.0 and rs[-1].hi_deg == 180.0
        for a, b in itertools.pairwise(rs):
            assert a.hi_deg == b.lo_deg and a.outcome != b.outcome
        assert all(r.outcome and r.hi_deg > r.lo_deg for r in rs)


def test_epsilon_is_attained_by_the_extreme_instance() -> None:
    """Moving an edge's ends apart along the inner tangent turns it by exactly asin(2 r/l)."""
    rv = 0.8
    tm = make_tolerance_model(TRI63, vertex_mm=rv, com_mm=0.5)
    fx = class_effects(tm)
    k = 0  # hull edge 0 -> vertices (0, 1)
    a, b = tm.hull_points[0], tm.hull_points[1]
    length = float(np.linalg.norm(b - a))
    eps = math.asin(2 * rv / length)
    # inner tangent: the line through both discs at the largest angle
    t = (b - a) / length
    n = np.array([-t[1], t[0]])
    off = rv * (math.cos(eps) * n + math.sin(eps) * t)
    v = TRI63.vertices.copy()
    v[0] = a + off
    v[1] = b - off
    inst = make_part("x", v, com=TRI63.com)
    e = v[1] - v[0]
    theta = math.degrees(-math.atan2(e[1], e[0]))
    assert abs(abs(_wrap(theta - float(fx.theta_deg[k]))) - float(fx.epsilon_deg[k])) < 1e-9
    assert inst is not None


def test_diameter_bound_beats_two_r_for_an_overhanging_vertex() -> None:
    """A vertex beyond the resting edge's end can exceed d + 2 r_v; the bound still holds."""
    part = make_part("over", [[0, 0], [10, 0], [15, 9], [3, 7]])
    tm = make_tolerance_model(part, vertex_mm=0.5, com_mm=0.2)
    fx = class_effects(tm)
    k = 0
    assert fx.diameter_hi_mm[k] > fx.diameter_mm[k] + 2 * 0.5 + 1e-6
    tmod = build_toleranced_model(part, CURTAIN, vertex_mm=0.5, com_mm=0.2)
    by_edge = {ts.edge: ts for ts in tmod.states}
    worst = 0.0
    for inst in sample(part, 0.5, 0.2, 400, seed=6):
        for kk, edge in enumerate(inst.state_edges()):
            d = float(inst.mech.diameter_mm[kk])
            lo, hi = by_edge[edge].diameter_range_mm
            assert lo - 1e-9 <= d <= hi + 1e-9
            if edge == (0, 1):
                worst = max(worst, d - float(fx.diameter_mm[k]))
    assert worst > 2 * 0.5  # the thesis's d + 2 r_v would have been wrong here


def test_iso_triangle_at_0_4_has_nondeterministic_ranges_between_deterministic_ones() -> None:
    """Fig. 6.11: every state alternates deterministic ranges and two-outcome ranges."""
    tmod = build_toleranced_model(ISO, CURTAIN, vertex_mm=0.4, com_mm=0.4, sharpen=False)
    for rs in tmod.model.action_ranges:
        sizes = [len(r.outcome) for r in rs]
        assert set(sizes) == {1, 2}
        assert all(a != b for a, b in itertools.pairwise(sizes))
    assert tmod.nondeterministic


def test_sharpened_ranges_are_never_wider_and_sometimes_narrower() -> None:
    """Sharpening narrows nondeterministic ranges (§6.6) without widening any."""

    def nondet_width(sharpen: bool) -> float:
        m = build_toleranced_model(TRI63, CURTAIN, vertex_mm=2.0, com_mm=2.0, sharpen=sharpen)
        return sum(r.width_deg for rs in m.model.action_ranges for r in rs if len(r.outcome) > 1)

    assert nondet_width(True) < nondet_width(False) - 1e-6


@pytest.mark.parametrize("part", [ISO, TRI63, SKEW], ids=lambda p: p.name)
def test_zero_tolerance_reproduces_the_exact_model(part: Part) -> None:
    """With vertex_mm = com_mm = 0 the class model is the exact part's (§5.2.5)."""
    from planning.mechanics.push import action_ranges, push_align

    tmod = build_toleranced_model(part, CURTAIN, vertex_mm=0.0, com_mm=0.0)
    pa = push_align(part)
    assert [s.edge for s in tmod.model.states] == list(pa.edges)
    exact = action_ranges(part)
    for mine, ref in zip(tmod.model.action_ranges, exact, strict=True):
        assert [(round(r.lo_deg, 9), round(r.hi_deg, 9), r.outcome) for r in mine] == [
            (round(r.lo_deg, 9), round(r.hi_deg, 9), r.outcome) for r in ref
        ]
    for st, lo, hi in zip(tmod.model.states, pa.resting_lo_deg, pa.resting_hi_deg, strict=True):
        assert st.resting_range_deg == pytest.approx((lo, hi), abs=1e-6)


@pytest.mark.parametrize(("part", "rv", "rc"), CLASSES, ids=_IDS)
def test_every_instance_has_an_enumerated_qualitative_shape(
    part: Part, rv: float, rc: float
) -> None:
    """§6.10.1: each instance's set of stable edges is one of the enumerated shapes."""
    tmod = build_toleranced_model(part, CURTAIN, vertex_mm=rv, com_mm=rc)
    edges = tmod.effects.edges
    shapes = {frozenset(edges[k] for k in sh.stable) for sh in tmod.shapes}
    for inst in sample(part, rv, rc, 300, seed=1):
        assert frozenset(inst.state_edges()) in shapes


def test_stability_regions_match_the_classification() -> None:
    """Shrunken region inside the nominal stability region inside the expanded one, and the
    nominal com's position in them is the edge's class (Fig. 6.7)."""
    import shapely

    for part, rv, rc in [*CLASSES, (SKEW, 0.5, 0.5)]:
        tmod = build_toleranced_model(part, CURTAIN, vertex_mm=rv, com_mm=rc)
        com = shapely.Point(*part.com)
        poly = shapely.Polygon(part.hull_points)
        for es in tmod.stability:
            a = part.vertices[es.edge[0]]
            b = part.vertices[es.edge[1]]
            t = (b - a) / np.linalg.norm(b - a)
            n = np.array([-t[1], t[0]])
            big = 1e3
            strip = shapely.Polygon([a, b, b + big * n, a + big * n]).intersection(poly)
            if not es.shrunken_region.is_empty:
                assert strip.buffer(1e-9).contains(es.shrunken_region)
            assert es.expanded_region.buffer(1e-9).contains(strip)
            inside_shrunk = es.shrunken_region.contains(com)
            inside_expanded = es.expanded_region.intersects(com)
            assert inside_shrunk == (es.stability is Stability.ALWAYS)
            assert inside_expanded == (es.stability is not Stability.NEVER)


@pytest.mark.parametrize(
    ("part", "rv", "rc"), [(ISO, 0.4, 0.4), (TRI63, 2.0, 2.0)], ids=["iso", "tri63"]
)
def test_sharpened_shared_vertex_bound_is_sound_and_tight(part: Part, rv: float, rc: float) -> None:
    """An optimiser over the instance parameters neither beats the §6.6 joint bound nor
    stays far inside it (the bound is within 0.1 deg of the attained extreme)."""
    from scipy.optimize import minimize

    from planning.orienting.uncertainty.sharpen import shared_vertex_deviation

    tm = make_tolerance_model(part, vertex_mm=rv, com_mm=rc)
    fx = class_effects(tm)
    p, c = tm.hull_points, tm.com
    m = len(p)
    rng = np.random.default_rng(9)

    def ang(v: np.ndarray) -> float:
        return math.atan2(v[1], v[0])

    for i in range(m):
        for t in (i, (i + 1) % m):
            lo, hi = shared_vertex_deviation(fx, i, t)
            a, b = p[i], p[(i + 1) % m]

            def delta(x: np.ndarray, a=a, b=b, t=t, i=i) -> float:
                da, db, dc = x[0:2], x[2:4], x[4:6]
                s = p[t] + (da if t == i else db)
                e1 = (b + db) - (a + da)
                dev_e = _wrap(math.degrees(ang(e1) - ang(b - a)))
                dev_s = _wrap(math.degrees(ang(s - (c + dc)) - ang(p[t] - c)))
                return dev_e - dev_s

            cons = [
                {"type": "ineq", "fun": lambda x, k=k, r=r: r * r - x[k] ** 2 - x[k + 1] ** 2}
                for k, r in ((0, rv), (2, rv), (4, rc))
            ]
            best_hi, best_lo = -math.inf, math.inf
            for _ in range(6):
                x0 = rng.uniform(-0.5, 0.5, 6) * np.array([rv, rv, rv, rv, rc, rc])
                r1 = minimize(lambda x: -delta(x), x0, method="SLSQP", constraints=cons)
                r2 = minimize(delta, x0, method="SLSQP", constraints=cons)
                best_hi = max(best_hi, delta(r1.x))
                best_lo = min(best_lo, delta(r2.x))
            assert best_hi <= hi + 1e-6 and best_lo >= lo - 1e-6, (i, t)
            assert hi - best_hi < 0.1 and best_lo - lo < 0.1, (i, t, lo, best_lo, hi, best_hi)


@pytest.mark.parametrize(
    ("part", "rv", "rc"),
    [c for c in CLASSES if c[0].name in ("quad", "fig621", "skew", "mixed")],
    ids=lambda x: x.name if isinstance(x, Part) else str(x),
)
def test_shape_tracked_outcomes_hold_instances(part: Part, rv: float, rc: float) -> None:
    """In the shape-tracked model, an instance's outcomes stay in its own shape's sets."""
    from planning.orienting.uncertainty.build import shape_tracked_model

    tmod = build_toleranced_model(part, CURTAIN, vertex_mm=rv, com_mm=rc)
    tracked = shape_tracked_model(tmod)
    edges = tmod.effects.edges
    # tracked states of each shape, by edge
    where: dict[frozenset[tuple[int, int]], dict[tuple[int, int], int]] = {}
    offset = 0
    for shape in tmod.shapes:
        key = frozenset(edges[k] for k in shape.stable)
        where[key] = {tracked.states[offset + j].edge: offset + j for j in range(len(shape.stable))}
        offset += len(shape.stable)
    alphas = np.linspace(-179.5, 179.5, 181)
    for inst in sample(part, rv, rc, 300, seed=1)[:80]:
        own = where[frozenset(inst.state_edges())]
        for k, edge in enumerate(inst.state_edges()):
            s = own[edge]
            result = inst.mech.state_of(float(inst.mech.theta_deg[k]) + alphas)
            for alpha, r in zip(alphas.tolist(), result.tolist(), strict=True):
                rng_ = _range_at(tracked.action_ranges[s], alpha)
                if rng_ is not None:
                    assert own[inst.state_edges()[r]] in rng_.outcome, (edge, alpha)
