"""The true payload (robot.payload_*): on the station's plant only, attached at its time."""

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator

from stereo_vs.controller import make_controller
from stereo_vs.robot import tx90
from stereo_vs.scenario import ScenarioError, load_scenario
from stereo_vs.station import advance_to, make_station

MASS_KG = 5.0
COM_M = [0.02, -0.01, 0.1]
ATTACH_S = 0.05


def payload_scenario(**robot):
    sets = [f"robot.payload_kg={MASS_KG}", f"robot.payload_com_m={COM_M}"]
    sets += [f"robot.{k}={v}" for k, v in robot.items()]
    return load_scenario("tx90_circle", sets)


def expected_gravity_change(station, plant_context):
    """J_v(p_com)^T m g: the payload's weight at its centre of mass through the Jacobian."""
    plant = station.plant
    frame = plant.GetFrameByName(tx90.PAYLOAD_FRAME, station.model)
    J = plant.CalcJacobianTranslationalVelocity(
        plant_context, JacobianWrtVariable.kV, frame, np.asarray(COM_M), plant.world_frame(),
        plant.world_frame())
    return J.T @ (MASS_KG * plant.gravity_field().gravity_vector())


def arm_gravity(station, plant_context):
    return station.plant.CalcGravityGeneralizedForces(plant_context)[:6]


def test_payload_attached_mid_run_changes_the_true_gravity_torque_by_its_weight():
    station = make_station(payload_scenario(payload_attach_time_s=ATTACH_S))
    assert station.payload_attach_time_s == ATTACH_S
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    station.diagram.GetInputPort("tx90.torque_commanded").FixValue(context, np.zeros(6))
    plant_context = station.plant.GetMyMutableContextFromRoot(context)
    bare = tx90.make_tx90_plant(X_WB=station.X_WB)
    bare_context = bare.CreateDefaultContext()

    simulator.Initialize()
    advance_to(simulator, station, ATTACH_S - 0.01)
    assert station.payload.get_mass(plant_context) == 0.0
    bare.SetPositions(bare_context, station.plant.GetPositions(plant_context, station.model))
    np.testing.assert_allclose(arm_gravity(station, plant_context),
                               bare.CalcGravityGeneralizedForces(bare_context), atol=1e-9)

    advance_to(simulator, station, ATTACH_S)  # stops at the attach time and grips it
    assert context.get_time() == pytest.approx(ATTACH_S)
    assert station.payload.get_mass(plant_context) == MASS_KG
    bare.SetPositions(bare_context, station.plant.GetPositions(plant_context, station.model))
    change = arm_gravity(station, plant_context) - bare.CalcGravityGeneralizedForces(bare_context)
    expected = expected_gravity_change(station, plant_context)
    assert np.linalg.norm(expected[:3]) > 10.0  # 5 kg on a ~0.8 m lever: tens of N m on J2
    np.testing.assert_allclose(change, expected, atol=1e-9)

    advance_to(simulator, station, ATTACH_S + 0.02)  # it stays gripped
    assert station.payload.get_mass(plant_context) == MASS_KG


def test_payload_from_the_start_is_in_the_plant_defaults():
    station = make_station(payload_scenario())
    assert station.payload_attach_time_s is None
    context = station.plant.CreateDefaultContext()
    assert station.payload.get_mass(context) == MASS_KG
    bare = tx90.make_tx90_plant(X_WB=station.X_WB)
    bare_context = bare.CreateDefaultContext()
    bare.SetPositions(bare_context, station.plant.GetPositions(context, station.model))
    change = arm_gravity(station, context) - bare.CalcGravityGeneralizedForces(bare_context)
    np.testing.assert_allclose(change, expected_gravity_change(station, context), atol=1e-9)


def test_no_payload_adds_no_body():
    station = make_station(load_scenario("tx90_circle"))
    assert station.payload is None
    assert not station.plant.HasBodyNamed(tx90.PAYLOAD_BODY)


def test_the_controller_never_sees_the_payload():
    with_payload = make_controller(payload_scenario(payload_attach_time_s=ATTACH_S))
    without = make_controller(load_scenario("tx90_circle"))
    assert not with_payload.plant.HasBodyNamed(tx90.PAYLOAD_BODY)
    np.testing.assert_array_equal(with_payload.theta_initial, without.theta_initial)
    contexts = [c.plant.CreateDefaultContext() for c in (with_payload, without)]
    np.testing.assert_array_equal(*(c.plant.CalcGravityGeneralizedForces(x)
                                    for c, x in zip((with_payload, without), contexts,
                                                    strict=True)))


@pytest.mark.parametrize("override", ["robot.payload_kg=-1", "robot.payload_com_m=[0, 0]",
                                      "robot.payload_attach_time_s=-0.5",
                                      "robot.payload_kg=.nan"])
def test_bad_payload_is_a_clear_error(override):
    with pytest.raises(ScenarioError, match="payload"):
        load_scenario("tx90_circle", [override])


@pytest.mark.slow
def test_closed_loop_with_a_payload_gripped_mid_run_logs_the_split_of_its_error():
    """A short tx90_payload run through run_scenario (gripped at 0.5 s) runs clean, and its log
    carries what the estimation / control split of the task error needs."""
    from stereo_vs.metrics import compute_metrics
    from stereo_vs.simulation import run_scenario

    scenario = load_scenario("tx90_payload", ["duration_s=1.5",
                                              "robot.payload_attach_time_s=0.5",
                                              "evaluation.perturbation_times_s=[0.5]"])
    result = run_scenario(scenario)
    assert result.sim_time_s == pytest.approx(1.5)
    m = compute_metrics(result.log, scenario, result.wall_time_s, result.sim_time_s)
    assert not m["nan_detected"]
    assert m["estimation_error_rms_mm"] is not None and m["control_error_rms_mm"] is not None
    assert m["steady_task_error_rms_mm"] <= (m["estimation_error_rms_mm"]
                                            + m["control_error_rms_mm"] + 1e-9)


@pytest.mark.slow
def test_with_the_gamma_rule_adaptation_lowers_the_error_after_an_attach():
    """tx90_payload with the paper's law the only compensation (K1 = K2 = 0), the payload
    gripped at 1.5 s: Gamma from a 20 ms adaptation time constant (docs/tuning.md,
    "Adaptation gain") against adapt=false, the RMS task error over [2, 3] s."""
    from stereo_vs.metrics import task_error_vectors_mm
    from stereo_vs.simulation import run_scenario

    common = ["duration_s=3.0", "robot.payload_attach_time_s=1.5",
              "evaluation.perturbation_times_s=[1.5]", "controller.gains.K1=[0, 0, 0]",
              "controller.gains.K2=[0, 0, 0]"]
    rms = {}
    for name, switch in (("adaptive", "controller.gains.adaptation_time_constant_s=0.02"),
                         ("fixed", "controller.gains.adapt=false")):
        result = run_scenario(load_scenario("tx90_payload", [*common, switch]))
        t, e = result.log["t"], np.linalg.norm(task_error_vectors_mm(result.log), axis=1)
        rms[name] = float(np.sqrt(np.mean(e[(t >= 2.0) & (t <= 3.0)] ** 2)))
    # Measured 3.95 mm adaptive against 4.68 mm fixed (1.18x); peaks after the attach 6.5 vs
    # 7.6 mm. The 10 s runs of docs/tuning.md give 1.19-1.24x on seeds 1-3.
    assert rms["fixed"] > 1.1 * rms["adaptive"], rms
