"""sinaflex_master_kinematics.ros."""
