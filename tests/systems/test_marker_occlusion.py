"""MarkerOcclusion: the marker's position passes through except inside its intervals."""

import numpy as np

from stereo_vs.systems.marker_occlusion import MarkerOcclusion


def test_marker_is_nan_exactly_inside_the_half_open_intervals():
    dut = MarkerOcclusion([[1.0, 1.5], [2.0, 2.25]])
    context = dut.CreateDefaultContext()
    p = np.array([0.1, -0.8, 0.6])
    dut.get_input_port().FixValue(context, p)
    for t, hidden in ((0.999, False), (1.0, True), (1.499, True), (1.5, False),
                      (2.1, True), (2.25, False)):
        context.SetTime(t)
        out = dut.get_output_port().Eval(context)
        if hidden:
            assert np.isnan(out).all(), t
        else:
            np.testing.assert_array_equal(out, p)
