"""The last stage before the robot: sum, saturate and hold the joint torque command."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from stereo_vs.control.adaptive import saturate

# Layout of the status state / output.
_SATURATED = slice(0, 6)  # per-joint count of ticks with |tau| above the limit
_TICKS = 6  # number of updates
_NONFINITE = 7  # number of updates with a non-finite torque entry
STATUS_SIZE = 8


class TorqueOutput(LeafSystem):
    """tau = [tau_servo, tau_wrist] + tau_constraint, saturated, held between ticks (ZOH).

    .. pydrake_system::

        name: TorqueOutput
        input_ports:
        - tau_servo
        - tau_wrist
        - tau_constraint
        output_ports:
        - tx90.torque_commanded
        - torque_status

    Inputs: ``tau_servo`` (3, joints 1-3), ``tau_wrist`` (3, joints 4-6), ``tau_constraint``
    (6; left unconnected it counts as zero) [N m].

    Outputs (state outputs, a zero-order hold of ``period_s``): ``tx90.torque_commanded`` (6)
    [N m]; ``torque_status`` (8) = [saturated tick count per joint (6), total ticks,
    non-finite tick count].

    Priority of the constraints (Section IV): ``[tau_servo, tau_wrist]`` is clipped to
    ``+-torque_limit`` *before* ``tau_constraint`` is added, and the sum is clipped again. A
    servo demand beyond the limit (it grows without bound when the target is out of reach or
    behind an obstacle: the joint reference of eq. (24) scales with the visual error over
    the Jacobian's vanishing singular value, and the integral of eq. (20) winds up) can then
    no longer cancel a constraint torque: a constraint of more than twice the limit on a joint
    always wins there. With ``tau_constraint`` zero or unconnected the command is the clipped
    sum as before. A joint's tick counts as saturated when either clip acted.

    Non-finite entries of the sum are replaced by the previous (finite) command of that
    joint, and the tick is counted.

    Args:
        torque_limit: (6,) positive limits [N m].
        period_s: update period [s].
    """

    def __init__(self, torque_limit, period_s=1e-3):
        super().__init__()
        self._limit = np.asarray(torque_limit, dtype=float).reshape(6)
        if np.any(~(self._limit > 0.0)):
            raise ValueError(f"torque_limit must be positive, got {self._limit}")
        self._period_s = float(period_s)
        self._tau_servo = self.DeclareVectorInputPort("tau_servo", 3)
        self._tau_wrist = self.DeclareVectorInputPort("tau_wrist", 3)
        self._tau_constraint = self.DeclareVectorInputPort("tau_constraint", 6)
        self._tau_index = self.DeclareDiscreteState(6)
        self._status_index = self.DeclareDiscreteState(BasicVector(np.zeros(STATUS_SIZE)))
        self.DeclarePeriodicDiscreteUpdateEvent(self._period_s, 0.0, self._update)
        self.DeclareStateOutputPort("tx90.torque_commanded", self._tau_index)
        self.DeclareStateOutputPort("torque_status", self._status_index)

    @property
    def period_s(self) -> float:
        """The update period [s]."""
        return self._period_s

    def _update(self, context, discrete_state):
        tau = np.concatenate([self._tau_servo.Eval(context), self._tau_wrist.Eval(context)])
        # The servo is clipped first, so it cannot cancel a constraint torque (docstring).
        tau, servo_saturated = saturate(tau, self._limit)
        if self._tau_constraint.HasValue(context):
            tau = tau + self._tau_constraint.Eval(context)
        previous = context.get_discrete_state(self._tau_index).get_value()
        status = context.get_discrete_state(self._status_index).get_value().copy()
        bad = ~np.isfinite(tau)
        if bad.any():
            tau = np.where(bad, previous, tau)
            status[_NONFINITE] += 1.0
        tau, saturated = saturate(tau, self._limit)
        status[_SATURATED] += saturated | (servo_saturated & ~bad)
        status[_TICKS] += 1.0
        discrete_state.get_mutable_vector(self._tau_index).SetFromVector(tau)
        discrete_state.get_mutable_vector(self._status_index).SetFromVector(status)
