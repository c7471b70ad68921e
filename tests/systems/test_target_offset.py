import numpy as np
import pytest

from stereo_vs.systems.target_offset import TargetOffset, offset_point


def test_offset_is_fixed_in_the_base_frame():
    c, s = np.cos(0.3), np.sin(0.3)
    R_ClB = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    p = offset_point([0.1, 0.2, 1.5], R_ClB, np.array([0.0, 0.0, 0.1]))
    np.testing.assert_allclose(p, [0.1, 0.2, 1.6])
    p = offset_point([0.1, 0.2, 1.5], R_ClB, np.array([0.1, 0.0, 0.0]))
    np.testing.assert_allclose(p, [0.1 + 0.1 * c, 0.2 + 0.1 * s, 1.5])


def test_system_ports_and_value():
    dut = TargetOffset([0.0, 0.1, 0.0])
    assert [dut.get_input_port(i).get_name() for i in range(2)] == ["p_Cl", "R_ClB"]
    context = dut.CreateDefaultContext()
    dut.GetInputPort("p_Cl").FixValue(context, [1.0, 2.0, 3.0])
    dut.GetInputPort("R_ClB").FixValue(context, np.eye(3).ravel())
    np.testing.assert_allclose(dut.GetOutputPort("p_Cl_desired").Eval(context), [1.0, 2.1, 3.0])


def test_non_finite_offset_is_refused():
    with pytest.raises(ValueError, match="finite"):
        TargetOffset([0.0, np.nan, 0.0])
