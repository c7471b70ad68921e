"""The sliding-mode nominal reference (paper eqs. 19-25) as a pure step. No pydrake.

The formulas are :mod:`stereo_vs.control.sliding_mode`; this module holds the integrators
(eq. 20), the restart (docs/method.md) and the bad-input rules documented on
:class:`~stereo_vs.systems.sliding_mode_reference.SlidingModeReference`, its Drake shell.

``evaluate(params, x, u, now)`` gives the outputs (a direct feedthrough of the inputs and
the state x); ``advance(params, reference)`` the next state (explicit Euler);
``restart_state(...)`` the initialisation.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from stereo_vs.control import sliding_mode as sm
from stereo_vs.control.modes import Mode, mode_from_value

# Layout of the single state vector.
_SIGMA = slice(0, 3)  # int_t0^t S_s_delta [px]
_XI = slice(3, 6)  # int_t0^t tanh(mu S_s_delta) [s]
_T0 = 6  # restart time t0 [s]
_S_S_T0 = slice(7, 10)  # S_s(t0) [px/s]
_PREVIOUS_MODE = 10  # mode seen at the last update (-1: never updated)
STATE_SIZE = 11

#: Reported condition number when J_s hat is singular or not finite (keeps outputs finite).
COND_REPORT_CAP = 1e16

#: The inputs, in port order, with their sizes.
INPUTS = (("X_s", 3), ("Xdot_s", 3), ("X_s_desired", 3), ("Xdot_s_desired", 3),
          ("Xddot_s_desired", 3), ("J_s", 9), ("Jdot_s", 9), ("qdot", 3), ("mode", 1))
#: The outputs (``Reference`` fields exported as ports), with their sizes.
OUTPUTS = (("qr_dot", 3), ("qr_ddot", 3), ("S_q", 3), ("S_s_delta", 3), ("X_s_error", 3),
           ("reference_status", 2))


@dataclasses.dataclass(frozen=True, eq=False)
class ReferenceParams:
    """Gains (diagonals as vectors) and options, documented on ``SlidingModeReference``."""

    Kp: np.ndarray
    K1: np.ndarray
    K2: np.ndarray
    kappa: np.ndarray
    mu: np.ndarray
    period_s: float = 1e-3
    cond_limit: float = sm.DEFAULT_COND_LIMIT
    smooth_restart: bool = False
    # The reference limits (this project's addition, docs/tuning.md "Reference limits"):
    # |S_q| = |q' - q_r'| <= speed_error_limit [rad/s] and |q_r''| <= acceleration_limit
    # [rad/s^2] per joint (inf: none, the faithful law); while a limit binds, the integrals
    # of eq. (20) are frozen (anti-windup).
    speed_error_limit: float = np.inf
    acceleration_limit: float = np.inf

    @classmethod
    def make(cls, Kp, K1, K2, kappa, mu, period_s=1e-3, cond_limit=sm.DEFAULT_COND_LIMIT,
             smooth_restart=False, speed_error_limit=np.inf, acceleration_limit=np.inf):
        """From scalar, diagonal (3,) or 3x3 gains (``sm.diagonal_as_vector``)."""
        return cls(*(sm.diagonal_as_vector(k) for k in (Kp, K1, K2)),
                   np.asarray(kappa, float), np.asarray(mu, float), float(period_s),
                   float(cond_limit), bool(smooth_restart), float(speed_error_limit),
                   float(acceleration_limit))


class ReferenceInputs(NamedTuple):
    X_s: np.ndarray
    Xdot_s: np.ndarray
    X_s_desired: np.ndarray
    Xdot_s_desired: np.ndarray
    Xddot_s_desired: np.ndarray
    J_s: np.ndarray  # (9,) row-major
    Jdot_s: np.ndarray  # (9,) row-major
    qdot: np.ndarray
    mode: np.ndarray  # (1,)


class Reference(NamedTuple):
    qr_dot: np.ndarray
    qr_ddot: np.ndarray
    S_q: np.ndarray
    S_s_delta: np.ndarray
    X_s_error: np.ndarray
    reference_status: np.ndarray  # [cond(J_s hat) capped, ok]
    mode: Mode
    S_s: np.ndarray
    state: np.ndarray  # the state the outputs used (restarted on a switch to TRACKING)
    limited: bool = False  # a reference limit bound on this tick (the integrals then hold)


def initial_state() -> np.ndarray:
    x = np.zeros(STATE_SIZE)
    x[_PREVIOUS_MODE] = -1.0
    return x


def restarted(x, now, S_s, mode) -> np.ndarray:
    """The state restarted at ``now``: sigma = xi = 0, t0 = now, S_s(t0) = S_s."""
    x = x.copy()
    x[_SIGMA] = 0.0
    x[_XI] = 0.0
    x[_T0] = now
    x[_S_S_T0] = S_s if np.all(np.isfinite(S_s)) else 0.0
    x[_PREVIOUS_MODE] = float(mode)
    return x


def evaluate(p: ReferenceParams, x, u: ReferenceInputs, now: float) -> Reference:
    """The outputs at ``now`` from the inputs and the state ``x`` (not modified)."""
    finite_inputs = bool(np.isfinite(np.concatenate(u)).all())
    mode = mode_from_value(u.mode)
    dX_s = sm.visual_error(u.X_s, u.X_s_desired)
    dXdot_s = sm.visual_error(u.Xdot_s, u.Xdot_s_desired)
    S_s = sm.sliding_surface(dXdot_s, dX_s, p.Kp)  # eq. (21)
    if mode == Mode.TRACKING and x[_PREVIOUS_MODE] != float(Mode.TRACKING):
        x = restarted(x, now, S_s, mode)  # the outputs see the restart on the switching tick
    else:
        x = x.copy()
    if p.smooth_restart:  # bumpless restart (docs/method.md)
        S_sd = sm.smooth_decaying_surface(x[_S_S_T0], p.kappa, now, x[_T0])
        S_sd_rate = sm.smooth_decaying_surface_rate(x[_S_S_T0], p.kappa, now, x[_T0])
    else:
        S_sd = sm.decaying_surface(x[_S_S_T0], p.kappa, now, x[_T0])  # eq. (21)
        S_sd_rate = None  # -kappa S_sd
    S_sdelta = sm.surface_error(S_s, S_sd)
    J_s = u.J_s.reshape(3, 3)
    cond = sm.jacobian_condition_number(J_s)
    ok = finite_inputs and cond <= p.cond_limit
    qr_dot = np.zeros(3)
    qr_ddot = np.zeros(3)
    if ok:
        Xdot_sr = sm.nominal_visual_velocity(
            u.Xdot_s_desired, dX_s, S_sd, x[_SIGMA], x[_XI], p.Kp, p.K1, p.K2
        )  # eq. (20)
        Xddot_sr = sm.nominal_visual_acceleration(
            u.Xddot_s_desired, dXdot_s, S_sd, S_sdelta, p.Kp, p.K1, p.K2, p.kappa, p.mu,
            S_sd_rate=S_sd_rate,
        )  # docs/method.md: the time derivative of eq. (20)
        try:
            qr_dot = sm.nominal_joint_velocity(J_s, Xdot_sr, cond_limit=None)  # eq. (24)
            qr_ddot = sm.nominal_joint_acceleration(J_s, u.Jdot_s, Xddot_sr, qr_dot,
                                                    cond_limit=None)
        except sm.IllConditionedJacobianError:
            ok = False
            qr_dot = np.zeros(3)
            qr_ddot = np.zeros(3)
    limited = False
    if ok and finite_inputs and (p.speed_error_limit < np.inf or p.acceleration_limit < np.inf):
        qr_dot, qr_ddot, limited = limited_reference(u.qdot, qr_dot, qr_ddot,
                                                     p.speed_error_limit, p.acceleration_limit)
    if finite_inputs:
        S_q = sm.joint_error_surface(u.qdot, qr_dot)  # eq. (25)
    else:  # keep every output finite: zero what cannot be computed
        qdot = u.qdot if np.isfinite(u.qdot).all() else np.zeros(3)
        S_q = sm.joint_error_surface(qdot, qr_dot)
        S_sdelta = S_sdelta if np.isfinite(S_sdelta).all() else np.zeros(3)
        dX_s = dX_s if np.isfinite(dX_s).all() else np.zeros(3)
    return Reference(qr_dot, qr_ddot, S_q, S_sdelta, dX_s,
                     np.array([min(cond, COND_REPORT_CAP), float(ok)]), mode, S_s, x, limited)


def limited_reference(qdot, qr_dot, qr_ddot, speed_error_limit, acceleration_limit):
    """(q_r', q_r'', bound): q_r' moved so that |q' - q_r'| <= ``speed_error_limit`` and q_r''
    clipped to +-``acceleration_limit``, per joint; ``bound`` when either changed anything.
    Kd S_q (eq. 26) is then at most Kd times the speed limit, and M q_r'' bounded: a jump of
    the visual estimates (a rig move) cannot command more than that."""
    qdot = np.asarray(qdot, float)
    S_q = qdot - qr_dot
    S_q_limited = np.clip(S_q, -speed_error_limit, speed_error_limit)
    qr_ddot_limited = np.clip(qr_ddot, -acceleration_limit, acceleration_limit)
    bound = bool(np.any(S_q_limited != S_q) or np.any(qr_ddot_limited != qr_ddot))
    return qdot - S_q_limited, qr_ddot_limited, bound


def advance(p: ReferenceParams, r: Reference) -> np.ndarray:
    """The next state: the integrators of eq. (20) by explicit Euler while TRACKING and ok,
    frozen otherwise."""
    x = r.state.copy()  # already restarted if the mode just became TRACKING
    if r.mode == Mode.TRACKING and r.reference_status[1] > 0.5 and not r.limited:
        sigma_dot, xi_dot = sm.integrator_rates(r.S_s_delta, p.mu)
        x[_SIGMA] += p.period_s * sigma_dot  # explicit Euler on eq. (20)
        x[_XI] += p.period_s * xi_dot
    x[_PREVIOUS_MODE] = float(r.mode)
    return x


def initialized(r: Reference, now: float) -> np.ndarray:
    """The state after the initialisation event: restarted at ``now``."""
    return restarted(r.state, now, r.S_s, r.mode)
