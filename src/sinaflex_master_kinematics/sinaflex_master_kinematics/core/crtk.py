"""
The EE twist that H/measured_cv carries, from one configuration's results (pure; no rclpy).

The body Jacobian (H/body/jacobian) is ``core.jacobian.jacobian_in_ee_frame``.
"""

import numpy as np


def ee_twist_base(jacobian_ee_base, qd) -> np.ndarray:
    """Return the EE twist [vx vy vz (m/s) wx wy wz (rad/s)] in base axes: J qd."""
    return np.asarray(jacobian_ee_base, dtype=float) @ np.asarray(qd, dtype=float)
