"""Plan execution motions: tilt direction and size, catch waits, refusals."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from celld.config import load_part, load_station
from celld.execution import MAX_TILT_DEG, NotExecutable, prepare_plan
from planning.plan import Act, Goal
from planning.planner import plan_orienting

ROOT = Path(__file__).resolve().parents[2]
STATION = load_station(ROOT / "celld" / "data" / "station.toml")


def steps(node):
    for b in node.branches:
        yield b.then
        if isinstance(b.then, Act):
            yield from steps(b.then.next)


@pytest.mark.parametrize("name", ["bracket", "triangle", "tab"])
def test_every_step_has_a_motion(name: str) -> None:
    """Each act tilts toward the stop its direction needs (§4.2.2) and waits for the
    re-catch; each goal ejects to the right (clockwise tilt)."""
    part = STATION.part_file(name).part
    plan = plan_orienting([part], STATION.sensor, goal="edge")
    ex = prepare_plan(plan, [part], STATION.sensor, STATION.fence, STATION.belt)
    n = 0
    for step in steps(plan.root):
        m = ex.motion(step)
        n += 1
        assert 0 < abs(m.tilt_deg) <= MAX_TILT_DEG
        assert m.slide_s == pytest.approx(
            STATION.fence.length_mm / (STATION.belt.speed_mm_s * abs(
                math.sin(math.radians(m.tilt_deg)))))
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
        prepare_plan(plan, [part], STATION.sensor, STATION.fence, STATION.belt)
    relaxed = replace(STATION.fence, max_action_deg=180.0)
    prepare_plan(plan, [part], STATION.sensor, relaxed, STATION.belt)


def test_friction_too_high_refused() -> None:
    """A fence whose friction angle exceeds every safe tilt cannot slide parts to a stop."""
    part = STATION.part_file("triangle").part
    plan = plan_orienting([part], STATION.sensor, goal="edge")
    sticky = replace(STATION.fence, friction=2.0)  # 63 deg friction angle
    with pytest.raises(NotExecutable, match="friction"):
        prepare_plan(plan, [part], STATION.sensor, sticky, STATION.belt)
