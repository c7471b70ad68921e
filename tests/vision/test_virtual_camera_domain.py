"""``in_domain``: the points eqs. 8-13 accept, against the projection's own refusal."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stereo_vs.vision import virtual_camera as vc
from stereo_vs.vision.projection import MAX_COORDINATE_M

CAMERA = vc.VirtualCamera(lam=1.8, o11=0.1, o21=-0.2, o22=0.05, fb=900.0, cx=600.0, cy=500.0,
                          R_VCl=np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
coordinate = st.one_of(st.floats(-5.0, 5.0), st.sampled_from([np.nan, np.inf, -np.inf, 2e6]))


@settings(max_examples=300, deadline=None)
@given(st.tuples(coordinate, coordinate, coordinate))
def test_in_domain_is_exactly_where_the_projection_does_not_raise(p_Cl):
    p_Cl = np.array(p_Cl)
    inside = vc.in_domain(CAMERA, p_Cl)
    try:
        X_s = vc.virtual_project(CAMERA, vc.reorient(CAMERA.R_VCl, p_Cl))  # eqs. 2, 8
    except ValueError:
        assert not inside
    else:
        assert np.all(np.isfinite(X_s))
        depths = vc.virtual_depths(CAMERA, vc.reorient(CAMERA.R_VCl, p_Cl))
        assert inside == bool(np.all(depths > 1e-6))


@pytest.mark.parametrize("p_V, inside", [
    ((0.0, 0.0, 1.0), True),
    ((0.0, 1.8, 1.0), False),  # on virtual camera 1's plane: depth 0
    ((0.0, 2.5, 1.0), False),  # behind camera 1
    ((-1.9, 0.0, 1.0), False),  # behind camera 2
    ((0.0, 0.0, MAX_COORDINATE_M * 2), False),
])
def test_in_domain_on_the_planes_of_the_virtual_cameras(p_V, inside):
    p_Cl = CAMERA.R_VCl.T @ np.array(p_V)
    assert vc.in_domain(CAMERA, p_Cl) is inside
