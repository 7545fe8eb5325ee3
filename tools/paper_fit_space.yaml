# Design space of tools/tune_geometry.py: the unknowns the paper does not give, searched so that
# the default sweep reproduces its workspace (objective paper_match; docs/workspace.md).
parameters:
  links.upper_arm_length_m: [0.12, 0.26]
  links.forearm_length_m: [0.09, 0.20]
  links.r_ee_m: [0.05, 0.16]
  joint_limits_rad.theta1.1: [0.3, 0.9]
  joint_limits_rad.yaw.1: [0.1, 0.6]
  joint_limits_rad.pitch.1: [1.0, 1.5]
constraints:
  min_points: 400000
objectives: [paper_match]
