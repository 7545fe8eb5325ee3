"""
CRTK values derived from one configuration's results (pure; no rclpy).

``measured_cv`` (the EE twist) and ``body/jacobian`` (the EE Jacobian in the EE frame's
axes), from the core's EE-point Jacobian in base axes (``spatial/jacobian``, dVRK's naming).
Rows of every Jacobian: [vx vy vz wx wy wz]; columns: the six joints.
"""

import numpy as np


def ee_twist_base(jacobian_ee_base, qd) -> np.ndarray:
    """Return the EE twist [vx vy vz (m/s) wx wy wz (rad/s)] in base axes: J qd."""
    return np.asarray(jacobian_ee_base, dtype=float) @ np.asarray(qd, dtype=float)


def body_jacobian(R_base_ee, jacobian_ee_base) -> np.ndarray:
    """
    Return the EE-point Jacobian with both row blocks in the EE frame's axes.

    The velocity of the same point and the angular velocity, seen in the EE frame:
    [R^T Jv; R^T Jw] with R = R_base_ee.
    """
    Rt = np.asarray(R_base_ee, dtype=float).T
    J = np.asarray(jacobian_ee_base, dtype=float)
    return np.vstack((Rt @ J[:3], Rt @ J[3:]))
