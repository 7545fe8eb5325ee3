"""Positions: P_RCM (derived in docs/kinematics.md), eq (5), mirroring, scalar vs batched."""

import math

import numpy as np
import pytest

from sinaflex_master_kinematics.core.geometry import load_geometry, set_value
from sinaflex_master_kinematics.core.kinematics import (HandleModel, as_joint_array,
                                                        forward_kinematics, interference_free,
                                                        link_points, quaternion_from_rotation,
                                                        rotation_from_quaternion, within_limits)

from kin_helpers import random_q, rx, rz


def test_rcm_hand_checked_value():
    # Right handle, L1 = 0.3, L2 + d = 0.35, shoulder (-0.25, 0, 0). At theta1 = 90 deg,
    # theta2 = 30 deg, theta3 = 0: reach = 0.3 sin 30 + 0.35 = 0.5, height = 0.3 cos 30.
    # theta1 = +90 deg turns the arm's forward direction +y into -x.
    g = load_geometry()
    g = set_value(set_value(set_value(g, 'links.upper_arm_length_m', 0.3),
                            'links.forearm_length_m', 0.3), 'links.rcm_offset_m', 0.05)
    right = HandleModel.from_geometry(g, 'right')
    fk = forward_kinematics(right, [math.pi / 2, math.pi / 6, 0.0, 0.3, -0.2, 0.1])
    expected = np.array([-0.25 - 0.5, 0.0, 0.3 * math.cos(math.pi / 6)])
    assert np.allclose(fk.p_base_rcm_m, expected, atol=1e-15)
    left = HandleModel.from_geometry(g, 'left')
    fk_left = forward_kinematics(left, [math.pi / 2, math.pi / 6, 0.0, 0.3, -0.2, 0.1])
    assert np.allclose(fk_left.p_base_rcm_m, expected * [-1, 1, 1], atol=1e-15)


def test_rcm_lies_on_the_extension_of_the_last_link(model, rng):
    q = random_q(rng, 200)
    pts = link_points(model, q)
    elbow, ee1, rcm = pts[:, 1], pts[:, 2], pts[:, 3]
    g = model.geometry
    link = ee1 - elbow
    assert np.allclose(np.linalg.norm(link, axis=1), g.forearm_length_m, atol=1e-14)
    ext = rcm - elbow
    assert np.allclose(np.cross(link, ext), 0.0, atol=1e-14)
    assert np.allclose(np.linalg.norm(ext, axis=1), g.rcm_distance_m, atol=1e-14)
    assert np.allclose(np.linalg.norm(elbow - pts[:, 0], axis=1), g.upper_arm_length_m)
    assert np.allclose(rcm, forward_kinematics(model, q).p_base_rcm_m, atol=1e-15)


def test_last_link_is_along_ee1_y_axis(model, rng):
    # Eq (1)'s frame: the last link (elbow -> ee1) is the ee1 y axis (theta1 and theta3 only).
    S = np.diag([-1.0, 1.0, 1.0])
    for q in random_q(rng, 50):
        pts = link_points(model, q)
        y_axis = (rz(q[0]) @ rx(-q[2]))[:, 1]
        if model.mirrored:
            y_axis = S @ y_axis
        d = (pts[2] - pts[1]) / model.geometry.forearm_length_m
        assert np.allclose(d, y_axis, atol=1e-14)


def test_rcm_is_independent_of_the_gimbal(model, rng):
    q = random_q(rng, 500)
    q2 = q.copy()
    q2[:, 3:] = random_q(rng, 500)[:, 3:]
    a = forward_kinematics(model, q).p_base_rcm_m
    b = forward_kinematics(model, q2).p_base_rcm_m
    assert np.abs(a - b).max() == 0.0


def test_ee_is_r_ee_from_the_rcm_along_the_handle_axis(model, rng):
    fk = forward_kinematics(model, random_q(rng, 2000))
    d = fk.p_base_ee_m - fk.p_base_rcm_m
    assert np.allclose(np.linalg.norm(d, axis=1), model.r_ee_m, atol=1e-15)
    assert np.allclose(d, model.r_ee_m * fk.R_base_ee[:, :, 2], atol=1e-15)  # eq (5)


def test_ee_is_independent_of_roll(model, rng):
    q = random_q(rng, 200)
    q2 = q.copy()
    q2[:, 5] += 1.234
    assert np.allclose(forward_kinematics(model, q).p_base_ee_m,
                       forward_kinematics(model, q2).p_base_ee_m, atol=1e-15)


def test_scalar_and_batched_paths_agree(model, rng):
    q = random_q(rng, 300)
    batch = forward_kinematics(model, q)
    for i in range(0, 300, 7):
        one = forward_kinematics(model, q[i])
        assert np.allclose(one.R_base_ee, batch.R_base_ee[i], atol=1e-15, rtol=0)
        assert np.allclose(one.p_base_rcm_m, batch.p_base_rcm_m[i], atol=1e-15, rtol=0)
        assert np.allclose(one.p_base_ee_m, batch.p_base_ee_m[i], atol=1e-15, rtol=0)


def test_left_is_the_mirror_image_of_right(geometry, rng):
    right = HandleModel.from_geometry(geometry, 'right')
    left = HandleModel.from_geometry(geometry, 'left')
    S = np.diag([-1.0, 1.0, 1.0])
    q = random_q(rng, 500)
    fr, fl = forward_kinematics(right, q), forward_kinematics(left, q)
    assert np.allclose(fl.p_base_rcm_m, fr.p_base_rcm_m @ S, atol=1e-15)
    assert np.allclose(fl.p_base_ee_m, fr.p_base_ee_m @ S, atol=1e-15)
    assert np.allclose(fl.R_base_ee, S @ fr.R_base_ee @ S, atol=1e-15)
    # At home the two handles sit on opposite sides of the console's y-z plane, the right one
    # on the surgeon's right (-x, the base x axis points to the surgeon's left).
    home = np.zeros(6)
    assert forward_kinematics(right, home).p_base_ee_m[0] < 0
    assert forward_kinematics(left, home).p_base_ee_m[0] > 0


def test_joint_array_validation():
    with pytest.raises(ValueError, match='6 values'):
        as_joint_array([0.0] * 5)
    with pytest.raises(ValueError, match='non-finite'):
        as_joint_array([0, 0, float('nan'), 0, 0, 0])
    with pytest.raises(ValueError, match=r'row 1, column 4'):
        as_joint_array([[0] * 6, [0, 0, 0, 0, float('inf'), 0]])


def test_limits_and_interference(geometry):
    lo, hi = geometry.theta2_minus_theta3_rad
    lower, upper = geometry.limits_array()
    mid = 0.5 * (np.array(lower) + np.array(upper))
    assert interference_free(geometry, mid)
    q = np.tile(mid, (4, 1))
    q[1, 1], q[2, 2], q[3, 0] = q[1, 2] + hi + 1e-9, q[2, 1] - lo + 1e-9, 10.0
    assert interference_free(geometry, q).tolist() == [True, False, False, True]
    assert within_limits(geometry, q).tolist()[0] is True
    assert not within_limits(geometry, q[3])
    assert within_limits(geometry, q[0])
    assert not within_limits(geometry, np.zeros(6))   # theta3 = 0 is below its lower limit


def test_quaternion_round_trip_and_handedness(model, rng):
    R = forward_kinematics(model, random_q(rng, 1000, scale=3)).R_base_ee
    quat = quaternion_from_rotation(R)
    assert np.allclose(np.linalg.norm(quat, axis=1), 1.0)
    assert (quat[:, 3] >= 0).all()
    assert np.allclose(rotation_from_quaternion(quat), R, atol=1e-14)
    # The one-matrix path (floats) and the batched path (arrays) agree.
    for i in range(0, 1000, 13):
        assert np.allclose(quaternion_from_rotation(R[i]), quat[i], atol=1e-15)
    # Hand-checked: +90 deg about z is (0, 0, sin 45, cos 45).
    Rz90 = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    assert np.allclose(quaternion_from_rotation(Rz90), [0, 0, math.sqrt(0.5), math.sqrt(0.5)])
