"""The RCM 6x6 extremes' arrowhead solver against LAPACK and an SVD, and its premises."""

import numpy as np
import pytest

from sinaflex_master_kinematics.core.dexterity import (EXTREME_RTOL, arrowhead_extreme_eigenvalues,
                                                       arrowhead_schur, dexterity_indices,
                                                       gram_eigenvalues, index_values,
                                                       rcm_gram_arrowhead)
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.jacobian import jacobian_rcm_base

from kin_helpers import random_q

EPS = np.finfo(float).eps


def configurations(model, rng, n):
    """Half spread wider than the limits, half inside them."""
    return np.concatenate([random_q(rng, n // 2),
                           rng.uniform(*model.geometry.limits_array(), size=(n - n // 2, 6))])


def weyl_upper(J):
    """Return the caller's upper bound: the largest eigenvalues of the two 3-row blocks, summed."""
    return sum(np.linalg.eigvalsh(b @ b.T)[-1] for b in (J[:3], J[3:]))


def test_the_rcm_gram_has_the_structural_zeros(model, rng):
    J = jacobian_rcm_base(model, random_q(rng, 3000))
    G = np.swapaxes(J, 1, 2) @ J
    for i, j in ((0, 1), (0, 2), (1, 3), (1, 4), (1, 5), (3, 4), (4, 5)):
        assert np.abs(G[:, i, j]).max() < 1e-15, (i, j)
    for i in (3, 4, 5):
        assert np.abs(G[:, i, i] - 1.0).max() < 1e-15


def test_the_schur_complement_gives_the_characteristic_polynomial(model, rng):
    # det(G - x) = det S(x) prod(d - x), G = J^T J built by numpy: the arrowhead is an
    # orthogonal change of basis of G (same spectrum) and the Schur complement is right.
    for J in jacobian_rcm_base(model, random_q(rng, 300)):
        a = rcm_gram_arrowhead(J)
        G = J.T @ J
        for x in rng.uniform(-0.2, 3.0, size=3):
            _, det_s = arrowhead_schur(a, x)
            got = det_s * np.prod([a[k] - x for k in range(2, 6)])
            assert got == pytest.approx(np.linalg.det(G - x * np.eye(6)), rel=1e-8, abs=1e-12)


def test_the_ee_jacobian_does_not_have_that_structure(model, rng):
    # The arrowhead route is for the RCM only: the EE point's gimbal columns move it.
    st = evaluate(model, random_q(rng, 10))
    G = np.swapaxes(st.jacobian_ee_base, 1, 2) @ st.jacobian_ee_base
    assert np.abs(G[:, 1, 3:]).max() > 1e-3


def test_schur_inertia_counts_the_eigenvalues_beyond_a_shift(model, rng):
    # The certificate's premise (Haynsworth): #eig(G) > x = #(d > x) + #eig(S(x)) > 0.
    for J in jacobian_rcm_base(model, random_q(rng, 1000)):
        a = rcm_gram_arrowhead(J)
        eig = np.linalg.eigvalsh(J.T @ J)
        x = rng.uniform(-0.1, 3.5)
        tr, det = arrowhead_schur(a, x)
        positive_s = 1 if det < 0 else (2 if tr > 0 else 0)
        above = sum(int(a[k] > x) for k in range(2, 6)) + positive_s
        assert above == int((eig > x).sum())


def test_extreme_eigenvalues_match_lapack_where_certified(model, rng):
    certified = 0
    for J in jacobian_rcm_base(model, configurations(model, rng, 3000)):
        lmin, lmax, ok = arrowhead_extreme_eigenvalues(rcm_gram_arrowhead(J), weyl_upper(J))
        eig = np.linalg.eigvalsh(J.T @ J)
        if ok:
            certified += 1
            assert abs(lmax / eig[-1] - 1.0) < 10 * EXTREME_RTOL
            # Both are eigenvalues of a Gram matrix: absolute error ~ eps * lambda_max each.
            assert abs(lmin - eig[0]) < 50 * EPS * eig[-1]
    assert certified > 0.95 * 3000


def test_rcm_indices_equal_an_svd_within_the_gram_bound(model, rng):
    q = configurations(model, rng, 4000)
    st = evaluate(model, q)
    sv = np.linalg.svd(st.jacobian_rcm_base, compute_uv=False)
    idx = st.indices
    cond = sv[:, 0] / sv[:, -1]
    assert np.all(np.isfinite(idx.manipulability))
    assert np.abs(idx.sigma_max / sv[:, 0] - 1).max() < 1e-11
    # A Gram matrix squares the condition: sigma_min's relative error grows as eps cond^2.
    assert (np.abs(idx.sigma_min / sv[:, -1] - 1) / (EPS * cond ** 2)).max() < 50
    assert np.allclose(idx.yoshikawa, np.prod(sv, axis=1), rtol=1e-9, atol=0)
    ref = dexterity_indices(st.jacobian_rcm_base)      # the general route (LAPACK, J J^T)
    assert (np.abs(idx.manipulability / ref.manipulability - 1) / (EPS * cond ** 2)).max() < 50


@pytest.mark.parametrize('what', ['gimbal lock', 'theta2 - theta3 = pi/2', 'on the axis'])
def test_singular_configurations_stay_exact(model, what):
    q = np.tile([0.1, 0.3, 0.4, 0.2, 0.5, 0.3], (4, 1))
    if what == 'gimbal lock':
        q[:, 4] = np.pi / 2          # pitch: yaw and roll axes aligned
    elif what == 'theta2 - theta3 = pi/2':
        q[:, 1] = q[:, 2] + np.pi / 2
    else:
        # The RCM on the theta1 axis: reach = L1 sin(theta2) + (L2 + d) cos(theta3) = 0.
        q[:, 2] = 1.0
        q[:, 1] = np.arcsin(-model.rcm_distance_m * np.cos(1.0) / model.upper_arm_length_m)
    st = evaluate(model, q)
    ref = dexterity_indices(st.jacobian_rcm_base)
    assert np.all(np.isfinite(st.indices.manipulability))
    # An exact singularity reads ~sqrt(eps) instead of 0 through a Gram matrix (both routes).
    assert np.allclose(st.indices.manipulability, ref.manipulability, rtol=1e-6, atol=1e-7)
    assert np.allclose(st.indices.sigma_max, ref.sigma_max, rtol=1e-12)


def test_an_uncertified_configuration_takes_lapacks_values(model):
    # At home every gimbal axis is a base axis: the border vanishes where the extremes meet
    # the diagonal (poles of S(x)), so the certificate cannot pass and index_values must give
    # LAPACK's numbers exactly. (Random configurations: none of 20,000 was uncertified.)
    J = jacobian_rcm_base(model, np.zeros(6))
    _, _, ok = arrowhead_extreme_eigenvalues(rcm_gram_arrowhead(J), weyl_upper(J))
    assert not ok
    eig = gram_eigenvalues(J)
    values = index_values(J, True)
    assert values[0] == np.sqrt(max(eig[0], 0.0)) and values[1] == np.sqrt(eig[5])


def test_a_wrong_start_is_not_certified(model, rng):
    # The certificate must reject values that are not the extremes: started inside the
    # spectrum, Laguerre's method finds some other eigenvalue.
    rejected = 0
    for J in jacobian_rcm_base(model, random_q(rng, 500)):
        eig = np.linalg.eigvalsh(J.T @ J)
        lmin, lmax, ok = arrowhead_extreme_eigenvalues(rcm_gram_arrowhead(J),
                                                       0.5 * (eig[2] + eig[3]))
        wrong = abs(lmax / eig[-1] - 1) > 1e-11 or abs(lmin - eig[0]) > 50 * EPS * eig[-1]
        assert not (ok and wrong)
        rejected += wrong
    assert rejected > 0


def test_rcm_translational_index_is_exact_where_the_3x3_closed_form_is_not(model, rng):
    # At the RCM, J_v's eigenvalues come from its structure (d1 _|_ d2, d3), not from Smith's
    # trigonometric form: equal to an SVD of J_v to ~eps, at singularities too.
    q = np.concatenate([random_q(rng, 3000), np.tile([0.1, 0.3, 0.4, 0.2, 0.5, 0.3], (3, 1))])
    q[-2, 1] = q[-2, 2] + np.pi / 2                       # folded parallelogram
    q[-1, 2] = 1.0                                        # RCM on the theta1 axis
    q[-1, 1] = np.arcsin(-model.rcm_distance_m * np.cos(1.0) / model.upper_arm_length_m)
    st = evaluate(model, q)
    sv = np.linalg.svd(st.jacobian_rcm_base[:, :3, :3], compute_uv=False)
    ref = sv[:, -1] / sv[:, 0]
    got = st.indices.translational_inverse_condition
    assert np.allclose(got, ref, rtol=1e-13, atol=1e-15)
    assert got[-1] < 1e-7 and got[-2] < 1e-7
