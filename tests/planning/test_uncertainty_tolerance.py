"""The §6.1 model's refusals, symmetric classes (§6.6) and the App. C com locus."""

from __future__ import annotations

import numpy as np
import pytest
from test_uncertainty_support import CURTAIN, ISO, TRI63

from planning.errors import InvalidParameters, SymmetricClass, ToleranceModelInvalid
from planning.orienting.uncertainty import build_toleranced_model, make_tolerance_model
from planning.orienting.uncertainty.tolerance import (
    estimate_com_locus,
    polygon_centroids,
    sample_instances,
)
from planning.part import make_part


def test_intersecting_vertex_discs_are_refused() -> None:
    """Two vertices closer than 2 vertex_mm: refused, naming both vertices."""
    part = make_part("p", [[0, 0], [20, 0], [20.9, 8], [10, 15]])
    with pytest.raises(ToleranceModelInvalid, match=r"vertices \d and \d intersect"):
        make_tolerance_model(part, vertex_mm=4.5, com_mm=0.1)


def test_vertex_disc_meeting_the_com_disc_is_refused() -> None:
    """A centre-of-mass disc reaching a vertex disc: refused."""
    with pytest.raises(ToleranceModelInvalid, match="intersects the centre-of-mass disc"):
        make_tolerance_model(ISO, vertex_mm=0.1, com_mm=7.5)


def test_instances_that_can_turn_nonconvex_are_refused() -> None:
    """Fig. 6.2 (a): a vertex 0.4 mm off its neighbours' line with vertex_mm 0.25."""
    part = make_part("flat", [[0, 0], [10, -0.4], [20, 0], [10, 10]])
    make_tolerance_model(part, vertex_mm=0.19, com_mm=0.1)  # 0.38 < 0.4: still convex
    with pytest.raises(ToleranceModelInvalid, match="turn nonconvex at vertex 1"):
        make_tolerance_model(part, vertex_mm=0.25, com_mm=0.1)


def test_nonconvex_instance_really_exists_when_refused() -> None:
    """Not over-cautious: moving three vertices by 0.25 mm makes vertex 1 concave."""
    v = np.array([[0, 0], [10, -0.4], [20, 0], [10, 10]], dtype=float)
    v[0, 1] -= 0.25
    v[2, 1] -= 0.25
    v[1, 1] += 0.25
    d1, d2 = v[1] - v[0], v[2] - v[1]
    assert d1[0] * d2[1] - d1[1] * d2[0] < 0  # a right turn in a counter-clockwise outline


def test_nonconvex_outline_is_modelled_on_its_hull() -> None:
    """An L-shaped outline is accepted: the discs apply to its hull vertices."""
    ell = make_part("L", [[0, 0], [20, 0], [20, 5], [5, 5], [5, 20], [0, 20]])
    tm = make_tolerance_model(ell, vertex_mm=0.1, com_mm=0.1)
    assert len(tm.hull_points) == 5


def test_inner_vertex_that_could_reach_the_hull_is_refused() -> None:
    """A notch 0.5 mm deep could turn into a hull vertex at vertex_mm 0.3."""
    part = make_part("notch", [[0, 0], [20, 0], [20, 10], [10, 9.5], [0, 10]])
    make_tolerance_model(part, vertex_mm=0.2, com_mm=0.1)
    with pytest.raises(ToleranceModelInvalid, match="could become a hull vertex"):
        make_tolerance_model(part, vertex_mm=0.3, com_mm=0.1)


def test_outline_that_could_cross_itself_is_refused() -> None:
    """A 0.6 mm slot closes up at vertex_mm 0.35: the outline could cross itself."""
    slot = [[0, 0], [20, 0], [20, 10], [10.3, 9], [10.3, 2], [9.7, 2], [9.7, 9], [0, 10]]
    part = make_part("slot", slot)
    make_tolerance_model(part, vertex_mm=0.25, com_mm=0.1)
    with pytest.raises(ToleranceModelInvalid, match="cross itself"):
        make_tolerance_model(part, vertex_mm=0.35, com_mm=0.1)


def test_com_leaving_an_instance_is_refused() -> None:
    """A flat part whose centre-of-mass disc can cross an instance edge."""
    part = make_part("thin", [[0, 0], [30, 0], [15, 4]])
    with pytest.raises(ToleranceModelInvalid, match="can leave the instance"):
        make_tolerance_model(part, vertex_mm=0.5, com_mm=0.9)


def test_com_mm_is_required_for_a_given_centre_of_mass() -> None:
    """A part file's com means non-uniform density: App. C does not apply."""
    part = make_part("c", [[0, 0], [20, 0], [10, 15]], com=[10, 4])
    with pytest.raises(ToleranceModelInvalid, match="com_mm is required"):
        make_tolerance_model(part, vertex_mm=0.2)


def test_negative_radius_is_a_parameter_error() -> None:
    """vertex_mm < 0 is a bad argument, not a model violation."""
    with pytest.raises(InvalidParameters, match="vertex_mm"):
        make_tolerance_model(ISO, vertex_mm=-0.1, com_mm=0.1)


def test_symmetric_nominal_shape_is_refused() -> None:
    """A square's class holds the square itself: refused with that reason."""
    square = make_part("sq", [[0, 0], [10, 0], [10, 10], [0, 10]])
    with pytest.raises(SymmetricClass, match="nominal shape is symmetric"):
        build_toleranced_model(square, CURTAIN, vertex_mm=0.1, com_mm=0.1)


def test_class_containing_a_symmetric_instance_is_refused() -> None:
    """§6.6: a rectangle with its com 0.3 mm off-centre holds a centred parallelogram."""
    rect = make_part("r", [[0, 0], [12, 0], [12, 10], [0, 10]], com=[6.3, 5.0])
    with pytest.raises(SymmetricClass, match="2-fold rotational symmetry"):
        build_toleranced_model(rect, CURTAIN, vertex_mm=0.2, com_mm=0.2)
    # 0.5 mm off centre is out of reach of 0.2 + 0.2 mm: no symmetric instance
    rect2 = make_part("r", [[0, 0], [12, 0], [12, 10], [0, 10]], com=[6.5, 5.0])
    build_toleranced_model(rect2, CURTAIN, vertex_mm=0.2, com_mm=0.2)


def test_symmetric_witness_is_a_real_symmetric_instance() -> None:
    """The witness com plus vertices moved by at most vertex_mm give a 180-degree symmetric part."""
    from planning.orienting.uncertainty.symmetry import symmetric_instance

    rect = make_part("r", [[0, 0], [12, 0], [12, 10], [0, 10]], com=[6.3, 5.0])
    w = symmetric_instance(make_tolerance_model(rect, vertex_mm=0.2, com_mm=0.2))
    assert w is not None and w.order == 2
    p = np.array(w.com_mm)
    assert np.linalg.norm(p - rect.com) <= 0.2 + 1e-9
    v = rect.hull_points
    # the symmetric instance: shift every vertex so that opposite vertices mirror about p
    mid = 0.5 * (v[:2] + v[2:])
    moved = np.concatenate([v[:2] + (p - mid), v[2:] + (p - mid)])
    assert np.max(np.linalg.norm(moved - v, axis=1)) <= 0.2 + 1e-9
    assert np.allclose(moved[:2] + moved[2:], 2 * p)


def test_com_locus_of_a_triangle_is_the_vertex_disc() -> None:
    """A triangle's centroid is its vertex mean: the locus is a disc of radius vertex_mm."""
    est = estimate_com_locus(TRI63, 1.0, samples=20_000, safety_factor=1.0, rng=1)
    assert est.circle_radius_mm == pytest.approx(1.0, rel=2e-3)
    assert np.linalg.norm(est.circle_center_mm - TRI63.com) < 5e-3


def test_com_locus_of_a_rectangle_exceeds_the_vertex_disc() -> None:
    """Fig. C.2: for a polygon that is not a triangle the locus can be wider than vertex_mm."""
    rect = make_part("r", [[0, 0], [40, 0], [40, 10], [0, 10]])
    est = estimate_com_locus(rect, 1.0, samples=20_000, rng=1)
    assert est.circle_radius_mm > 1.0
    # the extremal points found by the nonlinear program beat the samples
    rng = np.random.default_rng(99)
    v, _ = sample_instances(rect, 1.0, 0.0, 50_000, rng=rng)
    cen = polygon_centroids(v)
    far = np.max(np.linalg.norm(cen - rect.com, axis=1))
    ext = np.max(np.linalg.norm(est.extremal_points_mm - rect.com, axis=1))
    assert ext >= far - 1e-9
    # and an independent sample lies inside the model's disc
    assert far <= est.com_mm


def test_estimated_com_mm_feeds_the_model() -> None:
    """Without com_mm a uniform part gets the App. C estimate, enlarged by the safety factor."""
    tm = make_tolerance_model(ISO, vertex_mm=0.2, samples=5_000, safety_factor=1.25)
    assert tm.com_estimate is not None
    assert tm.com_mm == pytest.approx(0.25, rel=0.02)


def test_centroid_gradient_matches_finite_differences() -> None:
    """The hand-derived gradient used by the App. C nonlinear program is right."""
    from planning.orienting.uncertainty.tolerance import _centroid_and_gradient

    v = np.array([[0, 0], [40, 0], [41, 10], [2, 11], [-3, 5.0]])
    u = np.array([0.6, 0.8])
    value, grad = _centroid_and_gradient(v, u)
    assert value == pytest.approx(float(u @ polygon_centroids(v[None])[0]))
    h = 1e-6
    for i in range(len(v)):
        for j in range(2):
            vp, vm = v.copy(), v.copy()
            vp[i, j] += h
            vm[i, j] -= h
            fd = (u @ polygon_centroids(vp[None])[0] - u @ polygon_centroids(vm[None])[0]) / (2 * h)
            assert grad[i, j] == pytest.approx(fd, abs=1e-6)
