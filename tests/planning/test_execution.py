"""Plan execution motions: tilt direction and size, catch waits, refusals."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from celld.config import load_part, load_station
from planning.mechanics.limits import max_tilt_deg, max_tilt_moving_deg
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.mechanics.timing import MAX_TILT_DEG, slide_time_s, turning_holds
from planning.orienting.execution import NotExecutable, prepare_plan
from planning.orienting.plan import Act, Goal
from planning.orienting.planner import plan_orienting
from planning.orienting.sensor import Curtain
from planning.part import make_part

ROOT = Path(__file__).resolve().parents[2]
STATION = load_station(ROOT / "celld" / "data" / "station.toml")


def geometry(fence: Fence, belt: Belt) -> StationGeometry:
    """The station's belt and fence as the mechanics see them."""
    return StationGeometry(belt, fence)


def tilting(station: StationGeometry, tilt_speed_dps: float) -> StationGeometry:
    """The same station with its fence tilting at ``tilt_speed_dps``."""
    return replace(station, fence=replace(station.fence, tilt_speed_dps=tilt_speed_dps))


def steps(node):
    for b in node.branches:
        yield b.then
        if isinstance(b.then, Act):
            yield from steps(b.then.next)


def _slide_s(length_mm: float, v_mm_s: float, tilt_deg: float, mu: float) -> float:
    """Slide time from the belt velocity resolved on the tilted fence: the tangential
    component moves the part, Coulomb friction takes mu times the normal one."""
    tau = math.radians(tilt_deg)
    tangent = np.array([math.cos(tau), math.sin(tau)])  # fence direction
    normal = np.array([-math.sin(tau), math.cos(tau)])
    belt = np.array([0.0, -v_mm_s])
    speed = abs(belt @ tangent) - mu * abs(belt @ normal)
    return length_mm / speed


@pytest.mark.parametrize("name", ["bracket", "triangle", "tab"])
def test_every_step_has_a_motion(name: str) -> None:
    """Each act tilts toward the stop its direction needs (§4.2.2) and waits for the
    re-catch; each goal ejects to the right (clockwise tilt)."""
    part = STATION.part_file(name).part
    plan = plan_orienting([part], STATION.sensor, goal="edge")
    ex = prepare_plan(plan, [part], STATION.sensor, geometry(STATION.fence, STATION.belt))
    n = 0
    for step in steps(plan.root):
        m = ex.motion(step)
        n += 1
        assert 0 < abs(m.tilt_deg) <= MAX_TILT_DEG
        assert m.slide_s == pytest.approx(_slide_s(STATION.fence.length_mm,
                                                   STATION.belt.speed_mm_s, m.tilt_deg,
                                                   STATION.fence.friction))
        if isinstance(step, Goal):
            assert m.tilt_deg < 0 and m.action_deg is None
        else:
            assert m.action_deg == step.action_deg
            assert (m.tilt_deg < 0) == (step.action_deg >= 0)
            assert m.catch_s > 0
    assert n >= 2
    assert ex.reject.tilt_deg > 0
    assert ex.root_catch_cap_s > 0


def test_large_action_refused_with_reason() -> None:
    """A plan needing a push beyond [fence].max_action_deg is not executable here."""
    part = load_part(ROOT / "configs" / "parts" / "trapezoid.toml").part
    plan = plan_orienting([part], STATION.sensor, goal="edge")
    with pytest.raises(NotExecutable, match=r"max_action_deg"):
        prepare_plan(plan, [part], STATION.sensor, geometry(STATION.fence, STATION.belt))
    # Without the fence's limit the push still cannot run: near 180 deg the part lies
    # behind the fence's other arm, which sweeps through it on the way back (issue 14).
    relaxed = replace(STATION.fence, max_action_deg=180.0)
    with pytest.raises(NotExecutable, match=r"-173\.4 deg push the fence's return"):
        prepare_plan(plan, [part], STATION.sensor, geometry(relaxed, STATION.belt))


def test_friction_too_high_refused() -> None:
    """A fence whose friction angle exceeds every safe tilt cannot slide parts to a stop."""
    part = STATION.part_file("triangle").part
    plan = plan_orienting([part], STATION.sensor, goal="edge")
    sticky = replace(STATION.fence, friction=2.0)  # 63 deg friction angle
    with pytest.raises(NotExecutable, match="friction"):
        prepare_plan(plan, [part], STATION.sensor, geometry(sticky, STATION.belt))


@pytest.mark.parametrize(("tilt_deg", "mu"), [(30.0, 0.0), (30.0, 0.15), (45.0, 0.3),
                                              (-20.0, 0.1)])
def test_slide_time_with_fence_friction(tilt_deg: float, mu: float) -> None:
    """With fence friction mu the slide takes L / (v (sin tau - mu cos tau))."""
    assert slide_time_s(200.0, 20.0, tilt_deg, mu) == pytest.approx(
        _slide_s(200.0, 20.0, abs(tilt_deg), mu))


def test_no_slide_below_the_friction_angle() -> None:
    """A tilt at or below the friction angle does not slide the part."""
    with pytest.raises(ValueError, match="friction angle"):
        slide_time_s(200.0, 20.0, 5.0, 0.1)  # friction angle 5.7 deg


RECT = make_part("rect", [[0, 0], [40, 0], [40, 20], [0, 20]], goal_edge=(0, 1))
TWIN_FENCE = Fence(length_mm=250.0, tilt_speed_dps=6.0, drop_speed_dps=150.0)
TWIN_BELT = Belt(speed_mm_s=20.0, width_mm=300.0)
TWIN_CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)


def test_tilt_below_the_moving_fence_limit() -> None:
    """Every tilt stays within 90 % of the moving-fence limit, at its own tilt speed, of
    the states it may meet, which for a rectangle on its short side is below the
    still-fence Fig. 4.3 limit that the daemon used to tilt to."""
    plan = plan_orienting([RECT], TWIN_CURTAIN, goal="edge")
    ex = prepare_plan(plan, [RECT], TWIN_CURTAIN, geometry(TWIN_FENCE, TWIN_BELT))
    assert ex.reject.tilt_speed_dps <= TWIN_FENCE.tilt_speed_dps
    station = tilting(geometry(TWIN_FENCE, TWIN_BELT), ex.reject.tilt_speed_dps)
    moving = min(max_tilt_moving_deg(RECT, ex.model.states[s].theta_deg, "left", station)
                 for s in ex.model.all_states)
    still = min(max_tilt_deg(RECT, ex.model.states[s].theta_deg, "left",
                             half_length_mm=station.fence.half_length_mm,
                             stop_height_mm=station.fence.stop_height_mm)
                for s in ex.model.all_states)
    assert ex.reject.tilt_deg == pytest.approx(min(MAX_TILT_DEG, 0.9 * moving))
    assert ex.reject.tilt_deg < min(MAX_TILT_DEG, 0.9 * still)


def _tilt_s(tilt_deg: float, speed_dps: float, fence: Fence, belt: Belt) -> float:
    return tilt_deg / speed_dps + _slide_s(fence.length_mm, belt.speed_mm_s, tilt_deg,
                                           fence.friction)


def test_slow_tilt_when_the_fast_one_barely_slides() -> None:
    """The bracket on its 270 deg edge tolerates only about 10 deg at the station's
    6 deg/s (0.9 of the moving limit), which leaves it sliding at under 0.5 mm/s against
    friction 0.15: the push tilts slower and steeper instead, and each motion's tilt
    plus slide is the shortest of the speeds tried (each judged by the moving-fence
    limit at that speed)."""
    part = STATION.part_file("bracket").part
    plan = plan_orienting([part], STATION.sensor, goal="edge")
    ex = prepare_plan(plan, [part], STATION.sensor, geometry(STATION.fence, STATION.belt))
    base = geometry(STATION.fence, STATION.belt)
    slowed = 0
    for step, states in [*_steps_with_states(ex, plan.root), (None, ex.model.all_states)]:
        m = ex.reject if step is None else ex.motion(step)
        side = "right" if m.tilt_deg < 0 else "left"
        cands = {}
        for frac in (1.0, 0.5, 0.25):
            w = STATION.fence.tilt_speed_dps * frac
            st = tilting(base, w)
            lim = min(MAX_TILT_DEG, min(0.9 * max_tilt_moving_deg(
                part, ex.model.states[s].theta_deg, side, st) for s in states))
            if lim > math.degrees(math.atan(STATION.fence.friction)) + 1.0:
                cands[w] = (lim, _tilt_s(lim, w, STATION.fence, STATION.belt))
        w_best = min(cands, key=lambda w: cands[w][1])
        assert m.tilt_speed_dps == pytest.approx(w_best)
        assert abs(m.tilt_deg) == pytest.approx(cands[w_best][0])
        assert m.tilt_s == pytest.approx(cands[w_best][1])
        slowed += m.tilt_speed_dps < STATION.fence.tilt_speed_dps
    assert slowed >= 1
    assert max(ex.motion(s).tilt_s for s in steps(plan.root)) < 120.0


def _steps_with_states(ex, node):
    """Each Act / Goal with the states its branch reading admits at its node."""
    here = ex.states[id(node)]
    for b in node.branches:
        sub = here if b.reading is None else frozenset(
            s for s in here if b.reading[0] <= ex.model.states[s].reading[1]
            and ex.model.states[s].reading[0] <= b.reading[1])
        yield b.then, sub or here
        if isinstance(b.then, Act):
            yield from _steps_with_states(ex, b.then.next)


@pytest.mark.twin
def test_tilt_keeps_the_part_in_the_twin() -> None:
    """In the MuJoCo twin, a rectangle standing on its short side that reaches the stop
    mid-tilt at 6 deg/s stays put at the daemon's tilt, and tips at the still-fence
    limit's 45 deg (thesis §4.3: parts meeting a stop mid-tilt)."""
    pytest.importorskip("mujoco")
    from celld.devices import twin_station_from_config
    from drivers import primitives as prim
    from drivers.twin.plant import TwinPlant
    from drivers.twin.world import TwinWorld

    plan = plan_orienting([RECT], TWIN_CURTAIN, goal="edge")
    ex = prepare_plan(plan, [RECT], TWIN_CURTAIN, geometry(TWIN_FENCE, TWIN_BELT))
    station = twin_station_from_config(TWIN_FENCE, TWIN_BELT, None).with_(
        tilt_speed_dps=ex.reject.tilt_speed_dps)
    rotated = {}
    for angle in (ex.reject.tilt_deg, MAX_TILT_DEG):
        world = TwinPlant(station, None, world=TwinWorld(RECT, station))
        world.feed(RECT, theta_deg=90.0, x_mm=-(station.half_length_mm - 25.0), gap_mm=0.3)
        assert prim.catch(world).settled
        result = prim.tilt(world, "left", angle_deg=angle)
        assert result.at_stop
        rotated[angle] = abs(result.rotated_deg)
    assert rotated[ex.reject.tilt_deg] < 1.0
    assert rotated[MAX_TILT_DEG] > 5.0


def _mid_catch_runs(part, sf, theta0s) -> dict[int, float]:
    """The longest time the station simulator (its own contact kinematics, imperfections
    off) shows each reading unchanged after contact while the part is still turning to
    an edge with another reading."""
    from dataclasses import replace as dc_replace

    from celld.devices import _kinematic_world
    from drivers.sim.clock import ManualClock
    from drivers.sim.params import Imperfections

    sim_cfg = dc_replace(sf.sim, imperfections=Imperfections())
    sim = _kinematic_world(dc_replace(sf, sim=sim_cfg), ManualClock())
    sim.set_supply(None)
    seen: dict[int, float] = {}
    for theta0 in theta0s:
        sim.feed(part, theta_deg=float(theta0))
        runs: list[tuple[int, float]] = []  # (reading, steady time) of finished runs
        contact = last = None
        since = 0.0
        t0 = sim.time_s
        while sim.time_s - t0 < 120.0:
            sim.advance(0.05)
            mask = sim.true_curtain_mask()
            if mask & 1 and contact is None:
                contact, since = sim.time_s, sim.time_s
            count = bin(mask).count("1")
            if count != last:
                if contact is not None and last is not None:
                    runs.append((last, sim.time_s - since))
                last, since = count, sim.time_s
            state = sim.part_state()
            if state is not None and state.mode == "resting":
                break
        for r, dt in runs:
            if r != last:
                seen[r] = max(seen.get(r, 0.0), dt)
        sim.remove_part()
    return seen


@pytest.mark.parametrize("name", ["bracket", "triangle", "tab", "trapezoid"])
def test_turning_holds_cover_what_the_simulator_holds_mid_catch(name: str) -> None:
    """Every reading the simulator shows unchanged mid-catch (from a 2 deg grid and from
    just beside each radius maximum) is held at least that long by the root's holds, so
    the daemon never senses a part still turning; and some resting reading is trusted
    within a few seconds, or every root catch would wait for the slowest catch."""
    from planning.mechanics.push import push_align
    from planning.orienting.build import build_model

    part = STATION.part_file(name).part
    maxima = push_align(part).maxima_deg
    theta0s = [*np.arange(0.37, 360.0, 2.0),
               *(m + d for m in maxima for d in (-2.0, -0.7, -0.2, 0.2, 0.7, 2.0))]
    held = _mid_catch_runs(part, STATION, theta0s)
    holds = turning_holds([part], STATION.sensor, STATION.belt.speed_mm_s)
    short = {r: (dt, holds.get(r, 0.0)) for r, dt in held.items()
             if dt > 0.2 and holds.get(r, 0.0) < dt}  # 0.2 s: the simulator's sampling
    assert not short, short
    resting = {r for st in build_model([part], STATION.sensor).states
               for r in range(st.reading[0], st.reading[1] + 1)}
    assert min(holds.get(r, 0.0) for r in resting) < 3.0


def test_turning_holds_after_an_action_cover_the_simulators_catch() -> None:
    """After an action the orientation at contact is known to +-1 deg: the holds of
    those contacts cover every mid-catch run the simulator shows from them, and are
    shorter than the root's (that is what makes the catch after an action quick)."""
    part = STATION.part_file("bracket").part
    from planning.orienting.build import build_model

    model = build_model([part], STATION.sensor)
    root = turning_holds([part], STATION.sensor, STATION.belt.speed_mm_s)
    for st in model.states:
        for alpha in (35.0, -60.0, 100.0):
            theta = st.theta_deg + alpha
            holds = turning_holds([part], STATION.sensor, STATION.belt.speed_mm_s,
                                  contacts=[(part, theta)])
            held = _mid_catch_runs(part, STATION, [theta - 1.0, theta, theta + 1.0])
            short = {r: (dt, holds.get(r, 0.0)) for r, dt in held.items()
                     if dt > 0.2 and holds.get(r, 0.0) < dt}
            assert not short, (st.theta_deg, alpha, short)
            assert all(t <= root.get(r, 0.0) + 1e-9 for r, t in holds.items())
