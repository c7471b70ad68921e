"""The visual state estimator (paper Section V-A): a 1 ms EKF on 30 ms stereo pixels.

Paper -> code: the "visual position" ``X_Cl`` of one marker -> ``p_Cl`` [m] (left-camera
frame Cl, x right, y down, z forward), its rates ``v_Cl`` [m/s], ``a_Cl`` [m/s^2]; the
stereo rig's coarse calibration (``K_l``, ``K_r``, ``R_r^l``, ``t_r^l``) -> ``rig_estimated``.
The math is in :mod:`stereo_vs.control.ekf`; this system holds the filter's state in the
Context and schedules it.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from stereo_vs import measurement
from stereo_vs.control import ekf
from stereo_vs.vision.projection import StereoRig, undistort_pixels_checked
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

# Layout of the bookkeeping ("meta") discrete state group.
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
_META_SIZE = 21
_NIS_CAP = 1e12
_SAME_CAPTURE_TOL_S = 1e-9
_ZEROS9 = np.zeros(ekf.STATE_SIZE)
_CAPTURE_TIME_ENTRIES = [
    measurement.CAPTURE_TIME,
    measurement.PER_CAMERA + measurement.CAPTURE_TIME,
]


class VisualStateEstimator(LeafSystem):
    """Position, velocity and acceleration of one marker in Cl, every ``period_s``.

    .. pydrake_system::

        name: VisualStateEstimator
        input_ports:
        - <marker>_stereo_pixels
        - p_B (use_encoders only)
        - v_B (use_encoders only)
        - R_ClB (use_encoders only)
        output_ports:
        - p_Cl
        - v_Cl
        - a_Cl
        - estimate_status

    Inputs: ``{marker}_stereo_pixels`` (8), the :mod:`stereo_vs.measurement` layout (measured,
    distorted pixels [px], valid flags, capture times [s]). With ``use_encoders``: ``p_B`` (3)
    [m] and ``v_B`` (3) [m/s], the end-effector point from forward kinematics in the base
    frame B, and ``R_ClB`` (9, row-major) [-], the current estimate of the base-to-camera
    rotation. Outputs (state output ports, a ZOH): ``p_Cl`` (3) [m], ``v_Cl`` (3) [m/s],
    ``a_Cl`` (3) [m/s^2] (zeros until initialised), ``estimate_status`` (8, fields in
    :data:`STATUS_FIELDS`).

    Every ``period_s`` (a periodic discrete update, offset 0) the estimate is predicted one
    period: constant acceleration with white jerk ``q_jerk`` [m^2/s^5], or with
    ``use_encoders`` the encoder-driven model (:func:`ekf.predict_with_encoders`: the
    position moves by ``R_ClB (p_B(t) - p_B(t - h))``, the velocity is ``R_ClB v_B``, the
    acceleration ``R_ClB (v_B(t) - v_B(t - h)) / h``; meant for the end-effector marker, so
    that its estimate stays good while the marker is briefly unseen). A camera's measurement
    is new when its capture time differs from the last one seen for that camera. A new
    valid measurement is undistorted with the estimated intrinsics and applied **at its
    capture time** (:func:`ekf.apply_at_capture_time`) on a ring buffer of the last
    ``history_s`` of ``(t, x, P)`` held in the discrete state; both cameras with the same
    capture time make one 4-pixel update, otherwise each camera is a 2-pixel update, in
    capture order. The innovation gate uses the chi-square quantile of ``gate_probability``.

    Initialisation: from the triangulation (:func:`triangulate_stereo`) of the first pair of
    valid pixels exposed at most ``max_pair_skew_s`` apart (dated by the later exposure),
    with the covariance of :func:`ekf.initial_state`.
    Re-initialisation (counted): when the covariance is no longer finite and positive
    definite, after ``max_consecutive_rejections`` gated measurements in a row (lost lock,
    e.g. the marker jumped), or when a stereo pair arrives more than ``stale_after_s`` after
    the last accepted measurement; a new stereo pair then re-initialises the filter.

    Bad input: NaN pixels, invalid flags, non-finite capture times, capture times in the
    future or older than the history, and predicted points behind a camera never enter the
    filter; the estimate keeps predicting, ``time_since_measurement_s`` grows and ``valid``
    drops to 0 after ``stale_after_s``. Non-finite encoder inputs fall back to the
    constant-acceleration prediction for that tick. A Context whose time goes backwards
    restarts the filter (counted). No output is ever NaN.
    """

    def __init__(
        self,
        rig_estimated: StereoRig,
        marker: str,
        period_s: float = 1e-3,
        q_jerk: float = 3e3,
        pixel_std_px: float = 1.0,
        gate_probability: float = 0.999,
        history_s: float = 0.1,
        use_encoders: bool = False,
        stale_after_s: float = 0.2,
        max_consecutive_rejections: int = 5,
        encoder_model: ekf.EncoderModel | None = None,
        initial_velocity_std: float = 3.0,
        initial_acceleration_std: float = 30.0,
        coast_after_s: float = 0.1,
        coast_rate_stds: tuple[float, float] = (1.0, 10.0),
        max_pair_skew_s: float = 0.015,
    ):
        """
        Args:
            rig_estimated: the controller's (coarse) stereo calibration.
            marker: one of :data:`measurement.MARKERS`; names the input port.
            period_s: filter period [s].
            q_jerk: white-jerk spectral density of the motion model [m^2/s^5].
            pixel_std_px: measurement noise std per pixel coordinate [px] (tracker noise
                plus the calibration's inconsistency).
            gate_probability: chi-square gate probability (0, 1).
            history_s: length of the history kept to apply delayed measurements [s].
            use_encoders: declare ``p_B``, ``v_B``, ``R_ClB`` and predict with them.
            stale_after_s: ``valid`` is 0 when no measurement was accepted for this long [s].
            max_consecutive_rejections: gated measurements in a row before re-initialising.
            encoder_model: noise of the encoder-driven prediction (default ``EncoderModel()``).
            initial_velocity_std, initial_acceleration_std: prior stds at (re)initialisation
                [m/s], [m/s^2].
            coast_after_s: when the other camera has not been used for this long [s], each
                one-camera update also restrains the velocity and acceleration along that
                camera's ray to zero (:func:`ekf.restrain_rates_along`), with the stds
                ``coast_rate_stds`` [m/s], [m/s^2] (the depth coasts instead of drifting).
            max_pair_skew_s: largest difference of the two cameras' capture times for a
                pair to (re)initialise from by triangulation [s].
        """
        super().__init__()
        measurement.port_name(marker)  # raises on an unknown marker
        if not period_s > 0.0:
            raise ValueError(f"period_s must be > 0; got {period_s}")
        if not history_s >= period_s:
            raise ValueError(f"history_s must be >= period_s; got {history_s}")
        if not pixel_std_px > 0.0:
            raise ValueError(f"pixel_std_px must be > 0; got {pixel_std_px}")
        if not q_jerk >= 0.0:
            raise ValueError(f"q_jerk must be >= 0; got {q_jerk}")
        if not stale_after_s > 0.0 or max_consecutive_rejections < 1:
            raise ValueError("stale_after_s must be > 0 and max_consecutive_rejections >= 1")
        self.set_name(f"visual_state_estimator_{marker}")
        # Constants of the filter (never mutated after construction).
        self._rig = rig_estimated
        self._marker = marker
        self._period = float(period_s)
        self._q_jerk = float(q_jerk)
        self._pixel_var = float(pixel_std_px) ** 2
        self._gate_probability = float(gate_probability)
        ekf.chi_square_quantile(self._gate_probability, 2)  # validates the probability
        self._stale_after = float(stale_after_s)
        self._max_rejections = int(max_consecutive_rejections)
        self._use_encoders = bool(use_encoders)
        self._encoders = encoder_model if encoder_model is not None else ekf.EncoderModel()
        self._initial_stds = (float(initial_velocity_std), float(initial_acceleration_std))
        self._max_pair_skew = float(max_pair_skew_s)
        self._coast_after = float(coast_after_s)
        self._coast_stds = (float(coast_rate_stds[0]), float(coast_rate_stds[1]))
        self._slots = int(math.ceil(history_s / period_s - 1e-9)) + 1
        self._F = ekf.transition(self._period)
        self._F_T = self._F.T.copy()
        self._Q = ekf.process_noise(self._period, self._q_jerk)

        self._pixels_port = self.DeclareVectorInputPort(measurement.port_name(marker), 8)
        if self._use_encoders:
            self._p_B_port = self.DeclareVectorInputPort("p_B", 3)
            self._v_B_port = self.DeclareVectorInputPort("v_B", 3)
            self._R_ClB_port = self.DeclareVectorInputPort("R_ClB", 9)

        n = self._slots
        history0 = np.zeros(n * (1 + ekf.STATE_SIZE + ekf.STATE_SIZE**2))
        history0[:n] = ekf.EMPTY_SLOT_TIME
        meta0 = np.zeros(_META_SIZE)
        meta0[
            [_CAPTURE_LEFT, _CAPTURE_RIGHT, _LAST_ACCEPTED, _FIRST_TICK, _SEEN_LEFT, _SEEN_RIGHT]
        ] = ekf.EMPTY_SLOT_TIME
        self._p_state = self.DeclareDiscreteState(3)
        self._v_state = self.DeclareDiscreteState(3)
        self._a_state = self.DeclareDiscreteState(3)
        self._status_state = self.DeclareDiscreteState(len(STATUS_FIELDS))
        self._meta_state = self.DeclareDiscreteState(meta0)
        self._history_state = self.DeclareDiscreteState(history0)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self.DeclareStateOutputPort("p_Cl", self._p_state)
        self.DeclareStateOutputPort("v_Cl", self._v_state)
        self.DeclareStateOutputPort("a_Cl", self._a_state)
        self.DeclareStateOutputPort("estimate_status", self._status_state)

    @property
    def period_s(self) -> float:
        return self._period

    @property
    def history_slots(self) -> int:
        return self._slots

    def _history_views(self, discrete_state) -> ekf.History:
        """Views (no copies) of the ring buffer inside the mutable discrete state."""
        flat = discrete_state.get_mutable_vector(self._history_state).get_mutable_value()
        n, s = self._slots, ekf.STATE_SIZE
        return ekf.History(
            flat[:n], flat[n : n * (1 + s)].reshape(n, s), flat[n * (1 + s) :].reshape(n, s, s)
        )

    def _encoder_inputs(self, context):
        """(p_B, v_B, R_ClB) or None when an input is not finite."""
        p_B = self._p_B_port.Eval(context)
        v_B = self._v_B_port.Eval(context)
        R_ClB = self._R_ClB_port.Eval(context).reshape(3, 3)
        finite = np.isfinite(p_B).all() and np.isfinite(v_B).all() and np.isfinite(R_ClB).all()
        return (p_B, v_B, R_ClB) if finite else None

    def _update(self, context, discrete_state):
        now = context.get_time()
        meta = discrete_state.get_mutable_vector(self._meta_state).get_mutable_value()
        history = self._history_views(discrete_state)
        if meta[_FIRST_TICK] == ekf.EMPTY_SLOT_TIME:
            meta[_FIRST_TICK] = now
        encoders = self._encoder_inputs(context) if self._use_encoders else None

        if meta[_INITIALISED]:
            self._predict_to(now, meta, history, encoders)
        if encoders is not None:
            meta[_P_B_PREVIOUS], meta[_V_B_PREVIOUS] = encoders[0], encoders[1]
        meta[_HAVE_ENCODERS] = float(encoders is not None)  # a gap restarts the differences

        raw = self._pixels_port.Eval(context)
        capture_times = raw[_CAPTURE_TIME_ENTRIES]
        if capture_times[0] != meta[_CAPTURE_LEFT] or capture_times[1] != meta[_CAPTURE_RIGHT]:
            self._measure(now, raw, meta, history, encoders)
        self._write_outputs(now, meta, history, discrete_state)

    def _predict_to(self, now, meta, history, encoders):
        head = int(meta[_HEAD])
        x, P, dt = history.x[head], history.P[head], now - history.times[head]
        if dt < 0.0:  # the Context's time went backwards: the history means nothing now
            self._lose_lock(meta, history)
            return
        if encoders is not None and meta[_HAVE_ENCODERS] and dt > 0.0:
            p_B, v_B, R_ClB = encoders
            x, P = ekf.predict_with_encoders(
                x,
                P,
                dt,
                R_ClB @ (p_B - meta[_P_B_PREVIOUS]),
                R_ClB @ v_B,
                R_ClB @ (v_B - meta[_V_B_PREVIOUS]) / dt,
                self._encoders,
            )
        elif abs(dt - self._period) < 1e-12:
            x, P = self._F @ x, ekf.symmetrise(self._F @ P @ self._F_T + self._Q)
        else:
            x, P = ekf.predict(x, P, dt, self._q_jerk)
        head = (head + 1) % self._slots
        history.times[head], history.x[head], history.P[head] = now, x, P
        meta[_HEAD] = head
        if not math.isfinite(x.sum() + P.sum()):  # any NaN or inf propagates into the sum
            self._lose_lock(meta, history)

    def _lose_lock(self, meta, history):
        """Forget the estimate (counted); the next stereo pair re-initialises the filter."""
        meta[_INITIALISED] = 0.0
        meta[_REINITIALISED] += 1.0
        meta[_CONSECUTIVE_REJECTIONS] = 0.0
        history.times[:] = ekf.EMPTY_SLOT_TIME
        history.x[:] = 0.0
        history.P[:] = 0.0

    def _measure(self, now, raw, meta, history, encoders):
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
            and abs(capture_times[0] - capture_times[1]) <= self._max_pair_skew
            and max(capture_times) <= now + _SAME_CAPTURE_TOL_S
        )
        t_pair = max(capture_times)
        if not meta[_INITIALISED]:
            if pair and self._initialise(now, pixels, t_pair, meta, history, encoders):
                return
            meta[_DROPPED] += len(fresh)
            return
        if pair and t_pair - meta[_LAST_ACCEPTED] > self._stale_after:
            self._lose_lock(meta, history)  # stale: restart rather than gate against it
            self._initialise(now, pixels, t_pair, meta, history, encoders)
            return
        groups = (
            [fresh] if both_now else [[c] for c in sorted(fresh, key=capture_times.__getitem__)]
        )
        for cameras in groups:
            self._apply(cameras, pixels, capture_times[cameras[0]], meta, history)
        head = int(meta[_HEAD])
        if not ekf.covariance_is_healthy(history.P[head]):
            self._lose_lock(meta, history)
        elif meta[_CONSECUTIVE_REJECTIONS] >= self._max_rejections:
            self._lose_lock(meta, history)
        else:
            return
        if pair:  # re-initialise at once from the current pair
            self._initialise(now, pixels, t_pair, meta, history, encoders)

    def _apply(self, cameras, pixels, capture_time, meta, history):
        intrinsics = (self._rig.left, self._rig.right)
        z = []
        for camera in cameras:
            ideal, ok = undistort_pixels_checked(intrinsics[camera], pixels[camera])
            if not ok:
                meta[_DROPPED] += 1.0
                return
            z.append(ideal)
        used = (0 in cameras, 1 in cameras)
        out = ekf.apply_at_capture_time(
            history,
            capture_time,
            np.concatenate(z),
            used,
            self._rig,
            self._pixel_var,
            self._q_jerk,
            self._gate_probability,
            self._encoders if self._use_encoders else None,
        )
        if out.result is None or out.result.nis == math.inf:  # too old, or behind a camera
            meta[_DROPPED] += 1.0
            return
        meta[_LAST_NIS] = min(out.result.nis, _NIS_CAP)
        if not out.result.accepted:
            meta[_REJECTED] += 1.0
            meta[_CONSECUTIVE_REJECTIONS] += 1.0
            return
        history.x[:], history.P[:] = out.history.x, out.history.P
        seen = (_SEEN_LEFT, _SEEN_RIGHT)
        for camera in cameras:
            meta[seen[camera]] = max(meta[seen[camera]], capture_time)
        if len(cameras) == 1 and capture_time - meta[seen[1 - cameras[0]]] > self._coast_after:
            head = int(meta[_HEAD])
            ray = ekf.viewing_ray(history.x[head][ekf.POSITION], self._rig, cameras[0])
            history.x[head], history.P[head] = ekf.restrain_rates_along(
                history.x[head], history.P[head], ray, *self._coast_stds
            )
        meta[_ACCEPTED] += 1.0
        meta[_CONSECUTIVE_REJECTIONS] = 0.0
        meta[_LAST_ACCEPTED] = max(meta[_LAST_ACCEPTED], capture_time)

    def _initialise(self, now, pixels, capture_time, meta, history, encoders) -> bool:
        """Starts the filter from a triangulated stereo pair; False if it cannot."""
        tri = triangulate_stereo(self._rig, pixels[0], pixels[1])
        if not tri.ok or capture_time < now - (self._slots - 1) * self._period:
            return False
        v_Cl = encoders[2] @ encoders[1] if encoders is not None else None
        x, P = ekf.initial_state(
            tri.p_Cl, self._rig, self._pixel_var, *self._initial_stds, v_Cl=v_Cl
        )
        x, P = ekf.predict(x, P, now - capture_time, self._q_jerk)
        history.times[:] = ekf.EMPTY_SLOT_TIME
        head = int(meta[_HEAD])
        history.times[head], history.x[head], history.P[head] = now, x, P
        meta[_INITIALISED] = 1.0
        meta[_CONSECUTIVE_REJECTIONS] = 0.0
        meta[_LAST_ACCEPTED] = meta[_SEEN_LEFT] = meta[_SEEN_RIGHT] = capture_time
        return True

    def _write_outputs(self, now, meta, history, discrete_state):
        since = meta[_LAST_ACCEPTED] if meta[_LAST_ACCEPTED] > ekf.EMPTY_SLOT_TIME else None
        time_since = now - (since if since is not None else meta[_FIRST_TICK])
        position_std, valid = 0.0, 0.0
        x = _ZEROS9
        if meta[_INITIALISED]:
            head = int(meta[_HEAD])
            x, P = history.x[head], history.P[head]
            position_std = math.sqrt(max(P[0, 0] + P[1, 1] + P[2, 2], 0.0))
            valid = float(time_since <= self._stale_after)
        discrete_state.get_mutable_vector(self._p_state).SetFromVector(x[ekf.POSITION])
        discrete_state.get_mutable_vector(self._v_state).SetFromVector(x[ekf.VELOCITY])
        discrete_state.get_mutable_vector(self._a_state).SetFromVector(x[ekf.ACCELERATION])
        # In STATUS_FIELDS order.
        status = discrete_state.get_mutable_vector(self._status_state).get_mutable_value()
        status[:] = (
            valid,
            time_since,
            meta[_ACCEPTED],
            meta[_REJECTED],
            meta[_REINITIALISED],
            position_std,
            meta[_DROPPED],
            meta[_LAST_NIS],
        )
