"""Extended Kalman filter on stereo pixels: the visual state estimator (paper Section V-A).

The paper estimates the visual position every 1 ms and corrects it every 30 ms "with the real
visual data of both cameras". This module is the math of that filter, in plain NumPy.

Names (paper -> code):

- ``X_Cl`` (position of a marker in the left-camera frame) -> ``x[POSITION]`` [m]; its rate
  and acceleration -> ``x[VELOCITY]`` [m/s], ``x[ACCELERATION]`` [m/s^2]. ``x`` is (9,).
- ``p_l``, ``p_r`` (the marker's pixels in each camera) -> the measurement ``z`` [px], the
  *undistorted* pixels of the cameras used, left first: (2,) or (4,).
- ``K_l``, ``K_r``, ``R_r^l``, ``t_r^l`` -> the *estimated* ``StereoRig`` (coarse calibration).

Motion models (the prediction step):

- Constant acceleration driven by white jerk of spectral density ``q_jerk`` [m^2/s^5] per axis
  (Bar-Shalom, Li, Kirubarajan, *Estimation with Applications to Tracking*, Sec. 6.2.3):
  ``x' = A x + G w`` with ``A = [[0, I, 0], [0, 0, I], [0, 0, 0]]``, ``G = [0; 0; I]``,
  discretised exactly: :func:`transition`, :func:`process_noise`.
- With joint encoders (end-effector marker only): the marker's motion between frames is a
  known input, ``p <- p + R_ClB (p_B(t) - p_B(t - h))``, ``v <- R_ClB v_B(t)``,
  ``a <- R_ClB (v_B(t) - v_B(t - h)) / h``; the filter then estimates the slowly varying
  position offset left by the errors of ``R_ClB`` and of the kinematics, a random walk:
  :func:`predict_with_encoders`.

The correction is the pinhole projection of ``p`` into each camera used
(:func:`measurement_function`), gated by the chi-square test on the normalised innovation
squared (NIS) and applied in Joseph form (:func:`update`). Delayed measurements are applied
at their capture time on a short history of estimates (:func:`apply_at_capture_time`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import numpy as np

from stereo_vs.vision.projection import MIN_DEPTH_M, StereoRig

STATE_SIZE = 9
POSITION = slice(0, 3)
VELOCITY = slice(3, 6)
ACCELERATION = slice(6, 9)
EMPTY_SLOT_TIME = -1e30  # [s] time stamp of a history slot that holds no estimate

_I3 = np.eye(3)
# Continuous constant-acceleration model x' = A x (+ white jerk on the acceleration).
_A = np.kron(np.diag([1.0, 1.0], k=1), _I3)
_A2 = _A @ _A
_EYE9 = np.eye(STATE_SIZE)
_EYE9.setflags(write=False)
_A_ROWS, _A_COLS = np.nonzero(_A)
_A2_ROWS, _A2_COLS = np.nonzero(_A2)
# Up to this many slots after a capture time are re-predicted one by one (a batch beyond).
_FEW_SLOTS = 4


def transition(dt) -> np.ndarray:
    """``F(dt) = expm(A dt) = I + A dt + A^2 dt^2 / 2`` (exact: A is nilpotent), [-].

    ``dt`` [s] is a scalar (returns (9, 9)) or an (N,) array (returns (N, 9, 9)).
    """
    if isinstance(dt, float | int):  # one step: formed once per dt, the same entries
        return _transition_one(float(dt)).copy()
    dt = np.asarray(dt, dtype=float)
    return np.eye(STATE_SIZE) + dt[..., None, None] * _A + 0.5 * (dt**2)[..., None, None] * _A2


@functools.lru_cache(maxsize=256)
def _transition_one(dt: float) -> np.ndarray:
    """:func:`transition` of one dt without products (read-only; callers get a copy)."""
    F = _EYE9.copy()
    F[_A_ROWS, _A_COLS] = dt  # I + A dt (A has ones at these entries)
    F[_A2_ROWS, _A2_COLS] = 0.5 * (dt * dt)  # + A^2 dt^2 / 2 (dt * dt = numpy's dt**2)
    F.setflags(write=False)
    return F


def _noise_pattern(i: int, j: int) -> np.ndarray:
    """The (9, 9) block pattern of entry (i, j) of the per-axis 3x3 matrix, both triangles."""
    E = np.zeros((3, 3))
    E[i, j] = E[j, i] = 1.0
    return np.kron(E, _I3)


# Q(dt) = q sum_k dt^k / c_k N_k: the entries of the per-axis matrix that carry dt^k.
_NOISE_POWERS = np.array([5, 4, 3, 2, 1])
_NOISE_DIVISORS = np.array([20.0, 8.0, 3.0, 2.0, 1.0])
_NOISE_PATTERNS = np.array(
    [
        _noise_pattern(0, 0),
        _noise_pattern(0, 1),
        0.5 * _noise_pattern(0, 2) + _noise_pattern(1, 1),  # dt^3/6 off-diagonal, dt^3/3
        _noise_pattern(1, 2),
        _noise_pattern(2, 2),
    ]
).reshape(5, -1)


def process_noise(dt, q_jerk: float) -> np.ndarray:
    """``Q(dt) = int_0^dt F(s) G q G^T F(s)^T ds`` for white jerk of density ``q_jerk``.

    Per axis ``q [[dt^5/20, dt^4/8, dt^3/6], [dt^4/8, dt^3/3, dt^2/2], [dt^3/6, dt^2/2, dt]]``
    (units m^2, m^2/s, ...); ``dt`` [s] scalar -> (9, 9), (N,) -> (N, 9, 9).
    """
    if not q_jerk >= 0.0:
        raise ValueError(f"q_jerk must be >= 0; got {q_jerk!r}")
    if isinstance(dt, float | int) and isinstance(q_jerk, float | int):
        return _process_noise_one(float(dt), float(q_jerk)).copy()  # formed once per dt
    return _process_noise(np.asarray(dt, dtype=float), q_jerk)


def _process_noise(dt: np.ndarray, q_jerk) -> np.ndarray:
    coefficients = q_jerk * dt[..., None] ** _NOISE_POWERS / _NOISE_DIVISORS
    return (coefficients @ _NOISE_PATTERNS).reshape(dt.shape + (STATE_SIZE, STATE_SIZE))


@functools.lru_cache(maxsize=256)
def _process_noise_one(dt: float, q_jerk: float) -> np.ndarray:
    """:func:`process_noise` of one dt (read-only; callers get a copy)."""
    Q = _process_noise(np.asarray(dt), q_jerk)
    Q.setflags(write=False)
    return Q


def symmetrise(P: np.ndarray) -> np.ndarray:
    """``(P + P^T) / 2`` (over the last two axes)."""
    return 0.5 * (P + P.swapaxes(-1, -2))


def predict(x, P, dt: float, q_jerk: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant-acceleration prediction over ``dt`` [s]: ``x = F x``, ``P = F P F^T + Q``."""
    F = transition(dt)
    return F @ x, symmetrise(F @ P @ F.T + process_noise(dt, q_jerk))


@dataclasses.dataclass(frozen=True)
class EncoderModel:
    """Noise of the encoder-driven prediction (see :func:`predict_with_encoders`).

    Args:
        position_random_walk: density of the position offset's random walk [m^2/s]; it stands
            for the error of ``R_ClB`` times the end-effector speed, and of the kinematics.
        velocity_std: std of the encoder-derived velocity in Cl [m/s].
        acceleration_std: std of the encoder-derived acceleration in Cl [m/s^2].
    """

    position_random_walk: float = 1e-4
    velocity_std: float = 0.02
    acceleration_std: float = 2.0

    def transition(self, dt) -> np.ndarray:
        """How an error of the state at ``t`` reaches ``t + dt``: only the position offset
        survives (velocity and acceleration are re-read from the encoders), [-]."""
        Phi = np.zeros(np.shape(dt) + (STATE_SIZE, STATE_SIZE))
        Phi[..., POSITION, POSITION] = _I3
        return Phi

    def process_noise(self, dt) -> np.ndarray:
        """``blockdiag(q_rw dt I, velocity_std^2 I, acceleration_std^2 I)``."""
        if isinstance(dt, float | int):  # one step: the constant blocks formed once
            rates = self.__dict__.get("_rate_blocks")
            if rates is None:
                rates = self.process_noise(np.asarray(0.0))
                object.__setattr__(self, "_rate_blocks", rates)
            Q = rates.copy()
            Q[POSITION, POSITION] = self.position_random_walk * dt * _I3
            return Q
        dt = np.asarray(dt, dtype=float)
        Q = np.zeros(dt.shape + (STATE_SIZE, STATE_SIZE))
        Q[..., POSITION, POSITION] = self.position_random_walk * dt[..., None, None] * _I3
        Q[..., VELOCITY, VELOCITY] = self.velocity_std**2 * _I3
        Q[..., ACCELERATION, ACCELERATION] = self.acceleration_std**2 * _I3
        return Q


def predict_with_encoders(
    x, P, dt: float, delta_p_Cl, v_Cl, a_Cl, model: EncoderModel
) -> tuple[np.ndarray, np.ndarray]:
    """Prediction with the end-effector's motion known from the joint encoders.

    ``delta_p_Cl = R_ClB (p_B(t) - p_B(t - dt))`` [m], ``v_Cl = R_ClB v_B(t)`` [m/s],
    ``a_Cl`` [m/s^2] are known inputs: ``p += delta_p_Cl``, ``v = v_Cl``, ``a = a_Cl``;
    ``P = Phi P Phi^T + Q`` with :meth:`EncoderModel.transition` / ``process_noise``.
    """
    x_new = np.empty(STATE_SIZE)
    x_new[POSITION] = x[POSITION] + delta_p_Cl
    x_new[VELOCITY] = v_Cl
    x_new[ACCELERATION] = a_Cl
    return x_new, symmetrise(_encoder_covariance(model, np.asarray(P, dtype=float), dt))


def _encoder_covariance(model: EncoderModel, P: np.ndarray, dt: float) -> np.ndarray:
    """``Phi P Phi^T + Q`` of the encoder model for one (9, 9) ``P`` and scalar ``dt``.

    ``Phi = blockdiag(I, 0, 0)`` keeps the position block of P and zeros the rest: the same
    numbers as the products, without them (a non-finite P takes the products, which spread
    its nan/inf as before).
    """
    Q = model.process_noise(dt)
    if not np.isfinite(P).all():
        Phi = model.transition(dt)
        return Phi @ P @ Phi.T + Q
    Q[POSITION, POSITION] = P[POSITION, POSITION] + Q[POSITION, POSITION]
    return Q


def camera_poses(rig: StereoRig) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]:
    """``((K, R_CCl, p_CCl) for the left, then the right camera)``: ``p_C = R_CCl p_Cl + p_CCl``."""
    return _camera_poses(rig)


@functools.lru_cache(maxsize=32)
def _camera_poses(rig: StereoRig):
    """:func:`camera_poses`, formed once per (frozen, identity-hashed) rig; read-only."""
    poses = (
        (rig.left.K(), _I3, np.zeros(3)),
        (rig.right.K(), np.asarray(rig.R_CrCl), np.asarray(rig.p_CrCl)),
    )
    for pose in poses:
        for a in pose:
            a.setflags(write=False)
    return poses


def viewing_ray(p_Cl, rig: StereoRig, camera: int) -> np.ndarray:
    """Unit direction in Cl from camera ``camera`` (0 left, 1 right)'s centre to ``p_Cl``.

    The right centre is ``-R_CrCl^T p_CrCl`` (where ``p_Cr = 0``).
    """
    centre = np.zeros(3) if camera == 0 else -np.asarray(rig.R_CrCl).T @ rig.p_CrCl
    ray = np.asarray(p_Cl, dtype=float) - centre
    return ray / np.linalg.norm(ray)


def pinhole_projection_and_jacobian(K, R_CCl, p_CCl, p_Cl) -> tuple[np.ndarray, np.ndarray, float]:
    """Ideal pinhole pixel of ``p_Cl`` [m] in camera C and its derivative w.r.t. ``p_Cl``.

    ``q = K (R_CCl p_Cl + p_CCl)``, ``pixel = q[:2] / q[2]`` [px] (the undistorted projection of
    Section II-B), ``d pixel / d p_Cl = [I / q2, -q[:2] / q2^2] K R_CCl`` [px/m].
    Returns ``(pixel (2,), jacobian (2, 3), depth z_C [m])``.
    """
    return _projection_rows(_projection_constants(K, R_CCl, p_CCl),
                            *np.asarray(p_Cl, dtype=float).tolist())


def _projection_constants(K, R_CCl, p_CCl) -> tuple:
    """``(K R_CCl, K p_CCl, R_CCl[2], p_CCl[2])`` as float lists: what the projection of any
    point needs (formed once per camera by :func:`_camera_poses`)."""
    K, R, t = (np.asarray(a, dtype=float) for a in (K, R_CCl, p_CCl))
    return (K @ R).tolist(), (K @ t).tolist(), R[2].tolist(), float(t[2])


def _projection_rows(constants, x: float, y: float, z: float):
    """:func:`pinhole_projection_and_jacobian` from :func:`_projection_constants`, in plain
    floats: ``q = (K R) p + K t``; the Jacobian rows are ``((K R)_r - pixel_r (K R)_2) / q2``
    (the product ``[I / q2, -q[:2] / q2^2] K R`` written out)."""
    M, Kt, R2, t2 = constants
    m0, m1, m2 = M
    q0 = m0[0] * x + m0[1] * y + m0[2] * z + Kt[0]
    q1 = m1[0] * x + m1[1] * y + m1[2] * z + Kt[1]
    q2 = m2[0] * x + m2[1] * y + m2[2] * z + Kt[2]
    u, v = q0 / q2, q1 / q2
    jacobian = np.array([[(m0[0] - u * m2[0]) / q2, (m0[1] - u * m2[1]) / q2,
                          (m0[2] - u * m2[2]) / q2],
                         [(m1[0] - v * m2[0]) / q2, (m1[1] - v * m2[1]) / q2,
                          (m1[2] - v * m2[2]) / q2]])
    return np.array([u, v]), jacobian, R2[0] * x + R2[1] * y + R2[2] * z + t2


def measurement_function(
    x, cameras_used, rig: StereoRig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``h(x)`` and ``H = dh/dx``: the pinhole pixels of ``x[POSITION]`` in the cameras used.

    ``cameras_used`` is ``(left, right)`` booleans. Returns ``(z_pred (2m,) [px],
    H (2m, 9) [px/m], depths (m,) [m])`` with m the number of cameras used, left first.
    """
    used = [c for c, on in zip(_projection_constants_of(rig), cameras_used, strict=True) if on]
    if not used:
        raise ValueError("measurement_function: no camera used")
    p = np.asarray(x, dtype=float)[POSITION].tolist()
    m = len(used)
    z_pred = np.empty(2 * m)
    H = np.zeros((2 * m, STATE_SIZE))
    depths = np.empty(m)
    for k, constants in enumerate(used):
        z_pred[2 * k : 2 * k + 2], H[2 * k : 2 * k + 2, POSITION], depths[k] = (
            _projection_rows(constants, *p)
        )
    return z_pred, H, depths


@functools.lru_cache(maxsize=32)
def _projection_constants_of(rig: StereoRig) -> tuple:
    """:func:`_projection_constants` of the left and the right camera of ``rig``."""
    return tuple(_projection_constants(*pose) for pose in _camera_poses(rig))


@functools.lru_cache(maxsize=64)
def chi_square_quantile(probability: float, dof: int) -> float:
    """Inverse CDF of the chi-square distribution for an even number of degrees of freedom.

    For ``dof = 2 m``: ``CDF(x) = 1 - exp(-x/2) sum_{i<m} (x/2)^i / i!``; solved by bisection
    (cached: computed once per (probability, dof)). The innovation gate's threshold.
    """
    if dof <= 0 or dof % 2:
        raise ValueError(f"dof must be a positive even integer; got {dof!r}")
    if not 0.0 < probability < 1.0:
        raise ValueError(f"probability must be in (0, 1); got {probability!r}")

    def cdf(x: float) -> float:
        half = 0.5 * x
        return 1.0 - math.exp(-half) * sum(half**i / math.factorial(i) for i in range(dof // 2))

    lo, hi = 0.0, 1.0
    while cdf(hi) < probability:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cdf(mid) < probability else (lo, mid)
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


class EkfUpdate(NamedTuple):
    """Result of :func:`update`.

    ``innovation`` [px] is ``z - h(x)`` (zeros when the prediction was unusable); ``nis`` [-]
    is ``nu^T S^-1 nu`` (``inf`` when a predicted point is not in front of a used camera).
    """

    x: np.ndarray
    P: np.ndarray
    innovation: np.ndarray
    nis: float
    accepted: bool


def update(
    x, P, z, cameras_used, rig: StereoRig, R_px, gate_probability: float = 0.999
) -> EkfUpdate:
    """EKF correction with the undistorted pixels ``z`` of the cameras used.

    ``R_px`` is the pixel noise: a variance [px^2] per coordinate, or a (2m, 2m) covariance.
    The update is rejected (state returned unchanged, ``accepted = False``) when the NIS
    exceeds the chi-square quantile of ``gate_probability`` for ``2m`` degrees of freedom,
    or when the predicted point is not in front of a used camera (``nis = inf``).
    One camera (m = 1) is a valid update: it constrains the two directions across the ray
    and leaves the depth to the prior. Covariance in Joseph form, symmetrised:
    ``P = (I - K H) P (I - K H)^T + K R K^T``.
    """
    x = np.asarray(x, dtype=float)
    P = np.asarray(P, dtype=float)
    z = np.asarray(z, dtype=float).reshape(-1)
    z_pred, H, depths = measurement_function(x, cameras_used, rig)
    if z.shape != z_pred.shape:
        raise ValueError(f"z has {z.size} entries; {z_pred.size} expected for {cameras_used}")
    if not np.all(depths > MIN_DEPTH_M):
        return EkfUpdate(x, P, np.zeros_like(z), math.inf, False)
    R = np.asarray(R_px, dtype=float)
    R = R * _eye(z.size) if R.ndim == 0 else R
    innovation = z - z_pred
    HP = H @ P
    S = symmetrise(HP @ H.T + R)
    S_inv = _inverse_spd(S)  # one inversion serves the gate and the gain
    nis = float(innovation @ (S_inv @ innovation))
    if not nis <= chi_square_quantile(gate_probability, z.size):
        return EkfUpdate(x, P, innovation, nis, False)
    x_new, P_new = _joseph(x, P, H, HP, innovation, R, S, S_inv)
    return EkfUpdate(x_new, P_new, innovation, nis, True)


def _inverse_spd(S: np.ndarray) -> np.ndarray:
    """``S^-1`` of the innovation covariance (2x2 in closed form, else numpy's inverse);
    a non-finite or singular S gives a non-finite inverse (NaN NIS: the gate refuses it)."""
    if S.shape == (2, 2):
        (a, b), (c, d) = S.tolist()
        det = a * d - b * c
        if det == 0.0:
            return np.full((2, 2), math.nan)
        return np.array([[d / det, -b / det], [-c / det, a / det]])
    try:
        return np.linalg.inv(S)
    except np.linalg.LinAlgError:
        return np.full(S.shape, math.nan)


@functools.lru_cache(maxsize=8)
def _eye(n: int) -> np.ndarray:
    """A read-only identity (formed once per size)."""
    eye = np.eye(n)
    eye.setflags(write=False)
    return eye


def joseph_update(x, P, H, innovation, R, S=None) -> tuple[np.ndarray, np.ndarray]:
    """Kalman correction ``x + K nu``, ``P = (I - K H) P (I - K H)^T + K R K^T`` (symmetrised),
    ``K = P H^T S^-1``, ``S = H P H^T + R`` (pass ``S`` when already formed)."""
    HP = H @ P
    if S is None:
        S = symmetrise(HP @ H.T + R)
    return _joseph(x, P, H, HP, innovation, R, S)


def _joseph(x, P, H, HP, innovation, R, S, S_inv=None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`joseph_update` with ``HP = H @ P`` (and perhaps ``S^-1``) already formed."""
    if S_inv is None:
        S_inv = _inverse_spd(S)
    gain = (S_inv @ HP).T  # K = P H^T S^-1 = (S^-1 H P)^T: S and P symmetric
    I_KH = _EYE9 - gain @ H
    return x + gain @ innovation, symmetrise(I_KH @ P @ I_KH.T + gain @ R @ gain.T)


def restrain_rates_along(
    x, P, direction, velocity_std: float, acceleration_std: float
) -> tuple[np.ndarray, np.ndarray]:
    """Pseudo-measurement ``d^T v = 0`` (std ``velocity_std`` [m/s]) and ``d^T a = 0`` (std
    ``acceleration_std`` [m/s^2]) along the unit ``direction`` d.

    Used while only one camera sees the marker: its ray ``d`` is then unobservable, and the
    constant-acceleration model would extrapolate the depth without bound (a 20 m/s^2
    estimate drifts 2.5 m in 0.5 s). The restraint makes the depth coast instead; it is a
    regular Kalman update, so ``P`` stays consistent with it.
    """
    d = np.asarray(direction, dtype=float)
    d = d / math.sqrt(d @ d)  # = np.linalg.norm for a 3-vector, without its overhead
    H = np.zeros((2, STATE_SIZE))
    H[0, VELOCITY], H[1, ACCELERATION] = d, d
    R = np.diag([velocity_std**2, acceleration_std**2])
    return joseph_update(np.asarray(x, float), np.asarray(P, float), H, -H @ x, R)


def covariance_is_healthy(P) -> bool:
    """True when ``P`` is finite, symmetric and positive definite (Cholesky succeeds)."""
    P = np.asarray(P, dtype=float)
    scale = np.abs(P).max()  # nan or inf when P is not finite
    if not math.isfinite(scale) or np.abs(P - P.T).max() > 1e-9 * max(scale, 1.0):
        return False
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return False
    return True


def initial_state(
    p_Cl,
    rig: StereoRig,
    pixel_variance_px2: float,
    velocity_std: float = 3.0,
    acceleration_std: float = 30.0,
    position_inflation: float = 3.0,
    v_Cl=None,
) -> tuple[np.ndarray, np.ndarray]:
    """State and covariance at a triangulated position ``p_Cl`` [m].

    The position covariance is the stereo information bound ``(H^T R^-1 H)^-1`` at ``p_Cl``
    (H: both cameras' pixel Jacobians), scaled by ``position_inflation^2`` for the calibration
    error; velocity ``v_Cl`` (default 0) [m/s] and acceleration 0 get the large independent
    stds ``velocity_std`` [m/s] and ``acceleration_std`` [m/s^2].
    """
    x = np.zeros(STATE_SIZE)
    x[POSITION] = p_Cl
    if v_Cl is not None:
        x[VELOCITY] = v_Cl
    _, H, depths = measurement_function(x, (True, True), rig)
    if not np.all(depths > MIN_DEPTH_M):
        raise ValueError(f"initial_state: p_Cl {p_Cl} is not in front of both cameras")
    Hp = H[:, POSITION]
    P = np.zeros((STATE_SIZE, STATE_SIZE))
    P[POSITION, POSITION] = position_inflation**2 * pixel_variance_px2 * np.linalg.inv(Hp.T @ Hp)
    P[VELOCITY, VELOCITY] = velocity_std**2 * _I3
    P[ACCELERATION, ACCELERATION] = acceleration_std**2 * _I3
    return x, symmetrise(P)


class History(NamedTuple):
    """A short history of estimates, one slot per filter tick (any slot order).

    ``times`` (N,) [s] (``EMPTY_SLOT_TIME`` for an unused slot), ``x`` (N, 9), ``P`` (N, 9, 9).
    """

    times: np.ndarray
    x: np.ndarray
    P: np.ndarray


class DelayedUpdate(NamedTuple):
    """Result of :func:`apply_at_capture_time`: the corrected history and the update."""

    history: History
    result: EkfUpdate | None  # None when the capture time is not covered by the history


def apply_at_capture_time(
    history: History,
    capture_time: float,
    z,
    cameras_used,
    rig: StereoRig,
    R_px,
    q_jerk: float,
    gate_probability: float = 0.999,
    encoders: EncoderModel | None = None,
) -> DelayedUpdate:
    """Applies a measurement captured at ``capture_time`` [s] and re-predicts every later slot.

    Rolls back to the latest slot at or before the capture time, predicts it the remaining
    fraction of a tick to the capture time, updates there, and replaces every slot from the
    capture time on ``j`` by the closed-form re-prediction of the corrected state:
    ``x_j += Phi(t_j - t_c) (x_c+ - x_c)``, ``P_j = Phi P_c+ Phi^T + Q(t_j - t_c)``, with
    ``Phi = F`` for the constant-acceleration model (exact: the slots were predicted from the
    same state) or the encoder model's ``Phi`` (the known encoder inputs are kept).
    Returns ``result = None`` (history unchanged) when no slot precedes the capture time.
    """
    times = history.times
    # The latest filled slot at or before the capture time (the first of equal ones): empty
    # slots hold EMPTY_SLOT_TIME, below any capture time, so a maximum there means none.
    base = int(np.argmax(np.where(times <= capture_time + 1e-12, times, -math.inf)))
    if not (times[base] > EMPTY_SLOT_TIME and times[base] <= capture_time + 1e-12):
        return DelayedUpdate(history, None)
    filled = times > EMPTY_SLOT_TIME
    tau = max(float(capture_time - times[base]), 0.0)
    if tau == 0.0:  # F = I and Q = 0 exactly: the products would return their inputs
        x_c = history.x[base].copy()
    else:
        F = transition(tau)
        x_c = F @ history.x[base]  # the mean moves with v and a in both models
    if encoders:
        P_c = symmetrise(_encoder_covariance(encoders, history.P[base], tau))
    elif tau == 0.0:
        P_c = symmetrise(history.P[base])
    else:
        P_c = symmetrise(F @ history.P[base] @ F.T + process_noise(tau, q_jerk))
    result = update(x_c, P_c, z, cameras_used, rig, R_px, gate_probability)
    if not result.accepted:
        return DelayedUpdate(history, result)
    later = filled & (times >= capture_time)  # includes the base slot when tau = 0
    new_x, new_P = history.x.copy(), history.P.copy()
    slots = np.flatnonzero(later)
    if slots.size <= _FEW_SLOTS:  # a short latency: slot by slot (2-D products, the same
        correction = result.x - x_c  # numbers as the batch's, without its overhead)
        for j in slots.tolist():
            dt_j = float(times[j] - capture_time)
            if encoders:
                new_x[j] += encoders.transition(dt_j) @ correction
                new_P[j] = symmetrise(_encoder_covariance(encoders, result.P, dt_j))
            elif dt_j == 0.0:  # F = I, Q = 0 exactly (the slot at the capture time)
                new_x[j] += correction
                new_P[j] = symmetrise(result.P)
            else:
                F_j = transition(dt_j)
                new_x[j] += F_j @ correction
                new_P[j] = symmetrise(F_j @ result.P @ F_j.T + process_noise(dt_j, q_jerk))
        return DelayedUpdate(History(times.copy(), new_x, new_P), result)
    dt = times[later] - capture_time
    if encoders:
        Phi, Q = encoders.transition(dt), encoders.process_noise(dt)
    else:
        Phi, Q = transition(dt), process_noise(dt, q_jerk)
    new_x[later] += Phi @ (result.x - x_c)
    new_P[later] = symmetrise(Phi @ result.P @ np.swapaxes(Phi, -1, -2) + Q)
    return DelayedUpdate(History(times.copy(), new_x, new_P), result)
