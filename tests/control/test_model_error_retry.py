"""The EKF's retry at the rig's model error (``EstimatorParams.model_error_px``): a frame whose
rays miss each other by a few pixels (a coarse calibration) is used, not refused into a
re-initialisation; a jump (a moved rig) is still refused frame after frame."""

import numpy as np
import pytest

from stereo_vs import measurement
from stereo_vs.control import estimator_step as es
from tests.control.test_steps import H, pixels_of, rig

MISS_PX = 5.0  # the right camera's rows off by this: no 3D point explains the pair


def _run(model_error_px, jump_at_frame=None, frames=12):
    r = rig()
    p = es.EstimatorParams(r, "target", q_jerk=10.0, pixel_std_px=0.5,
                           model_error_px=model_error_px)
    state = es.initial_state(p)
    truth = np.array([0.1, -0.05, 1.4])
    for k in range(frames * 30):
        frame = k // 30
        point = truth + (0.2 if jump_at_frame is not None and frame >= jump_at_frame else 0.0)
        pixels = pixels_of(r, point, 0.030 * frame)
        pixels[measurement.PER_CAMERA + measurement.V] += MISS_PX
        es.step(p, state, pixels, None, k * H)
    return {name: state["estimate_status"][es.STATUS_INDEX[name]]
            for name in ("accepted_count", "rejected_count", "reinitialisation_count")}


def test_a_calibration_miss_is_refused_without_the_retry_and_used_with_it():
    without, with_retry = _run(0.0), _run(2.0)
    assert without["rejected_count"] >= 5 and without["reinitialisation_count"] >= 1
    assert with_retry["rejected_count"] == 0 and with_retry["reinitialisation_count"] == 0
    assert with_retry["accepted_count"] == 11  # every frame after the initialising one


@pytest.mark.parametrize("model_error_px", [0.0, 2.0])
def test_a_jump_is_refused_frame_after_frame_and_re_initialises(model_error_px):
    status = _run(model_error_px, jump_at_frame=4, frames=16)
    assert status["rejected_count"] >= 5
    assert status["reinitialisation_count"] >= 1
