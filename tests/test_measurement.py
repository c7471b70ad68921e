import numpy as np
import pytest

from stereo_vs import measurement


def test_pack_unpack_round_trip():
    vec = measurement.pack([10.0, 20.0], True, 0.03, [30.0, 40.0], True, 0.03)
    assert vec.shape == (measurement.SIZE,)
    pixels, valid, t = measurement.unpack(vec)
    np.testing.assert_array_equal(pixels, [[10, 20], [30, 40]])
    assert valid.all()
    np.testing.assert_array_equal(t, [0.03, 0.03])


def test_non_finite_pixels_are_flagged_and_zeroed():
    vec = measurement.pack([np.nan, 20.0], True, 0.0, [np.inf, 1.0], True, 0.0)
    assert np.all(np.isfinite(vec))
    _, valid, _ = measurement.unpack(vec)
    assert not valid.any()


def test_unknown_marker_is_an_error():
    with pytest.raises(ValueError, match="unknown marker"):
        measurement.port_name("elbow")
    assert measurement.port_name("target") == "target_stereo_pixels"
