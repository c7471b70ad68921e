"""Calibration errors are not rig moves (issue 11 item 3): on tx90_circle, 3 s (the start-up
identification, then tracking; the first rig move is at 4 s), a coarse calibration neither
restarts the orientation window nor spoils the tracking with the shipped estimation (the
affine fit of the window, the EKF's retry at the rig's model error); the faithful rotation
fit with the faithful rig-move test reads the same error as a moved rig."""

import numpy as np
import pytest

from stereo_vs.metrics import task_error_vectors_mm
from stereo_vs.scenario import load_scenario
from stereo_vs.simulation import run_scenario
from stereo_vs.vision.orientation_step import STATUS_RESTARTS

pytestmark = pytest.mark.slow

FAITHFUL = ["controller.estimation.orientation_fit=rotation",
            "controller.estimation.orientation_jump_test=absolute",
            "controller.estimation.ekf_model_error_px=0"]


def _run(overrides):
    scenario = load_scenario("tx90_circle", ["duration_s=3", "seed=2", *overrides])
    log = run_scenario(scenario).log
    t = np.asarray(log["t"]).reshape(-1)
    error = np.linalg.norm(task_error_vectors_mm(log), axis=1)
    tracking = t >= 2.0
    restarts = float(np.asarray(log["orientation_status"])[-1, STATUS_RESTARTS])
    return float(np.sqrt(np.mean(error[tracking] ** 2))), restarts


@pytest.mark.parametrize("knob", ["controller.knowledge.focal_error_fraction=0.3",
                                  "controller.knowledge.focal_error_fraction=-0.3",
                                  "controller.knowledge.principal_point_offset_px=[-40, 30]"])
def test_a_coarse_calibration_neither_restarts_nor_spoils_the_tracking(knob):
    rms_mm, restarts = _run([knob])
    assert restarts == 0
    assert rms_mm < 8.0


def test_the_faithful_fit_reads_a_focal_error_as_rig_moves():
    _, restarts = _run(["controller.knowledge.focal_error_fraction=0.3", *FAITHFUL])
    assert restarts >= 1
