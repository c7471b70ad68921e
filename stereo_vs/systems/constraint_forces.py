"""Environment-constraint torques of paper Section IV (Fig. 4), on the controller's own model.

The math is in :mod:`stereo_vs.constraints.potentials` and
:mod:`stereo_vs.constraints.singularity`; the geometry in
:mod:`stereo_vs.robot.controller_scene`. This file wires ports, queries and the sum.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from stereo_vs.constraints import singularity
from stereo_vs.constraints.potentials import Potential, repulsive_magnitude
from stereo_vs.robot.controller_scene import ControllerScene

#: The forces, in the order of their entries in ``constraint_status``.
FORCE_NAMES: tuple[str, ...] = (
    "obstacles", "self_collision", "table", "elbow", "shoulder", "manipulability",
    "joint_limits",
)
_DISTANCE_FORCES = ("obstacles", "self_collision", "table")
_ANGULAR_FORCES = ("elbow", "joint_limits")  # influence given in deg, alpha per rad

#: ``constraint_status`` layout (see ConstraintForces).
STATUS_NAMES: tuple[str, ...] = (
    "min_obstacle_distance_m", "min_self_distance_m", "min_table_clearance_m",
    "elbow_margin_deg", "shoulder_r_m", "manipulability_m3",
    *(f"{name}_{what}" for name in FORCE_NAMES for what in ("magnitude", "active")),
    "ok", "bad_evaluations",
)
STATUS = {name: i for i, name in enumerate(STATUS_NAMES)}
STATUS_SIZE = len(STATUS_NAMES)


def potential_from_config(force_config, angular: bool = False) -> Potential:
    """A :class:`~stereo_vs.scenario.ForceConfig` as SI :class:`Potential` parameters
    (``angular``: influence given in deg, converted to rad; alpha is per rad)."""
    f = force_config
    influence = np.radians(f.influence) if angular else f.influence
    return Potential(float(influence), f.gain, f.alpha, f.damping, f.max_force)


def witness_arm_first(pair, swap: bool):
    """(n, p_ACa, p_BCb) of a SignedDistancePair with the roles of A and B exchanged when
    ``swap``: ``n`` always pushes the first geometry away from the second (``nhat_BA``)."""
    if swap:
        return -pair.nhat_BA_W, pair.p_BCb, pair.p_ACa
    return pair.nhat_BA_W, pair.p_ACa, pair.p_BCb


@dataclasses.dataclass
class _Evaluation:
    tau: np.ndarray
    status: np.ndarray  # all entries but bad_evaluations


class ConstraintForces(LeafSystem):
    """tau_constraint = sum of J_c^T F over the Section IV forces + joint-space barriers.

    .. pydrake_system::

        name: ConstraintForces
        input_ports:
        - q
        - v
        output_ports:
        - tau_constraint
        - constraint_status

    Inputs: ``q`` (6) [rad], ``v`` (6) [rad/s] of the controller's own model.

    Outputs: ``tau_constraint`` (6) [N m]; ``constraint_status`` (``STATUS_SIZE`` = 22), laid
    out by ``STATUS_NAMES``: min obstacle distance, min self distance, min table clearance
    [m] (each the smallest signed distance over its pairs, capped at the query range, i.e.
    the largest of the three influences: the cap means "at least this"), elbow margin
    ``|q3 + phi|`` [deg], shoulder ``r`` [m], manipulability ``w`` [m^3], then per force in
    ``FORCE_NAMES`` its magnitude (distance forces: sum of |F| over pairs after the shared
    bound [N]; shoulder and manipulability |F| [N]; elbow and joint limits sum |tau| [N m])
    and its active count (pairs or joints inside the band), then ``ok`` (1, or 0 when this
    evaluation was refused) and ``bad_evaluations`` (count of refused periodic ticks, a
    state).

    The forces (all from :func:`~stereo_vs.constraints.potentials.repulsive_magnitude`: zero
    outside the influence, continuous at its edge, approach-damped inside, bounded):

    - obstacles, table, self-collision: every arm geometry pair returned by
      ``ComputeSignedDistancePairwiseClosestPoints(max_distance = query range)`` whose
      distance ``d`` is inside its category's influence contributes (per pair, not only the
      closest: the sum stays continuous in q when the closest pair changes; a min-pair rule
      would make the direction jump); the pairs of one category share its bound, their
      torques scaled by ``min(1, max_force / sum |F|)``. For an arm link against the
      environment, the force
      ``F = f(d, d_rate) n`` acts at the arm's witness point C along the separating
      direction ``n`` (away from the obstacle), ``tau = J_C^T F`` with ``J_C`` the
      translational Jacobian of C in B and ``d_rate = n . J_C v``. For a self pair (A, B)
      the equal and opposite forces give ``tau = (J_Ca - J_Cb)^T f n_BA``.
    - elbow and shoulder joint-space barriers, the joint-limit barrier (each joint), and
      optionally (``manipulability.enabled``) the paper's task-space manipulability force;
      see :mod:`stereo_vs.constraints.singularity` for the forms and why.

    ``constraints_config.enabled = False`` gives zero torque but the status is still
    computed; a force with ``enabled = False`` contributes nothing.

    Timing: ``tau_constraint`` is a direct-feedthrough output of (q, v), computed once per
    change of the inputs in a cache entry shared with the status, so the only hold in the
    torque chain stays ``TorqueOutput``'s (no extra tick of delay on a damping term). A
    periodic update every ``period_s`` only counts refused evaluations.

    Bad input: non-finite q or v, a failed distance query (RuntimeError) or a non-finite
    result give zero torque and ``ok = 0``; never NaN.

    The scene's contexts are scratch buffers written on every evaluation (see
    ``ControllerScene``).

    Args:
        scene: the controller's collision scene (``make_controller_scene``).
        constraints_config: a :class:`~stereo_vs.scenario.ConstraintsConfig`.
        period_s: the tick of the bad-evaluation counter [s].
        arm_geometry: the forearm point whose singularities are avoided (default: the wrist
            centre, whose singular set q3 = 0, r = 0 does not depend on the wrist).
        side: the branch (+1 / -1) the elbow and shoulder barriers push toward when exactly
            on the singularity.
    """

    def __init__(self, scene: ControllerScene, constraints_config, period_s=1e-3,
                 arm_geometry: singularity.ArmGeometry | None = None, side: float = 1.0):
        super().__init__()
        self._scene = scene
        self._plant = scene.plant
        self._frame_B = self._plant.world_frame()
        self._period_s = float(period_s)
        self._enabled = bool(constraints_config.enabled)
        self._geometry = arm_geometry or singularity.ArmGeometry()
        self._side = float(side)
        self._potential = {
            name: potential_from_config(getattr(constraints_config, name),
                                        angular=name in _ANGULAR_FORCES)
            for name in FORCE_NAMES
        }
        self._on = {name: bool(getattr(constraints_config, name).enabled)
                    for name in FORCE_NAMES}
        self._query_range = max(self._potential[name].influence for name in _DISTANCE_FORCES)
        self._lower = self._plant.GetPositionLowerLimits()
        self._upper = self._plant.GetPositionUpperLimits()
        nq, nv = self._plant.num_positions(), self._plant.num_velocities()
        if nq != 6 or nv != 6:
            raise ValueError(f"ConstraintForces expects the 6-joint TX90 scene, got {nq}/{nv}")

        # GeometryId -> (kind, frame G fixed at the geometry): kind "arm", "obstacles", "table".
        self._geometries = {gid: ("arm", frame) for gid, frame in scene.geometry_frames.items()}
        self._geometries.update({gid: ("obstacles", None) for gid in scene.obstacle_ids})
        if scene.table_id is not None:
            self._geometries[scene.table_id] = ("table", None)

        self._q = self.DeclareVectorInputPort("q", nq)
        self._v = self.DeclareVectorInputPort("v", nv)
        self._bad_index = self.DeclareDiscreteState(BasicVector([0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(self._period_s, 0.0, self._count_bad)
        qv = {self.input_port_ticket(self._q.get_index()),
              self.input_port_ticket(self._v.get_index())}
        self._cache = self.DeclareCacheEntry(
            "constraint torques and status",
            ValueProducer(allocate=AbstractValue.Make(_Evaluation(np.zeros(6), np.zeros(
                STATUS_SIZE - 1))).Clone, calc=self._evaluate),
            prerequisites_of_calc=qv,
        )
        self.DeclareVectorOutputPort(
            "tau_constraint", 6,
            lambda context, output: output.SetFromVector(self._cache.Eval(context).tau),
            prerequisites_of_calc={self._cache.ticket()},
        )
        self.DeclareVectorOutputPort(
            "constraint_status", STATUS_SIZE, self._calc_status,
            prerequisites_of_calc={self._cache.ticket(), self.xd_ticket()},
        )

    @property
    def period_s(self) -> float:
        """The bad-evaluation counter's period [s]."""
        return self._period_s

    @property
    def query_range(self) -> float:
        """max_distance of the signed-distance query: the largest distance influence [m]."""
        return self._query_range

    # ---- callbacks -------------------------------------------------------------------------
    def _calc_status(self, context, output):
        status = np.append(self._cache.Eval(context).status,
                           context.get_discrete_state(self._bad_index).get_value())
        output.SetFromVector(status)

    def _count_bad(self, context, discrete_state):
        count = context.get_discrete_state(self._bad_index).get_value()[0]
        if self._cache.Eval(context).status[STATUS["ok"]] == 0.0:
            count += 1.0
        discrete_state.get_mutable_vector(self._bad_index).SetFromVector([count])

    def _evaluate(self, context, value):
        q, v = self._q.Eval(context), self._v.Eval(context)
        status = np.zeros(STATUS_SIZE - 1)
        tau = np.zeros(6)
        ok = bool(np.isfinite(q).all() and np.isfinite(v).all())
        if ok:
            try:
                tau = self._torques(q, v, status)
            except RuntimeError:  # a failed distance query
                ok = False
            # Also catches a non-finite separating direction or witness point of a pair.
            ok = ok and bool(np.isfinite(tau).all() and np.isfinite(status).all())
        if not ok:
            tau, status = np.zeros(6), np.zeros(STATUS_SIZE - 1)
        status[STATUS["ok"]] = float(ok)
        value.set_value(_Evaluation(tau if self._enabled else np.zeros(6), status))

    # ---- the forces --------------------------------------------------------------------
    def _jacobian(self, frame_G, p_GC) -> np.ndarray:
        """3 x 6 translational Jacobian of the point C fixed in frame G, in B."""
        return self._plant.CalcJacobianTranslationalVelocity(
            self._scene.plant_context, JacobianWrtVariable.kV, frame_G, p_GC, self._frame_B,
            self._frame_B,
        )

    def _add(self, status, name, magnitude, tau_part, tau):
        """Accumulate one contribution of force ``name`` (if enabled) into tau and status."""
        if magnitude == 0.0 or not self._on[name]:
            return tau
        status[STATUS[f"{name}_magnitude"]] += magnitude
        status[STATUS[f"{name}_active"]] += 1.0
        return tau + tau_part

    def _torques(self, q, v, status) -> np.ndarray:
        scene = self._scene
        scene.set_state(q, v)
        tau = np.zeros(6)
        minimum = dict.fromkeys(_DISTANCE_FORCES, self._query_range)
        per_force, total = {}, {}  # per distance force: sum of J^T F, sum of |F|
        pairs = scene.query_object().ComputeSignedDistancePairwiseClosestPoints(
            self._query_range)
        for pair in pairs:
            (kind_a, frame_a), (kind_b, frame_b) = (self._geometries[pair.id_A],
                                                    self._geometries[pair.id_B])
            swap = kind_a != "arm"  # put the arm first: the force pushes A along n_BA
            if swap:
                kind_a, kind_b, frame_a, frame_b = kind_b, kind_a, frame_b, frame_a
            name = "self_collision" if kind_b == "arm" else kind_b
            d = pair.distance
            minimum[name] = min(minimum[name], d)
            p = self._potential[name]
            if d >= p.influence or not self._on[name]:
                continue
            n, p_Ca, p_Cb = witness_arm_first(pair, swap)
            J = self._jacobian(frame_a, p_Ca)
            if name == "self_collision":
                J = J - self._jacobian(frame_b, p_Cb)
            f = repulsive_magnitude(d, float(n @ (J @ v)), p)
            if f > 0.0:
                per_force[name] = per_force.get(name, 0.0) + J.T @ (f * n)
                total[name] = total.get(name, 0.0) + f
                status[STATUS[f"{name}_active"]] += 1.0
        for name in _DISTANCE_FORCES:
            status[STATUS[f"min_{_MIN_NAME[name]}"]] = minimum[name]
            if name in total:
                # Several pairs of one category share its bound: scale (continuously) so that
                # the sum of their magnitudes stays <= max_force.
                scale = min(1.0, self._potential[name].max_force / total[name])
                status[STATUS[f"{name}_magnitude"]] = scale * total[name]
                tau = tau + scale * per_force[name]

        g = self._geometry
        status[STATUS["elbow_margin_deg"]] = np.degrees(singularity.elbow_margin(q[2], g))
        status[STATUS["shoulder_r_m"]] = singularity.shoulder_distance(q, g)
        status[STATUS["manipulability_m3"]] = singularity.manipulability(q, g)
        tau3 = singularity.elbow_barrier_torque(q[2], v[2], self._potential["elbow"], g,
                                                self._side)
        tau = self._add(status, "elbow", abs(tau3), np.array([0, 0, tau3, 0, 0, 0.0]), tau)
        tau_s, f_s = singularity.shoulder_barrier_torque(q, v, self._potential["shoulder"], g,
                                                         self._side)
        tau = self._add(status, "shoulder", f_s, np.concatenate([tau_s, np.zeros(3)]), tau)
        if self._on["manipulability"]:
            # Where its direction is undefined (on the singularity) the task-space force has
            # no authority anyway (METHOD_NOTES 12): it contributes nothing, the elbow and
            # shoulder barriers act.
            tau_m, f_m, _ = singularity.manipulability_task_torque(
                q, v, self._potential["manipulability"], g)
            tau = self._add(status, "manipulability", f_m, np.concatenate([tau_m, np.zeros(3)]),
                            tau)
        tau_l = singularity.joint_limit_torque(q, v, self._lower, self._upper,
                                               self._potential["joint_limits"])
        if self._on["joint_limits"]:
            status[STATUS["joint_limits_magnitude"]] = float(np.abs(tau_l).sum())
            status[STATUS["joint_limits_active"]] = float(np.count_nonzero(tau_l))
            tau = tau + tau_l
        return tau


_MIN_NAME = {"obstacles": "obstacle_distance_m", "self_collision": "self_distance_m",
             "table": "table_clearance_m"}
