"""Fig. 3 renders from synthetic logs (good, NaN-ridden, single-sample) at the stated size."""

import cv2
import numpy as np
import pytest
from pydrake.math import RollPitchYaw, RotationMatrix
from scipy.spatial.transform import Rotation

from stereo_vs.plotting import DPI, FIGURE_SIZE_IN, plot_figure3, roll_pitch_yaw_deg

EXPECTED_PX = (round(FIGURE_SIZE_IN[1] * DPI), round(FIGURE_SIZE_IN[0] * DPI))  # rows, cols


def random_log(n=200, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    target = np.column_stack([0.2 * np.sin(10 * t), 0.2 * np.cos(10 * t) - 0.8,
                              np.full(n, 0.5)])
    R_WCl = Rotation.from_euler("xyz", rng.uniform(-1, 1, (n, 3))).as_matrix()
    R_true = Rotation.random(random_state=seed).as_matrix()
    return {
        "t": t,
        "p_W_target": target,
        "p_W_end_effector": target + rng.normal(0, 0.003, (n, 3)),
        "X_s": rng.uniform(100, 500, (n, 3)),
        "X_s_desired": rng.uniform(100, 500, (n, 3)),
        "X_WCl": np.column_stack([R_WCl.reshape(n, 9), rng.normal(size=(n, 3))]),
        "R_ClB_true": np.tile(R_true.ravel(), (n, 1)),
        "R_ClB_estimate": Rotation.random(n, random_state=seed + 1).as_matrix().reshape(n, 9),
        "perturbation_times_s": np.array([0.5, 1.2]),
    }


def png_shape(path):
    image = cv2.imread(str(path))
    assert image is not None, f"{path} is not a readable image"
    return image.shape[:2]


def test_figure3_png_has_the_stated_size(tmp_path):
    path = tmp_path / "sub" / "figure.png"
    fig = plot_figure3(random_log(), path, title="synthetic")
    assert path.stat().st_size > 10_000
    assert png_shape(path) == EXPECTED_PX
    assert fig.get_suptitle() == "synthetic"


def test_panel_a_plots_the_task_error_in_mm_and_marks_perturbations(tmp_path):
    log = random_log()
    fig = plot_figure3(log, None)
    ax_task = fig.axes[0]
    error_mm = 1000.0 * (log["p_W_end_effector"] - log["p_W_target"])
    lines = [line for line in ax_task.get_lines() if line.get_label().startswith("e_")]
    assert len(lines) == 3
    for k, line in enumerate(lines):
        np.testing.assert_allclose(line.get_ydata(), error_mm[:, k], atol=1e-12)
    for ax in fig.axes[:3]:
        vertical = [line.get_xdata()[0] for line in ax.get_lines()
                    if line.get_linestyle() == "--" and len(line.get_xdata()) == 2
                    and line.get_xdata()[0] == line.get_xdata()[1]]
        assert vertical == pytest.approx([0.5, 1.2])


def test_figure3_survives_nan(tmp_path):
    log = random_log(seed=2)
    log["p_W_end_effector"][50:80] = np.nan
    log["X_s"][:, 1] = np.nan  # a whole series missing
    log["R_ClB_estimate"][10] = np.nan
    log["X_WCl"][0] = np.nan
    path = tmp_path / "nan.png"
    plot_figure3(log, path)
    assert png_shape(path) == EXPECTED_PX


def test_figure3_survives_a_single_sample(tmp_path):
    log = {k: v[:1] if k != "perturbation_times_s" else v for k, v in random_log().items()}
    path = tmp_path / "one.png"
    plot_figure3(log, path)
    assert png_shape(path) == EXPECTED_PX


def test_roll_pitch_yaw_matches_drake():
    rotations = Rotation.random(40, random_state=5).as_matrix()
    got = roll_pitch_yaw_deg(rotations.reshape(-1, 9))
    for R, rpy in zip(rotations, got, strict=True):
        reference = RollPitchYaw(RotationMatrix(R)).vector()
        np.testing.assert_allclose(rpy, np.degrees(reference), atol=1e-9)


def test_figure3_survives_an_all_nan_log(tmp_path):
    log = random_log(seed=4)
    for key in ("p_W_target", "p_W_end_effector", "X_s", "X_WCl", "R_ClB_estimate"):
        log[key][:] = np.nan
    path = tmp_path / "all_nan.png"
    plot_figure3(log, path)
    assert png_shape(path) == EXPECTED_PX
