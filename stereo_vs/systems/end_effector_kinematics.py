"""Forward kinematics of the servoed point for the controller (paper eqs. 12-13: J(q)).

Paper symbols -> ports: ``X_b`` of the end-effector marker -> ``p_BP`` (P is the marker
point, fixed in frame E); ``J(q)`` -> ``Jq_BP`` (translational Jacobian w.r.t. the servoed
joint velocities), its rate -> ``Jqdot_BP``. B is the plant's world frame (the robot base
of the controller's own model).
"""

from __future__ import annotations

import functools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem, ValueProducer

_ONE_DOF_JOINTS = ("revolute", "prismatic")


def _inboard_chain(plant, body) -> list[int]:
    """Velocity indices of the joints from the world to ``body``, root first; ValueError
    unless every moving joint on that path is revolute or prismatic (welds are skipped)."""
    inboard = {}
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        inboard[joint.child_body().index()] = joint
    chain = []
    world = plant.world_body().index()
    while body.index() != world:
        joint = inboard[body.index()]
        if joint.num_velocities() > 0:
            if joint.type_name() not in _ONE_DOF_JOINTS:
                raise ValueError(f"EndEffectorKinematics needs revolute or prismatic joints; "
                                 f"{joint.name()} is {joint.type_name()}")
            chain.append(joint.velocity_start())
        body = joint.parent_body()
    return chain[::-1]


class MarkerKinematics:
    """``evaluate(q, v) -> [p_BP (3), v_BP (3), Jq_BP (3 n), Jqdot_BP (3 n)]`` of a point P
    fixed in frame E, on a plain plant context (a scratch buffer: every call writes q first).
    Shared by :class:`EndEffectorKinematics` and the fused controller; the quantities are
    documented on the former."""

    def __init__(self, plant, frame_E, p_EP, servoed_joint_velocity_indices=(0, 1, 2)):
        if not plant.is_finalized():
            raise ValueError("EndEffectorKinematics needs a finalized MultibodyPlant")
        self.plant = plant
        self._frame_E = frame_E
        self._frame_B = plant.world_frame()
        self._p_EP = np.asarray(p_EP, dtype=float).reshape(3, 1)
        indices = np.asarray(servoed_joint_velocity_indices, dtype=int).reshape(-1)
        if indices.size == 0 or np.any(indices < 0) or np.any(indices >= plant.num_velocities()):
            raise ValueError(
                f"servoed_joint_velocity_indices must lie in [0, {plant.num_velocities()}), "
                f"got {servoed_joint_velocity_indices}"
            )
        self.servoed = indices
        # (frame of P, p_EP, measured in B, expressed in B), as Drake's point queries take it.
        self.point_P_in_B = (frame_E, self._p_EP, self._frame_B, self._frame_B)
        self.plant_context = plant.CreateDefaultContext()  # scratch only
        self.size = 6 + 6 * indices.size
        # The joints from B to E, root first, up to the last servoed one on the path (the
        # rate of a servoed column needs its ancestors'); servoed joints off the path have
        # zero columns, and zero rates.
        chain = _inboard_chain(plant, frame_E.body())
        on_path = [chain.index(k) for k in indices.tolist() if k in chain]
        self._chain = chain[:max(on_path) + 1] if on_path else []
        self._servoed_set = set(indices.tolist())

    def evaluate(self, q, v) -> np.ndarray:
        plant, context = self.plant, self.plant_context
        plant.SetPositions(context, q)
        p_BP = plant.CalcPointsPositions(context, self._frame_E, self._p_EP, self._frame_B)
        J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV,
                                              *self.point_P_in_B)  # [w; v] rows, 6 x nv
        # Plain floats from here (numpy's per-call overhead dominates at this size).
        columns = J.T.tolist()  # per joint velocity: [w (3), J_k (3)]
        rates = np.asarray(v, dtype=float).tolist()
        v_BP = [0.0, 0.0, 0.0]
        for column, r in zip(columns, rates, strict=True):
            v_BP[0] += column[3] * r
            v_BP[1] += column[4] * r
            v_BP[2] += column[5] * r
        out = p_BP.reshape(3).tolist() + v_BP
        servoed = self.servoed.tolist()
        for row in (3, 4, 5):
            out += [columns[k][row] for k in servoed]
        return np.array(out + self._rate(columns, rates, v_BP))

    def _rate(self, columns, rates, v_BP) -> list:
        """d/dt Jq_BP along the motion (row-major floats), in closed form for a chain of
        revolute and prismatic joints: column i (joint axis w_i, translational column J_i;
        w_i = 0 for a prismatic joint) moves as ``d/dt J_i = omega_i x J_i + w_i x (v_BP -
        sum_{k<i} J_k qdot_k)`` with ``omega_i = sum_{k<i} w_k qdot_k`` the angular velocity
        of joint i's parent (k < i: the joints between B and joint i). ``columns``: the
        spatial Jacobian's columns ``[w, J_k]``; ``rates``: v."""
        found = {}
        ox = oy = oz = 0.0  # omega of the next joint's parent body [rad/s]
        sx, sy, sz = v_BP  # v_BP minus the ancestors' J_k qdot_k [m/s]
        for k in self._chain:
            wx, wy, wz, jx, jy, jz = columns[k]
            if k in self._servoed_set:
                found[k] = (oy * jz - oz * jy + wy * sz - wz * sy,
                            oz * jx - ox * jz + wz * sx - wx * sz,
                            ox * jy - oy * jx + wx * sy - wy * sx)
            r = rates[k]
            ox, oy, oz = ox + wx * r, oy + wy * r, oz + wz * r
            sx, sy, sz = sx - jx * r, sy - jy * r, sz - jz * r
        zero = (0.0, 0.0, 0.0)
        by_column = [found.get(k, zero) for k in self.servoed.tolist()]
        return [c[row] for row in range(3) for c in by_column]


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
    ``Jqdot_BP`` (3 n) [m/(rad s)], d/dt Jq_BP along the current motion, in closed form from
    Drake's spatial Jacobian of P (``MarkerKinematics._rate``: for joint i,
    ``omega_i x J_i + w_i x (v_BP - sum_{k<i} J_k qdot_k)``, exact up to round-off), exactly
    zero when ``v = 0``; the joints between B and E must be revolute or prismatic (welds are
    fine; ValueError otherwise); ``Jqdot_v_BP`` (3) [m/s^2],
    Drake's bias acceleration ``Jdot_full v`` of P (``CalcBiasTranslationalAcceleration``),
    which equals ``Jqdot_BP @ v[servoed]`` when only the servoed joints move.

    Stateless, direct feedthrough: each output is a pure function of the inputs; the first
    four come from one cached evaluation per change of (q, v). The plant context held by
    this object is a scratch evaluation buffer (a cache), never state: every callback writes
    q (and v) into it before reading anything.
    """

    def __init__(self, plant, frame_E, p_EP, servoed_joint_velocity_indices=(0, 1, 2)):
        super().__init__()
        self._model = MarkerKinematics(plant, frame_E, p_EP, servoed_joint_velocity_indices)
        self._plant = plant
        n = self._model.servoed.size
        self._q = self.DeclareVectorInputPort("q", plant.num_positions())
        self._v = self.DeclareVectorInputPort("v", plant.num_velocities())
        q = {self.input_port_ticket(self._q.get_index())}
        qv = q | {self.input_port_ticket(self._v.get_index())}
        # p_BP, v_BP, Jq_BP and Jqdot_BP share one scratch-context evaluation per change of
        # (q, v): one SetPositions, the point's position and its spatial Jacobian.
        self._kinematics = self.DeclareCacheEntry(
            "[p_BP, v_BP, Jq_BP, Jqdot_BP]",
            ValueProducer(
                allocate=AbstractValue.Make(np.zeros(self._model.size)).Clone,
                calc=lambda context, value: value.set_value(
                    self._model.evaluate(self._q.Eval(context), self._v.Eval(context))),
            ),
            prerequisites_of_calc=qv,
        )
        for name, start, size in (
            ("p_BP", 0, 3), ("v_BP", 3, 3), ("Jq_BP", 6, 3 * n), ("Jqdot_BP", 6 + 3 * n, 3 * n)
        ):
            self.DeclareVectorOutputPort(
                name, size, functools.partial(self._calc_slice, slice(start, start + size)),
                prerequisites_of_calc={self._kinematics.ticket()},
            )
        self.DeclareVectorOutputPort(
            "Jqdot_v_BP", 3, self._calc_Jqdot_v_BP, prerequisites_of_calc=qv
        )

    @property
    def model(self) -> MarkerKinematics:
        return self._model

    def _calc_slice(self, entries, context, output):
        output.SetFromVector(self._kinematics.Eval(context)[entries])

    def _calc_Jqdot_v_BP(self, context, output):
        m = self._model
        m.plant.SetPositions(m.plant_context, self._q.Eval(context))
        m.plant.SetVelocities(m.plant_context, self._v.Eval(context))
        bias = m.plant.CalcBiasTranslationalAcceleration(
            m.plant_context, JacobianWrtVariable.kV, *m.point_P_in_B
        )
        output.SetFromVector(np.asarray(bias).reshape(3))
