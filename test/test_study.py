"""sinaflex-workspace study and sweep: the #11 input cases and the two-parameter figure."""

import io
import json

import numpy as np
import pytest

from sinaflex_master_analysis.cli import main

GRID = ['--grid', '3', '5', '5', '4', '4']


def run(argv):
    out = io.StringIO()
    return main(argv, out=out), out.getvalue()


def one_line_error(capsys, code, text):
    err = capsys.readouterr().err
    assert code == 3 and text in err, err
    assert len(err.strip().splitlines()) == 1 and 'Traceback' not in err


def test_characteristic_length_reaches_the_study(cluster, tmp_path):
    rows = {}
    for length in ('1', '0.01'):
        code, _ = run(['study', '--vary', 'links.r_ee_m=0.08:0.12:2', *GRID, '--index',
                       'manipulability', '--characteristic-length', length,
                       '--scheduler', cluster.address, '--out', str(tmp_path / length)])
        assert code == 0
        rows[length] = json.loads((tmp_path / length / 'study.json').read_text())['rows']
        code, _ = run(['sweep', *GRID, '--index', 'manipulability', '--no-figures',
                       '--characteristic-length', length, '--geometry',
                       str(_geometry_with(tmp_path, 'links.r_ee_m', 0.08)),
                       '--out', str(tmp_path / f'sweep{length}')])
        s = json.loads((tmp_path / f'sweep{length}' / 'summary.json').read_text())
        assert rows[length][0]['gci'] == pytest.approx(s['gci'], rel=1e-12)
    assert rows['1'][0]['gci'] != pytest.approx(rows['0.01'][0]['gci'], rel=1e-3)


def _geometry_with(tmp_path, key, value):
    import yaml
    from sinaflex_master_kinematics.core.geometry import load_geometry, set_value
    p = tmp_path / f'geometry-{value}.yaml'
    p.write_text(yaml.safe_dump(set_value(load_geometry(), key, value).to_dict()))
    return p


def test_two_parameter_study_draws_a_heat_map(cluster, tmp_path):
    code, text = run(['study', '--vary', 'links.upper_arm_length_m=0.15:0.25:3',
                      '--vary', 'interference.theta2_minus_theta3_rad.1=-1.95:0.5:2', *GRID,
                      '--scheduler', cluster.address, '--out', str(tmp_path)])
    assert code == 0 and 'keep no grid point' in text
    d = json.loads((tmp_path / 'study.json').read_text())
    empty = [r for r in d['rows'] if r['points'] == 0]
    assert len(empty) == 3 and all(r['gci'] is None for r in empty)
    assert d['best']['points'] > 0
    from sinaflex_master_analysis.reports.study import study_grid
    keys = d['varied']
    a, b, z = study_grid(keys, d['rows'], 'gci')
    assert z.shape == (3, 2) and np.isnan(z[:, 0]).all() and np.isfinite(z[:, 1]).all()
    assert (tmp_path / 'study.png').stat().st_size > 5000
    assert 'Design study' in (tmp_path / 'report.html').read_text()


def test_study_where_nothing_survives_the_interference_rule(cluster, tmp_path, capsys):
    code, _ = run(['study', '--vary', 'interference.theta2_minus_theta3_rad.1=-1.95:-1.94:2',
                   *GRID, '--scheduler', cluster.address, '--out', str(tmp_path)])
    one_line_error(capsys, code, 'no grid point survives the interference rule')


@pytest.mark.parametrize('argv, message', [
    (['sweep', '--grid', '65536', '65536', '65536', '65536', '1'], 'pass --force'),
    (['sweep', '--grid', '65536', '65536', '65536', '65536', '1', '--force'], 'more memory'),
    (['study', '--vary', 'links.r_ee_m=0.1:0.2:2', '--grid', '65536', '65536', '65536',
      '65536', '1'], 'pass --force'),
    (['study', '--vary', 'links.r_ee_m=0.1:0.2:2', *GRID, '--workers', '0'], 'from 1 to'),
])
def test_grid_and_cluster_options(tmp_path, capsys, argv, message):
    try:
        code, _ = run([*argv, '--out', str(tmp_path)])
    except SystemExit as exc:       # argparse: exit 2 with its usage line
        code = exc.code
        assert code == 2 and message in capsys.readouterr().err
        return
    one_line_error(capsys, code, message)


def test_sweep_refuses_a_summary_that_is_a_directory(tmp_path, capsys):
    (tmp_path / 'summary.json').mkdir()
    code, _ = run(['sweep', *GRID, '--out', str(tmp_path)])
    one_line_error(capsys, code, 'summary.json there is not a regular file')
    assert (tmp_path / 'summary.json').is_dir()
