"""The visual state estimator's scheduler as a pure step (paper Section V-A; no pydrake).

One marker's EKF (:mod:`stereo_vs.control.ekf`) run every controller tick on 30 ms stereo
pixels: predict one tick (constant acceleration, or driven by the encoders), apply each new
camera measurement at its capture time on a ring buffer of ``(t, x, P)``, (re)initialise
from a triangulated stereo pair, report a status. The rules are documented on
:class:`~stereo_vs.systems.visual_state_estimator.VisualStateEstimator`, its Drake shell.

``step(params, state, pixels, encoders, now)`` writes the new state into ``state`` (the
caller owns it: a Drake shell passes the mutable copy of its discrete state) and returns
it; the outputs (``p_Cl``, ``v_Cl``, ``a_Cl``, ``estimate_status``) are state entries.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from stereo_vs import measurement
from stereo_vs.control import ekf
from stereo_vs.vision import virtual_camera as vc
from stereo_vs.vision.projection import (
    MAX_COORDINATE_M,
    StereoRig,
    undistort_pixels_checked,
)
from stereo_vs.vision.triangulation import triangulate_stereo

STATUS_FIELDS = (
    "valid",  # 1 when initialised and the last accepted measurement is not stale, else 0
    "time_since_measurement_s",  # [s] now - capture time of the last accepted measurement
    "accepted_count",  # measurements (one per capture time) that passed the gate
    "rejected_count",  # measurements refused by the innovation gate
    "reinitialisation_count",  # re-initialisations (unhealthy covariance or lost lock)
    "position_std_m",  # [m] sqrt(trace(P_pp)), the RMS 3D position standard deviation
    "dropped_count",  # new measurements not usable: before initialisation, too old, bad pixels
    "last_nis",  # [-] NIS of the last gated measurement (capped at 1e12)
)
STATUS_INDEX = {name: k for k, name in enumerate(STATUS_FIELDS)}

# Layout of the bookkeeping ("meta") state group.
(
    _HEAD,  # history slot holding the current estimate
    _INITIALISED,
    _CAPTURE_LEFT,  # capture time of the last left measurement seen [s]
    _CAPTURE_RIGHT,
    _LAST_ACCEPTED,  # capture time of the last accepted measurement [s]
    _FIRST_TICK,  # time of the first tick [s] (EMPTY_SLOT_TIME before it)
    _ACCEPTED,
    _REJECTED,
    _REINITIALISED,
    _DROPPED,
    _CONSECUTIVE_REJECTIONS,
    _LAST_NIS,
    _HAVE_ENCODERS,  # 1 once p_B, v_B of a previous tick are stored
    _SEEN_LEFT,  # capture time of the last accepted measurement that used the left camera [s]
    _SEEN_RIGHT,  # the same for the right camera [s]
) = range(15)
_P_B_PREVIOUS = slice(15, 18)
_V_B_PREVIOUS = slice(18, 21)
META_SIZE = 21
_NIS_CAP = 1e12
_SAME_CAPTURE_TOL_S = 1e-9
_ZEROS9 = np.zeros(ekf.STATE_SIZE)
_CAPTURE_TIME_ENTRIES = [
    measurement.CAPTURE_TIME,
    measurement.PER_CAMERA + measurement.CAPTURE_TIME,
]

#: The state groups, in the order a Drake shell declares them.
STATE_GROUPS = ("p_Cl", "v_Cl", "a_Cl", "estimate_status", "meta", "history")


@dataclasses.dataclass(frozen=True, eq=False)
class EstimatorParams:
    """Constants of one marker's filter (arguments documented on ``VisualStateEstimator``)."""

    rig: StereoRig
    marker: str
    period_s: float = 1e-3
    q_jerk: float = 3e3
    pixel_std_px: float = 1.0
    gate_probability: float = 0.999
    history_s: float = 0.1
    use_encoders: bool = False
    stale_after_s: float = 0.2
    max_consecutive_rejections: int = 5
    encoder_model: ekf.EncoderModel = dataclasses.field(default_factory=ekf.EncoderModel)
    initial_velocity_std: float = 3.0
    initial_acceleration_std: float = 30.0
    coast_after_s: float = 0.1
    coast_rate_stds: tuple[float, float] = (1.0, 10.0)
    max_pair_skew_s: float = 0.015
    # The virtual camera whose domain the estimate must stay in (eqs. 8-13), or None: a
    # measurement that would move the estimate out of it is rejected (counted as rejected),
    # a prediction that leaves it loses the lock (counted as re-initialised).
    domain: vc.VirtualCamera | None = None
    # Re-initialising after max_consecutive_rejections gated frames (a rig move, a jump):
    # keep the last velocity and acceleration estimates instead of zero (issue 11 item 6; a
    # target on the paper's 2 m/s circle restarted at rest and its rates then overshot into
    # the torque). False: zero, the previous behaviour.
    reinit_keeps_rates: bool = False
    # With use_encoders: False, the encoders drive the state (p += R_ClB dp_B, v = R_ClB v_B,
    # ekf.predict_with_encoders); True, they are a known input of the constant-acceleration
    # model and the state's velocity and acceleration are the RESIDUAL motion the frames show
    # beyond R_ClB hat times the encoders (p += R_ClB dp_B + v_res dt + ...; the outputs are
    # v_res + R_ClB v_B, a_res + R_ClB a_B): an R_ClB hat off by an angle leaves a residual
    # the frames estimate, where the driven state would carry the rotated velocity.
    encoder_residual: bool = False
    # A measurement the gate refuses at pixel_std_px is tried once more at
    # sqrt(pixel_std_px^2 + model_error_px^2), unless the frame before it was refused too: a
    # mis-calibrated rig's rays miss each other by a few pixels (docs/tuning.md, "Calibration
    # errors"), a rig move's frames by hundreds, frame after frame. 0: no retry.
    model_error_px: float = 0.0

    def __post_init__(self):
        measurement.port_name(self.marker)  # raises on an unknown marker
        if not self.period_s > 0.0:
            raise ValueError(f"period_s must be > 0; got {self.period_s}")
        if not self.history_s >= self.period_s:
            raise ValueError(f"history_s must be >= period_s; got {self.history_s}")
        if not self.pixel_std_px > 0.0:
            raise ValueError(f"pixel_std_px must be > 0; got {self.pixel_std_px}")
        if not self.model_error_px >= 0.0:
            raise ValueError(f"model_error_px must be >= 0; got {self.model_error_px}")
        if not self.q_jerk >= 0.0:
            raise ValueError(f"q_jerk must be >= 0; got {self.q_jerk}")
        if not self.stale_after_s > 0.0 or self.max_consecutive_rejections < 1:
            raise ValueError("stale_after_s must be > 0 and max_consecutive_rejections >= 1")
        ekf.chi_square_quantile(self.gate_probability, 2)  # validates the probability
        # Derived constants (never mutated).
        slots = int(math.ceil(self.history_s / self.period_s - 1e-9)) + 1
        F = ekf.transition(self.period_s)
        for name, value in (("slots", slots), ("pixel_var", float(self.pixel_std_px) ** 2),
                            ("retry_var", float(self.pixel_std_px) ** 2
                             + float(self.model_error_px) ** 2),
                            ("F", F), ("F_T", F.T.copy()),
                            ("Q", ekf.process_noise(self.period_s, self.q_jerk))):
            object.__setattr__(self, name, value)


def initial_state(p: EstimatorParams) -> dict[str, np.ndarray]:
    """The state groups (:data:`STATE_GROUPS`) before the first tick."""
    n = p.slots
    history = np.zeros(n * (1 + ekf.STATE_SIZE + ekf.STATE_SIZE**2))
    history[:n] = ekf.EMPTY_SLOT_TIME
    meta = np.zeros(META_SIZE)
    meta[[_CAPTURE_LEFT, _CAPTURE_RIGHT, _LAST_ACCEPTED, _FIRST_TICK, _SEEN_LEFT,
          _SEEN_RIGHT]] = ekf.EMPTY_SLOT_TIME
    return {"p_Cl": np.zeros(3), "v_Cl": np.zeros(3), "a_Cl": np.zeros(3),
            "estimate_status": np.zeros(len(STATUS_FIELDS)), "meta": meta, "history": history}


def history_views(p: EstimatorParams, flat: np.ndarray) -> ekf.History:
    """Views (no copies) of the ring buffer inside the flat history state."""
    n, s = p.slots, ekf.STATE_SIZE
    return ekf.History(flat[:n], flat[n : n * (1 + s)].reshape(n, s),
                       flat[n * (1 + s) :].reshape(n, s, s))


def checked_encoders(p_B, v_B, R_ClB):
    """(p_B, v_B, R_ClB 3x3) or None when an input is not finite."""
    R_ClB = np.asarray(R_ClB).reshape(3, 3)
    # One sum each: NaN or inf in any entry makes it non-finite (the entries are bounded
    # positions, velocities and a rotation: a finite sum cannot overflow).
    finite = math.isfinite(p_B.sum() + v_B.sum() + R_ClB.sum())
    return (p_B, v_B, R_ClB) if finite else None


def step(p: EstimatorParams, state: dict, pixels, encoders, now: float) -> dict:
    """One tick at time ``now`` [s]: predict, apply new measurements, write the outputs.

    ``pixels``: the marker's 8-vector (:mod:`stereo_vs.measurement`); ``encoders``: the
    :func:`checked_encoders` tuple or None (always None without ``use_encoders``)."""
    meta = state["meta"]
    history = history_views(p, state["history"])
    if meta[_FIRST_TICK] == ekf.EMPTY_SLOT_TIME:
        meta[_FIRST_TICK] = now
    if meta[_INITIALISED]:
        _predict_to(p, now, meta, history, encoders)
    known = None  # encoder_residual: the encoders' velocity and acceleration in Cl
    if p.encoder_residual and encoders is not None:
        a_B = ((encoders[1] - meta[_V_B_PREVIOUS]) / p.period_s if meta[_HAVE_ENCODERS]
               else np.zeros(3))
        known = (encoders[2] @ encoders[1], encoders[2] @ a_B)
    if encoders is not None:
        meta[_P_B_PREVIOUS], meta[_V_B_PREVIOUS] = encoders[0], encoders[1]
    meta[_HAVE_ENCODERS] = float(encoders is not None)  # a gap restarts the differences

    capture_times = pixels[_CAPTURE_TIME_ENTRIES]
    if capture_times[0] != meta[_CAPTURE_LEFT] or capture_times[1] != meta[_CAPTURE_RIGHT]:
        _measure(p, now, pixels, meta, history, encoders)
    _write_outputs(p, now, meta, history, state, known)
    return state


def _predict_to(p, now, meta, history, encoders):
    head = int(meta[_HEAD])
    x, P, dt = history.x[head], history.P[head], now - history.times[head]
    if dt < 0.0:  # the time went backwards: the history means nothing now
        _lose_lock(meta, history)
        return
    head = (head + 1) % p.slots  # the slot the prediction goes to (never the one it reads)
    if encoders is not None and meta[_HAVE_ENCODERS] and dt > 0.0 and p.encoder_residual:
        # The residual motion predicted; the encoders' step is a known input.
        x_next, P_next = ekf.predict(x, P, dt, p.q_jerk)
        x_next[ekf.POSITION] += encoders[2] @ (encoders[0] - meta[_P_B_PREVIOUS])
        history.x[head], history.P[head] = x_next, P_next
    elif encoders is not None and meta[_HAVE_ENCODERS] and dt > 0.0:
        p_B, v_B, R_ClB = encoders
        history.x[head], history.P[head] = ekf.predict_with_encoders(
            x, P, dt, R_ClB @ (p_B - meta[_P_B_PREVIOUS]), R_ClB @ v_B,
            R_ClB @ (v_B - meta[_V_B_PREVIOUS]) / dt, p.encoder_model,
        )
    elif abs(dt - p.period_s) < 1e-12:  # F x, (F P F^T + Q) symmetrised, into the slot
        x_next, P_next = history.x[head], history.P[head]
        np.matmul(p.F, x, out=x_next)
        np.matmul(p.F @ P, p.F_T, out=P_next)
        P_next += p.Q
        P_next += P_next.T  # numpy reads the transposed operand before writing: A + A^T
        P_next *= 0.5  # = ekf.symmetrise, the same numbers
    else:
        history.x[head], history.P[head] = ekf.predict(x, P, dt, p.q_jerk)
    x, P = history.x[head], history.P[head]
    history.times[head] = now
    meta[_HEAD] = head
    if not math.isfinite(x.sum() + P.sum()):  # any NaN or inf propagates into the sum
        _lose_lock(meta, history)
    elif float(np.abs(x).max()) > MAX_COORDINATE_M:  # a diverged position, rate or
        _lose_lock(meta, history)  # acceleration: no downstream formula accepts it
    elif p.domain is not None and not vc.in_domain(p.domain, x[ekf.POSITION]):
        _lose_lock(meta, history)  # predicted out of the virtual cameras' domain


def _lose_lock(meta, history):
    """Forget the estimate (counted); the next stereo pair re-initialises the filter."""
    meta[_INITIALISED] = 0.0
    meta[_REINITIALISED] += 1.0
    meta[_CONSECUTIVE_REJECTIONS] = 0.0
    history.times[:] = ekf.EMPTY_SLOT_TIME
    history.x[:] = 0.0
    history.P[:] = 0.0


def _measure(p, now, raw, meta, history, encoders):
    pixels, valid, capture_times = measurement.unpack(raw)
    fresh = []
    for camera, slot in enumerate((_CAPTURE_LEFT, _CAPTURE_RIGHT)):
        t_c = capture_times[camera]
        if t_c == meta[slot]:
            continue
        if not math.isfinite(t_c):  # no usable time stamp: ignored (not counted per tick)
            continue
        meta[slot] = t_c
        if not valid[camera]:
            continue
        if t_c > now + _SAME_CAPTURE_TOL_S:
            meta[_DROPPED] += 1.0
            continue
        fresh.append(camera)
    if not fresh:
        return
    both_now = len(fresh) == 2 and (
        abs(capture_times[0] - capture_times[1]) <= _SAME_CAPTURE_TOL_S
    )
    # A stereo pair to (re)initialise from: both cameras' latest pixels valid (one of them
    # new), exposed at most max_pair_skew_s apart; it is dated by the later exposure.
    pair = (
        bool(valid.all())
        and abs(capture_times[0] - capture_times[1]) <= p.max_pair_skew_s
        and max(capture_times) <= now + _SAME_CAPTURE_TOL_S
    )
    t_pair = max(capture_times)
    if not meta[_INITIALISED]:
        if pair and _initialise(p, now, pixels, t_pair, meta, history, encoders):
            return
        meta[_DROPPED] += len(fresh)
        return
    if pair and t_pair - meta[_LAST_ACCEPTED] > p.stale_after_s:
        _lose_lock(meta, history)  # stale: restart rather than gate against it
        _initialise(p, now, pixels, t_pair, meta, history, encoders)
        return
    groups = (
        [fresh] if both_now else [[c] for c in sorted(fresh, key=capture_times.__getitem__)]
    )
    for cameras in groups:
        _apply(p, cameras, pixels, capture_times[cameras[0]], meta, history)
    head = int(meta[_HEAD])
    rates = None
    if not ekf.covariance_is_healthy(history.P[head]):
        _lose_lock(meta, history)
    elif meta[_CONSECUTIVE_REJECTIONS] >= p.max_consecutive_rejections:
        if p.reinit_keeps_rates:
            rates = kept_rates(history.x[head])
        _lose_lock(meta, history)
    else:
        return
    if pair:  # re-initialise at once from the current pair
        _initialise(p, now, pixels, t_pair, meta, history, encoders, rates)


def kept_rates(x) -> tuple[np.ndarray, np.ndarray] | None:
    """(velocity [m/s], acceleration [m/s^2]) of a filter state to restart from; None when
    not finite (then the restart is at rest)."""
    v, a = np.array(x[ekf.VELOCITY]), np.array(x[ekf.ACCELERATION])
    return (v, a) if np.isfinite(v).all() and np.isfinite(a).all() else None


def _apply(p, cameras, pixels, capture_time, meta, history):
    intrinsics = (p.rig.left, p.rig.right)
    z = []
    for camera in cameras:
        ideal, ok = undistort_pixels_checked(intrinsics[camera], pixels[camera])
        if not ok:
            meta[_DROPPED] += 1.0
            return
        z.append(ideal)
    used = (0 in cameras, 1 in cameras)
    encoder_model = p.encoder_model if p.use_encoders and not p.encoder_residual else None
    out = ekf.apply_at_capture_time(
        history, capture_time, np.concatenate(z), used, p.rig, p.pixel_var, p.q_jerk,
        p.gate_probability, encoder_model,
    )
    if (p.model_error_px > 0.0 and out.result is not None and not out.result.accepted
            and meta[_CONSECUTIVE_REJECTIONS] == 0.0):  # not within a run: that is a jump
        out = ekf.apply_at_capture_time(  # the rig's model error added (EstimatorParams)
            history, capture_time, np.concatenate(z), used, p.rig, p.retry_var, p.q_jerk,
            p.gate_probability, encoder_model,
        )
    if out.result is None or out.result.nis == math.inf:  # too old, or behind a camera
        meta[_DROPPED] += 1.0
        return
    meta[_LAST_NIS] = min(out.result.nis, _NIS_CAP)
    # Accepted by the gate, the corrected estimate plausible and, with a domain, inside it.
    x_head = out.history.x[int(meta[_HEAD])]
    accepted = (out.result.accepted and float(np.abs(x_head).max()) <= MAX_COORDINATE_M
                and (p.domain is None or vc.in_domain(p.domain, x_head[ekf.POSITION])))
    if not accepted:
        meta[_REJECTED] += 1.0
        meta[_CONSECUTIVE_REJECTIONS] += 1.0
        return
    history.x[:], history.P[:] = out.history.x, out.history.P
    seen = (_SEEN_LEFT, _SEEN_RIGHT)
    for camera in cameras:
        meta[seen[camera]] = max(meta[seen[camera]], capture_time)
    if len(cameras) == 1 and capture_time - meta[seen[1 - cameras[0]]] > p.coast_after_s:
        head = int(meta[_HEAD])
        ray = ekf.viewing_ray(history.x[head][ekf.POSITION], p.rig, cameras[0])
        history.x[head], history.P[head] = ekf.restrain_rates_along(
            history.x[head], history.P[head], ray, *p.coast_rate_stds
        )
    meta[_ACCEPTED] += 1.0
    meta[_CONSECUTIVE_REJECTIONS] = 0.0
    meta[_LAST_ACCEPTED] = max(meta[_LAST_ACCEPTED], capture_time)


def _initialise(p, now, pixels, capture_time, meta, history, encoders, rates=None) -> bool:
    """Starts the filter from a triangulated stereo pair (with the encoders' velocity, or
    ``rates`` = (velocity, acceleration) kept from before); False if it cannot."""
    tri = triangulate_stereo(p.rig, pixels[0], pixels[1])
    if not tri.ok or capture_time < now - (p.slots - 1) * p.period_s:
        return False
    if p.domain is not None and not vc.in_domain(p.domain, tri.p_Cl):
        return False  # outside the virtual cameras' domain: dropped
    v_Cl = (encoders[2] @ encoders[1] if encoders is not None and not p.encoder_residual
            else None)  # encoder_residual: no residual motion yet
    if v_Cl is None and rates is not None:
        v_Cl = rates[0]
    x, P = ekf.initial_state(tri.p_Cl, p.rig, p.pixel_var, p.initial_velocity_std,
                             p.initial_acceleration_std, v_Cl=v_Cl)
    if encoders is None and rates is not None:
        x[ekf.ACCELERATION] = rates[1]
    x, P = ekf.predict(x, P, now - capture_time, p.q_jerk)
    if p.encoder_residual and encoders is not None:  # the known motion since the capture
        x[ekf.POSITION] += (now - capture_time) * (encoders[2] @ encoders[1])
    history.times[:] = ekf.EMPTY_SLOT_TIME
    head = int(meta[_HEAD])
    history.times[head], history.x[head], history.P[head] = now, x, P
    meta[_INITIALISED] = 1.0
    meta[_CONSECUTIVE_REJECTIONS] = 0.0
    meta[_LAST_ACCEPTED] = meta[_SEEN_LEFT] = meta[_SEEN_RIGHT] = capture_time
    return True


def _write_outputs(p, now, meta, history, state, known=None):
    m = meta.tolist()  # the bookkeeping as floats (read only here)
    since = m[_LAST_ACCEPTED] if m[_LAST_ACCEPTED] > ekf.EMPTY_SLOT_TIME else None
    time_since = now - (since if since is not None else m[_FIRST_TICK])
    position_std, valid = 0.0, 0.0
    x = _ZEROS9
    if m[_INITIALISED]:
        head = int(m[_HEAD])
        x, P = history.x[head], history.P[head]
        position_std = math.sqrt(max(P[0, 0] + P[1, 1] + P[2, 2], 0.0))
        valid = float(time_since <= p.stale_after_s)
    state["p_Cl"][:] = x[ekf.POSITION]
    state["v_Cl"][:] = x[ekf.VELOCITY]
    state["a_Cl"][:] = x[ekf.ACCELERATION]
    if known is not None and m[_INITIALISED]:  # encoder_residual: residual + encoders
        state["v_Cl"][:] += known[0]
        state["a_Cl"][:] += known[1]
    # In STATUS_FIELDS order.
    state["estimate_status"][:] = (
        valid, time_since, m[_ACCEPTED], m[_REJECTED], m[_REINITIALISED],
        position_std, m[_DROPPED], m[_LAST_NIS],
    )
