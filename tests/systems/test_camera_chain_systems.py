"""Tests of the camera-chain LeafSystems: ports, rates, and values against independent references.

References: Drake's RigidTransform for the camera poses and ``project_points`` (itself tested
against OpenCV) for the cameras; the true point for the triangulator; the math functions
and finite differences for the virtual camera and the visual Jacobian; the true rotation
for the orientation estimator; finite differences and Drake's bias acceleration for the
kinematics.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from stereo_vs import measurement
from stereo_vs.systems.end_effector_kinematics import EndEffectorKinematics
from stereo_vs.systems.orientation_estimator import (
    STATUS_POINTS,
    STATUS_REASON,
    STATUS_RESTARTS,
    STATUS_VALID,
    OrientationEstimator,
    OrientationReason,
)
from stereo_vs.systems.stereo_cameras import PinholeStereoCameras
from stereo_vs.systems.triangulator import StereoTriangulator
from stereo_vs.systems.virtual_camera import VirtualCompositeCamera
from stereo_vs.systems.visual_jacobian import VisualJacobian
from stereo_vs.vision import projection
from stereo_vs.vision import virtual_camera as vc

PERIOD_S = 0.030


def make_rig(focal_scale: float = 1.0) -> projection.StereoRig:
    """A 0.2 m baseline rig, right camera toed in by 3 degrees, 640x480 images."""
    left = projection.PinholeIntrinsics(800.0 * focal_scale, 805.0 * focal_scale, 320.0, 240.0,
                                        640, 480, k1=-0.05, k2=0.01)
    right = projection.PinholeIntrinsics(810.0 * focal_scale, 808.0 * focal_scale, 318.0, 242.0,
                                         640, 480, k1=-0.04, k2=0.0)
    R_CrCl = RotationMatrix.MakeYRotation(np.radians(-3.0)).matrix()
    return projection.StereoRig(left, right, R_CrCl, np.array([-0.2, 0.0, 0.01]))


X_WCl_DEFAULT = RigidTransform(RollPitchYaw(np.radians([-100.0, 5.0, 10.0])), [0.1, -2.0, 0.8])


def point_in_view(X_WCl: RigidTransform, depth_m: float = 1.5, offset=(0.05, -0.03)) -> np.ndarray:
    """A world point ``depth_m`` in front of the left camera, near the rig's centre line."""
    return X_WCl.multiply(np.array([offset[0] + 0.1, offset[1], depth_m]))


def reference_pixels(rig, X_WCl: RigidTransform, p_W):
    """Expected pixels by Drake's transforms and project_points: ((2, 2), (2,) bool)."""
    p_Cl = X_WCl.inverse().multiply(np.asarray(p_W, float))
    X_CrCl = RigidTransform(RotationMatrix(rig.R_CrCl), rig.p_CrCl)
    p_Cr = X_CrCl.multiply(p_Cl)
    out, ok = [], []
    for intrinsics, p_C in ((rig.left, p_Cl), (rig.right, p_Cr)):
        px, valid = projection.project_points(intrinsics, p_C)
        out.append(px)
        ok.append(bool(valid))
    return np.array(out), np.array(ok)


def run_cameras(cameras, p_W_by_marker: dict, t_final: float, X_WCl=X_WCl_DEFAULT):
    """Runs the camera system alone with fixed inputs; returns (simulator, context)."""
    simulator = Simulator(cameras)
    context = simulator.get_mutable_context()
    for marker, p_W in p_W_by_marker.items():
        cameras.GetInputPort(f"p_W_{marker}").FixValue(context, np.asarray(p_W, float))
    cameras.GetInputPort("X_WCl").FixValue(context, X_WCl)
    simulator.AdvanceTo(t_final)
    return simulator, context


def stereo(cameras, context, marker="end_effector"):
    return cameras.GetOutputPort(measurement.port_name(marker)).Eval(context)


# ---------------------------------------------------------------- ports, sizes and rates


def port_table(system):
    inputs = {
        system.get_input_port(i).get_name(): system.get_input_port(i).size()
        for i in range(system.num_input_ports())
    }
    outputs = {
        system.get_output_port(i).get_name(): system.get_output_port(i).size()
        for i in range(system.num_output_ports())
    }
    return inputs, outputs


def test_camera_ports_and_rates():
    cameras = PinholeStereoCameras(make_rig())
    inputs, outputs = port_table(cameras)
    assert set(inputs) == {"p_W_target", "p_W_end_effector", "X_WCl"}
    assert inputs["p_W_target"] == inputs["p_W_end_effector"] == 3
    assert outputs == {"target_stereo_pixels": 8, "end_effector_stereo_pixels": 8}
    timing = cameras.GetUniquePeriodicDiscreteUpdateAttribute()
    assert timing.period_sec() == pytest.approx(PERIOD_S)
    assert timing.offset_sec() == 0.0
    # With latency there are two timings (capture at 0, publish at the latency).
    delayed = PinholeStereoCameras(make_rig(), latency_s=0.012)
    assert delayed.GetUniquePeriodicDiscreteUpdateAttribute() is None
    assert (delayed.period_s, delayed.latency_s) == (PERIOD_S, 0.012)


@pytest.mark.parametrize("latency_s", [-0.001, PERIOD_S, 0.05])
def test_camera_rejects_bad_latency(latency_s):
    with pytest.raises(ValueError, match="latency_s"):
        PinholeStereoCameras(make_rig(), latency_s=latency_s)


def test_camera_rejects_unknown_marker():
    with pytest.raises(ValueError, match="unknown marker"):
        PinholeStereoCameras(make_rig(), markers=("target", "elbow"))


def test_stateless_system_ports():
    camera = make_virtual_camera()
    triangulator = StereoTriangulator(make_rig(), marker="target")
    assert port_table(triangulator) == (
        {"target_stereo_pixels": 8},
        {"p_Cl": 3, "triangulation_status": 3},
    )
    virtual = VirtualCompositeCamera(camera)
    assert port_table(virtual) == (
        {"p_Cl": 3, "v_Cl": 3, "a_Cl": 3},
        {"X_V": 3, "Xdot_V": 3, "X_s": 3, "Xdot_s": 3, "Xddot_s": 3},
    )
    jacobian = VisualJacobian(camera, n_joints=4)
    assert port_table(jacobian) == (
        {"X_V": 3, "Xdot_V": 3, "R_ClB": 9, "Jq_BP": 12, "Jqdot_BP": 12},
        {"J_img": 9, "J_s": 12, "Jdot_s": 12},
    )
    for system in (triangulator, virtual, jacobian):
        assert system.GetUniquePeriodicDiscreteUpdateAttribute() is None
        assert system.num_discrete_state_groups() == 0
        assert system.HasAnyDirectFeedthrough()


def test_orientation_estimator_ports_and_rate():
    estimator = OrientationEstimator()
    assert port_table(estimator) == (
        {"p_BP": 3, "p_Cl_end_effector": 3, "triangulation_status": 3},
        {"R_ClB": 9, "orientation_status": 5, "A_ClB": 9},
    )
    timing = estimator.GetUniquePeriodicDiscreteUpdateAttribute()
    assert timing.period_sec() == pytest.approx(0.001)  # the controller's tick
    assert timing.offset_sec() == 0.0  # on the controller's grid
    assert not estimator.HasAnyDirectFeedthrough()  # state output ports only


# ---------------------------------------------------------------- cameras


def test_cameras_match_projection_without_noise():
    rig = make_rig()
    p_target = point_in_view(X_WCl_DEFAULT, 1.2, (-0.2, 0.1))
    p_ee = point_in_view(X_WCl_DEFAULT, 1.8, (0.3, -0.2))
    cameras = PinholeStereoCameras(rig)
    _, context = run_cameras(cameras, {"target": p_target, "end_effector": p_ee}, 0.031)
    for marker, p_W in (("target", p_target), ("end_effector", p_ee)):
        pixels, valid, capture_time = measurement.unpack(stereo(cameras, context, marker))
        expected, expected_valid = reference_pixels(rig, X_WCl_DEFAULT, p_W)
        assert np.all(expected_valid) and np.all(valid)
        np.testing.assert_allclose(pixels, expected, atol=1e-9)
        np.testing.assert_allclose(capture_time, [PERIOD_S, PERIOD_S])


def capture_stream(seed, noise, dropout=0.0, n_captures=1, p_W=None):
    """Published end-effector measurements of ``n_captures`` consecutive captures."""
    cameras = PinholeStereoCameras(
        make_rig(), pixel_noise_std_px=noise, dropout_probability=dropout, seed=seed
    )
    p_W = point_in_view(X_WCl_DEFAULT) if p_W is None else p_W
    simulator, context = run_cameras(cameras, {"target": p_W, "end_effector": p_W}, 0.0)
    out = []
    for k in range(n_captures):
        simulator.AdvanceTo(k * PERIOD_S + 1e-4)
        out.append(stereo(cameras, context).copy())
    return np.array(out)


def test_camera_noise_is_seeded_and_has_the_stated_std():
    noise = 0.5
    a = capture_stream(seed=7, noise=noise, n_captures=150)
    b = capture_stream(seed=7, noise=noise, n_captures=150)
    c = capture_stream(seed=8, noise=noise, n_captures=150)
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a[:, [0, 1, 4, 5]] - c[:, [0, 1, 4, 5]])) > 0.1
    expected, _ = reference_pixels(make_rig(), X_WCl_DEFAULT, point_in_view(X_WCl_DEFAULT))
    errors = np.concatenate([a[:, 0:2] - expected[0], a[:, 4:6] - expected[1]]).ravel()
    # 600 samples: the std estimate is within ~3 % (1 sigma); allow 12 %.
    assert np.std(errors) == pytest.approx(noise, rel=0.12)
    assert abs(np.mean(errors)) < 4 * noise / np.sqrt(errors.size)
    # Noise changes from capture to capture.
    assert np.unique(a[:, 0]).size == a.shape[0]


def test_camera_dropouts():
    stream = capture_stream(seed=3, noise=0.0, dropout=0.3, n_captures=300)
    valid = stream[:, [2, 6]]
    # 600 Bernoulli(0.7) draws: std of the fraction ~0.019; allow 0.06.
    assert np.mean(valid) == pytest.approx(0.7, abs=0.06)
    assert np.all(stream[:, [0, 1]][valid[:, 0] == 0] == 0.0)
    assert np.all(stream[:, [4, 5]][valid[:, 1] == 0] == 0.0)
    all_dropped = capture_stream(seed=3, noise=0.0, dropout=1.0, n_captures=5)
    assert np.all(all_dropped[:, [0, 1, 2, 4, 5, 6]] == 0.0)


@pytest.mark.parametrize(
    "p_Cl, expected_valid",
    [
        ((0.1, 0.0, -1.0), (False, False)),  # behind both cameras
        ((0.1, 0.0, 0.0), (False, False)),  # on the left camera's focal plane
        ((3.0, 0.0, 1.0), (False, False)),  # far outside both images
        ((-0.35, 0.0, 1.0), (True, False)),  # in the left image, left of the right one
    ],
)
def test_camera_field_of_view(p_Cl, expected_valid):
    rig = make_rig()
    p_W = X_WCl_DEFAULT.multiply(np.asarray(p_Cl, float))
    _, ref_valid = reference_pixels(rig, X_WCl_DEFAULT, p_W)
    np.testing.assert_array_equal(ref_valid, expected_valid)  # the case is what it claims
    cameras = PinholeStereoCameras(rig, pixel_noise_std_px=0.3)
    _, context = run_cameras(cameras, {"target": p_W, "end_effector": p_W}, 0.001)
    value = stereo(cameras, context)
    assert np.all(np.isfinite(value))
    _, valid, _ = measurement.unpack(value)
    np.testing.assert_array_equal(valid, expected_valid)
    for k, ok in enumerate(expected_valid):
        if not ok:
            assert value[4 * k] == value[4 * k + 1] == 0.0


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_camera_non_finite_world_point_is_invalid_not_nan(bad):
    cameras = PinholeStereoCameras(make_rig(), pixel_noise_std_px=0.3)
    good = point_in_view(X_WCl_DEFAULT)
    _, context = run_cameras(
        cameras, {"target": [0.0, bad, 1.0], "end_effector": good}, 0.001
    )
    target = stereo(cameras, context, "target")
    assert np.all(np.isfinite(target))
    assert target[2] == target[6] == 0.0
    assert np.all(measurement.unpack(stereo(cameras, context))[1])  # the other marker is fine


def test_camera_latency_delays_publication_and_keeps_capture_time():
    latency = 0.012
    rig = make_rig()
    cameras = PinholeStereoCameras(rig, latency_s=latency)
    p_a = point_in_view(X_WCl_DEFAULT, 1.5, (0.0, 0.0))
    p_b = point_in_view(X_WCl_DEFAULT, 1.5, (0.2, 0.1))
    simulator, context = run_cameras(cameras, {"target": p_a, "end_effector": p_a}, 0.0)
    simulator.AdvanceTo(latency - 1e-4)
    assert np.all(measurement.unpack(stereo(cameras, context))[1] == 0)  # not yet published
    simulator.AdvanceTo(latency + 1e-4)
    pixels, valid, capture_time = measurement.unpack(stereo(cameras, context))
    assert np.all(valid)
    np.testing.assert_allclose(capture_time, 0.0)
    np.testing.assert_allclose(pixels, reference_pixels(rig, X_WCl_DEFAULT, p_a)[0], atol=1e-9)
    # Move the point between a capture (t = 0.03) and its publication (t = 0.042).
    simulator.AdvanceTo(PERIOD_S + 1e-4)
    cameras.GetInputPort("p_W_end_effector").FixValue(context, p_b)
    simulator.AdvanceTo(PERIOD_S + latency - 1e-4)
    np.testing.assert_allclose(measurement.unpack(stereo(cameras, context))[2], 0.0)
    simulator.AdvanceTo(PERIOD_S + latency + 1e-4)
    pixels, _, capture_time = measurement.unpack(stereo(cameras, context))
    np.testing.assert_allclose(capture_time, PERIOD_S)
    np.testing.assert_allclose(pixels, reference_pixels(rig, X_WCl_DEFAULT, p_a)[0], atol=1e-9)
    simulator.AdvanceTo(2 * PERIOD_S + latency + 1e-4)
    pixels, _, capture_time = measurement.unpack(stereo(cameras, context))
    np.testing.assert_allclose(capture_time, 2 * PERIOD_S)
    np.testing.assert_allclose(pixels, reference_pixels(rig, X_WCl_DEFAULT, p_b)[0], atol=1e-9)


# ---------------------------------------------------------------- triangulator


def triangulate(triangulator, value):
    context = triangulator.CreateDefaultContext()
    triangulator.get_input_port().FixValue(context, value)
    p_Cl = triangulator.GetOutputPort("p_Cl").Eval(context)
    status = triangulator.GetOutputPort("triangulation_status").Eval(context)
    return p_Cl, status


def test_triangulator_is_exact_without_noise():
    rig = make_rig()
    builder = DiagramBuilder()
    cameras = builder.AddSystem(PinholeStereoCameras(rig))
    triangulator = builder.AddSystem(StereoTriangulator(rig, max_reprojection_error_px=1.0))
    builder.Connect(
        cameras.GetOutputPort("end_effector_stereo_pixels"), triangulator.get_input_port()
    )
    builder.ExportInput(cameras.GetInputPort("p_W_end_effector"), "p_W")
    builder.ExportInput(cameras.GetInputPort("p_W_target"), "p_W_target")
    builder.ExportInput(cameras.GetInputPort("X_WCl"), "X_WCl")
    diagram = builder.Build()
    rng = np.random.default_rng(11)
    for k in range(5):
        p_Cl_true = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(1, 2)])
        p_W = X_WCl_DEFAULT.multiply(p_Cl_true)
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        diagram.GetInputPort("p_W").FixValue(context, p_W)
        diagram.GetInputPort("p_W_target").FixValue(context, p_W)
        diagram.GetInputPort("X_WCl").FixValue(context, X_WCl_DEFAULT)
        simulator.AdvanceTo((k + 1) * PERIOD_S + 1e-4)
        tri_context = triangulator.GetMyContextFromRoot(context)
        p_Cl = triangulator.GetOutputPort("p_Cl").Eval(tri_context)
        status = triangulator.GetOutputPort("triangulation_status").Eval(tri_context)
        np.testing.assert_allclose(p_Cl, p_Cl_true, atol=1e-8)
        assert status[0] == 1.0 and status[1] < 1e-6
        assert status[2] == pytest.approx((k + 1) * PERIOD_S)


def test_triangulator_needs_both_cameras():
    rig = make_rig()
    triangulator = StereoTriangulator(rig)
    expected, _ = reference_pixels(rig, X_WCl_DEFAULT, point_in_view(X_WCl_DEFAULT))
    value = measurement.pack(expected[0], True, 0.09, expected[1], False, 0.09)
    p_Cl, status = triangulate(triangulator, value)
    np.testing.assert_array_equal(p_Cl, 0.0)
    np.testing.assert_array_equal(status, [0.0, 0.0, 0.09])


def test_triangulator_rejects_inconsistent_pixels():
    rig = make_rig()
    triangulator = StereoTriangulator(rig, max_reprojection_error_px=2.0)
    expected, _ = reference_pixels(rig, X_WCl_DEFAULT, point_in_view(X_WCl_DEFAULT))
    # A 30 px vertical disagreement cannot come from one point.
    value = measurement.pack(expected[0], True, 0.0, expected[1] + [0.0, 30.0], True, 0.0)
    p_Cl, status = triangulate(triangulator, value)
    np.testing.assert_array_equal(p_Cl, 0.0)
    assert status[0] == 0.0
    assert status[1] > 2.0 and np.isfinite(status[1])


def test_triangulator_nan_input_is_invalid_not_nan():
    triangulator = StereoTriangulator(make_rig())
    value = np.array([np.nan, 1.0, 1.0, 0.0, 2.0, 3.0, 1.0, 0.0])
    p_Cl, status = triangulate(triangulator, value)
    assert np.all(np.isfinite(p_Cl)) and np.all(np.isfinite(status))
    assert status[0] == 0.0


# ---------------------------------------------------------------- virtual camera


def make_virtual_camera() -> vc.VirtualCamera:
    """A virtual camera that is safe over the test trajectories below (checked in a test)."""
    R_VCl = RotationMatrix(RollPitchYaw(np.radians([4.0, -3.0, 6.0]))).matrix()
    return vc.VirtualCamera(lam=2.5, o11=0.4, o21=0.4, o22=1.4, fb=600.0, cx=320.0, cy=240.0,
                            R_VCl=R_VCl)


def point_trajectory(t):
    """A smooth point in Cl: (p, v, a) [m, m/s, m/s^2], analytic derivatives."""
    w = np.array([1.3, 0.7, 1.9])
    amp = np.array([0.25, 0.15, 0.2])
    phase = np.array([0.1, 0.5, -0.3])
    p0 = np.array([0.05, -0.02, 1.5])
    s = np.sin(w * t + phase)
    c = np.cos(w * t + phase)
    return p0 + amp * s, amp * w * c, -amp * w * w * s


def eval_virtual(system, context, t):
    p, v, a = point_trajectory(t)
    for name, value in (("p_Cl", p), ("v_Cl", v), ("a_Cl", a)):
        system.GetInputPort(name).FixValue(context, value)
    return {
        name: system.GetOutputPort(name).Eval(context).copy()
        for name in ("X_V", "Xdot_V", "X_s", "Xdot_s", "Xddot_s")
    }


def test_virtual_camera_design_is_safe_for_the_tests():
    camera = make_virtual_camera()
    X_V = vc.reorient(camera.R_VCl, np.array([point_trajectory(t)[0] for t in
                                              np.linspace(0, 6, 200)]))
    vc.require_safe_design(camera, X_V.min(axis=0) - 0.05, X_V.max(axis=0) + 0.05)


def test_virtual_camera_equals_the_math():
    camera = make_virtual_camera()
    system = VirtualCompositeCamera(camera)
    context = system.CreateDefaultContext()
    for t in (0.0, 0.4, 1.7):
        out = eval_virtual(system, context, t)
        p, v, _ = point_trajectory(t)
        X_V = camera.R_VCl @ p
        np.testing.assert_allclose(out["X_V"], X_V, atol=1e-15)
        np.testing.assert_allclose(out["Xdot_V"], camera.R_VCl @ v, atol=1e-15)
        np.testing.assert_allclose(out["X_s"], vc.virtual_project(camera, X_V), atol=1e-12)
        np.testing.assert_allclose(
            out["Xdot_s"], vc.J_alpha(camera, X_V) @ camera.R_VCl @ v, atol=1e-12
        )


def test_virtual_camera_rates_match_finite_differences():
    system = VirtualCompositeCamera(make_virtual_camera())
    context = system.CreateDefaultContext()
    h = 1e-4
    for t in (0.2, 1.1, 2.9):
        before, now, after = (eval_virtual(system, context, t + d) for d in (-h, 0.0, h))
        Xdot_fd = (after["X_s"] - before["X_s"]) / (2 * h)
        Xddot_fd = (after["X_s"] - 2 * now["X_s"] + before["X_s"]) / h**2
        # X_s ~ 1e2 px with rates ~1e2 px/s: central differences are good to ~1e-5 px/s and
        # the second difference to ~1e-3 px/s^2 (rounding 1e-13 / h^2).
        np.testing.assert_allclose(now["Xdot_s"], Xdot_fd, rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(now["Xddot_s"], Xddot_fd, rtol=1e-4, atol=5e-3)
        assert np.linalg.norm(now["Xddot_s"]) > 1.0  # the check is not trivially zero


# ---------------------------------------------------------------- visual Jacobian

N_JOINTS = 3


def jacobian_trajectory(t):
    """A smooth 3 x n Jq(t) [m/rad] and its analytic rate."""
    J0 = np.array([[0.3, -0.1, 0.2], [0.05, 0.4, -0.2], [-0.1, 0.2, 0.35]])
    J1 = np.array([[0.1, 0.05, -0.02], [0.0, -0.08, 0.1], [0.07, 0.0, 0.04]])
    return J0 + J1 * np.sin(1.7 * t), J1 * 1.7 * np.cos(1.7 * t)


R_CLB_TRUE = RotationMatrix(RollPitchYaw(np.radians([-95.0, 8.0, 30.0]))).matrix()


def eval_jacobian(system, context, camera, t):
    p, v, _ = point_trajectory(t)
    Jq, Jqdot = jacobian_trajectory(t)
    inputs = {
        "X_V": camera.R_VCl @ p,
        "Xdot_V": camera.R_VCl @ v,
        "R_ClB": R_CLB_TRUE.reshape(9),
        "Jq_BP": Jq.reshape(-1),
        "Jqdot_BP": Jqdot.reshape(-1),
    }
    for name, value in inputs.items():
        system.GetInputPort(name).FixValue(context, value)
    J_img = system.GetOutputPort("J_img").Eval(context).reshape(3, 3)
    J_s = system.GetOutputPort("J_s").Eval(context).reshape(3, N_JOINTS)
    Jdot_s = system.GetOutputPort("Jdot_s").Eval(context).reshape(3, N_JOINTS)
    return inputs, J_img, J_s, Jdot_s


def test_visual_jacobian_equals_the_math():
    camera = make_virtual_camera()
    system = VisualJacobian(camera, n_joints=N_JOINTS)
    context = system.CreateDefaultContext()
    inputs, J_img, J_s, _ = eval_jacobian(system, context, camera, 0.6)
    np.testing.assert_allclose(J_img, vc.J_img(camera, inputs["X_V"], R_CLB_TRUE), atol=1e-12)
    Jq = inputs["Jq_BP"].reshape(3, N_JOINTS)
    np.testing.assert_allclose(J_s, vc.J_s(camera, inputs["X_V"], R_CLB_TRUE, Jq), atol=1e-12)
    # Row-major transport: J_s = J_img Jq entry by entry.
    np.testing.assert_allclose(J_s, J_img @ Jq, atol=1e-10)


def test_visual_jacobian_rate_matches_finite_difference():
    camera = make_virtual_camera()
    system = VisualJacobian(camera, n_joints=N_JOINTS)
    context = system.CreateDefaultContext()
    h = 1e-5
    for t in (0.3, 1.4, 2.2):
        _, _, J_minus, _ = eval_jacobian(system, context, camera, t - h)
        _, _, J_plus, _ = eval_jacobian(system, context, camera, t + h)
        _, _, _, Jdot_s = eval_jacobian(system, context, camera, t)
        # |J_s| ~ 1e2 px/rad: the central difference is good to ~1e-6.
        np.testing.assert_allclose(Jdot_s, (J_plus - J_minus) / (2 * h), rtol=1e-6, atol=1e-5)
        assert np.linalg.norm(Jdot_s) > 1.0


# ---------------------------------------------------------------- end-effector kinematics

# (parent, origin xyz, axis) of the four revolute joints: a TX90-like shoulder/elbow/wrist.
FOUR_LINK_JOINTS = (
    ("base", "0 0 0.4", "0 0 1"),
    ("l1", "0.05 0 0", "0 1 0"),
    ("l2", "0 0.05 0.42", "0 1 0"),
    ("l3", "0 0 0.4", "0 0 1"),
)


def four_link_urdf() -> str:
    inertia = '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>'
    parts = ['<?xml version="1.0"?>\n<robot name="four_link">\n  <link name="base"/>']
    for k, (parent, xyz, axis) in enumerate(FOUR_LINK_JOINTS, start=1):
        parts.append(
            f'  <link name="l{k}"><inertial><mass value="1"/>{inertia}</inertial></link>\n'
            f'  <joint name="j{k}" type="revolute"><parent link="{parent}"/>'
            f'<child link="l{k}"/><origin xyz="{xyz}"/><axis xyz="{axis}"/>'
            '<limit lower="-3" upper="3" effort="100" velocity="5"/></joint>'
        )
    return "\n".join(parts) + "\n</robot>\n"


P_EP = np.array([0.03, 0.02, 0.1])  # the marker, off the last joint's axis [m]


def make_kinematics(servoed=(0, 1, 2)):
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(four_link_urdf(), "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    plant.Finalize()
    return plant, EndEffectorKinematics(plant, plant.GetFrameByName("l4"), P_EP, servoed)


def joint_trajectory(t):
    """q(t), qdot(t), qddot(t) of all four joints [rad, rad/s, rad/s^2]."""
    w = np.array([1.1, 1.6, 0.9, 2.3])
    amp = np.array([0.8, 0.5, 0.7, 0.6])
    q0 = np.array([0.2, 0.4, -0.9, 0.3])
    return q0 + amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w * w * np.sin(w * t)


def eval_kinematics(system, context, q, v):
    system.GetInputPort("q").FixValue(context, q)
    system.GetInputPort("v").FixValue(context, v)
    n = system.GetOutputPort("Jq_BP").size() // 3
    return {
        "p_BP": system.GetOutputPort("p_BP").Eval(context).copy(),
        "v_BP": system.GetOutputPort("v_BP").Eval(context).copy(),
        "Jq_BP": system.GetOutputPort("Jq_BP").Eval(context).reshape(3, n).copy(),
        "Jqdot_BP": system.GetOutputPort("Jqdot_BP").Eval(context).reshape(3, n).copy(),
        "Jqdot_v_BP": system.GetOutputPort("Jqdot_v_BP").Eval(context).copy(),
    }


def test_kinematics_ports():
    plant, system = make_kinematics()
    assert port_table(system) == (
        {"q": 4, "v": 4},
        {"p_BP": 3, "v_BP": 3, "Jq_BP": 9, "Jqdot_BP": 9, "Jqdot_v_BP": 3},
    )
    assert system.GetUniquePeriodicDiscreteUpdateAttribute() is None
    with pytest.raises(ValueError, match="servoed"):
        EndEffectorKinematics(plant, plant.GetFrameByName("l4"), P_EP, (0, 4))


def test_kinematics_against_finite_differences():
    _, system = make_kinematics()
    context = system.CreateDefaultContext()
    h = 1e-6
    for t in (0.3, 1.2):
        q, qdot, qddot = joint_trajectory(t)
        out = eval_kinematics(system, context, q, qdot)
        # Jacobian columns: d p_BP / d q_k of the servoed joints.
        for k in range(3):
            dq = np.zeros(4)
            dq[k] = h
            fd = (eval_kinematics(system, context, q + dq, qdot)["p_BP"]
                  - eval_kinematics(system, context, q - dq, qdot)["p_BP"]) / (2 * h)
            np.testing.assert_allclose(out["Jq_BP"][:, k], fd, atol=1e-8)
        # v_BP = d/dt p_BP(q(t)).
        p_plus = eval_kinematics(system, context, *joint_trajectory(t + h)[:2])["p_BP"]
        p_minus = eval_kinematics(system, context, *joint_trajectory(t - h)[:2])["p_BP"]
        np.testing.assert_allclose(out["v_BP"], (p_plus - p_minus) / (2 * h), atol=1e-8)
        # Jqdot_BP = d/dt Jq_BP(q(t)), by a time difference (joint 4 moves too).
        hj = 1e-5
        J_plus = eval_kinematics(system, context, *joint_trajectory(t + hj)[:2])["Jq_BP"]
        J_minus = eval_kinematics(system, context, *joint_trajectory(t - hj)[:2])["Jq_BP"]
        np.testing.assert_allclose(out["Jqdot_BP"], (J_plus - J_minus) / (2 * hj), atol=1e-8)
        assert np.linalg.norm(out["Jqdot_BP"]) > 0.1
        # The acceleration of P: a = J qddot + Jdot qdot, against a difference of v_BP.
        v_plus = eval_kinematics(system, context, *joint_trajectory(t + hj)[:2])["v_BP"]
        v_minus = eval_kinematics(system, context, *joint_trajectory(t - hj)[:2])["v_BP"]
        _, system_all = make_kinematics(servoed=(0, 1, 2, 3))
        context_all = system_all.CreateDefaultContext()
        full = eval_kinematics(system_all, context_all, q, qdot)
        np.testing.assert_allclose(
            full["Jq_BP"] @ qddot + full["Jqdot_v_BP"], (v_plus - v_minus) / (2 * hj), atol=1e-7
        )


def test_kinematics_directional_rate_equals_drake_bias_when_only_servoed_joints_move():
    _, system = make_kinematics()
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(5)
    for _ in range(3):
        q = rng.uniform(-1.5, 1.5, 4)
        v = np.append(rng.uniform(-2.0, 2.0, 3), 0.0)
        out = eval_kinematics(system, context, q, v)
        np.testing.assert_allclose(out["Jqdot_BP"] @ v[:3], out["Jqdot_v_BP"], atol=1e-9)
        assert np.linalg.norm(out["Jqdot_v_BP"]) > 0.1
    # At rest the rate is exactly zero.
    out = eval_kinematics(system, context, q, np.zeros(4))
    assert np.all(out["Jqdot_BP"] == 0.0)


# ---------------------------------------------------------------- orientation estimator

P_CLB_TRUE = np.array([0.1, -0.3, 1.6])


def lissajous_B(t):
    """A non-planar 3D Lissajous path in the base frame, inside a 0.4 m box [m]."""
    return np.array([0.2 * np.sin(3.0 * t), -0.8 + 0.2 * np.sin(4.0 * t + 0.5),
                     0.5 + 0.2 * np.sin(5.0 * t + 1.0)])


class EstimatorDriver:
    """Feeds an OrientationEstimator pair by pair through its own periodic update."""

    def __init__(self, estimator):
        self.estimator = estimator
        self.context = estimator.CreateDefaultContext()
        self.k = 0

    def step(self, p_B, p_Cl, valid=1.0, capture_time=None, advance=True):
        t = self.k * PERIOD_S if capture_time is None else capture_time
        self.context.SetTime(t + 0.001)
        self.estimator.GetInputPort("p_BP").FixValue(self.context, p_B)
        self.estimator.GetInputPort("p_Cl_end_effector").FixValue(self.context, p_Cl)
        self.estimator.GetInputPort("triangulation_status").FixValue(
            self.context, [valid, 0.1, t]
        )
        update = self.estimator.EvalUniquePeriodicDiscreteUpdate(self.context)
        self.context.SetDiscreteState(update)
        if advance:
            self.k += 1
        return self.R(), self.status()

    def R(self):
        return self.estimator.GetOutputPort("R_ClB").Eval(self.context).reshape(3, 3)

    def status(self):
        return self.estimator.GetOutputPort("orientation_status").Eval(self.context).copy()


def angle_deg(R_a, R_b) -> float:
    return float(np.degrees(RotationMatrix(R_a.T @ R_b).ToAngleAxis().angle()))


def feed_lissajous(driver, R_ClB, n, noise_m=0.001, seed=0, t0=0.0):
    rng = np.random.default_rng(seed)
    for k in range(n):
        p_B = lissajous_B(t0 + k * PERIOD_S)
        p_Cl = R_ClB @ p_B + P_CLB_TRUE + rng.normal(0.0, noise_m, 3)
        R, status = driver.step(p_B, p_Cl)
    return R, status


def test_orientation_estimator_converges_from_a_moving_point():
    prior = RotationMatrix(RollPitchYaw(np.radians([-80.0, 0.0, 10.0]))).matrix()
    driver = EstimatorDriver(OrientationEstimator(window_size=30, prior_R_ClB=prior))
    R, status = driver.R(), driver.status()
    np.testing.assert_allclose(R, prior)
    assert status[STATUS_VALID] == 0 and status[STATUS_REASON] == OrientationReason.NO_DATA
    R, status = feed_lissajous(driver, R_CLB_TRUE, 5)
    assert status[STATUS_REASON] == OrientationReason.TOO_FEW_POINTS
    np.testing.assert_allclose(R, prior)
    R, status = feed_lissajous(driver, R_CLB_TRUE, 60, t0=5 * PERIOD_S)
    assert status[STATUS_VALID] == 1 and status[STATUS_REASON] == OrientationReason.OK
    assert status[STATUS_POINTS] == 30 and status[STATUS_RESTARTS] == 0
    # 1 mm noise over a 0.4 m box: the angle error is a few hundredths of a degree.
    assert angle_deg(R, R_CLB_TRUE) < 0.3
    assert status[1] == pytest.approx(np.sqrt(3) * 0.001, rel=0.4)  # residual rms ~ noise


def test_orientation_estimator_keeps_the_prior_on_collinear_points():
    prior = RotationMatrix(RollPitchYaw(np.radians([-80.0, 0.0, 10.0]))).matrix()
    driver = EstimatorDriver(OrientationEstimator(prior_R_ClB=prior))
    direction = np.array([0.6, -0.3, 0.74]) / np.linalg.norm([0.6, -0.3, 0.74])
    for k in range(20):
        p_B = np.array([0.0, -0.8, 0.5]) + direction * 0.2 * np.sin(0.5 * k)
        R, status = driver.step(p_B, R_CLB_TRUE @ p_B + P_CLB_TRUE)
    np.testing.assert_allclose(R, prior)
    assert status[STATUS_VALID] == 0
    assert status[STATUS_REASON] == OrientationReason.DEGENERATE
    assert status[STATUS_POINTS] == 20


def test_orientation_estimator_ignores_invalid_and_repeated_samples():
    driver = EstimatorDriver(OrientationEstimator())
    feed_lissajous(driver, R_CLB_TRUE, 10)
    before = driver.status()
    # The same capture time again, and an invalid sample far off: nothing changes.
    driver.step(np.zeros(3), np.ones(3), capture_time=(driver.k - 1) * PERIOD_S, advance=False)
    driver.step(np.zeros(3), np.ones(3), valid=0.0)
    np.testing.assert_array_equal(driver.status(), before)


def test_orientation_estimator_restarts_when_the_rig_moves():
    driver = EstimatorDriver(OrientationEstimator(residual_jump_m=0.02, jumps_to_restart=3))
    R, _ = feed_lissajous(driver, R_CLB_TRUE, 40)
    assert angle_deg(R, R_CLB_TRUE) < 0.3
    # A single outlier is set aside and forgotten: no restart.
    p_B = lissajous_B(driver.k * PERIOD_S)
    _, status = driver.step(p_B, R_CLB_TRUE @ p_B + P_CLB_TRUE + [0.1, 0.0, 0.0])
    assert status[STATUS_REASON] == OrientationReason.JUMP_SUSPECTED and status[STATUS_VALID] == 1
    R, status = feed_lissajous(driver, R_CLB_TRUE, 1, t0=driver.k * PERIOD_S)
    assert status[STATUS_REASON] == OrientationReason.OK and status[STATUS_RESTARTS] == 0
    # The rig turns by 20 degrees: three bad pairs in a row restart the window.
    R_moved = RotationMatrix.MakeZRotation(np.radians(20.0)).matrix() @ R_CLB_TRUE
    t0 = driver.k * PERIOD_S
    R, status = feed_lissajous(driver, R_moved, 2, t0=t0, seed=1)
    assert status[STATUS_REASON] == OrientationReason.JUMP_SUSPECTED
    R, status = feed_lissajous(driver, R_moved, 1, t0=t0 + 2 * PERIOD_S, seed=2)
    assert status[STATUS_REASON] == OrientationReason.RESTARTED
    assert status[STATUS_RESTARTS] == 1 and status[STATUS_VALID] == 0
    assert status[STATUS_POINTS] == 3
    R, status = feed_lissajous(driver, R_moved, 40, t0=t0 + 3 * PERIOD_S, seed=3)
    assert status[STATUS_VALID] == 1 and status[STATUS_RESTARTS] == 1
    assert angle_deg(R, R_moved) < 0.3
