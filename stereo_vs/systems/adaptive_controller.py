"""LeafSystem shell around the adaptive regressor control law (paper eqs. 26-27).

The math is in :mod:`stereo_vs.control.adaptive`; this file only wires ports and state.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from stereo_vs.control import adaptive
from stereo_vs.control.modes import Mode, mode_from_value
from stereo_vs.control.sliding_mode import diagonal_as_vector

Regressor = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


class AdaptiveRegressorController(LeafSystem):
    """Servo torque of the 3 servoed joints and the on-line parameter estimate Theta hat.

    .. pydrake_system::

        name: AdaptiveRegressorController
        input_ports:
        - q
        - qdot
        - qr_dot
        - qr_ddot
        - S_q
        - mode
        output_ports:
        - tau_servo
        - Theta_hat
        - controller_status

    Inputs: ``q`` [rad], ``qdot`` [rad/s], ``qr_dot`` [rad/s], ``qr_ddot`` [rad/s^2], ``S_q``
    [rad/s] (3 each, servoed joints), ``mode`` (1, :class:`~stereo_vs.control.modes.Mode`).

    Outputs: ``tau_servo`` (3) [N m], ``Theta_hat`` (m), ``controller_status`` =
    [nonfinite_count, last_ok].

    Timing: ``tau_servo`` is a direct-feedthrough output computed from the inputs and the
    current Theta hat, so the only zero-order hold in the torque chain is the state of
    :class:`~stereo_vs.systems.torque_output.TorqueOutput` (no double delay). The regressor is
    evaluated once per context in a cache entry shared by the output and the periodic update,
    i.e. once per tick.

    Per mode:
      - TRACKING: Y_r = regressor(q, qdot, qr_dot, qr_ddot); tau = -Kd S_q + Y_r Theta hat
        (eq. 26); the update does Theta hat += h (-Gamma Y_r^T S_q) (eq. 27, explicit Euler),
        unless ``adapt=False`` (the no-adaptation variant).
      - any HOLD_*: Y_g = regressor(q, 0, 0, 0); tau = Y_g Theta hat - D qdot
        + K (q_hold - q) (METHOD_NOTES 13: gravity compensation + damping, plus an optional
        stiffness about the posture q_hold at which the hold began); adaptation frozen.
      - for ``resume_blend_s`` after each switch to TRACKING (bumpless resume):
        tau = (1 - w) tau_hold + w tau_track and Theta hat' scaled by w, with
        w = smoothstep(time since the switch / resume_blend_s)
        (:func:`~stereo_vs.control.adaptive.resume_blend_weight`).

    Bad input: if Y_r or tau is not finite, ``tau_servo`` repeats the last finite torque, Theta
    hat is kept, and ``controller_status`` counts the tick (last_ok = 0).

    Args:
        regressor: ``(q, qdot, qr_dot, qr_ddot) -> Y_r (3, m)`` (eq. 17).
        theta_initial: initial Theta hat (m,).
        Kd: gain of eq. (26) [N m s/rad]: scalar, (3,) or 3x3.
        Gamma: adaptation gain of eq. (27): scalar, (m,) or m x m.
        hold_damping: D of the hold torque [N m s/rad]: scalar, (3,) or 3x3.
        period_s: update period [s].
        adapt: False disables eq. (27).
        resume_blend_s: blend time after a resume [s]; 0 switches at once.
        hold_stiffness: K of the hold torque [N m/rad]: scalar, (3,) or 3x3; 0 (default):
            gravity compensation and damping only.
    """

    def __init__(
        self,
        regressor: Regressor,
        theta_initial,
        Kd,
        Gamma,
        hold_damping,
        period_s=1e-3,
        adapt=True,
        resume_blend_s=0.0,
        hold_stiffness=0.0,
    ):
        super().__init__()
        self._regressor = regressor
        theta_initial = np.asarray(theta_initial, dtype=float).reshape(-1)
        self._m = theta_initial.size
        # Diagonal gains as vectors: the same K x, element-wise (an m x m Gamma would be an
        # m x m product every tick).
        self._Kd, self._Gamma = diagonal_as_vector(Kd), diagonal_as_vector(Gamma)
        self._hold_damping = diagonal_as_vector(hold_damping)
        self._period_s = float(period_s)
        self._adapt = bool(adapt)
        self._resume_blend_s = float(resume_blend_s)
        self._hold_stiffness = diagonal_as_vector(hold_stiffness)

        self._inputs = {
            name: self.DeclareVectorInputPort(name, size)
            for name, size in (
                ("q", 3), ("qdot", 3), ("qr_dot", 3), ("qr_ddot", 3), ("S_q", 3), ("mode", 1)
            )
        }
        self._theta_index = self.DeclareDiscreteState(BasicVector(theta_initial))
        self._tau_index = self.DeclareDiscreteState(3)  # last finite torque [N m]
        self._status_index = self.DeclareDiscreteState(BasicVector([0.0, 1.0]))
        # [time of the last switch to TRACKING (s), mode at the last update (-1: none),
        #  q_hold (3): the servoed joints when the last hold began (rad)]
        self._resume_index = self.DeclareDiscreteState(BasicVector([0.0, -1.0, 0.0, 0.0, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(self._period_s, 0.0, self._update)

        self._cache = self.DeclareCacheEntry(
            "adaptive control law",
            ValueProducer(allocate=lambda: AbstractValue.Make(dict()), calc=self._calc_law),
            {self.all_input_ports_ticket(), self.xd_ticket(), self.time_ticket()},
        )
        self.DeclareVectorOutputPort(
            "tau_servo",
            3,
            self._calc_tau_servo,
            {self._cache.ticket()},
        )
        self.DeclareStateOutputPort("Theta_hat", self._theta_index)
        self.DeclareStateOutputPort("controller_status", self._status_index)

    @property
    def period_s(self) -> float:
        """The update period [s]."""
        return self._period_s

    def _calc_tau_servo(self, context, output):
        output.SetFromVector(self._cache.Eval(context)["tau"])

    def _calc_law(self, context, value):
        u = {name: port.Eval(context) for name, port in self._inputs.items()}
        theta_hat = context.get_discrete_state(self._theta_index).get_value()
        mode = mode_from_value(u["mode"])
        theta_dot = np.zeros(self._m)
        with np.errstate(all="ignore"):  # non-finite results are detected below
            if mode == Mode.TRACKING:
                Y_r = np.asarray(
                    self._regressor(u["q"], u["qdot"], u["qr_dot"], u["qr_ddot"]), dtype=float
                )
                tau = adaptive.control_torque(Y_r, theta_hat, u["S_q"], self._Kd)  # eq. (26)
                if self._adapt:
                    theta_dot = adaptive.adaptation_rate(Y_r, u["S_q"], self._Gamma)  # eq. (27)
                weight = adaptive.resume_blend_weight(
                    context.get_time() - self._resume_time(context), self._resume_blend_s)
                if weight < 1.0:  # bumpless resume: blend from the hold torque
                    zero = np.zeros(3)
                    Y_g = np.asarray(self._regressor(u["q"], zero, zero, zero), dtype=float)
                    tau_hold = adaptive.hold_torque(
                        Y_g, theta_hat, u["qdot"], self._hold_damping,
                        self._q_hold(context, mode) - u["q"], self._hold_stiffness)
                    tau = adaptive.blended_torque(tau_hold, tau, weight)
                    theta_dot = weight * theta_dot
                    Y_r = np.vstack([Y_r, Y_g])  # both checked for finiteness below
            else:
                zero = np.zeros(3)
                Y_r = np.asarray(self._regressor(u["q"], zero, zero, zero), dtype=float)
                tau = adaptive.hold_torque(
                    Y_r, theta_hat, u["qdot"], self._hold_damping,
                    self._q_hold(context, mode) - u["q"], self._hold_stiffness)
        ok = bool(
            np.isfinite(Y_r).all() and np.isfinite(tau).all() and np.isfinite(theta_dot).all()
        )
        if not ok:
            tau = context.get_discrete_state(self._tau_index).get_value().copy()
            theta_dot = np.zeros(self._m)
        value.set_value({"tau": tau, "theta_dot": theta_dot, "ok": ok})

    def _resume_time(self, context) -> float:
        """When the mode last became TRACKING; now if it becomes TRACKING on this tick."""
        resume_time, previous = context.get_discrete_state(self._resume_index).get_value()[:2]
        mode = mode_from_value(self._inputs["mode"].Eval(context))
        if mode == Mode.TRACKING and previous != float(Mode.TRACKING):
            return context.get_time()
        return resume_time

    def _q_hold(self, context, mode) -> np.ndarray:
        """The posture the current hold began in; q itself on the tick a hold begins."""
        memory = context.get_discrete_state(self._resume_index).get_value()
        previous = memory[1]
        if mode != Mode.TRACKING and (previous == float(Mode.TRACKING) or previous < 0.0):
            return self._inputs["q"].Eval(context).copy()
        return memory[2:5].copy()

    def _update(self, context, discrete_state):
        result = self._cache.Eval(context)
        mode = mode_from_value(self._inputs["mode"].Eval(context))
        discrete_state.get_mutable_vector(self._resume_index).SetFromVector(
            [self._resume_time(context), float(mode), *self._q_hold(context, mode)])
        theta_hat = context.get_discrete_state(self._theta_index).get_value()
        count, _ = context.get_discrete_state(self._status_index).get_value()
        if result["ok"]:
            discrete_state.get_mutable_vector(self._theta_index).SetFromVector(
                theta_hat + self._period_s * result["theta_dot"]  # explicit Euler on eq. (27)
            )
            discrete_state.get_mutable_vector(self._tau_index).SetFromVector(result["tau"])
        else:
            count += 1.0
        discrete_state.get_mutable_vector(self._status_index).SetFromVector(
            [count, float(result["ok"])]
        )
