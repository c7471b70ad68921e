# The paper's Section III-F task within the TX90's limits.
#
# Placement (benchmarks/circle_torques.py, stereo_vs/analysis/circle.py): base_link at
# (0, -0.25, 0.2) m, yaw -90 deg, wrist held at (0, 33.8, 0) deg; over the whole circle q3 stays
# in [78.6, 133.3] deg (>= 78 deg from the elbow singularity q3 = 0), every joint >= 11.7 deg
# inside its limits, the wrist centre >= 0.35 m from the J1 axis line (shoulder singularity).
# Speed: the paper's w = 10 rad/s needs [935, 573, 181] N m on J1-J3 (2.9x, 1.8x, 2.4x the
# limits). The fastest w whose true-model torques stay within 80 % of every limit (headroom
# for feedback) and joint speeds within 80 % is 3.67 rad/s; this scenario uses 3.5 rad/s
# (0.7 m/s along the circle).
name: tx90_circle
description: |
  Paper III-F circle (r = 0.2 m, z = 0.5 m) at w = 3.5 rad/s, the fastest within the TX90's limits, rig extrinsics changed at t = 4 s and 7 s.
  Controller knowledge: focal +5 %, principal point +5 px, prior R_Cl^b off by 10 deg, Theta_hat(0) from a +30 % mass model.
seed: 1
duration_s: 10.0
robot:
  base_position: [0.0, -0.25, 0.2]
  base_yaw_deg: -90.0
  q_initial_deg: [-8.2, 27.3, 133.3, 0.0, 33.8, 0.0]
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
    omega: 3.5
    ramp_s: 1.0
# Cameras (benchmarks/tuning.py): the depth noise of the stereo pair, not the gains, limited the
# previous setup (640x480, f = 600 px, 0.3 m baseline at 1.7 m: ~7 mm depth noise per frame for
# 0.3 px pixel noise, about 10x the lateral noise). Now a common industrial pair: 5 MP
# 2448x2048 cameras (3.45 um pixels, e.g. Sony IMX250 class) with 6.9 mm lenses, f = 2000 px
# (63 x 54 deg field of view), on a 0.5 m bar, each toed in 10 deg so the optical axes cross
# near the circle, the rig 1.3 m from the circle centre: depth noise Z^2 sqrt(2) 0.3 px / (f b)
# = 0.7 mm per frame at 1.3 m. The rig poses are the previous ones moved towards their look-at
# points (distance x 0.77), so both rig moves turn the rig by the same angles as before.
# Every marker position of the run stays >= 800 px inside both images in all three poses.
cameras:
  baseline_m: 0.5
  vergence_deg: 10.0
  left: {fx: 2000.0, fy: 2000.0, cx: 1224.0, cy: 1024.0, width: 2448, height: 2048}
  right: {fx: 2000.0, fy: 2000.0, cx: 1224.0, cy: 1024.0, width: 2448, height: 2048}
  rig_poses:
    - time_s: 0.0
      position: [1.08, -1.42, 0.88]
      look_at: [0.0, -0.8, 0.5]
    # t = 4 s: the rig is moved about 0.12 m and turned (about 10 deg).
    - time_s: 4.0
      position: [1.15, -1.25, 0.92]
      look_at: [0.0, -0.85, 0.45]
      roll_deg: 4.0
    # t = 7 s: moved again, to the other side of the first pose.
    - time_s: 7.0
      position: [0.98, -1.60, 0.86]
      look_at: [0.05, -0.75, 0.55]
      roll_deg: -3.0
# Gains and estimation (benchmarks/tuning.py; results in benchmarks/results/tuning.json):
# the target EKF's q_jerk sets the trade between its lag on the circle (noise-free, the lag
# alone costs 7 mm at q_jerk 50 with the old gains) and the 30 ms jumps of its velocity and
# acceleration, which the feed-forward passes to the torque (J1 jumps of ~150 N m per frame)
# and which saturate the drives near the circle's 80 % torque peaks; 50 is the best trade
# with Kp = 30. Kp 12 -> 30 halves the loop error; K1 4 -> 8: the last-2-s RMS over seeds 1-3
# is 3.2, 2.7, 3.3 mm against 3.9, 3.4, 4.5 mm (saturated ticks 14 % against 12 %); K2,
# kappa, Kd: no clear gain. A larger EKF pixel std (1 px) with Kp 45 wins on the short run
# but lets jumped frames through the gate at a rig move (195 mm peak, seed 1).
# No target-acceleration feed-forward: with K1 8 the last-2-s RMS over seeds 1-3 is 3.1, 2.4,
# 3.1 mm against 3.2, 2.7, 3.3 mm with it, and 11.5 % saturated ticks against 14 %: the
# EKF's acceleration jumps cost more torque than the lag they remove at w = 3.5.
# gate 0.99 (was 0.999): at a rig move both EKFs now reject 5 jumped frames in a row and
# re-initialise together; with 0.999 the target EKF accepted a jumped frame after its
# covariance grew, diverged (273 mm) and the arm saturated (193 mm peak, now 14 mm).
# orientation_min_spread_m 0.01: the Kabsch fit after a rig move is accepted from a shorter arc;
# best RMS in each of the three segments over seeds 1-3 (with K1 4; 0.02 was worst).
controller:
  q_wrist_deg: [0.0, 33.8, 0.0]
  gains:
    Kp: [30.0, 30.0, 30.0]
    K1: [8.0, 8.0, 8.0]
    K2: [10.0, 10.0, 10.0]
    desired_acceleration_feedforward: false
    # Beside the faithful law (docs/tuning.md, "Reference limits"): |S_q| <= 0.5 rad/s per
    # joint, the eq. (20) integrals held while it binds. Seeds 1-3: steady 2.25 / 1.82 /
    # 2.31 mm either way; recovery after the rig moves 0.73 / 0.77 / 0.76 s against
    # 0.98 / 0.98 / 1.06 s; saturated ticks 8.4-8.8 % against 8.9-9.6 %.
    reference_speed_error_limit_rad_s: 0.5
  estimation:
    ekf_q_jerk: 50.0
    ekf_gate_probability: 0.99
    orientation_min_spread_m: 0.01
    # 10x the estimator's default: the end-effector EKF's encoder prediction then follows
    # the frames faster after a rig move (its R_ClB hat is stale until the refit). Seeds 1-3:
    # steady 2.45 / 2.03 / 2.49 mm (was 3.06 / 2.44 / 3.07), peak after the moves 28.5 / 24.0 /
    # 31.9 mm (was 52.7 at seed 1), recovery 1.10 / 1.03 / 1.11 s (was 1.22).
    ekf_encoder_position_random_walk: 1.0e-3
  supervisor:
    hold_on_rig_moved: false
  virtual_camera:
    workspace_min_V: [-0.6, -0.6, 0.9]
    workspace_max_V: [0.6, 0.6, 2.8]
evaluation:
  window_s: 2.0
  perturbation_times_s: [4.0, 7.0]
