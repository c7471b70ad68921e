"""Forward kinematics of the servoed point for the controller (paper eqs. 12-13: J(q)).

Paper symbols -> ports: ``X_b`` of the end-effector marker -> ``p_BP`` (P is the marker
point, fixed in frame E); ``J(q)`` -> ``Jq_BP`` (translational Jacobian w.r.t. the servoed
joint velocities), its rate -> ``Jqdot_BP``. B is the plant's world frame (the robot base
of the controller's own model).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

# Size of the configuration step of the directional difference in Jqdot_BP [rad]:
# step = DIRECTIONAL_STEP_RAD along qdot/|qdot|, i.e. eps = DIRECTIONAL_STEP_RAD / |qdot|.
DIRECTIONAL_STEP_RAD = 1e-5


class EndEffectorKinematics(LeafSystem):
    """Position, velocity, Jacobian and Jacobian rate of a point P fixed in frame E.

    .. pydrake_system::

        name: EndEffectorKinematics
        input_ports:
        - q
        - v
        output_ports:
        - p_BP
        - v_BP
        - Jq_BP
        - Jqdot_BP
        - Jqdot_v_BP

    Inputs: ``q`` (nq) and ``v`` (nv), the plant's positions [rad, m] and velocities.
    Outputs, with B the plant's world frame and n the number of servoed velocities:
    ``p_BP`` (3) [m]; ``v_BP`` (3) [m/s] ``= J_full v``; ``Jq_BP`` (3 n, row-major) [m/rad],
    the columns of the translational Jacobian (w.r.t. v) for ``servoed_joint_velocity_indices``;
    ``Jqdot_BP`` (3 n) [m/(rad s)], d/dt Jq_BP along the current motion, by the central
    directional difference ``[Jq(q + eps qdot) - Jq(q - eps qdot)] / (2 eps)`` with
    ``qdot = N(q) v`` and ``eps = DIRECTIONAL_STEP_RAD / |qdot|`` (a 1e-5 rad step: truncation
    ~ step^2 |qdot| |d3 J/dq3| / 6, rounding ~ 1e-16 |J| |qdot| / step, both ~1e-10 relative);
    exactly zero when ``qdot = 0`` (the perturbed q is not re-normalised: meant for arms of
    revolute/prismatic joints, not quaternion floating bases); ``Jqdot_v_BP`` (3) [m/s^2],
    Drake's bias acceleration ``Jdot_full v`` of P (``CalcBiasTranslationalAcceleration``),
    which equals ``Jqdot_BP @ v[servoed]`` when only the servoed joints move.

    Stateless, direct feedthrough: each output is a pure function of the inputs. The
    plant context held by this object is a scratch evaluation buffer (a cache), never
    state: every callback writes q (and v) into it before reading anything.
    """

    def __init__(self, plant, frame_E, p_EP, servoed_joint_velocity_indices=(0, 1, 2)):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("EndEffectorKinematics needs a finalized MultibodyPlant")
        self._plant = plant
        self._frame_E = frame_E
        self._frame_B = plant.world_frame()
        self._p_EP = np.asarray(p_EP, dtype=float).reshape(3, 1)
        indices = np.asarray(servoed_joint_velocity_indices, dtype=int).reshape(-1)
        if indices.size == 0 or np.any(indices < 0) or np.any(indices >= plant.num_velocities()):
            raise ValueError(
                f"servoed_joint_velocity_indices must lie in [0, {plant.num_velocities()}), "
                f"got {servoed_joint_velocity_indices}"
            )
        self._servoed = indices
        # (frame of P, p_EP, measured in B, expressed in B), as Drake's point queries take it.
        self._point_P_in_B = (frame_E, self._p_EP, self._frame_B, self._frame_B)
        n = indices.size
        self._plant_context = plant.CreateDefaultContext()  # scratch only; see docstring
        self._q = self.DeclareVectorInputPort("q", plant.num_positions())
        self._v = self.DeclareVectorInputPort("v", plant.num_velocities())
        q = {self.input_port_ticket(self._q.get_index())}
        qv = q | {self.input_port_ticket(self._v.get_index())}
        self.DeclareVectorOutputPort("p_BP", 3, self._calc_p_BP, prerequisites_of_calc=q)
        self.DeclareVectorOutputPort("v_BP", 3, self._calc_v_BP, prerequisites_of_calc=qv)
        self.DeclareVectorOutputPort("Jq_BP", 3 * n, self._calc_Jq_BP, prerequisites_of_calc=q)
        self.DeclareVectorOutputPort(
            "Jqdot_BP", 3 * n, self._calc_Jqdot_BP, prerequisites_of_calc=qv
        )
        self.DeclareVectorOutputPort(
            "Jqdot_v_BP", 3, self._calc_Jqdot_v_BP, prerequisites_of_calc=qv
        )

    def _set(self, context, with_velocities: bool):
        self._plant.SetPositions(self._plant_context, self._q.Eval(context))
        if with_velocities:
            self._plant.SetVelocities(self._plant_context, self._v.Eval(context))

    def _J_full(self) -> np.ndarray:
        """Translational Jacobian of P in B w.r.t. v at the scratch context's q (3 x nv)."""
        return self._plant.CalcJacobianTranslationalVelocity(
            self._plant_context, JacobianWrtVariable.kV, *self._point_P_in_B
        )

    def _calc_p_BP(self, context, output):
        self._set(context, with_velocities=False)
        p_BP = self._plant.CalcPointsPositions(
            self._plant_context, self._frame_E, self._p_EP, self._frame_B
        )
        output.SetFromVector(p_BP.reshape(3))

    def _calc_v_BP(self, context, output):
        self._set(context, with_velocities=False)
        output.SetFromVector(self._J_full() @ self._v.Eval(context))

    def _calc_Jq_BP(self, context, output):
        self._set(context, with_velocities=False)
        output.SetFromVector(self._J_full()[:, self._servoed].reshape(-1))

    def _calc_Jqdot_BP(self, context, output):
        q = self._q.Eval(context)
        self._set(context, with_velocities=False)
        qdot = self._plant.MapVelocityToQDot(self._plant_context, self._v.Eval(context))
        speed = float(np.linalg.norm(qdot))
        if speed == 0.0:
            output.SetFromVector(np.zeros(3 * self._servoed.size))
            return
        eps = DIRECTIONAL_STEP_RAD / speed
        self._plant.SetPositions(self._plant_context, q + eps * qdot)
        J_plus = self._J_full()[:, self._servoed]
        self._plant.SetPositions(self._plant_context, q - eps * qdot)
        J_minus = self._J_full()[:, self._servoed]
        output.SetFromVector(((J_plus - J_minus) / (2.0 * eps)).reshape(-1))

    def _calc_Jqdot_v_BP(self, context, output):
        self._set(context, with_velocities=True)
        bias = self._plant.CalcBiasTranslationalAcceleration(
            self._plant_context, JacobianWrtVariable.kV, *self._point_P_in_B
        )
        output.SetFromVector(np.asarray(bias).reshape(3))
