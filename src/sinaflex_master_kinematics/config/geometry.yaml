# Geometry of the Sinaflex master handles (see docs/kinematics.md for every frame and sign).
# Lengths in metres [m], angles in radians [rad]. Loading validates every key: unknown or
# missing keys, non-positive lengths and min >= max are errors that name the key.
#
# The kinematic chain is that of the RIGHT handle; a handle with `mirrored: true` is its mirror
# image through the base frame's y-z plane (x -> -x), for the same joint values.
format_version: 1

links:
  # Intersection of the theta1 and theta2 axes (the shoulder) in the base frame [m]
  # (right handle; a mirrored handle uses the mirror image of this point).
  shoulder_offset_m: [-0.25, 0.0, 0.0]
  upper_arm_length_m: 0.1758     # L1: shoulder (theta2 axis) to elbow [m]
  forearm_length_m: 0.1414       # L2: elbow to the gimbal mount ee1 along the last link [m]
  rcm_offset_m: 0.0500           # ee1 to the RCM along the extension of the last link [m]
  r_ee_m: 0.1468                 # RCM to the end-effector point along the handle axis [m]

# Constant mounting rotation ee1_R_0g of the gimbal base frame 0g in ee1 (paper eq 3),
# a proper rotation matrix, rows listed top to bottom.
mounting:
  ee1_R_0g:
    - [1.0, 0.0, 0.0]
    - [0.0, 1.0, 0.0]
    - [0.0, 0.0, 1.0]

# Joint limits [rad] as [min, max]; min < max.
joint_limits_rad:
  theta1: [-0.5760, 0.5760]
  theta2: [-0.8588, 1.3669]
  theta3: [0.1129, 1.0581]
  yaw: [-0.2613, 0.2613]
  pitch: [-0.1255, 1.3404]
  roll: [-3.14159, 3.14159]
  gripper: [0.0, 0.60]

# Collision / interference rule of the semi-parallelogram: the links may not fold onto each
# other, so theta2 - theta3 must lie in this range [rad] (the parallelogram is degenerate,
# and the arm singular, at theta2 - theta3 = +-pi/2).
interference:
  theta2_minus_theta3_rad: [-1.9669, 0.7311]

# Driver readings to joint angles: joint_rad = sign * (raw_rad - zero_offset_rad) / ratio.
# ratio = raw turns per joint turn (capstan/gear), sign = +1 or -1, zero_offset_rad = the raw
# reading at the joint's kinematic zero.
transmissions:
  motor:
    theta1: {ratio: 1.0, sign: 1, zero_offset_rad: 0.0}
    theta2: {ratio: 1.0, sign: 1, zero_offset_rad: 0.0}
    theta3: {ratio: 1.0, sign: 1, zero_offset_rad: 0.0}
  encoder:
    yaw: {ratio: 1.0, sign: 1, zero_offset_rad: 0.0}
    pitch: {ratio: 1.0, sign: 1, zero_offset_rad: 0.0}
    roll: {ratio: 1.0, sign: 1, zero_offset_rad: 0.0}
    gripper: {ratio: 1.0, sign: 1, zero_offset_rad: 0.0}

# Which handles exist and whether each is the mirror image of the right-handed chain.
handles:
  right: {mirrored: false}
  left: {mirrored: true}
