"""The start-up identification motion (issue 11 item 4; docs/architecture.md, "Start-up").

Before the first valid R_ClB fit the visual term is off (a prior R_ClB far off, up to 180
deg, turns the image-space law into a diverging one): the servoed joints follow a small,
slow excursion about the posture they started in, with gravity compensation, so the Kabsch
window (eq. 15) gets the spread it needs. Joint j follows

    q_j(tau) = q_j(0) + d_j A_j (1 - cos(2 pi f_j tau)) / 2,

tau the time since the motion began: it starts at rest, stays within A_j of the start
posture on the side d_j = +-1, and its speed is at most pi A_j f_j. Different f_j make the
marker's path span more than a line. The torque is ``adaptive.hold_torque`` about the moving
posture, with ``stiffness`` and a ``damping`` on the velocity error. No pydrake.

Two rules make the excursion safe and sufficient wherever the arm starts (this project's
addition, docs/architecture.md "Start-up"): each joint moves away from its nearer position
limit (:func:`direction_away_from_limits`), and the amplitudes are scaled so that the marker's
path over the Kabsch window spans the fit's ``orientation_min_spread_m`` with a margin
(:func:`amplitude_for_spread`), within a clearance from the far limit.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True, eq=False)
class IdentificationParams:
    """A_j [rad], f_j [Hz], stiffness [N m/rad] and damping [N m s/rad] per servoed joint;
    the side d_j = +1 or -1 each joint moves to (default +1)."""

    amplitude_rad: np.ndarray
    frequency_hz: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    direction: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3))

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = np.asarray(getattr(self, f.name), float).reshape(-1)
            if f.name == "direction":
                if value.shape != (3,) or not np.all(np.abs(value) == 1.0):
                    raise ValueError(f"identification direction must be 3 values +-1, got "
                                     f"{getattr(self, f.name)!r}")
            elif value.shape != (3,) or not np.all(np.isfinite(value)) or np.any(value < 0.0):
                raise ValueError(f"identification {f.name} must be 3 finite values >= 0, "
                                 f"got {getattr(self, f.name)!r}")
            object.__setattr__(self, f.name, value)


def posture_offset(p: IdentificationParams, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """(q - q(0) [rad], q' [rad/s]) of the excursion ``tau`` [s] after it began."""
    w = 2.0 * np.pi * p.frequency_hz
    phase = w * max(tau, 0.0)
    a = p.direction * p.amplitude_rad
    return 0.5 * a * (1.0 - np.cos(phase)), 0.5 * a * w * np.sin(phase)


def max_joint_speed(p: IdentificationParams) -> np.ndarray:
    """The bound on |q'| of the excursion [rad/s]: pi A_j f_j."""
    return np.pi * p.amplitude_rad * p.frequency_hz


def direction_away_from_limits(q0, lower, upper) -> np.ndarray:
    """d_j = +1 where the upper limit is at least as far from ``q0`` as the lower, else -1:
    each joint moves into its larger room [rad in, +-1 out]."""
    q0, lower, upper = (np.asarray(x, float).reshape(-1) for x in (q0, lower, upper))
    return np.where(upper - q0 >= q0 - lower, 1.0, -1.0)


def room_rad(q0, lower, upper, direction, clearance_rad) -> np.ndarray:
    """How far each joint may move from ``q0`` on its side and stay ``clearance_rad`` inside
    its limit [rad] (0 when it is already closer)."""
    q0, lower, upper = (np.asarray(x, float).reshape(-1) for x in (q0, lower, upper))
    far = np.where(np.asarray(direction) > 0.0, upper - q0, q0 - lower)
    return np.maximum(far - clearance_rad, 0.0)


def path_spread_m(points) -> float:
    """The spread the Kabsch fit tests (eq. 15's refusal): the square root of the second
    singular value of the points' covariance [m]."""
    P = np.asarray(points, float)
    c = P - P.mean(axis=0)
    return float(np.sqrt(np.linalg.svd(c.T @ c / len(P), compute_uv=False)[1]))


def excursion_spread_m(p: IdentificationParams, marker_position, q0, window_s,
                       frame_period_s) -> float:
    """:func:`path_spread_m` of the marker over the first ``window_s`` of the excursion,
    sampled every ``frame_period_s``; ``marker_position(q) -> p_B`` [m] for the servoed
    joints' posture q."""
    times = np.arange(0.0, window_s, frame_period_s)
    points = [marker_position(np.asarray(q0, float) + posture_offset(p, t)[0]) for t in times]
    return path_spread_m(points)


def amplitude_for_spread(p: IdentificationParams, marker_position, q0, min_spread_m,
                         window_s, frame_period_s, room, margin=1.5, iterations=3
                         ) -> IdentificationParams:
    """The excursion with every A_j scaled by one factor so that the marker's spread over the
    window is ``margin x min_spread_m``, then each A_j capped by ``room`` [rad]
    (:func:`room_rad`). The spread is nearly linear in the scale for small motions, so a
    few secant steps on the scale suffice; a cap can leave the spread short (the supervisor's
    ``identify_max_s`` then ends the motion)."""
    target = margin * min_spread_m
    room = np.asarray(room, float).reshape(3)
    current = p
    for _ in range(iterations):
        spread = excursion_spread_m(current, marker_position, q0, window_s, frame_period_s)
        if not spread > 0.0:
            break
        amplitude = np.minimum(current.amplitude_rad * (target / spread), room)
        current = dataclasses.replace(current, amplitude_rad=amplitude)
    return current
