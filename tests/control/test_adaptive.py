"""Adaptive law (eqs. 26-27), hold torque, wrist PID and saturation against independent checks."""

import numpy as np
import pytest

from stereo_vs.control import adaptive

RNG_SEED = 7


def pendulum_regressor(q, qdot, qr_dot, qr_ddot, length=0.5, g=9.81):
    """1-link pendulum, angle from the horizontal: Theta = [m, J_rotor, b].

    m l^2 qr'' + m g l cos q + J qr'' + b qr' (no Coriolis for one link).
    """
    return np.array([[length**2 * qr_ddot[0] + g * length * np.cos(q[0]), qr_ddot[0], qr_dot[0]]])


def test_control_torque_eq26():
    rng = np.random.default_rng(RNG_SEED)
    Y_r, theta, S_q = rng.normal(size=(3, 5)), rng.normal(size=5), rng.normal(size=3)
    Kd = np.diag([10.0, 20.0, 5.0])
    expected = -Kd @ S_q + sum(Y_r[:, k] * theta[k] for k in range(5))
    np.testing.assert_allclose(adaptive.control_torque(Y_r, theta, S_q, Kd), expected, rtol=1e-12)
    np.testing.assert_allclose(
        adaptive.control_torque(Y_r, theta, S_q, [10.0, 20.0, 5.0]), expected, rtol=1e-12
    )


def test_adaptation_cancels_the_cross_term_of_the_lyapunov_derivative_eq32():
    """S_q^T Y_r dTheta + dTheta^T Gamma^-1 Theta_hat' = 0 for any dTheta (eqs. 30-32)."""
    rng = np.random.default_rng(RNG_SEED + 1)
    for _ in range(10):
        m = 6
        A = rng.normal(size=(m, m))
        Gamma = A @ A.T + m * np.eye(m)  # symmetric positive definite
        Y_r, S_q, dTheta = rng.normal(size=(3, m)), rng.normal(size=3), rng.normal(size=m)
        theta_dot = adaptive.adaptation_rate(Y_r, S_q, Gamma)
        cross = S_q @ Y_r @ dTheta + dTheta @ np.linalg.solve(Gamma, theta_dot)
        assert abs(cross) < 1e-10 * (1 + np.linalg.norm(Y_r) * np.linalg.norm(dTheta))
    # The adaptation moves against the gradient: with Gamma = I, Theta' . (Y^T S) < 0.
    Y_r, S_q = rng.normal(size=(3, 4)), rng.normal(size=3)
    assert adaptive.adaptation_rate(Y_r, S_q, 1.0) @ (Y_r.T @ S_q) < 0


@pytest.mark.parametrize("q", [-1.0, 0.0, 0.4, 1.3])
def test_hold_torque_is_gravity_from_the_potential_plus_damping(q):
    theta = np.array([2.0, 0.1, 0.3])
    q_vec = np.array([q])
    qdot = np.array([0.7])
    Y_g = pendulum_regressor(q_vec, qdot, np.zeros(1), np.zeros(1))
    tau = adaptive.hold_torque(Y_g, theta, qdot, damping=4.0)
    # Independent: G = dV/dq with V = m g l sin q, by central differences.
    m, g, length, h = theta[0], 9.81, 0.5, 1e-6
    G = (m * g * length * (np.sin(q + h) - np.sin(q - h))) / (2 * h)
    np.testing.assert_allclose(tau, [G - 4.0 * 0.7], rtol=1e-8)


def test_wrist_pid_torque_terms():
    tau = adaptive.wrist_pid_torque(
        np.array([0.1, -0.2, 0.0]), np.array([1.0, 0.0, -2.0]), np.array([0.5, 0.0, 1.0]),
        Kp=100.0, Ki=[10.0, 10.0, 20.0], Kd=2.0,
    )
    np.testing.assert_allclose(tau, [10.0 + 5.0 - 2.0, -20.0, 20.0 + 4.0])


def test_saturate_clips_and_flags():
    tau, mask = adaptive.saturate(np.array([5.0, -30.0, 2.0, 11.0]), np.array([10.0, 10, 1, 11]))
    np.testing.assert_array_equal(tau, [5.0, -10.0, 1.0, 11.0])
    np.testing.assert_array_equal(mask, [False, True, True, False])
    with pytest.raises(ValueError):
        adaptive.saturate(np.ones(2), np.array([1.0, 0.0]))


def test_the_gamma_rule_gives_its_time_constant_on_the_gravity_directions():
    # Quasi-static joint loop: Kd S_q = Y_g dTheta, so dTheta' = -Gamma Y_g^T Kd^-1 Y_g dTheta;
    # the rule's Gamma makes the fastest such direction decay at 1 / T_a.
    rng = np.random.default_rng(3)
    Y_g, Kd = rng.normal(size=(3, 7)), np.array([400.0, 400.0, 120.0])
    T_a = 0.05
    Gamma = adaptive.adaptation_gain_for_time_constant(Y_g, Kd, T_a)
    rates = np.linalg.eigvalsh(Gamma * Y_g.T @ np.diag(1.0 / Kd) @ Y_g)
    assert rates[-1] == pytest.approx(1.0 / T_a)
    with pytest.raises(ValueError):
        adaptive.adaptation_gain_for_time_constant(Y_g, Kd, 0.0)
    with pytest.raises(ValueError):
        adaptive.gravity_excitation_rate(Y_g, np.array([400.0, 0.0, 120.0]))
