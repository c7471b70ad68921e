"""The run's numbers (``metrics.json``): pure NumPy over the log dict of ``stereo_vs.simulation``.

Every metric is defined precisely in ``docs/metrics.md``; this module is the one place it is
computed. The result is JSON-serialisable: Python floats, ints, bools and ``None`` where a
metric is undefined (no perturbations, an empty window, a non-finite input); never NaN.

Names: the task error is ``e(t) = |p_W_end_effector(t) - p_W_target(t)|`` (true positions,
world frame) in mm; the visual error is ``|X_s(t) - X_s_desired(t)|`` in px. The controller's
belief of the same vector is ``X_s`` and ``X_s_desired`` mapped back through the virtual camera
(eqs. 2-8 inverted, :func:`virtual_to_Cl`), in the left camera's frame.
"""

from __future__ import annotations

import math

import numpy as np

from stereo_vs.control.modes import Mode
from stereo_vs.scenario import perturbation_times

#: Log keys that come from the controller Diagram (``simulation.CONTROLLER_LOGS``); a
#: non-finite value in any of them sets ``nan_detected``.
CONTROLLER_OUTPUT_KEYS = (
    "tau_commanded",
    "R_ClB_estimate",
    "X_s",
    "X_s_desired",
    "S_s_delta",
    "mode",
    "orientation_status",
    "torque_status",
    "Theta_hat",
)

# torque_status layout (stereo_vs.systems.torque_output): saturated ticks per joint, total
# ticks, non-finite ticks; all cumulative since t = 0.
_SATURATED = slice(0, 6)
_TICKS = 6
_NONFINITE = 7
# orientation_status layout: valid, residual [m], points, restarts, reason.
_RESTARTS = 3

#: Every key :func:`compute_metrics` returns (the CLI test checks metrics.json against it).
METRIC_KEYS = (
    "steady_task_error_rms_mm",
    "steady_visual_error_rms_px",
    "final_task_error_mm",
    "max_task_error_mm",
    "peak_task_error_after_perturbation_mm",
    "recovery_time_s",
    "recovered",
    "perturbations",
    "max_torque_fraction",
    "torque_limit_exceeded",
    "torque_limits_lifted",
    "saturation_fraction",
    "saturation_fraction_per_joint",
    "orientation_estimate_error_deg",
    "orientation_restarts",
    "time_in_hold_s",
    "nan_detected",
    "converged",
    "recovered_task_error_mm",
    "settling_time_s",
    "max_task_error_before_first_fit_mm",
    "estimation_error_rms_mm",
    "control_error_rms_mm",
    "evaluation_window_s",
    "sim_time_s",
    "wall_time_s",
    "realtime_factor",
    "min_obstacle_distance_m",
    "min_self_distance_m",
    "min_table_clearance_m",
    "min_elbow_margin_deg",
    "time_lost_s",
    "time_to_resume_s",
    "resumed",
    "resumes",
)

#: ``clearance`` log columns (the station's ``truth.clearance``) -> metric keys.
CLEARANCE_KEYS = (
    "min_obstacle_distance_m",
    "min_self_distance_m",
    "min_table_clearance_m",
    "min_elbow_margin_deg",
)


def _finite_or_none(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def task_error_vectors_mm(log: dict) -> np.ndarray:
    """(N, 3) ``p_W_end_effector - (p_W_target + desired_offset_W)`` [mm, world axes].

    ``desired_offset_W`` is the scenario's standoff (``controller.desired_offset_B`` in world
    axes); zero when the log has none.
    """
    offset = np.asarray(log.get("desired_offset_W", np.zeros(3)), float).reshape(3)
    return 1000.0 * (np.asarray(log["p_W_end_effector"], float)
                     - np.asarray(log["p_W_target"], float) - offset).reshape(-1, 3)


def visual_error_vectors_px(log: dict) -> np.ndarray:
    """(N, 3) ``X_s - X_s_desired`` [px]."""
    return (np.asarray(log["X_s"], float) - np.asarray(log["X_s_desired"], float)).reshape(-1, 3)


def rotation_angle_deg(R_a, R_b) -> np.ndarray:
    """Geodesic angle of ``R_a^T R_b`` [deg] for (..., 9) row-major or (..., 3, 3) inputs.

    ``atan2(|vee(R - R^T)| / 2, (trace R - 1) / 2)``: accurate near 0 and near 180 deg, where
    ``arccos`` of the trace loses digits. Non-finite inputs give NaN in that entry.
    """
    A = np.asarray(R_a, float).reshape(-1, 3, 3)
    B = np.asarray(R_b, float).reshape(-1, 3, 3)
    R = np.einsum("nji,njk->nik", A, B)  # A^T B
    vee = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]],
                   axis=-1)
    cos = (np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0
    return np.degrees(np.arctan2(np.linalg.norm(vee, axis=-1) / 2.0, cos))


def evaluation_window_mask(t, window_s: float) -> np.ndarray:
    """Samples with ``t >= t[-1] - window_s`` (the whole run when it is shorter)."""
    t = np.asarray(t, float)
    if t.size == 0:
        return np.zeros(0, bool)
    return t >= t[-1] - float(window_s) - 1e-12


def rms(values) -> float | None:
    """Root mean square over the finite entries; ``None`` when there are none."""
    x = np.asarray(values, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return None
    return float(np.sqrt(np.mean(x * x)))


def perturbation_segments(t, perturbation_times_s) -> list[tuple[float, float, np.ndarray]]:
    """``(t_k, t_end_k, mask)`` per perturbation inside the run, sorted by time.

    A segment runs from the perturbation to the next one (exclusive) or to the last sample
    (inclusive). Perturbations after the last sample have no segment.
    """
    t = np.asarray(t, float)
    if t.size == 0:
        return []
    times = sorted(float(p) for p in perturbation_times_s if float(p) <= t[-1])
    out = []
    for k, start in enumerate(times):
        if k + 1 < len(times):
            end = times[k + 1]
            mask = (t >= start) & (t < end)
        else:
            end = float(t[-1])
            mask = t >= start
        out.append((start, end, mask))
    return out


def moving_rms(t, values, window_s: float) -> np.ndarray:
    """RMS of ``values`` over the trailing ``window_s`` at each sample (non-finite -> inf).

    A sample's window holds the samples in ``(t_i - window_s, t_i]``; ``window_s <= 0`` returns
    the absolute values unchanged.
    """
    t = np.asarray(t, float)
    v = np.asarray(values, float)
    if window_s <= 0.0 or v.size == 0:
        return np.abs(v)
    finite = np.isfinite(v)
    squares = np.concatenate([[0.0], np.cumsum(np.where(finite, v * v, 0.0))])
    bad = np.concatenate([[0], np.cumsum(~finite)])
    first = np.searchsorted(t, t - window_s, side="right")
    last = np.arange(v.size) + 1
    count = last - first
    out = np.sqrt((squares[last] - squares[first]) / np.maximum(count, 1))
    out[(bad[last] - bad[first]) > 0] = np.inf
    return out


def recovery_time(t, error, start: float, end: float, threshold: float) -> tuple[float, bool]:
    """Time from ``start`` until ``error`` stays ``<= threshold`` up to the segment's end.

    ``t``, ``error``: the segment's samples. A non-finite error counts as above the
    threshold. Returns ``(time, recovered)``; never within the threshold at the last sample:
    ``(end - start, False)``.
    """
    t = np.asarray(t, float)
    within = np.isfinite(error) & (np.asarray(error, float) <= threshold)
    if t.size == 0 or not within[-1]:
        return float(end - start), False
    outside = np.flatnonzero(~within)
    first_stay = 0 if outside.size == 0 else outside[-1] + 1
    return float(t[first_stay] - start), True


def recovery_within(t, error, start: float, end: float, threshold: float, hold_s: float
                    ) -> tuple[float, bool]:
    """:func:`recovery_time` that also needs the error to stay within ``threshold`` for at
    least ``hold_s`` before ``end``: ``(time, True)`` or ``(end - start, False)``.

    A segment that only gets within the threshold in its last ``hold_s`` has not shown that
    it holds there: not recovered.
    """
    t = np.asarray(t, float)
    time, ok = recovery_time(t, error, start, end, threshold)
    if not ok or end - (start + time) < hold_s - 1e-9:
        return float(end - start), False
    return time, True


def settling_time(t, error, threshold: float, hold_s: float) -> float | None:
    """First time [s, run time] from which ``error`` stays ``<= threshold`` to the end of the
    run, which must be at least ``hold_s`` later; ``None`` when it never settles."""
    t = np.asarray(t, float)
    if t.size == 0:
        return None
    time, ok = recovery_within(t, error, float(t[0]), float(t[-1]), threshold, hold_s)
    return float(t[0] + time) if ok else None


def max_before_first_fit(error, orientation_status) -> float | None:
    """Max of the finite ``error`` before the first sample whose orientation estimate is valid
    (``orientation_status[:, 0] == 1``: the first accepted Kabsch fit, eq. 15).

    ``None`` when no fit ever became valid or when the first sample already has one (nothing
    before it), or when no sample before it is finite.
    """
    status = np.asarray(orientation_status, float).reshape(-1, 5)
    valid = np.flatnonzero(status[:, 0] > 0.5)
    if valid.size == 0 or valid[0] == 0:
        return None
    before = np.asarray(error, float)[: valid[0]]
    before = before[np.isfinite(before)]
    return float(np.max(before)) if before.size else None


def virtual_to_Cl(virtual_camera, R_VCl, X_s) -> np.ndarray:
    """Eqs. (3)-(8) inverted (theta = 0): ``X_s = [x_v1, x_v2, y_v2]`` [px] -> ``p_Cl`` [m].

    ``virtual_camera`` = ``[lam, o11, o21, o22, fb, cx, cy]`` (``stereo_vs.vision.
    virtual_camera.VirtualCamera``), ``R_VCl`` (9,) row-major or (3, 3). With
    ``u = (x_v1 - cx) / fb``, ``w = (x_v2 - cx) / fb``, ``h = (y_v2 - cy) / fb``: eq. 6 gives
    ``x_V + u y_V = o11 + u lam``, eq. 5 ``y_V = o21 + w (x_V + lam)`` and
    ``z_V = o22 + h (x_V + lam)``; then ``p_Cl = R_VCl^T X_V`` (eq. 2). Batched (N, 3); a
    singular point (``1 + u w = 0``) or a non-finite input gives NaN in that row.
    """
    lam, o11, o21, o22, fb, cx, cy = (float(v) for v in np.asarray(virtual_camera, float))
    X = np.asarray(X_s, float).reshape(-1, 3)
    u, w, h = (X[:, 0] - cx) / fb, (X[:, 1] - cx) / fb, (X[:, 2] - cy) / fb
    det = 1.0 + u * w
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(det != 0.0, (o11 + u * (lam - o21) - u * w * lam) / det, np.nan)
    X_V = np.column_stack([x, o21 + w * (x + lam), o22 + h * (x + lam)])
    return X_V @ np.asarray(R_VCl, float).reshape(3, 3)  # rows: (R_VCl^T X_V)^T


def believed_error_vectors_mm(log: dict) -> np.ndarray | None:
    """(N, 3) the controller's belief of the end-effector-to-desired vector [mm, its Cl]:
    ``virtual_to_Cl(X_s) - virtual_to_Cl(X_s_desired)`` (both from its EKFs, the desired point
    with its standoff). ``None`` when the log lacks the virtual camera's constants
    (``virtual_camera``, ``R_VCl``)."""
    if "virtual_camera" not in log or "R_VCl" not in log:
        return None
    camera, R_VCl = log["virtual_camera"], log["R_VCl"]
    return 1000.0 * (virtual_to_Cl(camera, R_VCl, log["X_s"])
                     - virtual_to_Cl(camera, R_VCl, log["X_s_desired"]))


def true_error_vectors_Cl_mm(log: dict) -> np.ndarray:
    """(N, 3) the true task error vector in the true left camera's axes [mm]:
    ``R_WCl^T (p_W_end_effector - p_W_target - desired_offset_W)``."""
    R_WCl = np.asarray(log["X_WCl"], float).reshape(-1, 12)[:, :9].reshape(-1, 3, 3)
    return np.einsum("nji,nj->ni", R_WCl, task_error_vectors_mm(log))


def saturation_fractions(torque_status) -> tuple[float | None, list[float | None]]:
    """(any-joint fraction, per-joint fractions) of controller ticks that saturated.

    Per joint: exact, the last sample's saturated count over its total ticks. Any joint:
    between two log samples the number of ticks with at least one joint saturated is at
    least the largest per-joint increment (and at most min(sum of increments, ticks)); the
    lower bound ``max_j increment_j`` is used, summed over samples. It is exact when the log
    period equals the controller period or when the joints saturate at the same ticks.
    """
    status = np.asarray(torque_status, float).reshape(-1, 8)
    if status.shape[0] == 0 or not np.all(np.isfinite(status[-1, : _TICKS + 1])):
        return None, [None] * 6
    ticks = status[-1, _TICKS]
    if ticks <= 0:
        return None, [None] * 6
    per_joint = [float(c / ticks) for c in status[-1, _SATURATED]]
    counts = np.vstack([np.zeros((1, 6)), status[:, _SATURATED]])
    increments = np.clip(np.diff(counts, axis=0), 0.0, None)
    any_joint = float(np.sum(np.max(increments, axis=1)) / ticks)
    return min(any_joint, 1.0), per_joint


def time_in_hold_s(t, mode) -> float:
    """Time with ``mode != TRACKING`` (0), each sample holding until the next one [s].

    A non-finite mode counts as a hold (the supervisor reads it as HOLD_FAULT).
    """
    t = np.asarray(t, float)
    mode = np.asarray(mode, float).reshape(-1)
    if t.size < 2:
        return 0.0
    holding = ~(np.isfinite(mode[:-1]) & (mode[:-1] == 0.0))
    return float(np.sum(np.diff(t)[holding]))


def time_in_mode_s(t, mode, value) -> float:
    """Time with ``mode == value``, each sample holding until the next one [s]."""
    t = np.asarray(t, float)
    mode = np.asarray(mode, float).reshape(-1)
    if t.size < 2:
        return 0.0
    return float(np.sum(np.diff(t)[mode[:-1] == float(value)]))


def resume_events(scenario, t_end: float) -> list[tuple[float, str]]:
    """``(time_s, cause)`` of the scenario's re-acquisitions inside the run, sorted by time.

    ``"target_visible"`` at the end of each ``target.occlusions`` interval, ``"rig_moved"`` at
    the start of each rig move (``cameras.rig_poses[1:]``), both only when ``<= t_end``.
    """
    events = [(float(end), "target_visible") for _, end in scenario.target.occlusions]
    events += [(float(p.time_s), "rig_moved") for p in scenario.cameras.rig_poses[1:]]
    return sorted(e for e in events if e[0] <= t_end)


def time_to_resume(t, mode, orientation_status, time_s: float, cause: str
                   ) -> tuple[float, bool]:
    """``(time from time_s until the mode is TRACKING again [s], resumed)`` for one event.

    ``t``, ``mode``, ``orientation_status`` (N, 5) are the whole run's samples. The resume
    is the first TRACKING sample at or after the detection: ``time_s`` itself for
    ``"target_visible"``; for ``"rig_moved"`` the first sample after ``time_s`` whose restart
    count exceeds the count at ``time_s`` (the rig move as the supervisor learns it;
    ``time_s`` when no restart followed), and the orientation estimate must be valid again
    at the resume (re-estimated, not only servoing on the old one). Never: ``(t_end -
    time_s, False)``.
    """
    t = np.asarray(t, float)
    mode = np.asarray(mode, float).reshape(-1)
    start = int(np.searchsorted(t, time_s - 1e-12))
    if start >= t.size:
        return 0.0, False
    detect = start
    resumed = mode == float(Mode.TRACKING)
    if cause == "rig_moved":
        status = np.asarray(orientation_status, float).reshape(-1, 5)
        restarts = status[:, _RESTARTS]
        later = np.flatnonzero(restarts[start:] > restarts[start])
        detect = start + int(later[0]) if later.size else start
        resumed = resumed & (status[:, 0] > 0.5)
    tracking = np.flatnonzero(resumed[detect:])
    if tracking.size == 0:
        return float(t[-1] - time_s), False
    return float(t[detect + tracking[0]] - time_s), True


def nan_detected(log: dict) -> bool:
    """Any non-finite value in a logged controller output, or a counted non-finite torque."""
    for key in CONTROLLER_OUTPUT_KEYS:
        if key in log and not np.all(np.isfinite(np.asarray(log[key], float))):
            return True
    status = np.asarray(log.get("torque_status", np.zeros((0, 8))), float).reshape(-1, 8)
    return bool(status.shape[0] > 0 and status[-1, _NONFINITE] > 0)


def clearance_minima(log: dict) -> dict:
    """The run's minimum of each true clearance; None where nothing was measured.

    The monitor reports +inf when there is nothing to measure (no obstacle, no table): that
    is ``None`` here, never a number.
    """
    values = log.get("clearance")
    if values is None:
        return dict.fromkeys(CLEARANCE_KEYS)
    values = np.asarray(values, float).reshape(-1, len(CLEARANCE_KEYS))
    out = {}
    for k, key in enumerate(CLEARANCE_KEYS):
        column = values[:, k]
        column = column[~np.isnan(column)]
        out[key] = _finite_or_none(np.min(column)) if column.size else None
    return out


def compute_metrics(log: dict, scenario, wall_time_s: float, sim_time_s: float | None = None
                    ) -> dict:
    """The metrics of one run (``docs/metrics.md``), JSON-serialisable, never NaN.

    Args:
        log: the dict of ``stereo_vs.simulation.collect_log`` (N samples).
        scenario: the run's ``Scenario`` (reads ``evaluation`` and
            ``robot.torque_limits_lifted``).
        wall_time_s: wall-clock time of the simulation [s].
        sim_time_s: simulated time [s]; defaults to the last log sample's time.
    """
    evaluation = scenario.evaluation
    t = np.asarray(log["t"], float).reshape(-1)
    if sim_time_s is None:
        sim_time_s = float(t[-1]) if t.size else 0.0
    e = np.linalg.norm(task_error_vectors_mm(log), axis=1)
    e_visual = np.linalg.norm(visual_error_vectors_px(log), axis=1)
    window = evaluation_window_mask(t, evaluation.window_s)
    steady = rms(e[window])
    nan = nan_detected(log)

    threshold = float(evaluation.recovered_task_error_mm)
    hold = float(evaluation.recovered_hold_s)
    perturbations = []
    for start, end, mask in perturbation_segments(t, perturbation_times(scenario)):
        finite = e[mask][np.isfinite(e[mask])]
        peak = float(np.max(finite)) if finite.size else None
        # The task error is noisy at the sample level; "back within the bound and staying
        # there" is judged on its moving RMS (docs/metrics.md).
        smoothed = moving_rms(t[mask], e[mask], evaluation.recovery_smoothing_s)
        recovery, recovered = recovery_within(t[mask], smoothed, start, end, threshold, hold)
        relative, recovered_relative = None, None
        if steady is not None:  # the former rule, relative to the run's own steady level
            relative, recovered_relative = recovery_time(t[mask], smoothed, start, end,
                                                         2.0 * steady)
        perturbations.append({"time_s": start, "peak_task_error_mm": peak,
                              "recovery_time_s": recovery, "recovered": recovered,
                              "recovery_time_relative_s": relative,
                              "recovered_relative": recovered_relative})
    peaks = [p["peak_task_error_mm"] for p in perturbations if p["peak_task_error_mm"] is not None]
    recoveries = [p["recovery_time_s"] for p in perturbations if p["recovery_time_s"] is not None]
    recovered_flags = [p["recovered"] for p in perturbations if p["recovered"] is not None]

    tau = np.abs(np.asarray(log["tau_commanded"], float).reshape(-1, 6))
    limit = np.asarray(log["torque_limit"], float).reshape(6)
    fraction = tau / limit
    fraction = fraction[np.isfinite(fraction)]
    max_torque_fraction = float(np.max(fraction)) if fraction.size else None
    saturation, saturation_per_joint = saturation_fractions(log["torque_status"])

    R_est = np.asarray(log["R_ClB_estimate"], float).reshape(-1, 9)
    R_true = np.asarray(log["R_ClB_true"], float).reshape(-1, 9)
    orientation_error = (_finite_or_none(rotation_angle_deg(R_est[-1], R_true[-1])[0])
                         if R_est.shape[0] else None)
    status = np.asarray(log["orientation_status"], float).reshape(-1, 5)
    restarts = (int(status[-1, _RESTARTS])
                if status.shape[0] and math.isfinite(status[-1, _RESTARTS]) else None)
    finite_e = e[np.isfinite(e)]
    wall = float(wall_time_s)
    resumes = []
    for time_s, cause in resume_events(scenario, float(t[-1]) if t.size else -np.inf):
        delay, resumed = time_to_resume(t, log["mode"], status, time_s, cause)
        resumes.append({"time_s": time_s, "cause": cause, "time_to_resume_s": delay,
                        "resumed": resumed})

    believed = believed_error_vectors_mm(log)
    if believed is None:
        estimation, control = None, None
    else:
        truth_Cl = true_error_vectors_Cl_mm(log)
        estimation = rms(np.linalg.norm(truth_Cl - believed, axis=1)[window])
        control = rms(np.linalg.norm(believed, axis=1)[window])

    metrics = {
        "steady_task_error_rms_mm": steady,
        # Undefined (None) when the controller never tracked in the window: X_s and
        # X_s_desired then hold no measurement, and their difference is not an error.
        "steady_visual_error_rms_px": (rms(e_visual[window]) if np.any(
            np.asarray(log["mode"]).reshape(-1)[window] == int(Mode.TRACKING)) else None),
        "final_task_error_mm": _finite_or_none(e[-1]) if e.size else None,
        "max_task_error_mm": float(np.max(finite_e)) if finite_e.size else None,
        "peak_task_error_after_perturbation_mm": max(peaks) if peaks else None,
        "recovery_time_s": max(recoveries) if recoveries else None,
        "recovered": all(recovered_flags) if recovered_flags else None,
        "perturbations": perturbations,
        "max_torque_fraction": max_torque_fraction,
        "torque_limit_exceeded": bool(max_torque_fraction is not None
                                      and max_torque_fraction > 1.0),
        "torque_limits_lifted": bool(scenario.robot.torque_limits_lifted),
        "saturation_fraction": saturation,
        "saturation_fraction_per_joint": saturation_per_joint,
        "orientation_estimate_error_deg": orientation_error,
        "orientation_restarts": restarts,
        "time_in_hold_s": time_in_hold_s(t, log["mode"]),
        "nan_detected": nan,
        "converged": bool(steady is not None and not nan
                          and steady < evaluation.converged_task_error_mm),
        "recovered_task_error_mm": threshold,
        "settling_time_s": settling_time(
            t, moving_rms(t, e, evaluation.recovery_smoothing_s), threshold, hold),
        "max_task_error_before_first_fit_mm": max_before_first_fit(e, status),
        "estimation_error_rms_mm": estimation,
        "control_error_rms_mm": control,
        "evaluation_window_s": float(evaluation.window_s),
        "sim_time_s": float(sim_time_s),
        "wall_time_s": wall,
        "realtime_factor": float(sim_time_s) / wall if wall > 0 else None,
        **clearance_minima(log),
        "time_lost_s": time_in_mode_s(t, log["mode"], Mode.HOLD_TARGET_LOST),
        "time_to_resume_s": max((r["time_to_resume_s"] for r in resumes), default=None),
        "resumed": all(r["resumed"] for r in resumes) if resumes else None,
        "resumes": resumes,
    }
    return metrics
