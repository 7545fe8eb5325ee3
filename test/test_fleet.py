"""Fleet replay: several bags, one task each on a real Dask cluster, equal to single replays."""

import io
import json
import os
import re
import shutil

import numpy as np
import pytest

from sinaflex_master_analysis.cli import EXIT_DAMAGED, main
from sinaflex_master_analysis.cli.common import InputError
from sinaflex_master_analysis.cli.fleet import expand_bags, session_names
from sinaflex_master_analysis.replay.synthetic_session import write_session
from sinaflex_master_kinematics.core.geometry import load_geometry


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp('bags')
    g = load_geometry()
    write_session(str(d / 'short.mcap'), g, seconds=1.5, rate_hz=200.0)
    write_session(str(d / 'long.mcap'), g, seconds=3.0, rate_hz=150.0, nan_every=97)
    write_session(str(d / 'whole.mcap'), g, seconds=3.0, rate_hz=200.0, chunk_size=1 << 14)
    data = (d / 'whole.mcap').read_bytes()
    (d / 'cut.mcap').write_bytes(data[:int(len(data) * 0.6)])     # damaged: truncated
    (d / 'junk.mcap').write_bytes(b'not a bag at all' * 64)         # unreadable
    return d


def run(argv):
    out = io.StringIO()
    return main(argv, out=out), out.getvalue()


def without_timings(obj):
    if isinstance(obj, dict):
        return {k: without_timings(v) for k, v in obj.items() if 'elapsed' not in k}
    if isinstance(obj, list):
        return [without_timings(v) for v in obj]
    return obj


def test_fleet_equals_single_replays_bag_for_bag(cluster, bags, tmp_path):
    # Sweeps first (numba's parallel loops) on both workers: a replay forks after them.
    code, _ = run(['study', '--vary', 'links.r_ee_m=0.08:0.12:6', '--grid', '3', '5', '5', '4',
                   '4', '--scheduler', cluster.address, '--out', str(tmp_path / 'study')])
    assert code == 0
    names = ['short', 'long', 'cut']
    singles = {}
    for n in names:
        code, _ = run(['replay', str(bags / f'{n}.mcap'), '--no-figures',
                       '--out', str(tmp_path / 'single' / n)])
        singles[n] = code
    assert singles == {'short': 0, 'long': 0, 'cut': EXIT_DAMAGED}
    argv = ['replay', *[str(bags / f'{n}.mcap') for n in names + ['junk']], '--no-figures',
            '--scheduler', cluster.address, '--out', str(tmp_path / 'fleet')]
    code, text = run(argv)
    assert code == EXIT_DAMAGED, text
    fleet = json.loads((tmp_path / 'fleet' / 'fleet.json').read_text())
    assert [s['name'] for s in fleet['sessions']] == names + ['junk']
    assert [s['status'] for s in fleet['sessions']] == ['ok', 'ok', 'damaged', 'error']
    assert fleet['sessions'][3]['error'] and fleet['counts'] == {'ok': 2, 'damaged': 1,
                                                                 'error': 1}
    workers = set(cluster.worker_addresses().values())
    assert fleet['scheduler'] == cluster.address and set(fleet['workers']) <= workers
    assert all(s['worker'] in workers for s in fleet['sessions'])
    for n in names:
        one, many = tmp_path / 'single' / n, tmp_path / 'fleet' / n
        a = json.loads((one / 'summary.json').read_text())
        b = json.loads((many / 'summary.json').read_text())
        assert without_timings(a) == without_timings(b)
        assert sorted(os.listdir(one)) == sorted(os.listdir(many))
        assert (one / 'samples.csv').read_bytes() == (many / 'samples.csv').read_bytes()
        with np.load(one / 'samples.npz') as x, np.load(many / 'samples.npz') as y:
            assert sorted(x.files) == sorted(y.files)
            for k in x.files:
                assert np.array_equal(x[k], y[k], equal_nan=True), k
    # The comparison: one row per session and handle, the union at least each session.
    table = {(t['session'], t['handle']): t for t in fleet['table'] if t['status'] != 'error'}
    for h, u in fleet['union_coverage'].items():
        for n in names:
            assert u['fraction'] >= table[(n, h)]['coverage_fraction'] - 1e-12
        a = json.loads((tmp_path / 'single' / 'short' / 'summary.json').read_text())
        assert table[('short', h)]['paired_samples'] == a['handles'][h]['paired_samples']
    html = (tmp_path / 'fleet' / 'report.html').read_text()
    assert 'Fleet replay' in html and 'junk' in html
    assert len(re.findall(r'<img alt="[^"<>]*" src="data:image/png;base64,', html)) == 2
    # The interactive views (test_reports_browser.py draws them in a browser).
    assert re.findall(r'<div id="(fl-[0-9]+)" class="sx-figure"', html) == ['fl-1', 'fl-2']


def test_fleet_report_without_interactive_views(cluster, bags, tmp_path):
    argv = ['replay', str(bags / 'short.mcap'), str(bags / 'long.mcap'), '--no-figures',
            '--no-interactive', '--scheduler', cluster.address, '--out', str(tmp_path)]
    code, text = run(argv)
    assert code == 0, text
    html = (tmp_path / 'report.html').read_text()
    assert 'class="sx-figure"' not in html and 'sxDraw' not in html
    assert len(re.findall(r'<img alt="[^"<>]*" src="data:image/png;base64,', html)) == 2
    # Each session's own page is a --no-interactive one too.
    assert 'sxDraw' not in (tmp_path / 'short' / 'report.html').read_text()


def test_bag_arguments_expand_to_a_fleet(bags, tmp_path):
    assert expand_bags([str(bags / 'short.mcap')]) == ([str(bags / 'short.mcap')], False)
    found, fleet = expand_bags([str(bags / 's*.mcap')])
    assert fleet and found == [str(bags / 'short.mcap')]
    folder = tmp_path / 'sessions'
    (folder / 'x').mkdir(parents=True)
    shutil.copy(bags / 'short.mcap', folder / 'x' / 'a.mcap')
    shutil.copy(bags / 'long.mcap', folder / 'b.mcap')
    found, fleet = expand_bags([str(folder)])
    assert fleet and found == [str(folder / 'b.mcap')]
    found, _ = expand_bags([str(bags / 'short.mcap'), str(bags / 'short.mcap')])
    assert found == [str(bags / 'short.mcap')]
    assert session_names(['a/x.mcap', 'b/x.mcap', 'c/y']) == ['x', 'x-2', 'y']
    with pytest.raises(InputError, match='no bag matches'):
        expand_bags([str(bags / 'nothing*.mcap')])


def test_fleet_refuses_write_bag(bags, tmp_path, capsys):
    code, _ = run(['replay', str(bags / 'short.mcap'), str(bags / 'long.mcap'),
                   '--write-bag', str(tmp_path / 'w'), '--out', str(tmp_path / 'o')])
    err = capsys.readouterr().err
    assert code == 3 and '--write-bag takes one bag' in err
