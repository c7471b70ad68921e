"""Issue 11 items 3 and 4 as closed-loop behaviour on ``tx90_circle`` (short runs, before the
first rig move at 4 s): a calibration error is not a rig move, a capture is paired with the
kinematics at its capture time, and a prior R_ClB far off does not make the arm diverge.
Bounds are stated next to each assert with the values measured when they were set.
"""

import numpy as np
import pytest

from stereo_vs.control.identification import IdentificationParams, max_joint_speed
from stereo_vs.control.modes import Mode
from stereo_vs.metrics import compute_metrics, rotation_angle_deg, task_error_vectors_mm
from stereo_vs.scenario import load_scenario
from stereo_vs.simulation import run_scenario
from stereo_vs.vision.orientation_step import STATUS_RESTARTS, STATUS_VALID

pytestmark = pytest.mark.slow


def _run(duration_s, *overrides):
    scenario = load_scenario("tx90_circle", [f"duration_s={duration_s}", *overrides])
    result = run_scenario(scenario)
    return scenario, result.log, compute_metrics(result.log, scenario, result.wall_time_s)


def test_a_30_percent_focal_error_does_not_restart_the_window():
    # The faithful absolute test restarted at 1.48, 1.93, 2.32, 2.71 and 3.10 s here.
    _, log, metrics = _run(3.5, "controller.knowledge.focal_error_fraction=0.3")
    status = log["orientation_status"]
    assert status[-1, STATUS_VALID] == 1.0
    assert status[-1, STATUS_RESTARTS] == 0
    assert metrics["orientation_restarts"] == 0
    assert not metrics["nan_detected"]


def test_a_180_degree_prior_identifies_first_then_fits_and_converges():
    scenario, log, metrics = _run(3.0, "controller.knowledge.prior_rotation_error_deg=180")
    t, mode = log["t"], log["mode"].reshape(-1)
    tracking = np.flatnonzero(mode == float(Mode.TRACKING))
    assert tracking.size > 0
    first = tracking[0]
    # Identification until the first fit (measured: IDENTIFYING from 0.04 s, fit at 0.82 s).
    assert np.any(mode[:first] == float(Mode.IDENTIFYING))
    assert t[first] < 1.5
    assert log["orientation_status"][first, STATUS_VALID] == 1.0
    # Gentle before the fit: joint speeds within the excursion's bound (plus the tracking
    # error of its PD), task error within 150 mm (measured 111 mm).
    s = scenario.controller.supervisor
    bound = max_joint_speed(IdentificationParams(np.radians(s.identify_amplitude_deg),
                                                 s.identify_frequency_hz, s.identify_stiffness,
                                                 s.identify_damping))
    assert np.all(np.abs(log["v"][:first, :3]).max(axis=0) < 1.5 * bound + 0.05)
    assert metrics["max_task_error_before_first_fit_mm"] <= 150.0
    # Then it servoes: the fitted R_ClB is within a few degrees (measured 0.2 deg) and the
    # task error decays (measured 2-3 mm RMS over [2, 3] s; the faithful start diverged to
    # 1 m).
    assert rotation_angle_deg(log["R_ClB_estimate"][-1], log["R_ClB_true"][-1])[0] < 3.0
    e = np.linalg.norm(task_error_vectors_mm(log), axis=1)
    assert np.sqrt(np.mean(e[t >= 2.0] ** 2)) < 10.0
    assert not metrics["nan_detected"]


def test_a_25_ms_latency_leaves_the_orientation_error_small():
    # Faithful pairing (the tick the frame is processed on): 5.2 deg over [1, 4] s.
    _, log, metrics = _run(3.5, "cameras.latency_s=0.025")
    t = log["t"]
    angle = rotation_angle_deg(log["R_ClB_estimate"], log["R_ClB_true"])
    assert np.max(angle[t >= 2.5]) < 1.0
    assert metrics["orientation_estimate_error_deg"] < 0.5


def test_defaults_identify_away_from_the_limits_and_fit_within_a_second():
    # The schema's 0.05 m window spread: the sized excursion (J1 +22, J2 -16, J3 -27 deg)
    # fitted at 0.8 s (measured); J3 moved away from its limit (125 -> 96 deg), every joint
    # >= 20 deg inside its limits. Before: J3 towards its limit, no fit before identify_max_s.
    from stereo_vs.robot import tx90

    scenario = load_scenario("defaults", ["duration_s=1.2"])
    log = run_scenario(scenario).log
    mode, status = log["mode"].reshape(-1), log["orientation_status"]
    fitted = np.flatnonzero(status[:, STATUS_VALID] == 1.0)
    assert np.any(mode == float(Mode.IDENTIFYING))
    assert fitted.size > 0 and log["t"][fitted[0]] < 1.0
    assert mode[-1] == float(Mode.TRACKING)
    q = log["q"][:, :3]
    margin = np.minimum(q - tx90.POSITION_LOWER[:3], tx90.POSITION_UPPER[:3] - q)
    assert np.degrees(margin.min()) > 15.0
    q0 = np.radians(scenario.robot.q_initial_deg[2])
    assert q[:, 2].max() <= q0 + np.radians(0.5)  # J3 never went towards its upper limit
