"""The affine fit of the orientation window (stereo_vs.vision.affine_fit) against independent
references: np.linalg.lstsq on [p_B 1], scipy-free polar decomposition by SVD, and the rig-move
test of the orientation step judged with the affine residual."""

import numpy as np
import pytest

from stereo_vs.vision import affine_fit, kabsch
from stereo_vs.vision import orientation_step as os_


def _rotation(axis, angle_rad):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1 - np.cos(angle_rad)) * K @ K


R_TRUE = _rotation([1.0, -2.0, 0.5], 0.7)
T_TRUE = np.array([0.3, -0.2, 1.4])


def _cloud(n=40, seed=0):
    return np.random.default_rng(seed).uniform(-0.3, 0.3, (n, 3)) + [0.0, -0.8, 0.5]


def test_recovers_a_general_affine_map_like_lstsq():
    p_B = _cloud()
    D = np.array([[1.3, 0.05, -0.1], [0.0, 0.8, 0.02], [0.1, 0.0, 1.1]])  # a distortion
    A_true = D @ R_TRUE
    p_Cl = p_B @ A_true.T + T_TRUE
    fit = affine_fit.fit_affine_ClB(p_B, p_Cl, ridge_m=0.0)
    reference, *_ = np.linalg.lstsq(np.hstack([p_B, np.ones((len(p_B), 1))]), p_Cl, rcond=None)
    assert fit.ok
    np.testing.assert_allclose(fit.A_ClB, reference[:3].T, atol=1e-9)
    np.testing.assert_allclose(fit.A_ClB, A_true, atol=1e-9)
    np.testing.assert_allclose(fit.p_ClB, T_TRUE, atol=1e-9)
    assert fit.residual_rms_m < 1e-9


def test_a_rotation_gives_A_equal_to_R_and_its_rotation_part():
    p_B = _cloud()
    p_Cl = p_B @ R_TRUE.T + T_TRUE
    fit = affine_fit.fit_affine_ClB(p_B, p_Cl)
    np.testing.assert_allclose(fit.A_ClB, R_TRUE, atol=1e-9)
    np.testing.assert_allclose(fit.R_ClB, R_TRUE, atol=1e-9)


def test_rotation_part_is_the_polar_factor():
    P = np.array([[1.2, 0.1, 0.0], [0.1, 0.9, 0.05], [0.0, 0.05, 1.4]])  # symmetric positive
    R = affine_fit.rotation_part(R_TRUE @ P)
    np.testing.assert_allclose(R, R_TRUE, atol=1e-9)
    np.testing.assert_allclose(R.T @ (R_TRUE @ P), P, atol=1e-9)


def test_a_uniform_scale_keeps_the_rotation_exact_where_kabsch_does_too():
    p_B = _cloud()
    p_Cl = 0.78 * (p_B @ R_TRUE.T) + T_TRUE  # a common focal error on the toed-in rig
    fit = affine_fit.fit_affine_ClB(p_B, p_Cl, ridge_m=0.0)
    rigid = kabsch.kabsch_R_ClB(p_B, p_Cl)
    np.testing.assert_allclose(fit.A_ClB, 0.78 * R_TRUE, atol=1e-9)
    assert fit.residual_rms_m < 1e-9 < rigid.residual_rms_m  # the rotation cannot absorb it


def test_a_planar_path_keeps_the_rotation_off_its_plane():
    theta = np.linspace(0.0, 2.0 * np.pi, 60, endpoint=False)
    p_B = np.c_[0.2 * np.cos(theta), -0.8 + 0.2 * np.sin(theta), np.full_like(theta, 0.5)]
    A_true = np.diag([1.0, 1.0, 1.3]) @ R_TRUE  # a depth stretch
    p_Cl = p_B @ A_true.T + T_TRUE
    fit = affine_fit.fit_affine_ClB(p_B, p_Cl)
    rigid = kabsch.kabsch_R_ClB(p_B, p_Cl)
    in_plane = np.array([[1.0, 0, 0], [0, 1.0, 0]]).T
    np.testing.assert_allclose(fit.A_ClB @ in_plane, A_true @ in_plane, atol=0.01)
    np.testing.assert_allclose(fit.A_ClB @ [0, 0, 1.0], rigid.R_ClB @ [0, 0, 1.0], atol=1e-9)
    assert fit.residual_rms_m < 0.01 * rigid.residual_rms_m


@pytest.mark.parametrize("p_B, reason", [
    (np.zeros((2, 3)), "at least 3"),
    (np.c_[np.linspace(0, 1, 10), np.zeros(10), np.zeros(10)], "do not span a plane"),
])
def test_refused_where_kabsch_is(p_B, reason):
    fit = affine_fit.fit_affine_ClB(p_B, p_B + 1.0)
    assert not fit.ok and reason in fit.reason
    np.testing.assert_array_equal(fit.A_ClB, np.eye(3))


def test_a_mirrored_or_degenerate_map_is_refused():
    p_B = _cloud()
    mirrored = p_B * [1.0, 1.0, -1.0]
    fit = affine_fit.fit_affine_ClB(p_B, mirrored, ridge_m=0.0)
    assert not fit.ok and "not a camera's map" in fit.reason
    with pytest.raises(ValueError, match="not a camera's map"):
        affine_fit.require_camera_map(np.diag([1.0, 1.0, 1e-4]))
    with pytest.raises(ValueError, match="finite"):
        affine_fit.require_camera_map(np.full((3, 3), np.nan))


def _run_window(params, p_B, p_Cl):
    state = os_.initial_state(params)
    for k, (a, b) in enumerate(zip(p_B, p_Cl, strict=True)):
        os_.step(params, state, a, b, (1.0, 0.0, 0.03 * (k + 1)))
    return state


def _circle(n, radius=0.2):
    theta = np.linspace(0.0, 2.0 * np.pi * n / 60, n, endpoint=False)
    return np.c_[radius * np.cos(theta), -0.8 + radius * np.sin(theta),
                 0.5 + 0.03 * np.sin(3 * theta)]


@pytest.mark.parametrize("fit, restarts", [("rotation", True), ("affine", False)])
def test_a_calibration_error_restarts_only_the_rotation_window(fit, restarts):
    """A 30 % scale (focal error) is a rig move to the rigid fit's absolute test, not to the
    affine fit's."""
    params = os_.OrientationParams(window_size=60, residual_jump_m=0.03, prior_R_ClB=R_TRUE,
                                   jump_test="absolute", fit=fit, min_spread_m=0.01)
    p_B = np.vstack([_circle(120)])
    p_Cl = 1.3 * (p_B @ R_TRUE.T) + T_TRUE
    state = _run_window(params, p_B, p_Cl)
    assert (state["orientation_status"][os_.STATUS_RESTARTS] > 0) == restarts
    if fit == "affine":
        np.testing.assert_allclose(state["R_ClB"].reshape(3, 3), R_TRUE, atol=1e-6)
        # in the plane, to the ridge's pull towards R: (0.01 m / 0.14 m)^2 ~ 0.5 % of 0.3
        np.testing.assert_allclose(state["A_ClB"].reshape(3, 3) @ [1.0, 0, 0],
                                   1.3 * R_TRUE @ [1.0, 0, 0], atol=0.005)


def test_the_affine_window_still_detects_a_rig_move():
    params = os_.OrientationParams(window_size=60, residual_jump_m=0.03, prior_R_ClB=R_TRUE,
                                   fit="affine", min_spread_m=0.01)
    p_B = _circle(120)
    moved = _rotation([0.0, 0.0, 1.0], np.radians(10.0)) @ R_TRUE
    p_Cl = np.vstack([1.3 * (p_B[:80] @ R_TRUE.T) + T_TRUE,
                      1.3 * (p_B[80:] @ moved.T) + T_TRUE + [0.05, 0.0, 0.0]])
    state = _run_window(params, p_B, p_Cl)
    assert state["orientation_status"][os_.STATUS_RESTARTS] == 1
    np.testing.assert_allclose(state["R_ClB"].reshape(3, 3), moved, atol=1e-3)


def test_the_rotation_fit_keeps_A_equal_to_R():
    params = os_.OrientationParams(prior_R_ClB=R_TRUE, min_spread_m=0.01)
    p_B = _circle(40)
    state = _run_window(params, p_B, 1.1 * (p_B @ R_TRUE.T))
    np.testing.assert_array_equal(state["A_ClB"], state["R_ClB"])


def test_unknown_fit_is_refused():
    with pytest.raises(ValueError, match="fit must be one of"):
        os_.OrientationParams(fit="similarity")
