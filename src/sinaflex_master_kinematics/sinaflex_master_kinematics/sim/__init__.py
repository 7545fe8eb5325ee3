"""sinaflex_master_kinematics.sim: simulated motion, no ROS."""
