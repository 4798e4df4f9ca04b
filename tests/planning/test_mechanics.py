"""Push-align mechanics checked against the thesis examples and an independent simulator.

The simulator below shares no code with ``planning.mechanics.push``: it evaluates the radius
by brute force over *all* outline vertices (not the hull) on a 0.01 degree grid and lets
the part descend quasi-statically, one grid step at a time, to the grid minimum it
reaches (pointer jumping makes that fast).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from planning.errors import InvalidPart
from planning.mechanics import push as M
from planning.part import Part, make_part

GRID_STEP_DEG = 0.01


# -- independent simulator ----------------------------------------------------------


def brute_radius(part: Part, theta_deg: np.ndarray) -> np.ndarray:
    """-min over every outline vertex of its height above the com (rotated frame)."""
    q = part.vertices - part.com
    t = np.deg2rad(np.asarray(theta_deg))[..., None]
    y = q[:, 0] * np.sin(t) + q[:, 1] * np.cos(t)
    return -np.min(y, axis=-1)


def brute_height(part: Part, theta_deg: float) -> float:
    q = part.vertices - part.com
    t = math.radians(theta_deg)
    y = q[:, 0] * math.sin(t) + q[:, 1] * math.cos(t)
    return float(np.ptp(y))


class GridDescent:
    """Quasi-static rotation on a fine grid: step toward the lower neighbour until none is."""

    def __init__(self, part: Part) -> None:
        self.grid = np.arange(0.0, 360.0, GRID_STEP_DEG)
        r = brute_radius(part, self.grid)
        n = self.grid.size
        idx = np.arange(n)
        left, right = np.roll(r, 1), np.roll(r, -1)
        nxt = np.where((left < r) & (left <= right), idx - 1, np.where(right < r, idx + 1, idx))
        nxt %= n
        for _ in range(math.ceil(math.log2(n)) + 1):
            nxt = nxt[nxt]
        self.rest = nxt

    def catch(self, theta_deg: np.ndarray) -> np.ndarray:
        start = np.round(np.mod(theta_deg, 360.0) / GRID_STEP_DEG).astype(int) % self.grid.size
        return self.grid[self.rest[start]]


def angle_diff(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    return np.abs(np.mod(np.asarray(a) - np.asarray(b) + 180.0, 360.0) - 180.0)


# -- polygon strategies ---------------------------------------------------------------


@st.composite
def star_polygons(draw: st.DrawFn, *, convex: bool = False) -> Part:
    """Random simple polygons: star-shaped (nonconvex) or the hull of random points."""
    n = draw(st.integers(3, 14))
    angles = draw(st.lists(st.floats(0.0, 2 * math.pi, exclude_max=True), min_size=n, max_size=n))
    radii = draw(st.lists(st.floats(5.0, 60.0), min_size=n, max_size=n))
    a = np.sort(np.asarray(angles))
    r = np.asarray(radii)
    v = np.c_[r * np.cos(a), r * np.sin(a)] + draw(st.floats(-30, 30))
    if convex:
        from scipy.spatial import ConvexHull, QhullError

        try:
            v = v[ConvexHull(v).vertices]
        except QhullError:
            assume(False)
    try:
        return make_part("p", v)
    except InvalidPart:
        assume(False)
        raise  # unreachable


def regular_polygon(n: int, radius: float = 30.0, phase_deg: float = 0.0) -> Part:
    a = np.deg2rad(phase_deg) + 2 * np.pi * np.arange(n) / n
    return make_part(f"{n}-gon", np.c_[radius * np.cos(a), radius * np.sin(a)] + [5.0, -3.0])


def peak_deg(part: Part, vertex: int) -> float:
    """Radius maximum at a vertex: the support line is perpendicular to com->vertex."""
    q = part.vertices[vertex] - part.com
    return (-90.0 - math.degrees(math.atan2(q[1], q[0]))) % 360.0


# -- thesis examples --------------------------------------------------------------------


RECT = make_part("rect", [[0, 0], [40, 0], [40, 20], [0, 20]])
# Isosceles right triangle (thesis Figures 5.11, 5.18): legs 30 mm.
TRI = make_part("tri", [[0, 0], [30, 0], [0, 30]])


def test_rectangle_has_four_stable_states_with_alternating_diameters() -> None:
    """The rectangle rests on each side; widths 20 and 40 alternate (Figures 5.2-5.4)."""
    pa = M.push_align(RECT)
    np.testing.assert_allclose(pa.theta_deg, [0, 90, 180, 270], atol=1e-12)
    assert pa.edges == ((0, 1), (3, 0), (2, 3), (1, 2))
    np.testing.assert_allclose(pa.diameter_mm, [20, 40, 20, 40])
    np.testing.assert_allclose(pa.radius_mm, [10, 20, 10, 20])
    assert all(c is M.EdgeClass.STABLE for c in pa.edge_class)


def test_rectangle_resting_ranges_end_at_the_diagonals() -> None:
    """Resting ranges are bounded where a corner lies straight below the com."""
    rr = M.resting_ranges(RECT)
    half = math.degrees(math.atan2(40, 20))  # 63.43: the corner (40, 0) seen from the com
    np.testing.assert_allclose(rr[0], [-half, half])
    np.testing.assert_allclose(rr[1], [half, 180 - half])
    np.testing.assert_allclose(rr[2], [180 - half, 180 + half])
    np.testing.assert_allclose(rr[3], [180 + half, 360 - half])


def test_isosceles_right_triangle_states_diameters_and_ranges() -> None:
    """Three stable states: two legs (diameter 30) and the hypotenuse (30/sqrt 2)."""
    pa = M.push_align(TRI)
    np.testing.assert_allclose(pa.theta_deg, [0, 90, 225], atol=1e-12)
    assert pa.edges == ((0, 1), (2, 0), (1, 2))
    np.testing.assert_allclose(pa.diameter_mm, [30, 30, 30 / math.sqrt(2)])
    rr = M.resting_ranges(TRI)
    # Boundaries are the peaks at vertices (30,0), (0,0), (0,30), by geometry.
    np.testing.assert_allclose(rr[0], [peak_deg(TRI, 1) - 360, peak_deg(TRI, 0)])
    np.testing.assert_allclose(rr[1], [peak_deg(TRI, 0), peak_deg(TRI, 2)])
    np.testing.assert_allclose(rr[2], [peak_deg(TRI, 2), peak_deg(TRI, 1)])
    # The hypotenuse's range is 180 - 2 atan(1/3) wide.
    np.testing.assert_allclose(rr[2, 1] - rr[2, 0], 180 - 2 * math.degrees(math.atan(1 / 3)))


def test_stable_edge_is_flush_on_the_fence_at_its_resting_orientation() -> None:
    """R(theta)(v_j - v_i) points along +x and both ends are the lowest points."""
    for part in (
        RECT,
        TRI,
        regular_polygon(7),
        make_part("L", [[0, 0], [30, 0], [30, 10], [10, 10], [10, 30], [0, 30]]),
    ):
        pa = M.push_align(part)
        for th, (i, j), d in zip(pa.theta_deg, pa.edges, pa.diameter_mm, strict=True):
            t = math.radians(th)
            rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
            w = (part.vertices - part.com) @ rot.T
            e = w[j] - w[i]
            assert e[0] > 0 and abs(e[1]) < 1e-9 * part.size_mm
            assert w[i, 1] == pytest.approx(w[:, 1].min(), abs=1e-9)
            assert d == pytest.approx(np.ptp(w[:, 1]))


# -- random polygons vs the simulator --------------------------------------------------


def _check_against_simulator(part: Part, rng: np.random.Generator) -> None:
    pa = M.push_align(part)
    sim = GridDescent(part)
    theta = rng.uniform(-720.0, 720.0, 400)
    # Away from the divergent orientations the outcome is defined and the grid resolves it.
    near_max = np.min(angle_diff(theta[:, None], pa.maxima_deg[None, :]), axis=1) < 0.05
    state = M.catch_state(part, theta)
    # A stable edge whose range extends less than a few grid steps to one side is a
    # bump the grid steps over; the mechanics still call it stable (it is).
    narrow = np.minimum(pa.theta_deg - pa.resting_lo_deg, pa.resting_hi_deg - pa.theta_deg)
    ok = ~near_max & (narrow[state] > 0.05)
    assume(ok.sum() > 0)
    got = M.catch(part, theta[ok])
    want = sim.catch(theta[ok])
    assert np.max(angle_diff(got, want)) <= 2 * GRID_STEP_DEG


@given(star_polygons(convex=True), st.integers(0, 2**32 - 1))
def test_catch_agrees_with_quasi_static_simulation_convex(part: Part, seed: int) -> None:
    """Random convex polygons: catch() rests where grid descent of the radius stops."""
    _check_against_simulator(part, np.random.default_rng(seed))


@given(star_polygons(), st.integers(0, 2**32 - 1))
def test_catch_agrees_with_quasi_static_simulation_nonconvex(part: Part, seed: int) -> None:
    """Random star-shaped (nonconvex) polygons: contact uses the hull, com the area."""
    _check_against_simulator(part, np.random.default_rng(seed))


@given(star_polygons(), st.integers(0, 2**32 - 1))
def test_radius_function_matches_brute_force(part: Part, seed: int) -> None:
    """The exact radius function equals -min over all vertices at random orientations."""
    theta = np.random.default_rng(seed).uniform(-1000, 1000, 500)
    np.testing.assert_allclose(
        M.radius_function(part, theta), brute_radius(part, theta), atol=1e-9 * part.size_mm
    )
    assert M.radius_function(part, theta.reshape(20, 25)).shape == (20, 25)


@given(star_polygons())
def test_resting_states_are_radius_minima_and_ranges_partition_the_circle(part: Part) -> None:
    """Each state is a local radius minimum; ranges tile [0, 360) with no gap or overlap."""
    pa = M.push_align(part)
    rr = M.resting_ranges(part)
    th = pa.theta_deg
    assert np.all((rr[:, 0] < th) & (th < rr[:, 1]))
    assert np.all(np.diff(th) > 0) and th[0] >= 0 and th[-1] < 360
    assert np.sum(rr[:, 1] - rr[:, 0]) == pytest.approx(360.0)
    np.testing.assert_allclose(angle_diff(rr[:, 1], np.roll(rr[:, 0], -1)), 0.0, atol=1e-9)
    # Local minimum: a small turn either way raises the radius (or the side is tiny).
    r0 = M.radius_function(part, th)
    for eps in (0.01, -0.01):
        inside = (th + eps > rr[:, 0]) & (th + eps < rr[:, 1])
        assert np.all(M.radius_function(part, th + eps)[inside] > r0[inside] - 1e-12)
    # Diameter: the resting part's height, by brute force (congruent diameters are
    # snapped together within DIAMETER_REL_TOL of the size).
    for k in range(pa.n_states):
        assert pa.diameter_mm[k] == pytest.approx(
            brute_height(part, th[k]), abs=2 * M.DIAMETER_REL_TOL * part.size_mm
        )
    # Every maximum is a local maximum of the radius (probed closer than the nearest state).
    mx = pa.maxima_deg
    gap = np.min(angle_diff(mx[:, None], th[None, :]), axis=1)
    eps = np.minimum(0.01, 0.5 * gap)
    rm = M.radius_function(part, mx)
    assert np.all(rm >= M.radius_function(part, mx + eps) - 1e-9)
    assert np.all(rm >= M.radius_function(part, mx - eps) - 1e-9)


@given(star_polygons(), st.integers(0, 2**32 - 1))
def test_action_ranges_partition_and_agree_with_catch(part: Part, seed: int) -> None:
    """Ranges tile (-180, 180); any action inside a range gives the range's outcome."""
    rng = np.random.default_rng(seed)
    pa = M.push_align(part)
    ranges = M.action_ranges(part)
    assert len(ranges) == pa.n_states
    for s, rs in enumerate(ranges):
        assert rs[0].lo_deg == -180.0 and rs[-1].hi_deg == 180.0
        for a, b in itertools.pairwise(rs):
            assert a.hi_deg == b.lo_deg
        for r in rs:
            assert r.hi_deg > r.lo_deg
            (out,) = r.outcome
            alpha = rng.uniform(r.lo_deg, r.hi_deg, 8)
            alpha = alpha[(alpha > r.lo_deg) & (alpha < r.hi_deg)]
            np.testing.assert_array_equal(M.catch_state(part, pa.theta_deg[s] + alpha), out)
        # inner boundaries are radius maxima or metastable orientations ...
        inner = np.array([r.lo_deg for r in rs[1:]])
        marks = np.concatenate([pa.maxima_deg, pa.metastable_deg])
        if inner.size:
            d = np.min(angle_diff((pa.theta_deg[s] + inner)[:, None], marks[None, :]), axis=1)
            assert np.all(d < 1e-9)
        # ... and no range contains one
        alpha = np.mod(marks - pa.theta_deg[s] + 180.0, 360.0) - 180.0
        for r in rs:
            assert not np.any((alpha > r.lo_deg + 1e-9) & (alpha < r.hi_deg - 1e-9))


@given(star_polygons(), st.integers(0, 2**32 - 1))
def test_push_function_is_a_monotone_step_function_of_period_360(part: Part, seed: int) -> None:
    """push is non-decreasing, push(theta + 360) = push(theta) + 360, catch = push mod 360."""
    theta = np.sort(np.random.default_rng(seed).uniform(-400, 400, 2000))
    p = M.push_function(part, theta)
    assert np.all(np.diff(p) >= -1e-9)
    np.testing.assert_allclose(M.push_function(part, theta + 360.0), p + 360.0, atol=1e-9)
    np.testing.assert_allclose(angle_diff(p, M.catch(part, theta)), 0.0, atol=1e-9)
    # the catch turns the part by less than a full turn, toward the state
    pa = M.push_align(part)
    widths = pa.resting_hi_deg - pa.resting_lo_deg
    assert np.all(np.abs(p - theta) < np.max(widths) + 1e-9)
    d = M.push_diameter_function(part, theta)
    np.testing.assert_allclose(d, pa.diameter_mm[M.catch_state(part, theta)])


# -- metastable edges -------------------------------------------------------------------

# Pentagon whose given com (2, 1) projects onto vertex (2, 0) of the bottom edge and onto
# vertex (3, 1) of the right edge: both are metastable.
META = make_part("meta", [[0, 0], [2, 0], [3, 1], [3, 2], [0, 2]], com=[2, 1])


def test_metastable_edges_are_classified_and_never_states() -> None:
    """Edges whose com projection is a vertex are metastable and are not resting states."""
    classes = dict(zip(META.hull_edges, M.classify_edges(META), strict=True))
    assert classes[(0, 1)] is M.EdgeClass.METASTABLE
    assert classes[(2, 3)] is M.EdgeClass.METASTABLE
    assert classes[(1, 2)] is M.EdgeClass.STABLE
    pa = M.push_align(META)
    assert (0, 1) not in pa.edges and (2, 3) not in pa.edges
    np.testing.assert_allclose(M.metastable_orientations(META), [0.0, 270.0], atol=1e-12)


def test_catch_passes_through_metastable_edges_like_the_simulator() -> None:
    """From either side of a metastable orientation the part rolls on to the 45-degree edge."""
    theta = np.array([-20.0, -1.0, 0.5, 10.0, 40.0, 250.0, 269.0, 271.0, 300.0])
    got = M.catch(META, theta)
    np.testing.assert_allclose(got, 315.0)  # edge (1, 2) from (2,0) to (3,1)
    np.testing.assert_allclose(angle_diff(got, GridDescent(META).catch(theta)), 0, atol=0.02)


def test_metastable_orientations_split_action_ranges() -> None:
    """No action range spans a metastable orientation, so no representative lands on one."""
    pa = M.push_align(META)
    for s, rs in enumerate(M.action_ranges(META)):
        for r in rs:
            for m in pa.metastable_deg:
                alpha = (m - pa.theta_deg[s] + 180.0) % 360.0 - 180.0
                assert not (r.lo_deg < alpha < r.hi_deg)


def test_tolerance_turns_a_nearly_metastable_edge_metastable() -> None:
    """A com 1e-4 mm from projecting onto a vertex: stable by default, metastable at 1e-3 mm."""
    p = make_part("near", [[0, 0], [2, 0], [3, 1], [3, 2], [0, 2]], com=[2 - 1e-4, 1])
    assert M.classify_edges(p)[p.hull_edges.index((0, 1))] is M.EdgeClass.STABLE
    loose = M.classify_edges(p, tol_mm=1e-3)
    assert loose[p.hull_edges.index((0, 1))] is M.EdgeClass.METASTABLE


# -- symmetry -----------------------------------------------------------------------------


@pytest.mark.parametrize("n", [3, 4, 5, 6, 8, 12])
def test_regular_polygons_have_period_360_over_n(n: int) -> None:
    """A regular n-gon's push and push-diameter functions repeat every 360/n degrees."""
    p = regular_polygon(n, phase_deg=7.0)
    assert M.push_align(p).n_states == n
    assert M.push_period_deg(p) == pytest.approx(360.0 / n)
    assert M.push_diameter_period_deg(p) == pytest.approx(360.0 / n)


def test_square_rectangle_and_asymmetric_parts() -> None:
    """Square 90, rectangle 180, isosceles right triangle and a shifted com 360."""
    sq = make_part("sq", [[0, 0], [10, 0], [10, 10], [0, 10]])
    assert M.push_period_deg(sq) == pytest.approx(90.0)
    assert M.push_period_deg(RECT) == pytest.approx(180.0)
    assert M.push_diameter_period_deg(RECT) == pytest.approx(180.0)
    assert M.push_period_deg(TRI) == 360.0
    off = make_part("sq-off", [[0, 0], [10, 0], [10, 10], [0, 10]], com=[5.5, 5.0])
    assert M.push_period_deg(off) == 360.0


def test_parallelogram_is_symmetric_by_half_a_turn() -> None:
    """A parallelogram (point-symmetric about its com) repeats every 180 degrees."""
    para = make_part("para", [[0, 0], [30, 0], [40, 10], [10, 10]])
    assert M.push_period_deg(para) == pytest.approx(180.0)
    assert M.push_diameter_period_deg(para) == pytest.approx(180.0)


def test_period_tolerates_rounding_noise() -> None:
    """A square typed with 1e-12 mm noise still has period 90; 0.01 mm breaks it."""
    noisy = make_part("sq", [[0, 0], [10 + 1e-12, 0], [10, 10 - 1e-12], [0, 10]])
    assert M.push_period_deg(noisy) == pytest.approx(90.0)
    bent = make_part("sq2", [[0, 0], [10.01, 0], [10, 10], [0, 10]])
    assert M.push_period_deg(bent) == 360.0


# -- scale ---------------------------------------------------------------------------------


def test_ten_thousand_vertex_part_is_exact_and_fast_enough_to_test() -> None:
    """A 10,000-vertex outline (an ellipse with a flat base): catch agrees with brute force."""
    a = np.linspace(0.0, 2 * np.pi, 10_000, endpoint=False)
    v = np.c_[60 * np.cos(a), 25 * np.sin(a)]
    v[:, 1] = np.maximum(v[:, 1], -20.0)  # a flat base: collinear points leave the hull
    part = make_part("ellipse", v)
    pa = M.push_align(part)
    sample = np.random.default_rng(1).uniform(0, 360, 300)
    np.testing.assert_allclose(
        M.radius_function(part, sample), brute_radius(part, sample), atol=1e-9
    )
    assert pa.n_states >= 2
    # the flat base is stable and catches everything near theta = 0
    assert np.all(M.catch(part, np.array([-5.0, 0.0, 5.0])) == pytest.approx(0.0, abs=1e-9))


@given(
    st.integers(3, 16),
    st.floats(0.0, 360.0),
    st.floats(2.0, 200.0),
    st.floats(-100, 100),
)
def test_random_regular_polygons_get_period_360_over_n(
    n: int, phase: float, radius: float, shift: float
) -> None:
    """Any size, phase or position: a regular n-gon repeats every 360/n degrees."""
    a = np.deg2rad(phase) + 2 * np.pi * np.arange(n) / n
    p = make_part("reg", np.c_[radius * np.cos(a), radius * np.sin(a)] + shift)
    assert M.push_period_deg(p) == pytest.approx(360.0 / n)
    assert M.push_diameter_period_deg(p) == pytest.approx(360.0 / n)


@given(st.floats(0.2, 5.0), st.floats(0.0, 360.0), st.floats(0.01, 0.3))
def test_random_rectangles_repeat_every_half_turn_until_the_com_moves(
    aspect: float, phase: float, dx: float
) -> None:
    """A w x h rectangle: period 180 (90 if square); an off-centre com breaks it."""
    assume(abs(aspect - 1.0) > 1e-3)
    t = math.radians(phase)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    v = np.array([[0, 0], [10 * aspect, 0], [10 * aspect, 10], [0, 10]]) @ rot.T
    p = make_part("r", v)
    assert M.push_period_deg(p) == pytest.approx(180.0)
    off = make_part("r", v, com=p.com + rot @ np.array([dx * 10 * aspect, 0.0]))
    assert M.push_period_deg(off) == 360.0


def test_metastable_edges_report_roll_direction_and_approach() -> None:
    """Com over vertex (2,0), the end of edge (0,1): it rolls on to smaller theta and is
    approached from above, from the radius maximum at vertex (0,0); the other way round
    for the right edge (2,3), whose com is over its first vertex (3,1)."""
    a, b = M.metastable_edges(META)
    assert (a.edge, a.roll_sign, b.edge, b.roll_sign) == ((0, 1), -1, (2, 3), 1)
    # maxima: vertex (0,0) below the com, and vertex (3,2) below the com
    assert a.approach_deg == pytest.approx((0.0, peak_deg(META, 0)))
    assert b.approach_deg == pytest.approx((peak_deg(META, 3), 270.0))
    pa = M.push_align(META)
    assert pa.edges[a.state] == (1, 2) and pa.edges[b.state] == (1, 2)


@given(star_polygons(convex=True), st.integers(0, 100), st.floats(0.05, 0.5))
def test_com_over_a_vertex_makes_a_metastable_edge_approached_downhill(
    part: Part, pick: int, depth: float
) -> None:
    """Put the com straight above a hull vertex of an edge: that edge is metastable, the
    radius falls all the way along its approach, and the catch rolls on to its state."""
    k = pick % len(part.hull)
    i, j = part.hull_edges[k]
    pi, pj = part.vertices[i], part.vertices[j]
    e = (pj - pi) / np.linalg.norm(pj - pi)
    h, _ = part.hull_edges[k - 1]
    before = (pi - part.vertices[h]) / np.linalg.norm(pi - part.vertices[h])
    turn = before[0] * e[1] - before[1] * e[0]
    assume(turn > 0.02)  # a real corner, not a kink in a flat side
    for a, b in ((pi, pj), (part.vertices[h], pi)):  # real edges, not rounding slivers
        assume(float(np.linalg.norm(b - a)) > 1e-3 * part.size_mm)
    inward = np.array([-e[1], e[0]])
    try:
        p = make_part("m", part.vertices, com=pi + depth * part.size_mm * 0.1 * inward)
    except InvalidPart:
        assume(False)
        raise
    assert M.classify_edges(p)[k] is M.EdgeClass.METASTABLE
    (me,) = [m for m in M.metastable_edges(p) if m.edge == (i, j)]
    assert me.roll_sign == 1  # the com is over vertex i
    lo, hi = me.approach_deg
    assume(hi - lo > 0.01)
    x = np.linspace(lo, hi, 200)[1:-1]
    r = M.radius_function(p, x)
    assert np.all(np.diff(r) <= 1e-9)  # downhill toward the metastable orientation
    np.testing.assert_array_equal(M.catch_state(p, x), me.state)


@pytest.mark.parametrize("offset_mm", [1e-11, 1e-9, 1e-8])
def test_rounding_kink_under_the_com_is_one_flat_stable_side(offset_mm: float) -> None:
    """A rectangle whose bottom midpoint is typed a hair below the line, the com right
    above it: the bottom is one stable side. The kink lies within rounding (1e-9 of the
    part's size, here 6e-8 mm), so it is no hull vertex (planning.part; the mechanics
    once had to read its two halves as one flat side themselves)."""
    p = make_part("k", [[0, 0], [30, -offset_mm], [60, 0], [60, 20], [0, 20]])
    assert 1 not in p.hull
    pa = M.push_align(p)
    assert pa.n_states == 4
    got = np.sort(np.mod(pa.theta_deg + 1.0, 360.0) - 1.0)
    np.testing.assert_allclose(got, [0, 90, 180, 270], atol=1e-6)
    bottom = pa.edges[int(np.argmin(angle_diff(pa.theta_deg, 0.0)))]
    assert bottom == (0, 2)
    assert edge_class_counts(p) == {"stable": 4}
    theta = np.random.default_rng(0).uniform(0, 360, 300)
    near = np.min(angle_diff(theta[:, None], pa.maxima_deg[None, :]), axis=1) < 0.05
    got_c, want = M.catch(p, theta[~near]), GridDescent(p).catch(theta[~near])
    assert np.max(angle_diff(got_c, want)) <= 2 * GRID_STEP_DEG


def edge_class_counts(part: Part) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in M.classify_edges(part):
        out[c.value] = out.get(c.value, 0) + 1
    return out


@pytest.mark.parametrize("decimals", [3, 4, 6, 12])
def test_regular_polygons_rounded_like_a_drawing_keep_their_symmetry(decimals: int) -> None:
    """A regular pentagon (25 mm radius) with coordinates rounded to 0.001 mm or finer has
    a 72 deg push and push-diameter period: no fence can act on the rounding."""
    a = np.deg2rad(90.0 + 72.0 * np.arange(5))
    part = make_part("pent", np.round(np.c_[25 * np.cos(a), 25 * np.sin(a)], decimals))
    assert M.push_period_deg(part) == pytest.approx(72.0)
    assert M.push_diameter_period_deg(part) == pytest.approx(72.0)


def test_a_visibly_irregular_pentagon_is_not_symmetric() -> None:
    """Moving one vertex of the pentagon by 0.2 mm breaks the symmetry."""
    a = np.deg2rad(90.0 + 72.0 * np.arange(5))
    v = np.c_[25 * np.cos(a), 25 * np.sin(a)]
    v[0, 0] += 0.2
    assert M.push_period_deg(make_part("pent", v)) == pytest.approx(360.0)
