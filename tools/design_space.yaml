# Design space of `sinaflex-workspace optimize` (docs/scaling.md): which link lengths and joint
# ranges maximise the translational GCI and the envelope, keeping at least the paper's.
parameters:                             # dotted geometry keys (as study --vary) -> [min, max]
  links.upper_arm_length_m: [0.12, 0.26]
  links.forearm_length_m: [0.10, 0.22]
  joint_limits_rad.theta2.1: [0.9, 1.5]   # upper limit of theta2 [rad]
  joint_limits_rad.theta3.0: [0.0, 0.5]   # lower limit of theta3 [rad]
constraints:
  min_envelope_mm: [573.5, 483.5, 559.5]   # the paper's 574 x 484 x 560 mm as it rounds them
  max_total_arm_length_m: 0.42          # L1 + L2 + d_rcm (default design 0.367 m)
  min_points: 400000                    # the interference rule keeps most of the grid
objectives: [translational_gci, envelope_volume_m3]
