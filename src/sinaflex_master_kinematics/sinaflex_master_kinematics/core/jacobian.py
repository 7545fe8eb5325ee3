"""
Jacobians of one handle (numba-compiled Python; never imports rclpy).

Layout everywhere (paper eq 8): 6x6, rows [vx vy vz wx wy wz] (linear velocity of the reference
point [m/s], then angular velocity [rad/s]), columns [theta1 theta2 theta3 yaw pitch roll].

- ``jacobian_rcm_base``: the geometric Jacobian at the RCM, base-frame axes (the paper's J).
  Its upper-right 3x3 block is zero: the gimbal does not move the RCM.
- ``jacobian_ee_base``: the same for the EE point (shifted by r = p_ee - p_rcm).
- ``jacobian_in_ee_frame``: either of them with rows expressed in the ee frame ("body").
- ``jacobian_lmatrix``: the paper's method (eqs 9-11, Chembrammel & Kesavadas 2019), an
  independent computation from derivatives of the homogeneous transform; slow, for checks.

The first two are written once on the floats of one configuration (``rcm_jacobian_into``,
``shift_reference_into``) and compiled by numba; batches loop over them.
"""

from numba import prange
import numpy as np

from sinaflex_master_kinematics.core.compiled import batch, formula
from sinaflex_master_kinematics.core.kinematics import (HandleModel, M_GIMBAL, MIRRORED,
                                                        RCM_DISTANCE, UPPER_ARM, joint_rows,
                                                        as_joint_array,
                                                        arm_reach_height, joint_trig,
                                                        mirror_axial_vector, mirror_vector,
                                                        pose, rotation_0g_ee, rotation_base_0g)


@formula
def rcm_jacobian_into(k, c, s, b, g, jac):
    """
    Write the RCM Jacobian of one configuration (paper eq 8, mirroring applied) into jac.

    ``k``: the model's constants; ``c``, ``s``: the joints' cosines and sines; ``b`` =
    R_base_0g, ``g`` = R_0g_ee (9 entries each); ``jac``: a (6, 6) array.
    """
    c1, s1, c2, s2, c3, s3 = c[0], s[0], c[1], s[1], c[2], s[2]
    l1, lr = k[UPPER_ARM], k[RCM_DISTANCE]
    reach, _ = arm_reach_height(k, c, s)
    # Columns of J_v: d p_rcm / d theta_i (the gimbal columns are zero).
    d1 = (-c1 * reach, -s1 * reach, 0.0)
    d2 = (-s1 * l1 * c2, c1 * l1 * c2, -l1 * s2)
    d3 = (s1 * lr * s3, -c1 * lr * s3, -lr * c3)
    # Unit joint axes: theta1 = +z; theta2 moves only the position (parallelogram); theta3 is
    # a rotation about x1 by -theta3 (eq 1), i.e. about -x1; gimbal axes from eq (2).
    a1 = (0.0, 0.0, 1.0)
    a2 = (0.0, 0.0, 0.0)
    a3 = (-c1, -s1, 0.0)
    cy, sy = c[3], s[3]
    a_yaw = (b[2], b[5], b[8])
    a_pitch = (cy * b[0] + sy * b[1], cy * b[3] + sy * b[4], cy * b[6] + sy * b[7])
    a_roll = (b[0] * g[2] + b[1] * g[5] + b[2] * g[8], b[3] * g[2] + b[4] * g[5] + b[5] * g[8],
              b[6] * g[2] + b[7] * g[5] + b[8] * g[8])
    if k[MIRRORED] != 0.0:
        d1, d2, d3 = mirror_vector(d1), mirror_vector(d2), mirror_vector(d3)
        a1, a2, a3 = mirror_axial_vector(a1), mirror_axial_vector(a2), mirror_axial_vector(a3)
        a_yaw, a_pitch = mirror_axial_vector(a_yaw), mirror_axial_vector(a_pitch)
        a_roll = mirror_axial_vector(a_roll)
    for i in range(3):
        jac[i, 0], jac[i, 1], jac[i, 2] = d1[i], d2[i], d3[i]
        jac[i, 3] = jac[i, 4] = jac[i, 5] = 0.0
        jac[3 + i, 0], jac[3 + i, 1], jac[3 + i, 2] = a1[i], a2[i], a3[i]
        jac[3 + i, 3], jac[3 + i, 4], jac[3 + i, 5] = a_yaw[i], a_pitch[i], a_roll[i]


@formula
def shift_reference_into(jac, r, out):
    """Write the Jacobian of point ``p + r`` from that of ``p`` (6x6): ``v' = v + w x r``."""
    rx, ry, rz = r[0], r[1], r[2]
    for j in range(6):
        wx, wy, wz = jac[3, j], jac[4, j], jac[5, j]
        out[0, j] = jac[0, j] + wy * rz - wz * ry
        out[1, j] = jac[1, j] + wz * rx - wx * rz
        out[2, j] = jac[2, j] + wx * ry - wy * rx
        out[3, j], out[4, j], out[5, j] = wx, wy, wz


@formula
def chain_into(k, q, j_rcm, j_ee, want_ee):
    """
    Compute one configuration's pose and write its Jacobians (the rotations once).

    Returns (R_base_ee, p_rcm, p_ee) as tuples; writes the RCM Jacobian into ``j_rcm`` and,
    if ``want_ee``, the EE-point Jacobian into ``j_ee`` (both (6, 6)).
    """
    c, s = joint_trig(q)
    b, g = rotation_base_0g(k, c, s), rotation_0g_ee(c, s)
    r, p_rcm, p_ee = pose(k, c, s, b, g)
    rcm_jacobian_into(k, c, s, b, g, j_rcm)
    if want_ee:
        shift_reference_into(j_rcm, (p_ee[0] - p_rcm[0], p_ee[1] - p_rcm[1],
                                     p_ee[2] - p_rcm[2]), j_ee)
    return r, p_rcm, p_ee


@batch
def _jacobians_of(k, q, j_rcm, j_ee, want_ee):
    for i in prange(q.shape[0]):
        chain_into(k, q[i], j_rcm[i], j_ee[i], want_ee)


@formula
def _shifted(jac, r, out):
    for i in range(jac.shape[0]):
        shift_reference_into(jac[i], r[i], out[i])


def _jacobians(model, q, want_ee):
    """Return the RCM and (if wanted, else scratch) EE-point Jacobians at q, shape (..., 6, 6)."""
    rows, lead = joint_rows(q)
    n = rows.shape[0]
    j_rcm, j_ee = np.empty((n, 6, 6)), np.empty((n, 6, 6))
    _jacobians_of(n, model.constants, rows, j_rcm, j_ee, want_ee)
    return j_rcm.reshape(lead + (6, 6)), j_ee.reshape(lead + (6, 6))


def jacobian_rcm_base(model: HandleModel, q) -> np.ndarray:
    """Geometric Jacobian at the RCM, base-frame axes (paper eq 8), shape (..., 6, 6)."""
    return _jacobians(model, q, False)[0]


def jacobian_ee_base(model: HandleModel, q) -> np.ndarray:
    """Geometric Jacobian at the EE point (where the hand is), base-frame axes."""
    return _jacobians(model, q, True)[1]


def shift_reference_point(jacobian, r_m) -> np.ndarray:
    """Jacobian of the point ``p + r`` from that of ``p`` (base axes), (..., 6, 6)."""
    jac = np.asarray(jacobian, dtype=float)
    lead = jac.shape[:-2]
    rows = np.ascontiguousarray(jac.reshape(-1, 6, 6))
    r = np.ascontiguousarray(np.broadcast_to(np.asarray(r_m, dtype=float), lead + (3,))
                             .reshape(-1, 3))
    out = np.empty_like(rows)
    _shifted(rows, r, out)
    return out.reshape(lead + (6, 6))


def jacobian_in_ee_frame(jacobian, R_base_ee) -> np.ndarray:
    """Rows of a base-axes Jacobian re-expressed in the ee frame (body axes)."""
    jac = np.asarray(jacobian, dtype=float)
    rt = np.swapaxes(np.asarray(R_base_ee, dtype=float), -1, -2)
    return np.concatenate([rt @ jac[..., :3, :], rt @ jac[..., 3:, :]], axis=-2)


# --- The paper's L-matrix method (eqs 9-11), from the factor chain of the transform. ------

def _rz(t):
    c, s = np.cos(t), np.sin(t)
    o, z = np.ones_like(t), np.zeros_like(t)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def _rx(t):
    c, s = np.cos(t), np.sin(t)
    o, z = np.ones_like(t), np.zeros_like(t)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def _drz(t):
    c, s = np.cos(t), np.sin(t)
    z = np.zeros_like(t)
    return np.stack([np.stack([-s, -c, z], -1), np.stack([c, -s, z], -1),
                     np.stack([z, z, z], -1)], -2)


def _drx(t):
    c, s = np.cos(t), np.sin(t)
    z = np.zeros_like(t)
    return np.stack([np.stack([z, z, z], -1), np.stack([z, -s, -c], -1),
                     np.stack([z, c, -s], -1)], -2)


def homogeneous_and_lmatrix(model: HandleModel, q):
    """
    ``H = [[R_base_ee, p_rcm], [0, 1]]`` and ``L = [dH/dtheta_1 ... dH/dtheta_6]`` (eq 9).

    Built from the factor chain ``R = Rz(t1) Rx(-t3) Rm Rz(yaw) Rx(pitch) M Rz(roll)`` and
    ``p = p0 + Rz(t1) (L1 Rx(-t2) e_z + (L2 + d) Rx(-t3) e_y)`` by the product rule, with no
    use of joint axes. Returns H (..., 4, 4) and L (..., 6, 4, 4).
    """
    q = as_joint_array(q)
    t = [q[..., i] for i in range(6)]
    rm = np.array(model.ee1_R_0g, dtype=float).reshape(3, 3)
    mg = np.array(M_GIMBAL)
    ez, ey = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    l1, lr = model.upper_arm_length_m, model.rcm_distance_m
    p0 = np.array(model.shoulder_offset_m)

    def rot(f1=_rz, f3=_rx, fy=_rz, fp=_rx, fr=_rz, scale3=1.0):
        return (f1(t[0]) @ (scale3 * f3(-t[2])) @ rm @ fy(t[3]) @ fp(t[4]) @ mg @ fr(t[5]))

    def pos(f1=_rz, f2=_rx, f3=_rx, s2=1.0, s3=1.0, with_p0=True):
        arm = l1 * s2 * (f2(-t[1]) @ ez) + lr * s3 * (f3(-t[2]) @ ey)
        out = np.einsum('...ij,...j->...i', f1(t[0]), arm)
        return out + p0 if with_p0 else out

    R, p = rot(), pos()
    zero3 = np.zeros(R.shape)
    dR = [rot(f1=_drz), zero3, rot(f3=_drx, scale3=-1.0), rot(fy=_drz), rot(fp=_drx),
          rot(fr=_drz)]
    zp = np.zeros(p.shape)
    dp = [pos(f1=_drz, with_p0=False), pos(f2=_drx, s2=-1.0, s3=0.0, with_p0=False),
          pos(f3=_drx, s2=0.0, s3=-1.0, with_p0=False), zp, zp, zp]
    if model.mirrored:
        sm = np.diag([-1.0, 1.0, 1.0])
        R, p = sm @ R @ sm, p @ sm
        dR = [sm @ d @ sm for d in dR]
        dp = [d @ sm for d in dp]
    H = np.zeros(R.shape[:-2] + (4, 4))
    H[..., :3, :3], H[..., :3, 3], H[..., 3, 3] = R, p, 1.0
    L = np.zeros(R.shape[:-2] + (6, 4, 4))
    for i in range(6):
        L[..., i, :3, :3], L[..., i, :3, 3] = dR[i], dp[i]
    return H, L


def jacobian_lmatrix(model: HandleModel, q) -> np.ndarray:
    """
    Return the paper's Jacobian (eqs 8-11) at the RCM, base-frame axes, shape (..., 6, 6).

    ``J_v = L p`` takes the translation column of every 4x4 block of L (eq 10);
    ``J_w,i = vee(L_i H^-1)`` reads entries (3,2), (1,3), (2,1) (1-based) of each block (eq 11).
    """
    H, L = homogeneous_and_lmatrix(model, q)
    Hinv = np.linalg.inv(H)
    A = L @ Hinv[..., None, :, :]
    jac = np.zeros(H.shape[:-2] + (6, 6))
    jac[..., :3, :] = np.swapaxes(L[..., :3, 3], -1, -2)
    jac[..., 3, :] = A[..., 2, 1]
    jac[..., 4, :] = A[..., 0, 2]
    jac[..., 5, :] = A[..., 1, 0]
    # eq (8): the gimbal does not move the RCM; the L-matrix gives exact zeros there already.
    return jac
