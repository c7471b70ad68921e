"""Metrics on synthetic logs whose answers are known in closed form (docs/metrics.md)."""

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stereo_vs import metrics
from stereo_vs.robot.tx90 import TORQUE_LIMIT
from stereo_vs.scenario import Scenario

DT = 1.0 / 64.0  # exactly representable: sample times hit 4 s, 7 s, 8 s exactly
T_END = 10.0
FLOOR_MM = 2.0
TAU_S = 0.1
JUMPS = {0.0: 100.0, 4.0: 50.0, 7.0: 80.0}  # e(t) = FLOOR + A exp(-(t - t_k) / TAU)


def task_error_mm(t):
    e = np.full_like(t, FLOOR_MM)
    for start, amplitude in JUMPS.items():
        nxt = min([s for s in JUMPS if s > start], default=np.inf)
        seg = (t >= start) & (t < nxt)
        e[seg] += amplitude * np.exp(-(t[seg] - start) / TAU_S)
    return e


def synthetic_log(seed=0):
    """A 10 s log: the task error decays exponentially and jumps at 4 s and 7 s."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(T_END / DT) + 1) * DT
    n = t.size
    target = np.column_stack([0.2 * np.sin(t), 0.2 * np.cos(t) - 0.8, np.full(n, 0.5)])
    # The error's direction turns in time; only its length is the known signal.
    direction = np.column_stack([np.cos(3 * t), np.sin(3 * t), np.zeros(n)])
    ee = target + 1e-3 * task_error_mm(t)[:, None] * direction
    X_s_desired = rng.uniform(100, 500, (n, 3))
    R_true = Rotation.random(random_state=seed).as_matrix()
    tau = np.zeros((n, 6))
    tau[:, :] = 0.1 * TORQUE_LIMIT
    tau[300, 2] = -0.5 * TORQUE_LIMIT[2]  # the largest fraction: 0.5 on joint 3
    status = np.zeros((n, 8))
    status[:, 6] = np.arange(n) * 10.0  # ten controller ticks per log sample
    orientation = np.zeros((n, 5))
    orientation[:, 0] = 1.0
    orientation[n // 2:, 3] = 1.0
    orientation[-10:, 3] = 2.0
    mode = np.zeros(n)
    mode[(t >= 5.0) & (t < 6.0)] = 2.0  # HOLD_RIG_MOVED for exactly 1 s
    return {
        "t": t,
        "q": np.zeros((n, 6)),
        "v": np.zeros((n, 6)),
        "tau_commanded": tau,
        "tau_measured": tau.copy(),
        "p_W_target": target,
        "p_W_end_effector": ee,
        "X_WCl": np.tile(np.r_[np.eye(3).ravel(), 1.6, -1.9, 1.1], (n, 1)),
        "R_ClB_true": np.tile(R_true.ravel(), (n, 1)),
        "R_ClB_estimate": np.tile(R_true.ravel(), (n, 1)),
        "X_s": X_s_desired + np.array([3.0, 0.0, 4.0]),  # |error| = 5 px at every sample
        "X_s_desired": X_s_desired,
        "S_s_delta": np.zeros((n, 3)),
        "mode": mode,
        "orientation_status": orientation,
        "torque_status": status,
        "Theta_hat": np.ones((n, 18)),
        "torque_limit": TORQUE_LIMIT.copy(),
        "torque_limit_applied": TORQUE_LIMIT.copy(),
        "perturbation_times_s": np.array([4.0, 7.0]),
    }


def scenario(perturbations=(4.0, 7.0), window_s=2.0, converged_mm=10.0, lifted=False,
             smoothing_s=0.0):
    # smoothing_s = 0: the recovery test reads the raw error, so the closed forms hold.
    s = Scenario()
    s.evaluation.window_s = window_s
    s.evaluation.recovery_smoothing_s = smoothing_s
    s.evaluation.perturbation_times_s = list(perturbations)
    s.evaluation.converged_task_error_mm = converged_mm
    s.robot.torque_limits_lifted = lifted
    return s


def as_json(m):
    """The metrics survive a strict JSON round trip (no NaN, no NumPy types)."""
    return json.loads(json.dumps(m, allow_nan=False))


def test_every_documented_key_is_present_and_json_clean():
    m = metrics.compute_metrics(synthetic_log(), scenario(), wall_time_s=4.0)
    assert set(m) == set(metrics.METRIC_KEYS)
    assert as_json(m) == m


def test_steady_errors_are_rms_of_norms_over_the_window():
    m = metrics.compute_metrics(synthetic_log(), scenario(), wall_time_s=4.0)
    # In [8, 10] the decay from the 7 s jump is below 80 e^-10 = 4e-3 mm.
    assert m["steady_task_error_rms_mm"] == pytest.approx(FLOOR_MM, abs=1e-3)
    assert m["steady_visual_error_rms_px"] == pytest.approx(5.0, abs=1e-9)
    assert m["final_task_error_mm"] == pytest.approx(FLOOR_MM, abs=1e-9)
    assert m["max_task_error_mm"] == pytest.approx(FLOOR_MM + 100.0, abs=1e-9)
    assert m["evaluation_window_s"] == 2.0


def test_rms_is_not_the_mean():
    assert metrics.rms([1.0, 3.0, 1.0, 3.0]) == pytest.approx(math.sqrt(5.0))
    assert metrics.rms([np.nan, 2.0]) == pytest.approx(2.0)
    assert metrics.rms([np.nan]) is None


def test_window_longer_than_the_run_uses_every_sample():
    t = np.arange(5) * 0.5
    assert metrics.evaluation_window_mask(t, 10.0).all()
    assert metrics.evaluation_window_mask(t, 0.5).tolist() == [False, False, False, True, True]


def test_peak_and_recovery_after_perturbations():
    m = metrics.compute_metrics(synthetic_log(), scenario(), wall_time_s=4.0)
    assert m["peak_task_error_after_perturbation_mm"] == pytest.approx(FLOOR_MM + 80.0)
    # Absolute bound B = 5 mm: FLOOR + A exp(-s / TAU) <= B <=> s >= TAU ln(A / (B - FLOOR)),
    # to the next sample; the former relative rule used B = 2 * FLOOR.
    bound = m["recovered_task_error_mm"]
    assert bound == 5.0
    for p in m["perturbations"]:
        amplitude = JUMPS[p["time_s"]]
        exact = TAU_S * math.log(amplitude / (bound - FLOOR_MM))
        assert exact <= p["recovery_time_s"] + 1e-3 * DT <= exact + DT
        assert p["recovered"] is True
        exact = TAU_S * math.log(amplitude / FLOOR_MM)
        assert exact <= p["recovery_time_relative_s"] + 1e-3 * DT <= exact + DT
        assert p["recovered_relative"] is True
    assert [p["peak_task_error_mm"] for p in m["perturbations"]] == pytest.approx([52.0, 82.0])
    assert m["recovery_time_s"] == max(p["recovery_time_s"] for p in m["perturbations"])
    assert m["recovered"] is True


def test_no_recovery_reports_the_segment_length():
    log = synthetic_log()
    t = log["t"]
    jump = t >= 9.75  # 17 of the window's 129 samples: 2 x steady RMS stays below 100 mm
    log["p_W_end_effector"][jump] = log["p_W_target"][jump] + np.array([0.0, 0.1, 0.0])
    m = metrics.compute_metrics(log, scenario(perturbations=[4.0, 9.75]), wall_time_s=4.0)
    last = m["perturbations"][-1]
    assert last["time_s"] == 9.75
    assert last["recovered"] is False
    assert last["recovery_time_s"] == pytest.approx(T_END - 9.75)
    assert m["recovered"] is False
    assert m["peak_task_error_after_perturbation_mm"] == pytest.approx(100.0)
    steady = math.sqrt((112 * FLOOR_MM**2 + 17 * 100.0**2) / 129)
    assert m["steady_task_error_rms_mm"] == pytest.approx(steady, rel=1e-4)


def test_recovery_time_counts_nan_as_outside():
    t = np.arange(6) * 0.1
    e = np.array([9.0, 1.0, np.nan, 1.0, 1.0, 1.0])
    assert metrics.recovery_time(t, e, 0.0, 0.5, 2.0) == (pytest.approx(0.3), True)
    assert metrics.recovery_time(t, e[::-1], 0.0, 0.5, 2.0) == (pytest.approx(0.5), False)


def test_without_perturbations_the_perturbation_metrics_are_none():
    for perturbations in ([], [42.0]):  # none, or only after the end of the run
        m = metrics.compute_metrics(synthetic_log(), scenario(perturbations), wall_time_s=4.0)
        assert m["peak_task_error_after_perturbation_mm"] is None
        assert m["recovery_time_s"] is None
        assert m["recovered"] is None
        assert m["perturbations"] == []


def test_torque_fraction_uses_the_tx90_limits_even_when_lifted():
    log = synthetic_log()
    m = metrics.compute_metrics(log, scenario(), wall_time_s=4.0)
    assert m["max_torque_fraction"] == pytest.approx(0.5)
    assert m["torque_limit_exceeded"] is False
    assert m["torque_limits_lifted"] is False
    log["tau_commanded"][10, 0] = 1.5 * TORQUE_LIMIT[0]
    log["torque_limit_applied"] = np.full(6, np.inf)
    m = metrics.compute_metrics(log, scenario(lifted=True), wall_time_s=4.0)
    assert m["max_torque_fraction"] == pytest.approx(1.5)
    assert m["torque_limit_exceeded"] is True
    assert m["torque_limits_lifted"] is True


def test_saturation_fractions_from_count_increments():
    status = np.zeros((5, 8))
    status[:, 6] = [10, 20, 30, 40, 50]
    # Increments per sample: (j1 +3, j2 +3), (j3 +10), (), (j1 +1, j6 +4).
    status[:, 0] = [3, 3, 3, 4, 4]
    status[:, 1] = [3, 3, 3, 3, 3]
    status[:, 2] = [0, 10, 10, 10, 10]
    status[:, 5] = [0, 0, 0, 4, 4]
    any_joint, per_joint = metrics.saturation_fractions(status)
    assert any_joint == pytest.approx((3 + 10 + 0 + 4) / 50)
    assert per_joint == pytest.approx([4 / 50, 3 / 50, 10 / 50, 0.0, 0.0, 4 / 50])


def test_saturation_fraction_is_exact_at_one_tick_per_sample_and_bounded_otherwise():
    rng = np.random.default_rng(7)
    ticks = 600
    saturated = rng.random((ticks, 6)) < np.array([0.05, 0.1, 0.0, 0.2, 0.02, 0.3])
    truth = float(np.mean(saturated.any(axis=1)))
    counts = np.cumsum(saturated, axis=0)
    status = np.column_stack([counts, np.arange(1, ticks + 1), np.zeros(ticks)])
    any_joint, per_joint = metrics.saturation_fractions(status)
    assert any_joint == pytest.approx(truth, abs=1e-12)
    assert per_joint == pytest.approx(saturated.mean(axis=0))
    coarse, _ = metrics.saturation_fractions(status[9::10])  # one log sample per 10 ticks
    upper = np.sum(np.minimum(np.diff(np.vstack([np.zeros(6), counts[9::10]]), axis=0).sum(1),
                              10)) / ticks
    assert coarse <= truth + 1e-12
    assert truth <= upper + 1e-12
    assert coarse < truth  # the joints here do not saturate together: the bound is strict


def test_saturation_without_ticks_is_none():
    assert metrics.saturation_fractions(np.zeros((3, 8))) == (None, [None] * 6)


@pytest.mark.parametrize("angle_deg", [0.0, 1e-4, 17.0, 90.0, 179.9])
def test_orientation_error_is_the_geodesic_angle(angle_deg):
    log = synthetic_log(seed=3)
    R_true = log["R_ClB_true"][-1].reshape(3, 3)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    offset = Rotation.from_rotvec(np.radians(angle_deg) * axis).as_matrix()
    log["R_ClB_estimate"][-1] = (R_true @ offset).ravel()
    m = metrics.compute_metrics(log, scenario(), wall_time_s=4.0)
    assert m["orientation_estimate_error_deg"] == pytest.approx(angle_deg, abs=1e-9)


def test_rotation_angle_matches_scipy_on_random_pairs():
    a = Rotation.random(50, random_state=11)
    b = Rotation.random(50, random_state=12)
    reference = np.degrees((a.inv() * b).magnitude())
    got = metrics.rotation_angle_deg(a.as_matrix(), b.as_matrix())
    np.testing.assert_allclose(got, reference, atol=1e-9)


def test_time_in_hold_restarts_and_realtime_factor():
    m = metrics.compute_metrics(synthetic_log(), scenario(), wall_time_s=4.0)
    assert m["time_in_hold_s"] == pytest.approx(1.0, abs=1e-12)
    assert m["orientation_restarts"] == 2
    assert m["sim_time_s"] == T_END
    assert m["wall_time_s"] == 4.0
    assert m["realtime_factor"] == pytest.approx(2.5)
    m = metrics.compute_metrics(synthetic_log(), scenario(), wall_time_s=0.0, sim_time_s=3.0)
    assert m["sim_time_s"] == 3.0
    assert m["realtime_factor"] is None


def test_converged_needs_a_small_steady_error():
    assert metrics.compute_metrics(synthetic_log(), scenario(), 4.0)["converged"] is True
    m = metrics.compute_metrics(synthetic_log(), scenario(converged_mm=1.5), 4.0)
    assert m["converged"] is False
    assert m["nan_detected"] is False


@pytest.mark.parametrize("key", ["X_s", "tau_commanded", "R_ClB_estimate", "Theta_hat"])
def test_a_nan_in_a_controller_output_is_detected_and_never_reaches_the_json(key):
    log = synthetic_log()
    log[key][-1, 0] = np.nan
    m = metrics.compute_metrics(log, scenario(), wall_time_s=4.0)
    assert m["nan_detected"] is True
    assert m["converged"] is False
    as_json(m)
    if key == "R_ClB_estimate":
        assert m["orientation_estimate_error_deg"] is None


def test_a_counted_nonfinite_torque_is_detected():
    log = synthetic_log()
    log["torque_status"][-1, 7] = 1.0
    assert metrics.compute_metrics(log, scenario(), 4.0)["nan_detected"] is True


def test_nan_task_error_is_skipped_by_the_statistics():
    log = synthetic_log()
    log["p_W_end_effector"][-1] = np.nan
    m = metrics.compute_metrics(log, scenario(), wall_time_s=4.0)
    as_json(m)
    assert m["final_task_error_mm"] is None
    assert m["steady_task_error_rms_mm"] == pytest.approx(FLOOR_MM, abs=1e-3)


def test_a_single_sample_log():
    full = synthetic_log()
    log = {k: (v[-1:] if k not in ("torque_limit", "torque_limit_applied",
                                   "perturbation_times_s") else v) for k, v in full.items()}
    m = metrics.compute_metrics(log, scenario(), wall_time_s=1.0)
    as_json(m)
    assert m["steady_task_error_rms_mm"] == pytest.approx(FLOOR_MM, abs=1e-3)
    assert m["time_in_hold_s"] == 0.0


def test_controller_keys_match_the_simulation_loggers():
    simulation = pytest.importorskip("stereo_vs.simulation", exc_type=ImportError,
                                     reason="stereo_vs.simulation needs stereo_vs.controller")
    assert set(metrics.CONTROLLER_OUTPUT_KEYS) == set(simulation.CONTROLLER_LOGS)


def test_clearance_minima_are_the_runs_minimum_and_none_when_unmeasured():
    from stereo_vs.metrics import clearance_minima

    log = {"clearance": np.array([[0.3, 0.2, np.inf, 40.0],
                                  [0.1, 0.25, np.inf, 35.0],
                                  [0.2, np.nan, np.inf, 50.0]])}
    m = clearance_minima(log)
    assert m == {"min_obstacle_distance_m": 0.1, "min_self_distance_m": 0.2,
                 "min_table_clearance_m": None, "min_elbow_margin_deg": 35.0}
    assert set(clearance_minima({}).values()) == {None}


def hri_scenario(occlusions=(), rig_move_times=()):
    from stereo_vs.scenario import RigPoseConfig

    s = scenario(perturbations=())
    s.target.occlusions = [list(o) for o in occlusions]
    s.cameras.rig_poses = [RigPoseConfig()] + [RigPoseConfig(time_s=r, transition_s=0.5)
                                                for r in rig_move_times]
    return s


def test_time_lost_counts_only_the_target_lost_mode():
    log = synthetic_log()
    t = log["t"]
    log["mode"][(t >= 2.0) & (t < 3.5)] = 1.0  # HOLD_TARGET_LOST for exactly 1.5 s
    m = metrics.compute_metrics(log, scenario(), wall_time_s=4.0)
    assert m["time_lost_s"] == pytest.approx(1.5, abs=1e-12)
    assert m["time_in_hold_s"] == pytest.approx(2.5, abs=1e-12)  # + 1 s HOLD_RIG_MOVED
    assert metrics.time_in_mode_s(t, log["mode"], 2) == pytest.approx(1.0, abs=1e-12)


def test_time_to_resume_after_an_occlusion():
    log = synthetic_log()
    t = log["t"]
    log["mode"][:] = 0.0
    log["mode"][(t >= 2.25) & (t < 3.25)] = 1.0  # lost 0.25 s after hiding, back 0.25 s late
    m = metrics.compute_metrics(log, hri_scenario(occlusions=[(2.0, 3.0)]), wall_time_s=4.0)
    assert m["resumes"] == [{"time_s": 3.0, "cause": "target_visible",
                             "time_to_resume_s": pytest.approx(0.25, abs=1e-12),
                             "resumed": True}]
    assert m["time_to_resume_s"] == pytest.approx(0.25, abs=1e-12)
    assert m["resumed"] is True
    assert m["time_lost_s"] == pytest.approx(1.0, abs=1e-12)
    as_json(m)


def test_an_occlusion_too_short_to_hold_resumes_at_once_and_a_lasting_hold_never():
    log = synthetic_log()
    log["mode"][:] = 0.0
    m = metrics.compute_metrics(log, hri_scenario(occlusions=[(2.0, 2.125)]), wall_time_s=4.0)
    assert m["time_to_resume_s"] == 0.0
    log["mode"][log["t"] >= 2.0] = 1.0  # never tracking again
    m = metrics.compute_metrics(log, hri_scenario(occlusions=[(2.0, 3.0)]), wall_time_s=4.0)
    assert m["time_to_resume_s"] == pytest.approx(T_END - 3.0)
    assert m["resumed"] is False


def test_time_to_resume_after_a_rig_move_waits_for_the_restart():
    log = synthetic_log()
    t = log["t"]
    log["mode"][:] = 0.0
    restarts = np.zeros_like(t)
    restarts[t >= 4.125] = 1.0  # detected 0.125 s after the move starts
    log["orientation_status"][:, 3] = restarts
    log["mode"][(t >= 4.125) & (t < 4.75)] = 2.0  # HOLD_RIG_MOVED until the refit
    log["orientation_status"][(t >= 4.125) & (t < 4.75), 0] = 0.0
    m = metrics.compute_metrics(log, hri_scenario(rig_move_times=[4.0]), wall_time_s=4.0)
    (event,) = m["resumes"]
    assert event["cause"] == "rig_moved"
    # From the move: 0.75 s; not 0, although the mode is still TRACKING at 4.0 s.
    assert event["time_to_resume_s"] == pytest.approx(0.75, abs=1e-12)
    # Servoing again (after a hold limit) on the old estimate is not yet re-estimated.
    log["orientation_status"][(t >= 4.75) & (t < 5.5), 0] = 0.0
    m = metrics.compute_metrics(log, hri_scenario(rig_move_times=[4.0]), wall_time_s=4.0)
    assert m["time_to_resume_s"] == pytest.approx(1.5, abs=1e-12)
    restarts[:] = 0.0  # an undetected move: nothing held, resumed at once
    log["orientation_status"][:, 3] = restarts
    log["mode"][:] = 0.0
    m = metrics.compute_metrics(log, hri_scenario(rig_move_times=[4.0]), wall_time_s=4.0)
    assert m["time_to_resume_s"] == 0.0


def test_without_reacquisitions_the_resume_metrics_are_none():
    m = metrics.compute_metrics(synthetic_log(), hri_scenario(occlusions=[(20.0, 21.0)]), 4.0)
    assert m["time_to_resume_s"] is None
    assert m["resumed"] is None
    assert m["resumes"] == []


def test_moving_rms_against_a_direct_computation():
    from stereo_vs.metrics import moving_rms

    t = np.arange(0.0, 2.0, 0.01)
    rng = np.random.default_rng(3)
    v = rng.normal(size=t.size)
    v[50] = np.nan
    out = moving_rms(t, v, 0.25)
    for i in (0, 10, 49, 60, 120, 199):
        window = v[(t > t[i] - 0.25) & (t <= t[i])]
        expected = np.inf if np.any(np.isnan(window)) else np.sqrt(np.mean(window**2))
        assert out[i] == pytest.approx(expected)
    np.testing.assert_array_equal(moving_rms(t, -np.abs(v), 0.0), np.abs(v))


def test_one_noise_spike_after_recovery_does_not_undo_it():
    from stereo_vs.metrics import moving_rms, recovery_time

    t = np.arange(0.0, 10.0, 0.01)
    e = np.full(t.size, 1.0)
    e[t < 1.0] = 50.0  # the transient
    e[800] = 3.0  # one late sample above 2 x the steady level 1.0
    raw = recovery_time(t, e, 0.0, 10.0, 2.0)
    smooth = recovery_time(t, moving_rms(t, e, 0.25), 0.0, 10.0, 2.0)
    assert raw[0] == pytest.approx(8.01)
    assert smooth[1] and smooth[0] < 1.5


def constant_error_log(error_mm):
    """The synthetic log with the task error held at ``error_mm`` for the whole run."""
    log = synthetic_log()
    log["p_W_end_effector"] = log["p_W_target"] + np.array([0.0, 1e-3 * error_mm, 0.0])
    return log


def test_a_run_that_never_gets_below_the_bound_is_not_recovered():
    # 20 mm everywhere: the former rule (within twice its own 20 mm steady level) said
    # "recovered at once"; the absolute 5 mm bound says it never recovered nor settled.
    m = metrics.compute_metrics(constant_error_log(20.0), scenario(), wall_time_s=4.0)
    for p in m["perturbations"]:
        assert p["recovered_relative"] is True and p["recovery_time_relative_s"] == 0.0
        assert p["recovered"] is False
    assert [p["recovery_time_s"] for p in m["perturbations"]] == pytest.approx([3.0, 3.0])
    assert m["recovered"] is False
    assert m["settling_time_s"] is None
    # Just under the bound it is recovered at once, and settled from the first sample.
    m = metrics.compute_metrics(constant_error_log(4.9), scenario(), wall_time_s=4.0)
    assert m["recovered"] is True and m["recovery_time_s"] == 0.0
    assert m["settling_time_s"] == 0.0


def test_recovered_needs_the_bound_held_for_the_hold_time():
    log = constant_error_log(20.0)
    t = log["t"]
    late = t >= 9.75  # within the bound only for the last 0.25 s
    log["p_W_end_effector"][late] = log["p_W_target"][late]
    s = scenario()
    m = metrics.compute_metrics(log, s, wall_time_s=4.0)
    assert m["perturbations"][-1]["recovered"] is False
    assert m["settling_time_s"] is None
    s.evaluation.recovered_hold_s = 0.2
    m = metrics.compute_metrics(log, s, wall_time_s=4.0)
    assert m["perturbations"][-1]["recovered"] is True
    assert m["perturbations"][-1]["recovery_time_s"] == pytest.approx(2.75)
    assert m["settling_time_s"] == pytest.approx(9.75)


def test_settling_time_is_after_the_last_excursion_above_the_bound():
    m = metrics.compute_metrics(synthetic_log(), scenario(), wall_time_s=4.0)
    exact = 7.0 + TAU_S * math.log(80.0 / (5.0 - FLOOR_MM))
    assert exact <= m["settling_time_s"] + 1e-3 * DT <= exact + DT


def test_max_error_before_the_first_fit():
    log = synthetic_log()
    t = log["t"]
    log["orientation_status"][:, 0] = (t >= 0.5).astype(float)
    spike = np.argmin(np.abs(t - 8.0))  # after the fit: not counted
    log["p_W_end_effector"][spike] = log["p_W_target"][spike] + np.array([0.3, 0.0, 0.0])
    m = metrics.compute_metrics(log, scenario(), wall_time_s=4.0)
    assert m["max_task_error_mm"] == pytest.approx(300.0)
    assert m["max_task_error_before_first_fit_mm"] == pytest.approx(FLOOR_MM + 100.0)
    log["orientation_status"][:, 0] = 0.0  # never a fit: undefined
    m = metrics.compute_metrics(log, scenario(), wall_time_s=4.0)
    assert m["max_task_error_before_first_fit_mm"] is None
    log["orientation_status"][:, 0] = 1.0  # valid from the first sample: nothing before it
    m = metrics.compute_metrics(log, scenario(), wall_time_s=4.0)
    assert m["max_task_error_before_first_fit_mm"] is None


def a_virtual_camera():
    from stereo_vs.vision.virtual_camera import VirtualCamera

    R_VCl = Rotation.from_euler("xyz", [5.0, -8.0, 20.0], degrees=True).as_matrix()
    return VirtualCamera(lam=1.8, o11=0.05, o21=-0.03, o22=1.2, fb=300.0, cx=320.0, cy=240.0,
                         R_VCl=R_VCl)


def camera_constants(camera):
    return (np.array([camera.lam, camera.o11, camera.o21, camera.o22, camera.fb, camera.cx,
                      camera.cy]), camera.R_VCl.ravel())


def test_virtual_to_Cl_inverts_the_virtual_projection():
    from stereo_vs.vision.virtual_camera import reorient, virtual_project

    camera = a_virtual_camera()
    p_Cl = np.random.default_rng(3).uniform([-0.4, -0.4, 1.0], [0.4, 0.4, 2.0], (50, 3))
    X_s = virtual_project(camera, reorient(camera.R_VCl, p_Cl))
    np.testing.assert_allclose(metrics.virtual_to_Cl(*camera_constants(camera), X_s), p_Cl,
                               atol=1e-12)


def test_steady_error_splits_into_estimation_and_control():
    from stereo_vs.vision.virtual_camera import reorient, virtual_project

    log = synthetic_log()
    camera = a_virtual_camera()
    log["virtual_camera"], log["R_VCl"] = camera_constants(camera)
    n = log["t"].size
    R_WCl = Rotation.from_euler("z", 30.0, degrees=True).as_matrix()
    log["X_WCl"] = np.tile(np.r_[R_WCl.ravel(), 1.6, -1.9, 1.1], (n, 1))
    truth_Cl = 1e-3 * metrics.task_error_vectors_mm(log) @ R_WCl  # rows R_WCl^T d_W [m]
    bias_Cl = np.array([0.0, 0.003, -0.004])  # the controller's belief is off by 5 mm
    p_target_Cl = np.array([0.05, -0.02, 1.4])
    X_s_desired = virtual_project(camera, reorient(camera.R_VCl, np.tile(p_target_Cl, (n, 1))))
    believed = truth_Cl + bias_Cl
    X_s = virtual_project(camera, reorient(camera.R_VCl, p_target_Cl + believed))
    log["X_s"], log["X_s_desired"] = X_s, X_s_desired
    m = metrics.compute_metrics(log, scenario(), wall_time_s=4.0)
    window = metrics.evaluation_window_mask(log["t"], 2.0)
    assert m["estimation_error_rms_mm"] == pytest.approx(5.0, abs=1e-6)
    expected = np.sqrt(np.mean(np.sum((1000.0 * believed[window]) ** 2, axis=1)))
    assert m["control_error_rms_mm"] == pytest.approx(expected, rel=1e-9)
    # The two bound the steady error (triangle and Minkowski inequalities).
    assert m["steady_task_error_rms_mm"] <= (m["estimation_error_rms_mm"]
                                            + m["control_error_rms_mm"] + 1e-9)
    # A log without the virtual camera's constants: undefined, not a number.
    del log["virtual_camera"]
    m = metrics.compute_metrics(log, scenario(), wall_time_s=4.0)
    assert m["estimation_error_rms_mm"] is None and m["control_error_rms_mm"] is None
    assert as_json(m) == m


def test_perturbation_times_are_derived_from_the_rig_moves_and_the_payload_unless_given():
    from stereo_vs.scenario import load_scenario, perturbation_times

    circle = load_scenario("tx90_circle", ["evaluation.perturbation_times_s=[]"])
    assert perturbation_times(circle) == [4.0, 7.0]  # its rig poses
    assert perturbation_times(load_scenario("tx90_circle")) == [4.0, 7.0]  # as written
    payload = load_scenario("tx90_payload", ["evaluation.perturbation_times_s=[]"])
    assert perturbation_times(payload) == [payload.robot.payload_attach_time_s]
    given = load_scenario("tx90_circle", ["evaluation.perturbation_times_s=[7.5, 2.0]"])
    assert perturbation_times(given) == [2.0, 7.5]
    assert perturbation_times(load_scenario("defaults")) == []  # nothing moves
