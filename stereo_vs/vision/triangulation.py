"""Stereo triangulation by DLT, paper eq. (1) corrected as in docs/method.md, note 1.

Paper -> code names: ``P_Cl``, ``P_Cr`` -> ``P_left``, ``P_right`` (3x4, from
:meth:`StereoRig.projection_matrices`); ``p_l = [x1 y1]``, ``p_r = [x2 y2]`` -> ``pixels_left``,
``pixels_right`` [px]; ``X_Cl`` -> ``p_Cl`` [m], the point in the left camera frame.

Eq. (1) as printed has ``y2 p34^r - p14^r`` in row 4, column 4; it must read
``y2 p34^r - p24^r`` (every row is ``pixel * P[2] - P[k]``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from stereo_vs.vision.projection import (
    MAX_PIXEL_PX,
    MIN_DEPTH_M,
    StereoRig,
    as_point_batch,
    undistort_pixels_checked,
)

# |w| of the unit-norm homogeneous solution below this means the point is at infinity
# (w = 1/sqrt(1 + |p|^2), so this flags points farther than ~1e9 m, or a rank-deficient A).
HOMOGENEOUS_W_TOL = 1e-9


def _require_projection_matrix(P, name: str) -> np.ndarray:
    P = np.asarray(P, dtype=float)
    if P.shape != (3, 4) or not np.all(np.isfinite(P)):
        raise ValueError(f"{name} must be a finite 3x4 projection matrix; got shape {P.shape}")
    return P


def dlt_matrices(P_left, P_right, pixels_left, pixels_right) -> np.ndarray:
    """The stack of eq. (1) matrices ``A`` (N, 4, 4), with the corrected row 4."""
    P_l = _require_projection_matrix(P_left, "P_left")
    P_r = _require_projection_matrix(P_right, "P_right")
    x1y1, _ = as_point_batch(pixels_left, 2, "pixels_left")
    x2y2, _ = as_point_batch(pixels_right, 2, "pixels_right")
    if x1y1.shape != x2y2.shape:
        raise ValueError(f"pixel batches differ in size: {x1y1.shape} vs {x2y2.shape}")
    A = np.empty((x1y1.shape[0], 4, 4))
    A[:, 0] = x1y1[:, 0:1] * P_l[2] - P_l[0]  # eq. (1) row 1: x1 p3j^l - p1j^l
    A[:, 1] = x1y1[:, 1:2] * P_l[2] - P_l[1]  # eq. (1) row 2: y1 p3j^l - p2j^l
    A[:, 2] = x2y2[:, 0:1] * P_r[2] - P_r[0]  # eq. (1) row 3: x2 p3j^r - p1j^r
    A[:, 3] = x2y2[:, 1:2] * P_r[2] - P_r[1]  # eq. (1) row 4, corrected: y2 p3j^r - p2j^r
    return A


def _solve_homogeneous(A: np.ndarray) -> np.ndarray:
    """Unit-norm least-squares null vector of each A (last right-singular vector), (N, 4)."""
    _, _, vh = np.linalg.svd(A)
    return vh[:, -1, :]


def triangulate_dlt(P_left, P_right, pixels_left, pixels_right) -> np.ndarray:
    """Eq. (1): solves ``A [p_Cl; 1] = 0`` by SVD and de-homogenises; batched (N, 2) -> (N, 3).

    Pixels must be ideal (undistorted) pinhole pixels and finite. A point at infinity
    (homogeneous ``w`` below :data:`HOMOGENEOUS_W_TOL`) raises ValueError; use
    :func:`triangulate_stereo` for flagged, never-raising results.
    """
    _, single = as_point_batch(pixels_left, 2, "pixels_left")
    for name, pixels in (("pixels_left", pixels_left), ("pixels_right", pixels_right)):
        if not np.all(np.abs(np.asarray(pixels, dtype=float)) <= MAX_PIXEL_PX):
            raise ValueError(f"triangulate_dlt: {name} must be finite and within "
                             f"{MAX_PIXEL_PX:g} px")
    A = dlt_matrices(P_left, P_right, pixels_left, pixels_right)
    if not np.all(np.isfinite(A)):
        raise ValueError("triangulate_dlt: pixels must be finite")
    X = _solve_homogeneous(A)
    w = X[:, 3]
    if np.any(np.abs(w) < HOMOGENEOUS_W_TOL):
        raise ValueError("triangulate_dlt: a point is at infinity (homogeneous w ~ 0)")
    p_Cl = X[:, :3] / w[:, None]
    return p_Cl[0] if single else p_Cl


def _reprojection_error_rows(P_l, P_r, p_Cl, uv_l, uv_r) -> np.ndarray:
    homogeneous = np.column_stack([p_Cl, np.ones(p_Cl.shape[0])])
    error = np.full(p_Cl.shape[0], np.inf)
    squared = np.zeros(p_Cl.shape[0])
    usable = np.all(np.isfinite(homogeneous), axis=1)
    usable &= np.all(np.isfinite(uv_l), axis=1) & np.all(np.isfinite(uv_r), axis=1)
    for P, uv in ((P_l, uv_l), (P_r, uv_r)):
        projected = homogeneous @ P.T
        usable &= np.abs(projected[:, 2]) > 0.0
        rows = np.flatnonzero(usable)
        predicted = projected[rows, :2] / projected[rows, 2:3]
        squared[rows] += np.sum((predicted - uv[rows]) ** 2, axis=1)
    error[usable] = np.sqrt(squared[usable] / 2.0)
    return error


@dataclasses.dataclass(frozen=True, eq=False)
class Triangulation:
    """Result of :func:`triangulate_stereo`, one row per point.

    Args:
        p_Cl: points in the left camera frame [m], (N, 3) (or (3,)); 0 where not ok.
        reprojection_error_px: RMS reprojection error over both cameras [px], (N,);
            inf where no point could be formed (non-finite input, point at infinity).
        ok: (N,) bool; False for non-finite input, a point at infinity, a point behind
            either camera, or a reprojection error above the limit.
    """

    p_Cl: np.ndarray
    reprojection_error_px: np.ndarray
    ok: np.ndarray


def triangulate_stereo(
    rig: StereoRig, pixels_left, pixels_right, max_reprojection_error_px: float = np.inf
) -> Triangulation:
    """Undistorts measured pixels with the rig's intrinsics, then triangulates (eq. 1), batched.

    Never raises on data: bad rows come back with ``ok = False`` and ``p_Cl = 0``.
    Pixels beyond a camera's distortion fold (no inverse) are treated as non-finite input.
    """
    uv_l, single = as_point_batch(pixels_left, 2, "pixels_left")
    uv_r, _ = as_point_batch(pixels_right, 2, "pixels_right")
    if uv_l.shape != uv_r.shape:
        raise ValueError(f"pixel batches differ in size: {uv_l.shape} vs {uv_r.shape}")
    n = uv_l.shape[0]
    P_l, P_r = rig.projection_matrices()
    if n == 1:  # the 30 ms path: one point, without the batch bookkeeping
        result = _triangulate_one(rig, P_l, P_r, uv_l[0], uv_r[0], max_reprojection_error_px)
        if single:
            return result
        return Triangulation(result.p_Cl.reshape(1, 3), np.array([result.reprojection_error_px]),
                             np.array([result.ok]))
    ideal_l, valid_l = undistort_pixels_checked(rig.left, uv_l)
    ideal_r, valid_r = undistort_pixels_checked(rig.right, uv_r)
    ok = valid_l & valid_r
    p_Cl = np.zeros((n, 3))
    error = np.full(n, np.inf)
    rows = np.flatnonzero(ok)
    X = _solve_homogeneous(dlt_matrices(P_l, P_r, ideal_l[rows], ideal_r[rows]))
    at_infinity = np.abs(X[:, 3]) < HOMOGENEOUS_W_TOL
    ok[rows[at_infinity]] = False
    rows, X = rows[~at_infinity], X[~at_infinity]
    points = X[:, :3] / X[:, 3:4]
    z_right = points @ rig.R_CrCl[2] + rig.p_CrCl[2]
    error[rows] = _reprojection_error_rows(P_l, P_r, points, ideal_l[rows], ideal_r[rows])
    good = (points[:, 2] > MIN_DEPTH_M) & (z_right > MIN_DEPTH_M)
    good &= error[rows] <= max_reprojection_error_px
    ok[rows[~good]] = False
    p_Cl[rows[good]] = points[good]
    if single:
        return Triangulation(p_Cl[0], error[0], ok[0])
    return Triangulation(p_Cl, error, ok)



def _triangulate_one(rig: StereoRig, P_l, P_r, uv_l, uv_r, max_reprojection_error_px):
    """:func:`triangulate_stereo` of one pixel pair: the same steps (eq. 1 by SVD, the same
    checks) on one row; a (3,), float, bool :class:`Triangulation`."""
    refused = Triangulation(np.zeros(3), np.float64(np.inf), np.False_)
    ideal_l, ok_l = undistort_pixels_checked(rig.left, uv_l)
    ideal_r, ok_r = undistort_pixels_checked(rig.right, uv_r)
    if not (ok_l and ok_r):
        return refused
    x1, y1 = ideal_l.tolist()
    x2, y2 = ideal_r.tolist()
    (l0, l1, l2), (r0, r1, r2) = P_l.tolist(), P_r.tolist()  # rows of the 3x4 matrices
    A = np.array([
        [x1 * c - a for a, c in zip(l0, l2, strict=True)],  # eq. (1) row 1: x1 p3j^l - p1j^l
        [y1 * c - b for b, c in zip(l1, l2, strict=True)],  # eq. (1) row 2: y1 p3j^l - p2j^l
        [x2 * c - a for a, c in zip(r0, r2, strict=True)],  # eq. (1) row 3: x2 p3j^r - p1j^r
        [y2 * c - b for b, c in zip(r1, r2, strict=True)],  # row 4, corrected: y2 p3j^r - p2j^r
    ])
    X0, X1, X2, w = np.linalg.svd(A)[2][-1].tolist()  # _solve_homogeneous
    if abs(w) < HOMOGENEOUS_W_TOL:
        return refused
    x, y, z = X0 / w, X1 / w, X2 / w
    point = np.array([x, y, z])
    error = _reprojection_error_one(P_l, P_r, point, ideal_l, ideal_r)
    (g0, g1, g2), t2 = rig.R_CrCl[2].tolist(), float(rig.p_CrCl[2])
    z_right = g0 * x + g1 * y + g2 * z + t2
    if not (z > MIN_DEPTH_M and z_right > MIN_DEPTH_M and error <= max_reprojection_error_px):
        return Triangulation(np.zeros(3), error, np.False_)
    return Triangulation(point, error, np.True_)


def _reprojection_error_one(P_l, P_r, p_Cl, uv_l, uv_r) -> np.float64:
    """:func:`_reprojection_error_rows` of one finite point in plain floats (inf when the
    point lies on a camera's focal plane)."""
    x, y, z = p_Cl.tolist()
    squared = 0.0
    for P, (u, v) in ((P_l, uv_l.tolist()), (P_r, uv_r.tolist())):
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3) = P.tolist()
        w = c0 * x + c1 * y + c2 * z + c3
        if not abs(w) > 0.0:
            return np.float64(np.inf)
        du = (a0 * x + a1 * y + a2 * z + a3) / w - u
        dv = (b0 * x + b1 * y + b2 * z + b3) / w - v
        squared += du * du + dv * dv
    return np.float64(math.sqrt(squared / 2.0))
