"""bottom-up (§5.5.5) and andor (§5.5.1) are both optimal: they agree on existence and
worst case, and both plans run on the exact mechanics.

Regression: before commit dcc560b, bottom-up refused ("no plan") every part whose first
catch already determines the state on some branch (the rectangle, the square and the
isosceles right triangle with goal ``any``, the square with goal ``edge``): the beliefs
after the first catch that were already terminal were never expanded nor any expanded
subset's child, so the labelling gave them no value and the roots counted as unsolved.
"""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_simulate_plans import check_plan, polygons

from planning.errors import NoPlanExists
from planning.orienting.planner import plan_orienting
from planning.orienting.sensor import Curtain
from planning.part import Part, make_part

#: configs/station.toml's curtain, and the same curtain without noise.
STATION = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)
NOISE_FREE = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.0)

SHAPES = {
    "rectangle": [[0, 0], [40, 0], [40, 20], [0, 20]],
    "square": [[0, 0], [30, 0], [30, 30], [0, 30]],
    "isosceles-right": [[0, 0], [40, 0], [0, 40]],
    "right-50x30": [[0, 0], [50, 0], [0, 30]],
}


def _outcome(part: Part, curtain: Curtain, algorithm: str, goal: str,
             max_action_deg: float) -> int | None:
    try:
        plan = plan_orienting([part], curtain, algorithm=algorithm, goal=goal,
                              max_action_deg=max_action_deg)
    except NoPlanExists:
        return None
    check_plan(plan, [part], curtain, step_deg=1.0)
    return plan.worst_case_actions


@pytest.mark.parametrize("name", sorted(SHAPES))
@pytest.mark.parametrize("edge", [0, 1])
@pytest.mark.parametrize("curtain", [STATION, NOISE_FREE], ids=["station", "noise-free"])
@pytest.mark.parametrize("goal", ["any", "edge"])
@pytest.mark.parametrize("max_action_deg", [180.0, 150.0])
def test_bottom_up_matches_andor_on_thesis_parts(
    name: str, edge: int, curtain: Curtain, goal: str, max_action_deg: float
) -> None:
    """Thesis-like parts, both goals, both curtains, both fence limits: same existence,
    same worst case, and each plan reaches its goal from every orientation."""
    v = SHAPES[name]
    part = make_part(name, v, goal_edge=[edge, (edge + 1) % len(v)])
    a = _outcome(part, curtain, "andor", goal, max_action_deg)
    b = _outcome(part, curtain, "bottom-up", goal, max_action_deg)
    assert a is not None, f"{name}: andor finds no plan"
    assert b == a


@settings(max_examples=20, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(polygons(convex=False), st.sampled_from([STATION, NOISE_FREE]),
       st.sampled_from(["any", "edge"]))
def test_bottom_up_matches_andor_on_random_polygons(
    part: Part, curtain: Curtain, goal: str
) -> None:
    """Random small polygons: bottom-up finds a plan exactly when andor does, with the
    same worst case, and both plans work on the exact mechanics."""
    if goal == "edge":
        part = make_part(part.name, part.vertices, goal_edge=_a_stable_edge(part))
    a = _outcome(part, curtain, "andor", goal, 180.0)
    b = _outcome(part, curtain, "bottom-up", goal, 180.0)
    assert b == a


def _a_stable_edge(part: Part) -> tuple[int, int]:
    from planning.orienting.build import build_model

    return build_model([part], NOISE_FREE).states[0].edge
