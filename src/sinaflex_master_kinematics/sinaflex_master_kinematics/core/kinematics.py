"""
Forward kinematics of one Sinaflex master handle (numba-compiled Python; never imports rclpy).

Joint vector q = [theta1, theta2, theta3, yaw, pitch, roll] [rad], shape (6,) for one
configuration or (N, 6) for a batch. Every formula below is written once, as plain Python over
the floats of one configuration, and compiled by numba (core/compiled.py); a batch is a
``prange`` loop over the same scalar functions. ``NUMBA_DISABLE_JIT=1`` runs the very same code
interpreted, and a debugger then stops in it at every sample.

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

Rotations travel as 9 row-major floats and vectors as 3 floats (tuples): no array is made
inside a formula.
"""

from dataclasses import dataclass, field
import math

from numba import prange
import numpy as np

from sinaflex_master_kinematics.core.compiled import batch, formula
from sinaflex_master_kinematics.core.geometry import (ConsoleGeometry, HANDLE_NAMES,
                                                      KINEMATIC_JOINTS)

# (x, y, z) -> (z, x, y): the gimbal's roll axis is the pitch frame's y axis.
M_GIMBAL = ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0))

# Layout of HandleModel.constants, the one array the compiled formulas read.
MIRRORED, UPPER_ARM, RCM_DISTANCE, R_EE, SHOULDER, MOUNT, MOUNT_IS_IDENTITY = \
    0, 1, 2, 3, 4, 7, 16
LOWER, UPPER, INTERFERENCE = 17, 23, 29
N_CONSTANTS = 31


def limit_constants(geometry: ConsoleGeometry) -> np.ndarray:
    """Joint limits (lower 6, upper 6) and the theta2 - theta3 range (2) as one array [rad]."""
    lower, upper = geometry.limits_array(KINEMATIC_JOINTS)
    return np.array(lower + upper + tuple(geometry.theta2_minus_theta3_rad), dtype=float)


@dataclass(frozen=True)
class HandleModel:
    """
    One handle's chain constants: the model ``evaluate`` reads.

    Built from a :class:`ConsoleGeometry` (the console's design values) by
    :meth:`from_geometry`. ``constants`` holds the same values as one float array (layout:
    the module's MIRRORED ... INTERFERENCE offsets) for the compiled formulas.
    """

    name: str
    geometry: ConsoleGeometry
    mirrored: bool
    upper_arm_length_m: float
    rcm_distance_m: float
    r_ee_m: float
    shoulder_offset_m: tuple
    ee1_R_0g: tuple          # 9 entries, row-major
    constants: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        mount = tuple(float(v) for v in self.ee1_R_0g)
        identity = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        chain = (float(self.mirrored), self.upper_arm_length_m, self.rcm_distance_m,
                 self.r_ee_m, *self.shoulder_offset_m, *mount,
                 float(all(abs(a - b) < 1e-15 for a, b in zip(mount, identity))))
        constants = np.concatenate([np.array(chain, dtype=float),
                                    limit_constants(self.geometry)])
        constants.flags.writeable = False
        # A frozen dataclass: the derived array is set once, here.
        object.__setattr__(self, 'constants', constants)

    @classmethod
    def from_geometry(cls, geometry: ConsoleGeometry, handle: str) -> 'HandleModel':
        """Build the model of ``handle`` ('left' or 'right') from a validated geometry."""
        if handle not in geometry.mirrored:
            known = ', '.join(geometry.handles)
            raise ValueError(f'unknown handle {handle!r} (geometry defines: {known})')
        return cls(handle, geometry, geometry.mirrored[handle], geometry.upper_arm_length_m,
                   geometry.rcm_distance_m, geometry.r_ee_m, geometry.shoulder_offset_m,
                   tuple(v for row in geometry.ee1_R_0g for v in row))


def handle_models(geometry: ConsoleGeometry) -> dict:
    """Return {handle name: HandleModel} for every handle the geometry defines."""
    return {h: HandleModel.from_geometry(geometry, h) for h in HANDLE_NAMES
            if h in geometry.mirrored}


def as_joint_array(q, name='joint positions') -> np.ndarray:
    """
    Return q as a float array of shape (6,) or (N, 6); raise ValueError if it is not one.

    Non-finite values are rejected: the core never turns a NaN into a plausible pose.
    """
    arr = np.asarray(q, dtype=float)
    if arr.ndim not in (1, 2) or arr.shape[-1] != 6:
        raise ValueError(f'{name}: expected 6 values [theta1 theta2 theta3 yaw pitch roll] '
                         f'per configuration, got shape {arr.shape}')
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(np.atleast_2d(arr)))[0]
        raise ValueError(f'{name}: non-finite value {np.atleast_2d(arr)[tuple(bad)]!r} '
                         f'(row {bad[0]}, column {bad[1]})')
    return arr


# --- The formulas, on the floats of one configuration. -----------------------------------

@formula
def joint_trig(q):
    """Cosines and sines of the six joints of one configuration: two 6-tuples of floats."""
    return ((math.cos(q[0]), math.cos(q[1]), math.cos(q[2]), math.cos(q[3]), math.cos(q[4]),
             math.cos(q[5])),
            (math.sin(q[0]), math.sin(q[1]), math.sin(q[2]), math.sin(q[3]), math.sin(q[4]),
             math.sin(q[5])))


@formula
def matmul3(a, b):
    """Product of two 3x3 matrices given as 9 row-major entries."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7,
            a0 * b2 + a1 * b5 + a2 * b8,
            a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7,
            a3 * b2 + a4 * b5 + a5 * b8,
            a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7,
            a6 * b2 + a7 * b5 + a8 * b8)


@formula
def rotation_base_ee1(c, s):
    """Paper eq (1): ``Rz(theta1) Rx(-theta3)``, 9 row-major entries."""
    c1, s1, c3, s3 = c[0], s[0], c[2], s[2]
    return (c1, -s1 * c3, -s1 * s3,
            s1, c1 * c3, c1 * s3,
            0.0, -s3, c3)


@formula
def rotation_0g_ee(c, s):
    """Paper eq (2) with its sign typo corrected (r21): ``Rz(yaw) Rx(pitch) M Rz(roll)``."""
    cy, sy, cp, sp, cr, sr = c[3], s[3], c[4], s[4], c[5], s[5]
    return (cy * sr + sy * sp * cr, cy * cr - sy * sp * sr, -sy * cp,
            sy * sr - cy * sp * cr, sy * cr + cy * sp * sr, cy * cp,
            cp * cr, -cp * sr, sp)


@formula
def rotation_base_0g(k, c, s):
    """``R_base_ee1 ee1_R_0g`` of the right-handed chain (before mirroring); k: constants."""
    r_ee1 = rotation_base_ee1(c, s)
    if k[MOUNT_IS_IDENTITY] != 0.0:
        return r_ee1
    m = MOUNT
    return matmul3(r_ee1, (k[m], k[m + 1], k[m + 2], k[m + 3], k[m + 4], k[m + 5], k[m + 6],
                           k[m + 7], k[m + 8]))


@formula
def arm_reach_height(k, c, s):
    """Horizontal reach and height of the RCM above the shoulder [m] (theta1 frame)."""
    l1, lr = k[UPPER_ARM], k[RCM_DISTANCE]
    return l1 * s[1] + lr * c[2], l1 * c[1] - lr * s[2]


@formula
def arm_point(k, c, s, reach, height):
    """
    Place a point of the arm plane in the base frame, before mirroring [m].

    The point is ``reach`` along y1 and ``height`` along z above the shoulder:
    ``p0 + Rz(theta1) [0, reach, height]``.
    """
    return (k[SHOULDER] - s[0] * reach, k[SHOULDER + 1] + c[0] * reach,
            k[SHOULDER + 2] + height)


@formula
def mirror_vector(v):
    """``S v`` for S = diag(-1, 1, 1): a position (or velocity) of the mirrored handle."""
    return (-v[0], v[1], v[2])


@formula
def mirror_axial_vector(w):
    """``-S w`` for S = diag(-1, 1, 1): a reflection flips axial vectors (axes, omega)."""
    return (w[0], -w[1], -w[2])


@formula
def mirror_rotation(r):
    """``S R S`` for S = diag(-1, 1, 1): a proper rotation again."""
    return (r[0], -r[1], -r[2], -r[3], r[4], r[5], -r[6], r[7], r[8])


@formula
def ee_offset(k, r):
    """Eq (5)'s ``R_base_ee [0, 0, r_ee]``: the EE point relative to the RCM [m]."""
    r_ee = k[R_EE]
    return (r_ee * r[2], r_ee * r[5], r_ee * r[8])


@formula
def pose(k, c, s, b, g):
    """
    Compute (R_base_ee, p_rcm, p_ee) of one configuration, mirroring applied (eqs 1-5).

    ``b`` = R_base_0g and ``g`` = R_0g_ee (the Jacobian uses them too).
    """
    r = matmul3(b, g)
    reach, height = arm_reach_height(k, c, s)
    p_rcm = arm_point(k, c, s, reach, height)
    if k[MIRRORED] != 0.0:
        r, p_rcm = mirror_rotation(r), mirror_vector(p_rcm)
    off = ee_offset(k, r)
    p_ee = (p_rcm[0] + off[0], p_rcm[1] + off[1], p_rcm[2] + off[2])
    return r, p_rcm, p_ee


@formula
def pose_of(k, q):
    """Compute (R_base_ee, p_rcm, p_ee) of one configuration q (6 joint angles)."""
    c, s = joint_trig(q)
    return pose(k, c, s, rotation_base_0g(k, c, s), rotation_0g_ee(c, s))


@formula
def joints_within_limits(k, q):
    """Return True if every joint of one configuration lies within its limits."""
    for i in range(6):
        if not (k[LOWER + i] <= q[i] <= k[UPPER + i]):
            return False
    return True


@formula
def joints_interference_free(k, q):
    """Return True if the semi-parallelogram's theta2 - theta3 rule holds for one configuration."""
    return k[INTERFERENCE] <= q[1] - q[2] <= k[INTERFERENCE + 1]


@formula
def quaternion_of_rotation(r):
    """
    Return the unit quaternion (x, y, z, w), w >= 0, of a rotation given as 9 entries.

    Shepperd's method: pick the largest of 4 candidate denominators, so that no branch divides
    by a small number.
    """
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = r
    cand = (1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22,
            1.0 - m00 - m11 + m22)
    k = 0
    for i in range(1, 4):
        if cand[i] > cand[k]:
            k = i
    t = math.sqrt(cand[k]) * 2.0     # = 4 |q_k|
    d21, d02, d10 = m21 - m12, m02 - m20, m10 - m01
    s01, s02, s12 = m01 + m10, m02 + m20, m12 + m21
    if k == 0:
        x, y, z, w = d21 / t, d02 / t, d10 / t, t / 4.0
    elif k == 1:
        x, y, z, w = t / 4.0, s01 / t, s02 / t, d21 / t
    elif k == 2:
        x, y, z, w = s01 / t, t / 4.0, s12 / t, d02 / t
    else:
        x, y, z, w = s02 / t, s12 / t, t / 4.0, d10 / t
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if w < 0.0:
        n = -n
    return (x / n, y / n, z / n, w / n)


# --- Batches: loops over the formulas above. ---------------------------------------------

@batch
def _poses_of(k, q, R, p_rcm, p_ee):
    for i in prange(q.shape[0]):
        r, a, b = pose_of(k, q[i])
        for j in range(9):
            R[i, j] = r[j]
        for j in range(3):
            p_rcm[i, j], p_ee[i, j] = a[j], b[j]


@formula
def _link_points_of(k, q, out):
    for i in range(q.shape[0]):
        c, s = joint_trig(q[i])
        # k[N_CONSTANTS]: the forearm length, appended by link_points.
        l1, l2 = k[UPPER_ARM], k[N_CONSTANTS]
        elbow = (l1 * s[1], l1 * c[1])
        ee1 = (elbow[0] + l2 * c[2], elbow[1] - l2 * s[2])
        points = (arm_point(k, c, s, 0.0, 0.0), arm_point(k, c, s, elbow[0], elbow[1]),
                  arm_point(k, c, s, ee1[0], ee1[1]))
        for j in range(3):
            p = mirror_vector(points[j]) if k[MIRRORED] != 0.0 else points[j]
            for m in range(3):
                out[i, j, m] = p[m]
        _, p_rcm, p_ee = pose(k, c, s, rotation_base_0g(k, c, s), rotation_0g_ee(c, s))
        for m in range(3):
            out[i, 3, m], out[i, 4, m] = p_rcm[m], p_ee[m]


@formula
def _ee_offsets_of(k, R, out):
    for i in range(R.shape[0]):
        r = (R[i, 0], R[i, 1], R[i, 2], R[i, 3], R[i, 4], R[i, 5], R[i, 6], R[i, 7], R[i, 8])
        out[i, 0], out[i, 1], out[i, 2] = ee_offset(k, r)


@formula
def _quaternions_of(R, out):
    for i in range(R.shape[0]):
        r = (R[i, 0], R[i, 1], R[i, 2], R[i, 3], R[i, 4], R[i, 5], R[i, 6], R[i, 7], R[i, 8])
        x, y, z, w = quaternion_of_rotation(r)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = x, y, z, w


@formula
def _limit_flags(k, q, out):
    for i in range(q.shape[0]):
        out[i, 0] = joints_within_limits(k, q[i])
        out[i, 1] = joints_interference_free(k, q[i])


@dataclass(frozen=True)
class ForwardKinematics:
    """Poses of one handle for one configuration or a batch (leading axis N)."""

    R_base_ee: np.ndarray       # (..., 3, 3) rotation of the ee/rcm frame in the base frame
    p_base_rcm_m: np.ndarray    # (..., 3) RCM position in the base frame [m]
    p_base_ee_m: np.ndarray     # (..., 3) EE position in the base frame [m]


def joint_rows(q):
    """Return q (..., 6) as (N, 6) C-contiguous floats and the leading shape of the results."""
    arr = np.asarray(q, dtype=float)
    lead = arr.shape[:-1]
    if arr.ndim == 0 or arr.shape[-1] != 6:
        as_joint_array(arr)             # raises, naming the shape
    return np.ascontiguousarray(as_joint_array(arr.reshape(-1, 6))), lead


def forward_kinematics(model: HandleModel, q) -> ForwardKinematics:
    """Paper eqs (1)-(5): orientation and the RCM and EE positions, one or a batch."""
    rows, lead = joint_rows(q)
    n = rows.shape[0]
    R, p_rcm, p_ee = np.empty((n, 9)), np.empty((n, 3)), np.empty((n, 3))
    _poses_of(n, model.constants, rows, R, p_rcm, p_ee)
    return ForwardKinematics(R.reshape(lead + (3, 3)), p_rcm.reshape(lead + (3,)),
                             p_ee.reshape(lead + (3,)))


def link_points(model: HandleModel, q) -> np.ndarray:
    """
    Return the shoulder, elbow, ee1 (gimbal mount), RCM and EE positions [m], (..., 5, 3).

    For drawing the handle (markers, plots); the RCM and EE equal forward_kinematics'.
    """
    rows, lead = joint_rows(q)
    out = np.empty((rows.shape[0], 5, 3))
    k = np.append(model.constants, model.geometry.forearm_length_m)
    _link_points_of(k, rows, out)
    return out.reshape(lead + (5, 3))


def ee_offset_m(model: HandleModel, R_base_ee) -> np.ndarray:
    """Eq (5)'s ``R_base_ee [0, 0, r_ee]``: the EE point relative to the RCM [m], (..., 3)."""
    R = np.asarray(R_base_ee, dtype=float)
    rows = np.ascontiguousarray(R.reshape(-1, 9))
    out = np.empty((rows.shape[0], 3))
    _ee_offsets_of(model.constants, rows, out)
    return out.reshape(R.shape[:-2] + (3,))


def quaternion_from_rotation(R) -> np.ndarray:
    """Return the unit quaternion [x, y, z, w] (w >= 0) of rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        return np.array(quaternion_of_rotation(tuple(R.ravel().tolist())))
    rows = np.ascontiguousarray(R.reshape(-1, 9))
    out = np.empty((rows.shape[0], 4))
    _quaternions_of(rows, out)
    return out.reshape(R.shape[:-2] + (4,))


def rotation_from_quaternion(quat) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions [x, y, z, w] (normalised first)."""
    quat = np.asarray(quat, dtype=float)
    x, y, z, w = np.moveaxis(quat / np.linalg.norm(quat, axis=-1, keepdims=True), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)],
        axis=-2)


def _flags(geometry: ConsoleGeometry, q):
    rows, lead = joint_rows(q)
    k = np.zeros(N_CONSTANTS)
    k[LOWER:] = limit_constants(geometry)
    out = np.empty((rows.shape[0], 2), dtype=np.bool_)
    _limit_flags(k, rows, out)
    if not lead:
        return bool(out[0, 0]), bool(out[0, 1])
    return out[:, 0].reshape(lead), out[:, 1].reshape(lead)


def within_limits(geometry: ConsoleGeometry, q):
    """Return True where every joint of q (shape (6,) or (N, 6)) lies within its limits (bool)."""
    return _flags(geometry, q)[0]


def interference_free(geometry: ConsoleGeometry, q):
    """
    Return True where the semi-parallelogram's theta2 - theta3 rule holds.

    The result is bool, shape (...,).
    """
    return _flags(geometry, q)[1]


__all__ = ['HandleModel', 'handle_models', 'ForwardKinematics', 'forward_kinematics',
           'ee_offset_m', 'link_points', 'interference_free', 'quaternion_from_rotation',
           'rotation_from_quaternion', 'within_limits', 'as_joint_array', 'M_GIMBAL',
           'HANDLE_NAMES']
