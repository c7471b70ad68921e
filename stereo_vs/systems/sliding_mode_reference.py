"""LeafSystem shell around the sliding-mode nominal reference (paper eqs. 19-25).

The math is in :mod:`stereo_vs.control.sliding_mode`; this file only wires ports and state.
"""

from __future__ import annotations

import functools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from stereo_vs.control import sliding_mode as sm
from stereo_vs.control.modes import Mode, mode_from_value

# Layout of the single discrete state vector.
_SIGMA = slice(0, 3)  # int_t0^t S_s_delta [px]
_XI = slice(3, 6)  # int_t0^t tanh(mu S_s_delta) [s]
_T0 = 6  # restart time t0 [s]
_S_S_T0 = slice(7, 10)  # S_s(t0) [px/s]
_PREVIOUS_MODE = 10  # mode seen at the last update (-1: never updated)
_STATE_SIZE = 11

#: Reported condition number when J_s hat is singular or not finite (keeps outputs finite).
COND_REPORT_CAP = 1e16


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
    ``qr_ddot`` [rad/s^2] (METHOD_NOTES 8), ``S_q`` [rad/s] (eq. 25), ``S_s_delta`` [px/s]
    (eq. 21), ``X_s_error`` = Delta X_s [px], ``reference_status`` = [cond(J_s hat), ok].

    State (one discrete vector, updated every ``period_s`` by explicit Euler):
    ``sigma += h S_s_delta``, ``xi += h tanh(mu S_s_delta)`` (eq. 20), plus t0, S_s(t0) and the
    previous mode. The integrators run only while the mode is TRACKING and the reference is
    ok; otherwise they are frozen.

    Restart (METHOD_NOTES 13): at initialisation, and whenever the mode input becomes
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
    """

    def __init__(self, Kp, K1, K2, kappa, mu, period_s=1e-3, cond_limit=sm.DEFAULT_COND_LIMIT,
                 smooth_restart=False):
        super().__init__()
        # Diagonal gains as vectors: the same K x, element-wise (sm.diagonal_as_vector).
        self._Kp, self._K1, self._K2 = (sm.diagonal_as_vector(k) for k in (Kp, K1, K2))
        self._kappa, self._mu = np.asarray(kappa, float), np.asarray(mu, float)
        self._period_s = float(period_s)
        self._cond_limit = float(cond_limit)
        self._smooth_restart = bool(smooth_restart)

        self._inputs = {
            name: self.DeclareVectorInputPort(name, size)
            for name, size in (
                ("X_s", 3),
                ("Xdot_s", 3),
                ("X_s_desired", 3),
                ("Xdot_s_desired", 3),
                ("Xddot_s_desired", 3),
                ("J_s", 9),
                ("Jdot_s", 9),
                ("qdot", 3),
                ("mode", 1),
            )
        }
        initial = np.zeros(_STATE_SIZE)
        initial[_PREVIOUS_MODE] = -1.0
        self._state_index = self.DeclareDiscreteState(BasicVector(initial))
        self.DeclarePeriodicDiscreteUpdateEvent(self._period_s, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)

        # Everything is computed once per context in one cache entry; ports copy slices.
        self._cache = self.DeclareCacheEntry(
            "sliding-mode reference",
            ValueProducer(allocate=lambda: AbstractValue.Make(dict()), calc=self._calc_all),
            {self.all_input_ports_ticket(), self.xd_ticket(), self.time_ticket()},
        )
        for name, size in (
            ("qr_dot", 3),
            ("qr_ddot", 3),
            ("S_q", 3),
            ("S_s_delta", 3),
            ("X_s_error", 3),
            ("reference_status", 2),
        ):
            self.DeclareVectorOutputPort(
                name,
                size,
                functools.partial(self._calc_output, name),
                {self._cache.ticket()},
            )

    @property
    def period_s(self) -> float:
        """The update period [s]."""
        return self._period_s

    # ---- helpers -------------------------------------------------------------------------
    def _effective_state(self, context, mode, S_s):
        """The state the outputs use: restarted when the mode has just become TRACKING."""
        x = context.get_discrete_state(self._state_index).get_value().copy()
        if mode == Mode.TRACKING and x[_PREVIOUS_MODE] != float(Mode.TRACKING):
            x = self._restarted(x, context.get_time(), S_s, mode)
        return x

    @staticmethod
    def _restarted(x, now, S_s, mode):
        x = x.copy()
        x[_SIGMA] = 0.0
        x[_XI] = 0.0
        x[_T0] = now
        x[_S_S_T0] = S_s if np.all(np.isfinite(S_s)) else 0.0
        x[_PREVIOUS_MODE] = float(mode)
        return x

    def _calc_output(self, key, context, output):
        output.SetFromVector(self._cache.Eval(context)[key])

    def _calc_all(self, context, value):
        u = {name: port.Eval(context) for name, port in self._inputs.items()}
        finite_inputs = bool(np.isfinite(np.concatenate(tuple(u.values()))).all())
        mode = mode_from_value(u["mode"])
        dX_s = sm.visual_error(u["X_s"], u["X_s_desired"])
        dXdot_s = sm.visual_error(u["Xdot_s"], u["Xdot_s_desired"])
        S_s = sm.sliding_surface(dXdot_s, dX_s, self._Kp)  # eq. (21)
        x = self._effective_state(context, mode, S_s)
        now = context.get_time()
        if self._smooth_restart:  # bumpless restart (METHOD_NOTES 13)
            S_sd = sm.smooth_decaying_surface(x[_S_S_T0], self._kappa, now, x[_T0])
            S_sd_rate = sm.smooth_decaying_surface_rate(x[_S_S_T0], self._kappa, now, x[_T0])
        else:
            S_sd = sm.decaying_surface(x[_S_S_T0], self._kappa, now, x[_T0])  # eq. (21)
            S_sd_rate = None  # -kappa S_sd
        S_sdelta = sm.surface_error(S_s, S_sd)
        J_s = u["J_s"].reshape(3, 3)
        cond = sm.jacobian_condition_number(J_s)
        ok = finite_inputs and cond <= self._cond_limit
        qr_dot = np.zeros(3)
        qr_ddot = np.zeros(3)
        if ok:
            Xdot_sr = sm.nominal_visual_velocity(
                u["Xdot_s_desired"], dX_s, S_sd, x[_SIGMA], x[_XI], self._Kp, self._K1, self._K2
            )  # eq. (20)
            Xddot_sr = sm.nominal_visual_acceleration(
                u["Xddot_s_desired"], dXdot_s, S_sd, S_sdelta,
                self._Kp, self._K1, self._K2, self._kappa, self._mu, S_sd_rate=S_sd_rate,
            )  # METHOD_NOTES 8
            try:
                qr_dot = sm.nominal_joint_velocity(J_s, Xdot_sr, cond_limit=None)  # eq. (24)
                qr_ddot = sm.nominal_joint_acceleration(
                    J_s, u["Jdot_s"], Xddot_sr, qr_dot, cond_limit=None
                )
            except sm.IllConditionedJacobianError:
                ok = False
                qr_dot = np.zeros(3)
                qr_ddot = np.zeros(3)
        if finite_inputs:
            S_q = sm.joint_error_surface(u["qdot"], qr_dot)  # eq. (25)
        else:  # keep every output finite: zero what cannot be computed
            qdot = u["qdot"] if np.isfinite(u["qdot"]).all() else np.zeros(3)
            S_q = sm.joint_error_surface(qdot, qr_dot)
            S_sdelta = S_sdelta if np.isfinite(S_sdelta).all() else np.zeros(3)
            dX_s = dX_s if np.isfinite(dX_s).all() else np.zeros(3)
        value.set_value(
            {
                "qr_dot": qr_dot,
                "qr_ddot": qr_ddot,
                "S_q": S_q,
                "S_s_delta": S_sdelta,
                "X_s_error": dX_s,
                "reference_status": np.array([min(cond, COND_REPORT_CAP), float(ok)]),
                "mode": mode,
                "S_s": S_s,
                "state": x,
            }
        )

    # ---- events --------------------------------------------------------------------------
    def _initialize(self, context, discrete_state):
        result = self._cache.Eval(context)
        x = self._restarted(result["state"], context.get_time(), result["S_s"], result["mode"])
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x)

    def _update(self, context, discrete_state):
        result = self._cache.Eval(context)
        x = result["state"].copy()  # already restarted if the mode just became TRACKING
        mode = result["mode"]
        if mode == Mode.TRACKING and result["reference_status"][1] > 0.5:
            sigma_dot, xi_dot = sm.integrator_rates(result["S_s_delta"], self._mu)
            x[_SIGMA] += self._period_s * sigma_dot  # explicit Euler on eq. (20)
            x[_XI] += self._period_s * xi_dot
        x[_PREVIOUS_MODE] = float(mode)
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x)
