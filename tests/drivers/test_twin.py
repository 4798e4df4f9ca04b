"""The MuJoCo twin: model, catches against the push function, primitives' limits, plans.

Every expectation comes from ``planning.mechanics.push`` or from the analytic limits of
thesis ch. 4, never from the twin's own output. Kept to a few fast cases (issue 7:
the whole twin suite well under a minute).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely

mujoco = pytest.importorskip("mujoco")

from celld.cli import main as celld_main  # noqa: E402
from drivers import primitives as prim  # noqa: E402
from drivers.twin.experiments.trials import limit_distance_deg  # noqa: E402
from drivers.twin.mjcf import build_mjcf  # noqa: E402
from drivers.twin.plant import TwinPlant  # noqa: E402
from drivers.twin.station import TwinStation  # noqa: E402
from drivers.twin.world import TwinWorld  # noqa: E402
from planning.mechanics import push as mechanics  # noqa: E402
from planning.mechanics.limits import max_stable_belt_speed_mm_s, max_tilt_deg  # noqa: E402
from planning.mechanics.station import Belt, Fence  # noqa: E402
from planning.mechanics.support import support_grid  # noqa: E402
from planning.part import make_part  # noqa: E402

pytestmark = pytest.mark.twin

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]], goal_edge=(0, 1))
BRACKET = make_part("bracket", [[0, 0], [60, 0], [60, 12], [14, 12], [14, 35], [0, 35]])
STATION = TwinStation(belt=Belt(width_mm=300.0),
                      fence=Fence(length_mm=250.0, drop_speed_dps=150.0))


def test_model_follows_the_known_good_settings() -> None:
    """The MJCF has radian angles, elliptic cones, 1 ms implicitfast and a frictionless fence."""
    xml = build_mjcf(BRACKET, STATION)
    assert '<compiler angle="radian"' in xml
    m = mujoco.MjModel.from_xml_string(xml)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.timestep == pytest.approx(0.001)
    fence = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "fence")
    assert m.geom_priority[fence] == 1 and m.geom_condim[fence] == 1
    assert m.geom_friction[fence][0] == 0.0


def test_supports_stand_on_the_real_footprint_with_the_com_as_their_centre() -> None:
    """Support spheres of a nonconvex part lie inside its outline (not in the notch)."""
    pts = support_grid(BRACKET, 50) + BRACKET.com
    assert 40 <= len(pts) <= 60
    outline = shapely.Polygon(BRACKET.vertices)
    assert all(outline.contains(shapely.Point(p)) for p in pts)
    np.testing.assert_allclose(pts.mean(axis=0), BRACKET.com, atol=1e-9)


def test_station_values_are_checked_by_field() -> None:
    """A bad twin extra or geometry value is refused naming its field (the [twin]
    table's file errors are celld.config's, tests/celld/test_config.py)."""
    with pytest.raises(ValueError, match=r"TwinStation\.supports"):
        TwinStation(supports=2)
    with pytest.raises(ValueError, match=r"Belt\.speed_mm_s"):
        TwinStation().with_(belt_speed_mm_s=-1.0)


@pytest.mark.parametrize("part", [TRIANGLE, BRACKET], ids=lambda p: p.name)
def test_random_catches_agree_with_the_push_function(part) -> None:  # type: ignore[no-untyped-def]
    """Catches from seeded random orientations, away from the guard band, end where
    planning.mechanics.push.catch says."""
    rng = np.random.default_rng(7)
    world = TwinWorld(part, STATION)
    starts = [t for t in rng.uniform(0.0, 360.0, 40) if limit_distance_deg(part, t) > 1.0][:7]
    for theta0 in starts:
        world.reset()
        plant = TwinPlant(STATION, None, world=world)
        plant.feed(part, theta_deg=float(theta0), x_mm=float(rng.uniform(-40, 40)), gap_mm=2.0)
        c = prim.catch(plant)
        expected = float(mechanics.catch(part, float(theta0)))
        assert c.settled, theta0
        assert abs((c.theta_deg - expected + 180) % 360 - 180) < 1.0, (theta0, c, expected)
        assert 0.0 < c.settle_time_s < 8.0


def test_max_tilt_matches_figure_4_3_closed_form() -> None:
    """For a vertex at the stop, tan(max tilt) = (distance to the stop-side end of the
    edge from the com's foot) / (com height) (Fig. 4.3)."""
    # Triangle on edge (0,1) (theta 0): com (50/3, 10); right end at x = 50.
    assert max_tilt_deg(TRIANGLE, 0.0, "right") == pytest.approx(
        math.degrees(math.atan2(50 - 50 / 3, 10)), abs=1e-3)
    rect = make_part("rect", [[0, 0], [40, 0], [40, 10], [0, 10]])
    # A rectangle's side rests flush on the stop: the stop (15 mm) reaches above its
    # com (5 mm), so no tilt can turn it.
    assert max_tilt_deg(rect, 0.0, "left", stop_height_mm=15.0) == 90.0
    assert max_tilt_deg(rect, 0.0, "left", stop_height_mm=4.0) < 90.0


def test_tilt_below_its_limit_keeps_the_part_and_above_it_turns_it() -> None:
    """State 90 deg of the triangle against the left stop: 20 deg keeps it, 75 deg
    (beyond the static Fig. 4.3 limit of 50 deg) turns it."""
    static = max_tilt_deg(TRIANGLE, 90.0, "left", half_length_mm=STATION.half_length_mm)
    assert 40.0 < static < 60.0
    results = {}
    for angle in (20.0, 75.0):
        w = TwinPlant(STATION, None, world=TwinWorld(TRIANGLE, STATION))
        w.feed(TRIANGLE, theta_deg=90.0, x_mm=-STATION.half_length_mm + 30.0, gap_mm=0.3)
        assert prim.catch(w).settled
        results[angle] = prim.tilt(w, "left", angle_deg=angle)
    assert results[20.0].at_stop and abs(results[20.0].rotated_deg) < 1.0
    assert abs(results[75.0].rotated_deg) > 5.0


def test_stable_push_holds_below_the_figure_4_7_speed_and_slides_above() -> None:
    """A +60 deg push of the triangle's 0 deg state keeps it at the stop for a belt well
    below the analytic largest speed and loses the stop well above it."""
    vmax = max_stable_belt_speed_mm_s(TRIANGLE, 0.0, 60.0, STATION.geometry,
                                      tilt_deg=STATION.tilt_deg, supports=STATION.supports)
    assert 2.0 < vmax < 40.0
    held = {}
    for v in (0.4 * vmax, 4.0 * vmax):
        st = STATION.with_(belt_speed_mm_s=v, tilt_deg=30.0)
        w = TwinPlant(st, None, world=TwinWorld(TRIANGLE, st))
        w.feed(TRIANGLE, theta_deg=0.0, x_mm=STATION.half_length_mm - 45.0, gap_mm=0.3)
        assert prim.catch(w).settled
        t = prim.tilt(w, "right")
        assert t.at_stop
        held[v] = prim.stable_push(w, 60.0)
    lo, hi = sorted(held)
    assert not held[lo].left_stop and held[lo].max_slip_deg < 1.0
    assert held[hi].left_stop


def _station_file(tmp_path: Path) -> Path:
    p = tmp_path / "station.toml"
    p.write_text(
        "[sensor]\npitch_mm = 2.0\nfirst_beam_mm = 1.0\nbeams = 48\nnoise_mm = 0.4\n\n"
        '[planner]\nalgorithm = "andor"\ngoal = "edge"\n\n'
        "[belt]\nspeed_mm_s = 20.0\nwidth_mm = 300.0\n\n"
        "[fence]\nlength_mm = 250.0\npivot_mm = [0.0, 0.0]\ndrop_speed_dps = 150.0\n\n"
        "[twin]\ntilt_deg = 40.0\n"
    )
    return p


def _part_file(tmp_path: Path) -> Path:
    p = tmp_path / "triangle.toml"
    p.write_text('[part]\nname = "triangle"\nvertices = [[0, 0], [50, 0], [0, 30]]\n'
                 "goal_edge = [0, 1]\n")
    return p


def _one_action_plan(action_deg: float, goal_edge: list[int], goal_theta_deg: float) -> dict:  # type: ignore[type-arg]
    goal = {"goal": {"part": "triangle", "edge": goal_edge, "theta_deg": goal_theta_deg}}
    return {
        "format": "celld.plan/1", "part": "triangle", "mode": "sensorless",
        "algorithm": "hand", "worst_case_actions": 1, "expected_actions": 1.0,
        "planning_ms": 0.0,
        "root": {"branches": [{"reading": None, "then": {
            "action_deg": action_deg, "next": {"branches": [{"reading": None, "then": goal}]},
        }}]},
    }


def test_a_deliberately_wrong_plan_fails_in_the_twin(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """From the triangle's 0 deg state, +75 deg lands on edge (2, 0) at 90 deg
    (push function). A plan claiming edge (0, 1) fails in the twin (exit 3, a Rerun
    file of the failure); the same action with the true goal succeeds (exit 0)."""
    station, part = _station_file(tmp_path), _part_file(tmp_path)
    assert float(mechanics.catch(TRIANGLE, 75.0)) == pytest.approx(90.0)
    # Seed 3 draws a start in the 0 deg state's resting range (checked below).
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps(_one_action_plan(75.0, [0, 1], 0.0)))
    right = tmp_path / "right.json"
    right.write_text(json.dumps(_one_action_plan(75.0, [2, 0], 90.0)))
    rrd = tmp_path / "fail.rrd"
    rc = celld_main(["twin", str(part), "--station", str(station), "--trials", "1",
                     "--seed", "3", "--plan", str(wrong), "--rrd", str(rrd), "--json"])
    cap = capsys.readouterr()
    assert cap.out, cap.err
    doc = json.loads(cap.out)
    start = doc["results"][0]["theta0_deg"]
    assert float(mechanics.catch(TRIANGLE, start)) == pytest.approx(0.0)
    assert rc == 3 and doc["succeeded"] == 0
    assert doc["failures"] == {"wrong-goal": 1}
    assert rrd.stat().st_size > 1000
    rc = celld_main(["twin", str(part), "--station", str(station), "--trials", "1",
                     "--seed", "3", "--plan", str(right), "--no-rrd"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "overall" in out and "1/1" in out


def test_rolling_pivot_circle_moves_the_fence_as_section_4_1_says() -> None:
    """After a CCW (CW) turn by 180 degrees the fence has moved 2r up the belt and
    pi r to the right (left) (§4.1); the fixed pivot does not move."""
    r = 30.0
    w = TwinWorld(TRIANGLE, STATION.with_(pivot_radius_mm=r))
    assert w.fence_origin_mm(180.0) == pytest.approx((math.pi * r, 2 * r))
    assert w.fence_origin_mm(-180.0) == pytest.approx((-math.pi * r, 2 * r))
    assert TwinWorld(TRIANGLE, STATION).fence_origin_mm(120.0) == (0.0, 0.0)


def test_actions_near_their_range_ends_are_flagged() -> None:
    """An action closer than the guard band to an end of its action range is flagged."""
    from drivers.twin.experiments.trials import flag_plan_actions
    from planning.orienting.planner import plan_orienting
    from planning.orienting.sensor import Curtain

    plan = plan_orienting(TRIANGLE, Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48,
                                            noise_mm=0.4), goal="edge")
    flags = flag_plan_actions(plan, 10.0)
    assert flags
    for f in flags:
        lo, hi = f.range_deg
        assert lo < f.action_deg < hi
        assert f.flagged == (min(f.action_deg - lo, hi - f.action_deg) < 10.0)
    assert not any(f.flagged for f in flag_plan_actions(plan, 0.0))
    assert all(f.flagged for f in flag_plan_actions(plan, 180.0))
