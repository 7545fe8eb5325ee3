"""Jacobians: geometric vs the paper's L-matrix method vs central finite differences of FK."""

import numpy as np

from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.jacobian import (homogeneous_and_lmatrix, jacobian_ee_base,
                                                      jacobian_in_ee_frame, jacobian_lmatrix,
                                                      jacobian_rcm_base, shift_reference_point)
from sinaflex_master_kinematics.core.kinematics import forward_kinematics

from kin_helpers import random_q, vee

H_STEP = 1e-6


def finite_difference_jacobians(model, q, h=H_STEP):
    """Central differences of FK: (J at the RCM, J at the EE), base-frame axes."""
    q = np.atleast_2d(q)
    n = q.shape[0]
    j_rcm, j_ee = np.zeros((n, 6, 6)), np.zeros((n, 6, 6))
    R0 = forward_kinematics(model, q).R_base_ee
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        a, b = forward_kinematics(model, q + dq), forward_kinematics(model, q - dq)
        j_rcm[:, :3, i] = (a.p_base_rcm_m - b.p_base_rcm_m) / (2 * h)
        j_ee[:, :3, i] = (a.p_base_ee_m - b.p_base_ee_m) / (2 * h)
        w = vee((a.R_base_ee - b.R_base_ee) / (2 * h) @ np.swapaxes(R0, 1, 2))
        j_rcm[:, 3:, i] = j_ee[:, 3:, i] = w
    return j_rcm, j_ee


def test_geometric_rcm_jacobian_matches_finite_differences(model, rng):
    q = random_q(rng, 400)
    fd_rcm, _ = finite_difference_jacobians(model, q)
    assert np.abs(jacobian_rcm_base(model, q) - fd_rcm).max() < 1e-6


def test_ee_jacobian_matches_finite_differences(model, rng):
    q = random_q(rng, 400)
    _, fd_ee = finite_difference_jacobians(model, q)
    assert np.abs(jacobian_ee_base(model, q) - fd_ee).max() < 1e-6


def test_lmatrix_method_equals_geometric_and_finite_differences(model, rng):
    q = random_q(rng, 400)
    j_l = jacobian_lmatrix(model, q)
    assert np.abs(j_l - jacobian_rcm_base(model, q)).max() < 1e-13
    fd_rcm, _ = finite_difference_jacobians(model, q)
    assert np.abs(j_l - fd_rcm).max() < 1e-6


def test_lmatrix_blocks_are_derivatives_of_h(model, rng):
    # Each 4x4 block L_i (eq 9) is dH/dtheta_i: check against differences of H itself.
    q = random_q(rng, 50)
    H, L = homogeneous_and_lmatrix(model, q)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = H_STEP
        Hp, _ = homogeneous_and_lmatrix(model, q + dq)
        Hm, _ = homogeneous_and_lmatrix(model, q - dq)
        assert np.abs((Hp - Hm) / (2 * H_STEP) - L[:, i]).max() < 1e-7
    assert np.allclose(H[:, :3, :3], forward_kinematics(model, q).R_base_ee, atol=1e-14)


def test_paper_layout(model, rng):
    q = random_q(rng, 100)
    J = jacobian_rcm_base(model, q)
    assert (J[:, :3, 3:] == 0.0).all()            # the gimbal does not move the RCM (eq 8)
    assert (J[:, 3:, 1] == 0.0).all()             # theta2 leaves the orientation unchanged
    norms = np.linalg.norm(J[:, 3:, [0, 2, 3, 4, 5]], axis=1)
    assert np.allclose(norms, 1.0, atol=1e-14)    # revolute axes are unit vectors


def test_scalar_path_equals_batch(model, rng):
    q = random_q(rng, 60)
    jr, je = jacobian_rcm_base(model, q), jacobian_ee_base(model, q)
    for i in range(0, 60, 5):
        assert np.array_equal(jacobian_rcm_base(model, q[i]), jr[i])
        assert np.allclose(jacobian_ee_base(model, q[i]), je[i], atol=1e-15, rtol=0)
    st = evaluate(model, q)
    assert np.array_equal(st.jacobian_rcm_base, jr)
    assert np.allclose(st.jacobian_ee_base, je, atol=1e-15, rtol=0)


def test_body_jacobian_gives_body_velocities(model, rng):
    # Body twist: R^T v and R^T w; check against finite differences expressed in ee axes.
    q = random_q(rng, 100)
    fk = forward_kinematics(model, q)
    fd_rcm, fd_ee = finite_difference_jacobians(model, q)
    Rt = np.swapaxes(fk.R_base_ee, 1, 2)
    body_rcm = jacobian_in_ee_frame(jacobian_rcm_base(model, q), fk.R_base_ee)
    assert np.abs(body_rcm[:, :3] - Rt @ fd_rcm[:, :3]).max() < 1e-6
    assert np.abs(body_rcm[:, 3:] - Rt @ fd_rcm[:, 3:]).max() < 1e-6
    # Body angular velocity is also vee(R^T dR) directly.
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = H_STEP
        dR = (forward_kinematics(model, q + dq).R_base_ee
              - forward_kinematics(model, q - dq).R_base_ee) / (2 * H_STEP)
        assert np.abs(vee(Rt @ dR) - body_rcm[:, 3:, i]).max() < 1e-6
    body_ee = jacobian_in_ee_frame(jacobian_ee_base(model, q), fk.R_base_ee)
    assert np.abs(body_ee[:, :3] - Rt @ fd_ee[:, :3]).max() < 1e-6


def test_shift_reference_point_is_rigid_body_velocity(rng):
    J = rng.normal(size=(20, 6, 6))
    r = rng.normal(size=(20, 3))
    shifted = shift_reference_point(J, r)
    for k in range(20):
        for i in range(6):
            v, w = J[k, :3, i], J[k, 3:, i]
            assert np.allclose(shifted[k, :3, i], v + np.cross(w, r[k]), atol=1e-14)
    assert np.array_equal(shifted[:, 3:], J[:, 3:])
