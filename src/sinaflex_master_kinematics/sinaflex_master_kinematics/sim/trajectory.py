"""
The simulated console's motion.

A smooth joint trajectory per handle and the raw readings its drivers would report (pure
Python; no rclpy, so the analysis can write sessions offline).

Each joint follows a sum of two sines inside its limits (a Lissajous figure, different per
joint and per handle), so the handle moves smoothly through the workspace. Raw readings go
through the inverse of the geometry's transmissions, as a real driver would report them.
"""

import math

from sinaflex_master_kinematics.core.geometry import ENCODER_JOINTS, MOTOR_JOINTS


def trajectory(geometry, handle: str, t: float):
    """Joint angles [rad] of ``handle`` at time t [s]: dict joint -> value, inside limits."""
    phase = 0.0 if handle == 'right' else 1.3
    out = {}
    for k, joint in enumerate(MOTOR_JOINTS + ENCODER_JOINTS):
        lo, hi = geometry.joint_limits_rad[joint]
        mid, amp = 0.5 * (lo + hi), 0.45 * (hi - lo)
        w1, w2 = 0.21 + 0.07 * k, 0.53 + 0.05 * k
        s = 0.7 * math.sin(w1 * t + phase + k) + 0.3 * math.sin(w2 * t + 2 * k)
        out[joint] = mid + amp * s
    # Keep the parallelogram inside its interference rule (the sum above may not).
    lo, hi = geometry.theta2_minus_theta3_rad
    d = out['theta2'] - out['theta3']
    if not lo <= d <= hi:
        out['theta2'] = out['theta3'] + min(max(d, lo + 1e-6), hi - 1e-6)
        t2lo, t2hi = geometry.joint_limits_rad['theta2']
        out['theta2'] = min(max(out['theta2'], t2lo), t2hi)
    return out


def driver_readings(geometry, handle: str, t: float):
    """
    Return the (motor, encoder) raw readings at time t, as the drivers report them.

    The readings are the trajectory through the inverse of the geometry's transmissions
    (lists in MOTOR_JOINTS and ENCODER_JOINTS order).
    """
    q = trajectory(geometry, handle, t)
    return ([geometry.motor_transmissions[j].to_raw(q[j]) for j in MOTOR_JOINTS],
            [geometry.encoder_transmissions[j].to_raw(q[j]) for j in ENCODER_JOINTS])
