"""Forward kinematics of one Sinaflex master handle (pure numpy; never imports rclpy).

Joint vector q = [theta1, theta2, theta3, yaw, pitch, roll] [rad], shape (6,) for one
configuration or (N, 6) for a batch. Every formula below is written once, over the cosines and
sines of the joints, with plain arithmetic; it therefore runs on Python floats (the scalar path:
a 1 kHz callback) and on numpy arrays (the batched path: no Python loop over configurations).

Frames and conventions (docs/kinematics.md derives them):
- base: z up; the handle's theta1 axis is the base z axis through the shoulder.
- eq (1): ``R_base_ee1 = Rz(theta1) Rx(-theta3)``; the last link points along ee1's y axis.
- corrected eq (2): ``R_0g_ee = Rz(yaw) Rx(pitch) M Rz(roll)``, M the cyclic permutation
  (x, y, z) -> (z, x, y); equal to Table I's modified-DH chain with yaw + pi, pitch + pi.
- eq (4): ``R_base_ee = R_base_ee1 ee1_R_0g R_0g_ee``.
- eq (5): ``p_ee = p_rcm + R_base_ee [0, 0, r_ee]``, with
  ``p_rcm = p_shoulder + Rz(theta1) (L1 [0, sin theta2, cos theta2]
  + (L2 + d_rcm) [0, cos theta3, -sin theta3])``.
- a mirrored handle is the image of this chain through the base y-z plane: positions
  ``S p``, rotations ``S R S`` with ``S = diag(-1, 1, 1)``.
"""

from dataclasses import dataclass
import math
import operator

import numpy as np

from sinaflex_master_kinematics.core.geometry import (ConsoleGeometry, HANDLE_NAMES,
                                                      KINEMATIC_JOINTS)

# (x, y, z) -> (z, x, y): the gimbal's roll axis is the pitch frame's y axis.
M_GIMBAL = ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0))


@dataclass(frozen=True)
class HandleModel:
    """One handle's chain constants (the model ``evaluate`` reads), from a ConsoleGeometry."""

    name: str
    geometry: ConsoleGeometry
    mirrored: bool
    upper_arm_length_m: float
    rcm_distance_m: float
    r_ee_m: float
    shoulder_offset_m: tuple
    ee1_R_0g: tuple          # 9 entries, row-major
    mount_is_identity: bool

    @classmethod
    def from_geometry(cls, geometry: ConsoleGeometry, handle: str) -> 'HandleModel':
        """Build the model of ``handle`` ('left' or 'right') from a validated geometry."""
        if handle not in geometry.mirrored:
            known = ', '.join(geometry.handles)
            raise ValueError(f'unknown handle {handle!r} (geometry defines: {known})')
        mount = tuple(v for row in geometry.ee1_R_0g for v in row)
        identity = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        return cls(handle, geometry, geometry.mirrored[handle], geometry.upper_arm_length_m,
                   geometry.rcm_distance_m, geometry.r_ee_m, geometry.shoulder_offset_m,
                   mount, all(abs(a - b) < 1e-15 for a, b in zip(mount, identity)))


def handle_models(geometry: ConsoleGeometry) -> dict:
    """Return {handle name: HandleModel} for every handle the geometry defines."""
    return {h: HandleModel.from_geometry(geometry, h) for h in HANDLE_NAMES
            if h in geometry.mirrored}


def one_configuration(q):
    """(array (6,), the same 6 floats) if q is one finite configuration, else None.

    The 1 kHz path works on the floats (math on floats, no numpy calls: with cold caches, in a
    live process, each numpy call costs microseconds); the array is what results carry.
    """
    arr = np.asarray(q, dtype=float)
    if arr.shape == (6,):
        values = arr.tolist()
        # math.isfinite on floats is 4x cheaper than numpy on one configuration.
        if all(map(math.isfinite, values)):
            return arr, values
    return None


def as_joint_array(q, name='joint positions') -> np.ndarray:
    """Return q as a float array of shape (6,) or (N, 6); raise ValueError if it is not one.

    Non-finite values are rejected: the core never turns a NaN into a plausible pose.
    """
    one = one_configuration(q)
    if one is not None:
        return one[0]
    arr = np.asarray(q, dtype=float)
    if arr.ndim not in (1, 2) or arr.shape[-1] != 6:
        raise ValueError(f'{name}: expected 6 values [theta1 theta2 theta3 yaw pitch roll] '
                         f'per configuration, got shape {arr.shape}')
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(np.atleast_2d(arr)))[0]
        raise ValueError(f'{name}: non-finite value {np.atleast_2d(arr)[tuple(bad)]!r} '
                         f'(row {bad[0]}, column {bad[1]})')
    return arr


def joint_trig(q: np.ndarray):
    """Cosines and sines of the six joints: two 6-tuples of floats, or of (N,) arrays."""
    if q.ndim == 1:
        # math on floats is ~20x cheaper than numpy on 0-d arrays.
        values = q.tolist()
        return tuple(map(math.cos, values)), tuple(map(math.sin, values))
    return tuple(np.cos(q).T.copy()), tuple(np.sin(q).T.copy())


def matmul3(a, b):
    """Product of two 3x3 matrices given as 9 row-major entries (floats or arrays).

    Written out: a generator cost a quarter of the FK of one configuration on floats.
    """
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7,
            a0 * b2 + a1 * b5 + a2 * b8,
            a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7,
            a3 * b2 + a4 * b5 + a5 * b8,
            a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7,
            a6 * b2 + a7 * b5 + a8 * b8)


def rotation_base_ee1_entries(c, s):
    """Paper eq (1): ``Rz(theta1) Rx(-theta3)``, 9 row-major entries."""
    c1, s1, c3, s3 = c[0], s[0], c[2], s[2]
    return (c1, -s1 * c3, -s1 * s3,
            s1, c1 * c3, c1 * s3,
            0.0 * c1, -s3, c3)


def rotation_0g_ee_entries(c, s):
    """Paper eq (2) with its sign typo corrected (r21): ``Rz(yaw) Rx(pitch) M Rz(roll)``."""
    cy, sy, cp, sp, cr, sr = c[3], s[3], c[4], s[4], c[5], s[5]
    return (cy * sr + sy * sp * cr, cy * cr - sy * sp * sr, -sy * cp,
            sy * sr - cy * sp * cr, sy * cr + cy * sp * sr, cy * cp,
            cp * cr, -cp * sr, sp)


def rotation_base_0g_entries(model: HandleModel, c, s):
    """``R_base_ee1 ee1_R_0g`` of the right-handed chain (before mirroring)."""
    r_ee1 = rotation_base_ee1_entries(c, s)
    return r_ee1 if model.mount_is_identity else matmul3(r_ee1, model.ee1_R_0g)


def arm_point_entries(model: HandleModel, c, s, reach, height):
    """A point of the arm plane (reach along y1, height along z above the shoulder) in the
    base frame, right-handed chain (before mirroring) [m]: ``p0 + Rz(theta1) [0, r, h]``."""
    p0 = model.shoulder_offset_m
    return (p0[0] - s[0] * reach, p0[1] + c[0] * reach, p0[2] + height)


def rcm_position_entries(model: HandleModel, c, s):
    """``p_rcm`` of the right-handed chain (before mirroring) [m], 3 entries."""
    reach, height = arm_reach_height(model, c, s)
    return arm_point_entries(model, c, s, reach, height)


def arm_reach_height(model: HandleModel, c, s):
    """Horizontal reach and height of the RCM above the shoulder [m] (theta1 frame)."""
    l1, lr = model.upper_arm_length_m, model.rcm_distance_m
    return l1 * s[1] + lr * c[2], l1 * c[1] - lr * s[2]


def mirror_vector(v):
    """``S v`` for S = diag(-1, 1, 1)."""
    return (-v[0], v[1], v[2])


def mirror_rotation(r):
    """``S R S`` for S = diag(-1, 1, 1): a proper rotation again."""
    return (r[0], -r[1], -r[2], -r[3], r[4], r[5], -r[6], r[7], r[8])


def assemble(entries, shape):
    """Stack entries (all floats, or all (N,) arrays) into (*shape) or (N, *shape)."""
    if not isinstance(entries[0], np.ndarray):
        return np.array(entries, dtype=float).reshape(shape)
    out = np.empty((len(entries), entries[0].shape[0]))
    for i, e in enumerate(entries):
        out[i] = e
    return np.moveaxis(out.reshape(shape + (out.shape[1],)), -1, 0)


@dataclass(frozen=True)
class ForwardKinematics:
    """Poses of one handle for one configuration or a batch (leading axis N)."""

    R_base_ee: np.ndarray       # (..., 3, 3) rotation of the ee/rcm frame in the base frame
    p_base_rcm_m: np.ndarray    # (..., 3) RCM position in the base frame [m]
    p_base_ee_m: np.ndarray     # (..., 3) EE position in the base frame [m]


def pose_entries(model: HandleModel, c, s, r_base_0g=None, r_0g_ee=None):
    """(R_base_ee, p_rcm, p_ee) as entry tuples, mirroring applied.

    ``r_base_0g`` / ``r_0g_ee`` may be passed in when the caller (the Jacobian) has them.
    """
    if r_base_0g is None:
        r_base_0g = rotation_base_0g_entries(model, c, s)
    if r_0g_ee is None:
        r_0g_ee = rotation_0g_ee_entries(c, s)
    r = matmul3(r_base_0g, r_0g_ee)
    p_rcm = rcm_position_entries(model, c, s)
    if model.mirrored:
        r, p_rcm = mirror_rotation(r), mirror_vector(p_rcm)
    off = ee_offset_entries(model, r)
    p_ee = (p_rcm[0] + off[0], p_rcm[1] + off[1], p_rcm[2] + off[2])
    return r, p_rcm, p_ee


def ee_offset_entries(model: HandleModel, r):
    """Eq (5)'s ``R_base_ee [0, 0, r_ee]``: the EE point relative to the RCM [m]."""
    r_ee = model.r_ee_m
    return (r_ee * r[2], r_ee * r[5], r_ee * r[8])


def forward_kinematics(model: HandleModel, q) -> ForwardKinematics:
    """Paper eqs (1)-(5): orientation and the RCM and EE positions, scalar or batched."""
    q = as_joint_array(q)
    c, s = joint_trig(q)
    r, p_rcm, p_ee = pose_entries(model, c, s)
    return ForwardKinematics(assemble(r, (3, 3)), assemble(p_rcm, (3,)), assemble(p_ee, (3,)))


def link_points(model: HandleModel, q) -> np.ndarray:
    """Shoulder, elbow, ee1 (gimbal mount), RCM and EE positions [m], shape (..., 5, 3).

    For drawing the handle (markers, plots); the RCM and EE equal forward_kinematics'.
    """
    q = as_joint_array(q)
    c, s = joint_trig(q)
    g = model.geometry
    l1, l2 = g.upper_arm_length_m, g.forearm_length_m
    elbow = (l1 * s[1], l1 * c[1])
    ee1 = (elbow[0] + l2 * c[2], elbow[1] - l2 * s[2])
    pts = []
    for reach, height in ((0.0 * c[0], 0.0 * c[0]), elbow, ee1):
        p = arm_point_entries(model, c, s, reach, height)
        pts.extend(mirror_vector(p) if model.mirrored else p)
    _, p_rcm, p_ee = pose_entries(model, c, s)
    pts.extend(p_rcm)
    pts.extend(p_ee)
    return assemble(tuple(pts), (5, 3))


def quaternion_from_rotation(R) -> np.ndarray:
    """Unit quaternion [x, y, z, w] (w >= 0) of rotation matrices (..., 3, 3).

    Shepperd's method: pick the largest of 4 candidate denominators, so that no branch divides
    by a small number.
    """
    R = np.asarray(R, dtype=float)
    if R.ndim == 2:
        return np.array(_quaternion_of_one(R.ravel().tolist()))
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    cand = np.stack([1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22,
                     1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22], axis=-1)
    k = np.argmax(cand, axis=-1)
    t = np.sqrt(np.take_along_axis(cand, k[..., None], -1)[..., 0]) * 2.0  # = 4 |q_k|
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], \
        R[..., 1, 0] - R[..., 0, 1]
    s01, s02, s12 = R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0], \
        R[..., 1, 2] + R[..., 2, 1]
    options = np.stack([
        np.stack([d21 / t, d02 / t, d10 / t, t / 4.0], -1),
        np.stack([t / 4.0, s01 / t, s02 / t, d21 / t], -1),
        np.stack([s01 / t, t / 4.0, s12 / t, d02 / t], -1),
        np.stack([s02 / t, s12 / t, t / 4.0, d10 / t], -1)], axis=-2)
    quat = np.take_along_axis(options, k[..., None, None], -2)[..., 0, :]
    quat = np.where(quat[..., 3:4] < 0.0, -quat, quat)
    return quat / np.linalg.norm(quat, axis=-1, keepdims=True)


def _quaternion_of_one(r):
    """Shepperd's method on 9 floats (the node's per-sample path: ~20x faster than arrays)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = r
    cand = (1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22,
            1.0 - m00 - m11 + m22)
    k = max(range(4), key=cand.__getitem__)
    t = math.sqrt(cand[k]) * 2.0
    d21, d02, d10 = m21 - m12, m02 - m20, m10 - m01
    s01, s02, s12 = m01 + m10, m02 + m20, m12 + m21
    q = ((d21 / t, d02 / t, d10 / t, t / 4.0), (t / 4.0, s01 / t, s02 / t, d21 / t),
         (s01 / t, t / 4.0, s12 / t, d02 / t), (s02 / t, s12 / t, t / 4.0, d10 / t))[k]
    n = math.sqrt(sum(v * v for v in q)) * (-1.0 if q[3] < 0.0 else 1.0)
    return tuple(v / n for v in q)


def rotation_from_quaternion(quat) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions [x, y, z, w] (normalised first)."""
    quat = np.asarray(quat, dtype=float)
    x, y, z, w = np.moveaxis(quat / np.linalg.norm(quat, axis=-1, keepdims=True), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)],
        axis=-2)


def interference_free_values(geometry: ConsoleGeometry, values) -> bool:
    """:func:`interference_free` of one configuration given as 6 floats."""
    lo, hi = geometry.theta2_minus_theta3_rad
    return lo <= values[1] - values[2] <= hi


def within_limits_values(geometry: ConsoleGeometry, values) -> bool:
    """:func:`within_limits` of one configuration given as 6 floats."""
    lower, upper = geometry.limits_array(KINEMATIC_JOINTS)
    # map over C comparisons: no generator frame on the 1 kHz path.
    return all(map(operator.le, lower, values)) and all(map(operator.le, values, upper))


def interference_free(geometry: ConsoleGeometry, q) -> np.ndarray:
    """True where the semi-parallelogram's theta2 - theta3 rule holds (bool, shape (...,))."""
    if isinstance(q, np.ndarray) and q.ndim == 1:
        return interference_free_values(geometry, q.tolist())
    lo, hi = geometry.theta2_minus_theta3_rad
    q = np.asarray(q, dtype=float)
    d = q[..., 1] - q[..., 2]
    return (d >= lo) & (d <= hi)


def within_limits(geometry: ConsoleGeometry, q) -> np.ndarray:
    """True where every joint of q (shape (6,) or (N, 6)) lies within its limits (bool)."""
    if isinstance(q, np.ndarray) and q.ndim == 1:
        return within_limits_values(geometry, q.tolist())
    lower, upper = geometry.limits_array(KINEMATIC_JOINTS)
    q = np.asarray(q, dtype=float)
    inside = (q >= np.array(lower)) & (q <= np.array(upper))
    # Column by column: an all() over a last axis of 6 is slower than five ands.
    ok = inside[..., 0].copy()
    for i in range(1, 6):
        ok &= inside[..., i]
    return ok


__all__ = ['HandleModel', 'handle_models', 'ForwardKinematics', 'forward_kinematics',
           'link_points', 'interference_free', 'quaternion_from_rotation',
           'rotation_from_quaternion', 'within_limits', 'as_joint_array', 'one_configuration',
           'M_GIMBAL', 'HANDLE_NAMES']
