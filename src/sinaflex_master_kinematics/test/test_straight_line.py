"""The generated straight-line program equals the formulas it was traced from."""

import math

import numpy as np
import pytest

from sinaflex_master_kinematics.core.dexterity import (ARRAY_MATH, FLOAT_MATH, closed_form_indices,
                                                       rcm_gram_arrowhead)
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.jacobian import chain_entries, shift_entries
from sinaflex_master_kinematics.core.kinematics import joint_trig
from sinaflex_master_kinematics.core.straight_line import (BatchProgram, ScalarProgram,
                                                           scalar_program)
from sinaflex_master_kinematics.core.tracing import Trace

from kin_helpers import random_q


def interpreted(model, q, index_point, length, ee_jacobian):
    """The same quantities by the entry functions on Python floats (no tracing)."""
    c, s = [math.cos(x) for x in q], [math.sin(x) for x in q]
    r, p_rcm, p_ee, j_rcm = chain_entries(model, c, s)
    j_ee = shift_entries(j_rcm, tuple(a - b for a, b in zip(p_ee, p_rcm)))
    j_idx = j_rcm if index_point == 'rcm' else j_ee
    j_idx = tuple(e / length for e in j_idx[:18]) + tuple(j_idx[18:])
    closed = closed_form_indices(j_idx, FLOAT_MATH, index_point == 'rcm')
    trans, rot, yoshikawa, t_ic, r_ic = closed
    out = {'R_base_ee': r, 'p_base_rcm_m': p_rcm, 'p_base_ee_m': p_ee,
           'jacobian_rcm_base': j_rcm, 'translational': trans, 'rotational': rot,
           'yoshikawa': (math.nan if yoshikawa is None else yoshikawa,),
           'translational_inverse_condition': (t_ic,), 'rotational_inverse_condition': (r_ic,)}
    if ee_jacobian or index_point == 'ee':
        out['jacobian_ee_base'] = j_ee
    if length != 1.0 or index_point == 'ee':
        out['index_jacobian'] = j_idx
    return out


@pytest.mark.parametrize('index_point,length,ee_jacobian',
                         [('rcm', 1.0, True), ('rcm', 1.0, False), ('rcm', 0.1, True),
                          ('ee', 1.0, False), ('ee', 0.05, True)])
def test_program_equals_the_interpreted_formulas_bit_for_bit(model, rng, index_point, length,
                                                             ee_jacobian):
    program = ScalarProgram(model, index_point, length, ee_jacobian)
    for q in random_q(rng, 500).tolist():
        out = program(*q)
        ref = interpreted(model, q, index_point, length, ee_jacobian)
        assert set(ref) == set(program.layout)
        for name, (a, b) in program.layout.items():
            got, want = np.array(out[a:b]), np.array(ref[name], dtype=float)
            # Exact: the same operations in the same order (NaN = "not defined" for both).
            np.testing.assert_array_equal(got, want, err_msg=name)


@pytest.mark.parametrize('index_point,length,keep',
                         [('rcm', 1.0, False), ('rcm', 0.2, True), ('ee', 1.0, False)])
def test_batch_program_equals_the_interpreted_formulas_on_arrays(model, rng, index_point,
                                                                 length, keep):
    q = random_q(rng, 1000)
    c, s = joint_trig(q)
    program = BatchProgram(model, index_point, length, ee_jacobian=True, keep_jacobians=keep)
    out = program(c, s)
    r, p_rcm, p_ee, j_rcm = chain_entries(model, c, s)
    j_ee = shift_entries(j_rcm, tuple(a - b for a, b in zip(p_ee, p_rcm)))
    j_idx = j_rcm if index_point == 'rcm' else j_ee
    j_idx = tuple(e / length for e in j_idx[:18]) + tuple(j_idx[18:])
    trans, rot, yoshikawa, t_ic, r_ic = closed_form_indices(j_idx, ARRAY_MATH,
                                                            index_point == 'rcm')
    want = {'R_base_ee': r, 'p_base_rcm_m': p_rcm, 'p_base_ee_m': p_ee,
            'translational': trans, 'rotational': rot,
            'translational_inverse_condition': (t_ic,), 'rotational_inverse_condition': (r_ic,)}
    if keep:
        want.update(jacobian_rcm_base=j_rcm, jacobian_ee_base=j_ee)
    if index_point == 'rcm':
        want['yoshikawa'] = (yoshikawa,)
        h1, h3, d, b1, b3 = rcm_gram_arrowhead(j_idx)
        want['arrowhead'] = (h1, h3, *d, *b1[1:], *b3)
    else:
        want['index_jacobian'] = j_idx
        want['jacobian_ee_base'] = j_ee
    assert set(want) <= set(program.layout)
    for name, values in want.items():
        got = np.array(program.group(out, name))
        ref = np.array([np.broadcast_to(v, (1000,)) for v in values])
        np.testing.assert_array_equal(got, ref, err_msg=name)


def test_the_program_is_shorter_than_the_formulas_it_replaces(model):
    program = scalar_program(model)
    # Constants folded and repeats merged: FK + both Jacobians + the closed forms of the
    # indices in a few hundred operations (written out by hand, the formulas have ~600).
    assert 200 < program.n_operations < 400
    assert 'def program(q0, q1, q2, q3, q4, q5):' in program.source
    assert scalar_program(model) is program          # generated once


def test_evaluate_one_configuration_matches_the_batch(model, rng):
    q = random_q(rng, 200)
    batch = evaluate(model, q)
    for i in range(0, 200, 9):
        one = evaluate(model, q[i])
        # Poses and Jacobians are the same operations on floats and on arrays.
        np.testing.assert_array_equal(one.R_base_ee, batch.R_base_ee[i])
        np.testing.assert_array_equal(one.p_base_ee_m, batch.p_base_ee_m[i])
        np.testing.assert_array_equal(one.jacobian_rcm_base, batch.jacobian_rcm_base[i])
        np.testing.assert_array_equal(one.jacobian_ee_base, batch.jacobian_ee_base[i])
        # The 6x6 extremes: LAPACK here, the certified arrowhead solver there.
        assert one.indices.sigma_max == pytest.approx(batch.indices.sigma_max[i], rel=1e-11)
        assert one.indices.manipulability == pytest.approx(batch.indices.manipulability[i],
                                                           rel=1e-7)
        assert one.indices.yoshikawa == batch.indices.yoshikawa[i]
        assert one.within_limits == batch.within_limits[i]


def test_tracing_refuses_a_branch_on_a_value():
    t = Trace()
    x = t.symbol('x')
    with pytest.raises(TypeError, match='branches on a value'):
        if x > 0.0:
            pass


def test_tracing_folds_exact_identities_and_merges_repeats():
    t = Trace()
    x, y = t.symbol('x'), t.symbol('y')
    assert (x * 1.0 + 0.0) is x
    assert 0.0 * x == 0.0
    assert (x * y) is (y * x)                   # commutative operands in canonical order
    assert (x + -y).name == (x - y).name        # x + (-y) is x - y, exactly
    assert -(-x) is x
    assert t.text(-0.5) == '(-0.5)'             # -0.5 ** t would parse as -(0.5 ** t)
    z = x * y + x * y
    lines = t.live_lines([z])                   # dead code dropped
    assert lines == [('t0', 'x * y', ['x', 'y']), (z.name, 't0 + t0', ['t0', 't0'])]
