# tx90_circle with an unknown payload gripped mid-run, for the adaptive law (issue 11 item 5).
#
# Everything as in tx90_circle (placement, speed, cameras, gains; see its comments) except:
# - a 5 kg payload (robot.payload_*) on the TRUE arm only, attached at t = 5 s;
# - the rig does not move: the 4 s and 7 s rig moves of tx90_circle would overlap the payload's
#   transient (the 4 s move recovers in about 1.1 s, the 7 s move lands 2 s after the attach),
#   so the peak and the steady error after the attach would mix two causes. With the rig fixed,
#   every difference between adaptive and adapt=false runs is the payload's.
# Adaptation (docs/tuning.md, "Adaptation gain"): the shipped Gamma 0.02 gives the gravity
# parameters a 45 s time constant, and here the payload adds only 14 / 4.5 N m on J2 / J3 (the
# forearm is folded up), which the reference's integrals absorb: adaptive and adapt=false agree
# to 0.03 mm. With K1 = K2 = 0 and controller.gains.adaptation_time_constant_s=0.02 the
# adaptive law lowers the steady error 1.19-1.24x (seeds 1-3); with the integrals on, a fast
# Gamma only adds torque noise, so this file keeps the shipped gains.
name: tx90_payload
description: |
  tx90_circle (r = 0.2 m, w = 3.5 rad/s) with a 5 kg payload gripped at t = 5 s on the true arm (unknown to the controller); the rig does not move.
  Controller knowledge: focal +5 %, principal point +5 px, prior R_Cl^b off by 10 deg, Theta_hat(0) from a +30 % mass model.
seed: 1
duration_s: 10.0
robot:
  base_position: [0.0, -0.25, 0.2]
  base_yaw_deg: -90.0
  q_initial_deg: [-8.2, 27.3, 133.3, 0.0, 33.8, 0.0]
  # The unknown payload: 5 kg, its centre of mass 0.1 m out along the tool axis, gripped at
  # t = 5 s (the TX90's rated load is 6 kg). The controller's model never sees it.
  payload_kg: 5.0
  payload_com_m: [0.0, 0.0, 0.1]
  payload_attach_time_s: 5.0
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
# = 0.7 mm per frame at 1.3 m. The rig stays in tx90_circle's first pose for the whole run.
cameras:
  baseline_m: 0.5
  vergence_deg: 10.0
  left: {fx: 2000.0, fy: 2000.0, cx: 1224.0, cy: 1024.0, width: 2448, height: 2048}
  right: {fx: 2000.0, fy: 2000.0, cx: 1224.0, cy: 1024.0, width: 2448, height: 2048}
  rig_poses:
    - time_s: 0.0
      position: [1.08, -1.42, 0.88]
      look_at: [0.0, -0.8, 0.5]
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
  # The attach is the perturbation: peak after it, recovery; steady = the last 2 s (8-10 s).
  perturbation_times_s: [5.0]
