"""Jacobians of one handle (pure numpy; never imports rclpy).

Layout everywhere (paper eq 8): 6x6, rows [vx vy vz wx wy wz] (linear velocity of the reference
point [m/s], then angular velocity [rad/s]), columns [theta1 theta2 theta3 yaw pitch roll].

- ``jacobian_rcm_base``: the geometric Jacobian at the RCM, base-frame axes (the paper's J).
  Its upper-right 3x3 block is zero: the gimbal does not move the RCM.
- ``jacobian_ee_base``: the same for the EE point (shifted by r = p_ee - p_rcm).
- ``jacobian_in_ee_frame``: either of them with rows expressed in the ee frame ("body").
- ``jacobian_lmatrix``: the paper's method (eqs 9-11, Chembrammel & Kesavadas 2019), an
  independent computation from derivatives of the homogeneous transform; slow, for checks.
"""

import numpy as np

from sinaflex_master_kinematics.core.kinematics import (HandleModel, M_GIMBAL, as_joint_array,
                                                        assemble, joint_trig,
                                                        rotation_0g_ee_entries,
                                                        rotation_base_0g_entries, arm_reach_height,
                                                        pose_entries)


def rcm_jacobian_entries(model: HandleModel, c, s, b=None, g=None):
    """36 row-major entries of ``jacobian_rcm_base`` (mirroring applied).

    ``b`` = R_base_0g and ``g`` = R_0g_ee entries, when the caller already has them.
    """
    c1, s1, c2, s2, c3, s3 = c[0], s[0], c[1], s[1], c[2], s[2]
    l1, lr = model.upper_arm_length_m, model.rcm_distance_m
    reach, _ = arm_reach_height(model, c, s)
    # Columns of J_v: d p_rcm / d theta_i (the gimbal columns are zero).
    d1 = (-c1 * reach, -s1 * reach, 0.0 * c1)
    d2 = (-s1 * l1 * c2, c1 * l1 * c2, -l1 * s2)
    d3 = (s1 * lr * s3, -c1 * lr * s3, -lr * c3)
    # Unit joint axes: theta1 = +z; theta2 moves only the position (parallelogram); theta3 is
    # a rotation about x1 by -theta3 (eq 1), i.e. about -x1; gimbal axes from eq (2).
    zero = 0.0 * c1
    a1 = (zero, zero, zero + 1.0)
    a2 = (zero, zero, zero)
    a3 = (-c1, -s1, zero)
    b = rotation_base_0g_entries(model, c, s) if b is None else b
    g = rotation_0g_ee_entries(c, s) if g is None else g
    cy, sy = c[3], s[3]
    a_yaw = (b[2], b[5], b[8])
    a_pitch = (cy * b[0] + sy * b[1], cy * b[3] + sy * b[4], cy * b[6] + sy * b[7])
    a_roll = (b[0] * g[2] + b[1] * g[5] + b[2] * g[8], b[3] * g[2] + b[4] * g[5] + b[5] * g[8],
              b[6] * g[2] + b[7] * g[5] + b[8] * g[8])
    ang = (a1, a2, a3, a_yaw, a_pitch, a_roll)
    if model.mirrored:
        # p -> S p, omega -> -S omega for S = diag(-1, 1, 1) (a reflection flips axial vectors).
        d1, d2, d3 = [(-v[0], v[1], v[2]) for v in (d1, d2, d3)]
        ang = [(v[0], -v[1], -v[2]) for v in ang]
    # Written out: a loop of extends cost ~1 us a call on floats.
    return (d1[0], d2[0], d3[0], zero, zero, zero,
            d1[1], d2[1], d3[1], zero, zero, zero,
            d1[2], d2[2], d3[2], zero, zero, zero,
            *[a[0] for a in ang], *[a[1] for a in ang], *[a[2] for a in ang])


def jacobian_rcm_base(model: HandleModel, q) -> np.ndarray:
    """Geometric Jacobian at the RCM, base-frame axes (paper eq 8), shape (..., 6, 6)."""
    q = as_joint_array(q)
    c, s = joint_trig(q)
    return assemble(rcm_jacobian_entries(model, c, s), (6, 6))


def chain_entries(model: HandleModel, c, s):
    """Pose and RCM Jacobian entries in one pass (the rotations are computed once)."""
    b = rotation_base_0g_entries(model, c, s)
    g = rotation_0g_ee_entries(c, s)
    r, p_rcm, p_ee = pose_entries(model, c, s, b, g)
    return r, p_rcm, p_ee, rcm_jacobian_entries(model, c, s, b, g)


def shift_entries(jac, r):
    """Entries of the Jacobian of point ``p + r`` from those of ``p``: ``v' = v + w x r``."""
    rx, ry, rz = r
    wx, wy, wz = jac[18:24], jac[24:30], jac[30:36]
    # List comprehensions: about twice as fast as tuple(generator) on floats.
    return (*[v + b * rz - c * ry for v, b, c in zip(jac[0:6], wy, wz)],
            *[v + c * rx - a * rz for v, c, a in zip(jac[6:12], wz, wx)],
            *[v + a * ry - b * rx for v, a, b in zip(jac[12:18], wx, wy)],
            *jac[18:36])


def entries_of(matrix):
    """Row-major entries of (..., r, c) as a tuple of floats (one matrix) or of views."""
    a = np.asarray(matrix, dtype=float)
    if a.ndim == 2:
        return tuple(a.ravel().tolist())
    return tuple(a[..., i, j] for i in range(a.shape[-2]) for j in range(a.shape[-1]))


def shift_reference_point(jacobian, r_m) -> np.ndarray:
    """Jacobian of the point ``p + r`` from that of ``p`` (base axes), (..., 6, 6)."""
    r = np.asarray(r_m, dtype=float)
    return assemble(shift_entries(entries_of(jacobian), entries_of(r[..., None])), (6, 6))


def jacobian_ee_base(model: HandleModel, q) -> np.ndarray:
    """Geometric Jacobian at the EE point (where the hand is), base-frame axes."""
    q = as_joint_array(q)
    c, s = joint_trig(q)
    _, p_rcm, p_ee, jac = chain_entries(model, c, s)
    return assemble(shift_entries(jac, tuple(a - b for a, b in zip(p_ee, p_rcm))), (6, 6))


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
    """``H = [[R_base_ee, p_rcm], [0, 1]]`` and ``L = [dH/dtheta_1 ... dH/dtheta_6]`` (eq 9).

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
    """The paper's Jacobian (eqs 8-11) at the RCM, base-frame axes, shape (..., 6, 6).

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
