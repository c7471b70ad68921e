"""The deployable ``controller``: stereo pixels + joint state in, joint torques out.

It holds its own beliefs, configured in the scenario as explicit errors against the truth:
coarse intrinsics, a prior R_Cl^b off by some degrees, Theta_hat(0) from a nominal model with a
mass error. Nothing here reads the simulator's truth; the same System is wired to the
hardware (``hardware_interface``) with the same port names.

Three stages: :func:`controller_elements` (the scenario -> every paper element's parameters,
the element list), then one of two builds (``controller.build``, docs/architecture.md
"Builds"): :func:`build_diagram`, one LeafSystem shell per element wired by signal name (one
name per signal: ``p_BP``, ``Jq_BP``, ``R_ClB``, ...), or
:class:`~stereo_vs.systems.fused_controller.FusedController`, one LeafSystem calling the same
steps. Both export the same ports (``constraint_status`` too when the constraint forces are
enabled) and command bit-identical torques.

.. pydrake_system::

    name: controller
    input_ports:
    - tx90.position_measured
    - tx90.velocity_measured
    - target_stereo_pixels
    - end_effector_stereo_pixels
    output_ports:
    - tx90.torque_commanded
    - X_s
    - X_s_desired
    - S_s_delta
    - mode
    - R_ClB
    - orientation_status
    - torque_status
    - Theta_hat
    - target_estimate_status
    - end_effector_estimate_status
    - constraint_status (constraints enabled only)

Signal flow (Fig. 4 of the paper; every system runs at ``controller.period_s``)::

    pixels -> VisualStateEstimator (EKF, x2) -> VirtualCompositeCamera (x2): X_s, X_s_desired
    pixels -> StereoTriangulator -> OrientationEstimator (Kabsch) -> R_ClB
    q, v -> EndEffectorKinematics (nominal model) -> J(q), Jdot(q)
    VisualJacobian: J_s = J_img J(q) -> SlidingModeReference (eqs. 19-25): qr', qr'', S_q
    AdaptiveRegressorController (eqs. 26-27) + WristHold -> TorqueOutput (limits) -> tau
    Supervisor: tracking / hold (target lost, marker lost, rig moved)
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer

from stereo_vs import measurement
from stereo_vs.control import adaptive as adaptive_law
from stereo_vs.control import (
    classical_step,
    estimator_step,
    identification,
    reference_step,
    servo_step,
    supervisor_step,
)
from stereo_vs.control.ekf import EncoderModel
from stereo_vs.control.identification import IdentificationParams
from stereo_vs.rig import base_pose, intrinsics_from_config, rig_extrinsics
from stereo_vs.robot import regressor as robot_regressor
from stereo_vs.robot import tx90
from stereo_vs.robot.controller_scene import (
    make_controller_scene,
    obstacles_in_base,
    table_in_base,
)
from stereo_vs.scenario import CONTROLLER_BUILDS, Scenario, ScenarioError
from stereo_vs.systems.adaptive_controller import AdaptiveRegressorController
from stereo_vs.systems.classical_reference import ClassicalReference
from stereo_vs.systems.constraint_forces import ConstraintEvaluator, ConstraintForces
from stereo_vs.systems.elements import ControllerElements
from stereo_vs.systems.end_effector_kinematics import EndEffectorKinematics, MarkerKinematics
from stereo_vs.systems.fused_controller import FusedController
from stereo_vs.systems.orientation_estimator import OrientationEstimator
from stereo_vs.systems.sliding_mode_reference import SlidingModeReference
from stereo_vs.systems.supervisor import Supervisor
from stereo_vs.systems.target_offset import TargetOffset
from stereo_vs.systems.torque_output import TorqueOutput
from stereo_vs.systems.triangulator import StereoTriangulator
from stereo_vs.systems.virtual_camera import VirtualCompositeCamera
from stereo_vs.systems.visual_jacobian import VisualJacobian
from stereo_vs.systems.visual_state_estimator import VisualStateEstimator
from stereo_vs.systems.wrist_hold import WristHold
from stereo_vs.trajectories import look_at_rotation
from stereo_vs.vision import orientation_step
from stereo_vs.vision import virtual_camera as vc
from stereo_vs.vision.projection import PinholeIntrinsics, StereoRig


def coarse_intrinsics(true: PinholeIntrinsics, focal_error: float, offset_px) -> PinholeIntrinsics:
    """The controller's belief: focal lengths scaled by (1 + error), principal point offset."""
    return dataclasses.replace(
        true,
        fx=true.fx * (1.0 + focal_error),
        fy=true.fy * (1.0 + focal_error),
        cx=true.cx + offset_px[0],
        cy=true.cy + offset_px[1],
    )


def estimated_rig(scenario: Scenario) -> StereoRig:
    """The coarsely calibrated stereo rig the controller triangulates with."""
    c, k = scenario.cameras, scenario.controller.knowledge
    R_CrCl, p_CrCl = rig_extrinsics(c.baseline_m * (1.0 + k.baseline_error_fraction),
                                    c.vergence_deg)
    return StereoRig(
        coarse_intrinsics(intrinsics_from_config(c.left), k.focal_error_fraction,
                          k.principal_point_offset_px),
        coarse_intrinsics(intrinsics_from_config(c.right), k.focal_error_fraction,
                          k.principal_point_offset_px),
        R_CrCl, p_CrCl,
    )


def prior_R_ClB(scenario: Scenario) -> np.ndarray:
    """The prior R_Cl^b: the initial true rig orientation rotated by the configured error."""
    pose = scenario.cameras.rig_poses[0]
    R_WCl = look_at_rotation(pose.position, pose.look_at, pose.roll_deg)
    R_ClB = R_WCl.T @ base_pose(scenario).rotation().matrix()
    k = scenario.controller.knowledge
    axis = np.asarray(k.prior_rotation_axis, float)
    axis = axis / np.linalg.norm(axis)
    R_err = AngleAxis(np.radians(k.prior_rotation_error_deg), axis).rotation()
    return R_err @ R_ClB


def ekf_pixel_std_px(scenario: Scenario) -> float:
    """The EKFs' measurement noise [px]: ``ekf_pixel_std_px``, raised to
    ``ekf_pixel_std_per_noise_px`` times the cameras' noise figure (docs/tuning.md)."""
    e = scenario.controller.estimation
    return max(e.ekf_pixel_std_px,
               e.ekf_pixel_std_per_noise_px * scenario.cameras.pixel_noise_std_px)


def ekf_history_s(scenario: Scenario) -> float:
    """How far back [s] the EKFs keep their ``(t, x, P)`` ring buffer:
    ``controller.estimation.ekf_history_s``, or (0) what it must cover, derived.

    A frame exposed at t_c is published ``cameras.latency_s`` later and read on the next
    controller tick, so it is applied ``latency_s + controller.period_s`` after its capture
    time (a stereo pair is two such frames). The margin, one camera period and one more
    tick, covers a frame that reaches the controller late, as from a real tracker that
    processes one frame while the next is exposed (``deploy``); a frame older than the
    history is dropped and counted (``estimate_status``'s ``dropped_count``).
    """
    c, h = scenario.cameras, scenario.controller.period_s
    explicit = scenario.controller.estimation.ekf_history_s
    if explicit == 0.0:
        return c.latency_s + c.period_s + 2.0 * h
    if explicit < h:
        raise ScenarioError(f"controller.estimation.ekf_history_s = {explicit}: 0 (derived) "
                            f"or at least controller.period_s = {h} s")
    return explicit


def virtual_camera(scenario: Scenario) -> vc.VirtualCamera:
    """The user-defined virtual composite camera, checked against its workspace box.

    Raises ``ScenarioError`` (from ``vc.UnsafeVirtualCameraError``) when the design meets a
    singular or zero-depth plane inside the box (Remark 1, docs/method.md, note 4).
    """
    v = scenario.controller.virtual_camera
    R_VCl = RotationMatrix(RollPitchYaw(np.radians(v.R_VCl_rpy_deg))).matrix()
    lo, hi = np.asarray(v.workspace_min_V, float), np.asarray(v.workspace_max_V, float)
    if v.auto:
        camera = vc.propose_virtual_camera(lo, hi, R_VCl=R_VCl)
    else:
        camera = vc.VirtualCamera(v.lam, v.o11, v.o21, v.o22, v.fb, v.cx, v.cy, R_VCl)
    try:
        vc.require_safe_design(camera, lo, hi)
    except vc.UnsafeVirtualCameraError as e:
        raise ScenarioError(f"controller.virtual_camera is unsafe for its workspace: {e}") from e
    return camera


@dataclasses.dataclass
class Controller:
    diagram: object  # the ``controller`` System (a Diagram, or one FusedController)
    plant: object
    camera: vc.VirtualCamera
    rig: StereoRig
    theta_initial: np.ndarray
    elements: ControllerElements | None = None


#: The largest IDENTIFYING amplitude the spread sizing may choose [deg] (the schema's bound on
#: ``identify_amplitude_deg``).
IDENTIFY_MAX_AMPLITUDE_DEG = 45.0
#: ``controller.build`` -> how the element list becomes a System (docs/architecture.md).
BUILDS = CONTROLLER_BUILDS
#: The controller's inputs, in export order.
WIRED_INPUTS = ("tx90.position_measured", "tx90.velocity_measured", "target_stereo_pixels",
                "end_effector_stereo_pixels")


def make_controller(scenario: Scenario, build: str | None = None) -> Controller:
    """The ``controller`` System (ports in this module's docstring), as ``build`` says
    (default ``scenario.controller.build``): ``diagram``, one LeafSystem per element (what
    ``stereo-vs diagram --set controller.build=diagram`` draws); ``fused``, one LeafSystem
    calling the same steps. Fused is the default: the same torques bit for bit, 1.6x less
    CPU per tick than the Diagram and a third of its pydrake calls
    (benchmarks/controller_tick.py, both builds in one run)."""
    build = scenario.controller.build if build is None else build
    if build not in BUILDS:
        raise ScenarioError(f"controller.build must be one of {BUILDS}, got {build!r}")
    elements, plant, theta_initial = controller_elements(scenario)
    if build == "fused":
        system = FusedController(elements)
        system.set_name("controller")
    else:
        system = build_diagram(elements)
    return Controller(system, plant, elements.camera, elements.rig, theta_initial, elements)


def controller_elements(scenario: Scenario):
    """(the element list, the nominal 6-joint plant, Theta_hat(0)): every element's
    parameters from the scenario and the controller's own beliefs."""
    c = scenario.controller
    g, e, s = c.gains, c.estimation, c.supervisor
    h = c.period_s
    # The controller's own nominal model (mass error) in its base frame B.
    plant = tx90.make_tx90_plant(mass_scale=c.knowledge.mass_scale)
    q_wrist = np.radians(c.q_wrist_deg)
    nominal_3dof = tx90.make_tx90_plant(mass_scale=c.knowledge.mass_scale, weld_wrist_at=q_wrist)
    theta_initial = robot_regressor.lumped_parameters(nominal_3dof)
    rig = estimated_rig(scenario)
    camera = virtual_camera(scenario)
    constraints = None
    if c.constraints.enabled:  # obstacles and table in B: the mounting X_WB is calibrated
        X_WB = base_pose(scenario)
        table_B = table_in_base(scenario.table, X_WB) if scenario.table.enabled else None
        constraints = ConstraintEvaluator(
            make_controller_scene(c.knowledge.mass_scale,
                                  obstacles_in_base(scenario.obstacles, X_WB), table_B),
            c.constraints)
    adaptive = servo_step.AdaptiveParams.make(
        robot_regressor.evaluate, theta_initial, np.diag(g.Kd),
        adaptation_gain(scenario) * np.eye(theta_initial.size), np.diag(g.hold_damping), period_s=h,
        adapt=g.adapt and c.method == "paper", resume_blend_s=g.resume_blend_s,
        hold_stiffness=np.diag(g.hold_stiffness),
        identification=identification_params(scenario, plant))
    elements = ControllerElements(
        period_s=h, rig=rig, max_reprojection_error_px=5.0,
        kinematics=MarkerKinematics(plant, plant.GetFrameByName(tx90.MARKER_FRAME),
                                    tx90.p_MarkerFrame_Marker, (0, 1, 2)),
        orientation=orientation_step.OrientationParams(
            e.orientation_window, e.orientation_min_spread_m, e.orientation_residual_jump_m,
            e.orientation_jumps_to_restart, prior_R_ClB(scenario),
            history_size=int(round(e.orientation_history_s / h)),
            jump_test=e.orientation_jump_test,
            jump_level_ratio=e.orientation_jump_level_ratio,
            fit=e.orientation_fit, affine_ridge_m=e.orientation_affine_ridge_m),
        estimators={m: estimator_step.EstimatorParams(
            rig, m, period_s=h, q_jerk=e.ekf_q_jerk, pixel_std_px=ekf_pixel_std_px(scenario),
            gate_probability=e.ekf_gate_probability, history_s=ekf_history_s(scenario),
            use_encoders=(m == "end_effector"),
            encoder_residual=(e.ekf_encoder_prediction == "residual" or (
                e.ekf_encoder_prediction == "verified" and c.orientation == "prior")),
            encoder_model=EncoderModel(position_random_walk=e.ekf_encoder_position_random_walk),
            domain=camera,
            reinit_keeps_rates=e.ekf_reinit_keeps_rates,
            model_error_px=e.ekf_model_error_px,
        ) for m in measurement.MARKERS},
        desired_offset_B=(np.asarray(c.desired_offset_B, float)
                          if np.any(np.asarray(c.desired_offset_B) != 0.0) else None),
        camera=camera,
        supervisor=supervisor_step.SupervisorParams(
            s.target_lost_after_s, s.marker_lost_after_s, hold_on_rig_moved=s.hold_on_rig_moved,
            rig_moved_max_hold_s=s.rig_moved_max_hold_s or np.inf,
            target_settle_s=s.target_settle_s,
            # With the prior R_ClB kept (controller.orientation: prior) no fit ever comes.
            identify_before_first_fit=s.identify_before_first_fit and c.orientation == "online",
            identify_min_points=min(s.identify_min_points, e.orientation_window),
            identify_max_s=s.identify_max_s or np.inf),
        reference=reference_step.ReferenceParams.make(
            np.diag(g.Kp), np.diag(g.K1), np.diag(g.K2), g.kappa, g.mu, period_s=h,
            smooth_restart=g.smooth_restart,
            speed_error_limit=g.reference_speed_error_limit_rad_s or np.inf,
            acceleration_limit=g.reference_acceleration_limit_rad_s2 or np.inf),
        acceleration_feedforward=bool(g.desired_acceleration_feedforward),
        adaptive=adaptive,
        wrist=servo_step.WristParams.make(q_wrist, np.asarray(g.wrist_Kp),
                                          np.asarray(g.wrist_Ki), np.asarray(g.wrist_Kd), h),
        torque_limit=tx90.applied_torque_limit(scenario.robot.torque_limits_lifted),
        constraints=constraints,
        classical=classical_params(scenario, rig),
        orientation_online=c.orientation == "online",
    )
    return elements, plant, theta_initial


def adaptation_gain(scenario: Scenario) -> float:
    """Gamma of eq. (27): ``controller.gains.Gamma``, or from
    ``adaptation_time_constant_s`` about the start posture (docs/tuning.md)."""
    g = scenario.controller.gains
    if g.adaptation_time_constant_s <= 0.0:
        return g.Gamma
    zero = np.zeros(3)
    q0 = np.radians(scenario.robot.q_initial_deg[:3])
    try:
        return adaptive_law.adaptation_gain_for_time_constant(
            robot_regressor.evaluate(q0, zero, zero, zero), g.Kd, g.adaptation_time_constant_s)
    except ValueError as e:
        raise ScenarioError(f"controller.gains.adaptation_time_constant_s: {e}") from e


def identification_params(scenario: Scenario, plant) -> IdentificationParams:
    """The IDENTIFYING excursion (stereo_vs/control/identification.py): the amplitudes as
    given, each joint away from its nearer limit, scaled to the Kabsch fit's spread, on the
    controller's nominal kinematics about the start posture (docs/architecture.md)."""
    c = scenario.controller
    s, e = c.supervisor, c.estimation
    q0 = np.radians(scenario.robot.q_initial_deg[:3])
    lower, upper = tx90.POSITION_LOWER[:3], tx90.POSITION_UPPER[:3]
    direction = (identification.direction_away_from_limits(q0, lower, upper)
                 if s.identify_away_from_limits else np.ones(3))
    p = IdentificationParams(np.radians(s.identify_amplitude_deg), s.identify_frequency_hz,
                             s.identify_stiffness, s.identify_damping, direction)
    if s.identify_spread_margin <= 0.0 or e.orientation_min_spread_m <= 0.0:
        return p
    kinematics = MarkerKinematics(plant, plant.GetFrameByName(tx90.MARKER_FRAME),
                                  tx90.p_MarkerFrame_Marker, (0, 1, 2))
    q_wrist, zero = np.radians(c.q_wrist_deg), np.zeros(6)

    def marker_position(q):
        return kinematics.evaluate(np.concatenate([q, q_wrist]), zero)[:3]

    room = identification.room_rad(q0, lower, upper, direction,
                                   np.radians(s.identify_limit_clearance_deg))
    period = scenario.cameras.period_s
    return identification.amplitude_for_spread(
        p, marker_position, q0, e.orientation_min_spread_m, e.orientation_window * period,
        period, np.minimum(room, np.radians(IDENTIFY_MAX_AMPLITUDE_DEG)),
        margin=s.identify_spread_margin)


def classical_params(scenario: Scenario, rig: StereoRig):
    """``controller.classical`` for ``controller.method`` (None for ``paper``)."""
    c = scenario.controller
    if c.method == "paper":
        return None
    k = c.classical
    return classical_step.ClassicalParams(
        c.method, rig, getattr(k, f"lambda_{c.method}"), np.asarray(k.Kp, float),
        np.asarray(k.Kv, float), period_s=c.period_s,
        acceleration_feedforward=bool(c.gains.desired_acceleration_feedforward),
        reference_error_limit_rad=k.reference_error_limit_rad, pinv_damping=k.pinv_damping,
        broyden_alpha=k.broyden_alpha, broyden_min_step_rad=k.broyden_min_step_rad,
        broyden_max_residual_fraction=k.broyden_max_residual_fraction,
        probe_speed_rad_s=k.probe_speed_rad_s, probe_duration_s=k.probe_duration_s)


def _fields(params, **renamed) -> dict:
    """A params dataclass as its shell's keyword arguments."""
    return {renamed.get(f.name, f.name): getattr(params, f.name)
            for f in dataclasses.fields(params)}


def _add(builder, name, system, signals, prefix="", sources=None):
    """Adds ``system``, connects each of its inputs to the signal of the same name (``prefix``
    first: a marker's own signals; ``sources`` maps an input's name to another signal's), and
    publishes its outputs as signals under ``prefix``."""
    system = builder.AddNamedSystem(name, system)
    for i in range(system.num_input_ports()):
        port = system.get_input_port(i)
        wanted = (sources or {}).get(port.get_name(), port.get_name())
        source = signals.get(prefix + wanted, signals.get(wanted))
        if source is not None:
            builder.Connect(source, port)
    for i in range(system.num_output_ports()):
        signals[prefix + system.get_output_port(i).get_name()] = system.get_output_port(i)
    return system


def build_diagram(e: ControllerElements):
    """The ``diagram`` build: one LeafSystem shell per element, wired by signal name (Fig. 4)."""
    builder, h, signals = DiagramBuilder(), e.period_s, {}
    inputs = {}  # exported input name -> the ports it feeds

    # Sensing: forward kinematics (p_BP, v_BP, Jq_BP, Jqdot_BP), triangulation + Kabsch
    # (eq. 15: R_ClB), the EKFs (Section V-A: <marker>.p_Cl, .v_Cl, .a_Cl).
    kin = _add(builder, "end_effector_kinematics", EndEffectorKinematics(
        e.kinematics.plant, *e.kinematics.point_P_in_B[:2], e.kinematics.servoed), signals)
    tri = _add(builder, "triangulator", StereoTriangulator(
        e.rig, "end_effector", e.max_reprojection_error_px), signals, "triangulated.")
    signals["p_Cl_end_effector"] = signals["triangulated.p_Cl"]
    signals["triangulation_status"] = signals["triangulated.triangulation_status"]
    if e.orientation_online:
        _add(builder, "orientation_estimator",
             OrientationEstimator(**_fields(e.orientation), period_s=h), signals)
    else:  # controller.orientation: prior, no Kabsch updates
        prior = orientation_step.initial_state(e.orientation)
        for name in ("R_ClB", "orientation_status", "A_ClB"):
            signals[name] = _add(builder, f"prior_{name}", ConstantVectorSource(prior[name]),
                                 {}).get_output_port()
    # The visual Jacobian, the end-effector EKF's prediction and the target's standoff use
    # the fit's map A_ClB (R_ClB itself with the rotation fit; stereo_vs.vision.affine_fit).
    uses_map = {"R_ClB": "A_ClB"}
    ekf = {m: _add(builder, f"estimator_{m}", VisualStateEstimator(
        e.rig, m, params=e.estimators[m]), signals, f"{m}.", uses_map)
        for m in measurement.MARKERS}
    for m in measurement.MARKERS:
        signals[f"{m}_estimate_status"] = signals[f"{m}.estimate_status"]
        inputs[measurement.port_name(m)] = [ekf[m].GetInputPort(measurement.port_name(m))]
    inputs["end_effector_stereo_pixels"].append(tri.get_input_port())

    # The 3D visual space (eqs. 2-8) of both markers, the target's standoff, J_s (eqs. 12-13).
    if e.desired_offset_B is not None:
        _add(builder, "target_offset", TargetOffset(e.desired_offset_B), signals, "target.",
             uses_map)
        signals["target.p_Cl"] = signals["target.p_Cl_desired"]
    for m in measurement.MARKERS:
        _add(builder, f"virtual_camera_{m}", VirtualCompositeCamera(e.camera), signals, f"{m}.")
    signals.update({name: signals[f"end_effector.{name}"] for name in ("X_V", "Xdot_V", "X_s",
                                                                       "Xdot_s")})
    signals.update({f"{name}_desired": signals[f"target.{name}"]
                    for name in ("X_s", "Xdot_s", "Xddot_s")})
    if not e.acceleration_feedforward:
        signals["Xddot_s_desired"] = _add(builder, "no_acceleration_feedforward",
                                          ConstantVectorSource(np.zeros(3)), {}).get_output_port()
    _add(builder, "visual_jacobian", VisualJacobian(
        e.camera, n_joints=3, affine=e.orientation.fit == "affine"), signals, sources=uses_map)

    # Servo: the servoed joints, supervisor, sliding-mode reference (eqs. 19-25), adaptive law
    # (eqs. 26-27), wrist hold, constraint forces (Section IV), torque output. The supervisor
    # reads the torque status: added first, wired once the torque output exists.
    for name, split_name, signal in (("q", "q_split", "tx90.position_measured"),
                                     ("qdot", "v_split", "tx90.velocity_measured")):
        split = _add(builder, split_name, Demultiplexer([3, 3]), {})
        signals[name] = split.get_output_port(0)
        inputs.setdefault(signal, []).append(split.get_input_port())
    sup = _add(builder, "supervisor", Supervisor(**_fields(e.supervisor), period_s=h), signals)
    _add(builder, "sliding_mode_reference", SlidingModeReference(**_fields(e.reference)), signals)
    if e.classical is not None:  # its qr_dot, qr_ddot, S_q replace the reference's
        _add(builder, "classical_reference", ClassicalReference(e.classical), signals)
    _add(builder, "adaptive_controller",
                    AdaptiveRegressorController(**_fields(e.adaptive)), signals)
    # The wrist hold and the constraint forces read the whole arm's q, v (exported inputs).
    wrist = builder.AddNamedSystem("wrist_hold",
                                   WristHold(**_fields(e.wrist, joints="joint_indices")))
    signals["tau_wrist"] = wrist.GetOutputPort("tau_wrist")
    if e.constraints is not None:  # unconnected, TorqueOutput reads tau_constraint as zero
        forces = builder.AddNamedSystem("constraint_forces", ConstraintForces(
            None, None, period_s=h, evaluator=e.constraints))
        for name in ("tau_constraint", "constraint_status"):
            signals[name] = forces.GetOutputPort(name)
    _add(builder, "torque_output", TorqueOutput(e.torque_limit, period_s=h), signals)
    builder.Connect(signals["torque_status"], sup.GetInputPort("torque_status"))

    # The deployable interface, then diagnostics for logging.
    inputs["tx90.position_measured"] += [kin.GetInputPort("q"), wrist.GetInputPort("q")]
    inputs["tx90.velocity_measured"] += [kin.GetInputPort("v"), wrist.GetInputPort("qdot")]
    if e.constraints is not None:
        inputs["tx90.position_measured"].append(forces.GetInputPort("q"))
        inputs["tx90.velocity_measured"].append(forces.GetInputPort("v"))
    for name in WIRED_INPUTS:
        index = builder.ExportInput(inputs[name][0], name)
        for port in inputs[name][1:]:
            builder.ConnectInput(index, port)
    exports = ["tx90.torque_commanded", "X_s", "X_s_desired", "S_s_delta", "mode", "R_ClB",
               "orientation_status", "torque_status", "Theta_hat",
               *(f"{m}_estimate_status" for m in measurement.MARKERS)]
    for name in exports + (["constraint_status"] if e.constraints is not None else []):
        builder.ExportOutput(signals[name], name)
    diagram = builder.Build()
    diagram.set_name("controller")
    return diagram
