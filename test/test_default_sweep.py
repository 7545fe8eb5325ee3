"""The default sweep reproduces the paper's workspace study (issue: workspace sweep)."""

import io
import json
import re

import pytest

from sinaflex_master_analysis.cli import main
from sinaflex_master_analysis.workspace.ceiling import ANALYTIC_BOUND

pytestmark = pytest.mark.slow


@pytest.fixture(scope='module')
def summary(tmp_path_factory):
    out = tmp_path_factory.mktemp('default_sweep')
    assert main(['sweep', '--out', str(out)], out=io.StringIO()) == 0
    return json.loads((out / 'summary.json').read_text()), out


def test_points_and_envelope_match_the_paper(summary):
    s, _ = summary
    assert abs(s['points'] / 508_200 - 1) <= 0.01
    for ours, paper in zip(s['extent_mm'], (574.0, 484.0, 560.0)):
        assert abs(ours / paper - 1) <= 0.05


def test_the_matching_reading_has_the_papers_gci_and_fraction(summary):
    s, _ = summary
    assert s['index'] == 'translational'
    assert s['reading_matching_the_paper'] == 'translational'
    assert abs(s['gci'] - 0.44) <= 0.02
    assert s['fraction_above_0_44'] > 0.5
    assert s['manipulability']['max'] < 0.95 and s['manipulability']['quantiles']['p95'] > 0.7


def test_the_full_jacobian_index_cannot_reach_the_papers_numbers(summary):
    s, _ = summary
    full = s['readings']['manipulability']
    assert full['max'] < ANALYTIC_BOUND and full['max'] < 0.44
    assert full['fraction_above_0_44'] == 0.0
    for unit in s['full_jacobian_index_by_length_unit'].values():
        assert unit['manipulability']['max'] < s['ceiling']['numerical']['superset'] + 1e-3


def test_the_report_is_complete(summary):
    s, out = summary
    html = (out / 'report.html').read_text()
    assert len(re.findall(r'<img alt="[^"<>]*" src="data:image/png;base64,', html)) == 5
    assert 'Which reading reproduces the paper' in html
