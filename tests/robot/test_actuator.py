"""Friction model and the Tx90Actuator drive system."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer

from stereo_vs.robot.friction import (
    coulomb_friction_torque,
    coulomb_v_smooth_for_time_step,
    saturate_torque_command,
)
from stereo_vs.robot.tx90 import (
    COULOMB_NEGATIVE,
    COULOMB_POSITIVE,
    TORQUE_LIMIT,
    add_tx90,
)
from stereo_vs.systems.actuator import Tx90Actuator


def friction(v, v_smooth=0.02):
    return coulomb_friction_torque(v, COULOMB_POSITIVE, COULOMB_NEGATIVE, v_smooth)


def test_coulomb_sign_asymmetry_and_zero():
    np.testing.assert_array_equal(friction(np.zeros(6)), np.zeros(6))
    # Far above v_smooth: the identified magnitudes, Fc+ forward and -Fc- backward.
    np.testing.assert_allclose(friction(np.full(6, 1.0)), COULOMB_POSITIVE, rtol=1e-12)
    np.testing.assert_allclose(friction(np.full(6, -1.0)), -COULOMB_NEGATIVE, rtol=1e-12)
    rng = np.random.default_rng(10)
    v = rng.uniform(-2.0, 2.0, size=(200, 6))
    tau = friction(v)
    assert np.all(np.sign(tau) == np.sign(v))
    assert np.all(np.abs(tau) <= np.maximum(COULOMB_POSITIVE, COULOMB_NEGATIVE) + 1e-12)
    # J3 is the most asymmetric joint (13.80 vs 10.87 N m).
    assert friction(np.full(6, 0.5))[2] - (-friction(np.full(6, -0.5))[2]) == pytest.approx(
        13.80 - 10.87, abs=1e-9)


def test_coulomb_is_smooth_and_monotone():
    v_smooth = 0.02
    v = np.linspace(-0.2, 0.2, 4001)
    tau = coulomb_friction_torque(v, 13.80, 10.87, v_smooth)
    slope = np.gradient(tau, v)
    assert np.all(slope > 0.0)
    # No kink at 0: slopes either side agree and equal (Fc+ + Fc-) / (2 v_smooth).
    h = 1e-6
    left = (coulomb_friction_torque(0.0, 13.80, 10.87, v_smooth)
            - coulomb_friction_torque(-h, 13.80, 10.87, v_smooth)) / h
    right = (coulomb_friction_torque(h, 13.80, 10.87, v_smooth)
             - coulomb_friction_torque(0.0, 13.80, 10.87, v_smooth)) / h
    assert left == pytest.approx(right, rel=1e-4)
    assert right == pytest.approx((13.80 + 10.87) / (2 * v_smooth), rel=1e-4)
    # The second derivative is bounded (no jumps in slope anywhere on the grid).
    assert np.abs(np.diff(slope)).max() < 0.01 * slope.max()


def test_coulomb_rejects_bad_parameters():
    with pytest.raises(ValueError):
        coulomb_friction_torque(0.1, 1.0, 1.0, v_smooth=0.0)
    with pytest.raises(ValueError):
        coulomb_friction_torque(0.1, -1.0, 1.0)


def _explicit_steps(v_smooth, time_step=1e-3, inertia=0.1, fc=(3.5, 3.1), v0=0.05, n=200):
    """Velocity of a free joint slowed by Coulomb friction, stepped explicitly."""
    v = [v0]
    for _ in range(n):
        v.append(v[-1] - time_step / inertia * coulomb_friction_torque(v[-1], *fc, v_smooth))
    return np.array(v)


def test_v_smooth_for_time_step_prevents_chatter():
    v_smooth = coulomb_v_smooth_for_time_step(1e-3, [0.1], [3.5], [3.1])
    assert v_smooth == pytest.approx(1e-3 * 3.5 / 0.1)
    calm = _explicit_steps(v_smooth)
    assert np.all(calm >= 0.0) and np.all(np.diff(calm) <= 0.0) and calm[-1] < 1e-6
    chatter = _explicit_steps(0.4 * v_smooth)  # h k / M ~ 2.4 at v = 0: flips, grows
    assert np.any(chatter < 0.0) and np.abs(chatter[-20:]).max() > 1e-3
    with pytest.raises(ValueError):
        coulomb_v_smooth_for_time_step(0.0, [0.1], [1.0], [1.0])


def test_saturation_and_non_finite_commands():
    tau = np.array([400.0, -400.0, 10.0, np.nan, np.inf, -np.inf])
    np.testing.assert_array_equal(saturate_torque_command(tau, TORQUE_LIMIT),
                                  [318.0, -325.0, 10.0, 0.0, 0.0, 0.0])


def test_actuator_ports_and_values():
    dut = Tx90Actuator()
    assert [dut.get_input_port(i).get_name() for i in range(2)] == [
        "tx90.torque_commanded", "velocity"]
    assert [dut.get_output_port(i).get_name() for i in range(2)] == [
        "actuation", "tx90.torque_measured"]
    assert all(dut.get_input_port(i).size() == 6 for i in range(2))
    assert all(dut.get_output_port(i).size() == 6 for i in range(2))
    # Feedthrough: actuation from both inputs, torque_measured from the command only.
    assert dut.HasDirectFeedthrough(0, 0) and dut.HasDirectFeedthrough(1, 0)
    assert dut.HasDirectFeedthrough(0, 1) and not dut.HasDirectFeedthrough(1, 1)

    context = dut.CreateDefaultContext()
    command = np.array([500.0, -100.0, 80.0, np.nan, 5.0, -20.0])
    velocity = np.array([0.5, -0.3, 0.0, 1.0, -1.0, 0.2])
    dut.GetInputPort("tx90.torque_commanded").FixValue(context, command)
    dut.GetInputPort("velocity").FixValue(context, velocity)
    applied = np.array([318.0, -100.0, 76.0, 0.0, 5.0, -11.0])
    np.testing.assert_array_equal(dut.GetOutputPort("tx90.torque_measured").Eval(context),
                                  applied)
    np.testing.assert_allclose(dut.GetOutputPort("actuation").Eval(context),
                               applied - friction(velocity, v_smooth=0.04), atol=1e-12)

    no_friction = Tx90Actuator(coulomb=False)
    context = no_friction.CreateDefaultContext()
    no_friction.get_input_port(0).FixValue(context, command)
    no_friction.get_input_port(1).FixValue(context, velocity)
    np.testing.assert_array_equal(no_friction.GetOutputPort("actuation").Eval(context), applied)

    bad = dut.CreateDefaultContext()
    dut.get_input_port(0).FixValue(bad, np.zeros(6))
    dut.get_input_port(1).FixValue(bad, np.full(6, np.nan))
    with pytest.raises(RuntimeError, match="non-finite joint velocity"):
        dut.GetOutputPort("actuation").Eval(bad)
    with pytest.raises(ValueError):
        Tx90Actuator(torque_limit=np.zeros(6))


def _simulate_hold(command_is_gravity: bool) -> np.ndarray:
    """Plant velocity -> actuator -> plant actuation (no algebraic loop), 0.2 s."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.001))
    add_tx90(plant)
    plant.Finalize()
    q0 = np.array([0.2, 0.8, 0.6, 0.0, 0.4, 0.0])
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q0)
    hold = -plant.CalcGravityGeneralizedForces(context) if command_is_gravity else np.zeros(6)
    actuator = builder.AddSystem(Tx90Actuator())
    demux = builder.AddSystem(Demultiplexer([6, 6]))
    source = builder.AddSystem(ConstantVectorSource(hold))
    builder.Connect(plant.get_state_output_port(), demux.get_input_port(0))
    builder.Connect(demux.get_output_port(1), actuator.GetInputPort("velocity"))
    builder.Connect(source.get_output_port(), actuator.GetInputPort("tx90.torque_commanded"))
    builder.Connect(actuator.GetOutputPort("actuation"), plant.get_actuation_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant.SetPositions(plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), q0)
    simulator.AdvanceTo(0.2)
    q = plant.GetPositions(plant.GetMyContextFromRoot(simulator.get_context()))
    return q - q0


def test_actuator_in_closed_loop_with_plant():
    # Gravity-compensating command: the arm stays put; zero command: it sags (J2 by > 0.02 rad
    # in 0.2 s even against damping and Coulomb friction).
    assert np.abs(_simulate_hold(True)).max() < 1e-3
    assert np.abs(_simulate_hold(False)[1]) > 0.02
