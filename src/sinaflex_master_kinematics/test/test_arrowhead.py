"""The batched RCM indices' arrowhead eigen-solver against LAPACK, and its premises."""

import numpy as np
import pytest

from sinaflex_master_kinematics.core import dexterity
from sinaflex_master_kinematics.core.dexterity import (_Arrowhead, arrowhead_extreme_eigenvalues,
                                                       dexterity_indices, rcm_gram_arrowhead,
                                                       singular_values)
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.jacobian import entries_of, jacobian_rcm_base

from kin_helpers import random_q

EPS = np.finfo(float).eps


def arrowhead_matrix(h1, h3, d, b1, b3):
    """The 6x6 arrowhead as a dense array, in its own basis."""
    n = np.shape(h1)[0]
    a = np.zeros((n, 6, 6))
    a[:, 0, 0], a[:, 1, 1] = h1, h3
    for i in range(4):
        a[:, 2 + i, 2 + i] = d[i]
        a[:, 2 + i, 0] = a[:, 0, 2 + i] = 0.0 if b1[i] is None else b1[i]
        a[:, 2 + i, 1] = a[:, 1, 2 + i] = b3[i]
    return a


def test_the_rcm_gram_has_the_structural_zeros(model, rng):
    q = random_q(rng, 5000)
    J = jacobian_rcm_base(model, q)
    G = np.swapaxes(J, 1, 2) @ J
    for i, j in ((0, 1), (0, 2), (1, 3), (1, 4), (1, 5), (3, 4), (4, 5)):
        assert np.abs(G[:, i, j]).max() < 1e-15, (i, j)
    for i in (3, 4, 5):
        assert np.abs(G[:, i, i] - 1.0).max() < 1e-15
    # ... so the arrowhead is an orthogonal change of basis of J^T J: same eigenvalues.
    arrow = arrowhead_matrix(*rcm_gram_arrowhead(entries_of(J)))
    assert np.allclose(np.linalg.eigvalsh(arrow), np.linalg.eigvalsh(G), rtol=0, atol=1e-14)


def test_the_ee_jacobian_does_not_have_that_structure(model, rng):
    # The fast path is for the RCM only: the EE point's gimbal columns move it.
    st = evaluate(model, random_q(rng, 10))
    G = np.swapaxes(st.jacobian_ee_base, 1, 2) @ st.jacobian_ee_base
    assert np.abs(G[:, 1, 3:]).max() > 1e-3


def test_schur_inertia_counts_the_eigenvalues_beyond_a_shift(model, rng):
    # The certificate's premise (Haynsworth): #eig(G) > x = #(d > x) + #eig(S(x)) > 0.
    J = jacobian_rcm_base(model, random_q(rng, 3000))
    parts = rcm_gram_arrowhead(entries_of(J))
    eig = np.linalg.eigvalsh(arrowhead_matrix(*parts))
    arrow = _Arrowhead.from_border(*parts)
    x = rng.uniform(-0.1, 3.5, size=eig.shape[0])
    tr, det = arrow.schur(x)
    positive_s = np.where(det < 0, 1, np.where(tr > 0, 2, 0))
    above = sum((di > x).astype(int) for di in parts[2]) + positive_s
    assert np.array_equal(above, (eig > x[:, None]).sum(axis=1))


def test_extreme_eigenvalues_match_lapack_where_certified(model, rng):
    q = np.concatenate([random_q(rng, 20000),
                        rng.uniform(*model.geometry.limits_array(), size=(20000, 6))])
    J = jacobian_rcm_base(model, q)
    # The caller's upper bound (Weyl): the largest eigenvalues of the two 3-row blocks.
    upper = sum(np.linalg.eigvalsh(b @ np.swapaxes(b, 1, 2))[:, -1]
                for b in (J[:, :3], J[:, 3:]))
    lmin, lmax, ok = arrowhead_extreme_eigenvalues(*rcm_gram_arrowhead(entries_of(J)),
                                                   upper=upper)
    eig = np.linalg.eigvalsh(np.swapaxes(J, 1, 2) @ J)
    assert ok.mean() > 0.95
    assert np.abs(lmax[ok] / eig[ok, -1] - 1.0).max() < 1e-11
    # Both are eigenvalues of a Gram matrix: absolute error ~ eps * lambda_max each.
    assert np.abs(lmin[ok] - eig[ok, 0]).max() < 50 * EPS * eig[:, -1].max()


def test_batched_rcm_indices_equal_lapack_within_the_gram_bound(model, rng):
    q = np.concatenate([random_q(rng, 20000),
                        rng.uniform(*model.geometry.limits_array(), size=(20000, 6))])
    st = evaluate(model, q)
    sv = singular_values(st.jacobian_rcm_base)
    idx = st.indices
    cond = sv[:, 0] / sv[:, -1]
    assert np.all(np.isfinite(idx.manipulability))
    assert np.abs(idx.sigma_max / sv[:, 0] - 1).max() < 1e-11
    # A Gram matrix squares the condition: sigma_min's relative error grows as eps cond^2.
    assert (np.abs(idx.sigma_min / sv[:, -1] - 1) / (EPS * cond ** 2)).max() < 50
    assert np.allclose(idx.yoshikawa, np.prod(sv, axis=1), rtol=1e-9, atol=0)
    ref = dexterity_indices(st.jacobian_rcm_base)      # the LAPACK path (J J^T)
    assert (np.abs(idx.manipulability / ref.manipulability - 1) / (EPS * cond ** 2)).max() < 50


@pytest.mark.parametrize('what', ['gimbal lock', 'theta2 - theta3 = pi/2', 'on the axis'])
def test_singular_configurations_fall_back_and_stay_exact(model, what):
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
    # An exact singularity reads ~sqrt(eps) instead of 0 through a Gram matrix (both paths).
    assert np.allclose(st.indices.manipulability, ref.manipulability, rtol=1e-6, atol=1e-7)
    assert np.allclose(st.indices.sigma_max, ref.sigma_max, rtol=1e-12)


def test_uncertified_rows_are_computed_by_lapack(model, rng, monkeypatch):
    q = random_q(rng, 2000)
    fast = evaluate(model, q).indices

    def nothing_certified(*args, **kwargs):
        lmin, lmax, ok = arrowhead_extreme_eigenvalues(*args, **kwargs)
        return lmin * 0.5, lmax * 2.0, np.zeros_like(ok)     # wrong values, not certified
    monkeypatch.setattr(dexterity, 'arrowhead_extreme_eigenvalues', nothing_certified)
    slow = evaluate(model, q).indices
    assert np.allclose(slow.sigma_min, fast.sigma_min, rtol=1e-8)
    assert np.allclose(slow.sigma_max, fast.sigma_max, rtol=1e-12)


def test_too_few_steps_are_not_certified(model, rng):
    # The certificate must reject values that have not converged.
    J = jacobian_rcm_base(model, random_q(rng, 2000))
    lmin, lmax, ok = arrowhead_extreme_eigenvalues(*rcm_gram_arrowhead(entries_of(J)),
                                                   steps=(0, 0))
    eig = np.linalg.eigvalsh(np.swapaxes(J, 1, 2) @ J)
    wrong = (np.abs(lmax / eig[:, -1] - 1) > 1e-11) | (np.abs(lmin - eig[:, 0])
                                                       > 50 * EPS * eig[:, -1])
    assert wrong.any()
    assert not (ok & wrong).any()


def test_rcm_translational_index_is_exact_where_the_3x3_closed_form_is_not(model, rng):
    # At the RCM, J_v's eigenvalues come from its structure (d1 _|_ d2, d3), not from Smith's
    # trigonometric form: equal to an SVD of J_v to ~eps, on both paths, at singularities too.
    q = np.concatenate([random_q(rng, 5000), np.tile([0.1, 0.3, 0.4, 0.2, 0.5, 0.3], (3, 1))])
    q[-2, 1] = q[-2, 2] + np.pi / 2                       # folded parallelogram
    q[-1, 2] = 1.0                                        # RCM on the theta1 axis
    q[-1, 1] = np.arcsin(-model.rcm_distance_m * np.cos(1.0) / model.upper_arm_length_m)
    st = evaluate(model, q)
    sv = np.linalg.svd(st.jacobian_rcm_base[:, :3, :3], compute_uv=False)
    ref = sv[:, -1] / sv[:, 0]
    got = st.indices.translational_inverse_condition
    assert np.allclose(got, ref, rtol=1e-13, atol=1e-15)
    assert got[-1] < 1e-7 and got[-2] < 1e-7
    for i in range(0, q.shape[0], 500):
        one = evaluate(model, q[i]).indices.translational_inverse_condition
        assert one == pytest.approx(got[i], rel=1e-14, abs=1e-16)


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_generated_steps_equal_the_methods_bit_for_bit(model, rng, dtype):
    J = jacobian_rcm_base(model, random_q(rng, 2000))
    arrow = _Arrowhead.from_border(*rcm_gram_arrowhead(entries_of(J))).astype(dtype)
    for x in (arrow.h1 * 3.0, arrow.h1 * 0.5, -1e-9 * arrow.h3):
        x = x.astype(dtype)
        with np.errstate(all='ignore'):
            fast, slow = arrow.fast_laguerre_step(x), arrow.laguerre_step(x)
            assert fast.dtype == dtype
            np.testing.assert_array_equal(fast, slow)
            for a, b in zip(arrow.fast_schur(x), arrow.schur(x)):
                np.testing.assert_array_equal(a, b)
    # The generated code frees what it no longer needs and updates in place what dies.
    step, _ = dexterity._generated(arrow)
    assert step is dexterity._generated(arrow.take(slice(0, 10)))[0]      # one per structure
