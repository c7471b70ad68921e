# The schema's defaults (stereo_vs/scenario.py) placed so that they make a sane task: the arm
# on tx90_circle's table placement (base_link at (0, -0.25, 0.2) m, yaw -90 deg, wrist held at
# (0, 33.8, 0) deg), starting about 8 cm from a static target, which it reaches and holds.
# Every other field (cameras, knowledge errors, gains, estimation) is at its schema default.
# Measured (3 s, seed 1, stereo-vs simulate defaults), with the start-up identification: it
# moves J1 +22, J2 -16, J3 -27 deg (J3 from 125 down to 96 deg; every joint >= 20 deg inside
# its limits), the marker up to 320 mm from the target, the first fit is valid at 0.8 s
# (R_ClB 1.3 deg off), then the task error is 4-20 mm from 1.1 s on (RMS 11.3 mm over the last
# 2 s: the default 640x480 pair's depth noise; 9.4 mm when it servoed on the prior from the
# start, 10 deg off).
# This scenario must always build and run; CI runs it for 0.1 s through the CLI's override
# path.
name: defaults
description: |
  Schema defaults on tx90_circle's placement: the arm reaches a static target 8 cm away and holds it (3 s); must always build and run.
robot:
  base_position: [0.0, -0.25, 0.2]
  base_yaw_deg: -90.0
  q_initial_deg: [-2.0, 33.0, 125.0, 0.0, 33.8, 0.0]
table:
  center_xy: [0.0, -0.55]
  size_xy: [1.2, 1.4]
  top_z: 0.2
target:
  kind: static
  static_position: [0.05, -0.75, 0.55]
controller:
  q_wrist_deg: [0.0, 33.8, 0.0]
# The start-up identification runs (the schema default): its excursion moves each joint away
# from its nearer limit and is sized to the schema's 0.05 m window spread
# (controller.supervisor.identify_away_from_limits, identify_spread_margin; docs/architecture.md
# "Start-up"). Before those rules it went J3 +10 deg from 125 deg (within 10 deg of the limit)
# and spanned about 3 cm, so the first fit came only after identify_max_s and the shipped file
# turned it off.
