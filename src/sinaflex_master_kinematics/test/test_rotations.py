"""Rotations: eq (1), the gimbal (eq 2 corrected vs its axis chain vs Table I), eq (4)."""

import numpy as np
import pytest

from sinaflex_master_kinematics.core.kinematics import (M_GIMBAL, forward_kinematics, joint_trig,
                                                        rotation_0g_ee, rotation_base_ee1)

from kin_helpers import random_q, rodrigues, rx, rz


def eq2_as_printed(yaw, pitch, roll):
    """Paper eq (2) transcribed character for character (r21 has the sign typo)."""
    cy, sy, cp, sp, cr, sr = (np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch),
                              np.cos(roll), np.sin(roll))
    return np.array([
        [cy * sr + sy * sp * cr, cy * cr - sy * sp * sr, -sy * cp],
        [sy * sr + cy * sp * cr, sy * cr + cy * sp * sr, cy * cp],
        [cp * cr, -cp * sr, sp]])


def eq1_as_printed(t1, t3):
    c1, s1, c3, s3 = np.cos(t1), np.sin(t1), np.cos(t3), np.sin(t3)
    return np.array([[c1, -c3 * s1, -s3 * s1], [s1, c3 * c1, s3 * c1], [0, -s3, c3]])


def gimbal(q):
    c, s = joint_trig(np.asarray(q, float))
    return np.array(rotation_0g_ee(c, s)).reshape(3, 3)


def test_eq2_as_printed_is_not_a_rotation():
    R = eq2_as_printed(0.3, 0.7, -0.4)
    assert np.linalg.det(R) == pytest.approx(0.2269, abs=1e-4)
    assert np.abs(R.T @ R - np.eye(3)).max() > 0.5


def test_corrected_eq2_equals_the_axis_chain(rng):
    # Axis chain at zero: yaw about z, pitch about x, roll about the handle axis y (M e_z = e_y),
    # with the ee frame at zero equal to M. Product of exponentials in space-fixed axes.
    M = np.array(M_GIMBAL)
    assert np.allclose(M @ [0, 0, 1], [0, 1, 0])
    for y, p, r in rng.uniform(-3, 3, size=(200, 3)):
        chain = rodrigues([0, 0, 1], y) @ rodrigues([1, 0, 0], p) @ rodrigues([0, 1, 0], r) @ M
        assert np.allclose(gimbal([0, 0, 0, y, p, r]), chain, atol=1e-14)
        # The corrected eq (2) differs from the printed one in r21 only.
        diff = gimbal([0, 0, 0, y, p, r]) - eq2_as_printed(y, p, r)
        diff[1, 0] = 0.0
        assert np.abs(diff).max() < 1e-14


def test_corrected_eq2_equals_table1_dh_with_documented_offsets(rng):
    # Table I, modified DH: Rot(x, alpha_{i-1}) Rot(z, theta_i). The printed offsets (-pi/2)
    # give eq (2) once yaw and pitch are shifted by pi, i.e. offsets +pi/2 as written in the
    # factors under eq (2).
    for y, p, r in rng.uniform(-3, 3, size=(200, 3)):
        dh = rz(y + np.pi - np.pi / 2) @ rx(np.pi / 2) @ rz(p + np.pi - np.pi / 2) \
            @ rx(np.pi / 2) @ rz(r)
        assert np.allclose(gimbal([0, 0, 0, y, p, r]), dh, atol=1e-13)


def test_factor_list_under_eq2_has_yaw_and_pitch_swapped(rng):
    # 0gR1 = Rot(z, pitch + pi/2) Rot(x, a1), 1R2 = Rot(z, yaw + pi/2) Rot(x, a2) as printed
    # (a1 = a2 = pi/2) does not give eq (2); with the names swapped it does.
    y, p, r = 0.3, 0.7, -0.4
    printed = rz(p + np.pi / 2) @ rx(np.pi / 2) @ rz(y + np.pi / 2) @ rx(np.pi / 2) @ rz(r)
    swapped = rz(y + np.pi / 2) @ rx(np.pi / 2) @ rz(p + np.pi / 2) @ rx(np.pi / 2) @ rz(r)
    assert not np.allclose(printed, gimbal([0, 0, 0, y, p, r]), atol=1e-3)
    assert np.allclose(swapped, gimbal([0, 0, 0, y, p, r]), atol=1e-14)


def test_eq1_matches_the_printed_matrix_and_its_factors(rng):
    for t1, t3 in rng.uniform(-3, 3, size=(100, 2)):
        c, s = joint_trig(np.array([t1, 0.0, t3, 0, 0, 0]))
        R = np.array(rotation_base_ee1(c, s)).reshape(3, 3)
        assert np.allclose(R, eq1_as_printed(t1, t3), atol=1e-15)
        assert np.allclose(R, rz(t1) @ rx(-t3), atol=1e-15)


def test_rotations_are_proper_over_10k_random_configurations(model, rng):
    q = random_q(rng, 10_000, scale=3.0)
    R = forward_kinematics(model, q).R_base_ee
    err = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max()
    assert err < 1e-14
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-14)


def test_eq4_composition(model, rng):
    # R_base_ee = Rz(t1) Rx(-t3) ee1_R_0g R_0g_ee, then S R S for a mirrored handle.
    Rm = np.array(model.ee1_R_0g).reshape(3, 3)
    S = np.diag([-1.0, 1.0, 1.0])
    for q in random_q(rng, 50):
        R = rz(q[0]) @ rx(-q[2]) @ Rm @ gimbal(q)
        if model.mirrored:
            R = S @ R @ S
        assert np.allclose(forward_kinematics(model, q).R_base_ee, R, atol=1e-14)


def test_orientation_is_independent_of_theta2(model, rng):
    q = random_q(rng, 500)
    q2 = q.copy()
    q2[:, 1] = rng.uniform(-1.5, 1.5, size=500)
    a = forward_kinematics(model, q).R_base_ee
    b = forward_kinematics(model, q2).R_base_ee
    assert np.abs(a - b).max() == 0.0
