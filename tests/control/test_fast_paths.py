"""Cheaper forms used on the 1 kHz path give the same numbers as the general ones."""

from __future__ import annotations

import numpy as np

from stereo_vs.control import adaptive, modes
from stereo_vs.control import sliding_mode as sm
from stereo_vs.robot.friction import saturate_torque_command


def test_a_diagonal_gain_as_a_vector_gives_the_same_product():
    rng = np.random.default_rng(5)
    for n in (3, 18):
        K = np.diag(rng.uniform(0.1, 50.0, n))
        vector = sm.diagonal_as_vector(K)
        assert vector.shape == (n,)
        for _ in range(10):
            x = rng.normal(scale=100.0, size=n)
            np.testing.assert_array_equal(sm.apply_gain(vector, x), sm.apply_gain(K, x))
    full = np.array([[1.0, 0.2, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]])
    np.testing.assert_array_equal(sm.diagonal_as_vector(full), full)  # not diagonal: kept
    np.testing.assert_array_equal(sm.diagonal_as_vector([1.0, 2.0]), [1.0, 2.0])
    assert sm.diagonal_as_vector(4.0).shape == ()


def test_saturation_equals_numpy_clip_including_nan_and_scalar_limits():
    rng = np.random.default_rng(9)
    limit = rng.uniform(1.0, 300.0, 6)
    for _ in range(20):
        tau = rng.normal(scale=300.0, size=6)
        tau[rng.integers(6)] = np.nan
        clipped, mask = adaptive.saturate(tau, limit)
        np.testing.assert_array_equal(clipped, np.clip(tau, -limit, limit))
        np.testing.assert_array_equal(mask, np.abs(tau) > limit)
        np.testing.assert_array_equal(adaptive.saturate(tau, 50.0)[0], np.clip(tau, -50.0, 50.0))
        applied = saturate_torque_command(tau, limit)
        np.testing.assert_array_equal(
            applied, np.clip(np.where(np.isfinite(tau), tau, 0.0), -limit, limit)
        )


def test_mode_from_value_reads_every_mode_and_refuses_the_rest():
    for mode in modes.Mode:
        assert modes.mode_from_value([float(mode)]) is mode
    for bad in ([0.5], [np.nan], [-1.0], [99.0], [np.inf]):
        assert modes.mode_from_value(bad) is modes.Mode.HOLD_FAULT
