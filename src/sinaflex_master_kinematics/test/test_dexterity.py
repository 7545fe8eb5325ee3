"""Dexterity indices against hand-built matrices and closed forms."""

import math

import numpy as np
import pytest

from sinaflex_master_kinematics.core.dexterity import (dexterity_indices, gram_eigenvalues,
                                                       sym3_eigenvalues)
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.jacobian import jacobian_rcm_base

from kin_helpers import random_orthogonal, random_q


def built(rng, sv):
    return random_orthogonal(rng, 6) @ np.diag(sv) @ random_orthogonal(rng, 6).T


@pytest.mark.parametrize('sv', [[3.0, 2.5, 2.0, 1.5, 1.0, 0.5], [1.0] * 6,
                                [10.0, 1, 1, 1, 1, 0.01]])
def test_indices_of_matrices_with_known_singular_values(rng, sv):
    J = built(rng, sv)
    idx = dexterity_indices(J)
    assert idx.sigma_max == pytest.approx(max(sv), rel=1e-12)
    assert idx.sigma_min == pytest.approx(min(sv), rel=1e-9)
    assert idx.condition_number == pytest.approx(max(sv) / min(sv), rel=1e-9)
    assert idx.manipulability == pytest.approx(min(sv) / max(sv), rel=1e-9)
    assert idx.yoshikawa == pytest.approx(float(np.prod(sv)), rel=1e-9)
    assert idx.yoshikawa == pytest.approx(math.sqrt(np.linalg.det(J @ J.T)), rel=1e-9)


def test_block_indices_match_an_svd_of_the_blocks(rng):
    J = rng.normal(size=(500, 6, 6))
    idx = dexterity_indices(J)
    lin = np.linalg.svd(J[:, :3, :], compute_uv=False)
    ang = np.linalg.svd(J[:, 3:, :], compute_uv=False)
    assert np.allclose(idx.translational_inverse_condition, lin[:, -1] / lin[:, 0], atol=1e-12)
    assert np.allclose(idx.rotational_inverse_condition, ang[:, -1] / ang[:, 0], atol=1e-12)
    full = np.linalg.svd(J, compute_uv=False)
    assert np.allclose(idx.manipulability, full[:, -1] / full[:, 0], rtol=1e-8)
    one = dexterity_indices(J[17])
    for name in ('manipulability', 'translational_inverse_condition',
                 'rotational_inverse_condition', 'yoshikawa', 'sigma_min'):
        assert getattr(one, name) == pytest.approx(float(getattr(idx, name)[17]), rel=1e-12)


def test_singular_jacobian(rng):
    J = built(rng, [2, 1, 1, 1, 1, 0])
    idx = dexterity_indices(J)
    assert idx.sigma_min < 1e-7             # the Gram route reads ~1e-8 at an exact zero
    assert idx.manipulability < 1e-7
    assert idx.condition_number > 1e7
    Z = np.zeros((6, 6))
    z = dexterity_indices(Z)
    assert z.manipulability == 0.0 and z.condition_number == math.inf
    assert z.translational_inverse_condition == 0.0 and z.rotational_inverse_condition == 0.0


def test_characteristic_length_scales_the_linear_rows(rng):
    J = rng.normal(size=(6, 6))
    for length in (0.001, 0.1, 2.0):
        scaled = J.copy()
        scaled[:3] /= length
        ref = np.linalg.svd(scaled, compute_uv=False)
        idx = dexterity_indices(J, characteristic_length_m=length)
        assert idx.manipulability == pytest.approx(ref[-1] / ref[0], rel=1e-9)
        # The block indices are unit-free: unchanged by the length.
        assert idx.translational_inverse_condition == pytest.approx(
            dexterity_indices(J).translational_inverse_condition, rel=1e-12)
    for bad in (0.0, -1.0, float('nan'), float('inf')):
        with pytest.raises(ValueError, match='characteristic_length_m'):
            dexterity_indices(J, characteristic_length_m=bad)


def test_closed_form_symmetric_eigenvalues(rng):
    A = rng.normal(size=(1000, 3, 3))
    S = A @ np.swapaxes(A, 1, 2)
    ref = np.linalg.eigvalsh(S)
    got = np.array([sym3_eigenvalues(m[0, 0], m[1, 1], m[2, 2], m[0, 1], m[0, 2], m[1, 2])
                    for m in S])
    scale = ref[:, 2]
    assert np.abs(got[:, 0] - ref[:, 2]).max() / scale.max() < 1e-13
    assert np.abs((got[:, 1] - ref[:, 1]) / scale).max() < 1e-12
    assert np.abs((got[:, 2] - ref[:, 0]) / scale).max() < 1e-12
    assert sym3_eigenvalues(2.0, 2.0, 2.0, 0.0, 0.0, 0.0) == (2.0, 2.0, 2.0)


def test_gram_eigenvalues_match_the_svd(rng):
    for J in rng.normal(size=(300, 6, 6)):
        sv = np.linalg.svd(J, compute_uv=False)
        assert np.allclose(np.sqrt(gram_eigenvalues(J)[::-1]), sv, rtol=1e-9)


def test_yoshikawa_closed_form_of_the_handle(model, rng):
    # det J = det J_v * det [yaw pitch roll axes]; hand-derived in docs/kinematics.md:
    # |det J_v| = reach * L1 * (L2 + d) * |cos(theta2 - theta3)|, |det C| = |cos pitch|.
    q = random_q(rng, 300)
    st = evaluate(model, q)
    shoulder = np.array(model.shoulder_offset_m) * ([-1, 1, 1] if model.mirrored else 1)
    reach = np.linalg.norm((st.p_base_rcm_m - shoulder)[:, :2], axis=1)
    g = model.geometry
    expected = (reach * g.upper_arm_length_m * g.rcm_distance_m
                * np.abs(np.cos(q[:, 1] - q[:, 2])) * np.abs(np.cos(q[:, 4])))
    assert np.allclose(st.indices.yoshikawa, expected, rtol=1e-9)
    # Translational singular values: |reach| (theta1 swings the RCM sideways) and the 2x2
    # in-plane block of theta2, theta3.
    sv = np.linalg.svd(jacobian_rcm_base(model, q)[:, :3, :3], compute_uv=False)
    assert np.allclose(np.prod(sv, axis=1), reach * g.upper_arm_length_m * g.rcm_distance_m
                       * np.abs(np.cos(q[:, 1] - q[:, 2])), rtol=1e-9)
    assert np.allclose(np.min(np.abs(sv - reach[:, None]), axis=1), 0.0, atol=1e-12)


def test_gimbal_lock_and_folded_arm_are_singular(model):
    q = np.array([0.1, 0.3, 0.2, 0.4, math.pi / 2, 0.0])
    assert evaluate(model, q).indices.manipulability < 1e-7
    q = np.array([0.1, 0.3 + math.pi / 2, 0.3, 0.4, 0.2, 0.0])
    st = evaluate(model, q)
    assert st.indices.translational_inverse_condition < 1e-7
    assert not st.interference_free
