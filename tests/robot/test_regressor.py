"""Eq. (17) regressor: generated code vs Drake's own dynamics (independent reference).

Reference for ``Y_r Theta``: ``CalcMassMatrix`` qr_ddot + polarised ``CalcBiasTerm``
(Christoffel C) - ``CalcGravityGeneralizedForces`` + joint damping, all numeric Drake; and
``CalcInverseDynamics`` with Drake's force elements (gravity and joint damping) when
qr = q. Tolerance 1e-9 N m absolute (torques are O(100) N m; double round-off ~1e-13).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pydrake.symbolic as sym
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces

from stereo_vs.robot import regressor
from stereo_vs.robot.generated import tx90_regressor
from stereo_vs.robot.tx90 import make_tx90_plant, model_path

ATOL = 1e-9  # N m
OTHER_WELD = (0.4, 0.9, -1.2)  # rad; differs from the cached file's weld angles

# A small 3-link arm (not the TX90): offsets, a body welded at a tilted pose, a gear ratio
# != 1 and one joint without an actuator, to show the pipeline is model-agnostic.
ARM_URDF = """<?xml version="1.0"?>
<robot name="arm3" xmlns:drake="http://drake.mit.edu">
  <link name="base_link"/>
  <link name="link_1"><inertial><origin xyz="0.02 0.01 -0.06"/><mass value="20"/>
    <inertia ixx="0.5" iyy="0.45" izz="0.35" ixy="-0.03" ixz="-0.05" iyz="-0.07"/>
  </inertial></link>
  <link name="link_2"><inertial><origin xyz="0.01 0.2 0.17"/><mass value="15"/>
    <inertia ixx="0.9" iyy="1.0" izz="0.12" ixy="0.01" ixz="0.02" iyz="0.006"/>
  </inertial></link>
  <link name="link_3"><inertial><origin xyz="0.003 0.015 0.004"/><mass value="8"/>
    <inertia ixx="0.12" iyy="0.11" izz="0.07" ixy="0.001" ixz="0.002" iyz="0.007"/>
  </inertial></link>
  <link name="wrist"><inertial><origin xyz="-0.0025 0.01 0.29"/><mass value="5"/>
    <inertia ixx="0.08" iyy="0.07" izz="0.03" ixy="0.001" ixz="0.0014" iyz="0.002"/>
  </inertial></link>
  <joint name="joint_1" type="revolute"><parent link="base_link"/><child link="link_1"/>
    <origin xyz="0 0 0.478"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="300" velocity="7"/><dynamics damping="5.0"/></joint>
  <joint name="joint_2" type="revolute"><parent link="link_1"/><child link="link_2"/>
    <origin xyz="0.05 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="300" velocity="7"/><dynamics damping="4.0"/></joint>
  <joint name="joint_3" type="revolute"><parent link="link_2"/><child link="link_3"/>
    <origin xyz="0 0.05 0.425"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="80" velocity="7"/><dynamics damping="1.5"/></joint>
  <joint name="wrist_weld" type="fixed"><parent link="link_3"/><child link="wrist"/>
    <origin xyz="0 0 0.1" rpy="0.3 -0.2 0.5"/></joint>
  <transmission name="t1"><type>transmission_interface/SimpleTransmission</type>
    <joint name="joint_1"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="joint_1"><drake:rotor_inertia value="2.0"/>
      <drake:gear_ratio value="1"/></actuator></transmission>
  <transmission name="t2"><type>transmission_interface/SimpleTransmission</type>
    <joint name="joint_2"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="joint_2"><drake:rotor_inertia value="0.2"/>
      <drake:gear_ratio value="3"/></actuator></transmission>
</robot>
"""


def _random_points(rng, count):
    """(q, qdot, qr_dot, qr_ddot) samples over the joint ranges and a few rad/s."""
    for _ in range(count):
        yield (
            rng.uniform(-np.pi, np.pi, 3),
            rng.uniform(-3.0, 3.0, 3),
            rng.uniform(-3.0, 3.0, 3),
            rng.uniform(-10.0, 10.0, 3),
        )


def _drake_eq17(plant, context, q, qdot, qr_dot, qr_ddot):
    """M qr_ddot + C(q, qdot) qr_dot + G + B qr_dot from numeric Drake (eq. 17's right side)."""
    plant.SetPositions(context, q)
    plant.SetVelocities(context, qdot + qr_dot)
    bias_plus = plant.CalcBiasTerm(context)
    plant.SetVelocities(context, qdot - qr_dot)
    bias_minus = plant.CalcBiasTerm(context)
    M = plant.CalcMassMatrix(context)
    tau_g = plant.CalcGravityGeneralizedForces(context)  # on the right-hand side in Drake
    damping = np.array(
        [plant.get_joint(j).GetDampingVector(context)[0] for j in plant.GetJointIndices()
         if plant.get_joint(j).num_velocities() == 1]
    )
    return M @ qr_ddot + (bias_plus - bias_minus) / 4.0 - tau_g + damping * qr_dot


@pytest.fixture(scope="module")
def arm_plant():
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(ARM_URDF, "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link"))
    plant.Finalize()
    return plant


@pytest.fixture(scope="module")
def tx90_generated():
    """A fresh derivation for the TX90, wrist welded at OTHER_WELD (~2 s)."""
    plant = make_tx90_plant(weld_wrist_at=OTHER_WELD)
    return regressor.generate_regressor(plant, '"""test"""\n')


def _body(source: str) -> str:
    """The generated module without its header (everything from the first import on)."""
    return source[source.index("from math import"):]


# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "mass_scale, weld_wrist_at",
    [(1.0, tx90_regressor.WELD_WRIST_AT), (1.3, OTHER_WELD)],
    ids=["nominal", "mass1.3-other-wrist"],
)
def test_tx90_regressor_matches_drake_dynamics(mass_scale, weld_wrist_at):
    plant = make_tx90_plant(mass_scale=mass_scale, weld_wrist_at=weld_wrist_at)
    context = plant.CreateDefaultContext()
    theta = regressor.lumped_parameters(plant)
    assert theta.shape == (len(tx90_regressor.PARAMETER_NAMES),)
    rng = np.random.default_rng(17)
    for point in _random_points(rng, 50):
        Y = regressor.evaluate(*point)
        assert Y.shape == (3, theta.size)
        np.testing.assert_allclose(
            Y @ theta, _drake_eq17(plant, context, *point), rtol=0, atol=ATOL
        )


def test_same_regressor_different_theta_for_a_heavier_model():
    theta_nominal = regressor.lumped_parameters(make_tx90_plant(weld_wrist_at=(0, 0, 0)))
    theta_heavy = regressor.lumped_parameters(
        make_tx90_plant(mass_scale=1.3, weld_wrist_at=(0, 0, 0))
    )
    # Inertial base parameters scale by 1.3; rotor inertia (lumped into some) and damping
    # do not, so Theta changes but not uniformly.
    damping = [i for i, name in enumerate(tx90_regressor.PARAMETER_NAMES) if name[:2] == "b_"]
    assert len(damping) == 3
    np.testing.assert_allclose(theta_heavy[damping], theta_nominal[damping], rtol=1e-12)
    inertial = [i for i in range(theta_nominal.size) if i not in damping]
    assert np.max(np.abs(theta_heavy[inertial] - theta_nominal[inertial])) > 0.1


def test_inverse_dynamics_when_reference_equals_state():
    """qr = q: Y_r(q, v, v, vdot) Theta = CalcInverseDynamics with gravity and damping."""
    plant = make_tx90_plant(mass_scale=1.3, weld_wrist_at=OTHER_WELD)
    context = plant.CreateDefaultContext()
    theta = regressor.lumped_parameters(plant, context)
    rng = np.random.default_rng(3)
    for q, v, _, vdot in _random_points(rng, 50):
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        forces = MultibodyForces(plant)
        plant.CalcForceElementsContribution(context, forces)  # gravity + joint damping
        tau_id = plant.CalcInverseDynamics(context, vdot, forces)
        np.testing.assert_allclose(regressor.evaluate(q, v, v, vdot) @ theta, tau_id,
                                   rtol=0, atol=ATOL)


def test_lumped_parameters_read_the_context():
    plant = make_tx90_plant(weld_wrist_at=(0, 0, 0))
    context = plant.CreateDefaultContext()
    theta_default = regressor.lumped_parameters(plant, context)
    plant.GetBodyByName("link_3").SetMass(context, 25.0)
    actuator = plant.GetJointActuatorByName("joint_3")
    actuator.SetRotorInertia(context, 2.0 * actuator.rotor_inertia(context))
    theta = regressor.lumped_parameters(plant, context)
    assert np.max(np.abs(theta - theta_default)) > 1.0
    rng = np.random.default_rng(5)
    for point in _random_points(rng, 10):
        np.testing.assert_allclose(regressor.evaluate(*point) @ theta,
                                   _drake_eq17(plant, context, *point), rtol=0, atol=ATOL)


def test_christoffel_form_makes_Mdot_minus_2C_skew():
    """N = M' - 2 C is skew (the passivity property used in the paper's proof).

    M(q) and C(q, v) are read off the regressor itself; M' = dM/dq . v by central
    differences (step 1e-5 rad: truncation ~1e-10, round-off ~1e-10 relative).
    """
    plant = make_tx90_plant(weld_wrist_at=OTHER_WELD)
    theta = regressor.lumped_parameters(plant)
    zero, eye = np.zeros(3), np.eye(3)

    def mass_matrix(q):
        tau0 = regressor.evaluate(q, zero, zero, zero) @ theta
        return np.column_stack(
            [regressor.evaluate(q, zero, zero, e) @ theta - tau0 for e in eye]
        )

    def coriolis_matrix(q, v):  # Y(q, v, w, 0) - Y(q, 0, w, 0) = C(q, v) w
        return np.column_stack(
            [(regressor.evaluate(q, v, e, zero) - regressor.evaluate(q, zero, e, zero)) @ theta
             for e in eye]
        )

    rng = np.random.default_rng(11)
    h = 1e-5
    for q, v, _, _ in _random_points(rng, 20):
        M_dot = (mass_matrix(q + h * v) - mass_matrix(q - h * v)) / (2 * h)
        N = M_dot - 2.0 * coriolis_matrix(q, v)
        assert np.max(np.abs(N)) > 1e-2  # not trivially zero
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-6)
        np.testing.assert_allclose(  # and Drake's mass matrix agrees with the regressor's
            mass_matrix(q), _mass_matrix_drake(plant, q), rtol=0, atol=ATOL
        )


def _mass_matrix_drake(plant, q):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return plant.CalcMassMatrix(context)


def test_generated_code_equals_symbolic_evaluation(tx90_generated):
    Y_symbolic = tx90_generated.symbolic_Y_r()
    symbolic = tx90_generated.symbolic
    rng = np.random.default_rng(23)
    for point in _random_points(rng, 4):
        expected = sym.Evaluate(Y_symbolic, symbolic.environment(*point))
        np.testing.assert_allclose(regressor.evaluate(*point), expected, rtol=0, atol=1e-11)


def test_regressor_does_not_depend_on_the_wrist_weld_angles(tx90_generated):
    """Derived at other wrist angles, the generated code is the committed code, byte for byte;
    only Theta (the composite inertia of link_3) changes. This is also the up-to-date check
    of the generator itself."""
    committed = Path(tx90_regressor.__file__).read_text()
    assert _body(tx90_generated.source) == _body(committed), (
        "the generated regressor is stale or depends on the weld angles; regenerate with "
        f"`{regressor.REGENERATE_COMMAND}` and review the diff"
    )
    theta_a = regressor.lumped_parameters(make_tx90_plant(weld_wrist_at=(0, 0, 0)))
    theta_b = regressor.lumped_parameters(make_tx90_plant(weld_wrist_at=OTHER_WELD))
    assert np.max(np.abs(theta_a - theta_b)) > 1e-3


def test_committed_regressor_is_up_to_date_with_the_urdf():
    message = (
        "stereo_vs/robot/generated/tx90_regressor.py was generated from another {what}; "
        f"regenerate it with `{regressor.REGENERATE_COMMAND}` and commit the result"
    )
    assert regressor.file_sha256(model_path()) == tx90_regressor.URDF_SHA256, message.format(
        what="tx90.urdf"
    )
    assert tx90_regressor.GENERATOR_VERSION == regressor.GENERATOR_VERSION, message.format(
        what="generator version"
    )
    assert regressor.weld_sha256(tx90_regressor.WELD_WRIST_AT) == (
        tx90_regressor.WELD_WRIST_AT_SHA256
    ), message.format(what="set of weld angles")


def test_model_agnostic_pipeline_on_a_three_link_arm(arm_plant, tmp_path):
    generated = regressor.generate_regressor(arm_plant, '"""arm3"""\n')
    path = tmp_path / "arm3_regressor.py"
    path.write_text(generated.source)
    module = regressor.load_generated_module(path)
    theta = regressor.lumped_parameters(arm_plant, generated=module)
    # The gear ratio 3 shows up as rotor * 9 in Theta, and Drake's M agrees (below).
    assert regressor.physical_parameters(arm_plant, names=("J_joint_2",))[0] == pytest.approx(1.8)
    context = arm_plant.CreateDefaultContext()
    rng = np.random.default_rng(29)
    for point in _random_points(rng, 20):
        np.testing.assert_allclose(module.regressor(*point) @ theta,
                                   _drake_eq17(arm_plant, context, *point), rtol=0, atol=ATOL)


def test_non_finite_input_raises():
    good = np.zeros(3)
    bad = np.array([0.0, np.nan, 0.0])
    for index in range(4):
        args = [good] * 4
        args[index] = bad
        with pytest.raises(ValueError, match="non-finite"):
            regressor.evaluate(*args)
    with pytest.raises(ValueError):
        regressor.evaluate(np.zeros(4), good, good, good)


def test_lumped_parameters_refuse_a_plant_of_another_shape():
    with pytest.raises(ValueError, match="do not match"):
        regressor.lumped_parameters(make_tx90_plant())  # 6-DOF, not wrist-welded


def test_lumped_parameters_refuse_a_plant_the_cached_regressor_does_not_describe():
    """A base translation is fine (Y_r is in base coordinates); gravity off or a tilted base
    changes G(q), which the cached code hard-codes, so Theta is refused, not silently wrong."""
    shifted = make_tx90_plant(weld_wrist_at=(0, 0, 0), X_WB=RigidTransform([0.3, -0.2, 0.7]))
    np.testing.assert_allclose(
        regressor.lumped_parameters(shifted),
        regressor.lumped_parameters(make_tx90_plant(weld_wrist_at=(0, 0, 0))), rtol=0, atol=1e-12,
    )
    for plant in (
        make_tx90_plant(weld_wrist_at=(0, 0, 0), gravity=False),
        make_tx90_plant(weld_wrist_at=(0, 0, 0), X_WB=RigidTransform(RollPitchYaw(0.2, 0, 0),
                                                                     np.zeros(3))),
    ):
        with pytest.raises(ValueError, match="does not reproduce"):
            regressor.lumped_parameters(plant)
