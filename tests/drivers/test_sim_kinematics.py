"""The simulator's contact kinematics on random polygons, against planning's mechanics."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.sim import SimParams, StationSimulator
from drivers.sim.kinematics import PartKinematics
from planning.errors import InvalidPart
from planning.mechanics import push as mechanics
from planning.mechanics.peshkin import catch_distance_mm
from planning.mechanics.station import Belt, StationGeometry
from planning.part import Part, make_part


@st.composite
def polygons(draw: st.DrawFn) -> Part:
    """Random polygons from 3-9 points in a 60 mm box (their hull is the contact shape)."""
    n = draw(st.integers(3, 9))
    pts = draw(st.lists(st.tuples(st.floats(0, 60), st.floats(0, 60)), min_size=n,
                        max_size=n))
    arr = np.array(pts)
    # Sort by angle about the centroid so the outline is simple.
    c = arr.mean(axis=0)
    arr = arr[np.argsort(np.arctan2(arr[:, 1] - c[1], arr[:, 0] - c[0]))]
    try:
        part = make_part("random", arr)
    except InvalidPart:
        return draw(st.nothing())
    if part.area_mm2 < 50.0:
        return draw(st.nothing())
    return part


@settings(max_examples=60, deadline=None)
@given(part=polygons(), seed=st.integers(0, 2**31 - 1))
def test_catch_outcome_and_radius_match_the_push_function(part: Part, seed: int) -> None:
    """Random polygons and orientations: same radius and the same catch outcome."""
    kin = PartKinematics(part)
    pa = mechanics.push_align(part)
    rng = np.random.default_rng(seed)
    thetas = rng.uniform(0.0, 360.0, 40)
    radii = mechanics.radius_function(part, thetas)
    for th, r in zip(thetas, radii, strict=True):
        assert abs(kin.radius(math.radians(th)) - r) < 1e-9
        d = np.abs((th - pa.maxima_deg + 180.0) % 360.0 - 180.0)
        if np.min(d) < 1e-3:
            continue
        k = kin.catch_result(math.radians(th))
        assert k is not None
        assert kin.edge_indices(k) == pa.edges[int(pa.state_of(th))]


@settings(max_examples=40, deadline=None)
@given(part=polygons(), seed=st.integers(0, 2**31 - 1))
def test_catch_distance_is_the_peshkin_distance(part: Part, seed: int) -> None:
    """The sticking-slowest integration consumes exactly the catch's Peshkin distance."""
    kin = PartKinematics(part)
    rng = np.random.default_rng(seed)
    for th in rng.uniform(0.0, 360.0, 10):
        d_sim = kin.catch_distance(math.radians(th))
        if not math.isfinite(d_sim) or d_sim > 1e4:
            continue  # balanced (or nearly): the Peshkin distance is unbounded
        d = catch_distance_mm(part, float(th)).distance_mm
        assert abs(d_sim - d) <= 1e-6 * max(1.0, d)


@settings(max_examples=30, deadline=None)
@given(part=polygons())
def test_tilts_within_the_maximum_keep_every_stable_edge(part: Part) -> None:
    """Below the Fig. 4.3 limit a tilt to either stop never turns the part."""
    # The belt wider than the fence: a part at a stop stays on the belt.
    sim = StationSimulator(StationGeometry(belt=Belt(width_mm=400.0)),
                           params=SimParams(step_s=0.05))
    kin = sim.kinematics(part)
    for k in kin.stable_edges():
        edge = kin.edge_indices(k)
        for direction in (-1, 1):
            limit = sim.max_tilt_deg(part, edge, "right" if direction < 0 else "left")
            assert 0.0 < limit <= 90.0
            sim.place_on_fence(part, edge, s_mm=0.0)
            tilt_deg = min(45.0, 0.9 * limit)
            sim.command_fence(direction * tilt_deg, 400.0)
            stop = "right" if direction < 0 else "left"
            # A tiny maximum tilt means a slow slide (thesis §4.3): allow for it.
            slide_s = sim.station.fence.length_mm / (
                sim.station.belt.speed_mm_s * math.sin(math.radians(tilt_deg)))
            assert sim.run_until(
                lambda s, stop=stop: (p := s.part_state()) is not None and p.stop == stop,
                timeout_s=slide_s + 10.0)
            st_ = sim.part_state()
            assert st_ is not None and st_.edge == edge and not sim.events("tipped_at_stop")
            sim.halt_fence()
            sim.command_fence(0.0, 400.0)
            sim.run_until(lambda s: not s.fence_moving(), timeout_s=5.0)
