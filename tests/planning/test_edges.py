"""The stable-edge frames both transfer planners push on (planning.mechanics.edges)."""

from __future__ import annotations

import math

import numpy as np

from planning.mechanics.edges import stable_edge_frames, turn_deg
from planning.part import make_part


def test_rectangle_frames_put_the_offset_centre_of_mass_where_a_drawing_does() -> None:
    """A 40 x 20 rectangle with its centre of mass at (17, 8): every edge is stable, and
    each frame has the foot and height of the centre of mass, the pivot angles and the
    right exterior angles read off the drawing."""
    part = make_part("r", [[0, 0], [40, 0], [40, 20], [0, 20]], com=[17, 8])
    frames = stable_edge_frames(part)
    # (s, h) measured from each edge's first vertex, counter-clockwise
    want = {(0, 1): (17.0, 8.0, 40.0), (1, 2): (8.0, 23.0, 20.0),
            (2, 3): (23.0, 12.0, 40.0), (3, 0): (12.0, 17.0, 20.0)}
    assert {f.edge for f in frames} == set(want)
    for f in frames:
        s, h, length = want[f.edge]
        assert math.isclose(f.com_along_mm, s, abs_tol=1e-9)
        assert math.isclose(f.com_height_mm, h, abs_tol=1e-9)
        assert math.isclose(f.length_mm, length, abs_tol=1e-9)
        assert math.isclose(f.beta_i_deg, math.degrees(math.atan(s / h)), abs_tol=1e-9)
        assert math.isclose(f.beta_j_deg, math.degrees(math.atan((length - s) / h)),
                            abs_tol=1e-9)
        assert math.isclose(f.exterior_i_deg, 90.0, abs_tol=1e-9)
        assert math.isclose(f.exterior_j_deg, 90.0, abs_tol=1e-9)
        # the inward normal points from the edge towards the centre of mass
        assert float((part.com - f.start_mm) @ f.inward_normal) > 0.0
        assert math.isclose(float(np.hypot(*f.tangent)), 1.0, abs_tol=1e-12)


def test_obtuse_triangle_has_no_frame_for_the_edge_its_centre_of_mass_overhangs() -> None:
    """A triangle obtuse at (50, 0): its centre of mass projects outside the short edge
    (1, 2), which gets no frame; the long edge's exterior angles are the triangle's."""
    part = make_part("t", [[0, 0], [50, 0], [60, 10]])
    frames = {f.edge: f for f in stable_edge_frames(part)}
    assert set(frames) == {(0, 1), (2, 0)}
    bottom = frames[(0, 1)]
    assert math.isclose(bottom.exterior_i_deg, 180.0 - math.degrees(math.atan(10 / 60)),
                        abs_tol=1e-9)
    assert math.isclose(bottom.exterior_j_deg, 45.0, abs_tol=1e-9)
    assert math.isclose(turn_deg(np.array([1.0, 0.0]), np.array([0.0, 1.0])), 90.0)
    assert math.isclose(turn_deg(np.array([0.0, 1.0]), np.array([1.0, 0.0])), -90.0)
