"""The TX90 drives: torque saturation and Coulomb friction, between controller and plant."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from stereo_vs.robot.friction import (
    SIMULATION_V_SMOOTH,
    CoulombFriction,
    saturate_torque_command,
)
from stereo_vs.robot.tx90 import COULOMB_NEGATIVE, COULOMB_POSITIVE, TORQUE_LIMIT


class Tx90Actuator(LeafSystem):
    """Joint-side drive model of the TX90 (stateless, direct feedthrough).

    .. pydrake_system::

        name: Tx90Actuator
        input_ports:
        - tx90.torque_commanded
        - velocity
        output_ports:
        - actuation
        - tx90.torque_measured

    - ``tx90.torque_commanded`` (6) [N m]: the controller's joint torques.
    - ``velocity`` (6) [rad/s]: the plant's joint velocities (for friction).
    - ``tx90.torque_measured`` (6) [N m]: ``clip(commanded, +-torque_limit)``, what the drive
      applies; a non-finite command entry is applied (and reported) as 0 for that joint.
    - ``actuation`` (6) [N m]: ``torque_measured - coulomb(velocity)``, to the plant's
      actuation input. Viscous friction is the URDF joint damping, not here.

    ``actuation`` depends on the plant's *state* (velocity), never on the plant's outputs
    that depend on actuation, so plant -> this -> plant is not an algebraic loop;
    ``tx90.torque_measured`` depends on the command only.

    Args:
        torque_limit: (6,) symmetric limits [N m] (default: TX90 derived limits).
        coulomb: apply the identified asymmetric Coulomb friction.
        v_smooth: regularisation velocity of the Coulomb model [rad/s]. The default (0.04)
            keeps a 1 ms discrete TX90 plant free of friction chatter (the wrist joints are
            the binding ones: J5 needs >= 0.030 at 1 ms); for another step use
            ``friction.coulomb_v_smooth_for_time_step``.
    """

    def __init__(self, torque_limit=TORQUE_LIMIT, coulomb: bool = True,
                 v_smooth: float = SIMULATION_V_SMOOTH):
        super().__init__()
        self._torque_limit = np.array(torque_limit, dtype=float)
        if self._torque_limit.shape != (6,) or np.any(~(self._torque_limit > 0.0)):
            raise ValueError(f"torque_limit must be 6 positive values, got {torque_limit}")
        if not v_smooth > 0.0:
            raise ValueError(f"v_smooth must be > 0, got {v_smooth}")
        self._coulomb = bool(coulomb)
        self._v_smooth = float(v_smooth)
        self._friction = CoulombFriction(COULOMB_POSITIVE, COULOMB_NEGATIVE, self._v_smooth)
        # Its coefficients, and -limit, for the inlined 1 kHz path (_calc_actuation).
        self._fc_negative, self._half_difference = self._friction.coefficients()
        self._negative_limit = -self._torque_limit
        self._torque_commanded = self.DeclareVectorInputPort("tx90.torque_commanded", 6)
        self._velocity = self.DeclareVectorInputPort("velocity", 6)
        command_only = {self._torque_commanded.ticket()}
        self.DeclareVectorOutputPort(
            "actuation", 6, self._calc_actuation,
            prerequisites_of_calc={self._torque_commanded.ticket(), self._velocity.ticket()},
        )
        self.DeclareVectorOutputPort(
            "tx90.torque_measured", 6, self._calc_torque_measured,
            prerequisites_of_calc=command_only,
        )

    def _calc_torque_measured(self, context, output: BasicVector) -> None:
        output.SetFromVector(
            saturate_torque_command(self._torque_commanded.Eval(context), self._torque_limit))

    def _calc_actuation(self, context, output: BasicVector) -> None:
        # The 1 kHz path (the plant pulls it every step): saturate_torque_command and the
        # friction model inlined, the same operations in the same order (bit-identical), with
        # one float sum screening each finiteness test (finite sum: every entry finite).
        tau = self._torque_commanded.Eval(context)
        if not math.isfinite(tau.sum()):
            tau = np.where(np.isfinite(tau), tau, 0.0)
        tau = np.minimum(np.maximum(tau, self._negative_limit), self._torque_limit)
        if self._coulomb:
            v = self._velocity.Eval(context)
            if not math.isfinite(v.sum()) and not np.isfinite(v).all():
                raise RuntimeError(f"Tx90Actuator: non-finite joint velocity {v}")
            s = np.tanh(v / self._v_smooth)
            tau = tau - s * (self._fc_negative + self._half_difference * (1.0 + s))
        output.SetFromVector(tau)
