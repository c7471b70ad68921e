import numpy as np
import pytest

from stereo_vs import trajectories as tr


def test_circle_is_the_papers_formula_without_ramp():
    t = np.linspace(0, 2, 50)
    p, _, _ = tr.circle(t, (0.0, -0.8, 0.5), 0.2, 10.0, ramp_s=0.0)
    expected = np.stack([0.2 * np.sin(10 * t), 0.2 * np.cos(10 * t) - 0.8, 0.5 + 0 * t], axis=-1)
    np.testing.assert_allclose(p, expected, atol=1e-15)


@pytest.mark.parametrize("ramp_s", [0.0, 0.7])
def test_circle_derivatives_match_finite_differences(ramp_s):
    t = np.linspace(0.05, 1.5, 40)
    h = 1e-5
    p0, v, a = tr.circle(t, (0, 0, 0), 0.3, 4.0, ramp_s)
    pp, vp, _ = tr.circle(t + h, (0, 0, 0), 0.3, 4.0, ramp_s)
    pm, vm, _ = tr.circle(t - h, (0, 0, 0), 0.3, 4.0, ramp_s)
    np.testing.assert_allclose(v, (pp - pm) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(a, (vp - vm) / (2 * h), atol=1e-5)


def test_circle_ramp_starts_at_rest_and_reaches_omega():
    _, v0, _ = tr.circle(0.0, (0, 0, 0), 0.2, 10.0, ramp_s=1.0)
    _, v1, _ = tr.circle(1.5, (0, 0, 0), 0.2, 10.0, ramp_s=1.0)
    assert np.linalg.norm(v0) == 0.0
    assert np.linalg.norm(v1) == pytest.approx(2.0)


def test_look_at_rotation_points_the_optical_axis_and_keeps_image_down():
    eye, target = np.array([1.6, -1.9, 1.1]), np.array([0.0, -0.6, 0.6])
    R = tr.look_at_rotation(eye, target)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    z = (target - eye) / np.linalg.norm(target - eye)
    np.testing.assert_allclose(R[:, 2], z, atol=1e-12)
    assert R[:, 1] @ np.array([0, 0, -1.0]) > 0  # image y points (mostly) down
    assert abs(R[2, 0]) < 1e-12  # image x stays horizontal without roll
    with pytest.raises(ValueError, match="straight up or down"):
        tr.look_at_rotation([0, 0, 2], [0, 0, 0])


def test_rig_pose_steps_and_transitions():
    R0 = np.eye(3)
    c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
    R1 = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    keys = [(0.0, R0, np.zeros(3), 0.0), (1.0, R1, np.array([0.1, 0, 0]), 0.0),
            (2.0, R0, np.zeros(3), 1.0)]
    R, p = tr.rig_pose(0.99, keys)
    np.testing.assert_allclose(R, R0)
    R, p = tr.rig_pose(1.0, keys)
    np.testing.assert_allclose(R, R1, atol=1e-12)
    np.testing.assert_allclose(p, [0.1, 0, 0])
    R, _ = tr.rig_pose(2.5, keys)  # half-way back: 10 deg
    angle = np.degrees(np.arccos((np.trace(R) - 1) / 2))
    assert angle == pytest.approx(10.0, abs=1e-9)
    R, _ = tr.rig_pose(3.5, keys)
    np.testing.assert_allclose(R, R0, atol=1e-12)


def test_random_path_is_seeded_bounded_and_starts_at_center():
    f1, ph1 = tr.random_path_coefficients(7, 3, 0.3)
    f2, ph2 = tr.random_path_coefficients(7, 3, 0.3)
    f3, _ = tr.random_path_coefficients(8, 3, 0.3)
    np.testing.assert_array_equal(f1, f2)
    assert not np.allclose(f1, f3)
    center, amp = np.array([0, -0.8, 0.5]), np.array([0.15, 0.1, 0.1])
    np.testing.assert_allclose(tr.random_path(0.0, center, amp, f1, ph1), center, atol=1e-15)
    pts = np.array([tr.random_path(t, center, amp, f1, ph1) for t in np.linspace(0, 60, 600)])
    assert np.all(np.abs(pts - center) <= 2 * amp + 1e-12)


def test_waypoints_interpolate_and_rest():
    times, pos = [0.0, 1.0], [[0, 0, 0], [1, 2, 3]]
    np.testing.assert_allclose(tr.waypoints(-1, times, pos), [0, 0, 0])
    np.testing.assert_allclose(tr.waypoints(0.5, times, pos), [0.5, 1.0, 1.5])
    np.testing.assert_allclose(tr.waypoints(5, times, pos), [1, 2, 3])


@pytest.mark.parametrize("t", [-0.1, 0.0, 0.3, 0.7, 1.2, 5.0])
def test_circle_scalar_path_equals_the_batched_one(t):
    for ramp in (0.0, 0.7):
        scalar = tr.circle(t, (0.1, -0.8, 0.5), 0.2, 4.0, ramp)
        batched = tr.circle(np.array([t]), (0.1, -0.8, 0.5), 0.2, 4.0, ramp)
        for a, b in zip(scalar, batched, strict=True):
            np.testing.assert_allclose(a, b[0], atol=1e-14)
