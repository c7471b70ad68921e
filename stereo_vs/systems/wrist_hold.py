"""PID hold of the wrist joints at fixed angles (paper Sec. III-F, METHOD_NOTES 11)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from stereo_vs.control.adaptive import wrist_pid_torque
from stereo_vs.control.sliding_mode import diagonal_as_vector


class WristHold(LeafSystem):
    """Holds joints ``joint_indices`` (default 4-6, i.e. 3, 4, 5) at ``q_hold`` with a PID.

    .. pydrake_system::

        name: WristHold
        input_ports:
        - q
        - qdot
        output_ports:
        - tau_wrist

    Inputs: ``q`` (6) [rad], ``qdot`` (6) [rad/s] of the whole arm. Output: ``tau_wrist`` (3)
    [N m], direct feedthrough from the inputs and the integral state (the zero-order hold is in
    :class:`~stereo_vs.systems.torque_output.TorqueOutput`).

    State: the integral of the angle error [rad s], updated every ``period_s`` by explicit
    Euler and clamped to ``+-integral_limit`` (anti-windup), and the last finite torque.
    Non-finite q or qdot: the output repeats the last finite torque; the integral is frozen.

    Args:
        q_hold: the held angles (3,) [rad].
        Kp [N m/rad], Ki [N m/(rad s)], Kd [N m s/rad]: scalar, (3,) or 3x3.
        period_s: update period [s].
        joint_indices: which 3 of the 6 joints are held.
        integral_limit: anti-windup clamp on the integral [rad s], scalar or (3,).
    """

    def __init__(self, q_hold, Kp, Ki, Kd, period_s=1e-3, joint_indices=(3, 4, 5),
                 integral_limit=0.5):
        super().__init__()
        self._q_hold = np.asarray(q_hold, dtype=float).reshape(3)
        self._Kp, self._Ki, self._Kd = (diagonal_as_vector(k) for k in (Kp, Ki, Kd))
        self._period_s = float(period_s)
        self._joints = np.asarray(joint_indices, dtype=int).reshape(3)
        self._integral_limit = np.broadcast_to(np.asarray(integral_limit, float), (3,)).copy()
        if np.any(~(self._integral_limit >= 0.0)):
            raise ValueError("integral_limit must be non-negative")
        self._q = self.DeclareVectorInputPort("q", 6)
        self._qdot = self.DeclareVectorInputPort("qdot", 6)
        self._integral_index = self.DeclareDiscreteState(3)
        self._tau_index = self.DeclareDiscreteState(3)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period_s, 0.0, self._update)
        self._cache = self.DeclareCacheEntry(
            "wrist PID",
            ValueProducer(allocate=lambda: AbstractValue.Make(dict()), calc=self._calc),
            {self.all_input_ports_ticket(), self.xd_ticket()},
        )
        self.DeclareVectorOutputPort(
            "tau_wrist", 3,
            self._calc_tau_wrist,
            {self._cache.ticket()},
        )

    @property
    def period_s(self) -> float:
        """The update period [s]."""
        return self._period_s

    def _calc_tau_wrist(self, context, output):
        output.SetFromVector(self._cache.Eval(context)["tau"])

    def _calc(self, context, value):
        q = self._q.Eval(context)[self._joints]
        qdot = self._qdot.Eval(context)[self._joints]
        integral = context.get_discrete_state(self._integral_index).get_value()
        ok = bool(np.isfinite(q).all() and np.isfinite(qdot).all())
        if ok:
            error = self._q_hold - q
            tau = wrist_pid_torque(error, qdot, integral, self._Kp, self._Ki, self._Kd)
        else:
            error = np.zeros(3)
            tau = context.get_discrete_state(self._tau_index).get_value().copy()
        value.set_value({"tau": tau, "error": error, "ok": ok})

    def _update(self, context, discrete_state):
        result = self._cache.Eval(context)
        if not result["ok"]:
            return
        integral = context.get_discrete_state(self._integral_index).get_value()
        integral = np.clip(
            integral + self._period_s * result["error"],
            -self._integral_limit, self._integral_limit,
        )  # explicit Euler + anti-windup clamp
        discrete_state.get_mutable_vector(self._integral_index).SetFromVector(integral)
        discrete_state.get_mutable_vector(self._tau_index).SetFromVector(result["tau"])
