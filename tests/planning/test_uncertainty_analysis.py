"""§6.7 backchaining, the largest tolerance with a plan (§6.11), and the designer's report."""

from __future__ import annotations

import numpy as np
import pytest
from test_uncertainty_support import CURTAIN, ISO, TRI63, sample

from planning.errors import NoPlanExists
from planning.orienting.planner import plan_on_model
from planning.orienting.simulate import simulate
from planning.orienting.uncertainty import build_toleranced_model, plan_orienting_uncertain
from planning.orienting.uncertainty.analysis import largest_vertex_mm, tolerance_report
from planning.orienting.uncertainty.backchain import backchain_condition


def test_backchain_plan_orients_every_sampled_instance() -> None:
    """Where §6.7's condition holds the backchained plan ends on the goal edge for all."""
    plan = plan_orienting_uncertain(
        TRI63, CURTAIN, tolerances=[(1.0, 1.0)], algorithm="backchain", goal="edge"
    )
    assert plan.algorithm == "backchain" and plan.mode == "sensorless"
    bfs = plan_orienting_uncertain(
        TRI63, CURTAIN, tolerances=[(1.0, 1.0)], sensorless=True, goal="edge"
    )
    assert bfs.worst_case_actions <= plan.worst_case_actions
    rng = np.random.default_rng(21)
    for inst in sample(TRI63, 1.0, 1.0, 25, seed=21):
        for theta0 in np.arange(0.0, 360.0, 5.0) + 0.37:
            traj = simulate(
                plan,
                inst.part,
                CURTAIN,
                theta0_deg=float(theta0),
                action_error_deg=rng.uniform(-1, 1, 8).tolist(),
            )
            assert traj.final_edge == TRI63.goal_edge, traj


def test_backchain_condition_reports_why_it_fails() -> None:
    """For the isosceles triangle only breadth-first search finds the sensorless plan."""
    tmod = build_toleranced_model(ISO, CURTAIN, vertex_mm=0.1, com_mm=0.1)
    res = backchain_condition(tmod, goal="edge")
    assert not res.holds and "fits into the guaranteed range" in res.reason
    with pytest.raises(NoPlanExists, match="backchaining condition"):
        plan_orienting_uncertain(ISO, CURTAIN, tolerances=[(0.1, 0.1)], algorithm="backchain")
    plan_on_model(tmod.model, sensorless=True, algorithm="bfs", goal="edge")


def test_largest_vertex_mm_brackets_plan_existence() -> None:
    """A plan exists at the returned tolerance (and works on instances), none just above."""
    lim = largest_vertex_mm(ISO, CURTAIN, com_mm=0.1, goal="edge", tol_mm=0.01)
    assert lim.failed_mm is not None and 0 < lim.failed_mm - lim.radius_mm <= 0.01
    with pytest.raises(NoPlanExists):
        tm = build_toleranced_model(ISO, CURTAIN, vertex_mm=lim.failed_mm, com_mm=0.1)
        plan_on_model(tm.model, goal="edge")
    tm = build_toleranced_model(ISO, CURTAIN, vertex_mm=lim.radius_mm, com_mm=0.1)
    plan = plan_on_model(tm.model, goal="edge")
    for inst in sample(ISO, lim.radius_mm, 0.1, 25, seed=22):
        for theta0 in np.arange(0.0, 360.0, 10.0) + 0.41:
            traj = simulate(plan, inst.part, CURTAIN, theta0_deg=float(theta0))
            assert traj.final_edge == ISO.goal_edge, traj


def test_sharpened_ranges_admit_larger_tolerances() -> None:
    """Issue item 7: the joint bounds of §6.6 plan the triangle at a larger vertex_mm."""
    plain = largest_vertex_mm(ISO, CURTAIN, com_mm=0.1, goal="edge", sharpen=False, tol_mm=0.01)
    sharp = largest_vertex_mm(ISO, CURTAIN, com_mm=0.1, goal="edge", sharpen=True, tol_mm=0.01)
    assert sharp.radius_mm > plain.radius_mm + 0.1


def test_largest_vertex_mm_within_the_fence_limit() -> None:
    """With a fence that pushes at most 120 deg the triangle takes less tolerance (its
    larger classes need a longer push), and the plan at the limit stays inside 120 deg
    and orients sampled instances."""
    free = largest_vertex_mm(ISO, CURTAIN, com_mm=0.1, goal="edge", tol_mm=0.01)
    lim = largest_vertex_mm(ISO, CURTAIN, com_mm=0.1, goal="edge", tol_mm=0.01,
                            max_action_deg=120.0)
    assert 0 < lim.radius_mm < free.radius_mm - 0.1
    tm = build_toleranced_model(ISO, CURTAIN, vertex_mm=free.radius_mm, com_mm=0.1)
    with pytest.raises(NoPlanExists):
        plan_on_model(tm.model, goal="edge", max_action_deg=120.0)
    tm = build_toleranced_model(ISO, CURTAIN, vertex_mm=lim.radius_mm, com_mm=0.1)
    plan = plan_on_model(tm.model, goal="edge", max_action_deg=120.0)
    for inst in sample(ISO, lim.radius_mm, 0.1, 20, seed=24):
        for theta0 in np.arange(0.0, 360.0, 10.0) + 0.43:
            traj = simulate(plan, inst.part, CURTAIN, theta0_deg=float(theta0))
            assert traj.final_edge == ISO.goal_edge, traj
            assert all(abs(s.action_deg) < 120.0 for s in traj.steps
                       if s.action_deg is not None)


def test_tolerance_report_lists_every_edge_and_the_limit() -> None:
    """The report names each edge's class and reading range, and the tolerance limit."""
    text = tolerance_report(ISO, CURTAIN, vertex_mm=0.4, com_mm=0.4, check_instances=10).render()
    for edge in ISO.hull_edges:
        assert str(edge) in text
    assert "always stable" in text and "largest vertex_mm with a plan" in text
    assert "720/720 on the goal edge" in text


def test_largest_com_mm_at_exact_vertices() -> None:
    """§6.11: with exact vertices, the largest com radius; its plan orients instances."""
    from planning.orienting.uncertainty.analysis import largest_com_mm

    lim = largest_com_mm(TRI63, CURTAIN, vertex_mm=0.0, goal="edge", tol_mm=0.05)
    assert lim.which == "com_mm" and lim.radius_mm > 1.0
    r = lim.radius_mm
    tm = build_toleranced_model(TRI63, CURTAIN, vertex_mm=0.0, com_mm=r)
    plan = plan_on_model(tm.model, goal="edge")
    for inst in sample(TRI63, 0.0, r, 20, seed=23):
        for theta0 in np.arange(0.0, 360.0, 10.0) + 0.41:
            traj = simulate(plan, inst.part, CURTAIN, theta0_deg=float(theta0))
            assert traj.final_edge == TRI63.goal_edge, traj
    if lim.failed_mm is not None:
        with pytest.raises(NoPlanExists):
            plan_on_model(
                build_toleranced_model(TRI63, CURTAIN, vertex_mm=0.0, com_mm=lim.failed_mm).model,
                goal="edge",
            )


def test_verify_on_instances_tells_a_class_plan_from_a_nominal_one() -> None:
    """The instance check passes the class plan and catches the nominal plan's failures."""
    from test_uncertainty_support import FIG621

    from planning.orienting.planner import plan_orienting
    from planning.orienting.uncertainty.verify import verify_on_instances

    tmod = build_toleranced_model(FIG621, CURTAIN, vertex_mm=1.0, com_mm=1.0)
    good = verify_on_instances(
        plan_on_model(tmod.model, goal="edge"), tmod.tolerance, CURTAIN, instances=30
    )
    assert good.ok and good.runs == 30 * 72
    bad = verify_on_instances(
        plan_orienting(FIG621, CURTAIN, goal="edge"), tmod.tolerance, CURTAIN, instances=30
    )
    assert bad.failures > 0 and bad.first_failure


@pytest.mark.parametrize("algorithm", ["andor", "bfs", "backchain"])
def test_fence_limit_bounds_every_action(algorithm: str) -> None:
    """With ``max_action_deg`` every action of the plan stays inside the fence's limits,
    and the plan still orients sampled instances."""
    from planning.orienting.plan import Act, Node

    limit = 100.0  # binds: the unconstrained AND/OR plan turns by -126 and +121 deg
    plan = plan_orienting_uncertain(
        TRI63,
        CURTAIN,
        tolerances=[(1.0, 1.0)],
        algorithm=algorithm,
        goal="edge",
        max_action_deg=limit,
    )
    stack: list[Node] = [plan.root]
    actions = []
    while stack:
        for branch in stack.pop().branches:
            if isinstance(branch.then, Act):
                actions.append(branch.then.action_deg)
                stack.append(branch.then.next)
    assert actions and all(abs(a) < limit for a in actions)
    for inst in sample(TRI63, 1.0, 1.0, 10, seed=24):
        for theta0 in np.arange(0.0, 360.0, 15.0) + 0.3:
            traj = simulate(plan, inst.part, CURTAIN, theta0_deg=float(theta0))
            assert traj.final_edge == TRI63.goal_edge, traj


@pytest.mark.parametrize("side", ["lo", "hi"])
def test_a_toleranced_reading_at_a_beam_boundary_holds_both_readings(side: str) -> None:
    """Issue 13 #10's neighbour in the toleranced build: a beam within numerical
    tolerance of a state's extreme diameter (1e-7 mm beyond it) counts both ways, so the
    state's reading range holds both readings (the nominal build widens the same way)."""
    from planning.orienting.sensor import Curtain
    from planning.orienting.uncertainty.build import build_toleranced_model

    coarse = build_toleranced_model(ISO, CURTAIN, vertex_mm=0.1, com_mm=0.1)
    st = coarse.states[0]
    d = st.diameter_range_mm[0 if side == "lo" else 1]
    beam = d - 1e-7 if side == "lo" else d + 1e-7
    pitch = 0.2
    fine = Curtain(pitch_mm=pitch, first_beam_mm=beam - 40 * pitch, beams=300, noise_mm=0.0)
    tm = build_toleranced_model(ISO, fine, vertex_mm=0.1, com_mm=0.1)
    got = next(s for s in tm.states if s.hull_index == st.hull_index)
    assert got.diameter_range_mm == pytest.approx(st.diameter_range_mm)
    lo, hi = got.reading
    # beam 40 just below the least height, or just above the greatest: 40 or 41 beams
    # blocked at that extreme, and the range holds both
    assert lo <= 40 and hi >= 41, got.reading


def test_model_limits_are_the_edge_of_what_the_tolerance_model_accepts() -> None:
    """The vertex and the centre-of-mass limits of the §6.1 model: the model accepts
    the class at each limit and refuses it a little beyond (2 bisection tolerances)."""
    from planning.errors import ToleranceModelInvalid
    from planning.orienting.uncertainty.analysis import largest_com_mm, model_limit_vertex_mm
    from planning.orienting.uncertainty.tolerance import make_tolerance_model

    v = model_limit_vertex_mm(TRI63, com_mm=0.1)
    c = largest_com_mm(TRI63, CURTAIN, vertex_mm=0.05, goal="edge", tol_mm=0.05).model_limit_mm
    assert v > 0.1 and c > 0.1
    make_tolerance_model(TRI63, vertex_mm=v, com_mm=0.1)
    make_tolerance_model(TRI63, vertex_mm=0.05, com_mm=c)
    with pytest.raises(ToleranceModelInvalid):
        make_tolerance_model(TRI63, vertex_mm=v + 2e-3, com_mm=0.1)
    with pytest.raises(ToleranceModelInvalid):
        make_tolerance_model(TRI63, vertex_mm=0.05, com_mm=c + 2e-3)
