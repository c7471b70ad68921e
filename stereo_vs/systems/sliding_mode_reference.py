"""LeafSystem shell around the sliding-mode nominal reference (paper eqs. 19-25).

The math is in :mod:`stereo_vs.control.sliding_mode`, the integrators and restart in the pure
step :mod:`stereo_vs.control.reference_step`; this file only wires ports and state.
"""

from __future__ import annotations

import functools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from stereo_vs.control import reference_step as rs
from stereo_vs.control import sliding_mode as sm
from stereo_vs.control.reference_step import COND_REPORT_CAP  # noqa: F401  (re-exported)


class SlidingModeReference(LeafSystem):
    """Nominal joint reference q_r' hat, q_r'' hat and surfaces from the visual errors.

    .. pydrake_system::

        name: SlidingModeReference
        input_ports:
        - X_s
        - Xdot_s
        - X_s_desired
        - Xdot_s_desired
        - Xddot_s_desired
        - J_s
        - Jdot_s
        - qdot
        - mode
        output_ports:
        - qr_dot
        - qr_ddot
        - S_q
        - S_s_delta
        - X_s_error
        - reference_status

    Inputs: ``X_s``, ``X_s_desired`` [px]; ``Xdot_s``, ``Xdot_s_desired`` [px/s];
    ``Xddot_s_desired`` [px/s^2]; ``J_s`` (9, row-major 3x3, J_s hat of eq. 13) [px/rad];
    ``Jdot_s`` (9, row-major) [px/(rad s)]; ``qdot`` (3, servoed joints) [rad/s]; ``mode`` (1,
    :class:`~stereo_vs.control.modes.Mode`).

    Outputs (direct feedthrough from the inputs and the state): ``qr_dot`` [rad/s] (eq. 24),
    ``qr_ddot`` [rad/s^2] (docs/method.md, note 8), ``S_q`` [rad/s] (eq. 25), ``S_s_delta`` [px/s]
    (eq. 21), ``X_s_error`` = Delta X_s [px], ``reference_status`` = [cond(J_s hat), ok].

    State (one discrete vector, updated every ``period_s`` by explicit Euler):
    ``sigma += h S_s_delta``, ``xi += h tanh(mu S_s_delta)`` (eq. 20), plus t0, S_s(t0) and the
    previous mode. The integrators run only while the mode is TRACKING and the reference is
    ok; otherwise they are frozen.

    Restart (docs/method.md, note 13): at initialisation, and whenever the mode input becomes
    TRACKING after any other mode, t0 = now, S_s(t0) = S_s(now), sigma = xi = 0, so
    S_s_delta(t0) = 0 exactly. The outputs apply the same restart on the tick where the mode
    switches (before the update has stored it), so the controller never sees the stale
    integrators on the first tracking tick.

    Bad input: when any visual input or ``qdot`` is not finite, or cond(J_s hat) exceeds
    ``cond_limit``, ok = 0 and the outputs are finite: qr_dot = qr_ddot = 0, S_q = qdot (0 if
    qdot is not finite), S_s_delta and X_s_error are 0 when not finite. cond is capped at
    ``COND_REPORT_CAP``.

    Args:
        Kp, K1, K2: gains of eqs. (20)-(21): scalar, diagonal (3,) or 3x3 [1/s].
        kappa: decay rate of S_s_d (eq. 21) [1/s].
        mu: slope of tanh replacing sign [s/px].
        period_s: update period [s].
        cond_limit: largest accepted condition number of J_s hat.
        smooth_restart: False: S_s_d = S_s(t0) exp(-kappa (t - t0)) (eq. 21); True: the
            bumpless S_s(t0) (1 + kappa (t - t0)) exp(-kappa (t - t0))
            (:func:`~stereo_vs.control.sliding_mode.smooth_decaying_surface`), whose zero
            rate at t0 removes the step -kappa S_s(t0) from q_r'' at every restart.
        speed_error_limit, acceleration_limit: the reference limits (inf: none, the faithful
            law): |q' - q_r'| [rad/s] and |q_r''| [rad/s^2] clipped per joint, the integrals
            held while either binds (:func:`~stereo_vs.control.reference_step.limited_reference`).
    """

    def __init__(self, Kp, K1, K2, kappa, mu, period_s=1e-3, cond_limit=sm.DEFAULT_COND_LIMIT,
                 smooth_restart=False, speed_error_limit=np.inf, acceleration_limit=np.inf):
        super().__init__()
        self._params = rs.ReferenceParams.make(Kp, K1, K2, kappa, mu, period_s, cond_limit,
                                               smooth_restart, speed_error_limit,
                                               acceleration_limit)
        self._inputs = [self.DeclareVectorInputPort(name, size) for name, size in rs.INPUTS]
        self._state_index = self.DeclareDiscreteState(BasicVector(rs.initial_state()))
        self.DeclarePeriodicDiscreteUpdateEvent(self._params.period_s, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)

        # Everything is computed once per context in one cache entry; ports copy fields.
        self._cache = self.DeclareCacheEntry(
            "sliding-mode reference",
            ValueProducer(allocate=lambda: AbstractValue.Make(()), calc=self._calc_all),
            {self.all_input_ports_ticket(), self.xd_ticket(), self.time_ticket()},
        )
        for k, (name, size) in enumerate(rs.OUTPUTS):
            self.DeclareVectorOutputPort(
                name, size, functools.partial(self._calc_output, k), {self._cache.ticket()},
            )

    @property
    def period_s(self) -> float:
        """The update period [s]."""
        return self._params.period_s

    @property
    def params(self) -> rs.ReferenceParams:
        return self._params

    def _calc_output(self, k, context, output):
        output.SetFromVector(self._cache.Eval(context)[k])

    def _calc_all(self, context, value):
        u = rs.ReferenceInputs(*(port.Eval(context) for port in self._inputs))
        x = context.get_discrete_state(self._state_index).get_value()
        value.set_value(rs.evaluate(self._params, x, u, context.get_time()))

    def _initialize(self, context, discrete_state):
        x = rs.initialized(self._cache.Eval(context), context.get_time())
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x)

    def _update(self, context, discrete_state):
        x = rs.advance(self._params, self._cache.Eval(context))
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x)
