"""Cheaper forms used on the 1 kHz path give the same numbers as the general ones."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_vs.control import adaptive, ekf, modes
from stereo_vs.control import sliding_mode as sm
from stereo_vs.robot.friction import (
    CoulombFriction,
    coulomb_friction_torque,
    saturate_torque_command,
)


def test_a_diagonal_gain_as_a_vector_gives_the_same_product():
    rng = np.random.default_rng(5)
    for n in (3, 18):
        K = np.diag(rng.uniform(0.1, 50.0, n))
        vector = sm.diagonal_as_vector(K)
        assert vector.shape == (n,)
        for _ in range(10):
            x = rng.normal(scale=100.0, size=n)
            np.testing.assert_array_equal(sm.apply_gain(vector, x), sm.apply_gain(K, x))
    full = np.array([[1.0, 0.2, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]])
    np.testing.assert_array_equal(sm.diagonal_as_vector(full), full)  # not diagonal: kept
    np.testing.assert_array_equal(sm.diagonal_as_vector([1.0, 2.0]), [1.0, 2.0])
    assert sm.diagonal_as_vector(4.0).shape == ()


def test_saturation_equals_numpy_clip_including_nan_and_scalar_limits():
    rng = np.random.default_rng(9)
    limit = rng.uniform(1.0, 300.0, 6)
    for _ in range(20):
        tau = rng.normal(scale=300.0, size=6)
        tau[rng.integers(6)] = np.nan
        clipped, mask = adaptive.saturate(tau, limit)
        np.testing.assert_array_equal(clipped, np.clip(tau, -limit, limit))
        np.testing.assert_array_equal(mask, np.abs(tau) > limit)
        np.testing.assert_array_equal(adaptive.saturate(tau, 50.0)[0], np.clip(tau, -50.0, 50.0))
        applied = saturate_torque_command(tau, limit)
        np.testing.assert_array_equal(
            applied, np.clip(np.where(np.isfinite(tau), tau, 0.0), -limit, limit)
        )


def test_mode_from_value_reads_every_mode_and_refuses_the_rest():
    for mode in modes.Mode:
        assert modes.mode_from_value([float(mode)]) is mode
    for bad in ([0.5], [np.nan], [-1.0], [99.0], [np.inf]):
        assert modes.mode_from_value(bad) is modes.Mode.HOLD_FAULT


def test_saturation_of_a_finite_command_equals_clip():
    rng = np.random.default_rng(4)
    limit = rng.uniform(1.0, 300.0, 6)
    for _ in range(20):
        tau = rng.normal(scale=300.0, size=6)
        np.testing.assert_array_equal(saturate_torque_command(tau, limit),
                                      np.clip(tau, -limit, limit))


def test_coulomb_friction_checked_once_is_the_formula():
    fc_positive, fc_negative = np.array([9.0, 12.0, 4.0]), np.array([8.0, 14.0, 3.5])
    friction = CoulombFriction(fc_positive, fc_negative, 0.04)
    v = np.linspace(-1.0, 1.0, 201)[:, None] * np.ones(3)
    s = np.tanh(v / 0.04)
    np.testing.assert_array_equal(
        friction(v), s * (fc_negative + (fc_positive - fc_negative) * 0.5 * (1.0 + s)))
    np.testing.assert_array_equal(coulomb_friction_torque(v, fc_positive, fc_negative, 0.04),
                                  friction(v))
    with pytest.raises(ValueError, match=">= 0"):
        CoulombFriction([-1.0], [1.0])
    with pytest.raises(ValueError, match="v_smooth"):
        CoulombFriction([1.0], [1.0], 0.0)


def test_one_step_transition_and_noise_equal_the_batched_forms():
    model = ekf.EncoderModel()
    for dt in (0.0, 1e-3, 0.0137, 0.03, 0.25):
        batch = np.array([dt, 2.0 * dt])
        np.testing.assert_array_equal(ekf.transition(dt), ekf.transition(batch)[0])
        np.testing.assert_array_equal(ekf.process_noise(dt, 50.0),
                                      ekf.process_noise(batch, 50.0)[0])
        np.testing.assert_array_equal(model.process_noise(dt), model.process_noise(batch)[0])


def test_encoder_prediction_keeps_the_position_block_as_the_products_do():
    rng = np.random.default_rng(8)
    model = ekf.EncoderModel()
    for _ in range(20):
        A = rng.normal(size=(9, 9))
        P = A @ A.T
        x = rng.normal(size=9)
        dt = float(rng.uniform(0.0, 0.03))
        p, v, a = rng.normal(size=(3, 3))
        Phi = model.transition(dt)
        x_new, P_new = ekf.predict_with_encoders(x, P, dt, p, v, a, model)
        np.testing.assert_array_equal(P_new,
                                      ekf.symmetrise(Phi @ P @ Phi.T + model.process_noise(dt)))
        np.testing.assert_array_equal(x_new, np.concatenate([x[:3] + p, v, a]))
    P[0, 5] = np.nan  # a non-finite covariance still spreads as the products spread it
    assert np.isnan(ekf.predict_with_encoders(x, P, 1e-3, p, v, a, model)[1][0, 0])


def test_closed_form_condition_number_and_solve_match_the_svd_and_lu():
    rng = np.random.default_rng(12)
    for _ in range(300):
        U, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        V, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        singular = np.sort(10.0 ** rng.uniform(-6.0, 3.0, 3))[::-1]
        J = U @ np.diag(singular) @ V.T  # cond up to 1e9, any scale
        reference = np.linalg.cond(J)
        cond = sm.jacobian_condition_number(J)
        if reference < 1e6:  # the closed form's error grows like eps cond^2
            assert cond == pytest.approx(reference, rel=1e-15 * reference**2 + 1e-12)
        else:  # still reported far beyond any limit
            assert cond > 0.5 * reference
        b = rng.normal(size=3)
        if reference < 1e8:  # pivoted elimination: as accurate as LAPACK's LU
            x = sm.nominal_joint_velocity(J, b, cond_limit=None)
            np.testing.assert_allclose(x, np.linalg.solve(J, b),
                                       rtol=0, atol=1e-14 * reference * np.abs(x).max())
    assert sm.jacobian_condition_number(np.eye(3)) == pytest.approx(1.0, abs=1e-15)
    assert sm.jacobian_condition_number(np.zeros((3, 3))) == np.inf


def test_the_innovation_covariance_inverse_one_and_two_cameras_and_singular():
    rng = np.random.default_rng(13)
    A = rng.normal(size=(9, 9))
    P = A @ A.T
    for m in (2, 4):  # one camera (closed form), two cameras
        H = np.zeros((m, 9))
        H[:, :3] = rng.normal(size=(m, 3))
        S = ekf.symmetrise(H @ P @ H.T + np.eye(m))
        inverse = ekf._inverse_spd(S)
        np.testing.assert_allclose(inverse @ S, np.eye(m), atol=1e-12)
        # singular: NaN (the gate then refuses the measurement), not an exception
        assert np.all(np.isnan(ekf._inverse_spd(np.zeros((m, m)))))
