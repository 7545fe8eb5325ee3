"""sinaflex-workspace optimize: the search, its record, resume, and a real Dask cluster."""

import io
import json

import numpy as np
import pytest

from sinaflex_master_analysis.cli import main
from sinaflex_master_analysis.workspace.optimize import (dominates, evaluate_candidate,
                                                         load_space, pareto_numbers)
from sinaflex_master_kinematics.core.geometry import load_geometry, set_value

GRID = ['--grid', '3', '5', '5', '4', '4']
SPACE = """\
parameters:
  links.upper_arm_length_m: [0.12, 0.26]
  links.forearm_length_m: [0.10, 0.22]
  joint_limits_rad.theta2.1: [0.9, 1.5]
  joint_limits_rad.theta3.0: [0.0, 0.5]
constraints:
  min_envelope_mm: [400, 350, 400]
  max_total_arm_length_m: 0.42
  min_points: 100
objectives: [translational_gci, envelope_volume_m3]
"""


@pytest.fixture
def space(tmp_path):
    p = tmp_path / 'space.yaml'
    p.write_text(SPACE)
    return str(p)


def run(argv):
    out = io.StringIO()
    return main(argv, out=out), out.getvalue()


def essentials(record):
    """Return what must not depend on the cluster: each candidate's values, the front, the best."""
    keep = ('number', 'parameters', 'objectives', 'constraints', 'feasible', 'points',
            'extent_mm', 'error')
    return ([{k: e[k] for k in keep} for e in record['evaluations']], record['pareto'],
            record['best'])


def optimize(space, out, budget, *extra):
    code, text = run(['optimize', '--space', space, '--budget', str(budget), '--seed', '7',
                      '--batch-size', '4', *GRID, '--out', str(out), *extra])
    assert code == 0, text
    return json.loads((out / 'optimization.json').read_text()), text


def test_cluster_run_equals_local_run_and_resume_repeats_nothing(cluster, space, tmp_path):
    remote, text = optimize(space, tmp_path / 'remote', 8, '--scheduler', cluster.address)
    assert remote['complete'] and remote['scheduler'] == cluster.address
    workers = set(cluster.worker_addresses().values())
    assert set(remote['workers']) <= workers and len(remote['evaluations']) == 8
    assert all(e['worker'] in workers for e in remote['evaluations'])
    assert [e['number'] for e in remote['evaluations']] == list(range(8))
    assert 'best translational_gci' in text and (tmp_path / 'remote' / 'report.html').exists()
    local, _ = optimize(space, tmp_path / 'local', 8, '--workers', '1')
    assert len(local['workers']) == 1
    assert essentials(local) == essentials(remote)
    # A run stopped after 1 of 2 batches, resumed: the same 8 candidates, only the last 4
    # evaluated again (the first 4 keep their worker and timing).
    part, _ = optimize(space, tmp_path / 'part', 4, '--scheduler', cluster.address)
    resumed, text = optimize(space, tmp_path / 'part', 8, '--resume',
                             '--scheduler', cluster.address)
    assert resumed['evaluated_this_run'] == 4 and resumed['reused_from_previous_run'] == 4
    assert resumed['evaluations'][:4] == part['evaluations']
    assert essentials(resumed) == essentials(remote)
    again, _ = optimize(space, tmp_path / 'part', 8, '--resume',
                        '--scheduler', cluster.address)
    assert again['evaluated_this_run'] == 0 and again['evaluations'] == resumed['evaluations']


def test_record_checks_against_independent_computations(cluster, space, tmp_path):
    record, _ = optimize(space, tmp_path, 8, '--scheduler', cluster.address)
    objectives = record['objectives']
    evals = record['evaluations']
    # The front by brute force over the feasible candidates.
    feas = [e for e in evals if e['error'] is None and e['feasible']]
    vec = {e['number']: np.array([e['objectives'][k] for k in objectives]) for e in feas}
    brute = [n for n in vec if not any(np.all(vec[m] >= vec[n]) and np.any(vec[m] > vec[n])
                                       for m in vec if m != n)]
    assert record['pareto'] == brute
    # Each candidate is the sweep's answer for its geometry: the CLI sweep agrees.
    e = feas[0] if feas else evals[0]
    g = load_geometry()
    for k, v in e['parameters'].items():
        g = set_value(g, k, v)
    gpath = tmp_path / 'candidate.yaml'
    import yaml
    gpath.write_text(yaml.safe_dump(g.to_dict()))
    code, _ = run(['sweep', '--geometry', str(gpath), *GRID, '--no-figures',
                   '--out', str(tmp_path / 'sweep')])
    assert code == 0
    s = json.loads((tmp_path / 'sweep' / 'summary.json').read_text())
    assert e['points'] == s['points']
    assert e['objectives']['translational_gci'] == pytest.approx(s['gci'], rel=1e-12)
    assert e['objectives']['worst_index'] == pytest.approx(s['manipulability']['min'])
    assert e['objectives']['envelope_volume_m3'] == pytest.approx(
        np.prod(s['extent_mm']) * 1e-9, rel=1e-12)
    # Constraint values follow their definitions.
    c = e['constraints']
    assert c['envelope_x_mm'] == pytest.approx(400 - s['extent_mm'][0])
    total = g.upper_arm_length_m + g.forearm_length_m + g.rcm_offset_m
    assert c['total_arm_length_m'] == pytest.approx(total - 0.42)
    assert e['feasible'] == all(v <= 0 for v in c.values())
    # The default design is in the record, beside the search.
    assert record['default']['parameters'] == {} and record['default']['error'] is None


def test_pareto_and_dominance():
    assert dominates([1, 2], [1, 1]) and not dominates([1, 1], [1, 1])
    evals = [{'number': k, 'error': None, 'feasible': f, 'objectives': {'a': a, 'b': b}}
             for k, (a, b, f) in enumerate([(1, 5, True), (2, 4, True), (1, 4, True),
                                            (9, 9, False), (2, 5, True)])]
    assert pareto_numbers(evals, ['a', 'b']) == [4]
    assert pareto_numbers(evals[:3], ['a', 'b']) == [0, 1]


def test_invalid_candidate_is_recorded_not_fatal():
    g = load_geometry().to_dict()
    e = evaluate_candidate(g, {'joint_limits_rad.theta2.1': -2.0}, {})
    assert e['error'] and e['objectives'] is None and not e['feasible']


@pytest.mark.parametrize('text, message', [
    ('- 1\n- 2\n', 'expected a mapping'),
    ('parameters: {}\n', '"parameters" must map'),
    ('parameters:\n  links.nothing_m: [0, 1]\n', 'no such numeric geometry value'),
    ('parameters:\n  links.r_ee_m: [0.2, 0.1]\n', 'must be below'),
    ('parameters:\n  links.r_ee_m: [0.1, .inf]\n', 'finite number'),
    ('parameters:\n  links.r_ee_m: [0.1]\n', 'expected [min, max]'),
    ('parameters:\n  joint_limits_rad.theta2: [0.1, 0.2]\n', 'names a list'),
    ('parameters:\n  links.r_ee_m: [0.1, 0.2]\nobjectives: [speed]\n', 'unknown'),
    ('parameters:\n  links.r_ee_m: [0.1, 0.2]\nconstraints: {max_cost: 3}\n', 'unknown'),
    ('parameters:\n  links.r_ee_m: [0.1, 0.2]\nconstraints: {min_points: -1}\n', 'non-neg'),
    ('parameters: [\n', 'not valid YAML'),
    ('a: &a [*a, *a]\n', 'unknown key'),
    ('extra: 1\nparameters:\n  links.r_ee_m: [0.1, 0.2]\n', "unknown key 'extra'"),
])
def test_hostile_space_files_are_one_line(tmp_path, capsys, text, message):
    p = tmp_path / 'space.yaml'
    p.write_text(text)
    code, _ = run(['optimize', '--space', str(p), '--budget', '4', '--out', str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 3 and message in err, err
    assert len(err.strip().splitlines()) == 1 and 'Traceback' not in err


@pytest.mark.parametrize('how', ['binary', 'directory', 'missing', 'huge'])
def test_unreadable_space_files(tmp_path, capsys, how):
    p = tmp_path / 'space.yaml'
    if how == 'binary':
        p.write_bytes(b'\xff\xfe\x00parameters')
    elif how == 'directory':
        p.mkdir()
    elif how == 'huge':
        p.write_text('#' * (2 << 20))
    code, _ = run(['optimize', '--space', str(p), '--budget', '4', '--out',
                   str(tmp_path / 'o')])
    err = capsys.readouterr().err
    assert code == 3 and len(err.strip().splitlines()) == 1, err


def test_resume_refuses_another_seed_and_a_damaged_record(cluster, space, tmp_path, capsys):
    optimize(space, tmp_path, 4, '--scheduler', cluster.address)
    code, _ = run(['optimize', '--space', space, '--budget', '4', '--seed', '8',
                   '--batch-size', '4', *GRID, '--out', str(tmp_path), '--resume'])
    assert code == 3 and 'another seed' in capsys.readouterr().err
    record = json.loads((tmp_path / 'optimization.json').read_text())
    for damaged in ({**record, 'evaluations': [1, 2]}, [record]):
        (tmp_path / 'optimization.json').write_text(json.dumps(damaged))
        code, _ = run(['optimize', '--space', space, '--budget', '4', '--seed', '7',
                       '--batch-size', '4', *GRID, '--out', str(tmp_path), '--resume'])
        err = capsys.readouterr().err
        assert code == 3 and 'not a readable optimization record' in err, err
        assert len(err.strip().splitlines()) == 1
    (tmp_path / 'optimization.json').write_bytes(b'\xff\x00{')
    code, _ = run(['optimize', '--space', space, '--budget', '4', '--seed', '7',
                   '--batch-size', '4', *GRID, '--out', str(tmp_path), '--resume'])
    assert code == 3 and 'not a readable' in capsys.readouterr().err


def test_load_space_defaults(space):
    s = load_space(space, load_geometry())
    assert list(s.parameters) == ['links.upper_arm_length_m', 'links.forearm_length_m',
                                  'joint_limits_rad.theta2.1', 'joint_limits_rad.theta3.0']
    assert s.constraints['min_points'] == 100 and len(s.sha256) == 64


def test_paper_match_is_zero_at_the_paper_and_grows_away_from_it():
    from sinaflex_master_analysis.workspace.optimize import paper_distance
    at = {'gci': 0.44, 'fraction_above_0_44': 0.6, 'max': 0.9}
    assert paper_distance(at, [574, 484, 560]) == 0.0
    assert paper_distance({**at, 'gci': 0.45}, [574, 484, 560]) == pytest.approx(0.01)
    assert paper_distance(at, [574 * 1.1, 484, 560]) == pytest.approx(10 * 0.01)
    e = evaluate_candidate(load_geometry().to_dict(), {}, {}, counts=(3, 5, 5, 4, 4))
    assert e['objectives']['paper_match'] < 0
