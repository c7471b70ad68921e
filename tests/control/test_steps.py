"""The controller's pure steps, without Drake: each element's step on its own, against the
behaviour its Drake shell documents (the shells' own tests drive them through Drake)."""

import math

import numpy as np
import pytest

from stereo_vs import measurement
from stereo_vs.constraints import forces_step as fs
from stereo_vs.control import estimator_step as es
from stereo_vs.control import reference_step as rs
from stereo_vs.control import servo_step as sv
from stereo_vs.control import supervisor_step as ss
from stereo_vs.control.modes import Mode
from stereo_vs.scenario import ConstraintsConfig
from stereo_vs.vision import orientation_step as ors
from stereo_vs.vision.projection import PinholeIntrinsics, StereoRig, project_points
from stereo_vs.vision.triangulation_step import triangulate_marker

H = 1e-3


def rotation_z(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rig():
    left = PinholeIntrinsics(600.0, 600.0, 320.0, 240.0, 640, 480)
    right = PinholeIntrinsics(600.0, 600.0, 320.0, 240.0, 640, 480)
    return StereoRig(left, right, np.eye(3), np.array([-0.3, 0.0, 0.0]))


def pixels_of(r, p_Cl, t):
    """The measurement 8-vector of a point seen by both cameras, exposed at t."""
    left, _ = project_points(r.left, p_Cl)
    right, _ = project_points(r.right, r.R_CrCl @ p_Cl + r.p_CrCl)
    out = np.zeros(measurement.SIZE)
    for cam, uv in enumerate((left, right)):
        base = cam * measurement.PER_CAMERA
        out[base + measurement.U: base + measurement.V + 1] = uv
        out[base + measurement.VALID] = 1.0
        out[base + measurement.CAPTURE_TIME] = t
    return out


def test_estimator_step_initialises_from_a_pair_and_holds_a_still_point():
    r = rig()
    p = es.EstimatorParams(r, "target", q_jerk=10.0, pixel_std_px=0.5)
    state = es.initial_state(p)
    truth = np.array([0.1, -0.05, 1.4])
    for k in range(200):
        now = k * H
        frame = 0.030 * (k // 30)
        es.step(p, state, pixels_of(r, truth, frame), None, now)
    status = state["estimate_status"]
    assert status[es.STATUS_INDEX["valid"]] == 1.0
    assert status[es.STATUS_INDEX["accepted_count"]] == 6  # frames 1..6 (0 initialises)
    np.testing.assert_allclose(state["p_Cl"], truth, atol=1e-6)
    assert np.linalg.norm(state["v_Cl"]) < 1e-4


def test_estimator_step_goes_stale_without_measurements():
    r = rig()
    p = es.EstimatorParams(r, "target", stale_after_s=0.05)
    state = es.initial_state(p)
    pixels = pixels_of(r, np.array([0.0, 0.0, 1.5]), 0.0)
    for k in range(100):
        es.step(p, state, pixels, None, k * H)  # the same capture: nothing new after tick 0
    assert state["estimate_status"][es.STATUS_INDEX["valid"]] == 0.0
    assert np.all(np.isfinite(state["p_Cl"]))


def test_triangulate_marker_reports_the_later_capture_time_whatever_the_validity():
    r = rig()
    raw = pixels_of(r, np.array([0.05, 0.02, 1.2]), 0.03)
    out = triangulate_marker(r, raw, 5.0)
    np.testing.assert_allclose(out[:3], [0.05, 0.02, 1.2], atol=1e-9)
    assert out[3] == 1.0 and out[5] == 0.03
    raw[measurement.VALID] = 0.0
    raw[measurement.PER_CAMERA + measurement.CAPTURE_TIME] = 0.06
    out = triangulate_marker(r, raw, 5.0)
    assert out[3] == 0.0 and np.all(out[:3] == 0.0) and out[5] == 0.06


def feed(params, state, R, n, t0, offset=(0.0, 0.0, 0.0)):
    for k in range(n):
        s = (t0 + k) * 0.3
        p_B = np.array([0.2 * np.sin(3 * s), 0.2 * np.sin(4 * s + 0.5), 0.2 * np.sin(5 * s + 1)])
        ors.step(params, state, p_B, R @ p_B + np.asarray(offset), (1.0, 0.1, (t0 + k) * 0.03))
    return t0 + n


def test_orientation_step_fits_then_restarts_when_the_rig_moves():
    params = ors.OrientationParams(window_size=20, jumps_to_restart=3)
    state = ors.initial_state(params)
    np.testing.assert_array_equal(state["R_ClB"], np.eye(3).reshape(9))
    R = rotation_z(30.0)
    t = feed(params, state, R, 25, 0)
    status = state["orientation_status"]
    assert status[ors.STATUS_VALID] == 1 and status[ors.STATUS_REASON] == ors.OrientationReason.OK
    np.testing.assert_allclose(state["R_ClB"].reshape(3, 3), R, atol=1e-9)
    # A repeated capture time is ignored.
    before = {k: v.copy() for k, v in state.items()}
    ors.step(params, state, np.ones(3), np.zeros(3), (1.0, 0.1, (t - 1) * 0.03))
    for k in state:
        np.testing.assert_array_equal(state[k], before[k])
    # The rig turns by 20 degrees: two suspects, then a restart, then a new fit.
    R_moved = rotation_z(50.0)
    t = feed(params, state, R_moved, 2, t)
    assert status[ors.STATUS_REASON] == ors.OrientationReason.JUMP_SUSPECTED
    t = feed(params, state, R_moved, 1, t)
    assert status[ors.STATUS_RESTARTS] == 1 and status[ors.STATUS_VALID] == 0
    feed(params, state, R_moved, 20, t)
    assert status[ors.STATUS_VALID] == 1
    np.testing.assert_allclose(state["R_ClB"].reshape(3, 3), R_moved, atol=1e-9)


def good_status():
    return np.array([1.0, 0.01, 5, 0, 0, 0.001, 0, 1.0])


def test_supervisor_step_holds_while_the_target_is_lost_and_resumes_after_settling():
    p = ss.SupervisorParams(0.1, 0.1, target_settle_s=0.05)
    state = ss.initial_state(p)
    orientation, torque = np.array([1.0, 0.001, 30, 0, 0]), np.zeros(8)
    modes = []
    for k in range(400):
        now = k * H
        target = good_status()
        if 0.1 <= now < 0.2:
            target[0] = 0.0  # lost
        ss.step(p, state, target, good_status(), orientation, torque, now)
        modes.append(state["mode"][0])
    modes = np.array(modes)
    assert modes[50] == Mode.TRACKING
    assert np.all(modes[100:200] == Mode.HOLD_TARGET_LOST)
    assert np.all(modes[200:249] == Mode.HOLD_TARGET_LOST)  # settling 50 ms
    assert modes[260] == Mode.TRACKING
    # A new non-finite torque count is a fault, whatever else holds.
    torque[-1] = 1.0
    ss.step(p, state, good_status(), good_status(), orientation, torque, 0.4)
    assert state["mode"][0] == Mode.HOLD_FAULT


def reference_params():
    return rs.ReferenceParams.make(np.full(3, 10.0), np.full(3, 2.0), np.full(3, 1.0), 5.0, 0.1)


def inputs(mode, J=None):
    J = np.eye(3) * 100.0 if J is None else J
    return rs.ReferenceInputs(np.array([10.0, 0, 0]), np.zeros(3), np.zeros(3), np.zeros(3),
                              np.zeros(3), J.reshape(-1), np.zeros(9), np.zeros(3),
                              np.array([float(mode)]))


def test_reference_step_restarts_on_the_switch_to_tracking_and_integrates_while_tracking():
    p = reference_params()
    x = rs.initial_state()
    r = rs.evaluate(p, x, inputs(Mode.TRACKING), 0.5)
    np.testing.assert_array_equal(r.S_s_delta, np.zeros(3))  # S_s_delta(t0) = 0 exactly
    assert r.reference_status[1] == 1.0
    x = rs.advance(p, r)
    r = rs.evaluate(p, x, inputs(Mode.TRACKING), 0.5 + H)
    assert np.any(r.S_s_delta != 0.0)  # S_s_d decays, S_s does not
    x2 = rs.advance(p, r)
    np.testing.assert_allclose(x2[:3], x[:3] + H * r.S_s_delta)  # explicit Euler, eq. (20)
    held = rs.advance(p, rs.evaluate(p, x2, inputs(Mode.HOLD_TARGET_LOST), 0.5 + 2 * H))
    np.testing.assert_array_equal(held[:6], x2[:6])  # frozen while holding


def test_reference_step_refuses_a_singular_jacobian_with_finite_outputs():
    r = rs.evaluate(reference_params(), rs.initial_state(), inputs(Mode.TRACKING, np.zeros((3, 3))),
                    0.0)
    assert r.reference_status[1] == 0.0
    assert r.reference_status[0] == rs.COND_REPORT_CAP
    for value in (r.qr_dot, r.qr_ddot, r.S_q):
        np.testing.assert_array_equal(value, np.zeros(3))


def regressor(q, qdot, qr_dot, qr_ddot):
    """A 3-parameter toy model: diagonal inertia, gravity on joint 2."""
    return np.array([[qr_ddot[0], 0.0, 0.0], [0.0, qr_ddot[1], math.cos(q[1])],
                     [0.0, 0.0, 0.0]])


def test_adaptive_step_tracks_adapts_and_holds_with_gravity_and_damping():
    p = sv.AdaptiveParams.make(regressor, [1.0, 2.0, 9.81], np.eye(3) * 10.0, np.eye(3),
                               np.eye(3) * 5.0)
    state = sv.adaptive_initial_state(p)
    q, qdot = np.array([0.0, 0.3, 0.0]), np.array([0.1, 0.0, 0.0])
    u = sv.AdaptiveInputs(q, qdot, np.zeros(3), np.ones(3), np.array([0.5, 0, 0]),
                          np.array([float(Mode.TRACKING)]))
    r = sv.adaptive_evaluate(p, state, u, 0.0)
    np.testing.assert_allclose(r.tau, [-5.0 + 1.0, 2.0 + 9.81 * math.cos(0.3), 0.0])  # eq. 26
    theta = state["Theta_hat"].copy()
    sv.adaptive_update(p, state, u, r, 0.0)
    np.testing.assert_allclose(state["Theta_hat"], theta - H * regressor(q, qdot, 0, np.ones(3)).T
                               @ u.S_q)  # eq. (27), explicit Euler
    hold = u._replace(mode=np.array([float(Mode.HOLD_TARGET_LOST)]))
    r = sv.adaptive_evaluate(p, state, hold, H)
    G = state["Theta_hat"][2] * math.cos(0.3)
    np.testing.assert_allclose(r.tau, [-0.5, G, 0.0])  # gravity - D qdot
    theta = state["Theta_hat"].copy()
    sv.adaptive_update(p, state, hold, r, H)
    np.testing.assert_array_equal(state["Theta_hat"], theta)  # frozen
    bad = u._replace(q=np.full(3, np.nan))
    r = sv.adaptive_evaluate(p, state, bad, 2 * H)
    assert not r.ok and np.all(np.isfinite(r.tau))


def test_wrist_step_integral_is_clamped_and_frozen_on_bad_input():
    p = sv.WristParams.make(np.zeros(3), 10.0, 100.0, 1.0, integral_limit=0.01)
    state = sv.wrist_initial_state()
    q = np.array([0, 0, 0, 1.0, 1.0, 1.0])
    for _ in range(100):
        sv.wrist_update(p, state, sv.wrist_evaluate(p, state, q, np.zeros(6)))
    np.testing.assert_allclose(state["integral"], -0.01)
    r = sv.wrist_evaluate(p, state, np.full(6, np.nan), np.zeros(6))
    assert not r.ok
    np.testing.assert_array_equal(r.tau, state["last_tau"])


def test_torque_update_clips_the_servo_first_and_replaces_non_finite_entries():
    limit = np.full(6, 10.0)
    state = sv.torque_initial_state()
    sv.torque_update(limit, state, np.array([50.0, 1.0, 1.0]), np.zeros(3),
                     np.array([-15.0, 0, 0, 0, 0, 0]))
    assert state["tau"][0] == -5.0  # clip(50) + (-15): the constraint wins
    sv.torque_update(limit, state, np.array([np.nan, 2.0, 2.0]), np.zeros(3))
    assert state["tau"][0] == -5.0 and state["tau"][1] == 2.0
    assert state["torque_status"][7] == 1.0 and state["torque_status"][6] == 2.0
    state = sv.torque_initial_state()  # lifted limits (tx90.applied_torque_limit): no clip
    sv.torque_update(np.full(6, np.inf), state, np.array([5e3, 0, 0]), np.zeros(3))
    assert state["tau"][0] == 5e3 and state["torque_status"][0] == 0.0


def test_force_sum_pushes_along_the_separating_direction_and_shares_its_bound():
    c = ConstraintsConfig(enabled=True)
    params = fs.ForceParams.from_config(c, np.full(6, -3.0), np.full(6, 3.0))
    influence = params.potentials["obstacles"].influence
    J = np.zeros((3, 6))
    J[0, 0] = 1.0  # joint 1 moves the witness point along x
    n = np.array([1.0, 0.0, 0.0])
    q, v = np.array([0.0, 0.5, 1.5, 0.0, 0.0, 0.0]), np.zeros(6)
    near = fs.PairSample("obstacles", 0.3 * influence, n, J)
    far = fs.PairSample("obstacles", 0.9 * params.query_range, None, None)
    tau, status = fs.evaluate(params, q, v, lambda q, v: [near, far])
    assert tau[0] > 0.0  # J^T F along +n
    assert status[fs.STATUS["min_obstacle_distance_m"]] == near.distance
    assert status[fs.STATUS["obstacles_active"]] == 1.0
    assert status[fs.STATUS["ok"]] == 1.0
    many, status = fs.evaluate(params, q, v, lambda q, v: [near] * 100)
    bound = params.potentials["obstacles"].max_force
    assert status[fs.STATUS["obstacles_magnitude"]] == pytest.approx(bound)

    def failing(q, v):
        raise RuntimeError("query failed")

    tau, status = fs.evaluate(params, q, v, failing)
    assert np.all(tau == 0.0) and status[fs.STATUS["ok"]] == 0.0
    tau, status = fs.evaluate(params, np.full(6, np.nan), v, lambda q, v: [])
    assert np.all(tau == 0.0) and status[fs.STATUS["ok"]] == 0.0


def test_estimator_step_loses_the_lock_on_a_diverged_rate_instead_of_passing_it_on():
    """A filter whose velocity diverged (paper_circle at a rig move went past 1e6 m/s) is
    restarted, counted, and never outputs the value the virtual camera would refuse."""
    r = rig()
    p = es.EstimatorParams(r, "target", q_jerk=10.0, pixel_std_px=0.5)
    state = es.initial_state(p)
    truth = np.array([0.1, -0.05, 1.4])
    for k in range(40):
        es.step(p, state, pixels_of(r, truth, 0.030 * (k // 30)), None, k * H)
    assert state["estimate_status"][es.STATUS_INDEX["valid"]] == 1.0
    history = es.history_views(p, state["history"])
    head = int(np.argmax(history.times))
    history.x[head][3:6] = (2e6, 0.0, 0.0)  # finite, but no longer a velocity
    es.step(p, state, pixels_of(r, truth, 0.030), None, 40 * H)
    status = state["estimate_status"]
    assert status[es.STATUS_INDEX["reinitialisation_count"]] == 1.0
    assert status[es.STATUS_INDEX["valid"]] == 0.0
    assert np.abs(np.concatenate([state["p_Cl"], state["v_Cl"], state["a_Cl"]])).max() < 1e3
