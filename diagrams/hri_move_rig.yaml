# Fig. 6 h: the person moves the stereo rig (0.15 m and about 10 deg, over 0.5 s from 2 s)
# while the cube is hidden (1.5-3.5 s).
#
# Shows: the Kabsch residual of the end-effector marker (still visible) jumps, the
# orientation window restarts and the supervisor holds (HOLD_RIG_MOVED). A held arm gives
# the restarted window no spread, so the hold ends after rig_moved_max_hold_s; the arm then
# servoes (when the cube is back) with the last estimate, and that motion refits R_ClB online.
# Numbers (tests/test_hri_behaviours.py; measured on the shared machine): one restart; the
# R_ClB estimate 1.2 deg off the true (moved, by ~10 deg) rig at the end (< 3); TRACKING with
# a valid refit 2.36 s after the move began (< 3; 0.17 s after the cube reappeared, both in
# metrics.json["resumes"]); final task error 6.5 mm. Without the hold limit the arm never
# resumes (the must-fail twin). The detection can fall inside the 0.5 s transition; the
# restarted window then mixes poses and may restart once more.
name: hri_move_rig
description: |
  Rig moved by hand at 2 s (0.5 s transition) while the cube is hidden (1.5-3.5 s): R_ClB re-estimated online, then tracking resumes.
  Pinhole cameras 640x480; the same person-held random path and standoff as hri_target_lost.
seed: 2
duration_s: 5.5
robot:
  base_position: [0.0, -0.25, 0.2]
  base_yaw_deg: -90.0
  q_initial_deg: [-8.2, 27.3, 133.3, 0.0, 33.8, 0.0]
table:
  center_xy: [0.0, -0.55]
  size_xy: [1.2, 1.4]
  top_z: 0.2
target:
  kind: random_path
  random_path:
    center: [0.0, -0.8, 0.45]
    amplitude: [0.2, 0.15, 0.1]
    max_frequency_hz: 0.5
    components: 3
  occlusions: [[1.5, 3.5]]
cameras:
  kind: pinhole
  rig_poses:
    - time_s: 0.0
      position: [1.4, -1.6, 1.0]
      look_at: [0.0, -0.8, 0.5]
    - time_s: 2.0
      position: [1.45, -1.35, 1.05]
      look_at: [0.0, -0.85, 0.45]
      roll_deg: 4.0
      transition_s: 0.5
controller:
  q_wrist_deg: [0.0, 33.8, 0.0]
  desired_offset_B: [-0.1, 0.0, 0.06]
  # Gentler than tx90_circle's (tuned for 5 MP cameras): with 640x480 pixels its gains kept
  # the torque saturated 36 % of the time and changed it by up to 650 N m per tick at camera
  # frames; these hold 10 mm RMS on the random path without saturating (p99 change 76 N m).
  gains:
    Kp: [12.0, 12.0, 12.0]
    K1: [4.0, 4.0, 4.0]
    K2: [2.0, 2.0, 2.0]
    Kd: [200.0, 200.0, 60.0]
    desired_acceleration_feedforward: false
    smooth_restart: true
    resume_blend_s: 0.5
    hold_stiffness: [400.0, 400.0, 300.0]
  estimation:
    ekf_q_jerk: 5.0
    ekf_gate_probability: 0.99
    orientation_min_spread_m: 0.015
    # The faithful Kabsch fit (eq. 15), the re-estimation this scene shows. The affine fit
    # (the schema's default) does not see this rig's slow 0.5 s turn as a move: no restart,
    # steady 15.0 mm against 6.5 mm with the rigid fit (seed 1; docs/tuning.md).
    orientation_fit: rotation
  virtual_camera:
    workspace_min_V: [-0.6, -0.6, 0.9]
    workspace_max_V: [0.6, 0.6, 2.8]
  supervisor:
    # Servo from the start with the prior (a close one here), as these scenes' behaviour
    # tests assume; the default identifies first (docs/architecture.md, "Start-up").
    identify_before_first_fit: false
    target_settle_s: 0.15
    hold_on_rig_moved: true
    rig_moved_max_hold_s: 0.5
  constraints:
    enabled: true
evaluation:
  window_s: 1.0
