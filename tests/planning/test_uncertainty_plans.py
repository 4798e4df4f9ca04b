"""Plans for toleranced classes, executed on sampled instances with their own mechanics.

Every plan runs through :func:`planning.orienting.simulate.simulate` on each sampled instance (a
real part with its own exact push-align mechanics) from a grid of initial orientations,
with curtain noise and +-1 degree action errors, and must end on its goal edge.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_uncertainty_support import (
    BRACKET,
    CURTAIN,
    FIG621,
    ISO,
    PENTA,
    QUAD,
    SKEW,
    TRI63,
    Instance,
    sample,
)

from planning.errors import NoPlanExists
from planning.orienting.plan import Plan, UnexpectedReading
from planning.orienting.planner import plan_on_model
from planning.orienting.simulate import simulate
from planning.orienting.uncertainty import build_toleranced_model, plan_orienting_uncertain
from planning.orienting.uncertainty.actions import deterministic_only
from planning.part import Part

_GRID_DEG = np.arange(0.0, 360.0, 7.5) + 0.123  # off the symmetric special angles


def _execute(
    plan: Plan,
    part: Part,
    rv: float,
    rc: float,
    *,
    count: int,
    seed: int,
    instances: list[Instance] | None = None,
) -> int:
    """Run the plan on ``count`` instances from every grid orientation; return the runs."""
    rng = np.random.default_rng(seed)
    runs = 0
    for inst in instances if instances is not None else sample(part, rv, rc, count, seed=seed):
        for theta0 in _GRID_DEG:
            act_err = rng.uniform(-1.0, 1.0, 16).tolist()
            d_err = rng.uniform(-CURTAIN.noise_mm, CURTAIN.noise_mm, 16).tolist()
            traj = simulate(
                plan,
                inst.part,
                CURTAIN,
                theta0_deg=float(theta0),
                action_error_deg=act_err,
                diameter_error_mm=d_err,
            )
            goal_edge = part.goal_edge
            if goal_edge is not None:
                assert traj.final_edge == goal_edge, (theta0, traj)
            assert traj.reached(), (theta0, traj)
            assert traj.actions <= plan.worst_case_actions
            runs += 1
    return runs


@pytest.mark.parametrize(
    ("part", "rv", "sensorless"),
    [
        (TRI63, 1.0, False),
        (TRI63, 2.0, False),
        (TRI63, 1.0, True),
        (TRI63, 2.0, True),
        (ISO, 0.1, False),
        (ISO, 0.4, False),
        (ISO, 0.1, True),
        (ISO, 0.4, True),
        (BRACKET, 0.3, False),
        (BRACKET, 0.3, True),
    ],
    ids=lambda x: x.name if isinstance(x, Part) else str(x),
)
def test_thesis_like_plans_orient_every_sampled_instance(
    part: Part, rv: float, sensorless: bool
) -> None:
    """Sensor-based and sensorless plans for the §6 triangles (and the nonconvex bracket)
    end on the goal edge."""
    plan = plan_orienting_uncertain(
        part, CURTAIN, tolerances=[(rv, rv)], sensorless=sensorless, goal="edge"
    )
    assert plan.mode == ("sensorless" if sensorless else "sensor")
    assert _execute(plan, part, rv, rv, count=20, seed=11) == 20 * len(_GRID_DEG)


def test_quadrilateral_needs_nondeterministic_actions() -> None:
    """At 0.5 mm the quadrilateral has a plan, and none with deterministic actions only."""
    tmod = build_toleranced_model(QUAD, CURTAIN, vertex_mm=0.5, com_mm=0.5)
    with pytest.raises(NoPlanExists):
        plan_on_model(deterministic_only(tmod.model), goal="any")
    plan = plan_on_model(tmod.model, goal="any")
    # the plan uses at least one action with several possible outcomes
    nondet = {
        (s, r.lo_deg)
        for s, rs in enumerate(tmod.model.action_ranges)
        for r in rs
        if len(r.outcome) > 1
    }
    assert nondet
    # executing it: every instance ends in the state the plan names
    assert _execute(plan, QUAD, 0.5, 0.5, count=20, seed=12) == 20 * len(_GRID_DEG)


def test_qualitative_shapes_get_a_guaranteed_plan() -> None:
    """The skew triangle (a sometimes-stable edge, like Fig. 6.21) is oriented on both shapes."""
    tmod = build_toleranced_model(SKEW, CURTAIN, vertex_mm=1.0, com_mm=1.0)
    assert len(tmod.shapes) == 2
    plan = plan_on_model(tmod.model, goal="edge")
    sometimes_edge = tmod.stability[tmod.sometimes_stable[0]].edge
    insts = sample(SKEW, 1.0, 1.0, 600, seed=13)
    with_edge = [i for i in insts if sometimes_edge in i.state_edges()][:20]
    without = [i for i in insts if sometimes_edge not in i.state_edges()][:20]
    assert with_edge and without  # both qualitative shapes are executed
    runs = _execute(plan, SKEW, 1.0, 1.0, count=0, seed=13, instances=with_edge + without)
    assert runs == len(with_edge + without) * len(_GRID_DEG)


def test_several_toleranced_parts_are_oriented_and_recognised() -> None:
    """§6.9: one plan orients instances of two toleranced parts and names which part it is."""
    plan = plan_orienting_uncertain(
        [ISO, PENTA], CURTAIN, tolerances=[(0.1, 0.1), (0.3, 0.2)], goal="edge"
    )
    rng = np.random.default_rng(14)
    for part, rv, rc in ((ISO, 0.1, 0.1), (PENTA, 0.3, 0.2)):
        for inst in sample(part, rv, rc, 8, seed=14):
            for theta0 in _GRID_DEG[::3]:
                # the instance stands in for its nominal part in the set
                shapes = [ISO, inst.part] if part is PENTA else [inst.part, PENTA]
                traj = simulate(
                    plan,
                    shapes,
                    CURTAIN,
                    part=part.name,
                    theta0_deg=float(theta0),
                    action_error_deg=rng.uniform(-1, 1, 16).tolist(),
                )
                assert traj.reached() and traj.final_edge == part.goal_edge, traj


def test_nominal_plan_fails_where_the_class_plan_holds() -> None:
    """Fig. 6.21/6.22: the nominal plan fails on instances that stabilise an extra edge;
    the plan over every qualitative shape orients them all."""
    from planning.orienting.planner import plan_orienting

    tmod = build_toleranced_model(FIG621, CURTAIN, vertex_mm=1.0, com_mm=1.0)
    (extra,) = [es for es in tmod.stability if es.edge == (2, 0)]
    assert not extra.nominal_stable
    assert extra.stability.name == "SOMETIMES" and len(tmod.shapes) == 2
    nominal = plan_orienting(FIG621, CURTAIN, goal="edge")
    robust = plan_on_model(tmod.model, goal="edge")
    insts = sample(FIG621, 1.0, 1.0, 200, seed=15)
    odd = [i for i in insts if (2, 0) in i.state_edges()][:15]
    assert odd
    failures = 0
    for inst in odd:
        for theta0 in _GRID_DEG:
            try:
                traj = simulate(nominal, inst.part, CURTAIN, theta0_deg=float(theta0))
            except UnexpectedReading:  # the station's fault path: a failed feed
                failures += 1
                continue
            failures += traj.final_edge != FIG621.goal_edge
    assert failures > 0
    runs = _execute(robust, FIG621, 1.0, 1.0, count=0, seed=15, instances=odd + insts[:15])
    assert runs == (len(odd) + 15) * len(_GRID_DEG)


@pytest.mark.parametrize("sensorless", [False, True], ids=["sensor", "sensorless"])
def test_shape_tracking_plans_where_composite_ranges_cannot(sensorless: bool) -> None:
    """At 0.8 mm the quadrilateral's composite model has no plan; keeping each instance's
    qualitative shape through the plan finds one, and it orients every sampled instance."""
    from planning.orienting.uncertainty.build import shape_tracked_model

    tmod = build_toleranced_model(QUAD, CURTAIN, vertex_mm=0.8, com_mm=0.8)
    assert len(tmod.shapes) > 1
    algo = "bfs" if sensorless else "andor"
    with pytest.raises(NoPlanExists):
        plan_on_model(tmod.model, sensorless=sensorless, algorithm=algo)
    tracked = shape_tracked_model(tmod)
    assert len(tracked.states) == sum(len(s.stable) for s in tmod.shapes)
    plan = plan_orienting_uncertain(QUAD, CURTAIN, tolerances=[(0.8, 0.8)], sensorless=sensorless)
    insts = sample(QUAD, 0.8, 0.8, 300, seed=16)
    by_shape: dict[frozenset[tuple[int, int]], list[Instance]] = {}
    for inst in insts:
        by_shape.setdefault(frozenset(inst.state_edges()), []).append(inst)
    assert len(by_shape) >= 2  # several qualitative shapes are executed
    chosen = [i for group in by_shape.values() for i in group[:8]]
    runs = _execute(plan, QUAD, 0.8, 0.8, count=0, seed=16, instances=chosen)
    assert runs == len(chosen) * len(_GRID_DEG)
