"""Eject modes (``[station] eject``): the plan's key, the mismatch refusal, the release's
clearance of the pivot and the slides each mode waits for."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from celld.config import load_station
from planning.mechanics.station import StationGeometry
from planning.mechanics.workspace import RELEASE_CLEARANCE_MM, Workspace
from planning.orienting.execution import NotExecutable, prepare_plan, walk_plan
from planning.orienting.plan import Act, Goal, InvalidPlan, Plan
from planning.orienting.planner import plan_orienting
from planning.part import make_part

ROOT = Path(__file__).resolve().parents[2]
STATION = load_station(ROOT / "configs" / "station.toml")
GEO = StationGeometry(STATION.belt, STATION.fence)


def _slide_s(length_mm: float, tilt_deg: float) -> float:
    """The slide along the tilted fence, by hand: the belt's component along the fence
    less Coulomb friction on its normal component."""
    tau = math.radians(abs(tilt_deg))
    v, mu = STATION.belt.speed_mm_s, STATION.fence.friction
    return length_mm / (v * math.sin(tau) - mu * v * math.cos(tau))


def _plan(name: str, eject: str) -> tuple[Plan, object]:
    part = STATION.part_file(name).part
    plan = plan_orienting([part], STATION.sensor, goal="edge", station=GEO,
                          eject=eject)  # type: ignore[arg-type]
    return plan, part


def test_plan_json_carries_release_only() -> None:
    """A release plan says so in its JSON and reads back; a stop plan's JSON has no
    ``eject`` key (the document of before the key, readable by old readers) and a plan
    without it reads as stop; an unknown mode names the key."""
    plan, _ = _plan("triangle", "release")
    doc = plan.to_dict()
    assert doc["eject"] == "release"
    assert Plan.from_dict(doc).eject == "release"
    stop, _ = _plan("triangle", "stop")
    assert "eject" not in stop.to_dict() and Plan.from_dict(stop.to_dict()).eject == "stop"
    with pytest.raises(InvalidPlan, match=r"\$\.eject: expected one of \['stop', 'release'\]"):
        Plan.from_dict({**doc, "eject": "drop"})


@pytest.mark.parametrize(("made", "station"), [("stop", "release"), ("release", "stop")])
def test_a_plan_for_one_mode_is_refused_in_the_other(made: str, station: str) -> None:
    """prepare_plan refuses a plan made for the other eject mode, naming both."""
    plan, part = _plan("triangle", made)
    with pytest.raises(NotExecutable, match=f"made for eject = '{made}'.*ejects with "
                                            f"'{station}'"):
        prepare_plan(plan, [part], STATION.sensor, GEO, eject=station)  # type: ignore[arg-type]


def test_release_shortfall_by_hand() -> None:
    """A 20 mm square (its hull 10 mm each side of its centre along the fence) must lie
    RELEASE_CLEARANCE_MM beyond the pivot on its stop's side."""
    sq = make_part("sq", [[0, 0], [20, 0], [20, 20], [0, 20]])
    ws = Workspace(GEO)
    c = RELEASE_CLEARANCE_MM
    assert ws.release_shortfall_mm(sq, 0.0, c + 10.0) == pytest.approx(0.0)
    assert ws.release_shortfall_mm(sq, 0.0, c + 10.0 - 7.0) == pytest.approx(7.0)
    assert ws.release_shortfall_mm(sq, 0.0, 0.0) == pytest.approx(c + 10.0)
    assert ws.release_shortfall_mm(sq, 0.0, -(c + 10.0), "left") == pytest.approx(0.0)
    assert ws.release_shortfall_mm(sq, 0.0, 25.0, "left") == pytest.approx(c + 35.0)
    # From anywhere on the 250 mm fence pivoted in its middle: from the far stop.
    assert ws.release_slide_mm("right") == pytest.approx(125.0 + c)


@pytest.mark.parametrize("name", ["triangle", "bracket", "tab", "trapezoid"])
def test_release_slides_only_until_clear_of_the_pivot(name: str) -> None:
    """Stop waits for the slide over the whole fence and swings to -90 (+90 to
    reject) from the tilt; a release's eject tilts the same way and swings the same
    way, but waits only for the slide that clears the pivot from anywhere (a goal at
    the root), and less where the plan knows where the part was re-caught, and its
    fence comes back to 0 before it swings. A reject is the same in both modes (the
    whole slide, then the swing from the tilt): it assumes nothing of the part, which
    may be none of the library's."""
    stop_plan, part = _plan(name, "stop")
    stop = prepare_plan(stop_plan, [part], STATION.sensor, GEO)
    plan, _ = _plan(name, "release")
    rel = prepare_plan(plan, [part], STATION.sensor, GEO, eject="release")
    assert rel.eject == "release" and stop.eject == "stop"
    anywhere = 0.5 * STATION.fence.length_mm + RELEASE_CLEARANCE_MM
    r0, r1 = stop.reject, rel.reject
    assert r0.exit_deg == r1.exit_deg == 90.0 and r1.tilt_deg == r0.tilt_deg > 0
    assert r0.slide_s == pytest.approx(_slide_s(STATION.fence.length_mm, r0.tilt_deg))
    assert r1.slide_s == r0.slide_s and r1.clear_s is None and r0.clear_s is None
    walked = walk_plan(plan, rel.model)
    assert r0.return_dps is None and r1.return_dps is None  # a reject swings from the tilt
    for g in walked.goals:
        m = rel.eject_motion(g.branch)
        assert m.exit_deg == -90.0 and m.tilt_deg <= 0.0
        # After a tilt the fence comes back to 0 at push speed before it swings.
        assert m.return_dps == (STATION.fence.push_speed_dps if m.tilt_deg else None)
        if g.parent is None:  # the place along the fence is unknown: from anywhere
            assert m.slide_s == pytest.approx(_slide_s(anywhere, m.tilt_deg))
        elif m.tilt_deg == 0.0:  # already clear of the pivot: the fence swings at once
            assert m.slide_s == 0.0
        else:
            assert 0.0 < m.slide_s < _slide_s(anywhere, m.tilt_deg)
    for b in _goal_branches(stop_plan):
        m = stop.eject_motion(b)
        assert m.exit_deg == -90.0 and m.tilt_deg < 0 and m.return_dps is None
        assert m.slide_s == pytest.approx(_slide_s(STATION.fence.length_mm, m.tilt_deg))


def _goal_branches(plan: Plan) -> list:  # type: ignore[type-arg]
    out = []
    stack = [plan.root]
    while stack:
        node = stack.pop()
        for b in node.branches:
            if isinstance(b.then, Goal):
                out.append(b)
            else:
                assert isinstance(b.then, Act)
                stack.append(b.then.next)
    return out


def test_release_refuses_a_part_longer_than_the_arm_beyond_the_clearance() -> None:
    """A part longer along the fence than the right arm less the pivot's clearance can
    never be slid clear of the pivot: the release names the limit; shorter, it passes."""
    ws = Workspace(GEO)
    room = STATION.fence.right_mm - RELEASE_CLEARANCE_MM  # 95 mm on the packaged station
    long_bar = make_part("bar", [[0, 0], [room + 5.0, 0], [room + 5.0, 8], [0, 8]])
    got = ws.release_limit(long_bar, 0.0, "right", tilt_deg=10.0)
    assert got is not None and got.kind == "release_pivot" and got.primitive == "eject"
    assert f"{room + 5.0:.0f} mm long" in got.message and "eject = \"stop\"" in got.message
    short_bar = make_part("bar", [[0, 0], [room - 5.0, 0], [room - 5.0, 8], [0, 8]])
    assert ws.release_limit(short_bar, 0.0, "right", tilt_deg=10.0) is None
