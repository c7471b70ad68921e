"""The HRI scenarios of Fig. 6 a, b/g, h, run headless and checked with numbers.

Each bundled scenario runs once per module (``run``); each test asserts one behaviour from
``compute_metrics`` and the log, with the bound stated next to it. The must-fail twins run
the same scenario with the behaviour's switch turned off through an override and show the
violation the switch prevents. Bounds carry margin over the values measured on the shared
2-core machine (in comments); nothing here depends on wall-clock time.
"""

import functools

import numpy as np
import pytest

from stereo_vs.control.modes import Mode
from stereo_vs.metrics import compute_metrics, rotation_angle_deg, task_error_vectors_mm
from stereo_vs.scenario import load_scenario
from stereo_vs.simulation import run_scenario

OCCLUSION = (1.5, 3.5)  # hri_target_lost and hri_move_rig hide the cube here [s]


@functools.cache
def run(name, *overrides):
    """(log, metrics) of one bundled scenario with overrides; cached for the module."""
    scenario = load_scenario(name, list(overrides))
    result = run_scenario(scenario)
    return result.log, compute_metrics(result.log, scenario, result.wall_time_s,
                                       result.sim_time_s)


def _assert_safe(m):
    """No NaN anywhere in the controller, no contact of the true arm with itself or the table."""
    assert m["nan_detected"] is False
    assert m["min_self_distance_m"] > 0.0
    assert m["min_table_clearance_m"] > 0.0


def _resume_index(log, after_s):
    """Index of the first TRACKING sample after a hold that is under way at ``after_s``."""
    t, mode = log["t"], log["mode"]
    holding = np.flatnonzero((t >= after_s) & (mode != float(Mode.TRACKING)))
    assert holding.size, "no hold after the given time"
    tracking = np.flatnonzero((np.arange(t.size) > holding[0]) & (mode == float(Mode.TRACKING)))
    assert tracking.size, "never resumed"
    return int(tracking[0])


def _torque_change_per_tick(log, index, before_s=0.002, after_s=0.2):
    """Largest per-sample change of the commanded servo torque (J1-J3) around a sample."""
    t, tau = log["t"], log["tau_commanded"][:, :3]
    assert np.allclose(np.diff(t), 1e-3)  # the scenario logs every controller tick
    window = (t >= t[index] - before_s) & (t <= t[index] + after_s)
    steps = np.abs(np.diff(tau, axis=0))[window[1:]]
    return float(steps.max())


# ---- hri_tracking (Fig. 6 a): rendered cameras, person-held target ----------------------
def test_tracking_with_rendered_cameras_converges_below_a_bound():
    log, m = run("hri_tracking")
    _assert_safe(m)
    t = log["t"]
    e = np.linalg.norm(task_error_vectors_mm(log), axis=1)
    assert e[0] > 50.0  # it starts far off (100 mm): the bound below is earned
    late = t >= 1.5
    rms = float(np.sqrt(np.mean(e[late] ** 2)))
    assert rms < 15.0  # measured 9.4 mm RMS over the last 1.5 s
    assert m["steady_task_error_rms_mm"] == pytest.approx(rms, rel=0.05)
    # The rendered images' own blob tracker saw both markers the whole time.
    assert np.all(log["mode"][t >= 0.2] == float(Mode.TRACKING))
    assert m["orientation_estimate_error_deg"] < 2.0  # measured 0.4 deg (Kabsch online)


# ---- hri_target_lost (Fig. 6 b, g) -------------------------------------------------------
def test_target_lost_holds_still_for_the_occlusion():
    log, m = run("hri_target_lost")
    _assert_safe(m)
    t = log["t"]
    lost = (t >= OCCLUSION[0] + 0.2) & (t < OCCLUSION[1])
    assert np.all(log["mode"][lost] == float(Mode.HOLD_TARGET_LOST))
    # 1.62 s to 3.66 s (loss detected 0.12 s after hiding, resumed after the settle time)
    # plus the start-up until the first frames have settled (0.16 s): measured 2.19 s.
    assert 1.9 < m["time_lost_s"] < 2.4
    # The arm moves at up to 0.8 rad/s when the cube disappears; after 0.5 s it is held.
    settled = (t >= OCCLUSION[0] + 0.5) & (t < OCCLUSION[1])
    assert np.abs(log["v"][settled, :3]).max() < 0.04  # measured 0.029 rad/s
    assert np.abs(log["v"][(t >= OCCLUSION[0]) & (t < OCCLUSION[0] + 0.2), :3]).max() > 0.2


def test_target_lost_resumes_quickly_and_bumplessly():
    log, m = run("hri_target_lost")
    (event,) = m["resumes"]
    assert event["cause"] == "target_visible" and event["resumed"] is True
    # The first frame after 3.5 s, then target_settle_s = 0.15 s of measurements.
    assert 0.15 <= m["time_to_resume_s"] < 0.3  # measured 0.163 s
    index = _resume_index(log, OCCLUSION[0] + 0.5)
    tau = log["tau_commanded"][:, :3]
    assert np.abs(tau[index] - tau[index - 1]).max() < 1.0  # the switch itself: 0.001 N m
    assert _torque_change_per_tick(log, index) < 40.0  # over 0.2 s: measured 22 N m
    assert m["final_task_error_mm"] < 15.0  # measured 8.8 mm, 1.3 s after the resume


def test_without_the_bumpless_switches_the_resume_steps_the_torque():
    """The must-fail twin: eq. (21)'s exponential and no blend, run until just after."""
    log, m = run("hri_target_lost", "controller.gains.smooth_restart=false",
                 "controller.gains.resume_blend_s=0", "duration_s=3.9")
    index = _resume_index(log, OCCLUSION[0] + 0.5)
    assert _torque_change_per_tick(log, index) > 150.0


# ---- hri_move_rig (Fig. 6 h) ---------------------------------------------------------------
def test_moved_rig_is_re_estimated_online_and_tracking_resumes():
    log, m = run("hri_move_rig")
    _assert_safe(m)
    assert m["orientation_restarts"] >= 1  # the Kabsch residual jumped
    t = log["t"]
    R_true = log["R_ClB_true"]
    before = np.searchsorted(t, 1.95)
    moved_by = rotation_angle_deg(R_true[before], R_true[-1])[0]
    assert moved_by > 8.0  # the rig really turned (about 10 deg)
    assert m["orientation_estimate_error_deg"] < 3.0  # measured 1.2 deg at the end
    assert np.any(log["mode"] == float(Mode.HOLD_RIG_MOVED))
    rig = next(r for r in m["resumes"] if r["cause"] == "rig_moved")
    # From the move (2 s, during the occlusion to 3.5 s) to TRACKING with a valid refit.
    assert rig["resumed"] is True
    assert rig["time_to_resume_s"] < 3.0  # measured 2.36 s
    assert m["final_task_error_mm"] < 15.0  # measured 6.5 mm


def test_without_the_hold_limit_a_moved_rig_holds_forever():
    """The must-fail twin: an arm held still gives the restarted window no spread."""
    log, m = run("hri_move_rig", "controller.supervisor.rig_moved_max_hold_s=0")
    rig = next(r for r in m["resumes"] if r["cause"] == "rig_moved")
    assert rig["resumed"] is False
    assert log["mode"][-1] == float(Mode.HOLD_RIG_MOVED)


# ---- end-effector marker lost (issue 4 item 2) ---------------------------------------------
MARKER_HIDDEN = (1.0, 1.6)


def test_marker_lost_predicts_from_the_encoders_then_holds_and_resumes():
    log, m = run("hri_target_lost", "target.occlusions=[]", "duration_s=2.0",
                 f"cameras.end_effector_occlusions=[[{MARKER_HIDDEN[0]}, {MARKER_HIDDEN[1]}]]")
    _assert_safe(m)
    t, mode = log["t"], log["mode"]
    start, end = MARKER_HIDDEN
    # The EKF keeps predicting the marker from the joint encoders: still servoing, and the
    # task error stays bounded (measured 28 mm at most, it was 25 mm when the marker hid).
    predicting = (t >= start) & (t < start + 0.15)
    assert np.all(mode[predicting] == float(Mode.TRACKING))
    e = np.linalg.norm(task_error_vectors_mm(log), axis=1)
    assert e[predicting].max() < 40.0
    # Then a bounded time later (the EKF's 0.2 s staleness, below marker_lost_after_s) it holds.
    held = np.flatnonzero((t >= start) & (mode == float(Mode.HOLD_MARKER_LOST)))
    assert held.size and 0.15 <= t[held[0]] - start <= 0.35  # measured 0.19 s
    holding = (t >= start + 0.25) & (t < end)
    assert np.all(mode[holding] == float(Mode.HOLD_MARKER_LOST))
    assert np.abs(log["v"][(t >= start + 0.5) & (t < end), :3]).max() < 0.04
    back = np.flatnonzero((t >= end) & (mode == float(Mode.TRACKING)))
    assert back.size and t[back[0]] - end < 0.1  # measured 0.022 s
