"""The reference limits beside the faithful law (stereo_vs/control/reference_step.py): S_q and
q_r'' clipped per joint, the integrals of eq. (20) held while a limit binds."""

import numpy as np

from stereo_vs.control import reference_step as rs
from stereo_vs.control.modes import Mode


def _inputs(dX=(0.0, 0.0, 0.0), qdot=(0.0, 0.0, 0.0)):
    z = np.zeros(3)
    return rs.ReferenceInputs(np.array(dX, float), z, z, z, z, (100.0 * np.eye(3)).ravel(),
                              np.zeros(9), np.array(qdot, float),
                              np.array([float(Mode.TRACKING)]))


def _params(**limits):
    return rs.ReferenceParams.make(np.full(3, 30.0), np.full(3, 8.0), np.full(3, 10.0), 20.0,
                                   0.05, **limits)


def _tracking_state():
    x = rs.initial_state()
    x[10] = float(Mode.TRACKING)  # already tracking: no restart on this tick
    return x


def test_limited_reference_clips_the_speed_error_and_the_acceleration():
    qr_dot, qr_ddot, bound = rs.limited_reference([1.0, 0.0, 0.0], np.array([0.0, 0.2, -0.1]),
                                                  np.array([50.0, -5.0, 0.0]), 0.5, 20.0)
    np.testing.assert_allclose(qr_dot, [0.5, 0.2, -0.1])
    np.testing.assert_allclose(qr_ddot, [20.0, -5.0, 0.0])
    assert bound
    _, _, bound = rs.limited_reference(np.zeros(3), np.full(3, 0.1), np.ones(3), 0.5, 20.0)
    assert not bound


def test_a_visual_jump_commands_at_most_the_limits_and_does_not_wind_up():
    u = _inputs(dX=(200.0, 0.0, 0.0))  # a 200 px jump: S_s = 6000 px/s
    faithful, limited = _params(), _params(speed_error_limit=0.5, acceleration_limit=50.0)
    x = _tracking_state()
    r_f = rs.evaluate(faithful, x, u, 1.0)
    r_l = rs.evaluate(limited, x, u, 1.0)
    assert np.abs(r_f.S_q).max() > 10.0  # the faithful law asks tens of rad/s
    assert np.abs(r_l.S_q).max() <= 0.5 + 1e-12
    assert np.abs(r_l.qr_ddot).max() <= 50.0 + 1e-12
    assert r_l.limited and not r_f.limited
    # the faithful integrals move, the limited ones hold
    assert np.any(rs.advance(faithful, r_f)[:6] != 0.0)
    np.testing.assert_array_equal(rs.advance(limited, r_l)[:6], 0.0)


def test_unbound_limits_change_nothing():
    u = _inputs(dX=(0.5, -0.2, 0.1), qdot=(0.01, 0.0, 0.0))
    x = _tracking_state()
    r_f = rs.evaluate(_params(), x, u, 1.0)
    r_l = rs.evaluate(_params(speed_error_limit=10.0, acceleration_limit=1e4), x, u, 1.0)
    np.testing.assert_array_equal(r_f.qr_dot, r_l.qr_dot)
    np.testing.assert_array_equal(r_f.qr_ddot, r_l.qr_ddot)
    np.testing.assert_array_equal(rs.advance(_params(), r_f), rs.advance(_params(), r_l))
