"""sinaflex_master_kinematics.core."""
