"""Virtual composite camera (eqs. 2-13) against finite differences and the design rules."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stereo_vs.vision.virtual_camera import (
    J_alpha,
    J_img,
    J_s,
    J_v,
    J_v_dot,
    UnsafeVirtualCameraError,
    VirtualCamera,
    check_design,
    propose_virtual_camera,
    reorient,
    require_safe_design,
    singular_plane,
    virtual_depths,
    virtual_project,
    visual_acceleration,
    visual_jacobian_rate,
)

R_VCl = Rotation.from_euler("xyz", [0.3, -0.2, 0.5]).as_matrix()
CAMERA = VirtualCamera(lam=2.0, o11=0.1, o21=-0.2, o22=1.2, fb=400.0, cx=320.0, cy=240.0,
                       R_VCl=R_VCl)
BOX_MIN = np.array([-0.5, -0.5, 0.8])
BOX_MAX = np.array([0.5, 0.4, 1.6])
STEP = 1e-6  # [m] central-difference step; truncation error ~ STEP^2 * |d^3 X_s| << rtol 1e-6


def grid_points(n=4):
    axes = [np.linspace(BOX_MIN[k], BOX_MAX[k], n) for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def normalised(camera, X_V):
    """X_s without the pixel scale and offset: the map whose Jacobian is J_v (eq. 9)."""
    return (virtual_project(camera, X_V) - [camera.cx, camera.cx, camera.cy]) / camera.fb


def central_difference(f, x, step=STEP):
    columns = [(f(x + step * e) - f(x - step * e)) / (2.0 * step) for e in np.eye(len(x))]
    return np.column_stack(columns)


def test_projection_formula_on_a_hand_point():
    camera = VirtualCamera(lam=2.0, o11=0.0, o21=0.0, o22=1.0, fb=100.0, cx=300.0, cy=200.0)
    # d1 = 2 - 0.5 = 1.5, d2 = 1 + 2 = 3
    X_s = virtual_project(camera, [1.0, 0.5, 1.6])
    np.testing.assert_allclose(X_s, [300 + 100 / 1.5, 300 + 50 / 3, 200 + 60 / 3], rtol=1e-14)
    np.testing.assert_allclose(virtual_depths(camera, [1.0, 0.5, 1.6]), [1.5, 3.0])
    np.testing.assert_allclose(reorient(R_VCl, [[1.0, 2.0, 3.0]]), [R_VCl @ [1.0, 2.0, 3.0]])


def test_J_v_matches_finite_differences_over_a_grid():
    for X_V in grid_points():
        reference = central_difference(lambda p: normalised(CAMERA, p), X_V)
        np.testing.assert_allclose(J_v(CAMERA, X_V), reference, rtol=1e-6, atol=1e-9)


def test_J_img_and_J_s_match_finite_differences_through_the_whole_chain():
    rng = np.random.default_rng(5)
    R_ClB = Rotation.random(random_state=rng).as_matrix()
    p_ClB = np.array([0.1, -0.2, 1.5])
    J_q = rng.normal(size=(3, 3))  # a linear "robot": p_B(q) = J_q q, so J(q) = J_q
    for X_V in grid_points(3):
        p_B = R_ClB.T @ (R_VCl.T @ X_V - p_ClB)

        def X_s_of_p_B(p, R_ClB=R_ClB):
            return virtual_project(CAMERA, R_VCl @ (R_ClB @ p + p_ClB))  # eq. 11

        reference = central_difference(X_s_of_p_B, p_B)
        np.testing.assert_allclose(J_img(CAMERA, X_V, R_ClB), reference, rtol=1e-6, atol=1e-6)
        q0 = np.linalg.solve(J_q, p_B)
        reference = central_difference(lambda q, R_ClB=R_ClB: X_s_of_p_B(J_q @ q), q0)
        np.testing.assert_allclose(J_s(CAMERA, X_V, R_ClB, J_q), reference, rtol=1e-6, atol=1e-6)


def test_J_v_dot_matches_finite_differences_along_a_trajectory():
    rng = np.random.default_rng(6)
    for X_V in grid_points(3):
        Xdot_V = rng.normal(0.0, 0.5, 3)
        reference = (J_v(CAMERA, X_V + STEP * Xdot_V) - J_v(CAMERA, X_V - STEP * Xdot_V)) / (
            2.0 * STEP
        )
        np.testing.assert_allclose(J_v_dot(CAMERA, X_V, Xdot_V), reference, rtol=1e-6, atol=1e-9)


def test_visual_acceleration_and_jacobian_rate_match_finite_differences_in_time():
    rng = np.random.default_rng(8)
    R_ClB = Rotation.random(random_state=rng).as_matrix()
    h = 1e-6  # [s]
    for X0 in grid_points(3):
        V, A = rng.normal(0.0, 0.5, 3), rng.normal(0.0, 2.0, 3)
        J0, Jd = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))

        def X_V(t, X0=X0, V=V, A=A):
            return X0 + V * t + 0.5 * A * t * t

        def Xdot_s(t, V=V, A=A):  # eq. 9 along the trajectory
            return J_alpha(CAMERA, X_V(t)) @ (V + A * t)

        def J_s_of_t(t, J0=J0, Jd=Jd, R_ClB=R_ClB):
            return J_s(CAMERA, X_V(t), R_ClB, J0 + Jd * t)

        reference = (Xdot_s(h) - Xdot_s(-h)) / (2.0 * h)
        np.testing.assert_allclose(
            visual_acceleration(CAMERA, X0, V, A), reference, rtol=1e-6, atol=1e-6
        )
        reference = (J_s_of_t(h) - J_s_of_t(-h)) / (2.0 * h)
        np.testing.assert_allclose(
            visual_jacobian_rate(CAMERA, X0, V, R_ClB, J0, Jd), reference, rtol=1e-6, atol=1e-6
        )


def test_det_J_v_vanishes_exactly_on_the_singular_plane():
    camera = VirtualCamera(lam=1.0, o11=0.3, o21=0.3, o22=0.0, fb=500.0, cx=320.0, cy=240.0)
    rng = np.random.default_rng(7)
    a, b = camera.lam - camera.o21, -(camera.lam + camera.o11)
    c = camera.lam**2 + camera.o11 * camera.o21
    for y in rng.uniform(0.4, 0.9, 10):  # the stretch of the plane in front of both cameras
        x = -(b * y + c) / a  # on the plane a x + b y + c = 0 ...
        point = np.array([x, y, rng.uniform(-1.0, 1.0)])
        assert np.all(virtual_depths(camera, point) > 0.0)  # ... and in front of both cameras
        assert abs(singular_plane(camera, point)) < 1e-12
        J = J_v(camera, point)
        assert abs(np.linalg.det(J)) < 1e-12 * np.max(np.abs(J)) ** 3
        assert np.linalg.matrix_rank(J, tol=1e-9) == 2
        off = point + [0.05, 0.0, 0.0]
        expected = singular_plane(camera, off) / (virtual_depths(camera, off)[0] ** 2
                                                   * virtual_depths(camera, off)[1] ** 3)
        assert np.linalg.det(J_v(camera, off)) == pytest.approx(expected, rel=1e-10)
        assert abs(expected) > 1e-3


def test_points_behind_a_virtual_camera_raise():
    with pytest.raises(ValueError, match="in front of both"):
        virtual_project(CAMERA, [0.0, CAMERA.lam, 0.0])
    with pytest.raises(ValueError, match="in front of both"):
        J_v(CAMERA, [[0.0, 0.0, 0.0], [-CAMERA.lam - 0.1, 0.0, 0.0]])
    with pytest.raises(ValueError, match="finite"):
        J_v(CAMERA, [np.nan, 0.0, 0.0])


def test_camera_validation():
    with pytest.raises(ValueError):
        VirtualCamera(lam=0.0, o11=0, o21=0, o22=0, fb=1.0, cx=0, cy=0)
    with pytest.raises(ValueError, match="proper rotation"):
        VirtualCamera(lam=1.0, o11=0, o21=0, o22=0, fb=1.0, cx=0, cy=0, R_VCl=-np.eye(3))


def test_check_design_on_a_safe_box_reports_margins():
    report = require_safe_design(CAMERA, BOX_MIN, BOX_MAX)
    assert report.safe and report.reason == "safe"
    assert report.min_depth_1_m == pytest.approx(CAMERA.lam - BOX_MAX[1])
    assert report.min_depth_2_m == pytest.approx(BOX_MIN[0] + CAMERA.lam)
    dets = np.abs(np.linalg.det(J_v(CAMERA, grid_points(9))))
    assert report.min_abs_det_J_v == pytest.approx(dets.min(), rel=1e-12) and dets.min() > 0.0
    X_s = virtual_project(CAMERA, grid_points(9))
    np.testing.assert_allclose(report.X_s_min, X_s.min(axis=0))
    np.testing.assert_allclose(report.X_s_max, X_s.max(axis=0))


def test_check_design_flags_a_box_crossing_the_singular_plane():
    # o11 = o21 = 0, lam = 1: the plane is y = x + 1, which cuts |x|, |y| < lam at (-0.5, 0.5),
    # although the paper's rule of thumb (|x_V|, |y_V| < lam) holds for the whole box.
    camera = VirtualCamera(lam=1.0, o11=0.0, o21=0.0, o22=0.0, fb=500.0, cx=320.0, cy=240.0)
    box_min, box_max = [-0.8, 0.2, -0.1], [-0.2, 0.8, 0.1]
    report = check_design(camera, box_min, box_max)
    assert report.singular_plane_meets_box and not report.zero_depth_meets_box
    assert not report.safe and "singular plane" in report.reason
    assert report.min_abs_det_J_v < 0.05 * abs(np.linalg.det(J_v(camera, [0.0, 0.0, 0.0])))
    with pytest.raises(UnsafeVirtualCameraError, match="singular plane"):
        require_safe_design(camera, box_min, box_max)


def test_check_design_flags_zero_depth_planes_and_thin_margins():
    camera = VirtualCamera(lam=1.0, o11=5.0, o21=5.0, o22=0.0, fb=500.0, cx=320.0, cy=240.0)
    report = check_design(camera, [-0.5, 0.5, 0.0], [0.5, 1.2, 0.2])  # crosses y_V = lam
    assert report.zero_depth_meets_box and not report.safe and "zero-depth" in report.reason
    with pytest.raises(UnsafeVirtualCameraError, match="zero-depth"):
        require_safe_design(camera, [-1.2, -0.5, 0.0], [0.5, 0.5, 0.2])  # crosses x_V = -lam
    thin = check_design(camera, [-0.5, -0.5, 0.0], [0.5, 0.98, 0.2])
    assert not thin.zero_depth_meets_box and not thin.safe and "depth margins" in thin.reason


@pytest.mark.parametrize(
    "box_min, box_max",
    [
        ([-0.5, -0.5, 0.8], [0.5, 0.5, 1.6]),  # centred: the rule of thumb lam > max|x| fails
        ([0.2, -0.9, 1.0], [0.9, -0.1, 2.0]),
        ([-1.5, 0.3, -0.2], [-0.4, 1.1, 0.3]),
        ([-0.05, -0.05, 1.0], [0.05, 0.05, 1.0]),  # flat in z
        ([0.0, 0.0, 0.5], [0.0, 0.0, 1.5]),  # a segment along z_V through the origin
    ],
)
def test_propose_virtual_camera_is_safe_and_fills_the_image(box_min, box_max):
    camera = propose_virtual_camera(box_min, box_max, image_size_px=(640, 480))
    report = require_safe_design(camera, box_min, box_max, samples_per_axis=11)
    assert camera.lam >= 1.5 * np.max(np.abs(np.r_[box_min[:2], box_max[:2]]))
    assert (camera.cx, camera.cy) == (320.0, 240.0)
    # every X_s component lies in the image; the tightest one spans most of it
    assert np.all(report.X_s_min >= -1e-9) and np.all(report.X_s_max <= [640, 640, 480])
    spans = (report.X_s_max - report.X_s_min) / [640, 640, 480]
    assert spans.max() > 0.9


def test_propose_rejects_bad_boxes():
    with pytest.raises(ValueError):
        propose_virtual_camera([0.0, 0.0, 1.0], [0.0, 0.0, 1.0])  # a single point
    with pytest.raises(ValueError):
        propose_virtual_camera([1.0, 0.0, 0.0], [0.0, 1.0, 1.0])  # min > max
    with pytest.raises(ValueError):
        propose_virtual_camera([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], margin=1.0)
