"""The pose LP and MIP (§2.3.2, §2.5): OSQP, HiGHS, milp and the two-push algorithm agree."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_part_support import star_polygons

from planning.part import Part
from planning.transfer.pose.lp import (
    PushLP,
    is_feasible,
    solve_distance_lp,
    solve_time_mip,
    solve_two_push,
    time_objective,
)
from planning.transfer.pose.planner import PoseParameters, pose_candidates, pose_program

K_D = 0.025
K_P = 3.0  # the thesis set-up time per push (s)


def parts() -> st.SearchStrategy[Part]:
    """Random star-shaped polygons, 3-6 vertices, mm."""
    return star_polygons(vertices=(3, 6), radius_mm=(8.0, 50.0))


poses = st.tuples(st.floats(-300, 300), st.floats(-300, 300), st.floats(0.0, 360.0))


def _programs(part: Part, start: tuple[float, ...], goal: tuple[float, ...]) -> list[PushLP]:
    params = PoseParameters()
    out = []
    for stage in (0, 1):
        for cand in pose_candidates(part, start[2] % 360, goal[2] % 360, params, stage=stage):
            lp = pose_program(part, start, goal, cand, params)
            if len(lp.lower_mm) <= 90:  # keep the test fast; big programs are benchmarked
                out.append(lp)
    return out


def _residual(lp: PushLP, x: np.ndarray) -> float:
    return float(np.hypot(*(x @ lp.directions - lp.target_mm)))


@settings(max_examples=20, deadline=None)
@given(part=parts(), start=poses, goal=poses)
def test_osqp_highs_and_two_push_agree_on_the_distance_lp(
    part: Part, start: tuple[float, ...], goal: tuple[float, ...]
) -> None:
    """Same feasibility, same optimum (1e-6 relative), equality met to 1e-6 mm, bounds held."""
    for lp in _programs(part, start, goal):
        o = solve_distance_lp(lp, solver="osqp")
        h = solve_distance_lp(lp, solver="highs")
        e = solve_two_push(lp)
        assert (o is None) == (h is None) == (e is None) == (not is_feasible(lp))
        if h is None:
            continue
        assert o is not None and e is not None
        for s in (o, h, e):
            assert s.objective == pytest.approx(h.objective, rel=1e-6, abs=1e-6)
            assert _residual(lp, s.x_mm) < 1e-6
            assert np.all(s.x_mm >= lp.lower_mm - 1e-9)


@settings(max_examples=30, deadline=None)
@given(part=parts(), start=poses, goal=poses)
def test_time_mip_never_worse_than_the_lp_and_matches_two_push(
    part: Part, start: tuple[float, ...], goal: tuple[float, ...]
) -> None:
    """On its own objective the MIP beats (or ties) the LP's plan and equals the exact algorithm."""
    for lp in _programs(part, start, goal)[:6]:
        h = solve_distance_lp(lp, solver="highs")
        if h is None:
            assert solve_time_mip(lp, k_d=K_D, k_p=K_P) is None
            continue
        m = solve_time_mip(lp, k_d=K_D, k_p=K_P)
        e = solve_two_push(lp, k_d=K_D, k_p=K_P)
        assert m is not None and e is not None
        assert m.objective <= time_objective(lp, h.x_mm, k_d=K_D, k_p=K_P) + 1e-6
        assert m.objective == pytest.approx(e.objective, rel=1e-6, abs=1e-6)
        assert _residual(lp, m.x_mm) < 1e-6
        # §2.5: an optimal plan needs at most two translation pushes.
        assert np.count_nonzero(lp.translation & (e.x_mm > 1e-9)) <= 2


def test_infeasible_program_is_reported_by_every_solver() -> None:
    """A target outside the cone of the directions is infeasible for all solvers."""
    lp = PushLP(
        directions=np.array([[1.0, 0.0], [0.0, 1.0]]),
        lower_mm=np.zeros(2),
        translation=np.array([True, True]),
        target_mm=np.array([-5.0, 3.0]),
    )
    assert not is_feasible(lp)
    assert solve_distance_lp(lp, solver="osqp") is None
    assert solve_distance_lp(lp, solver="highs") is None
    assert solve_two_push(lp) is None
    assert solve_time_mip(lp, k_d=K_D, k_p=K_P) is None


def test_small_lp_by_hand() -> None:
    """Reaching (3, 4) with +x, +y and a forced 1 mm push along +x costs 7 mm."""
    lp = PushLP(
        directions=np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]]),
        lower_mm=np.array([0.0, 0.0, 1.0]),
        translation=np.array([True, True, False]),
        target_mm=np.array([3.0, 4.0]),
    )
    for solver in ("osqp", "highs"):
        s = solve_distance_lp(lp, solver=solver)
        assert s is not None and s.objective == pytest.approx(7.0)
    # On time the forced push should take all of x: one translation push (+y) saved.
    m = solve_time_mip(lp, k_d=K_D, k_p=K_P)
    assert m is not None
    assert m.x_mm == pytest.approx([0.0, 4.0, 3.0])


@settings(max_examples=30, deadline=None)
@given(part=parts(), start=poses, goal=poses, k_p=st.sampled_from([0.0, 3.75, 40.0]))
def test_linear_two_push_algorithm_equals_enumerating_all_pairs(
    part: Part, start: tuple[float, ...], goal: tuple[float, ...], k_p: float
) -> None:
    """The O(k) closest-on-each-side rule finds the same optimum as all O(k^2) pairs."""
    from planning.transfer.pose.lp import _best_support, _best_support_bruteforce

    for lp in _programs(part, start, goal):
        fast = _best_support(lp, k_d=K_D, k_p=k_p)
        slow = _best_support_bruteforce(lp, k_d=K_D, k_p=k_p)
        assert (fast is None) == (slow is None)
        if fast is not None and slow is not None:
            assert time_objective(lp, fast, k_d=K_D, k_p=k_p) == pytest.approx(
                time_objective(lp, slow, k_d=K_D, k_p=k_p), rel=1e-9, abs=1e-9)
