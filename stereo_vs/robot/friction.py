"""Joint friction and drive saturation of the TX90 (pure NumPy).

The identified friction model (docs/tx90_model.md, section 2c, S2 ``compute_fregFric``) is the
torque the drive must supply to overcome friction:

    tau_f = Fv v + Fc+        for v > 0
    tau_f = Fv v - Fc-        for v < 0

The viscous part ``Fv v`` is in the URDF (``<dynamics damping>``), so it is not here. The
Coulomb part jumps at v = 0; a simulator wants it smooth, so it is regularised with
``s = tanh(v / v_smooth)``:

    tau_c(v) = s (Fc- + (Fc+ - Fc-) (1 + s) / 2)

which tends to Fc+ for v >> v_smooth, to -Fc- for v << -v_smooth, is 0 at v = 0, is C-infinity,
and is monotone in v whenever Fc+ < 3 Fc- and Fc- < 3 Fc+ (true for every TX90 joint).
Its slope at v = 0 is (Fc+ + Fc-) / (2 v_smooth).

That slope acts like a stiff damper. A discrete plant applies actuation explicitly over
its step h, so near v = 0 the step is v <- v (1 - h k / M) with k = tau_c(v) / v and M the
joint's mass-matrix diagonal: it overshoots (chatters) for h k / M > 1 and diverges for
h k / M > 2. Since tau_c(v) / v <= max(Fc+, Fc-) / v_smooth, the choice
v_smooth >= h max(Fc+, Fc-) / M (``coulomb_v_smooth_for_time_step``) never overshoots.
"""

from __future__ import annotations

import numpy as np

# The smoothing the simulated TX90 drives use (Tx90Actuator, circle analysis) [rad/s]:
# chatter-free with a 1 ms discrete plant (see coulomb_v_smooth_for_time_step).
SIMULATION_V_SMOOTH = 0.04


def coulomb_friction_torque(v, fc_positive, fc_negative, v_smooth: float = 0.02) -> np.ndarray:
    """Smooth asymmetric Coulomb friction torque [N m], same sign as the joint velocity.

    Args:
        v: joint velocities [rad/s], shape (n,) (or broadcastable with the coefficients).
        fc_positive: Fc+ >= 0, the magnitude for v > 0 [N m].
        fc_negative: Fc- >= 0, the magnitude for v < 0 [N m].
        v_smooth: regularisation velocity [rad/s] (> 0); below it the torque is ~linear.

    Returns:
        the torque friction takes from the drive (the actuator subtracts it from the motor
        torque; an inverse-dynamics model adds it to the required torque).
    """
    return CoulombFriction(fc_positive, fc_negative, v_smooth)(v)


class CoulombFriction:
    """:func:`coulomb_friction_torque` with its coefficients checked and combined once, for a
    1 kHz caller (the simulated drives): ``friction(v)`` is bit-identical to
    ``coulomb_friction_torque(v, fc_positive, fc_negative, v_smooth)``."""

    def __init__(self, fc_positive, fc_negative, v_smooth: float = 0.02):
        if not v_smooth > 0.0:
            raise ValueError(f"v_smooth must be > 0, got {v_smooth}")
        fc_positive = np.asarray(fc_positive, dtype=float)
        fc_negative = np.asarray(fc_negative, dtype=float)
        if (fc_positive < 0.0).any() or (fc_negative < 0.0).any():
            raise ValueError("Coulomb magnitudes must be >= 0 (the sign comes from v)")
        self._v_smooth = v_smooth
        self._fc_negative = fc_negative
        self._half_difference = (fc_positive - fc_negative) * 0.5

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Fc-, (Fc+ - Fc-) / 2)``: ``friction(v) = s (Fc- + (Fc+ - Fc-) / 2 (1 + s))``."""
        return self._fc_negative, self._half_difference

    def __call__(self, v) -> np.ndarray:
        s = np.tanh(np.asarray(v, dtype=float) / self._v_smooth)
        return s * (self._fc_negative + self._half_difference * (1.0 + s))


def coulomb_v_smooth_for_time_step(time_step, inertia, fc_positive, fc_negative) -> float:
    """Smallest v_smooth [rad/s] for which an explicit step of ``time_step`` [s] does not
    overshoot zero velocity on any joint: v_smooth >= h max(Fc+, Fc-) / M_ii.

    Args:
        inertia: (n,) the smallest mass-matrix diagonal of each joint [kg m^2].
    """
    if not time_step > 0.0:
        raise ValueError(f"time_step must be > 0, got {time_step}")
    inertia = np.asarray(inertia, dtype=float)
    if np.any(~(inertia > 0.0)):
        raise ValueError("inertia must be > 0")
    larger = np.maximum(np.asarray(fc_positive, dtype=float), np.asarray(fc_negative, float))
    return float(np.max(time_step * larger / inertia))


def saturate_torque_command(tau_commanded, torque_limit) -> np.ndarray:
    """The torque a TX90 drive applies for a command [N m]: clip to +-limit per joint.

    A non-finite command entry is applied as zero torque on that joint (a real drive would
    fault and brake; the simulation keeps running so the fault shows up in the logs as
    ``torque_measured == 0`` instead of NaN propagating into the plant).
    """
    tau = np.asarray(tau_commanded, dtype=float)
    limit = np.asarray(torque_limit, dtype=float)
    if not np.isfinite(tau).all():
        tau = np.where(np.isfinite(tau), tau, 0.0)
    return np.minimum(np.maximum(tau, -limit), limit)  # = np.clip, at a third of its cost
