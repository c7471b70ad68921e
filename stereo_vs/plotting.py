"""The paper's Fig. 3 (Sec. III-F simulation results) from a run's log, with matplotlib Agg.

(a) task-space errors x, y, z [mm]; (b) 3D visual-space errors [px]; (c) the true stereo
rig pose (left camera position [m] and roll/pitch/yaw [deg] from ``X_WCl``) with the error
of the controller's R_ClB estimate [deg] on the twin axis; (d) the 3D tracking trajectory,
target vs end-effector [m, world]. Perturbation times are dashed vertical lines in a-c.

The figure is drawn on a :class:`matplotlib.figure.Figure` with an Agg canvas (no pyplot, no
global state), so it works headless and in notebooks alike. NaN samples leave gaps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from stereo_vs.metrics import rotation_angle_deg, task_error_vectors_mm, visual_error_vectors_px

#: Figure size [in] and resolution [dpi]: the PNG is FIGURE_SIZE_IN * DPI pixels.
FIGURE_SIZE_IN = (12.0, 9.0)
DPI = 100

_AXES = ("x", "y", "z")


def roll_pitch_yaw_deg(R) -> np.ndarray:
    """(N, 3) roll, pitch, yaw [deg] of (N, 9) row-major rotations, Drake's convention.

    ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (``pydrake.math.RollPitchYaw``), pitch in [-90, 90].
    """
    R = np.asarray(R, float).reshape(-1, 3, 3)
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = np.arctan2(-R[:, 2, 0], np.hypot(R[:, 0, 0], R[:, 1, 0]))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return np.degrees(np.column_stack([roll, pitch, yaw]))


def _mark_perturbations(ax, perturbation_times_s) -> None:
    for k, time_s in enumerate(perturbation_times_s):
        ax.axvline(time_s, color="0.4", linestyle="--", linewidth=0.8,
                   label="perturbation" if k == 0 else None)


def _plot_series(ax, t, values, labels, colors=("C0", "C1", "C2"), **style) -> None:
    # A single sample draws no line segment: show the points as well.
    marker = "o" if t.size == 1 else None
    for k, (column, label) in enumerate(zip(np.asarray(values).T, labels, strict=True)):
        ax.plot(t, column, label=label, marker=marker, color=colors[k], **style)


def plot_figure3(log: dict, path=None, title: str | None = None) -> Figure:
    """Draws Fig. 3 a-d from ``log`` (``stereo_vs.simulation``'s dict) and saves it to ``path``.

    Args:
        log: needs ``t``, ``p_W_target``, ``p_W_end_effector``, ``X_s``, ``X_s_desired``,
            ``X_WCl``, ``R_ClB_true``, ``R_ClB_estimate``; ``perturbation_times_s`` optional.
        path: PNG (or any matplotlib format by suffix) to write; None: only return.
        title: the figure's title (e.g. the scenario name).

    Returns:
        The :class:`~matplotlib.figure.Figure` (``FIGURE_SIZE_IN`` at ``DPI``).
    """
    t = np.asarray(log["t"], float).reshape(-1)
    perturbations = [float(p) for p in np.asarray(log.get("perturbation_times_s", []), float)
                     if np.isfinite(p)]
    X_WCl = np.asarray(log["X_WCl"], float).reshape(-1, 12)
    orientation_error = rotation_angle_deg(log["R_ClB_estimate"], log["R_ClB_true"])

    fig = Figure(figsize=FIGURE_SIZE_IN, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    if title:
        fig.suptitle(title)
    ax_task = fig.add_subplot(2, 2, 1)
    ax_visual = fig.add_subplot(2, 2, 2, sharex=ax_task)
    ax_rig = fig.add_subplot(2, 2, 3, sharex=ax_task)
    ax_path = fig.add_subplot(2, 2, 4, projection="3d")

    # (a) task-space error, end-effector minus target, world axes.
    _plot_series(ax_task, t, task_error_vectors_mm(log), [f"e_{a}" for a in _AXES])
    ax_task.set(title="(a) task-space error", xlabel="t [s]", ylabel="error [mm]")
    # (b) 3D visual-space error X_s - X_s_desired.
    _plot_series(ax_visual, t, visual_error_vectors_px(log), [f"e_s,{a}" for a in _AXES])
    ax_visual.set(title="(b) 3D visual-space error", xlabel="t [s]", ylabel="error [px]")
    # (c) the true rig pose and the orientation estimate's error.
    _plot_series(ax_rig, t, X_WCl[:, 9:12], [f"p_{a}" for a in _AXES])
    ax_rig.set(title="(c) stereo rig (left camera, true)", xlabel="t [s]",
               ylabel="position [m, world]")
    ax_angles = ax_rig.twinx()
    _plot_series(ax_angles, t, roll_pitch_yaw_deg(X_WCl[:, :9]), ["roll", "pitch", "yaw"],
                 colors=("C4", "C5", "C6"), linestyle=":")
    _plot_series(ax_angles, t, orientation_error[:, None], ["R_ClB estimate error"],
                 colors=("k",), linestyle="-.")
    ax_angles.set_ylabel("angle [deg]")
    for ax in (ax_task, ax_visual, ax_rig):
        _mark_perturbations(ax, perturbations)
        ax.grid(True, alpha=0.3)
    ax_task.legend(loc="best", fontsize="small")
    ax_visual.legend(loc="best", fontsize="small")
    lines, labels = ax_rig.get_legend_handles_labels()
    more_lines, more_labels = ax_angles.get_legend_handles_labels()
    ax_rig.legend(lines + more_lines, labels + more_labels, loc="best", fontsize="x-small",
                  ncol=2)

    # (d) the tracking trajectory in task space.
    marker = "o" if t.size == 1 else None
    for key, label, style in (("p_W_target", "target", "g-"),
                              ("p_W_end_effector", "end-effector", "r--")):
        p = np.asarray(log[key], float).reshape(-1, 3)
        ax_path.plot(p[:, 0], p[:, 1], p[:, 2], style, label=label, marker=marker)
    ax_path.set(title="(d) tracking in task space", xlabel="x [m]", ylabel="y [m]",
                zlabel="z [m]")
    ax_path.legend(loc="upper right", fontsize="small")

    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=DPI)
    return fig
