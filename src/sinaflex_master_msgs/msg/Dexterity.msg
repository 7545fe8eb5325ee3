# Compact live dexterity of one Sinaflex master handle, for monitoring during an operation.
# All indices are unit-free ratios in [0, 1]; 1 = isotropic, 0 = singular.
# Computed from the RCM Jacobian of paper eq (8) in base-frame axes (see HandleKinematics).

std_msgs/Header header          # stamp of the newer input sample; frame_id = base frame
string handle                   # "left" or "right"

float64 manipulability          # 1/cond of the full 6x6 Jacobian (paper I2), lengths in metres
float64 translational_inverse_condition  # 1/cond of the 3x3 linear block J_v
float64 rotational_inverse_condition     # 1/cond of the 3x6 angular block J_w
float64 sigma_min               # smallest singular value of the full Jacobian (singularity distance)

# The index the node watches (parameter singularity_index, default translational:
# translational_inverse_condition) dropped below singularity_enter_threshold (default 0.10)
# and has not yet risen above singularity_leave_threshold (default 0.15).
bool near_singular
bool within_limits              # all joints inside their limits
