"""sinaflex-workspace: outputs, report contents and error paths (in-process)."""

import io
import json
import os
import re

import numpy as np
import pytest

from sinaflex_master_analysis.cli import EXIT_INPUT, main

SMALL = ['--grid', '3', '4', '4', '3', '3']


def run(argv):
    out = io.StringIO()
    return main(argv, out=out), out.getvalue()


def test_sweep_writes_every_output(tmp_path):
    out = tmp_path / 'ws'
    code, text = run(['sweep', *SMALL, '--out', str(out)])
    assert code == 0 and 'report:' in text
    s = json.loads((out / 'summary.json').read_text())
    for key in ('points', 'extent_mm', 'bounding_box_m', 'gci', 'manipulability',
                'fraction_above_0_44', 'index', 'units', 'geometry', 'geometry_sha256',
                'grid', 'elapsed_s', 'readings'):
        assert key in s
    pts = np.load(out / 'points.npz')
    assert pts['q'].shape == (s['points'], 5)
    assert pts['p_ee_m'].shape == (s['points'], 3)
    assert s['gci'] == pytest.approx(float(pts['index_translational'].mean()), rel=1e-12)
    ext = (pts['p_ee_m'].max(0) - pts['p_ee_m'].min(0)) * 1000
    assert s['extent_mm'] == pytest.approx(ext.tolist())
    html = (out / 'report.html').read_text()
    for fig in ('fig3_workspace.png', 'fig4_index_cloud.png', 'fig5_iso_planes.png',
                'histogram.png'):
        assert (out / fig).stat().st_size > 1000
    # self-contained (plotly.js, embedded too, holds one such URI of its own)
    assert len(re.findall(r'<img alt="[^"<>]*" src="data:image/png;base64,', html)) == 5
    assert 'Paper vs this sweep' in html and 'length unit' in html
    assert '<link' not in html and 'src="http' not in html


def test_index_choice_and_characteristic_length(tmp_path):
    code, _ = run(['sweep', *SMALL, '--index', 'manipulability', '--characteristic-length',
                   '0.01', '--no-figures', '--out', str(tmp_path)])
    assert code == 0
    s = json.loads((tmp_path / 'summary.json').read_text())
    assert s['index'] == 'manipulability' and s['units']['characteristic_length_m'] == 0.01
    pts = np.load(tmp_path / 'points.npz')
    assert s['gci'] == pytest.approx(float(pts['index_manipulability'].mean()))


@pytest.mark.parametrize('argv, message', [
    (['sweep', '--grid', '0', '3', '3', '3', '3'], 'positive integer'),
    (['sweep', '--grid', '1000', '1000', '100', '10', '10'], '--force'),
    (['sweep', '--geometry', '/nonexistent.yaml'], 'geometry: cannot read'),
    (['sweep', *SMALL, '--out', '/proc/forbidden'], 'cannot write'),
    (['study', '--vary', 'links.upper_arm_length_m'], 'KEY=START:STOP:COUNT'),
    (['study', '--vary', 'links.nothing=0.1:0.2:2', *SMALL], 'no such'),
    (['study', '--vary', 'links.r_ee_m=-0.1:0.1:3', *SMALL], 'links.r_ee_m'),
])
def test_errors(argv, message, capsys, tmp_path):
    if '--out' not in argv:
        argv = argv + ['--out', str(tmp_path / 'o')]
    code, _ = run(argv)
    assert code == EXIT_INPUT
    assert message in capsys.readouterr().err


def test_broken_geometry_is_reported(tmp_path, capsys):
    g = tmp_path / 'g.yaml'
    g.write_text('format_version: 1\nlinks: {}\n')
    assert run(['sweep', '--geometry', str(g), '--out', str(tmp_path / 'o')])[0] == EXIT_INPUT
    assert 'missing key' in capsys.readouterr().err


def test_a_failed_run_leaves_no_summary(tmp_path, monkeypatch):
    # An interrupted sweep (Ctrl-C in the figures) must not leave a summary that looks
    # complete, not even one left by an earlier run in the same directory.
    out = tmp_path / 'ws'
    assert run(['sweep', *SMALL, '--no-figures', '--out', str(out)])[0] == 0
    assert (out / 'summary.json').exists()
    from sinaflex_master_analysis.reports import plots

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(plots, 'workspace_cloud', interrupted)
    code, _ = run(['sweep', *SMALL, '--out', str(out)])
    assert code == 130
    assert not (out / 'summary.json').exists()
    assert not [f for f in os.listdir(out) if f.startswith('.tmp-')]


def test_study_writes_table_and_plot(tmp_path):
    code, text = run(['study', '--vary', 'links.upper_arm_length_m=0.15:0.3:3', *SMALL,
                      '--out', str(tmp_path)])
    assert code == 0 and 'best GCI' in text
    d = json.loads((tmp_path / 'study.json').read_text())
    assert [r['links.upper_arm_length_m'] for r in d['rows']] == pytest.approx([0.15, 0.225, 0.3])
    assert (tmp_path / 'study.png').stat().st_size > 1000
    assert len((tmp_path / 'study.csv').read_text().splitlines()) == 4
    code, _ = run(['study', '--vary', 'links.upper_arm_length_m=0.2:0.3:2',
                   '--vary', 'links.r_ee_m=0.08:0.1:2', *SMALL, '--out', str(tmp_path)])
    assert code == 0 and len(json.loads((tmp_path / 'study.json').read_text())['rows']) == 4
