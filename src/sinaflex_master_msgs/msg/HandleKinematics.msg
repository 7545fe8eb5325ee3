# Full kinematics of one Sinaflex master handle at one instant.
#
# Frames (see docs/kinematics.md):
#   base  = header.frame_id (default "console_base"): z up, y horizontal from the console
#           towards the surgeon, x = y cross z. Both handles share it.
#   rcm   = frame at the remote centre of motion of the handle's gimbal, axes of the handle
#           (z along the handle, towards the point the surgeon holds).
#   ee    = the point the surgeon holds: r_EE along the rcm frame's z axis; same axes as rcm.
# Jacobian layout: 6x6, row-major (index = 6*row + col). Rows [vx vy vz wx wy wz]
#   (linear velocity of the reference point [m/s] then angular velocity [rad/s]);
#   columns [theta1 theta2 theta3 yaw pitch roll] (joint rates [rad/s]).

string JACOBIAN_POINT_RCM = "rcm"
string JACOBIAN_POINT_EE = "ee"

std_msgs/Header header          # stamp of the newer of the two input samples; frame_id = base

string handle                   # "left" or "right"

float64[6] joint_positions      # [rad] theta1 theta2 theta3 yaw pitch roll, after transmissions
float64 gripper_position        # [rad] gripper opening, NaN-free; 0 when the driver sends none

geometry_msgs/Pose rcm_pose     # pose of the rcm frame in the base frame [m]
geometry_msgs/Pose ee_pose      # pose of the ee frame in the base frame [m]

# Paper eq (8): Jacobian of the RCM point, base-frame axes. The upper-right
# 3x3 block is zero (the gimbal does not move the RCM).
float64[36] jacobian            # row-major, see layout above
string jacobian_point           # JACOBIAN_POINT_RCM
string jacobian_frame           # frame whose axes the rows are expressed in (= header.frame_id)

# Jacobian of the EE point (where the hand is), base-frame axes.
float64[36] jacobian_ee         # row-major, same layout

# Dexterity indices of `jacobian` (metres and radians, unless characteristic_length_m != 1:
# then the linear rows were divided by it before the SVD).
float64 characteristic_length_m # [m] 1.0 = plain SI units
float64 sigma_min               # smallest singular value [mixed units]
float64 sigma_max               # largest singular value [mixed units]
float64 condition_number        # sigma_max / sigma_min (paper I1), +inf at a singularity
float64 manipulability          # 1 / condition_number (paper I2) in [0, 1]
float64 yoshikawa               # sqrt(det(J J^T)) [m^3/rad^3 ... mixed units]
float64 translational_inverse_condition  # 1/cond of the linear rows (J_v), unit-free, [0, 1]
float64 rotational_inverse_condition     # 1/cond of the angular rows (J_w), unit-free, [0, 1]

# Validity flags.
bool within_limits              # all seven joints inside the geometry's joint limits
bool interference_free          # the parallelogram's theta2-theta3 rule holds
# The index the node watches (parameter singularity_index, default translational:
# translational_inverse_condition) dropped below singularity_enter_threshold (default 0.10)
# and has not yet risen above singularity_leave_threshold (default 0.15).
bool near_singular
