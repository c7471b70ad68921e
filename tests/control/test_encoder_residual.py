"""The end-effector EKF's two encoder models (``EstimatorParams.encoder_residual``,
``controller.estimation.ekf_encoder_prediction``) on a marker moving in a straight line,
seen by noise-free frames every 30 ms, with R_ClB hat 20 deg off the truth: the driven state
carries the rotated encoder velocity for ever, the residual one converges to the truth."""

import numpy as np
import pytest

from stereo_vs.control import estimator_step as es

from .test_steps import H, pixels_of, rig, rotation_z

V_B = np.array([0.3, 0.1, 0.0])  # [m/s]; B = Cl in this test (R_ClB true = I)
P0 = np.array([-0.1, 0.0, 1.4])


def _run(encoder_residual: bool, R_hat, seconds=0.9):
    r = rig()
    p = es.EstimatorParams(r, "end_effector", q_jerk=50.0, pixel_std_px=0.5,
                           use_encoders=True, encoder_residual=encoder_residual)
    state = es.initial_state(p)
    errors = []
    for k in range(int(round(seconds / H))):
        now = k * H
        frame = 0.030 * (k // 30)
        es.step(p, state, pixels_of(r, P0 + V_B * frame, frame),
                es.checked_encoders(P0 + V_B * now, V_B, R_hat.reshape(9)), now)
        errors.append((np.linalg.norm(state["p_Cl"] - (P0 + V_B * now)),
                       np.linalg.norm(state["v_Cl"] - V_B)))
    return np.array(errors)


def test_with_the_true_rotation_both_models_follow_the_marker():
    for residual in (False, True):
        errors = _run(residual, np.eye(3))
        assert errors[-300:, 0].max() < 1e-3 and errors[-300:, 1].max() < 1e-3


@pytest.mark.parametrize("residual, velocity_error_bound", [(False, None), (True, 0.01)])
def test_a_rotated_prior_leaves_the_driven_velocity_rotated_and_the_residual_one_true(
        residual, velocity_error_bound):
    R_hat = rotation_z(20.0)
    errors = _run(residual, R_hat)
    rotated = np.linalg.norm(R_hat @ V_B - V_B)  # 0.11 m/s
    if velocity_error_bound is None:  # driven: v = R_hat v_B, whatever the frames say
        np.testing.assert_allclose(errors[-300:, 1], rotated, rtol=1e-6)
    else:
        assert errors[-300:, 1].max() < velocity_error_bound < rotated / 10
        assert errors[-300:, 0].max() < 2e-3  # [m]: no drift between the frames either


def test_a_residual_filter_initialised_from_a_delayed_pair_starts_where_the_marker_is_now():
    """With latency the pair is 25 ms old at (re)initialisation: the residual filter adds the
    encoders' motion since the capture (the driven one predicts with the encoder velocity),
    else the next frame's innovation reads that motion as a residual velocity (in closed loop
    on tx90_circle with the prior kept: 349 mm after a rig move, 4.7 mm with it)."""
    r = rig()
    latency = 0.025
    for residual in (False, True):
        p = es.EstimatorParams(r, "end_effector", q_jerk=50.0, pixel_std_px=0.5,
                               use_encoders=True, encoder_residual=residual)
        state = es.initial_state(p)
        now = 0.5
        capture = now - latency
        es.step(p, state, pixels_of(r, P0 + V_B * capture, capture),
                es.checked_encoders(P0 + V_B * now, V_B, np.eye(3).reshape(9)), now)
        np.testing.assert_allclose(state["p_Cl"], P0 + V_B * now, atol=1e-6)
        np.testing.assert_allclose(state["v_Cl"], V_B, atol=1e-9)
