"""Bumpless resume blend of the adaptive controller, and the bounded rig-moved hold.

The blend (``resume_blend_s``): on the tick the mode becomes TRACKING the torque equals the
hold torque exactly, halfway through it is the mean of the hold and tracking torques (the
smoothstep's midpoint), afterwards the tracking law alone; checked against the same
controller without the blend on the real TX90 regressor. The rig-moved latch clears after
``max_hold_s`` although the restarted orientation never becomes valid.
"""

import numpy as np
import pytest

from stereo_vs.control import adaptive, modes
from stereo_vs.control.modes import Mode
from stereo_vs.robot import regressor as robot_regressor
from stereo_vs.robot import tx90
from stereo_vs.systems.adaptive_controller import AdaptiveRegressorController

BLEND_S = 0.2
T_SWITCH = 1.001

@pytest.fixture(scope="module")
def theta():
    plant = tx90.make_tx90_plant(mass_scale=1.3, weld_wrist_at=np.radians([0.0, 33.8, 0.0]))
    return robot_regressor.lumped_parameters(plant)

def _update(dut, context):
    """One periodic update, applied to every state group."""
    new = dut.EvalUniquePeriodicDiscreteUpdate(context)
    for group in range(new.num_groups()):
        context.SetDiscreteState(group, new.get_vector(group).value())


def _controller(theta, blend_s):
    dut = AdaptiveRegressorController(robot_regressor.evaluate, theta, np.array([400., 400, 120]),
                                      0.02, np.array([60., 60, 20]), resume_blend_s=blend_s)
    context = dut.CreateDefaultContext()
    inputs = {"q": [-0.3, 0.5, 2.1], "qdot": [0.1, -0.2, 0.3], "qr_dot": [0.4, 0.1, -0.2],
              "qr_ddot": [3.0, -2.0, 5.0], "S_q": [-0.3, -0.3, 0.5],
              "mode": [float(Mode.HOLD_TARGET_LOST)]}
    for name, value in inputs.items():
        dut.GetInputPort(name).FixValue(context, np.asarray(value, float))
    context.SetTime(T_SWITCH - 1e-3)
    _update(dut, context)
    tau_hold = dut.GetOutputPort("tau_servo").Eval(context).copy()
    dut.GetInputPort("mode").FixValue(context, [float(Mode.TRACKING)])
    context.SetTime(T_SWITCH)
    return dut, context, tau_hold

def test_the_blend_starts_at_the_hold_torque_and_ends_at_the_tracking_torque(theta):
    dut, context, tau_hold = _controller(theta, BLEND_S)
    plain, plain_context, _ = _controller(theta, 0.0)
    tau_track = plain.GetOutputPort("tau_servo").Eval(plain_context).copy()
    assert np.linalg.norm(tau_track - tau_hold) > 10.0  # a real step without the blend
    np.testing.assert_allclose(dut.GetOutputPort("tau_servo").Eval(context), tau_hold,
                               atol=1e-9)
    _update(dut, context)
    for elapsed, weight in ((0.5 * BLEND_S, 0.5), (0.25 * BLEND_S, 0.15625), (BLEND_S, 1.0),
                            (3 * BLEND_S, 1.0)):
        context.SetTime(T_SWITCH + elapsed)
        np.testing.assert_allclose(dut.GetOutputPort("tau_servo").Eval(context),
                                   (1 - weight) * tau_hold + weight * tau_track, atol=1e-9)

def test_blend_weight_is_a_c1_smoothstep_with_rate_bounded_by_1_5_over_blend():
    s = np.linspace(-0.1, 0.4, 5001)
    w = np.array([adaptive.resume_blend_weight(x, BLEND_S) for x in s])
    assert w[0] == 0.0 and w[-1] == 1.0
    rate = np.diff(w) / np.diff(s)
    assert rate.max() == pytest.approx(1.5 / BLEND_S, rel=1e-3)
    assert rate.min() >= 0.0
    assert adaptive.resume_blend_weight(0.0, 0.0) == 1.0  # blend off: tracking at once

def test_rig_moved_latch_clears_after_max_hold_without_a_valid_fit():
    invalid = [0.0, 0.0, 3.0, 1.0, 5.0]  # restarted (count 1), never valid (no spread)
    latched, ref, latch = modes.rig_moved_update(invalid, 0.0, -1.0, 2.0, 0.03, max_hold_s=0.5)
    assert latched and latch == 2.0
    for now in (2.1, 2.49):
        latched, ref, latch = modes.rig_moved_update(invalid, ref, latch, now, 0.03, 0.5)
        assert latched
    latched, ref, latch = modes.rig_moved_update(invalid, ref, latch, 2.5, 0.03, 0.5)
    assert not latched and ref == 1.0 and latch < 0.0
    latched, *_ = modes.rig_moved_update(invalid, ref, latch, 2.6, 0.03, 0.5)
    assert not latched  # the same restart does not latch again ...
    again = [0.0, 0.0, 3.0, 2.0, 5.0]
    latched, *_ = modes.rig_moved_update(again, ref, latch, 3.0, 0.03, 0.5)
    assert latched  # ... a new one does
    # Without the limit (the default) the hold never ends: the deadlock the limit removes.
    latched, ref, latch = modes.rig_moved_update(invalid, 0.0, -1.0, 2.0, 0.03)
    latched, *_ = modes.rig_moved_update(invalid, ref, latch, 2.0 + 1e6, 0.03)
    assert latched


def test_hold_stiffness_pulls_back_to_the_posture_the_hold_began_in(theta):
    K = np.array([300.0, 200.0, 100.0])
    dut = AdaptiveRegressorController(robot_regressor.evaluate, theta, 400.0, 0.02, 60.0,
                                      hold_stiffness=np.diag(K))
    context = dut.CreateDefaultContext()
    q0 = np.array([-0.3, 0.5, 2.1])
    for name, value in (("q", q0), ("qdot", np.zeros(3)), ("qr_dot", np.zeros(3)),
                        ("qr_ddot", np.zeros(3)), ("S_q", np.zeros(3)),
                        ("mode", [float(Mode.TRACKING)])):
        dut.GetInputPort(name).FixValue(context, np.asarray(value, float))
    _update(dut, context)  # tracking at q0
    dut.GetInputPort("mode").FixValue(context, [float(Mode.HOLD_TARGET_LOST)])
    zero = np.zeros(3)
    gravity = robot_regressor.evaluate(q0, zero, zero, zero) @ theta
    np.testing.assert_allclose(dut.GetOutputPort("tau_servo").Eval(context), gravity,
                               rtol=1e-12)  # no pull on the tick the hold begins
    _update(dut, context)  # the hold latched q0
    q1 = q0 + np.array([0.01, -0.02, 0.03])
    dut.GetInputPort("q").FixValue(context, q1)
    expected = robot_regressor.evaluate(q1, zero, zero, zero) @ theta + K * (q0 - q1)
    np.testing.assert_allclose(dut.GetOutputPort("tau_servo").Eval(context), expected,
                               rtol=1e-12)
    _update(dut, context)  # still the same hold: q_hold stays q0, not q1
    np.testing.assert_allclose(dut.GetOutputPort("tau_servo").Eval(context), expected,
                               rtol=1e-12)


def test_reacquired_target_must_stay_found_for_the_settle_time():
    settled, since = modes.settled_update(True, 1.0, 2.0, 0.15)
    assert not settled and since == np.inf  # lost: forget when it was found
    settled, since = modes.settled_update(False, since, 2.0, 0.15)
    assert not settled and since == 2.0
    settled, since = modes.settled_update(False, since, 2.14, 0.15)
    assert not settled
    settled, since = modes.settled_update(False, since, 2.16, 0.15)
    assert settled and since == 2.0
    settled, since = modes.settled_update(True, since, 2.2, 0.15)  # lost again: start over
    assert not settled and modes.settled_update(False, since, 2.3, 0.15) == (False, 2.3)
    assert modes.settled_update(False, np.inf, 5.0, 0.0) == (True, 5.0)  # 0: at once
