"""An affine map from the base frame to the (mis-calibrated) left-camera frame, beside eq. 15.

With the rig's intrinsics or baseline wrong, the triangulated points are not the true ones
moved rigidly: they are the true ones through a near-linear distortion ``D`` of the camera
frame (docs/method.md, "Calibration errors and the affine fit"). A common focal error on
the toed-in rig scales them about the rig (``D ~ 0.78 I`` at +30 %); a principal-point
offset shears them (``x' = x - dc z / f``); a baseline error scales them uniformly. Then
``p_Cl = D (R_ClB p_B + p_ClB) = A p_B + t`` with ``A = D R_ClB``: no rotation fits it,
but the least-squares affine map does, and the controller's uses of R_ClB (the visual
Jacobian, eqs. 12-13; the end-effector EKF's encoder prediction) need exactly ``A``: the
map from base-frame motion to the motion of the points the controller measures.

The path the arm follows may span only a plane (the circle): the map along the directions
without spread is then undetermined. :func:`affine_map` solves the ridge problem
``min sum |A a_i - b_i|^2 + n r^2 |A - R|_F^2`` over the centred pairs (``R`` the Kabsch
rotation of the same pairs, ``r`` = ``ridge_m``), whose solution is
``A = (S_ba + n r^2 R)(S_aa + n r^2 I)^-1``: along a direction of spread ``s`` the data
weigh ``s^2 / (s^2 + r^2)``, so a direction with no spread keeps the rotation. ``r = 0`` is
the plain least squares (``np.linalg.lstsq`` on ``[p_B 1]``), needing a 3D spread.

No pydrake.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from stereo_vs.vision import kabsch

#: The largest condition number of an accepted A (a near-singular map cannot be a camera's).
MAX_CONDITION = 100.0


@dataclasses.dataclass(frozen=True, eq=False)
class AffineResult:
    """Least-squares affine fit ``p_Cl ~ A_ClB p_B + p_ClB``.

    Args:
        A_ClB: the linear part (the Kabsch rotation's fallback ``I`` when not ok) [-].
        p_ClB: translation [m].
        R_ClB: the rotation part of ``A_ClB`` (:func:`rotation_part`) [-].
        residual_rms_m: RMS of ``|A_ClB p_B + p_ClB - p_Cl|`` over the points [m] (inf if not ok).
        ok: the fit is meaningful (the Kabsch fit of the same pairs is, and A is well
            conditioned with a positive determinant).
        reason: "ok", or why the fit was refused.
    """

    A_ClB: np.ndarray
    p_ClB: np.ndarray
    R_ClB: np.ndarray
    residual_rms_m: float
    ok: bool
    reason: str


def affine_map(a, b, R, ridge_m: float) -> np.ndarray:
    """``A = (b^T a + n r^2 R)(a^T a + n r^2 I)^-1``: the ridge least-squares linear map of
    centred pairs ``a`` (N, 3) [m] to ``b`` (N, 3) [m], pulled towards ``R`` along the
    directions whose spread is small against ``r = ridge_m`` [m] (module docstring)."""
    n = a.shape[0]
    mu = n * ridge_m**2
    S_aa = a.T @ a + mu * np.eye(3)
    S_ba = b.T @ a + mu * np.asarray(R, float)
    return np.linalg.solve(S_aa.T, S_ba.T).T  # S_ba S_aa^-1 (S_aa symmetric)


def rotation_part(A) -> np.ndarray:
    """The rotation of the polar decomposition ``A = R P`` (P symmetric positive definite):
    ``R = U diag(1, 1, det(U V^T)) V^T`` from ``A = U S V^T``, the rotation nearest to A."""
    U, _, Vt = np.linalg.svd(np.asarray(A, float))
    d = np.array([1.0, 1.0, math.copysign(1.0, np.linalg.det(U @ Vt))])
    return (U * d) @ Vt


def affine_residuals(A, t, p_B, p_Cl) -> np.ndarray:
    """``|A p_B + t - p_Cl|`` [m] per pair, batched (N,) (a float for one pair)."""
    p_B, p_Cl = np.asarray(p_B, float), np.asarray(p_Cl, float)
    error = p_B @ np.asarray(A).T + t - p_Cl
    residual = np.sqrt((error * error).sum(axis=-1))
    return float(residual) if residual.ndim == 0 else residual


def require_camera_map(A, name: str = "A_ClB") -> np.ndarray:
    """``A`` as a read-only (3, 3) float array; ValueError unless finite, with a positive
    determinant and a condition number at most :data:`MAX_CONDITION` (what
    :func:`fit_affine_ClB` accepts)."""
    A = np.array(A, dtype=float)
    if A.shape != (3, 3) or not np.all(np.isfinite(A)):
        raise ValueError(f"{name} must be a finite 3x3 matrix; got {A!r}")
    singular = np.linalg.svd(A, compute_uv=False)
    if not (np.linalg.det(A) > 0.0 and singular[0] <= MAX_CONDITION * singular[2]):
        raise ValueError(f"{name} is not a camera's map: singular values {singular}, "
                         f"det {np.linalg.det(A):.3g}")
    A.setflags(write=False)
    return A


def fit_affine_ClB(p_B, p_Cl, min_spread_m: float = 0.02, ridge_m: float = 0.01) -> AffineResult:
    """Fits ``p_Cl ~ A_ClB p_B + p_ClB`` to pairs of the same points [m] (module docstring).

    Refused (``ok`` False, never raises on data) where the Kabsch fit of the same pairs is
    (too few, non-finite, no spread over a plane: ``kabsch.kabsch_R_ClB``), and when A is
    not a camera's map: a non-positive determinant or a condition number above
    :data:`MAX_CONDITION`.
    """
    rigid = kabsch.kabsch_R_ClB(p_B, p_Cl, min_spread_m=min_spread_m)
    if not rigid.ok:
        return AffineResult(np.eye(3), np.zeros(3), np.eye(3), math.inf, False, rigid.reason)
    A_pts, B_pts = np.asarray(p_B, float), np.asarray(p_Cl, float)
    mean_A, mean_B = A_pts.mean(axis=0), B_pts.mean(axis=0)
    A = affine_map(A_pts - mean_A, B_pts - mean_B, rigid.R_ClB, ridge_m)
    try:
        require_camera_map(A)
    except ValueError as e:
        return AffineResult(np.eye(3), np.zeros(3), np.eye(3), math.inf, False, str(e))
    t = mean_B - A @ mean_A
    residual = affine_residuals(A, t, A_pts, B_pts)
    return AffineResult(A, t, rotation_part(A), float(np.sqrt(np.mean(residual**2))), True,
                        "ok")
