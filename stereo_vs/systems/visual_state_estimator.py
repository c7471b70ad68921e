"""The visual state estimator (paper Section V-A): a 1 ms EKF on 30 ms stereo pixels.

Paper -> code: the "visual position" ``X_Cl`` of one marker -> ``p_Cl`` [m] (left-camera
frame Cl, x right, y down, z forward), its rates ``v_Cl`` [m/s], ``a_Cl`` [m/s^2]; the
stereo rig's coarse calibration (``K_l``, ``K_r``, ``R_r^l``, ``t_r^l``) -> ``rig_estimated``.
The filter is :mod:`stereo_vs.control.ekf`, its scheduler the pure step
:mod:`stereo_vs.control.estimator_step`; this system declares the ports and state and calls
the step.
"""

from __future__ import annotations

from pydrake.systems.framework import LeafSystem

from stereo_vs import measurement
from stereo_vs.control import ekf
from stereo_vs.control import estimator_step as es
from stereo_vs.control.estimator_step import STATUS_FIELDS, STATUS_INDEX  # noqa: F401
from stereo_vs.vision.projection import StereoRig


class VisualStateEstimator(LeafSystem):
    """Position, velocity and acceleration of one marker in Cl, every ``period_s``.

    .. pydrake_system::

        name: VisualStateEstimator
        input_ports:
        - <marker>_stereo_pixels
        - p_BP (use_encoders only)
        - v_BP (use_encoders only)
        - R_ClB (use_encoders only)
        output_ports:
        - p_Cl
        - v_Cl
        - a_Cl
        - estimate_status

    Inputs: ``{marker}_stereo_pixels`` (8), the :mod:`stereo_vs.measurement` layout (measured,
    distorted pixels [px], valid flags, capture times [s]). With ``use_encoders``: ``p_BP`` (3)
    [m] and ``v_BP`` (3) [m/s], the end-effector point P from forward kinematics in the base
    frame B, and ``R_ClB`` (9, row-major) [-], the current estimate of the base-to-camera
    rotation. Outputs (state output ports, a ZOH): ``p_Cl`` (3) [m], ``v_Cl`` (3) [m/s],
    ``a_Cl`` (3) [m/s^2] (zeros until initialised), ``estimate_status`` (8, fields in
    :data:`STATUS_FIELDS`).

    Every ``period_s`` (a periodic discrete update, offset 0) the estimate is predicted one
    period: constant acceleration with white jerk ``q_jerk`` [m^2/s^5], or with
    ``use_encoders`` the encoder-driven model (:func:`ekf.predict_with_encoders`: the
    position moves by ``R_ClB (p_BP(t) - p_BP(t - h))``, the velocity is ``R_ClB v_BP``, the
    acceleration ``R_ClB (v_BP(t) - v_BP(t - h)) / h``; meant for the end-effector marker, so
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
    restarts the filter (counted). With a ``domain`` (the controller's virtual camera) the
    estimate never leaves the points eqs. 8-13 can map (:func:`virtual_camera.in_domain`):
    a stereo pair outside it starts nothing (dropped), a correction that would move the
    estimate out of it is rejected like a gated one, and a prediction that leaves it loses
    the lock (re-initialisation). No output is ever NaN.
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
        params: es.EstimatorParams | None = None,
    ):
        """Arguments as :class:`~stereo_vs.control.estimator_step.EstimatorParams` (or pass
        ``params`` itself):

        Args:
            rig_estimated: the controller's (coarse) stereo calibration.
            marker: one of :data:`measurement.MARKERS`; names the input port.
            period_s: filter period [s].
            q_jerk: white-jerk spectral density of the motion model [m^2/s^5].
            pixel_std_px: measurement noise std per pixel coordinate [px] (tracker noise
                plus the calibration's inconsistency).
            gate_probability: chi-square gate probability (0, 1).
            history_s: length of the history kept to apply delayed measurements [s].
            use_encoders: declare ``p_BP``, ``v_BP``, ``R_ClB`` and predict with them.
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
        if params is None:
            params = es.EstimatorParams(
                rig_estimated, marker, float(period_s), float(q_jerk), float(pixel_std_px),
                float(gate_probability), float(history_s), bool(use_encoders),
                float(stale_after_s), int(max_consecutive_rejections),
                encoder_model if encoder_model is not None else ekf.EncoderModel(),
                float(initial_velocity_std), float(initial_acceleration_std),
                float(coast_after_s), (float(coast_rate_stds[0]), float(coast_rate_stds[1])),
                float(max_pair_skew_s),
            )
        self._params = params
        self.set_name(f"visual_state_estimator_{params.marker}")
        self._pixels_port = self.DeclareVectorInputPort(measurement.port_name(params.marker), 8)
        if params.use_encoders:
            self._p_B_port = self.DeclareVectorInputPort("p_BP", 3)
            self._v_B_port = self.DeclareVectorInputPort("v_BP", 3)
            self._R_ClB_port = self.DeclareVectorInputPort("R_ClB", 9)
        self._groups = {name: self.DeclareDiscreteState(value)
                        for name, value in es.initial_state(params).items()}
        self.DeclarePeriodicDiscreteUpdateEvent(params.period_s, 0.0, self._update)
        for name in ("p_Cl", "v_Cl", "a_Cl", "estimate_status"):
            self.DeclareStateOutputPort(name, self._groups[name])

    @property
    def params(self) -> es.EstimatorParams:
        return self._params

    @property
    def period_s(self) -> float:
        return self._params.period_s

    @property
    def history_slots(self) -> int:
        return self._params.slots

    def _update(self, context, discrete_state):
        encoders = None
        if self._params.use_encoders:
            encoders = es.checked_encoders(self._p_B_port.Eval(context),
                                           self._v_B_port.Eval(context),
                                           self._R_ClB_port.Eval(context))
        state = {name: discrete_state.get_mutable_value(i)
                 for name, i in self._groups.items()}
        es.step(self._params, state, self._pixels_port.Eval(context), encoders,
                context.get_time())
