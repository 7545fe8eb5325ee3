"""evaluate(): one configuration and a batch run the same code, compiled or interpreted."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from sinaflex_master_kinematics.core.dexterity import INDEX_FIELDS
from sinaflex_master_kinematics.core.evaluation import HandleData, evaluate, evaluate_into

from kin_helpers import random_q

ARRAYS = ('R_base_ee', 'p_base_rcm_m', 'p_base_ee_m', 'pose_base_ee', 'jacobian_rcm_base',
          'jacobian_ee_base')


@pytest.mark.parametrize('point, length', [('rcm', 1.0), ('ee', 1.0), ('rcm', 0.001)])
def test_one_configuration_equals_its_row_of_the_batch(model, rng, point, length):
    q = random_q(rng, 200)
    batch = evaluate(model, q, index_point=point, characteristic_length_m=length)
    for i in range(0, 200, 9):
        one = evaluate(model, q[i], index_point=point, characteristic_length_m=length)
        for name in ARRAYS:
            np.testing.assert_array_equal(getattr(one, name), getattr(batch, name)[i])
        for name in INDEX_FIELDS:
            assert getattr(one.indices, name) == getattr(batch.indices, name)[i], name
        assert isinstance(one.indices.manipulability, float)
        assert one.within_limits == batch.within_limits[i]
        assert one.interference_free == batch.interference_free[i]


@pytest.mark.parametrize('ee', [False, True])
def test_a_tuple_of_floats_equals_the_array(model, rng, ee):
    # The node passes the pairer's tuple of floats, which the compiled call reads as it is;
    # any other tuple (ints, bools, numpy floats mixed in) goes through the array route.
    for row in random_q(rng, 30):
        ref = evaluate(model, row, ee_jacobian=ee)
        as_floats = tuple(row.tolist())
        mixed = (int(round(row[0])),) + tuple(np.float64(v) for v in row[1:])
        for q in (as_floats, tuple(row), mixed):
            one = evaluate(model, q, ee_jacobian=ee)
            ref_q = ref if q is not mixed else evaluate(model, np.array(mixed, float),
                                                        ee_jacobian=ee)
            for name in ARRAYS if ee else ARRAYS[:-1]:
                np.testing.assert_array_equal(getattr(one, name), getattr(ref_q, name))
            assert one.indices == ref_q.indices
            np.testing.assert_array_equal(np.asarray(one.q, float), np.asarray(q, float))
        assert (evaluate(model, as_floats, ee_jacobian=ee).jacobian_ee_base is None) != ee
    with pytest.raises(ValueError):
        evaluate(model, (0.1, 0.2, float('nan'), 0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        evaluate(model, ('a', 0.2, 0.3, 0.0, 0.0, 0.0))


def test_evaluate_into_reuses_one_data_and_equals_evaluate(model, rng):
    # The node's route: one HandleData per handle, overwritten every cycle.
    data = HandleData(model)
    views = None
    for row in random_q(rng, 40):
        for ee in (False, True):
            v = evaluate_into(model, data, tuple(row.tolist()), ee)
            ref = evaluate(model, row, ee_jacobian=ee)
            assert v is data.values and data.indices == ref.indices
            assert v == tuple(getattr(ref.indices, f) for f in INDEX_FIELDS)
            for name in ARRAYS if ee else ARRAYS[:-1]:
                np.testing.assert_array_equal(getattr(data, name), getattr(ref, name))
            assert (data.jacobian_ee_base is None) != ee
            assert data.within_limits == ref.within_limits
            np.testing.assert_array_equal(data.q, row)
            now = [getattr(data, a) for a in ARRAYS[:-1]]
            if views is not None:       # the same arrays, overwritten: nothing allocated
                assert all(a is b for a, b in zip(now, views))
            views = now
    with pytest.raises(ValueError, match='non-finite'):
        evaluate_into(model, data, (0.1, float('nan'), 0.3, 0.0, 0.0, 0.0))
    assert data.values is None
    with pytest.raises(ValueError, match='one configuration'):
        evaluate_into(model, data, np.zeros((2, 6)))
    with pytest.raises(ValueError, match='index_point'):
        HandleData(model, 'tip')
    scaled = HandleData(model, 'ee', 0.05)
    evaluate_into(model, scaled, random_q(rng, 1)[0])
    assert scaled.indices == evaluate(model, np.asarray(scaled.q), index_point='ee',
                                      characteristic_length_m=0.05).indices


def test_pose_is_the_position_and_the_quaternion_of_the_rotation(model, rng):
    from sinaflex_master_kinematics.core.kinematics import rotation_from_quaternion
    q = random_q(rng, 100)
    for state in [evaluate(model, q)] + [evaluate(model, row) for row in q[:20]]:
        pose = state.pose_base_ee
        np.testing.assert_array_equal(pose[..., :3], state.p_base_ee_m)
        quat = pose[..., 3:]
        np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=1e-15)
        assert (quat[..., 3] >= 0).all()
        # The other direction, written separately: the quaternion gives the rotation back.
        np.testing.assert_allclose(rotation_from_quaternion(quat), state.R_base_ee, atol=1e-14)


def test_options_shape_the_result(model, rng):
    q = random_q(rng, 50)
    lean = evaluate(model, q, keep_jacobians=False)
    assert lean.jacobian_rcm_base is None and lean.jacobian_ee_base is None
    full = evaluate(model, q)
    np.testing.assert_array_equal(lean.indices.manipulability, full.indices.manipulability)
    np.testing.assert_array_equal(lean.p_base_ee_m, full.p_base_ee_m)
    assert evaluate(model, q[0], ee_jacobian=False).jacobian_ee_base is None
    assert evaluate(model, q[0], ee_jacobian=False, index_point='ee').jacobian_ee_base is not None
    seen = []
    chunked = evaluate(model, q, chunk=16, progress=seen.append)
    assert seen == [16, 16, 16, 2]
    np.testing.assert_array_equal(chunked.indices.sigma_min, full.indices.sigma_min)
    assert evaluate(model, np.zeros((0, 6))).p_base_ee_m.shape == (0, 3)
    # Any array-like of 6 (a list, a strided view, integers) is one configuration.
    view = np.asfortranarray(q)[3]
    assert not view.flags.c_contiguous
    np.testing.assert_array_equal(evaluate(model, view).p_base_ee_m, full.p_base_ee_m[3])
    assert evaluate(model, [0, 1, 1, 0, 0, 0]).p_base_ee_m.shape == (3,)


@pytest.mark.parametrize('bad', [[0.0] * 5, [0, 0, float('nan'), 0, 0, 0],
                                 [[0] * 6, [0, 0, 0, 0, float('inf'), 0]]])
def test_bad_joints_raise_value_error(model, bad):
    with pytest.raises(ValueError):
        evaluate(model, bad)
    with pytest.raises(ValueError, match='index_point'):
        evaluate(model, np.zeros(6), index_point='tip')


INTERPRETED = r'''
import json, sys
import numpy as np
from sinaflex_master_kinematics.core.evaluation import HandleData, evaluate, evaluate_into
from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel
q = np.array(json.loads(sys.argv[1]))
out = {}
for h in ('left', 'right'):
    m = HandleModel.from_geometry(load_geometry(), h)
    for point in ('rcm', 'ee'):
        st = evaluate(m, q, index_point=point)
        out[h + point] = [getattr(st, a).tolist() for a in %r] + [
            getattr(st.indices, f).tolist() for f in %r]
print(json.dumps(out))
''' % (ARRAYS, INDEX_FIELDS)


def test_interpreted_equals_compiled(geometry, rng):
    # NUMBA_DISABLE_JIT=1 runs the same Python functions without compiling them: a debugger
    # can stop in them. The numbers must not depend on it.
    from sinaflex_master_kinematics.core.kinematics import HandleModel
    q = np.concatenate([random_q(rng, 40), [[0.0] * 6]])
    env = dict(os.environ, NUMBA_DISABLE_JIT='0' if os.environ.get('NUMBA_DISABLE_JIT') == '1'
               else '1')
    text = subprocess.run([sys.executable, '-c', INTERPRETED, json.dumps(q.tolist())],
                          env=env, capture_output=True, text=True, check=True).stdout
    other = json.loads(text)
    for h in ('left', 'right'):
        m = HandleModel.from_geometry(geometry, h)
        for point in ('rcm', 'ee'):
            st = evaluate(m, q, index_point=point)
            mine = [getattr(st, a) for a in ARRAYS]
            mine += [getattr(st.indices, f) for f in INDEX_FIELDS]
            for name, a, b in zip(ARRAYS + INDEX_FIELDS, mine, other[h + point]):
                np.testing.assert_array_equal(a, np.array(b), err_msg=f'{h} {point} {name}')
