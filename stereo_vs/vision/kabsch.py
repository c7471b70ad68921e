"""On-line orientation estimate of the stereo rig, paper eq. (15) read by docs/method.md, note 6.

Paper -> code names: dataset A (end-effector positions in O_b, from forward kinematics)
-> ``p_B`` [m]; dataset B (the same points in O_Cl, from triangulation) -> ``p_Cl`` [m];
``R_Cl^b`` -> ``R_ClB`` with ``p_Cl = R_ClB p_B + p_ClB``.

With ``M = sum (A_i - C_A)(B_i - C_B)^T = U S V^T`` (eq. 15), the rotation taking base
coordinates to camera coordinates is ``R_ClB = V diag(1, 1, det(V U^T)) U^T`` (the paper's
printed ``U diag(1,1,det(U V^T)) V^T`` is its transpose, camera to base).

The sliding window and the rig-move detector are :mod:`stereo_vs.vision.orientation_step`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from stereo_vs.vision.projection import MAX_COORDINATE_M, as_point_batch


@dataclasses.dataclass(frozen=True, eq=False)
class KabschResult:
    """Least-squares rigid fit ``p_Cl ~ R_ClB p_B + p_ClB``.

    Args:
        R_ClB: rotation base -> left camera (identity when not ok).
        p_ClB: translation [m] (zero when not ok).
        residual_rms_m: RMS of ``|R_ClB p_B + p_ClB - p_Cl|`` over the points [m] (inf if not ok).
        singular_values: singular values of ``M / n`` [m^2] (zeros if they cannot be formed).
        ok: the fit is meaningful (at least 3 finite points spanning a plane).
        reason: "ok", or why the fit was refused.
    """

    R_ClB: np.ndarray
    p_ClB: np.ndarray
    residual_rms_m: float
    singular_values: np.ndarray
    ok: bool
    reason: str


def _point_pairs(p_B, p_Cl) -> tuple[np.ndarray, np.ndarray, bool]:
    A, single = as_point_batch(p_B, 3, "p_B")
    B, _ = as_point_batch(p_Cl, 3, "p_Cl")
    if A.shape != B.shape:
        raise ValueError(f"p_B and p_Cl must have the same shape; got {A.shape}, {B.shape}")
    return A, B, single


def _refused(reason: str, singular_values=None) -> KabschResult:
    values = np.zeros(3) if singular_values is None else singular_values
    return KabschResult(np.eye(3), np.zeros(3), math.inf, values, False, reason)


def _det3(R: np.ndarray) -> float:
    """The determinant of a 3x3 matrix (cofactor expansion in floats)."""
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def _fit(n, mean_A, mean_B, M, sum_sq_centred, min_spread_m) -> KabschResult:
    """Eq. (15) from the centred cross-covariance ``M`` (sum, not mean) of ``n`` pairs."""
    U, S, Vt = np.linalg.svd(M / n)
    if S[1] < min_spread_m**2:
        return _refused(
            f"points do not span a plane: second singular value of M/n is {S[1]:.3g} m^2 "
            f"< {min_spread_m**2:.3g} m^2 (min_spread_m = {min_spread_m} m)",
            S,
        )
    V = Vt.T
    # D = diag(1, 1, det(V U^T)): V U^T is orthogonal, so the 3x3 determinant in floats has
    # the sign np.linalg.det gives it (there is no near-zero case).
    d = np.array([1.0, 1.0, math.copysign(1.0, _det3(V @ U.T))])
    R_ClB = (V * d) @ U.T  # = V D U^T: eq. 15, corrected (docs/method.md, note 6)
    p_ClB = mean_B - R_ClB @ mean_A
    # sum |R a - b|^2 = sum |a|^2 + sum |b|^2 - 2 tr(R M) over centred a, b; tr(R M) = tr(D S) n
    squared = sum_sq_centred - 2.0 * n * float(S @ d)
    residual = math.sqrt(max(squared, 0.0) / n)
    return KabschResult(R_ClB, p_ClB, residual, S, True, "ok")


def kabsch_R_ClB(p_B, p_Cl, min_spread_m: float = 0.02) -> KabschResult:
    """Fits ``R_ClB`` (eq. 15) to pairs of the same points in the base and camera frames [m].

    Never raises on data: fewer than 3 pairs, non-finite values or coordinates beyond
    ``MAX_COORDINATE_M``, or points that do not span a plane (second singular value of
    ``M/n`` below ``min_spread_m^2``) give ``ok = False`` with ``R_ClB = I`` and the reason.
    """
    A, B, _ = _point_pairs(p_B, p_Cl)
    n = A.shape[0]
    if n < 3:
        return _refused(f"need at least 3 point pairs, got {n}")
    if not (np.abs(A).max() <= MAX_COORDINATE_M and np.abs(B).max() <= MAX_COORDINATE_M):
        # False for NaN too; which of the two it is, only now (one reduction per set above)
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            return _refused("non-finite point data")
        return _refused(f"point data beyond {MAX_COORDINATE_M:g} m")  # would overflow M
    mean_A, mean_B = A.sum(axis=0) / n, B.sum(axis=0) / n  # = mean(axis=0), the same numbers
    a, b = A - mean_A, B - mean_B
    M = a.T @ b  # eq. 15: sum (A_i - C_A)(B_i - C_B)^T
    return _fit(n, mean_A, mean_B, M, float(np.sum(a * a) + np.sum(b * b)), min_spread_m)


def point_residual(result: KabschResult, p_B, p_Cl):
    """``|R_ClB p_B + p_ClB - p_Cl|`` [m] for new pairs (float for one pair), to detect a
    moved rig. ``inf`` when ``result.ok`` is False (there is no fit to compare with); raises
    ValueError on non-finite pairs."""
    A, B, single = _point_pairs(p_B, p_Cl)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ValueError("point_residual: point pairs must be finite")
    if not result.ok:
        residual = np.full(A.shape[0], np.inf)
    else:
        error = A @ result.R_ClB.T + result.p_ClB - B
        residual = np.sqrt((error * error).sum(axis=1))  # = np.linalg.norm(error, axis=1)
    return float(residual[0]) if single else residual
