# Every option away from its default at least once, so CI proves each one builds and runs
# (0.1 s through the CLI's override path). Not a tuned task: see tx90_circle for that.
name: all_options
description: Exercises every scenario option (continuous plant, latency, dropouts, distortion, vergence, waypoints, occlusions, explicit virtual camera, no adaptation, ...).
seed: 7
duration_s: 2.0
log_period_s: 0.005
robot:
  base_position: [0.0, -0.25, 0.2]
  base_yaw_deg: -90.0
  q_initial_deg: [-8.2, 27.3, 133.3, 0.0, 33.8, 0.0]
  time_step: 0.0            # continuous plant (error-controlled integrator)
  coulomb_friction: false
  torque_limits_lifted: true
table:
  enabled: false
  center_xy: [0.0, -0.6]
  size_xy: [1.0, 1.0]
  thickness: 0.04
  top_z: 0.15
target:
  kind: waypoints
  start_time_s: 0.2
  static_position: [0.0, -0.7, 0.5]
  cube_size_m: 0.06
  waypoints:
    - {time_s: 0.0, position: [0.0, -0.6, 0.5]}
    - {time_s: 1.0, position: [0.1, -0.8, 0.55]}
    - {time_s: 2.0, position: [-0.1, -0.8, 0.45]}
  circle: {center: [0.0, -0.8, 0.5], radius: 0.15, omega: 2.0, ramp_s: 0.5}
  random_path: {center: [0.0, -0.8, 0.5], amplitude: [0.1, 0.1, 0.05], max_frequency_hz: 0.2, components: 2}
  occlusions: [[1.2, 1.4]]
cameras:
  kind: pinhole
  end_effector_occlusions: [[1.2, 1.3]]
  period_s: 0.033
  latency_s: 0.01
  pixel_noise_std_px: 0.5
  dropout_probability: 0.05
  left: {fx: 800.0, fy: 800.0, cx: 400.0, cy: 300.0, width: 800, height: 600, k1: -0.05, k2: 0.01}
  right: {fx: 810.0, fy: 805.0, cx: 395.0, cy: 305.0, width: 800, height: 600, k1: -0.04, k2: 0.0}
  baseline_m: 0.4
  vergence_deg: 2.0
  rig_poses:
    - {time_s: 0.0, position: [1.4, -1.6, 1.0], look_at: [0.0, -0.8, 0.5]}
    - {time_s: 1.5, position: [1.45, -1.4, 1.0], look_at: [0.0, -0.8, 0.5], roll_deg: 3.0, transition_s: 0.3}
controller:
  build: diagram  # away from the default (fused); the same torques either way
  period_s: 0.001
  q_wrist_deg: [0.0, 33.8, 0.0]
  knowledge:
    focal_error_fraction: -0.03
    principal_point_offset_px: [-4.0, 3.0]
    baseline_error_fraction: 0.02
    prior_rotation_error_deg: 5.0
    prior_rotation_axis: [0.0, 0.0, 1.0]
    mass_scale: 0.8
  virtual_camera:
    auto: false
    workspace_min_V: [-0.6, -0.6, 0.9]
    workspace_max_V: [0.6, 0.6, 2.8]
    R_VCl_rpy_deg: [0.0, 0.0, 5.0]
    lam: 2.0
    o11: 0.0
    o21: 0.0
    o22: 1.85
    fb: 300.0
    cx: 320.0
    cy: 240.0
  gains:
    adapt: false
    desired_acceleration_feedforward: false
    Gamma: 0.01
    smooth_restart: true
    resume_blend_s: 0.2
    hold_stiffness: [100.0, 100.0, 50.0]
    adaptation_time_constant_s: 0.3
    reference_speed_error_limit_rad_s: 2.0
    reference_acceleration_limit_rad_s2: 500.0
  estimation:
    ekf_q_jerk: 20.0
    ekf_pixel_std_px: 0.7
    ekf_pixel_std_per_noise_px: 2.0
    ekf_gate_probability: 0.995
    ekf_reinit_keeps_rates: true
    ekf_encoder_prediction: residual
    orientation_window: 40
    orientation_min_spread_m: 0.03
    orientation_residual_jump_m: 0.04
    orientation_jumps_to_restart: 4
    orientation_history_s: 0.1
    orientation_jump_test: absolute
    orientation_jump_level_ratio: 5.0
  supervisor:
    target_lost_after_s: 0.1
    marker_lost_after_s: 0.2
    hold_on_rig_moved: false
    target_settle_s: 0.05
    rig_moved_max_hold_s: 1.0
    identify_before_first_fit: false
    identify_min_points: 15
    identify_max_s: 2.0
    identify_amplitude_deg: [6.0, 5.0, 8.0]
    identify_frequency_hz: [0.7, 0.9, 1.1]
    identify_stiffness: [2500.0, 2500.0, 800.0]
    identify_damping: [250.0, 250.0, 50.0]
    identify_away_from_limits: false
    identify_limit_clearance_deg: 10.0
    identify_spread_margin: 0.0
evaluation:
  window_s: 0.5
  perturbation_times_s: [1.5]
  converged_task_error_mm: 20.0
