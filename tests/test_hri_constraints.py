"""The Section IV constraint scenarios (paper Fig. 5 a-b, 6 c-f), each with its must-fail twin.

Every scenario runs headless through ``run_scenario`` and is judged with ``compute_metrics``
and the log; the twin is the same scenario with the one force switched off by an override,
and must show the violation the force prevents (so each behaviour test has teeth). The true
clearances come from the station's ``ClearanceMonitor`` (exact shapes of the simulated arm),
never from the controller's own model.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from stereo_vs.metrics import CLEARANCE_KEYS, compute_metrics
from stereo_vs.scenario import load_scenario
from stereo_vs.simulation import run_scenario
from stereo_vs.systems.constraint_forces import STATUS

# Behaviour bounds (the YAMLs' comments give the measured numbers).
ELBOW_MARGIN_MIN_DEG = 15.0  # hri_singularity: the barrier's band is 30 deg
STILL_WINDOW_S = 0.5  # "no oscillation" is judged over the last STILL_WINDOW_S of the run
STILL_JOINT_SPEED_RMS_DEG_S = 5.0  # RMS of each of q1..q3's velocity in that window
STILL_Q3_PEAK_TO_PEAK_DEG = 2.0
TWIN_ELBOW_MARGIN_MAX_DEG = 3.0  # without the barrier the arm reaches q3 ~ 0
CLEARANCE_MIN_M = 0.01  # table and self: the closest link stays at least this far away
OBSTACLE_CLEARANCE_MIN_M = 0.005
OBSTACLE_FINAL_ERROR_MAX_MM = 30.0  # hri_obstacle: tracking again behind the ball
OBSTACLE_BLOCKED_ERROR_MIN_MM = 50.0  # ... after being held off it while the cube was inside


@functools.cache
def _run(name: str, *overrides: str):
    """(scenario, log, metrics) of one run; cached, so each run happens once per session."""
    scenario = load_scenario(name, list(overrides))
    result = run_scenario(scenario)
    return scenario, result.log, compute_metrics(result.log, scenario, result.wall_time_s)


def _assert_sound(log, metrics):
    """No NaN anywhere downstream, every constraint evaluation accepted."""
    assert not metrics["nan_detected"]
    for key in ("q", "v", "tau_commanded", "clearance"):
        assert not np.isnan(np.asarray(log[key], float)).any(), key
    status = np.asarray(log["constraint_status"], float)
    assert np.all(status[:, STATUS["ok"]] == 1.0)
    assert status[-1, STATUS["bad_evaluations"]] == 0.0


def _contact_time_s(log, column: int) -> float:
    """Logged time [s] with a negative true clearance (penetration) in ``clearance[:, column]``."""
    log_period_s = float(np.median(np.diff(log["t"])))
    return float(np.count_nonzero(np.asarray(log["clearance"], float)[:, column] < 0.0)
                 * log_period_s)


def _assert_no_contact(log, metrics):
    """Every true clearance (obstacle, self, table) stays positive over the whole run."""
    for column, key in enumerate(CLEARANCE_KEYS[:3]):
        if metrics[key] is not None:  # None: nothing to measure (no obstacle)
            assert metrics[key] > 0.0, key
            assert _contact_time_s(log, column) == 0.0, key


# ---- hri_singularity (Fig. 6c) ---------------------------------------------------------
def test_singularity_elbow_barrier_holds_the_arm_short_of_q3_zero_without_oscillation():
    scenario, log, m = _run("hri_singularity")
    _assert_sound(log, m)
    # The premise: the target really is out of reach (the error stays open at the end).
    assert m["final_task_error_mm"] > 100.0
    assert m["min_elbow_margin_deg"] >= ELBOW_MARGIN_MIN_DEG
    t = np.asarray(log["t"])
    still = t >= t[-1] - STILL_WINDOW_S
    speed_rms = np.degrees(np.sqrt(np.mean(np.asarray(log["v"])[still, :3] ** 2, axis=0)))
    assert np.all(speed_rms < STILL_JOINT_SPEED_RMS_DEG_S), speed_rms
    assert np.ptp(np.degrees(np.asarray(log["q"])[still, 2])) < STILL_Q3_PEAK_TO_PEAK_DEG
    _assert_no_contact(log, m)


def test_singularity_twin_without_the_elbow_barrier_straightens_the_arm():
    _, log, m = _run("hri_singularity", "controller.constraints.elbow.enabled=false",
                     "duration_s=1.6")
    assert not m["nan_detected"]
    assert m["min_elbow_margin_deg"] < TWIN_ELBOW_MARGIN_MAX_DEG


# ---- hri_table (Fig. 6d), hri_self_collision (Fig. 5a, 6e) ------------------------------
def test_table_force_keeps_every_link_above_the_table():
    scenario, log, m = _run("hri_table")
    _assert_sound(log, m)
    # The premise: the target goes at least 0.1 m below the table top.
    assert np.min(np.asarray(log["p_W_target"])[:, 2]) < scenario.table.top_z - 0.1
    assert m["min_table_clearance_m"] > CLEARANCE_MIN_M
    _assert_no_contact(log, m)


def test_self_collision_force_keeps_the_links_apart():
    _, log, m = _run("hri_self_collision")
    _assert_sound(log, m)
    assert m["min_self_distance_m"] > CLEARANCE_MIN_M
    _assert_no_contact(log, m)


# ---- hri_obstacle (Fig. 5b, 6f) --------------------------------------------------------
def test_obstacle_force_keeps_the_arm_off_the_ball_and_tracking_resumes_behind_it():
    _, log, m = _run("hri_obstacle")
    _assert_sound(log, m)
    assert m["min_obstacle_distance_m"] > OBSTACLE_CLEARANCE_MIN_M
    _assert_no_contact(log, m)
    # Held off the ball while the cube was inside it (the force did act) ...
    assert m["max_task_error_mm"] > OBSTACLE_BLOCKED_ERROR_MIN_MM
    # ... and tracking again once the cube is clear of it.
    assert m["final_task_error_mm"] < OBSTACLE_FINAL_ERROR_MAX_MM


# ---- the distance twins ------------------------------------------------------------------
@pytest.mark.parametrize(("name", "force", "column", "overrides", "min_contact_s"), [
    ("hri_table", "table", 2, (), 0.2),
    ("hri_self_collision", "self_collision", 1, (), 0.2),
    ("hri_obstacle", "obstacles", 0, ("duration_s=1.2",), 0.1),
])
def test_twin_without_its_distance_force_makes_contact(name, force, column, overrides,
                                                       min_contact_s):
    _, log, m = _run(name, f"controller.constraints.{force}.enabled=false", *overrides)
    assert not m["nan_detected"]
    # The simulated plant has collision geometry on the arm, the table and the obstacles: the
    # arm is stopped by contact with a small penetration (point contact), held for a while
    # rather than grazed once.
    assert m[CLEARANCE_KEYS[column]] < 0.0
    assert _contact_time_s(log, column) >= min_contact_s
