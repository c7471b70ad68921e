"""Control LeafSystems: ports, update rules, bad input, and the closed loop on a test arm.

The closed-loop reference is a 3-DOF yaw-pitch-pitch arm with two point masses, rotor
inertias and viscous friction, written here in closed form with its exact linear
parameterisation (eq. 17, Christoffel C): an independent model, not the TX90 regressor.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from stereo_vs.control import modes
from stereo_vs.control.modes import Mode
from stereo_vs.systems.adaptive_controller import AdaptiveRegressorController
from stereo_vs.systems.sliding_mode_reference import SlidingModeReference
from stereo_vs.systems.supervisor import Supervisor
from stereo_vs.systems.torque_output import TorqueOutput
from stereo_vs.systems.wrist_hold import WristHold

RNG_SEED = 1214

# ---- the test arm ------------------------------------------------------------------------
GRAVITY = 9.81  # m/s^2
SHOULDER_HEIGHT, UPPER_ARM, FOREARM = 0.4, 0.5, 0.45  # m
#: Theta = [m_elbow, m_end (kg), J1, J2, J3 (kg m^2, rotor), b1, b2, b3 (N m s/rad)].
THETA_TRUE = np.array([4.0, 2.5, 0.6, 0.8, 0.3, 2.0, 3.0, 1.0])
#: The controller's belief: both masses 50 % low.
THETA_MASS_ERROR = THETA_TRUE * np.array([0.5, 0.5, 1, 1, 1, 1, 1, 1])
Q_INITIAL = np.array([0.1, 0.5, -1.2])  # rad; the end point starts ~0.25 m off the target

#: Visual space of the test: X_s = A p [px/m]; J_s hat uses a miscalibrated copy (10 % scale,
#: 0.1 rad rotation), the uncalibrated setting of the paper.
A_TRUE = np.array([[1000.0, 100.0, 0.0], [0.0, 900.0, -50.0], [30.0, 0.0, 1100.0]])
A_HAT = 1.1 * Rotation.from_rotvec([0.0, 0.0, 0.1]).as_matrix() @ A_TRUE

GAINS = dict(Kp=5.0, K1=5.0, K2=2.0, kappa=10.0, mu=0.05)
KD, GAMMA, HOLD_DAMPING = 30.0, 2.0, 30.0
TORQUE_LIMIT = np.full(6, 200.0)


def point_kinematics(q, l2, l3):
    """(p, J, H) of the point l2 along the upper arm and l3 along the forearm.

    H[a, i, k] = d^2 p_a / (dq_i dq_k).
    """
    c1, s1 = np.cos(q[0]), np.sin(q[0])
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    c23, s23 = np.cos(q[1] + q[2]), np.sin(q[1] + q[2])
    r = l2 * c2 + l3 * c23  # horizontal distance from the yaw axis
    z = SHOULDER_HEIGHT + l2 * s2 + l3 * s23
    r_q = np.array([0.0, -l2 * s2 - l3 * s23, -l3 * s23])
    z_q = np.array([0.0, l2 * c2 + l3 * c23, l3 * c23])
    r_qq = np.zeros((3, 3))
    z_qq = np.zeros((3, 3))
    r_qq[1:, 1:] = -l3 * c23
    r_qq[1, 1] = -l2 * c2 - l3 * c23
    z_qq[1:, 1:] = -l3 * s23
    z_qq[1, 1] = -l2 * s2 - l3 * s23
    p = np.array([r * c1, r * s1, z])
    J = np.stack([r_q * c1, r_q * s1, z_q])
    J[0, 0], J[1, 0] = -r * s1, r * c1
    H = np.stack([r_qq * c1, r_qq * s1, z_qq])
    H[0, 0, 1:] = H[0, 1:, 0] = -r_q[1:] * s1
    H[1, 0, 1:] = H[1, 1:, 0] = r_q[1:] * c1
    H[0, 0, 0], H[1, 0, 0] = -r * c1, -r * s1
    return p, J, H


def _mass_points(q):
    return point_kinematics(q, UPPER_ARM, 0.0), point_kinematics(q, UPPER_ARM, FOREARM)


def arm_regressor(q, qdot, qr_dot, qr_ddot):
    """Y_r (3, 8) of eq. (17) for the test arm."""
    Y = np.zeros((3, 8))
    for k, (_, J, H) in enumerate(_mass_points(q)):
        # Point mass m: M = m J^T J, C(q, v) w = m J^T H(v, w) (Christoffel), G = m g J_z^T.
        Y[:, k] = J.T @ (J @ qr_ddot + np.einsum("aik,i,k->a", H, qdot, qr_dot)) + GRAVITY * J[2]
    Y[:, 2:5] = np.diag(qr_ddot)
    Y[:, 5:8] = np.diag(qr_dot)
    return Y


def arm_mass_matrix(q, theta):
    M = np.diag(theta[2:5])
    for m, (_, J, _) in zip(theta[:2], _mass_points(q), strict=True):
        M = M + m * J.T @ J
    return M


def arm_acceleration(q, v, tau, theta):
    """Forward dynamics of eq. (16): q'' = M^-1 (tau - C v - G - B v)."""
    return np.linalg.solve(arm_mass_matrix(q, theta), tau - arm_regressor(q, v, v, 0 * v) @ theta)


def arm_energy(q, v, theta):
    potential = sum(
        m * GRAVITY * p[2] for m, (p, _, _) in zip(theta[:2], _mass_points(q), strict=True)
    )
    return 0.5 * v @ arm_mass_matrix(q, theta) @ v + potential


class JointPlant(LeafSystem):
    """Continuous joint-space plant q'' = acceleration(q, q', tau), tau the 6-joint command."""

    def __init__(self, q_initial, acceleration):
        super().__init__()
        n = len(q_initial)
        self._n, self._acceleration = n, acceleration
        self._tau = self.DeclareVectorInputPort("tau", 6)
        self.DeclareContinuousState(BasicVector(np.concatenate([q_initial, np.zeros(n)])), n, n, 0)
        for name, part in (("q", slice(0, n)), ("qdot", slice(n, 2 * n))):
            self.DeclareVectorOutputPort(
                name, n,
                lambda c, o, part=part: o.SetFromVector(
                    c.get_continuous_state_vector().CopyToVector()[part]
                ),
                {self.xc_ticket()},
            )

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().CopyToVector()
        q, v = x[: self._n], x[self._n :]
        a = self._acceleration(q, v, self._tau.Eval(context))
        derivatives.get_mutable_vector().SetFromVector(np.concatenate([v, a]))


def arm_plant():
    """The test arm with the true parameters; joints 1-3 of the 6-joint command."""
    return JointPlant(Q_INITIAL, lambda q, v, tau: arm_acceleration(q, v, tau[:3], THETA_TRUE))


class ArmVisualSpace(LeafSystem):
    """X_s = A p(q), Xdot_s = A J v (true); J_s hat = A_hat J, Jdot_s hat = A_hat J'."""

    def __init__(self, A_true, A_hat):
        super().__init__()
        q_port = self.DeclareVectorInputPort("q", 3)
        v_port = self.DeclareVectorInputPort("qdot", 3)

        def value(context, key):
            q, v = q_port.Eval(context), v_port.Eval(context)
            p, J, H = point_kinematics(q, UPPER_ARM, FOREARM)
            return {
                "X_s": A_true @ p,
                "Xdot_s": A_true @ J @ v,
                "J_s": (A_hat @ J).ravel(),
                "Jdot_s": (A_hat @ np.einsum("aik,k->ai", H, v)).ravel(),
            }[key]

        for name, size in (("X_s", 3), ("Xdot_s", 3), ("J_s", 9), ("Jdot_s", 9)):
            self.DeclareVectorOutputPort(
                name, size, lambda c, o, key=name: o.SetFromVector(value(c, key))
            )


#: Target circle: centre [m], radius [m], rate [rad/s] (0.2 m/s along the circle).
CIRCLE_CENTER, CIRCLE_RADIUS, CIRCLE_RATE = np.array([0.55, 0.1, 0.55]), 0.1, 2.0


class CircleTarget(LeafSystem):
    """X_s_d(t) = A (c + r [cos wt, sin wt, sin(wt)/2]) and its first two derivatives."""

    def __init__(self, A):
        super().__init__()

        def derivative(context, order):
            wt = CIRCLE_RATE * context.get_time()
            shape = np.array([np.cos(wt), np.sin(wt), 0.5 * np.sin(wt)])
            rate = np.array([-np.sin(wt), np.cos(wt), 0.5 * np.cos(wt)])
            p = [CIRCLE_CENTER + CIRCLE_RADIUS * shape, CIRCLE_RADIUS * CIRCLE_RATE * rate,
                 -CIRCLE_RADIUS * CIRCLE_RATE**2 * shape][order]
            return A @ p

        for order, name in enumerate(("X_s_desired", "Xdot_s_desired", "Xddot_s_desired")):
            self.DeclareVectorOutputPort(
                name, 3, lambda c, o, k=order: o.SetFromVector(derivative(c, k))
            )


class ScheduledStatuses(LeafSystem):
    """Estimator statuses for the supervisor: the target is unmeasured during [t_lost, t_back)."""

    def __init__(self, t_lost, t_back):
        super().__init__()

        def target(context, output):
            t = context.get_time()
            output.SetFromVector([1.0, t - t_lost if t_lost <= t < t_back else 0.0])

        self.DeclareVectorOutputPort("target_estimate_status", 2, target)
        self.DeclareVectorOutputPort(
            "end_effector_estimate_status", 2, lambda c, o: o.SetFromVector([1.0, 0.0])
        )
        self.DeclareVectorOutputPort(
            "orientation_status", 5, lambda c, o: o.SetFromVector([1.0, 1e-3, 20.0, 0.0, 0.0])
        )


def simulate_loop(duration_s, theta_initial, adapt=True, target_lost=None):
    """Closed loop: arm -> visual space -> SlidingModeReference -> AdaptiveRegressorController
    -> TorqueOutput -> arm. The mode is TRACKING, or comes from the Supervisor fed with a
    target loss during ``target_lost = (t_lost, t_back)``. Returns the logs by name."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(arm_plant())
    camera = builder.AddSystem(ArmVisualSpace(A_TRUE, A_HAT))
    target = builder.AddSystem(CircleTarget(A_TRUE))
    reference = builder.AddSystem(SlidingModeReference(**GAINS))
    controller = builder.AddSystem(
        AdaptiveRegressorController(
            arm_regressor, theta_initial, KD, GAMMA, HOLD_DAMPING, adapt=adapt
        )
    )
    torque = builder.AddSystem(TorqueOutput(TORQUE_LIMIT))
    wrist = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    if target_lost is None:
        mode = builder.AddSystem(ConstantVectorSource([float(Mode.TRACKING)])).get_output_port()
    else:
        supervisor = builder.AddSystem(Supervisor(0.1, 0.1, estimate_status_size=2))
        statuses = builder.AddSystem(ScheduledStatuses(*target_lost))
        for name in ("target_estimate_status", "end_effector_estimate_status",
                     "orientation_status"):
            builder.Connect(statuses.GetOutputPort(name), supervisor.GetInputPort(name))
        builder.Connect(torque.GetOutputPort("torque_status"),
                        supervisor.GetInputPort("torque_status"))
        mode = supervisor.GetOutputPort("mode")
    for name in ("q", "qdot"):
        builder.Connect(plant.GetOutputPort(name), camera.GetInputPort(name))
        builder.Connect(plant.GetOutputPort(name), controller.GetInputPort(name))
    builder.Connect(plant.GetOutputPort("qdot"), reference.GetInputPort("qdot"))
    for name in ("X_s", "Xdot_s", "J_s", "Jdot_s"):
        builder.Connect(camera.GetOutputPort(name), reference.GetInputPort(name))
    for name in ("X_s_desired", "Xdot_s_desired", "Xddot_s_desired"):
        builder.Connect(target.GetOutputPort(name), reference.GetInputPort(name))
    for name in ("qr_dot", "qr_ddot", "S_q"):
        builder.Connect(reference.GetOutputPort(name), controller.GetInputPort(name))
    builder.Connect(mode, reference.GetInputPort("mode"))
    builder.Connect(mode, controller.GetInputPort("mode"))
    builder.Connect(controller.GetOutputPort("tau_servo"), torque.GetInputPort("tau_servo"))
    builder.Connect(wrist.get_output_port(), torque.GetInputPort("tau_wrist"))
    builder.Connect(torque.GetOutputPort("tx90.torque_commanded"), plant.GetInputPort("tau"))
    loggers = {
        "X_s_error": LogVectorOutput(reference.GetOutputPort("X_s_error"), builder, 1e-3),
        "S_s_delta": LogVectorOutput(reference.GetOutputPort("S_s_delta"), builder, 1e-3),
        "Theta_hat": LogVectorOutput(controller.GetOutputPort("Theta_hat"), builder, 1e-3),
        "tau": LogVectorOutput(torque.GetOutputPort("tx90.torque_commanded"), builder, 1e-3),
        "torque_status": LogVectorOutput(torque.GetOutputPort("torque_status"), builder, 1e-3),
        "qdot": LogVectorOutput(plant.GetOutputPort("qdot"), builder, 1e-3),
        "mode": LogVectorOutput(mode, builder, 1e-3),
    }
    simulator = Simulator(builder.Build())
    integrator = simulator.get_mutable_integrator()
    integrator.set_fixed_step_mode(True)  # RK3, 1 ms steps aligned with the controller ticks
    integrator.set_maximum_step_size(1e-3)
    simulator.AdvanceTo(duration_s)
    context = simulator.get_context()
    logs = {name: logger.FindLog(context) for name, logger in loggers.items()}
    return logs["mode"].sample_times(), {name: log.data() for name, log in logs.items()}


def _window_max(t, values, start, stop):
    return np.linalg.norm(values, axis=0)[(t >= start) & (t < stop)].max()


# ---- the test arm itself -----------------------------------------------------------------
def test_test_arm_kinematics_and_energy_are_consistent():
    rng = np.random.default_rng(RNG_SEED)
    q, v = rng.normal(size=3), rng.normal(size=3)
    h = 1e-6
    p, J, H = point_kinematics(q, UPPER_ARM, FOREARM)
    for k, e in enumerate(np.eye(3)):
        plus, minus = (point_kinematics(q + s * h * e, UPPER_ARM, FOREARM) for s in (1, -1))
        np.testing.assert_allclose(J[:, k], (plus[0] - minus[0]) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(H[:, :, k], (plus[1] - minus[1]) / (2 * h), atol=1e-8)
    # Unforced, frictionless: energy is conserved iff M, C v and G are consistent.
    theta = THETA_TRUE * np.array([1, 1, 1, 1, 1, 0, 0, 0])
    solution = solve_ivp(
        lambda t, x: np.concatenate([x[3:], arm_acceleration(x[:3], x[3:], np.zeros(3), theta)]),
        (0.0, 1.0), np.concatenate([q, v]), rtol=1e-11, atol=1e-11,
    )
    energy_end = arm_energy(solution.y[:3, -1], solution.y[3:, -1], theta)
    assert energy_end == pytest.approx(arm_energy(q, v, theta), rel=1e-8)


# ---- ports -------------------------------------------------------------------------------
def _ports(system):
    inputs = {system.get_input_port(i).get_name(): system.get_input_port(i).size()
              for i in range(system.num_input_ports())}
    outputs = {system.get_output_port(i).get_name(): system.get_output_port(i).size()
               for i in range(system.num_output_ports())}
    return inputs, outputs


def _periods(system):
    attribute = system.GetUniquePeriodicDiscreteUpdateAttribute()
    return [attribute.period_sec(), attribute.offset_sec()]


def make_reference(period_s=1e-3):
    return SlidingModeReference(**GAINS, period_s=period_s)


def make_controller(adapt=True, regressor=arm_regressor):
    return AdaptiveRegressorController(
        regressor, THETA_MASS_ERROR, KD, GAMMA, HOLD_DAMPING, adapt=adapt
    )


def test_port_names_sizes_and_periods():
    assert _ports(make_reference()) == (
        {"X_s": 3, "Xdot_s": 3, "X_s_desired": 3, "Xdot_s_desired": 3, "Xddot_s_desired": 3,
         "J_s": 9, "Jdot_s": 9, "qdot": 3, "mode": 1},
        {"qr_dot": 3, "qr_ddot": 3, "S_q": 3, "S_s_delta": 3, "X_s_error": 3,
         "reference_status": 2},
    )
    assert _ports(make_controller()) == (
        {"q": 3, "qdot": 3, "qr_dot": 3, "qr_ddot": 3, "S_q": 3, "mode": 1},
        {"tau_servo": 3, "Theta_hat": 8, "controller_status": 2},
    )
    assert _ports(WristHold(np.zeros(3), 1.0, 1.0, 1.0)) == (
        {"q": 6, "qdot": 6}, {"tau_wrist": 3}
    )
    assert _ports(TorqueOutput(TORQUE_LIMIT)) == (
        {"tau_servo": 3, "tau_wrist": 3, "tau_constraint": 6},
        {"tx90.torque_commanded": 6, "torque_status": 8},
    )
    assert _ports(Supervisor(0.1, 0.2)) == (
        {"target_estimate_status": 8, "end_effector_estimate_status": 8,
         "orientation_status": 5, "torque_status": 8},
        {"mode": 1},
    )
    for system in (make_reference(), make_controller(), WristHold(np.zeros(3), 1, 1, 1),
                   TorqueOutput(TORQUE_LIMIT), Supervisor(0.1, 0.2)):
        assert _periods(system) == [1e-3, 0.0]
        assert system.period_s == 1e-3
    assert _periods(make_reference(period_s=2e-3)) == [2e-3, 0.0]


# ---- SlidingModeReference ----------------------------------------------------------------
def _reference_inputs(rng):
    q = np.array([0.2, 0.4, -1.0])
    v = rng.normal(size=3) * 0.3
    _, J, H = point_kinematics(q, UPPER_ARM, FOREARM)
    return {
        "X_s": rng.normal(size=3) * 100, "Xdot_s": A_TRUE @ J @ v,
        "X_s_desired": rng.normal(size=3) * 100, "Xdot_s_desired": rng.normal(size=3) * 50,
        "Xddot_s_desired": rng.normal(size=3) * 50,
        "J_s": (A_TRUE @ J).ravel(), "Jdot_s": (A_TRUE @ np.einsum("aik,k->ai", H, v)).ravel(),
        "qdot": v, "mode": [float(Mode.TRACKING)],
    }


def _fix(system, context, values):
    for name, value in values.items():
        system.GetInputPort(name).FixValue(context, np.asarray(value, dtype=float))


def _out(system, context, name):
    return system.GetOutputPort(name).Eval(context)


def test_reference_outputs_match_the_pure_functions_and_euler_update():
    rng = np.random.default_rng(RNG_SEED + 1)
    dut = make_reference()
    context = dut.CreateDefaultContext()
    u = _reference_inputs(rng)
    _fix(dut, context, u)
    # A state in the middle of tracking: t0 = 0.5, some integrals.
    state = np.concatenate([[1.0, -2.0, 0.5], [0.1, 0.2, -0.3], [0.5], [30.0, -10.0, 5.0], [0.0]])
    context.SetDiscreteState(state)
    context.SetTime(0.8)
    dX = u["X_s"] - u["X_s_desired"]
    dXdot = u["Xdot_s"] - u["Xdot_s_desired"]
    S_sd = state[7:10] * np.exp(-GAINS["kappa"] * 0.3)
    S_sdelta = dXdot + GAINS["Kp"] * dX - S_sd
    Xdot_sr = (u["Xdot_s_desired"] - GAINS["Kp"] * dX + S_sd
               - GAINS["K1"] * state[0:3] - GAINS["K2"] * state[3:6])
    J = u["J_s"].reshape(3, 3)
    qr_dot = np.linalg.inv(J) @ Xdot_sr  # independent: explicit inverse
    Xddot_sr = (u["Xddot_s_desired"] - GAINS["Kp"] * dXdot - GAINS["kappa"] * S_sd
                - GAINS["K1"] * S_sdelta - GAINS["K2"] * np.tanh(GAINS["mu"] * S_sdelta))
    qr_ddot = np.linalg.inv(J) @ (Xddot_sr - u["Jdot_s"].reshape(3, 3) @ qr_dot)
    np.testing.assert_allclose(_out(dut, context, "S_s_delta"), S_sdelta, rtol=1e-10)
    np.testing.assert_allclose(_out(dut, context, "qr_dot"), qr_dot, rtol=1e-9)
    np.testing.assert_allclose(_out(dut, context, "qr_ddot"), qr_ddot, rtol=1e-9)
    np.testing.assert_allclose(_out(dut, context, "S_q"), u["qdot"] - qr_dot, rtol=1e-9)
    np.testing.assert_allclose(_out(dut, context, "X_s_error"), dX, rtol=1e-12)
    status = _out(dut, context, "reference_status")
    assert status[1] == 1.0 and status[0] == pytest.approx(np.linalg.cond(J), rel=1e-9)
    # One explicit-Euler step of the integrators.
    updated = dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
    h = 1e-3
    np.testing.assert_allclose(updated[0:3], state[0:3] + h * S_sdelta, rtol=1e-12)
    np.testing.assert_allclose(
        updated[3:6], state[3:6] + h * np.tanh(GAINS["mu"] * S_sdelta), rtol=1e-12
    )
    np.testing.assert_array_equal(updated[6:10], state[6:10])


def test_reference_restarts_on_resume_so_surface_and_joint_error_vanish():
    rng = np.random.default_rng(RNG_SEED + 2)
    dut = make_reference()
    context = dut.CreateDefaultContext()
    u = _reference_inputs(rng)
    _fix(dut, context, u | {"mode": [float(Mode.HOLD_TARGET_LOST)]})
    stale = np.concatenate([[5.0, -3.0, 2.0], [0.4, -0.2, 0.1], [0.1], [80.0, 20.0, -40.0],
                            [float(Mode.HOLD_TARGET_LOST)]])
    context.SetDiscreteState(stale)
    context.SetTime(2.0)
    # While holding, the integrators are frozen and S_s_delta is not zero (teeth).
    held = dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
    np.testing.assert_array_equal(held[:10], stale[:10])
    assert np.linalg.norm(_out(dut, context, "S_s_delta")) > 1.0
    # Resume: the outputs of this very tick already use the restart.
    dut.GetInputPort("mode").FixValue(context, [float(Mode.TRACKING)])
    assert np.all(_out(dut, context, "S_s_delta") == 0.0)
    # With J_s hat exact, q_r' = J_s^-1 X_s' = q', so S_q = 0: no velocity-error kick.
    np.testing.assert_allclose(_out(dut, context, "S_q"), np.zeros(3), atol=1e-9)
    restarted = dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
    np.testing.assert_array_equal(restarted[0:6], np.zeros(6))
    assert restarted[6] == 2.0 and restarted[10] == float(Mode.TRACKING)
    S_s = u["Xdot_s"] - u["Xdot_s_desired"] + GAINS["Kp"] * (u["X_s"] - u["X_s_desired"])
    np.testing.assert_allclose(restarted[7:10], S_s, rtol=1e-12)


def test_reference_initialisation_restarts():
    rng = np.random.default_rng(RNG_SEED + 3)
    builder = DiagramBuilder()
    dut = builder.AddSystem(make_reference())
    u = _reference_inputs(rng)
    for name, value in u.items():
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
        builder.Connect(source.get_output_port(), dut.GetInputPort(name))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    context = dut.GetMyContextFromRoot(simulator.get_context())
    assert np.all(_out(dut, context, "S_s_delta") == 0.0)
    assert context.get_discrete_state_vector().GetAtIndex(10) == float(Mode.TRACKING)


@pytest.mark.parametrize(
    "bad",
    [
        {"J_s": np.zeros(9)},  # singular
        {"J_s": np.diag([1000.0, 1000.0, 1e-3]).ravel()},  # cond 1e6 > 1e4
        {"X_s": [np.nan, 0.0, 0.0]},
        {"J_s": np.full(9, np.nan)},
        {"Jdot_s": np.full(9, np.inf)},
        {"qdot": [np.nan, 0.0, 0.0]},
    ],
)
def test_reference_bad_input_gives_finite_outputs_and_flag(bad):
    rng = np.random.default_rng(RNG_SEED + 4)
    dut = make_reference()
    context = dut.CreateDefaultContext()
    _fix(dut, context, _reference_inputs(rng) | bad)
    for name in ("qr_dot", "qr_ddot", "S_q", "S_s_delta", "X_s_error", "reference_status"):
        assert np.all(np.isfinite(_out(dut, context, name))), name
    assert _out(dut, context, "reference_status")[1] == 0.0
    np.testing.assert_array_equal(_out(dut, context, "qr_dot"), np.zeros(3))
    # Integrators frozen while not ok.
    state = context.get_discrete_state_vector().CopyToVector()
    updated = dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
    np.testing.assert_array_equal(updated[:6], state[:6])


# ---- AdaptiveRegressorController ---------------------------------------------------------
def _controller_inputs(rng, mode=Mode.TRACKING):
    return {"q": [0.2, 0.4, -1.0], "qdot": rng.normal(size=3), "qr_dot": rng.normal(size=3),
            "qr_ddot": rng.normal(size=3), "S_q": rng.normal(size=3), "mode": [float(mode)]}


@pytest.mark.parametrize("adapt", [True, False])
def test_controller_tracking_law_and_adaptation(adapt):
    rng = np.random.default_rng(RNG_SEED + 5)
    dut = make_controller(adapt=adapt)
    context = dut.CreateDefaultContext()
    u = _controller_inputs(rng)
    _fix(dut, context, u)
    Y_r = arm_regressor(*(np.asarray(u[k]) for k in ("q", "qdot", "qr_dot", "qr_ddot")))
    np.testing.assert_allclose(
        _out(dut, context, "tau_servo"), -KD * u["S_q"] + Y_r @ THETA_MASS_ERROR, rtol=1e-12
    )
    updated = dut.EvalUniquePeriodicDiscreteUpdate(context)
    expected = THETA_MASS_ERROR - (1e-3 * GAMMA * Y_r.T @ u["S_q"] if adapt else 0.0)
    np.testing.assert_allclose(updated.get_vector(0).CopyToVector(), expected, rtol=1e-12)


@pytest.mark.parametrize("mode", [m for m in Mode if m != Mode.TRACKING] + [7.5])
def test_controller_hold_is_gravity_plus_damping_and_freezes_adaptation(mode):
    rng = np.random.default_rng(RNG_SEED + 6)
    dut = make_controller()
    context = dut.CreateDefaultContext()
    u = _controller_inputs(rng) | {"mode": [float(mode)]}  # 7.5: unknown -> HOLD_FAULT
    _fix(dut, context, u)
    # Independent gravity: G = dV/dq of the potential, by central differences.
    q, h = np.asarray(u["q"]), 1e-6
    G = np.array([
        (arm_energy(q + h * e, np.zeros(3), THETA_MASS_ERROR)
         - arm_energy(q - h * e, np.zeros(3), THETA_MASS_ERROR)) / (2 * h)
        for e in np.eye(3)
    ])
    np.testing.assert_allclose(
        _out(dut, context, "tau_servo"), G - HOLD_DAMPING * u["qdot"], rtol=1e-7, atol=1e-7
    )
    updated = dut.EvalUniquePeriodicDiscreteUpdate(context)
    np.testing.assert_array_equal(updated.get_vector(0).CopyToVector(), THETA_MASS_ERROR)


def test_controller_nonfinite_keeps_previous_torque_and_counts():
    rng = np.random.default_rng(RNG_SEED + 7)
    dut = make_controller()
    context = dut.CreateDefaultContext()
    u = _controller_inputs(rng)
    _fix(dut, context, u)
    good_tau = _out(dut, context, "tau_servo").copy()
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    theta = _out(dut, context, "Theta_hat").copy()
    dut.GetInputPort("q").FixValue(context, [np.nan, 0.0, 0.0])
    np.testing.assert_array_equal(_out(dut, context, "tau_servo"), good_tau)
    for _ in range(3):
        context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    np.testing.assert_array_equal(_out(dut, context, "tau_servo"), good_tau)
    np.testing.assert_array_equal(_out(dut, context, "Theta_hat"), theta)
    np.testing.assert_array_equal(_out(dut, context, "controller_status"), [3.0, 0.0])


def test_controller_evaluates_the_regressor_once_per_tick():
    calls = []

    def counting_regressor(*args):
        calls.append(1)
        return arm_regressor(*args)

    rng = np.random.default_rng(RNG_SEED + 8)
    builder = DiagramBuilder()
    dut = builder.AddSystem(make_controller(regressor=counting_regressor))
    torque = builder.AddSystem(TorqueOutput(TORQUE_LIMIT))
    for name, value in _controller_inputs(rng).items():
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
        builder.Connect(source.get_output_port(), dut.GetInputPort(name))
    builder.Connect(dut.GetOutputPort("tau_servo"), torque.GetInputPort("tau_servo"))
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    builder.Connect(zero.get_output_port(), torque.GetInputPort("tau_wrist"))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.0095)  # ticks at 0, 1, ..., 9 ms
    assert len(calls) == 10


# ---- WristHold ---------------------------------------------------------------------------
def test_wrist_hold_reaches_the_held_angles_against_a_load():
    q_hold = np.array([0.3, -0.5, 1.0])
    load = np.array([0, 0, 0, 2.0, -1.5, 0.5])  # N m, would leave a P-only offset of load/Kp
    builder = DiagramBuilder()
    # Six unit-inertia joints with viscous friction 0.5 N m s/rad and a constant load.
    joints = builder.AddSystem(JointPlant(np.zeros(6), lambda q, v, tau: tau - 0.5 * v + load))
    dut = builder.AddSystem(WristHold(q_hold, Kp=50.0, Ki=100.0, Kd=10.0, integral_limit=1.0))
    torque = builder.AddSystem(TorqueOutput(TORQUE_LIMIT))
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    builder.Connect(zero.get_output_port(), torque.GetInputPort("tau_servo"))
    builder.Connect(dut.GetOutputPort("tau_wrist"), torque.GetInputPort("tau_wrist"))
    builder.Connect(torque.GetOutputPort("tx90.torque_commanded"), joints.GetInputPort("tau"))
    for name in ("q", "qdot"):
        builder.Connect(joints.GetOutputPort(name), dut.GetInputPort(name))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(4.0)
    q = joints.GetOutputPort("q").Eval(joints.GetMyContextFromRoot(simulator.get_context()))
    np.testing.assert_allclose(q[3:], q_hold, atol=1e-3)  # integral action removes the offset
    np.testing.assert_allclose(q[:3], 0.0, atol=1e-12)


def test_wrist_hold_integral_is_clamped_and_nan_holds_torque():
    dut = WristHold(np.zeros(3), Kp=1.0, Ki=1.0, Kd=0.0, integral_limit=0.2)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("q").FixValue(context, np.array([0, 0, 0, -10.0, 10.0, 0.0]))
    dut.GetInputPort("qdot").FixValue(context, np.zeros(6))
    for _ in range(100):  # the error integrates to +-1 rad s without the clamp
        context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    np.testing.assert_allclose(context.get_discrete_state(0).CopyToVector(), [0.2, -0.2, 0.0])
    tau = dut.GetOutputPort("tau_wrist").Eval(context).copy()
    np.testing.assert_allclose(tau, [10.2, -10.2, 0.0])
    dut.GetInputPort("q").FixValue(context, np.full(6, np.nan))
    np.testing.assert_array_equal(dut.GetOutputPort("tau_wrist").Eval(context), tau)


# ---- TorqueOutput ------------------------------------------------------------------------
def test_torque_output_sums_saturates_counts_and_holds_on_nan():
    limit = np.array([10.0, 10, 10, 5, 5, 5])
    dut = TorqueOutput(limit)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("tau_servo").FixValue(context, [3.0, 20.0, -1.0])
    dut.GetInputPort("tau_wrist").FixValue(context, [1.0, -2.0, 9.0])
    # tau_constraint left unconnected: counts as zero.
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    np.testing.assert_array_equal(
        dut.GetOutputPort("tx90.torque_commanded").Eval(context), [3, 10, -1, 1, -2, 5]
    )
    # The servo and wrist are clipped before the constraint is added: 20 -> 10, then
    # 10 - 15 = -5 (summing first would give 20 - 15 = 5: the servo cancelling the constraint).
    dut.GetInputPort("tau_constraint").FixValue(context, [0, -15.0, 0, 0, 0, -4.0])
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    np.testing.assert_array_equal(
        dut.GetOutputPort("tx90.torque_commanded").Eval(context), [3, -5, -1, 1, -2, 1]
    )
    dut.GetInputPort("tau_servo").FixValue(context, [np.nan, 20.0, -1.0])
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    np.testing.assert_array_equal(
        dut.GetOutputPort("tx90.torque_commanded").Eval(context), [3, -5, -1, 1, -2, 1]
    )
    # Joints 2 and 6: the servo/wrist demand was clipped at every tick; joint 1's NaN tick
    # keeps the previous command and is counted as non-finite, not as saturated.
    np.testing.assert_array_equal(
        dut.GetOutputPort("torque_status").Eval(context), [0, 3, 0, 0, 0, 3, 3, 1]
    )
    # A constraint beyond twice the limit wins against any servo demand; the sum is clipped.
    dut.GetInputPort("tau_servo").FixValue(context, [0.0, 1e6, 0.0])
    dut.GetInputPort("tau_constraint").FixValue(context, [0, -25.0, 0, 0, 0, 0])
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    np.testing.assert_array_equal(
        dut.GetOutputPort("tx90.torque_commanded").Eval(context), [0, -10, 0, 1, -2, 5]
    )


# ---- Supervisor --------------------------------------------------------------------------
def test_mode_priority_and_parsing():
    assert modes.select_mode(fault=True, marker_lost=True, rig_moved=True, target_lost=True) \
        == Mode.HOLD_FAULT
    assert modes.select_mode(fault=False, marker_lost=True, rig_moved=True, target_lost=True) \
        == Mode.HOLD_MARKER_LOST
    assert modes.select_mode(fault=False, marker_lost=False, rig_moved=True, target_lost=True) \
        == Mode.HOLD_RIG_MOVED
    assert modes.select_mode(fault=False, marker_lost=False, rig_moved=False, target_lost=True) \
        == Mode.HOLD_TARGET_LOST
    assert modes.select_mode(fault=False, marker_lost=False, rig_moved=False, target_lost=False) \
        == Mode.TRACKING
    assert modes.mode_from_value([2.0]) == Mode.HOLD_RIG_MOVED
    for bad in ([np.nan], [2.5], [-1.0], [99.0]):
        assert modes.mode_from_value(bad) == Mode.HOLD_FAULT


class _SupervisorBench:
    """Drives a Supervisor tick by tick with fixed inputs."""

    def __init__(self, **kwargs):
        self.dut = Supervisor(target_lost_after_s=0.1, marker_lost_after_s=0.05,
                              estimate_status_size=2, **kwargs)
        self.context = self.dut.CreateDefaultContext()
        self.inputs = {
            "target_estimate_status": [1.0, 0.0], "end_effector_estimate_status": [1.0, 0.0],
            "orientation_status": [1.0, 1e-3, 20.0, 0.0, 0.0], "torque_status": np.zeros(8),
        }

    def tick(self, **changes):
        self.inputs.update(changes)
        _fix(self.dut, self.context, self.inputs)
        self.context.SetDiscreteState(self.dut.EvalUniquePeriodicDiscreteUpdate(self.context))
        self.context.SetTime(self.context.get_time() + 1e-3)
        return Mode(int(self.dut.GetOutputPort("mode").Eval(self.context)[0]))


def test_supervisor_rules():
    bench = _SupervisorBench()
    assert bench.dut.GetOutputPort("mode").Eval(bench.context)[0] == Mode.HOLD_TARGET_LOST
    assert bench.tick() == Mode.TRACKING
    assert bench.tick(target_estimate_status=[1.0, 0.09]) == Mode.TRACKING
    assert bench.tick(target_estimate_status=[1.0, 0.11]) == Mode.HOLD_TARGET_LOST
    assert bench.tick(end_effector_estimate_status=[1.0, 0.06]) == Mode.HOLD_MARKER_LOST
    assert bench.tick(end_effector_estimate_status=[np.nan, 0.0]) == Mode.HOLD_MARKER_LOST
    assert bench.tick(end_effector_estimate_status=[1.0, 0.0]) == Mode.HOLD_TARGET_LOST
    assert bench.tick(target_estimate_status=[1.0, 0.0]) == Mode.TRACKING
    assert bench.tick(target_estimate_status=[0.0, 0.0]) == Mode.HOLD_TARGET_LOST
    assert bench.tick(target_estimate_status=[1.0, 0.0]) == Mode.TRACKING
    # A torque fault (the non-finite count grows) holds for fault_hold_s = 0.1 s.
    status = np.zeros(8)
    status[-1] = 1.0
    assert bench.tick(torque_status=status) == Mode.HOLD_FAULT
    fault_ticks = 1
    while bench.tick() == Mode.HOLD_FAULT:
        fault_ticks += 1
        assert fault_ticks < 200
    assert fault_ticks == pytest.approx(100, abs=1)
    assert bench.tick() == Mode.TRACKING  # the same count again is no new fault


def test_supervisor_rig_moved_latch():
    bench = _SupervisorBench(rig_moved_min_hold_s=0.01)
    assert bench.tick() == Mode.TRACKING
    # The estimator restarts its window but still reports valid: hold for at least 10 ms.
    moved = [1.0, 5e-3, 3.0, 1.0, 2.0]
    for _ in range(10):
        assert bench.tick(orientation_status=moved) == Mode.HOLD_RIG_MOVED
    assert bench.tick() == Mode.TRACKING
    # Invalid while the new window fills, then valid again: back to tracking.
    assert bench.tick(orientation_status=[0.0, 0.0, 1.0, 2.0, 3.0]) == Mode.HOLD_RIG_MOVED
    for _ in range(20):
        assert bench.tick() == Mode.HOLD_RIG_MOVED
    assert bench.tick(orientation_status=[1.0, 1e-3, 20.0, 2.0, 0.0]) == Mode.TRACKING
    assert bench.tick() == Mode.TRACKING


def test_supervisor_servoes_with_the_prior_before_the_first_fit():
    # No fit yet (valid 0, no restart): the prior R_ClB is used, the arm must move to give
    # the Kabsch window its data, so this is not a hold.
    bench = _SupervisorBench()
    assert bench.tick(orientation_status=[0.0, 0.0, 2.0, 0.0, 2.0]) == Mode.TRACKING
    # After a restart, the same invalid status holds.
    assert bench.tick(orientation_status=[0.0, 0.0, 2.0, 1.0, 5.0]) == Mode.HOLD_RIG_MOVED


def test_supervisor_can_servo_through_a_rig_move():
    bench = _SupervisorBench(hold_on_rig_moved=False)
    assert bench.tick() == Mode.TRACKING
    assert bench.tick(orientation_status=[0.0, 0.0, 2.0, 1.0, 5.0]) == Mode.TRACKING


# ---- closed loop -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def adaptive_run():
    return simulate_loop(3.0, THETA_MASS_ERROR, adapt=True)


@pytest.mark.slow
def test_closed_loop_tracks_a_moving_target_with_adaptation(adaptive_run):
    t, logs = adaptive_run
    # Starts 0.25 m (~250 px) off a target moving at 0.2 m/s, J_s hat 10 % / 0.1 rad off,
    # masses 50 % low. Error below 4 px (~4 mm) over [2.5, 3] s.
    assert _window_max(t, logs["X_s_error"], 0.0, 0.1) > 200.0
    assert _window_max(t, logs["X_s_error"], 2.5, 3.0) < 4.0
    # S_s_delta: zero at the restart, then back to ~0 (under 5 % of its peak).
    assert np.all(logs["S_s_delta"][:, 0] == 0.0)
    peak = _window_max(t, logs["S_s_delta"], 0.0, 3.0)
    assert _window_max(t, logs["S_s_delta"], 2.5, 3.0) < 0.05 * peak
    # Theta hat moved toward the true masses.
    masses = logs["Theta_hat"][:2, -1]
    assert np.all(masses > THETA_MASS_ERROR[:2] + 0.3)
    assert np.all(np.isfinite(logs["tau"]))
    assert logs["torque_status"][:6, -1].sum() == 0  # never saturated


@pytest.mark.slow
def test_closed_loop_without_adaptation_does_measurably_worse(adaptive_run):
    t, logs = adaptive_run
    t_fixed, logs_fixed = simulate_loop(3.0, THETA_MASS_ERROR, adapt=False)
    np.testing.assert_array_equal(logs_fixed["Theta_hat"][:, -1], THETA_MASS_ERROR)
    error_adaptive = _window_max(t, logs["X_s_error"], 2.0, 3.0)
    error_fixed = _window_max(t_fixed, logs_fixed["X_s_error"], 2.0, 3.0)
    assert error_fixed > 2.0 * error_adaptive


@pytest.mark.slow
def test_closed_loop_hold_decays_joint_speed_and_resumes_without_a_large_jump():
    t_lost, t_back = 1.5, 2.0
    t, logs = simulate_loop(2.3, THETA_MASS_ERROR, target_lost=(t_lost, t_back))
    mode = logs["mode"][0]
    hold = mode != Mode.TRACKING
    # The supervisor holds from t_lost + 0.1 s (target_lost_after_s) until t_back.
    entered = t[np.flatnonzero(hold & (t > 1.0))[0]]
    left = t[np.flatnonzero(~hold & (t > entered))[0]]
    assert entered == pytest.approx(t_lost + 0.1, abs=2.5e-3)
    assert left == pytest.approx(t_back, abs=2.5e-3)
    speed = np.linalg.norm(logs["qdot"], axis=0)
    speed_at_entry = speed[t == entered][0]
    assert speed_at_entry > 0.3
    assert speed[np.searchsorted(t, left) - 1] < 0.15 * speed_at_entry
    # Adaptation frozen during the hold.
    inside = (t > entered + 0.002) & (t < left)
    assert np.ptp(logs["Theta_hat"][:, inside], axis=1).max() == 0.0
    # Resume: the largest one-tick torque change at re-acquisition stays below 25 N m. It is
    # the acceleration feed-forward M q_r'' (the target moved ~0.08 m meanwhile); the velocity
    # part is continuous because S_s_delta(t0) = 0 (see the restart test above).
    tau = logs["tau"][:3]
    k = np.searchsorted(t, left)
    jump = np.abs(np.diff(tau[:, k - 2 : k + 5], axis=1)).max()
    assert jump < 25.0
    assert np.all(np.isfinite(tau))
