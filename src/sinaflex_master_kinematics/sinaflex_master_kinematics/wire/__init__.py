"""sinaflex_master_kinematics.wire."""
