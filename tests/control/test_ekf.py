"""The EKF math (paper Section V-A) against independent references: SciPy's expm (Van Loan),
finite differences, OpenCV's projection, SciPy's chi-square quantiles, the information form,
and a seeded Monte-Carlo consistency check (NEES / NIS)."""

import cv2
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from stereo_vs.control import ekf
from stereo_vs.vision.projection import PinholeIntrinsics, StereoRig, project_points


def make_rig(yaw_deg=-8.0, baseline=0.3, k1=0.0):
    left = PinholeIntrinsics(600.0, 610.0, 320.0, 240.0, 640, 480, k1=k1)
    right = PinholeIntrinsics(590.0, 595.0, 315.0, 245.0, 640, 480, k1=k1)
    R_CrCl = Rotation.from_euler("yxz", [yaw_deg, 2.0, 1.0], degrees=True).as_matrix()
    return StereoRig(left, right, R_CrCl, np.array([-baseline, 0.01, 0.02]))


def van_loan(dt, q_jerk):
    """F and Q of x' = A x + G w, E[w w^T] = q_jerk I delta, from one matrix exponential."""
    n = ekf.STATE_SIZE
    A = np.zeros((n, n))
    A[ekf.POSITION, ekf.VELOCITY] = np.eye(3)
    A[ekf.VELOCITY, ekf.ACCELERATION] = np.eye(3)
    G = np.zeros((n, 3))
    G[ekf.ACCELERATION] = np.eye(3)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = G @ (q_jerk * np.eye(3)) @ G.T
    M[n:, n:] = A.T
    E = expm(M * dt)
    F = E[n:, n:].T
    return F, F @ E[:n, n:]


@pytest.mark.parametrize("dt", [1e-3, 0.03, 0.7])
def test_transition_and_process_noise_match_van_loan(dt):
    q = 850.0
    F_ref, Q_ref = van_loan(dt, q)
    np.testing.assert_allclose(ekf.transition(dt), F_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ekf.process_noise(dt, q), Q_ref, rtol=1e-9, atol=1e-14 * q)


def test_batched_transition_and_noise_match_scalar():
    dts = np.array([0.0, 1e-3, 0.02, 0.05])
    F, Q = ekf.transition(dts), ekf.process_noise(dts, 3.0)
    assert F.shape == Q.shape == (4, 9, 9)
    for k, dt in enumerate(dts):
        np.testing.assert_array_equal(F[k], ekf.transition(dt))
        np.testing.assert_allclose(Q[k], ekf.process_noise(dt, 3.0), rtol=1e-15)


def test_prediction_composes_exactly():
    """Two predictions of 10 ms and 20 ms equal one of 30 ms (the model is exact)."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=9)
    L = rng.normal(size=(9, 9))
    P = L @ L.T
    x2, P2 = ekf.predict(*ekf.predict(x, P, 0.01, 40.0), 0.02, 40.0)
    x1, P1 = ekf.predict(x, P, 0.03, 40.0)
    np.testing.assert_allclose(x2, x1, rtol=1e-12)
    np.testing.assert_allclose(P2, P1, rtol=1e-10, atol=1e-12)


def test_negative_jerk_density_is_an_error():
    with pytest.raises(ValueError, match="q_jerk"):
        ekf.process_noise(0.001, -1.0)


def test_projection_matches_opencv_and_project_points():
    rig = make_rig()
    rng = np.random.default_rng(7)
    points = rng.uniform([-0.3, -0.2, 1.0], [0.3, 0.2, 2.0], size=(20, 3))
    for camera, (K, R, t) in enumerate(ekf.camera_poses(rig)):
        intrinsics = rig.left if camera == 0 else rig.right
        ref_cv, _ = cv2.projectPoints(points, cv2.Rodrigues(R)[0], t, K, np.zeros(5))
        ref_pp, valid = project_points(intrinsics, points @ R.T + t)
        assert valid.sum() >= 15  # project_points zeroes the pixels outside the image
        ours = np.array([ekf.pinhole_projection_and_jacobian(K, R, t, p)[0] for p in points])
        np.testing.assert_allclose(ours, ref_cv.reshape(-1, 2), atol=1e-9)
        np.testing.assert_allclose(ours[valid], ref_pp[valid], atol=1e-9)


@pytest.mark.parametrize("cameras_used", [(True, True), (True, False), (False, True)])
def test_measurement_jacobian_matches_finite_differences(cameras_used):
    rig = make_rig()
    rng = np.random.default_rng(11)
    for _ in range(10):
        x = np.concatenate([rng.uniform([-0.4, -0.3, 0.8], [0.4, 0.3, 2.5]), rng.normal(size=6)])
        _, H, _ = ekf.measurement_function(x, cameras_used, rig)
        step = 1e-6
        H_fd = np.zeros_like(H)
        for i in range(ekf.STATE_SIZE):
            e = np.zeros(9)
            e[i] = step
            plus = ekf.measurement_function(x + e, cameras_used, rig)[0]
            minus = ekf.measurement_function(x - e, cameras_used, rig)[0]
            H_fd[:, i] = (plus - minus) / (2 * step)
        np.testing.assert_allclose(H, H_fd, rtol=1e-6, atol=1e-4)  # H ~ 500 px/m


@pytest.mark.parametrize("dof", [2, 4, 6])
@pytest.mark.parametrize("probability", [0.5, 0.95, 0.999, 0.9999])
def test_chi_square_quantile_matches_scipy(dof, probability):
    assert ekf.chi_square_quantile(probability, dof) == pytest.approx(
        chi2.ppf(probability, dof), rel=1e-9
    )


def test_chi_square_quantile_rejects_odd_dof():
    with pytest.raises(ValueError, match="even"):
        ekf.chi_square_quantile(0.99, 3)


def random_covariance(rng, scale):
    L = rng.normal(size=(9, 9)) * scale
    return L @ L.T + np.diag(scale**2)


def test_update_matches_information_form_and_is_joseph_stable():
    rig = make_rig()
    rng = np.random.default_rng(5)
    x = np.array([0.1, -0.05, 1.5, 0.5, 0.1, 0, 1, 0, 0])
    P = random_covariance(rng, np.array([0.01] * 3 + [0.3] * 3 + [3.0] * 3))
    z = ekf.measurement_function(x, (True, True), rig)[0] + rng.normal(scale=0.5, size=4)
    out = ekf.update(x, P, z, (True, True), rig, 0.25)
    assert out.accepted
    _, H, _ = ekf.measurement_function(x, (True, True), rig)
    P_info = np.linalg.inv(np.linalg.inv(P) + H.T @ H / 0.25)
    np.testing.assert_allclose(out.P, P_info, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(out.P, out.P.T, atol=0)
    assert ekf.covariance_is_healthy(out.P)
    nu = z - ekf.measurement_function(x, (True, True), rig)[0]
    np.testing.assert_allclose(out.innovation, nu)
    S = H @ P @ H.T + 0.25 * np.eye(4)
    assert out.nis == pytest.approx(nu @ np.linalg.solve(S, nu), rel=1e-7)


def test_outlier_is_gated_and_state_unchanged():
    rig = make_rig()
    x = np.array([0.1, -0.05, 1.5, 0, 0, 0, 0, 0, 0])
    P = np.diag([1e-6] * 3 + [0.01] * 3 + [1.0] * 3)
    z = ekf.measurement_function(x, (True, True), rig)[0]
    assert ekf.update(x, P, z + 1.0, (True, True), rig, 0.09).accepted  # ~1 px: inside the gate
    z_out = z.copy()
    z_out[0] += 50.0
    out = ekf.update(x, P, z_out, (True, True), rig, 0.09)
    assert not out.accepted
    assert out.nis > ekf.chi_square_quantile(0.999, 4)
    np.testing.assert_array_equal(out.x, x)
    np.testing.assert_array_equal(out.P, P)


def test_single_camera_update_leaves_depth_uncertain():
    """One camera constrains the two directions across its ray, not the depth along it."""
    rig = make_rig()
    x = np.array([0.2, 0.1, 1.6, 0, 0, 0, 0, 0, 0])
    P = np.diag([0.05**2] * 3 + [1.0] * 3 + [10.0] * 3)
    z = ekf.measurement_function(x, (True, False), rig)[0]
    out = ekf.update(x, P, z, (True, False), rig, 0.09)
    assert out.accepted
    ray = x[:3] / np.linalg.norm(x[:3])
    across = np.linalg.svd(np.eye(3) - np.outer(ray, ray))[0][:, :2]
    along_var = ray @ out.P[:3, :3] @ ray
    assert along_var > 0.9 * 0.05**2  # depth keeps (nearly) its prior variance
    assert np.all(np.linalg.eigvalsh(across.T @ out.P[:3, :3] @ across) < 1e-5)  # < (3 mm)^2


def test_point_behind_camera_is_not_used():
    rig = make_rig()
    x = np.array([0.0, 0.0, -1.0, 0, 0, 0, 0, 0, 0])
    P = np.eye(9)
    out = ekf.update(x, P, np.array([320.0, 240.0]), (True, False), rig, 1.0)
    assert not out.accepted and out.nis == np.inf
    assert np.all(np.isfinite(out.innovation))
    np.testing.assert_array_equal(out.x, x)


def test_covariance_health_check():
    assert ekf.covariance_is_healthy(np.eye(9))
    bad = np.eye(9)
    bad[3, 3] = -1e-3
    assert not ekf.covariance_is_healthy(bad)
    bad = np.eye(9)
    bad[0, 0] = np.nan
    assert not ekf.covariance_is_healthy(bad)
    bad = np.eye(9)
    bad[0, 1] = 0.5  # not symmetric
    assert not ekf.covariance_is_healthy(bad)


def test_initial_covariance_matches_triangulation_scatter():
    """The stereo information bound is the covariance of the triangulated point."""
    from stereo_vs.vision.triangulation import triangulate_stereo

    rig = make_rig()
    p = np.array([0.1, -0.1, 1.7])
    x0, P0 = ekf.initial_state(p, rig, 0.3**2, position_inflation=1.0)
    np.testing.assert_array_equal(x0[:3], p)
    rng = np.random.default_rng(17)
    z = ekf.measurement_function(x0, (True, True), rig)[0]
    noisy = z + rng.normal(scale=0.3, size=(4000, 4))
    tri = triangulate_stereo(rig, noisy[:, :2], noisy[:, 2:])
    assert tri.ok.all()
    scatter = np.cov(tri.p_Cl.T)
    # 4000 samples: the sample covariance is within ~5 % of the truth (2.2 sigma per entry).
    np.testing.assert_allclose(np.diag(scatter), np.diag(P0[:3, :3]), rtol=0.08)


def test_nees_and_nis_are_consistent_monte_carlo():
    """Truth drawn from the filter's own model: average NEES ~ 9, NIS ~ 4 (200 seeded runs).

    Bounds: the two-sided 99 % interval of a chi-square average over 200 runs (and over the
    last 10 frames for the NIS), widened by 5 % for the pinhole's mild non-linearity.
    """
    rig = make_rig()
    rng = np.random.default_rng(2024)
    q_jerk, dt, frames, runs, pixel_var = 0.05, 0.03, 40, 200, 0.3**2
    x0 = np.array([0.0, 0.0, 1.5, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    P0 = np.diag([0.01**2] * 3 + [0.05**2] * 3 + [0.1**2] * 3)
    F, Q = ekf.transition(dt), ekf.process_noise(dt, q_jerk)
    L_Q, L_P0 = np.linalg.cholesky(Q + 1e-30 * np.eye(9)), np.linalg.cholesky(P0)
    nees, nis = [], []
    for _ in range(runs):
        truth = x0 + L_P0 @ rng.normal(size=9)
        x, P = x0.copy(), P0.copy()
        run_nis = []
        for _ in range(frames):
            truth = F @ truth + L_Q @ rng.normal(size=9)
            x, P = ekf.predict(x, P, dt, q_jerk)
            z = ekf.measurement_function(truth, (True, True), rig)[0]
            z = z + rng.normal(scale=np.sqrt(pixel_var), size=4)
            out = ekf.update(x, P, z, (True, True), rig, pixel_var, gate_probability=1 - 1e-12)
            assert out.accepted
            x, P = out.x, out.P
            run_nis.append(out.nis)
        err = truth - x
        nees.append(err @ np.linalg.solve(P, err))
        nis.extend(run_nis[-10:])
    lo, hi = chi2.ppf([0.005, 0.995], 9 * runs) / runs
    assert 0.95 * lo < np.mean(nees) < 1.05 * hi, np.mean(nees)
    lo, hi = chi2.ppf([0.005, 0.995], 4 * len(nis)) / len(nis)
    assert 0.95 * lo < np.mean(nis) < 1.05 * hi, np.mean(nis)


def tick_history(x0, P0, t0, ticks, h, q_jerk):
    times, xs, Ps = [t0], [x0], [P0]
    for _ in range(ticks):
        x, P = ekf.predict(xs[-1], Ps[-1], h, q_jerk)
        times.append(times[-1] + h)
        xs.append(x)
        Ps.append(P)
    return ekf.History(np.array(times), np.array(xs), np.array(Ps))


def test_apply_at_capture_time_equals_filtering_in_time_order():
    """Rolling back, updating at the capture time and re-predicting equals a filter that
    had the measurement at the capture time (predict to t_c, update, predict to now)."""
    rig = make_rig()
    rng = np.random.default_rng(9)
    h, q = 1e-3, 500.0
    x0 = np.array([0.05, 0.0, 1.4, 1.0, -0.5, 0.2, 5.0, 3.0, 0.0])
    P0 = np.diag([1e-4] * 3 + [0.1] * 3 + [10.0] * 3)
    hist = tick_history(x0, P0, 0.100, 30, h, q)
    order = rng.permutation(hist.times.size)  # slot order must not matter (a ring buffer)
    shuffled = ekf.History(hist.times[order], hist.x[order], hist.P[order])
    t_c = 0.1104  # between two ticks
    truth = ekf.transition(t_c - 0.1) @ x0 + np.array([0.002, -0.001, 0.004, 0, 0, 0, 0, 0, 0])
    z = ekf.measurement_function(truth, (True, True), rig)[0]
    out = ekf.apply_at_capture_time(shuffled, t_c, z, (True, True), rig, 0.09, q)
    assert out.result.accepted
    x_ref, P_ref = ekf.predict(x0, P0, t_c - 0.1, q)
    ref = ekf.update(x_ref, P_ref, z, (True, True), rig, 0.09)
    np.testing.assert_allclose(out.result.x, ref.x, rtol=1e-9, atol=1e-12)
    newest = np.argmax(out.history.times)
    x_now, P_now = ekf.predict(ref.x, ref.P, out.history.times[newest] - t_c, q)
    np.testing.assert_allclose(out.history.x[newest], x_now, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(out.history.P[newest], P_now, rtol=1e-8, atol=1e-14)
    earlier = out.history.times < t_c
    np.testing.assert_array_equal(out.history.x[earlier], shuffled.x[earlier])


def test_apply_at_capture_time_outside_history_is_refused():
    hist = tick_history(np.r_[0, 0, 1.5, np.zeros(6)], np.eye(9) * 1e-4, 1.0, 5, 1e-3, 1.0)
    out = ekf.apply_at_capture_time(hist, 0.5, np.zeros(4), (True, True), make_rig(), 1.0, 1.0)
    assert out.result is None and out.history is hist


def test_encoder_prediction_moves_by_the_known_input():
    model = ekf.EncoderModel(position_random_walk=1e-4, velocity_std=0.02, acceleration_std=2)
    x = np.array([0.1, 0.2, 1.5, 9, 9, 9, 9, 9, 9])
    P = np.eye(9) * 1e-4
    dp, v, a = np.array([1e-3, -2e-3, 0.5e-3]), np.array([1.0, -2.0, 0.5]), np.array([3, 0, 0])
    x1, P1 = ekf.predict_with_encoders(x, P, 1e-3, dp, v, a, model)
    np.testing.assert_allclose(x1, np.r_[x[:3] + dp, v, a])
    np.testing.assert_allclose(np.diag(P1)[:3], 1e-4 + 1e-4 * 1e-3)
    np.testing.assert_allclose(np.diag(P1)[3:6], 0.02**2)
    np.testing.assert_array_equal(P1[:3, 3:], 0.0)


@pytest.mark.parametrize("camera", [0, 1])
def test_viewing_ray_is_the_unobservable_direction(camera):
    """Moving the point along the camera's viewing ray leaves its pixel unchanged."""
    rig = make_rig()
    x = np.r_[0.15, -0.1, 1.6, np.zeros(6)]
    ray = ekf.viewing_ray(x[:3], rig, camera)
    used = (camera == 0, camera == 1)
    z = ekf.measurement_function(x, used, rig)[0]
    for s in (-0.5, 0.3, 1.0):
        moved = x.copy()
        moved[:3] += s * ray
        np.testing.assert_allclose(ekf.measurement_function(moved, used, rig)[0], z, atol=1e-9)
    assert np.linalg.norm(ray) == pytest.approx(1.0)


def test_rate_restraint_is_a_kalman_update_along_the_ray_only():
    rng = np.random.default_rng(21)
    d = np.array([0.1, -0.2, 1.0])
    d /= np.linalg.norm(d)
    x = np.r_[0, 0, 1.5, rng.normal(size=3), 10 * rng.normal(size=3)]
    P = np.diag([1e-4] * 3 + [1.0] * 3 + [100.0] * 3)
    x1, P1 = ekf.restrain_rates_along(x, P, 3 * d, 0.5, 5.0)  # direction need not be unit
    H = np.zeros((2, 9))
    H[0, 3:6], H[1, 6:9] = d, d
    P_info = np.linalg.inv(np.linalg.inv(P) + H.T @ np.diag([1 / 0.25, 1 / 25.0]) @ H)
    np.testing.assert_allclose(P1, P_info, rtol=1e-9, atol=1e-12)
    # Along d the rate shrinks by the variance ratio; across d nothing changes.
    assert d @ x1[3:6] == pytest.approx(d @ x[3:6] * 0.25 / (1.0 + 0.25))
    across = np.eye(3) - np.outer(d, d)
    np.testing.assert_allclose(across @ x1[3:6], across @ x[3:6], atol=1e-12)
    np.testing.assert_allclose(x1[:3], x[:3])


def test_apply_at_capture_time_with_encoders_shifts_later_positions_only():
    """Encoder model: a correction at t_c moves every later position by the same offset and
    keeps the encoder-given velocities and accelerations of the later slots."""
    rig = make_rig()
    model = ekf.EncoderModel()
    rng = np.random.default_rng(4)
    n = 12
    times = 0.5 + 1e-3 * np.arange(n)
    xs = np.column_stack([0.01 * rng.normal(size=(n, 3)) + [0, 0, 1.5], rng.normal(size=(n, 6))])
    Ps = np.array([ekf.predict_with_encoders(xs[0], np.eye(9) * 1e-4, 1e-3, 0, 0, 0, model)[1]] * n)
    hist = ekf.History(times, xs, Ps)
    t_c = times[4]  # on a slot: no interpolation
    z = ekf.measurement_function(
        xs[4] + np.r_[0.003, -0.002, 0.01, np.zeros(6)], (True, True), rig
    )[0]
    out = ekf.apply_at_capture_time(hist, t_c, z, (True, True), rig, 0.09, 0.0, encoders=model)
    assert out.result.accepted
    shift = out.result.x[:3] - xs[4, :3]
    assert np.linalg.norm(shift) > 1e-3
    np.testing.assert_allclose(out.history.x[4:, :3], xs[4:, :3] + shift, atol=1e-12)
    np.testing.assert_array_equal(out.history.x[4:, 3:], xs[4:, 3:])
    np.testing.assert_array_equal(out.history.x[:4], xs[:4])
    later_var = np.diag(out.history.P[-1])[:3] - np.diag(out.result.P)[:3]
    np.testing.assert_allclose(later_var, model.position_random_walk * (times[-1] - t_c), rtol=1e-9)
