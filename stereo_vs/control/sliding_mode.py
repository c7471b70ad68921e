"""Second-order sliding-mode nominal reference in the 3D visual space (paper eqs. 19-25).

Pure NumPy, no pydrake. Paper symbols -> code names (docs/method.md, notes 7, 8):

==========================  ======================  =====================================
paper                       code                    units
==========================  ======================  =====================================
X_s, X_s_d                  ``X_s``, ``X_s_desired``  px
Delta X_s = X_s - X_s_d     ``dX_s``                px
Delta X_s'                  ``dXdot_s``             px/s
S_s                         ``S_s``                 px/s
S_s_d                       ``S_sd``                px/s
S_s_delta = S_s - S_s_d     ``S_sdelta``            px/s
int S_s_delta               ``sigma``               px
int tanh(mu S_s_delta)      ``xi``                  s (tanh is dimensionless)
X_s_r', X_s_r''             ``Xdot_sr``, ``Xddot_sr``  px/s, px/s^2
J_s hat, d/dt J_s hat       ``J_s_hat``, ``Jdot_s_hat``  px/rad, px/(rad s)
q_r' hat, q_r'' hat         ``qr_dot``, ``qr_ddot``  rad/s, rad/s^2
S_q hat                     ``S_q``                 rad/s
S_e                         ``S_e``                 px/s
==========================  ======================  =====================================

The paper's ``sign`` inside the second integral is replaced by ``tanh(mu .)`` (paper Sec. III,
docs/method.md, note 7), and the decaying surface uses ``t - t0`` so that a restart at ``t0`` gives
``S_s_delta(t0) = 0`` exactly (docs/method.md, notes 7, 13).

Gains ``Kp``, ``K1``, ``K2`` may be scalars, length-3 vectors (a diagonal) or 3x3 matrices
(:func:`apply_gain`). ``kappa`` [1/s] and ``mu`` [s/px] are scalars or length-3 vectors.
"""

from __future__ import annotations

import math

import numpy as np

#: Default limit on the 2-norm condition number of J_s hat above which the nominal joint
#: reference is refused (:class:`IllConditionedJacobianError`).
DEFAULT_COND_LIMIT = 1e4


class IllConditionedJacobianError(ValueError):
    """J_s hat is singular, ill-conditioned or not finite: eq. (24) cannot be solved safely."""


def apply_gain(K, x) -> np.ndarray:
    """Returns ``K x`` for a gain given as a scalar, a diagonal (1-D) or a full matrix (2-D)."""
    K = np.asarray(K, dtype=float)
    x = np.asarray(x, dtype=float)
    if K.ndim <= 1:
        return K * x
    return K @ x


def diagonal_as_vector(K) -> np.ndarray:
    """A gain for :func:`apply_gain`, with a diagonal matrix replaced by its diagonal.

    ``apply_gain`` gives the same numbers either way (the off-diagonal zeros add exact
    zeros for finite x); the 1-D form is an element-wise product instead of a matrix
    product, for callers that apply the gain every tick. Anything else is returned as a
    float array unchanged.
    """
    K = np.asarray(K, dtype=float)
    if K.ndim == 2 and K.shape[0] == K.shape[1] and not np.any(K - np.diag(np.diag(K))):
        return np.diag(K).copy()
    return K


def visual_error(X_s, X_s_desired) -> np.ndarray:
    """Delta X_s = X_s - X_s_d [px] (paper, below eq. 21)."""
    return np.asarray(X_s, dtype=float) - np.asarray(X_s_desired, dtype=float)


def sliding_surface(dXdot_s, dX_s, Kp) -> np.ndarray:
    """S_s = Delta X_s' + Kp Delta X_s [px/s] (eq. 21)."""
    return np.asarray(dXdot_s, dtype=float) + apply_gain(Kp, dX_s)  # eq. (21)


def decaying_surface(S_s_t0, kappa, t, t0) -> np.ndarray:
    """S_s_d = S_s(t0) exp(-kappa (t - t0)) [px/s] (eq. 21 with t - t0, docs/method.md, note 7)."""
    return np.asarray(S_s_t0, dtype=float) * np.exp(-np.asarray(kappa, dtype=float) * (t - t0))


def smooth_decaying_surface(S_s_t0, kappa, t, t0) -> np.ndarray:
    """S_s_d = S_s(t0) (1 + kappa tau) exp(-kappa tau), tau = t - t0 [px/s] (bumpless restart).

    A choice of eq. (21)'s free decaying term (docs/method.md, note 13, this project's reading):
    like the exponential it equals S_s(t0) at t0 (so S_s_delta(t0) = 0) and decays to zero, but its
    rate is zero at t0 (:func:`smooth_decaying_surface_rate`). The exponential's rate
    -kappa S_s(t0) enters X_s_r'' and so M q_r'' as a step at every restart; this one starts
    q_r'' from the measured motion instead. Slower: 1 % left at kappa tau = 6.6 instead of 4.6.
    """
    tau = np.asarray(kappa, dtype=float) * (t - t0)
    return np.asarray(S_s_t0, dtype=float) * (1.0 + tau) * np.exp(-tau)


def smooth_decaying_surface_rate(S_s_t0, kappa, t, t0) -> np.ndarray:
    """d/dt of :func:`smooth_decaying_surface`: -S_s(t0) kappa^2 tau exp(-kappa tau) [px/s^2]."""
    kappa = np.asarray(kappa, dtype=float)
    tau = t - t0
    return -np.asarray(S_s_t0, dtype=float) * kappa * kappa * tau * np.exp(-kappa * tau)


def surface_error(S_s, S_sd) -> np.ndarray:
    """S_s_delta = S_s - S_s_d [px/s] (eq. 21)."""
    return np.asarray(S_s, dtype=float) - np.asarray(S_sd, dtype=float)


def integrator_rates(S_sdelta, mu) -> tuple[np.ndarray, np.ndarray]:
    """(sigma', xi') = (S_s_delta, tanh(mu S_s_delta)): the integrands of eq. (20)/(23).

    The paper's ``sign`` is replaced by ``tanh(mu .)`` (paper Sec. III, docs/method.md, note 7).
    """
    S_sdelta = np.asarray(S_sdelta, dtype=float)
    return S_sdelta.copy(), np.tanh(np.asarray(mu, dtype=float) * S_sdelta)


def nominal_visual_velocity(Xdot_sd, dX_s, S_sd, sigma, xi, Kp, K1, K2) -> np.ndarray:
    """X_s_r' = X_s_d' - Kp dX_s + S_s_d - K1 sigma - K2 xi [px/s] (eq. 20).

    ``sigma = int_t0^t S_s_delta``, ``xi = int_t0^t tanh(mu S_s_delta)``.
    """
    return (
        np.asarray(Xdot_sd, dtype=float)
        - apply_gain(Kp, dX_s)
        + np.asarray(S_sd, dtype=float)
        - apply_gain(K1, sigma)
        - apply_gain(K2, xi)
    )  # eq. (20)


def nominal_visual_acceleration(
    Xddot_sd, dXdot_s, S_sd, S_sdelta, Kp, K1, K2, kappa, mu, S_sd_rate=None
) -> np.ndarray:
    """X_s_r'' = X_s_d'' - Kp dX_s' - kappa S_s_d - K1 S_s_delta - K2 tanh(mu S_s_delta).

    The time derivative of eq. (20), using S_s_d' = -kappa S_s_d [px/s^2] (docs/method.md, note 8);
    pass ``S_sd_rate`` for another decaying term (:func:`smooth_decaying_surface_rate`).
    """
    if S_sd_rate is None:
        S_sd_rate = -np.asarray(kappa, dtype=float) * np.asarray(S_sd, dtype=float)
    return (
        np.asarray(Xddot_sd, dtype=float)
        - apply_gain(Kp, dXdot_s)
        + np.asarray(S_sd_rate, dtype=float)
        - apply_gain(K1, S_sdelta)
        - apply_gain(K2, np.tanh(np.asarray(mu, dtype=float) * np.asarray(S_sdelta, dtype=float)))
    )  # docs/method.md, note 8


def _cofactors(a, b, c, d, e, f, g, h, i) -> tuple:
    """The cofactor matrix of ``[[a, b, c], [d, e, f], [g, h, i]]``, row-major (9 floats):
    ``adj(J) = cof(J)^T``, ``det J = a C00 + b C01 + c C02``."""
    return (e * i - f * h, f * g - d * i, d * h - e * g,
            c * h - b * i, a * i - c * g, b * g - a * h,
            b * f - c * e, c * d - a * f, a * e - b * d)


def _condition_number_3x3(J: tuple, C: tuple, det: float) -> float:
    """The 2-norm condition number of a finite 3x3 ``J`` (row-major floats) from its
    cofactors ``C`` and determinant, in closed form (no SVD).

    The squared singular values are the roots of ``l^3 - c2 l^2 + c1 l - c0`` with
    ``c2 = |J|_F^2``, ``c1 = |cof J|_F^2``, ``c0 = det^2``. The largest root by the
    trigonometric formula; the two others from ``l_mid l_min = c0 / l_max`` and
    ``l_mid + l_min = (c1 - c0 / l_max) / l_max``, the smallest as a quotient. The cofactors
    and the determinant carry relative errors up to ~eps cond^2 (not the SVD's eps cond):
    2e-8 at the default limit of 1e4, enough for the limit check and the reported value.
    """
    c2 = math.fsum(x * x for x in J)
    c1 = math.fsum(x * x for x in C)
    c0 = det * det
    if c0 == 0.0 or c2 == 0.0:
        return math.inf
    m = c2 / 3.0
    p = max(m * m - c1 / 3.0, 0.0)  # the depressed cubic t^3 - 3 p t - 2 r, l = t + m
    r = m * m * m - 0.5 * m * c1 + 0.5 * c0
    if p > 0.0:
        cosine = max(-1.0, min(1.0, r / (p * math.sqrt(p))))
        l_max = m + 2.0 * math.sqrt(p) * math.cos(math.acos(cosine) / 3.0)
    else:  # three equal singular values
        l_max = m
    product = c0 / l_max  # l_mid l_min
    total = max((c1 - product) / l_max, 0.0)  # l_mid + l_min
    l_mid = 0.5 * (total + math.sqrt(max(total * total - 4.0 * product, 0.0)))
    l_min = product / l_mid if l_mid > 0.0 else 0.0
    if not l_min > 0.0:
        return math.inf
    return math.sqrt(l_max / l_min)


def jacobian_condition_number(J_s_hat) -> float:
    """2-norm condition number of J_s hat; ``inf`` when it is singular or not finite.

    A 3x3 J_s hat (the servoed three joints) in closed form (:func:`_condition_number_3x3`,
    the same value as the SVD's to round-off); any other shape by the SVD."""
    J = np.asarray(J_s_hat, dtype=float)
    if J.size == 9:
        values = J.reshape(9).tolist()
        if not math.isfinite(math.fsum(values)):  # NaN or inf in any entry
            return math.inf
        C = _cofactors(*values)
        return _condition_number_3x3(values, C, values[0] * C[0] + values[1] * C[1]
                                     + values[2] * C[2])
    if not np.all(np.isfinite(J)):
        return float("inf")
    singular_values = np.linalg.svd(J, compute_uv=False)
    if singular_values[-1] <= 0.0:
        return float("inf")
    return float(singular_values[0] / singular_values[-1])


def _solve_checked(J_s_hat, rhs, cond_limit) -> np.ndarray:
    """``J x = rhs`` for a 3x3 J by Gaussian elimination with partial pivoting in plain floats
    (backward stable, as LAPACK's LU), after the condition check when ``cond_limit`` is
    given; :class:`IllConditionedJacobianError` when singular or not finite."""
    values = np.asarray(J_s_hat, dtype=float).reshape(9).tolist()
    b = np.asarray(rhs, dtype=float).reshape(3).tolist()
    if cond_limit is not None:
        cond = jacobian_condition_number(np.asarray(values))
        if not cond <= cond_limit:
            raise IllConditionedJacobianError(
                f"cond(J_s_hat) = {cond:.3g} exceeds the limit {cond_limit:.3g}"
            )
    rows = [values[0:3] + [b[0]], values[3:6] + [b[1]], values[6:9] + [b[2]]]
    for k in range(3):
        pivot = max(range(k, 3), key=lambda r: abs(rows[r][k]))
        rows[k], rows[pivot] = rows[pivot], rows[k]
        head = rows[k]
        if not abs(head[k]) > 0.0:  # zero, or NaN
            raise IllConditionedJacobianError("J_s_hat is singular or not finite")
        for r in range(k + 1, 3):
            factor = rows[r][k] / head[k]
            rows[r] = [a - factor * h for a, h in zip(rows[r], head, strict=True)]
    x2 = rows[2][3] / rows[2][2]
    x1 = (rows[1][3] - rows[1][2] * x2) / rows[1][1]
    x0 = (rows[0][3] - rows[0][1] * x1 - rows[0][2] * x2) / rows[0][0]
    if not math.isfinite(x0 + x1 + x2):
        raise IllConditionedJacobianError("the solution of J_s_hat x = b is not finite")
    return np.array([x0, x1, x2])


def nominal_joint_velocity(J_s_hat, Xdot_sr, cond_limit=DEFAULT_COND_LIMIT) -> np.ndarray:
    """q_r' hat = J_s_hat^-1 X_s_r' [rad/s] (eq. 24), by a linear solve (no inverse).

    Raises :class:`IllConditionedJacobianError` when ``cond(J_s_hat) > cond_limit`` (pass
    ``cond_limit=None`` when the caller has already checked) or the result is not finite.
    """
    return _solve_checked(J_s_hat, Xdot_sr, cond_limit)  # eq. (24)


def nominal_joint_acceleration(
    J_s_hat, Jdot_s_hat, Xddot_sr, qr_dot, cond_limit=DEFAULT_COND_LIMIT
) -> np.ndarray:
    """q_r'' hat = J_s_hat^-1 (X_s_r'' - J_s_hat' q_r' hat) [rad/s^2] (docs/method.md, note 8).

    The time derivative of eq. (24). Same error behaviour as :func:`nominal_joint_velocity`.
    """
    Jdot = np.asarray(Jdot_s_hat, dtype=float).reshape(3, 3)
    rhs = np.asarray(Xddot_sr, dtype=float) - Jdot @ np.asarray(qr_dot, dtype=float)
    return _solve_checked(J_s_hat, rhs, cond_limit)  # docs/method.md, note 8


def joint_error_surface(qdot, qr_dot) -> np.ndarray:
    """S_q hat = q' - q_r' hat [rad/s] (eq. 25)."""
    return np.asarray(qdot, dtype=float) - np.asarray(qr_dot, dtype=float)  # eq. (25)
