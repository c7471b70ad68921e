# The paper's Section III-F task as printed: w = 10 rad/s (2 m/s along the circle).
# The TX90 cannot do it: the true-model inverse dynamics need [935, 573, 181] N m peak on
# J1-J3 against limits of [318, 325, 76] N m (benchmarks/circle_torques.py). This scenario
# therefore keeps the paper's w with the torque limits LIFTED (the robot's drives and the
# controller's saturation), and metrics.json reports max_torque_fraction against the real
# limits so the excess is visible. Same placement and perturbations as tx90_circle.
name: paper_circle
description: |
  Paper III-F as printed, w = 10 rad/s, TORQUE LIMITS LIFTED (the TX90 would need up to 2.9x its limits); rig extrinsics changed at t = 4 s and 7 s.
seed: 1
duration_s: 10.0
robot:
  base_position: [0.0, -0.25, 0.2]
  base_yaw_deg: -90.0
  q_initial_deg: [-8.2, 27.3, 133.3, 0.0, 33.8, 0.0]
  torque_limits_lifted: true
table:
  center_xy: [0.0, -0.55]
  size_xy: [1.2, 1.4]
  top_z: 0.2
target:
  kind: circle
  start_time_s: 0.5
  circle:
    center: [0.0, -0.8, 0.5]
    radius: 0.2
    omega: 10.0
    ramp_s: 1.0
# Cameras and rig poses as in tx90_circle (see its comment and benchmarks/tuning.py).
cameras:
  baseline_m: 0.5
  vergence_deg: 10.0
  left: {fx: 2000.0, fy: 2000.0, cx: 1224.0, cy: 1024.0, width: 2448, height: 2048}
  right: {fx: 2000.0, fy: 2000.0, cx: 1224.0, cy: 1024.0, width: 2448, height: 2048}
  rig_poses:
    - time_s: 0.0
      position: [1.08, -1.42, 0.88]
      look_at: [0.0, -0.8, 0.5]
    - time_s: 4.0
      position: [1.15, -1.25, 0.92]
      look_at: [0.0, -0.85, 0.45]
      roll_deg: 4.0
    - time_s: 7.0
      position: [0.98, -1.60, 0.86]
      look_at: [0.05, -0.75, 0.55]
      roll_deg: -3.0
# Gains and estimation as tx90_circle except K1 = 4, the acceleration feed-forward kept (at
# w = 10 the target's 20 m/s^2 cannot be left to the feedback) and q_jerk: the jerk r w^3 is
# 200 m/s^3 (23x tx90_circle's), and the target EKF's lag needs a faster filter: with the plant's
# effort clamp lifted by a patch (benchmarks/tuning.py, stage patches), the task RMS before
# the first rig move is 123 mm at q_jerk 50, 10 mm at 1000, 7 mm at 5000.
controller:
  q_wrist_deg: [0.0, 33.8, 0.0]
  gains:
    Kp: [30.0, 30.0, 30.0]
    K1: [4.0, 4.0, 4.0]
    K2: [10.0, 10.0, 10.0]
  estimation:
    ekf_q_jerk: 5000.0
    ekf_gate_probability: 0.99
    orientation_min_spread_m: 0.01
  supervisor:
    hold_on_rig_moved: false
  virtual_camera:
    workspace_min_V: [-0.6, -0.6, 0.9]
    workspace_max_V: [0.6, 0.6, 2.8]
evaluation:
  window_s: 2.0
  perturbation_times_s: [4.0, 7.0]
