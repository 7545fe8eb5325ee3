"""The workspace sweep against point-by-point scalar computations."""

import numpy as np
import pytest

from sinaflex_master_analysis.workspace.sweep import (GridError, envelope, grid_positions,
                                                      index_statistics, make_grid, run_sweep)
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.geometry import load_geometry, set_value
from sinaflex_master_kinematics.core.kinematics import HandleModel, forward_kinematics

SMALL = (3, 4, 4, 3, 3)


@pytest.fixture(scope='module')
def geometry():
    return load_geometry()


@pytest.fixture(scope='module', params=['right', 'left'])
def model(request, geometry):
    return HandleModel.from_geometry(geometry, request.param)


def full_grid(grid):
    axes = [grid.theta1, grid.theta2, grid.theta3, grid.yaw, grid.pitch]
    mesh = np.meshgrid(*axes, indexing='ij')
    return np.stack([m.ravel() for m in mesh], axis=1)


def test_small_grid_equals_point_by_point_scalar_computation(model):
    grid = make_grid(model.geometry, SMALL)
    res = run_sweep(model, grid, points=('rcm', 'ee'))
    assert res.q.shape[0] > 0
    for i in range(res.q.shape[0]):
        st = evaluate(model, np.append(res.q[i], 0.0))
        assert np.array_equal(st.p_base_ee_m, res.p_ee_m[i])
        assert np.array_equal(st.p_base_rcm_m, res.p_rcm_m[i])
        ind = st.indices
        assert res.readings['manipulability'][i] == pytest.approx(ind.manipulability,
                                                                  rel=1e-12)
        # The closed-form 3x3 eigenvalues lose accuracy to ~sqrt(eps) where two eigenvalues
        # coincide (the rotational block often has a double one): compare to 1e-7.
        assert res.readings['translational'][i] == pytest.approx(
            ind.translational_inverse_condition, rel=1e-7)
        assert res.readings['rotational'][i] == pytest.approx(
            ind.rotational_inverse_condition, rel=1e-7)
        assert res.readings['yoshikawa'][i] == pytest.approx(ind.yoshikawa, rel=1e-12)
        ee = evaluate(model, np.append(res.q[i], 0.0), index_point='ee').indices
        assert res.readings['manipulability_ee'][i] == pytest.approx(ee.manipulability,
                                                                     rel=1e-12)


def test_indices_are_invariant_under_theta1_and_roll(model, rng=np.random.default_rng(3)):
    # The sweep computes indices once per (theta2, theta3, yaw, pitch): check the premise.
    q = rng.uniform(-1, 1, size=(300, 6))
    q2 = q.copy()
    q2[:, 0] = rng.uniform(-1, 1, 300)
    q2[:, 5] = rng.uniform(-3, 3, 300)
    for point in ('rcm', 'ee'):
        a = evaluate(model, q, index_point=point).indices
        b = evaluate(model, q2, index_point=point).indices
        for name in ('manipulability', 'translational_inverse_condition',
                     'rotational_inverse_condition', 'yoshikawa'):
            assert np.allclose(getattr(a, name), getattr(b, name), rtol=1e-9)


def test_summary_statistics_follow_their_definitions(model):
    grid = make_grid(model.geometry, SMALL)
    res = run_sweep(model, grid)
    fk = forward_kinematics(model, np.concatenate([res.q, np.zeros((len(res.q), 1))], 1))
    env = envelope(res.p_ee_m)
    assert env['extent_mm'] == pytest.approx(list((fk.p_base_ee_m.max(0)
                                                   - fk.p_base_ee_m.min(0)) * 1000))
    v = res.readings['translational']
    s = index_statistics(v)
    assert s['gci'] == pytest.approx(float(np.sum(v) / len(v)), rel=1e-12)
    assert s['fraction_above_0_44'] == float(np.mean(v > 0.44))
    assert s['min'] == v.min() and s['max'] == v.max()


def test_interference_rule_removes_exactly_the_violating_configurations(geometry):
    g = set_value(set_value(geometry, 'interference.theta2_minus_theta3_rad.0', -0.3),
                  'interference.theta2_minus_theta3_rad.1', 0.25)
    model = HandleModel.from_geometry(g, 'right')
    grid = make_grid(g, SMALL)
    res = run_sweep(model, grid)
    every = full_grid(grid)
    d = every[:, 1] - every[:, 2]
    ok = (d >= -0.3) & (d <= 0.25)
    assert 0 < ok.sum() < len(every)
    assert res.removed_by_interference == int((~ok).sum())
    assert np.array_equal(res.q, every[ok])     # same points, same (C) order


def test_chunked_and_unchunked_are_identical(model):
    grid = make_grid(model.geometry, (4, 5, 5, 4, 3))
    a = run_sweep(model, grid, chunk=10**9, points=('rcm', 'ee'))
    b = run_sweep(model, grid, chunk=37, points=('rcm', 'ee'))
    assert np.array_equal(a.q, b.q) and np.array_equal(a.p_ee_m, b.p_ee_m)
    for k in a.readings:
        assert np.array_equal(a.readings[k], b.readings[k])
    p_ee, p_rcm = grid_positions(model, grid, chunk=11)
    assert np.array_equal(p_ee, a.p_ee_m) and np.array_equal(p_rcm, a.p_rcm_m)


def test_roll_multiplies_points_and_changes_no_value(model):
    grid = make_grid(model.geometry, SMALL)
    rolled = make_grid(model.geometry, SMALL, roll_count=3)
    a, b = run_sweep(model, grid), run_sweep(model, rolled)
    assert b.q.shape == (3 * a.q.shape[0], 6)
    assert np.allclose(b.p_ee_m[::3], a.p_ee_m, atol=1e-15)
    assert np.array_equal(b.readings['translational'][::3], a.readings['translational'])


def test_progress_counts_every_point(model):
    grid = make_grid(model.geometry, SMALL)
    seen = []
    res = run_sweep(model, grid, chunk=50, progress=seen.append)
    assert sum(seen) == res.q.shape[0]


@pytest.mark.parametrize('counts, message', [
    ((0, 1, 1, 1, 1), 'positive integer'), ((3, -2, 1, 1, 1), 'positive integer'),
    ((3, 3, 3, 3), '5 counts'), ((1000, 1000, 100, 10, 10), '--force')])
def test_invalid_grids(geometry, counts, message):
    with pytest.raises(GridError, match=message):
        make_grid(geometry, counts)


def test_default_grid_has_the_papers_size(geometry):
    grid = make_grid(geometry)
    res_points = grid_positions(HandleModel.from_geometry(geometry, 'right'), grid)[0]
    assert abs(len(res_points) / 508_200 - 1) <= 0.01


def test_occupied_cells_equal_a_2d_unique(rng=np.random.default_rng(5)):
    from sinaflex_master_analysis.reports.plots import occupied_cells
    pts = rng.normal(scale=0.2, size=(20000, 3))
    for i, j in ((0, 1), (1, 2)):
        ref = np.unique(np.floor(pts[:, [i, j]] / 0.02), axis=0) * 0.02
        assert np.array_equal(occupied_cells(pts, i, j, 0.02), ref)
