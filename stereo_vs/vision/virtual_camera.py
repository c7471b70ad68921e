"""Virtual composite camera and the visual Jacobians, paper eqs. (2)-(13) with theta = 0.

Paper -> code names (docs/method.md, notes 2-5):

- ``R_V^Cl`` -> ``R_VCl`` (eq. 2: ``X_V = R_VCl X_Cl``); ``R_Cl^b`` -> ``R_ClB``.
- ``lambda, o11, o21, o22`` -> ``lam, o11, o21, o22`` [m]; ``f beta`` -> ``fb`` [px/m];
  ``c_x, c_y`` -> ``cx, cy`` [px]. ``o12`` only enters ``y_v1``, which is not part of ``X_s``.
- ``X_s = [x_v1, x_v2, y_v2]`` [px] (eq. 8 with theta = 0, footnote 7):
  ``x_v1 = fb (x_V - o11)/(lam - y_V) + cx``, ``x_v2 = fb (y_V - o21)/(x_V + lam) + cx``,
  ``y_v2 = fb (z_V - o22)/(x_V + lam) + cy``.
  Virtual camera 1 looks along -y_V from ``y_V = lam`` (depth 1 = ``lam - y_V``); camera 2
  looks along +x_V from ``x_V = -lam`` (depth 2 = ``x_V + lam``).
- ``J_v`` (eq. 10), ``J_alpha = diag(fb) J_v`` (eq. 9), ``J_img = J_alpha R_VCl R_ClB``
  (eq. 12), ``J_s = J_img J(q)`` (eq. 13); their time derivatives ``J_v_dot``,
  ``visual_acceleration`` (X_s'') and ``visual_jacobian_rate`` (J_s') for qr''
  (docs/method.md, note 8).

``det J_v = s / (d1^2 d2^3)`` with ``s = x_V (lam - o21) - y_V (lam + o11) + lam^2 + o11 o21``
(:func:`singular_plane`, Remark 1 corrected, docs/method.md, note 4): ``J_v`` is singular on
that vertical plane. The projection functions raise ValueError for a point with a
non-positive depth (behind a virtual camera the model flips sign, which would reverse the
control direction); :func:`virtual_depths` lets a caller check first.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from stereo_vs.vision.affine_fit import require_camera_map
from stereo_vs.vision.projection import (
    MAX_COORDINATE_M,
    MIN_DEPTH_M,
    as_point_batch,
    require_rotation,
)


@dataclasses.dataclass(frozen=True, eq=False)
class VirtualCamera:
    """User-defined parameters of the two virtual cameras (theta = 0).

    Args:
        lam: distance of each virtual camera from the origin of V along its axis [m], > 0.
        o11: optical-centre offset of camera 1 along x_V [m].
        o21: optical-centre offset of camera 2 along y_V [m].
        o22: optical-centre offset of camera 2 along z_V [m].
        fb: focal length times pixel scale, ``f beta`` [px/m], > 0.
        cx, cy: principal point [px].
        R_VCl: rotation from the left-camera frame to V (eq. 2); must be in SO(3).
    """

    lam: float
    o11: float
    o21: float
    o22: float
    fb: float
    cx: float
    cy: float
    R_VCl: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))

    def __post_init__(self):
        for name in ("lam", "o11", "o21", "o22", "fb", "cx", "cy"):
            value = getattr(self, name)
            if not math.isfinite(float(value)):
                raise ValueError(f"VirtualCamera.{name} must be finite; got {value!r}")
        if self.lam <= 0.0 or self.fb <= 0.0:
            raise ValueError(f"lam and fb must be positive; got lam={self.lam}, fb={self.fb}")
        object.__setattr__(self, "R_VCl", require_rotation(self.R_VCl, "R_VCl"))


def _require_plausible(points: np.ndarray, name: str) -> None:
    if not np.all(np.abs(points) <= MAX_COORDINATE_M):  # False for NaN too
        raise ValueError(f"{name} must be finite and within {MAX_COORDINATE_M:g} m")


def reorient(R_VCl, p_Cl) -> np.ndarray:
    """Eq. (2): ``X_V = R_VCl X_Cl`` [m], batched."""
    if type(p_Cl) is np.ndarray and p_Cl.shape == (3,) and type(R_VCl) is np.ndarray:
        # One point (the 1 kHz case), in plain floats: numpy's per-call overhead dominates.
        x, y, z = p_Cl.tolist()
        if not (abs(x) <= MAX_COORDINATE_M and abs(y) <= MAX_COORDINATE_M
                and abs(z) <= MAX_COORDINATE_M):  # False for NaN too
            raise ValueError(f"p_Cl must be finite and within {MAX_COORDINATE_M:g} m")
        (a, b, c), (d, e, f), (g, h, i) = R_VCl.tolist()
        if not math.isfinite(a + b + c + d + e + f + g + h + i):
            raise ValueError("reorient: R_VCl must be finite")
        return np.array([a * x + b * y + c * z, d * x + e * y + f * z,
                         g * x + h * y + i * z])  # eq. 2
    R_VCl = np.asarray(R_VCl, dtype=float)
    points, single = as_point_batch(p_Cl, 3, "p_Cl")
    _require_plausible(points, "p_Cl")
    if not np.all(np.isfinite(R_VCl)):
        raise ValueError("reorient: R_VCl must be finite")
    if single:  # R p: the same product as the batch's p R^T row (checked), one call
        return R_VCl @ points[0]  # eq. 2
    return points @ R_VCl.T  # eq. 2


def virtual_depths(camera: VirtualCamera, X_V) -> np.ndarray:
    """Depths ``[lam - y_V, x_V + lam]`` [m] of a point in virtual cameras 1 and 2, batched."""
    points, single = as_point_batch(X_V, 3, "X_V")
    _require_plausible(points, "X_V")
    depths = np.column_stack([camera.lam - points[:, 1], points[:, 0] + camera.lam])
    return depths[0] if single else depths


def in_domain(camera: VirtualCamera, p_Cl) -> bool:
    """True when the left-camera point ``p_Cl`` [m] maps (eq. 2) to an ``X_V`` that eqs. 8-13
    accept: finite, within ``MAX_COORDINATE_M`` and in front of both virtual cameras. Never
    raises on a 3-vector: the estimators reject a measurement outside this domain instead
    of letting the projection raise (docs/method.md, note 4)."""
    x_Cl, y_Cl, z_Cl = (float(c) for c in p_Cl)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = camera.R_VCl.tolist()
    x = r00 * x_Cl + r01 * y_Cl + r02 * z_Cl  # eq. 2
    y = r10 * x_Cl + r11 * y_Cl + r12 * z_Cl
    z = r20 * x_Cl + r21 * y_Cl + r22 * z_Cl
    limit = MAX_COORDINATE_M
    if not all(abs(c) <= limit for c in (x_Cl, y_Cl, z_Cl, x, y, z)):
        return False  # also False for NaN
    return camera.lam - y > MIN_DEPTH_M and x + camera.lam > MIN_DEPTH_M


def _coordinates(points_or_point, name: str = "X_V"):
    """``(single, x, y, z)``: Python floats for a single point (numpy's per-call overhead
    dominates 1 kHz callbacks), (N,) arrays for a batch. The formulas below accept either."""
    if type(points_or_point) is np.ndarray and points_or_point.shape == (3,):
        x, y, z = points_or_point.tolist()  # one point: floats, checked without numpy
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            raise ValueError(f"{name} must be finite")
        if not (abs(x) <= MAX_COORDINATE_M and abs(y) <= MAX_COORDINATE_M
                and abs(z) <= MAX_COORDINATE_M):
            raise ValueError(f"{name} must be finite and within {MAX_COORDINATE_M:g}")
        return True, x, y, z
    points, single = as_point_batch(points_or_point, 3, name)
    if single:
        x, y, z = points[0].tolist()
        finite = math.isfinite(x) and math.isfinite(y) and math.isfinite(z)
    else:
        x, y, z = points.T
        finite = bool(np.isfinite(points).all())
    if not finite:
        raise ValueError(f"{name} must be finite")
    if not (np.all(np.abs(points) <= MAX_COORDINATE_M)):
        raise ValueError(f"{name} must be finite and within {MAX_COORDINATE_M:g}")
    return single, x, y, z


def _checked(camera: VirtualCamera, X_V):
    """``(single, x, y, z, d1, d2)`` with the depths ``d1 = lam - y_V``, ``d2 = x_V + lam``;
    ValueError unless the point is in front of both virtual cameras."""
    single, x, y, z = _coordinates(X_V)
    d1 = camera.lam - y
    d2 = x + camera.lam
    behind = (d1 <= 0.0 or d2 <= 0.0) if single else bool((d1 <= 0.0).any() or (d2 <= 0.0).any())
    if behind:
        raise ValueError(
            "X_V is not in front of both virtual cameras (need y_V < lam and x_V > -lam; "
            f"lam = {camera.lam}); check the design with check_design"
        )
    return single, x, y, z, d1, d2


def _assemble_J_v_pattern(single: bool, j00, j01, j10, j11, j20, j22) -> np.ndarray:
    """The 3x3 (or N x 3 x 3) matrix with eq. (10)'s sparsity (zeros at 02, 12, 21)."""
    if single:
        return np.array([[j00, j01, 0.0], [j10, j11, 0.0], [j20, 0.0, j22]])
    J = np.zeros((len(j00), 3, 3))
    J[:, 0, 0], J[:, 0, 1], J[:, 1, 0], J[:, 1, 1], J[:, 2, 0], J[:, 2, 2] = (
        j00, j01, j10, j11, j20, j22
    )
    return J


def virtual_project(camera: VirtualCamera, X_V) -> np.ndarray:
    """Eqs. (3)-(8) with theta = 0: ``X_V`` [m] -> ``X_s = [x_v1, x_v2, y_v2]`` [px], batched."""
    return _virtual_project(camera, *_checked(camera, X_V))


def _virtual_project(camera: VirtualCamera, single, x, y, z, d1, d2) -> np.ndarray:
    """:func:`virtual_project` of a point already checked by :func:`_checked`."""
    columns = (
        camera.fb * (x - camera.o11) / d1 + camera.cx,  # eq. 6 (gamma1 = fb, gamma2 = 0)
        camera.fb * (y - camera.o21) / d2 + camera.cx,  # eq. 5, first row
        camera.fb * (z - camera.o22) / d2 + camera.cy,  # eq. 5, second row
    )
    return np.array(columns) if single else np.column_stack(columns)


def J_v(camera: VirtualCamera, X_V) -> np.ndarray:
    """Eq. (10): ``d/dX_V`` of the normalised virtual coordinates, (3, 3) [1/m] (batch: (N,3,3))."""
    return _J_v(camera, *_checked(camera, X_V))


def _J_v(camera: VirtualCamera, single, x, y, z, d1, d2) -> np.ndarray:
    """:func:`J_v` of a point already checked by :func:`_checked`."""
    return _assemble_J_v_pattern(single, *_J_v_entries(camera, x, y, z, d1, d2))  # eq. 10


def _J_v_entries(camera: VirtualCamera, x, y, z, d1, d2) -> tuple:
    """Eq. (10)'s nonzero entries (00, 01, 10, 11, 20, 22), floats or (N,) arrays:
    ``[[1/d1, (x-o11)/d1^2, 0], [-(y-o21)/d2^2, 1/d2, 0], [-(z-o22)/d2^2, 0, 1/d2]]``."""
    return (1.0 / d1, (x - camera.o11) / d1**2, -(y - camera.o21) / d2**2, 1.0 / d2,
            -(z - camera.o22) / d2**2, 1.0 / d2)


def J_alpha(camera: VirtualCamera, X_V) -> np.ndarray:
    """Eq. (9): ``J_alpha = R_alpha J_v`` with ``R_alpha = diag(fb)`` [px/m]."""
    return _J_alpha(camera, _checked(camera, X_V))


def _J_alpha(camera: VirtualCamera, checked) -> np.ndarray:
    """:func:`J_alpha` at a point already checked by :func:`_checked` (one point: the
    products ``fb J_v`` in floats, the same numbers)."""
    if checked[0]:
        fb = camera.fb
        j00, j01, j10, j11, j20, j22 = _J_v_entries(camera, *checked[1:])
        return np.array([[fb * j00, fb * j01, 0.0], [fb * j10, fb * j11, 0.0],
                         [fb * j20, 0.0, fb * j22]])  # eq. 9
    return camera.fb * _J_v(camera, *checked)  # eq. 9


def rotation_VB(camera: VirtualCamera, R_ClB, affine: bool = False) -> np.ndarray:
    """``R_VB = R_VCl R_ClB``: base-frame coordinates -> V (eqs. 2 and 12); ``R_ClB`` is
    checked to be a rotation (ValueError otherwise). With ``affine``, ``R_ClB`` is the affine
    fit's map A_ClB (stereo_vs.vision.affine_fit), checked to be a camera's map instead."""
    if affine:
        return camera.R_VCl @ require_camera_map(R_ClB, "A_ClB")
    return camera.R_VCl @ require_rotation(R_ClB, "R_ClB")


def J_img(camera: VirtualCamera, X_V, R_ClB) -> np.ndarray:
    """Eq. (12): ``J_img = J_alpha R_VCl R_ClB`` [px/m], maps base-frame velocity to X_s'."""
    return J_alpha(camera, X_V) @ rotation_VB(camera, R_ClB)  # eq. 12


def J_s(camera: VirtualCamera, X_V, R_ClB, J_q) -> np.ndarray:
    """Eq. (13): ``J_s = J_img J(q)``, (3, n) [px/rad]; ``J_q`` is the 3 x n translational
    Jacobian of the servoed point in the base frame [m/rad]."""
    J_q = np.asarray(J_q, dtype=float)
    if J_q.ndim == 2 and not np.all(np.abs(J_q) <= MAX_COORDINATE_M):
        raise ValueError("J_q must be finite")
    if J_q.ndim != 2 or J_q.shape[0] != 3:
        raise ValueError(f"J_q must be 3 x n; got {J_q.shape}")
    return J_img(camera, X_V, R_ClB) @ J_q


def J_v_dot(camera: VirtualCamera, X_V, Xdot_V) -> np.ndarray:
    """Time derivative of eq. (10) along ``Xdot_V`` [m/s], (3, 3) [1/(m s)]
    (docs/method.md, note 8)."""
    return _J_v_dot(camera, _checked(camera, X_V), Xdot_V)


def _J_v_dot(camera: VirtualCamera, checked, Xdot_V) -> np.ndarray:
    """:func:`J_v_dot` at a point already checked by :func:`_checked`."""
    single, x, y, z, d1, d2 = checked
    single_rate, xd, yd, zd = _coordinates(Xdot_V, "Xdot_V")
    if single_rate != single or (not single and np.shape(xd) != np.shape(x)):
        raise ValueError("X_V and Xdot_V must have the same shape")
    return _assemble_J_v_pattern(single, *_J_v_dot_entries(camera, x, y, z, d1, d2, xd, yd, zd))


def visual_acceleration(camera: VirtualCamera, X_V, Xdot_V, Xddot_V) -> np.ndarray:
    """``Xddot_s = diag(fb) (J_v Xddot_V + Jdot_v Xdot_V)`` [px/s^2], the time derivative of
    eq. (9) ``Xdot_s = J_alpha Xdot_V`` (single point; X_V [m], rates [m/s], [m/s^2])."""
    _require_rates(Xdot_V, Xddot_V)
    return _acceleration(camera, J_alpha(camera, X_V), X_V, np.asarray(Xdot_V, dtype=float),
                         Xddot_V)


def _require_rates(Xdot_V, Xddot_V) -> None:
    for name, rate in (("Xdot_V", Xdot_V), ("Xddot_V", Xddot_V)):
        a = np.asarray(rate, dtype=float)
        if a.shape != (3,):
            raise ValueError(f"{name} must have shape (3,); got {a.shape}")
        _require_plausible(a, name)


def _acceleration(camera, J_alpha_value, X_V, Xdot_V, Xddot_V, checked=None) -> np.ndarray:
    checked = checked if checked is not None else _checked(camera, X_V)
    return J_alpha_value @ np.asarray(Xddot_V, dtype=float) + camera.fb * (
        _J_v_dot(camera, checked, Xdot_V) @ Xdot_V
    )  # d/dt eq. 9


def _J_v_dot_entries(camera: VirtualCamera, x, y, z, d1, d2, xd, yd, zd):
    """The nonzero entries of :func:`J_v_dot` at a checked point, floats or (N,) arrays
    (d/dt d1 = -y_V', d/dt d2 = x_V')."""
    return (yd / d1**2, xd / d1**2 + 2.0 * (x - camera.o11) * yd / d1**3,
            -yd / d2**2 + 2.0 * (y - camera.o21) * xd / d2**3, -xd / d2**2,
            -zd / d2**2 + 2.0 * (z - camera.o22) * xd / d2**3, -xd / d2**2)


def visual_motion(camera: VirtualCamera, X_V, Xdot_V, Xddot_V):
    """``(X_s, Xdot_s, Xddot_s)`` of one point: eq. (8), eq. (9) and
    :func:`visual_acceleration`, sharing one J_alpha [px, px/s, px/s^2] (the point is checked
    once for the three: the same numbers as the separate functions)."""
    _require_rates(Xdot_V, Xddot_V)
    Xdot_V = np.asarray(Xdot_V, dtype=float)
    checked = _checked(camera, X_V)
    J = _J_alpha(camera, checked)  # eq. 9
    return (
        _virtual_project(camera, *checked),  # eq. 8
        J @ Xdot_V,  # eq. 9
        _acceleration(camera, J, X_V, Xdot_V, Xddot_V, checked),
    )


def visual_jacobian_rate(camera: VirtualCamera, X_V, Xdot_V, R_ClB, J_q, Jdot_q) -> np.ndarray:
    """``d/dt J_s = diag(fb) Jdot_v R_VCl R_ClB J_q + J_img Jdot_q``, (3, n), the time
    derivative of eq. (13) with ``R_ClB`` held constant (the estimate is piecewise constant).

    ``Jdot_q`` is ``d/dt J(q)`` [m/(rad s)] along the motion (docs/method.md, note 8).
    """
    J_q, Jdot_q = np.asarray(J_q, dtype=float), np.asarray(Jdot_q, dtype=float)
    return visual_jacobians(camera, X_V, Xdot_V, rotation_VB(camera, R_ClB), J_q, Jdot_q)[2]


def visual_jacobians(camera: VirtualCamera, X_V, Xdot_V, R_VB, J_q, Jdot_q):
    """``(J_img, J_s, d/dt J_s)`` of eqs. (12), (13) and :func:`visual_jacobian_rate` at one
    point, sharing J_alpha and ``R_VB = rotation_VB(camera, R_ClB)``.

    For a caller that evaluates all three every tick: ``R_VB`` is not re-checked here (build
    it with :func:`rotation_VB`), ``J_q`` and ``Jdot_q`` must be 3 x n float arrays.
    """
    checked = _checked(camera, X_V)  # once for both
    J_img_value = _J_alpha(camera, checked) @ R_VB  # eq. 12
    J_s_value = J_img_value @ J_q  # eq. 13
    Jdot_s = camera.fb * (_J_v_dot(camera, checked, Xdot_V) @ R_VB @ J_q) + J_img_value @ Jdot_q
    return J_img_value, J_s_value, Jdot_s  # d/dt eq. 13, R_ClB held constant


def singular_plane(camera: VirtualCamera, X_V):
    """Remark 1 corrected: ``x_V (lam - o21) - y_V (lam + o11) + lam^2 + o11 o21`` [m^2].

    Equals ``d1 d2 + (x_V - o11)(y_V - o21)``; ``det J_v`` is this over ``d1^2 d2^3``, so J_v is
    singular exactly where it vanishes (any z_V). Batched; a float for a single point.
    """
    points, single = as_point_batch(X_V, 3, "X_V")
    lam, o11, o21 = camera.lam, camera.o11, camera.o21
    value = points[:, 0] * (lam - o21) - points[:, 1] * (lam + o11) + lam**2 + o11 * o21
    return float(value[0]) if single else value


@dataclasses.dataclass(frozen=True, eq=False)
class DesignReport:
    """How a virtual camera behaves over a workspace box given in frame V.

    Args:
        min_abs_det_J_v: smallest |det J_v| over the sample grid (corners included) [1/m^3].
        min_depth_1_m, min_depth_2_m: smallest ``lam - y_V`` and ``x_V + lam`` over the box [m].
        singular_plane_meets_box: the plane ``det J_v = 0`` touches or crosses the box.
        zero_depth_meets_box: a plane ``y_V = lam`` or ``x_V = -lam`` touches or crosses it.
        X_s_min, X_s_max: range of X_s over the grid points in front of both cameras [px].
        safe: no plane meets the box and both depth margins are at least ``min_depth_m``.
        reason: "safe", or what is wrong.
    """

    min_abs_det_J_v: float
    min_depth_1_m: float
    min_depth_2_m: float
    singular_plane_meets_box: bool
    zero_depth_meets_box: bool
    X_s_min: np.ndarray
    X_s_max: np.ndarray
    safe: bool
    reason: str


class UnsafeVirtualCameraError(ValueError):
    """The virtual camera is singular or blind somewhere in the workspace box."""


def _require_box(box_min_V, box_max_V) -> tuple[np.ndarray, np.ndarray]:
    lo = np.asarray(box_min_V, dtype=float)
    hi = np.asarray(box_max_V, dtype=float)
    if (lo.shape != (3,) or hi.shape != (3,)
            or not np.all((np.abs(lo) <= MAX_COORDINATE_M) & (np.abs(hi) <= MAX_COORDINATE_M))):
        raise ValueError(f"box_min_V and box_max_V must be finite 3-vectors within "
                         f"{MAX_COORDINATE_M:g} m")
    if np.any(lo > hi):
        raise ValueError(f"box_min_V must not exceed box_max_V; got {lo} and {hi}")
    return lo, hi


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array(list(itertools.product(*zip(lo, hi, strict=True))))


def _meets(values: np.ndarray) -> bool:
    """An affine function meets the box iff its corner values do not share a strict sign."""
    return not (np.all(values > 0.0) or np.all(values < 0.0))


def check_design(
    camera: VirtualCamera, box_min_V, box_max_V, min_depth_m: float = 0.05,
    samples_per_axis: int = 9,
) -> DesignReport:
    """Checks a virtual camera against the workspace box ``[box_min_V, box_max_V]`` [m] in V.

    The singular plane and the zero-depth planes are affine in X_V, so each meets the box iff
    its value changes sign (or vanishes) over the 8 corners. |det J_v| and X_s are sampled on a
    ``samples_per_axis^3`` grid that includes the corners.
    """
    lo, hi = _require_box(box_min_V, box_max_V)
    if samples_per_axis < 2:
        raise ValueError("samples_per_axis must be at least 2")
    corners = _box_corners(lo, hi)
    singular_meets = _meets(singular_plane(camera, corners))
    depths = virtual_depths(camera, corners)
    zero_depth_meets = _meets(depths[:, 0]) or _meets(depths[:, 1])
    min_depth_1, min_depth_2 = camera.lam - hi[1], lo[0] + camera.lam

    axes = [np.linspace(lo[k], hi[k], samples_per_axis) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    grid_depths = virtual_depths(camera, grid)
    in_front = grid[np.all(grid_depths > 0.0, axis=1)]
    if in_front.shape[0]:
        min_abs_det = float(np.min(np.abs(np.linalg.det(J_v(camera, in_front)))))
        X_s = virtual_project(camera, in_front)
        X_s_min, X_s_max = X_s.min(axis=0), X_s.max(axis=0)
    else:
        min_abs_det, X_s_min, X_s_max = 0.0, np.zeros(3), np.zeros(3)

    problems = []
    if singular_meets:
        problems.append("the singular plane det J_v = 0 meets the workspace box")
    if zero_depth_meets:
        problems.append("a zero-depth plane (y_V = lam or x_V = -lam) meets the workspace box")
    if min(min_depth_1, min_depth_2) < min_depth_m:
        problems.append(
            f"depth margins {min_depth_1:.4g} m, {min_depth_2:.4g} m are below {min_depth_m} m"
        )
    return DesignReport(
        min_abs_det_J_v=min_abs_det,
        min_depth_1_m=float(min_depth_1),
        min_depth_2_m=float(min_depth_2),
        singular_plane_meets_box=singular_meets,
        zero_depth_meets_box=zero_depth_meets,
        X_s_min=X_s_min,
        X_s_max=X_s_max,
        safe=not problems,
        reason="; ".join(problems) if problems else "safe",
    )


def require_safe_design(camera: VirtualCamera, box_min_V, box_max_V, **kw) -> DesignReport:
    """:func:`check_design`, raising :class:`UnsafeVirtualCameraError` with the reason if unsafe."""
    report = check_design(camera, box_min_V, box_max_V, **kw)
    if not report.safe:
        raise UnsafeVirtualCameraError(f"unsafe virtual camera: {report.reason}")
    return report


def _smallest_safe_lam(lo, hi, o11, o21, min_depth_m) -> float:
    """Smallest lam with positive singular-plane value at every corner and depth margins met.

    At a corner, the plane value is ``lam^2 + lam (x - y) + o11 o21 - x o21 - y o11``; it is
    positive beyond its largest real root.
    """
    bound = max(hi[1] + min_depth_m, -lo[0] + min_depth_m)
    for x, y in itertools.product((lo[0], hi[0]), (lo[1], hi[1])):
        b, c = x - y, o11 * o21 - x * o21 - y * o11
        discriminant = b * b - 4.0 * c
        if discriminant >= 0.0:
            bound = max(bound, 0.5 * (-b + math.sqrt(discriminant)))
    return bound


def propose_virtual_camera(
    box_min_V, box_max_V, image_size_px=(640, 480), margin: float = 1.5, R_VCl=None,
    min_depth_m: float = 0.05,
) -> VirtualCamera:
    """A virtual camera that is safe over the workspace box [m] (frame V) and fills the image.

    ``o11, o21, o22`` are the box centre's x, y, z; ``lam`` is ``margin`` times the larger of
    the box's largest |x_V|, |y_V| and the smallest lam that keeps the singular plane and the
    zero-depth planes out of the box with ``min_depth_m`` depth margins; ``fb`` makes each X_s
    component fit in the image (x_v1, x_v2 within the width, y_v2 within the height) with the
    tightest one spanning it; ``cx, cy`` the image centre. The result is checked with
    :func:`require_safe_design` before it is returned.
    """
    lo, hi = _require_box(box_min_V, box_max_V)
    if not margin > 1.0:
        raise ValueError(f"margin must exceed 1; got {margin}")
    width, height = (float(s) for s in image_size_px)
    if not (width > 0 and height > 0):
        raise ValueError(f"image_size_px must be positive; got {image_size_px}")
    centre = 0.5 * (lo + hi)
    o11, o21, o22 = centre
    extent = float(np.max(np.abs([lo[0], hi[0], lo[1], hi[1]])))
    lam = margin * max(extent, _smallest_safe_lam(lo, hi, o11, o21, min_depth_m))

    corners = _box_corners(lo, hi)
    d1 = lam - corners[:, 1]
    d2 = corners[:, 0] + lam
    # normalised virtual coordinates are linear-fractional in X_V: extremes at the corners
    spans = (
        np.max(np.abs((corners[:, 0] - o11) / d1)) / (0.5 * width),
        np.max(np.abs((corners[:, 1] - o21) / d2)) / (0.5 * width),
        np.max(np.abs((corners[:, 2] - o22) / d2)) / (0.5 * height),
    )
    if max(spans) == 0.0:
        raise ValueError("the workspace box has zero extent; nothing to fit in the image")
    camera = VirtualCamera(
        lam=lam, o11=o11, o21=o21, o22=o22, fb=1.0 / max(spans), cx=0.5 * width,
        cy=0.5 * height, R_VCl=np.eye(3) if R_VCl is None else R_VCl,
    )
    require_safe_design(camera, lo, hi, min_depth_m=min_depth_m)
    return camera
