"""On-line estimate of the camera orientation R_Cl^b (paper Section II-E, eq. 15 corrected).

Paper symbols -> code: dataset A (end-effector positions in O_b, from forward kinematics)
-> input ``p_BP``; dataset B (the same points in O_Cl, triangulated) -> input
``p_Cl_end_effector``; ``R_Cl^b`` -> output ``R_ClB`` (``p_Cl = R_ClB p_B + p_ClB``).
The fit is ``stereo_vs.vision.kabsch`` (docs/method.md), the sliding window and the "the rig
moved" detector the pure step :mod:`stereo_vs.vision.orientation_step`; this system declares
the ports and state and calls the step.
"""

from __future__ import annotations

from pydrake.systems.framework import LeafSystem

from stereo_vs.systems import triangulator
from stereo_vs.vision import orientation_step as os_
from stereo_vs.vision.orientation_step import (  # noqa: F401  (the port layout, re-exported)
    STATUS_POINTS,
    STATUS_REASON,
    STATUS_RESIDUAL_RMS_M,
    STATUS_RESTARTS,
    STATUS_SIZE,
    STATUS_VALID,
    OrientationReason,
)


class OrientationEstimator(LeafSystem):
    """Kabsch fit of R_ClB over a sliding window of (p_B, p_Cl) pairs, with restart.

    .. pydrake_system::

        name: OrientationEstimator
        input_ports:
        - p_BP
        - p_Cl_end_effector
        - triangulation_status
        output_ports:
        - R_ClB
        - orientation_status
        - A_ClB

    Inputs: ``p_BP`` (3) [m], the marker in the base B by forward kinematics;
    ``p_Cl_end_effector`` (3) [m] and ``triangulation_status`` (3, the
    :class:`~stereo_vs.systems.triangulator.StereoTriangulator` layout) from the
    triangulator. Outputs (state output ports): ``R_ClB`` (9, row-major), the prior until
    the first accepted fit; ``orientation_status`` (5): ``[valid, residual_rms_m,
    points_in_window, restart_count, reason_code]`` with :class:`OrientationReason` codes;
    ``A_ClB`` (9, row-major), the map the controller uses in place of R_ClB: the Kabsch
    rotation itself with ``fit = "rotation"`` (eq. 15), the affine fit's linear part with
    ``fit = "affine"`` (``R_ClB`` is then its rotation part; see
    :mod:`~stereo_vs.vision.orientation_step`).

    Timing: a periodic discrete update every ``period_s`` (the controller's 1 ms tick, offset
    0: on the same grid as every other controller update, so the Kabsch update never runs in
    a step of its own). It acts only when a new capture appears: a pair is taken when the
    triangulation is valid and its capture time is newer than the last one used. With
    ``history_size`` = 0 (the faithful reading) p_B is read at that tick, the first after
    the frame arrived (capture time + latency + one tick), so the pair is mismatched by that
    delay x marker speed (0.75 mm per ms at 0.75 m/s); with ``history_size`` > 0 p_B is
    recorded every tick and interpolated at the capture time
    (:func:`~stereo_vs.vision.orientation_step.p_B_at`).

    Each new pair is first checked against the current fit (``kabsch.point_residual``). If
    it is off by more than ``residual_jump_m`` (with ``jump_test = "increment"``, also: its
    residual changed by more than that since the last accepted pair, or is above
    ``jump_level_ratio`` times the window's residual level; see
    :mod:`~stereo_vs.vision.orientation_step`) it is set aside (JUMP_SUSPECTED) and not fitted;
    ``jumps_to_restart`` such pairs in a row mean the rig moved: the window restarts from
    them, ``restart_count`` increments and valid drops to 0 until the new window fits. A
    pair that agrees clears the suspects (they were outliers). Otherwise the pair enters a
    ring buffer of ``window_size`` pairs and the window is refitted (eq. 15); with fewer
    than ``min_points`` pairs (TOO_FEW_POINTS) or a refused fit (DEGENERATE: the points do
    not span a plane of spread ``min_spread_m``) the previous estimate and its valid flag
    are kept. All of it lives in the discrete state.
    """

    def __init__(
        self,
        window_size: int = 30,
        min_spread_m: float = 0.02,
        residual_jump_m: float = 0.02,
        jumps_to_restart: int = 3,
        prior_R_ClB=None,
        min_points: int = 6,
        period_s: float = 1e-3,
        history_size: int = 0,
        jump_test: str = "absolute",
        jump_level_ratio: float = 4.0,
        fit: str = "rotation",
        affine_ridge_m: float = 0.01,
    ):
        super().__init__()
        if not period_s > 0.0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self._params = os_.OrientationParams(window_size, min_spread_m, residual_jump_m,
                                             jumps_to_restart, prior_R_ClB, min_points,
                                             history_size, jump_test,
                                             jump_level_ratio, fit, affine_ridge_m)
        self._p_B = self.DeclareVectorInputPort("p_BP", 3)
        self._p_Cl = self.DeclareVectorInputPort("p_Cl_end_effector", 3)
        self._triangulation = self.DeclareVectorInputPort(
            "triangulation_status", triangulator.STATUS_SIZE
        )
        self._groups = {name: self.DeclareDiscreteState(value)
                        for name, value in os_.initial_state(self._params).items()}
        self.DeclareStateOutputPort("R_ClB", self._groups["R_ClB"])
        self.DeclareStateOutputPort("orientation_status", self._groups["orientation_status"])
        self.DeclareStateOutputPort("A_ClB", self._groups["A_ClB"])
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=period_s, offset_sec=0.0, update=self._update
        )

    @property
    def params(self) -> os_.OrientationParams:
        return self._params

    def _update(self, context, discrete_state):
        status = self._triangulation.Eval(context)
        book = context.get_discrete_state(self._groups["book"]).get_value()
        new = os_.is_new_pair({"book": book}, status)
        if not new and self._params.history_size == 0:
            return  # Nothing new: the state is left as it is (and p_B is not evaluated).
        state = {name: discrete_state.get_mutable_value(i)
                 for name, i in self._groups.items()}
        p_B = self._p_B.Eval(context)
        os_.record_kinematics(self._params, state, context.get_time(), p_B)
        if new:
            os_.step(self._params, state, p_B, self._p_Cl.Eval(context), status)
