"""Adaptive regressor control law (paper eqs. 26-27) and the hold torque (docs/method.md, note 13).

Pure NumPy, no pydrake. Paper symbols -> code names:

- ``Y_r`` (n x m): the regressor of eq. (17) evaluated at (q, q', q_r' hat, q_r'' hat), so that
  ``Y_r Theta = M q_r'' + C(q, q') q_r' + G + B q_r'`` [N m per unit of Theta].
- ``theta_hat`` (m,): the on-line parameter estimate Theta hat.
- ``S_q`` (n,): the joint error surface S_q hat = q' - q_r' hat [rad/s] (eq. 25).
- ``Kd`` [N m s/rad], ``Gamma`` (adaptation gain), ``damping`` [N m s/rad]: scalars,
  diagonals (1-D) or full matrices (see :func:`stereo_vs.control.sliding_mode.apply_gain`).
"""

from __future__ import annotations

import numpy as np

from stereo_vs.control.sliding_mode import apply_gain
from stereo_vs.trajectories import smoothstep


def control_torque(Y_r, theta_hat, S_q, Kd) -> np.ndarray:
    """tau = -Kd S_q hat + Y_r Theta hat [N m] (eq. 26)."""
    return -apply_gain(Kd, S_q) + np.asarray(Y_r, dtype=float) @ np.asarray(theta_hat, float)


def adaptation_rate(Y_r, S_q, Gamma) -> np.ndarray:
    """Theta hat' = -Gamma Y_r^T S_q hat (eq. 27)."""
    return -apply_gain(Gamma, np.asarray(Y_r, dtype=float).T @ np.asarray(S_q, dtype=float))


def gravity_excitation_rate(Y_gravity, Kd) -> float:
    """lambda_max(Y_g^T Kd^-1 Y_g) [1/s per unit Gamma]: the fastest rate of eq. (27) with
    Gamma = I about a posture, on the gravity-excited parameter directions.

    With the joint loop quasi-static (``Kd S_q ~ Y_g dTheta``, the parameter error's torque
    balanced by the damping), eq. (27) gives ``dTheta' = -Gamma Y_g^T Kd^-1 Y_g dTheta``; a
    scalar Gamma then converges the best-excited direction at ``Gamma`` times this rate.
    ``Kd`` is the joint damping's diagonal (1-D, positive).
    """
    Y = np.asarray(Y_gravity, dtype=float)
    Kd = np.asarray(Kd, dtype=float).reshape(-1)
    if Kd.size != Y.shape[0] or not (Kd > 0.0).all():
        raise ValueError(f"Kd must be {Y.shape[0]} positive values, got {Kd}")
    return float(np.linalg.eigvalsh(Y.T @ (Y / Kd[:, None]))[-1])


def adaptation_gain_for_time_constant(Y_gravity, Kd, time_constant_s) -> float:
    """The scalar Gamma of eq. (27) whose best-excited gravity direction converges with the
    time constant ``time_constant_s`` [s]: ``1 / (T_a lambda_max(Y_g^T Kd^-1 Y_g))``
    (:func:`gravity_excitation_rate`; the rule of docs/tuning.md, "Adaptation gain")."""
    if not time_constant_s > 0.0:
        raise ValueError(f"the adaptation time constant must be > 0, got {time_constant_s}")
    return 1.0 / (float(time_constant_s) * gravity_excitation_rate(Y_gravity, Kd))


def hold_torque(Y_gravity, theta_hat, qdot, damping, q_error=None, stiffness=0.0
                ) -> np.ndarray:
    """tau = Y_r(q, 0, 0, 0) Theta hat - D q' + K (q_hold - q) [N m] (docs/method.md, note 13).

    Gravity compensation from the current estimate (``Y_gravity = Y_r(q, 0, 0, 0)``, i.e.
    G(q) per eq. 17 with zero nominal references) plus joint damping; no visual term.
    ``q_error = q_hold - q`` [rad] with ``stiffness`` K [N m/rad] (default 0: none) holds the
    posture the hold started in, against the gravity estimate's error (without it the arm
    sinks at (G - G hat) / D).
    """
    tau = np.asarray(Y_gravity, dtype=float) @ np.asarray(theta_hat, float) - apply_gain(
        damping, qdot
    )
    if q_error is not None:
        tau = tau + apply_gain(stiffness, q_error)
    return tau


def resume_blend_weight(time_since_resume_s, blend_s) -> float:
    """w = smoothstep(time since resume / blend_s) in [0, 1]; 1 when ``blend_s <= 0``.

    The bumpless resume (docs/method.md, note 13, this project's reading): tau = (1 - w) tau_hold +
    w tau_track (:func:`blended_torque`). w is C1 with max rate 1.5 / blend_s, so the blend
    itself moves the torque by at most 1.5 h / blend_s |tau_track - tau_hold| per tick h.
    """
    if blend_s <= 0.0:
        return 1.0
    return float(smoothstep(time_since_resume_s / blend_s))


def blended_torque(tau_hold, tau_track, weight) -> np.ndarray:
    """(1 - w) tau_hold + w tau_track [N m] (see :func:`resume_blend_weight`)."""
    return (1.0 - weight) * np.asarray(tau_hold, float) + weight * np.asarray(tau_track, float)


def wrist_pid_torque(q_error, qdot, integral, Kp, Ki, Kd) -> np.ndarray:
    """tau = Kp e + Ki int e - Kd q' [N m], e = q_hold - q: the wrist hold (paper Sec. III-F).

    The derivative acts on the measurement (no set-point kick).
    """
    return apply_gain(Kp, q_error) + apply_gain(Ki, integral) - apply_gain(Kd, qdot)


def saturate(tau, limit) -> tuple[np.ndarray, np.ndarray]:
    """Clips ``tau`` to ``[-limit, limit]`` element-wise; returns (tau, saturated_mask).

    ``limit`` must be positive. ``saturated_mask[i]`` is True where ``|tau[i]| > limit[i]``.
    """
    tau = np.asarray(tau, dtype=float)
    limit = np.asarray(limit, dtype=float)
    if not (limit > 0.0).all():
        raise ValueError(f"torque limits must be positive, got {limit}")
    # minimum/maximum: the same numbers as np.clip (NaN stays NaN), at a third of its cost
    return np.minimum(np.maximum(tau, -limit), limit), np.abs(tau) > limit
