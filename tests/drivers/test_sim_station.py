"""The station simulator against the planners' mechanics and the thesis's primitives.

The simulator integrates its own contact law (``drivers.sim.kinematics``); these tests
hold it to ``planning.mechanics.push`` (push function), ``planning.mechanics.peshkin`` (catch time)
and an independent force-balance LP (the maximum tilt angle of Fig. 4.3).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from plant_contract import check_station_plant
from scipy.optimize import linprog

from drivers.primitives import apply_action, catch, eject, move_fence, tilt
from drivers.sim import Imperfections, SimParams, StationSimulator, Supply
from drivers.world import World
from planning.mechanics import push as mechanics
from planning.mechanics.peshkin import catch_distance_mm
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.orienting.sensor import Curtain
from planning.part import Part, make_part

try:  # Python 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib  # type: ignore[no-redef]

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "parts"


def _load(name: str) -> Part:
    data = tomllib.loads((CONFIGS / f"{name}.toml").read_text())["part"]
    return make_part(data["name"], data["vertices"], com=data.get("com"))


TRIANGLE = _load("triangle")
TRAPEZOID = _load("trapezoid")
BRACKET = _load("bracket")
HEXAGON = make_part(
    "hexagon", [[0, 0], [30, -4], [52, 6], [50, 28], [24, 36], [3, 22]], com=[24.0, 14.0]
)
#: Bottom edge (0, 1) is nearly unstable: the centre of mass is 0.8 mm from vertex 1,
#: 5 mm up, so the part tips over vertex 1 after turning atan(0.8 / 5) = 9.1 degrees.
TIPPY = make_part("tippy", [[0, 0], [40, 0], [40, 10], [0, 10]], com=[39.2, 5.0])
PARTS = (TRIANGLE, TRAPEZOID, BRACKET, HEXAGON)


def _sim(*, step_s: float = 0.005, friction: float = 0.0, seed: int = 1,
         imperfections: Imperfections | None = None, **kw: float) -> StationSimulator:
    # The belt wider than the fence: a part at a stop stays on the belt.
    station = StationGeometry(belt=Belt(width_mm=400.0),
                              fence=Fence(length_mm=250.0, friction=friction))
    params = SimParams(step_s=step_s, seed=seed,
                       imperfections=imperfections or Imperfections(), **kw)
    return StationSimulator(station, params)


def _edge_of(part: Part, theta_deg: float) -> tuple[int, int]:
    pa = mechanics.push_align(part)
    return pa.edges[int(pa.state_of(theta_deg))]


def _near_maximum(part: Part, theta_deg: float, tol_deg: float = 0.05) -> bool:
    m = mechanics.push_align(part).maxima_deg
    d = np.abs((theta_deg - m + 180.0) % 360.0 - 180.0)
    return bool(np.min(d) < tol_deg)


def _drop_onto_fence(sim: StationSimulator, part: Part, theta_deg: float, x_mm: float) -> None:
    """Put the part just above the fence (at 0 degrees) so the catch starts at once."""
    r = float(mechanics.radius_function(part, theta_deg))
    sim.feed(part, theta_deg=theta_deg, x_mm=x_mm, y_mm=r + 0.2)


def test_simulator_is_a_station_plant() -> None:
    """StationSimulator behaves as the StationPlant protocol the devices rely on says, and
    satisfies the whole World protocol the primitives and steppers rely on."""
    sim = _sim()
    check_station_plant(sim, sim.advance)
    assert isinstance(sim, World)


def test_thousands_of_catches_land_on_the_push_function_edge() -> None:
    """2,000 seeded catches end on the edge and orientation the push function predicts."""
    rng = np.random.default_rng(20261213)
    sim = _sim(step_s=0.05)
    n = 0
    for part in PARTS:
        for _ in range(500):
            theta = float(rng.uniform(0.0, 360.0))
            if _near_maximum(part, theta):
                continue  # the outcome is undefined at a radius maximum
            _drop_onto_fence(sim, part, theta, float(rng.uniform(-60.0, 60.0)))
            st = catch(sim, timeout_s=600.0).state
            assert st.edge == _edge_of(part, theta), (part.name, theta)
            expected = float(mechanics.catch(part, theta))
            assert abs((st.theta_deg - expected + 180.0) % 360.0 - 180.0) < 1e-6
            n += 1
    assert n >= 1990


@pytest.mark.parametrize("part", PARTS, ids=lambda p: p.name)
def test_catch_takes_the_peshkin_distance_at_belt_speed(part: Part) -> None:
    """From first contact to rest takes the catch's Peshkin distance / belt speed."""
    rng = np.random.default_rng(7)
    sim = _sim(step_s=0.002)
    v = sim.station.belt.speed_mm_s
    for _ in range(12):
        theta = float(rng.uniform(0.0, 360.0))
        if _near_maximum(part, theta, 2.0):
            continue
        sim.clear_events()
        _drop_onto_fence(sim, part, theta, 0.0)
        catch(sim, timeout_s=600.0)
        contact = sim.events("contact")[0]
        rested = sim.events("rested")[0]
        assert contact.theta_deg is not None
        expected_s = catch_distance_mm(part, contact.theta_deg).distance_mm / v
        assert rested.time_s - contact.time_s == pytest.approx(expected_s, abs=0.01)


def test_catch_slides_along_the_frictionless_fence() -> None:
    """On a frictionless fence the centre of mass keeps its place along the fence."""
    sim = _sim()
    theta = 40.0
    _drop_onto_fence(sim, TRIANGLE, theta, 10.0)
    st = catch(sim).state
    assert st.com_mm[0] == pytest.approx(10.0, abs=1e-9)


def test_catch_sticks_on_a_fence_with_enough_friction() -> None:
    """Friction above the pivot's force ratio (0.3 > 0.14 here): the contact stays put."""
    sim = _sim(friction=0.3)
    kin = sim.kinematics(TRIANGLE)
    theta = 20.0
    _drop_onto_fence(sim, TRIANGLE, theta, 0.0)
    sim.advance(sim.params.step_s)
    v0 = kin.support_vertex(math.radians(theta))
    contact_x0 = sim.part_state().s_mm + kin.contact_x(v0, math.radians(theta))  # type: ignore[union-attr]
    st = catch(sim).state
    k = kin.edge_position(st.edge)  # type: ignore[arg-type]
    # The pivot vertex is one end of the resting edge; it has not moved along the fence.
    ends = {st.s_mm + kin.contact_x(i, kin.flush[k]) for i in (k, (k + 1) % kin.m)}
    assert min(abs(e - contact_x0) for e in ends) < 1e-6


def _stable_edges(part: Part) -> tuple[tuple[int, int], ...]:
    return mechanics.push_align(part).edges


@pytest.mark.parametrize("part", PARTS, ids=lambda p: p.name)
@pytest.mark.parametrize("direction", [-1, 1], ids=["cw-right", "ccw-left"])
def test_tilt_ends_at_the_chosen_stop_with_unchanged_orientation(part: Part,
                                                                  direction: int) -> None:
    """A tilt within the maximum tilt angle slides the part, unturned, to its stop."""
    sim = _sim()
    side = "right" if direction < 0 else "left"
    for edge in _stable_edges(part):
        if sim.max_tilt_deg(part, edge, side) < 5.0:
            continue  # the stop cannot hold it in a tilt (moving-fence limit, §4.3)
        sim.place_on_fence(part, edge, s_mm=0.0)
        before = sim.part_state()
        assert before is not None
        st = tilt(sim, side).state
        assert st.stop == side
        assert st.edge == edge
        assert st.theta_deg == pytest.approx(before.theta_deg, abs=1e-9)
        assert not sim.events("tipped_at_stop")
        assert sim.part_state() is not None
        kin = sim.kinematics(part)
        # The stop touches the part only up to its height (drivers.world.stop_reach_mm).
        lo, hi = kin.stop_extent(math.radians(st.theta_deg), sim.station.fence.stop_height_mm)
        stop_s = sim.station.fence.right_mm - hi if direction < 0 else \
            sim.station.fence.left_mm - lo
        assert st.s_mm == pytest.approx(stop_s, abs=1e-9)
        move_fence(sim, 0.0, sim.station.fence.tilt_speed_dps)


@pytest.mark.parametrize(("friction", "tilt_deg"),
                         [(0.0, 30.0), (0.3, 45.0), (0.5, 30.0), (0.7, 30.0)])
def test_tilt_slide_speed_balances_belt_drag_and_fence_friction(friction: float,
                                                                tilt_deg: float) -> None:
    """Sliding at u, the belt's drag (along belt minus part velocity) must lie on the fence's
    friction cone: (v sin t - u) / (v cos t) = mu, so u = v (sin t - mu cos t); below the
    friction angle the part does not slide at all."""
    sim = _sim(friction=friction)
    sim.place_on_fence(TRIANGLE, (0, 1), s_mm=-60.0)
    move_fence(sim, -tilt_deg, 400.0)
    s0, t0 = sim.part_state().s_mm, sim.time_s  # type: ignore[union-attr]
    sim.advance(2.0)
    speed = (sim.part_state().s_mm - s0) / (sim.time_s - t0)  # type: ignore[union-attr]
    t = math.radians(tilt_deg)
    v = sim.station.belt.speed_mm_s
    assert speed == pytest.approx(max(0.0, v * (math.sin(t) - friction * math.cos(t))),
                                  abs=1e-9)


def _balance_feasible(part: Part, edge: tuple[int, int], tau_rad: float) -> bool:
    """Independent check (Fig. 4.3): can fence and right-stop forces balance the belt?

    Unknowns: normal forces >= 0 at every hull vertex on the fence and a force >= 0
    along -x at every hull vertex touching the right stop. Equations: force and moment
    balance against the belt's friction (sin tau, -cos tau) through the centre of mass.
    """
    kin = StationSimulator().kinematics(part)
    k = kin.edge_position(edge)
    xs, ys = kin.rotated(kin.flush[k])
    y0 = min(ys)
    xmax = max(xs)
    fence = [i for i in range(kin.m) if ys[i] <= y0 + 1e-9]
    stop = [i for i in range(kin.m) if xs[i] >= xmax - 1e-9]
    cols = []
    for i in fence:  # force (0, 1) at (x, y): moment x
        cols.append((0.0, 1.0, xs[i]))
    for i in stop:  # force (-1, 0) at (x, y): moment y
        cols.append((-1.0, 0.0, ys[i]))
    a_eq = np.array(cols).T
    b_eq = -np.array([math.sin(tau_rad), -math.cos(tau_rad), 0.0])
    res = linprog(np.zeros(len(cols)), A_eq=a_eq, b_eq=b_eq, bounds=[(0, None)] * len(cols),
                  method="highs")
    return bool(res.status == 0)


@pytest.mark.parametrize("part", [*PARTS, TIPPY], ids=lambda p: p.name)
def test_maximum_tilt_angle_is_the_force_balance_limit(part: Part) -> None:
    """The Fig. 4.3 angle separates feasible from infeasible contact-force balances."""
    kin = StationSimulator().kinematics(part)  # the still fence's limit (the moving
    for edge in _stable_edges(part):           # one, max_tilt_deg, is below it)
        tmax = kin.max_tilt_rad(kin.edge_position(edge), -1)
        assert 0 < tmax <= math.pi / 2
        assert _balance_feasible(part, edge, 0.999 * tmax)
        if tmax < math.pi / 2 - 1e-6:
            assert not _balance_feasible(part, edge, min(1.001 * tmax, 0.5 * math.pi - 1e-6))


def test_tilt_past_the_maximum_tips_the_part_at_the_stop() -> None:
    """Tilting steeper than Fig. 4.3 allows turns the part when it meets the stop."""
    sim = _sim()
    edge = (2, 0)
    kin = sim.kinematics(TRIANGLE)
    # The still fence's limit: beyond it the part tips even when the tilt has ended.
    limit = math.degrees(kin.max_tilt_rad(kin.edge_position(edge), 1))
    assert sim.max_tilt_deg(TRIANGLE, edge, "left") < limit < 60.0
    sim.place_on_fence(TRIANGLE, edge, s_mm=0.0)
    sim.command_fence(limit + 10.0, sim.station.fence.tilt_speed_dps)
    sim.run_until(lambda s: bool(s.events("tipped_at_stop")), timeout_s=60.0)
    assert sim.events("tipped_at_stop")
    move_fence(sim, 0.0, sim.station.fence.push_speed_dps)
    st = catch(sim).state
    assert st.edge != edge


@pytest.mark.parametrize("part", PARTS, ids=lambda p: p.name)
def test_stable_push_then_catch_gives_push_of_theta_plus_alpha(part: Part) -> None:
    """Tilt, stable push by alpha, release and catch: the part rests at push(theta+alpha)."""
    rng = np.random.default_rng(99)
    sim = _sim(step_s=0.01)
    sim.place_on_fence(part, _stable_edges(part)[0], s_mm=0.0)
    done = 0
    while done < 10:
        alpha = float(rng.uniform(-85.0, 85.0))
        st0 = sim.part_state()
        assert st0 is not None and st0.mode == "resting"
        target = st0.theta_deg + alpha
        if _near_maximum(part, target, 1.0):
            continue
        st = apply_action(sim, alpha).catch.state
        assert st.edge == _edge_of(part, target), (part.name, st0.theta_deg, alpha)
        done += 1


def test_eject_leaves_at_the_stop_in_the_known_orientation() -> None:
    """After a final tilt, swinging the fence away lets the part go, unturned."""
    sim = _sim()
    sim.place_on_fence(BRACKET, (0, 1), s_mm=0.0)
    st = tilt(sim, "right").state
    fence_deg = sim.true_fence_angle_deg()
    eject(sim)
    assert sim.part_state() is None and not sim.events("contact")
    assert sim.run_until(lambda s: bool(s.exits()), timeout_s=30.0)
    (ex,) = sim.exits()
    assert ex.reason == "downstream" and ex.last_edge == (0, 1)
    # The part left in the orientation it had against the tilted fence.
    assert ex.theta_deg == pytest.approx((st.theta_deg + fence_deg) % 360.0, abs=1e-6)
    assert ex.com_mm[0] == pytest.approx(st.com_mm[0], abs=1e-6)
    assert sim.part_state() is None and sim.curtain_mask() == 0


# -- curtain ----------------------------------------------------------------------


@pytest.mark.parametrize("part", PARTS, ids=lambda p: p.name)
def test_curtain_mask_is_the_resting_diameter_mask(part: Part) -> None:
    """Resting on each stable edge, the mask is Curtain.mask of the push-diameter."""
    sim = _sim()
    curtain = sim.curtain
    pa = mechanics.push_align(part)
    for k, edge in enumerate(pa.edges):
        sim.place_on_fence(part, edge, s_mm=5.0)
        assert sim.curtain_mask() == curtain.mask(float(pa.diameter_mm[k]))
        assert sim.curtain_mask() != 0


def test_curtain_reads_zero_without_a_part_in_front() -> None:
    """No part, or a part still far upstream, blocks no beam."""
    sim = _sim()
    assert sim.curtain_mask() == 0
    sim.feed(TRIANGLE, theta_deg=0.0, x_mm=0.0, y_mm=200.0)
    assert sim.curtain_mask() == 0


def test_curtain_mask_geometry_during_approach() -> None:
    """A part crossing the curtain blocks exactly the beams its outline straddles."""
    curtain = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48)
    sim = StationSimulator(curtain=curtain)
    sim.feed(TRIANGLE, theta_deg=0.0, x_mm=0.0, y_mm=60.0)  # com 60 mm up: spans 50..80
    mask = sim.curtain_mask()
    heights = curtain.heights_mm
    lo, hi = 60.0 - 10.0, 60.0 + 20.0
    expected = sum(1 << k for k, h in enumerate(heights) if lo <= h < hi)
    assert mask == expected


# -- failure injections -------------------------------------------------------------


def test_fence_angle_error_makes_the_true_angle_differ_from_the_encoder() -> None:
    """fence_angle_error_deg: the joint stops off target while the encoder says target."""
    sim = _sim(imperfections=Imperfections(fence_angle_error_deg=1.0))
    errs = []
    for target in np.linspace(-40.0, 40.0, 40):
        move_fence(sim, float(target), 400.0)
        assert sim.fence_angle_deg() == pytest.approx(float(target), abs=1e-12)
        errs.append(sim.true_fence_angle_deg() - float(target))
    assert 0.6 < float(np.std(errs)) < 1.5
    perfect = _sim()
    move_fence(perfect, 30.0, 400.0)
    assert perfect.true_fence_angle_deg() == perfect.fence_angle_deg() == 30.0


def test_fence_angle_error_changes_the_push_outcome_near_a_boundary() -> None:
    """With fence errors a push aimed 0.5 deg inside a resting range can miss it."""
    pa = mechanics.push_align(TRIANGLE)
    hi = float(pa.resting_hi_deg[0])
    outcomes = set()
    for seed in range(12):
        sim = _sim(seed=seed, step_s=0.01,
                   imperfections=Imperfections(fence_angle_error_deg=2.0))
        sim.place_on_fence(TRIANGLE, pa.edges[0], s_mm=0.0)
        theta = sim.part_state().theta_deg  # type: ignore[union-attr]
        alpha = (hi - 0.5 - theta + 180.0) % 360.0 - 180.0
        outcomes.add(apply_action(sim, alpha).catch.state.edge)
    assert len(outcomes) == 2


def test_belt_ripple_modulates_the_belt_speed() -> None:
    """belt_ripple: the actual speed swings by the ripple fraction around the set speed."""
    sim = _sim(imperfections=Imperfections(belt_ripple=0.05))
    speeds = []
    for _ in range(400):
        sim.advance(0.01)
        speeds.append(sim.belt_speed_mm_s())
    assert max(speeds) == pytest.approx(21.0, abs=0.05)
    assert min(speeds) == pytest.approx(19.0, abs=0.05)
    sim.set_belt(False)
    assert sim.belt_speed_mm_s() == 0.0


def test_curtain_flicker_flips_one_beam() -> None:
    """curtain_flicker_rate = 1: every read differs from the truth in exactly one beam."""
    sim = _sim(imperfections=Imperfections(curtain_flicker_rate=1.0))
    sim.place_on_fence(TRIANGLE, (0, 1))
    truth = sim.true_curtain_mask()
    for _ in range(50):
        assert bin(sim.curtain_mask() ^ truth).count("1") == 1
    quiet = _sim(imperfections=Imperfections(curtain_flicker_rate=0.0))
    quiet.place_on_fence(TRIANGLE, (0, 1))
    assert all(quiet.curtain_mask() == truth for _ in range(50))


def test_curtain_jitter_spreads_readings_within_the_noise_range() -> None:
    """curtain_jitter_mm: readings vary, all inside the planners' noise reading range."""
    curtain = Curtain(pitch_mm=1.0, first_beam_mm=0.5, beams=64, noise_mm=1.5)
    sim = StationSimulator(params=SimParams(imperfections=Imperfections(
        curtain_jitter_mm=1.5)), curtain=curtain)
    sim.place_on_fence(TRIANGLE, (0, 1))
    st = sim.part_state()
    assert st is not None and st.diameter_mm is not None
    lo, hi = curtain.reading_range(st.diameter_mm)
    readings = {bin(sim.curtain_mask()).count("1") for _ in range(300)}
    assert len(readings) >= 3
    assert all(lo <= r <= hi for r in readings)
    assert all(m & (m + 1) == 0 for m in {sim.curtain_mask() for _ in range(50)})  # runs


def test_turn_away_rolls_a_part_off_a_nearly_unstable_edge_during_a_tilt() -> None:
    """turn_away_rate = 1: a tilt on a nearly unstable edge turns the part to another."""
    kin = StationSimulator().kinematics(TIPPY)
    assert math.degrees(kin.margin_rad(kin.edge_position((0, 1)))) < 10.0
    sim = _sim(imperfections=Imperfections(turn_away_rate=1.0))
    sim.place_on_fence(TIPPY, (0, 1), s_mm=-20.0)
    sim.command_fence(-20.0, sim.station.fence.tilt_speed_dps)
    assert sim.run_until(lambda s: bool(s.events("turned_away")), timeout_s=30.0)
    move_fence(sim, 0.0, sim.station.fence.tilt_speed_dps)
    assert catch(sim).state.edge != (0, 1)


def test_turn_away_spares_a_safely_stable_edge() -> None:
    """turn_away_rate = 1 does nothing on an edge far from tipping."""
    sim = _sim(imperfections=Imperfections(turn_away_rate=1.0))
    sim.place_on_fence(TIPPY, (1, 2), s_mm=0.0)
    st = tilt(sim, "right").state
    assert st.edge == (1, 2) and not sim.events("turned_away")


def test_short_catch_is_not_settled_after_the_peshkin_time() -> None:
    """short_catch_rate = 1: after the Peshkin time the part still turns; later it rests."""
    theta = 25.0
    need = catch_distance_mm(TRIANGLE, theta, safety_factor=1.15).distance_mm / 20.0
    for rate, settled in ((1.0, False), (0.0, True)):
        sim = _sim(imperfections=Imperfections(short_catch_rate=rate))
        _drop_onto_fence(sim, TRIANGLE, theta, 0.0)
        sim.advance(need + 0.05)
        st = sim.part_state()
        assert st is not None and (st.mode == "resting") is settled
        assert bool(sim.events("short_catch")) is not settled
    assert catch(sim).state.edge == _edge_of(TRIANGLE, theta)


def test_imperfection_rates_are_frequencies() -> None:
    """Rates below 1 fire at about their rate (seeded; binomial 99.9 % bounds)."""
    sim = _sim(step_s=0.05, imperfections=Imperfections(short_catch_rate=0.3,
                                                        curtain_flicker_rate=0.2))
    sim.place_on_fence(TRIANGLE, (0, 1))
    truth = sim.true_curtain_mask()
    flicker = sum(sim.curtain_mask() != truth for _ in range(1000))
    assert 160 <= flicker <= 240
    rng = np.random.default_rng(3)
    for _ in range(200):
        theta = float(rng.uniform(0.0, 360.0))
        if _near_maximum(TRIANGLE, theta, 1.0):
            continue
        _drop_onto_fence(sim, TRIANGLE, theta, 0.0)
        catch(sim, timeout_s=600.0)
    contacts = len(sim.events("contact"))
    shorts = len(sim.events("short_catch"))
    assert contacts > 150
    assert 0.3 * contacts - 3.3 * math.sqrt(0.21 * contacts) <= shorts <= \
        0.3 * contacts + 3.3 * math.sqrt(0.21 * contacts)


# -- supply -------------------------------------------------------------------------


def test_parts_arrive_at_the_interval_with_random_pose() -> None:
    """The supply releases a part every interval once the station is clear."""
    sim = _sim(supply_interval_s=3.0)
    sim.set_supply(TRIANGLE)
    thetas, xs, times = [], [], []
    for _ in range(30):
        sim.run_until(lambda s: s.part_state() is not None, timeout_s=10.0)
        st = sim.part_state()
        assert st is not None and st.mode == "free"
        thetas.append(st.world_theta_deg)
        xs.append(st.com_mm[0])
        times.append(sim.time_s)
        sim.remove_part()
    gaps = np.diff(times)
    assert np.all(gaps >= 3.0 - 1e-9) and np.all(gaps <= 3.0 + 0.006)
    assert np.std(thetas) > 60.0 and np.ptp(xs) > 80.0
    half_fence = sim.station.fence.length_mm / 2
    assert max(abs(x) for x in xs) <= half_fence - TRIANGLE.size_mm


def test_mixed_supply_and_switching_part_type() -> None:
    """A mixed supply brings every type; switching brings only the new type."""
    sim = _sim(supply_interval_s=0.0)
    sim.set_supply(Supply([TRIANGLE, TRAPEZOID, BRACKET], weights=[1, 1, 2]))
    seen = []
    for _ in range(200):
        sim.run_until(lambda s: s.part_state() is not None, timeout_s=1.0)
        seen.append(sim.part_state().part.name)  # type: ignore[union-attr]
        sim.remove_part()
    counts = {n: seen.count(n) for n in set(seen)}
    assert set(counts) == {"triangle", "trapezoid", "bracket"}
    assert counts["bracket"] > counts["triangle"]
    sim.set_supply(HEXAGON)
    for _ in range(20):
        sim.run_until(lambda s: s.part_state() is not None, timeout_s=1.0)
        assert sim.part_state().part.name == "hexagon"  # type: ignore[union-attr]
        sim.remove_part()


def test_supply_with_restricted_orientations() -> None:
    """Arrivals from a supply restricted to two orientation ranges (one across 0 deg)
    arrive only within them, covering both; bad ranges are refused."""
    sim = _sim(supply_interval_s=0.0)
    sim.set_supply(Supply([TRIANGLE], orientations_deg=[(350.0, 370.0), (100.0, 105.0)]))
    seen = []
    for _ in range(120):
        sim.run_until(lambda s: s.part_state() is not None, timeout_s=1.0)
        ev = [e for e in sim.events("arrived")][-1]
        seen.append(ev.theta_deg)
        sim.remove_part()
    assert all(t >= 350.0 or t <= 10.0 or 100.0 <= t <= 105.0 for t in seen), seen
    near_zero = sum(t >= 350.0 or t <= 10.0 for t in seen)
    assert 70 <= near_zero <= 115  # 20 of the 25 degrees: about 4 in 5
    for bad in ([], [(10.0, 10.0)], [(0.0, math.inf)]):
        with pytest.raises(ValueError, match="orientations_deg"):
            Supply([TRIANGLE], orientations_deg=bad)


def test_next_part_arrives_once_the_ejected_one_is_out_of_reach() -> None:
    """The singulator releases the next part as soon as the fence cannot touch the last."""
    sim = _sim(supply_interval_s=0.0)
    sim.set_supply(TRIANGLE)
    first = catch(sim).state
    tilt(sim, "right")
    eject(sim)  # swings back once the part is out of the fence's reach
    t_home = sim.time_s
    assert sim.run_until(lambda s: (p := s.part_state()) is not None and p.uid != first.uid,
                         timeout_s=30.0)
    arrived = next(e for e in sim.events("arrived") if e.uid != first.uid)
    # Released no later than the fence came home (not after the last part's exit).
    assert arrived.time_s <= t_home + sim.params.step_s
    assert sim.run_until(lambda s: bool(s.exits()), timeout_s=30.0)
    assert sim.exits()[0].uid == first.uid
    # It arrived beyond the fence's reach, so the swinging fence never met it.
    assert not [e for e in sim.events("contact") if e.uid == arrived.uid and
                e.time_s < arrived.time_s + 1.0]


def test_ground_truth_outline_and_fence_geometry() -> None:
    """The outline lies on the fence (lowest point on its line) between the stops."""
    sim = _sim()
    sim.place_on_fence(BRACKET, (0, 1), s_mm=20.0)
    st = sim.part_state()
    assert st is not None
    ys = [p[1] for p in st.outline_mm]
    assert min(ys) == pytest.approx(0.0, abs=1e-9)
    assert max(ys) - min(ys) == pytest.approx(st.diameter_mm)
    (x0, y0), (x1, y1) = sim.fence_segment_mm()
    assert (x0, y0, x1, y1) == pytest.approx((-125.0, 0.0, 125.0, 0.0))
    assert x0 < min(p[0] for p in st.outline_mm) < max(p[0] for p in st.outline_mm) < x1


def test_a_part_too_large_for_the_fence_is_refused() -> None:
    """A supply part that cannot arrive in front of the fence is a clear ValueError."""
    big = make_part("slab", [[0, 0], [300, 0], [300, 20], [0, 20]])
    with pytest.raises(ValueError, match=r"slab.*cannot arrive in front of the fence"):
        _sim().set_supply(big)


def test_full_cycle_with_arrivals_is_deterministic_for_a_seed() -> None:
    """Same seed, same world: arrivals, catches and exits repeat exactly."""

    def run(seed: int) -> list[tuple[str, float, tuple[int, int] | None]]:
        sim = _sim(seed=seed, supply_interval_s=1.0)
        sim.set_supply(Supply([TRIANGLE, BRACKET]))
        for _ in range(5):
            catch(sim)
            tilt(sim, "right")
            eject(sim)
        return [(e.kind, round(e.time_s, 6), e.edge) for e in sim.events()]

    assert run(3) == run(3)
    assert run(3) != run(4)


# -- plant interface ------------------------------------------------------------------


def test_fence_moves_at_the_commanded_speed_and_halts() -> None:
    """command_fence runs at velocity_dps; halt_fence stops where the joint is."""
    sim = _sim()
    sim.command_fence(30.0, 10.0)
    sim.advance(1.0)
    assert sim.fence_moving() and sim.fence_angle_deg() == pytest.approx(10.0, abs=1e-9)
    sim.halt_fence()
    sim.advance(1.0)
    assert not sim.fence_moving() and sim.fence_angle_deg() == pytest.approx(10.0, abs=1e-9)


@pytest.mark.parametrize(
    ("target", "velocity", "match"),
    [(math.nan, 10.0, "target_deg"), (181.0, 10.0, "outside"), (10.0, 0.0, "velocity_dps"),
     (10.0, -1.0, "velocity_dps")],
)
def test_bad_fence_commands_are_refused(target: float, velocity: float, match: str) -> None:
    """Non-finite or out-of-range targets and non-positive speeds raise ValueError."""
    with pytest.raises(ValueError, match=match):
        _sim().command_fence(target, velocity)


def test_parameters_are_validated_with_named_keys() -> None:
    """Bad parameters name the table and key."""
    with pytest.raises(ValueError, match=r"Belt\.speed_mm_s"):
        Belt(speed_mm_s=-1.0)
    with pytest.raises(ValueError, match=r"Imperfections\.short_catch_rate"):
        Imperfections(short_catch_rate=2.0)
    with pytest.raises(ValueError, match=r"Fence\.pivot_along_mm"):
        Fence(length_mm=100.0, pivot_along_mm=150.0)
