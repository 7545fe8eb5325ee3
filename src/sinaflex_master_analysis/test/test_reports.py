"""Reports: escaping, the data reductions behind the interactive views, the fixed figures."""

import io
import json
import re
from html.parser import HTMLParser

import numpy as np
import pytest

from sinaflex_master_analysis.cli import main
from sinaflex_master_analysis.reports import interactive, plots
from sinaflex_master_analysis.reports.html import Markup, escape, page, table

SMALL = ['--grid', '3', '4', '4', '3', '3']
HOSTILE = '<b>x</b><script>alert(1)</script>&"\''


class _Elements(HTMLParser):
    """Every start tag of a page, with the text directly inside b/script elements."""

    def __init__(self):
        super().__init__()
        self.tags, self.text_in, self._open = [], {}, []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self._open.append(tag)

    def handle_endtag(self, tag):
        if self._open and self._open[-1] == tag:
            self._open.pop()

    def handle_data(self, data):
        if self._open:
            self.text_in.setdefault(self._open[-1], []).append(data)


def _parse(text):
    p = _Elements()
    p.feed(text)
    return p


def test_table_and_page_escape_everything_but_markup():
    out = page(HOSTILE, [(HOSTILE, table((HOSTILE,), [(HOSTILE, Markup('<i>ok</i>'))]))])
    p = _parse(out)
    assert 'b' not in p.tags and 'script' not in p.tags       # nothing became markup
    assert p.tags.count('i') == 1                               # Markup stays markup
    assert out.count(escape(HOSTILE)) == 5                      # title, h1, h2, th, td
    assert escape(Markup('<b>')) == '<b>' and escape('<b>') == '&lt;b&gt;'


def _replay_summary(name):
    return {
        'bag': f'/data/{name}.mcap', 'duration_s': 1.0, 'elapsed_s': 0.1,
        'messages_read_per_topic': {name: 3, f'/left/{name}': 2},
        'damage': {'offset': 10, 'reason': name, 'messages_recovered': 5},
        'warning': {'index': 'translational', 'threshold': 0.1},
        'handles': {name: {'paired_samples': 1, 'manipulability': {'mean': 0.1},
                           'translational': {'mean': 0.2, 'min': 0.1},
                           'time_below_warning_s': 0.0, 'coverage': {'fraction': 0.1},
                           'rejected': {name: 1}}},
        'recorded_comparison': {name: {'recorded_messages': 1, 'matched_by_stamp': 1,
                                       'max_abs_difference': {'x': 0.0},
                                       'same_numbers': True}},
    }


def test_replay_page_escapes_topic_bag_and_handle_names():
    from sinaflex_master_analysis.reports.replay import render_html
    out = render_html(_replay_summary(HOSTILE), {})
    p = _parse(out)
    assert 'b' not in p.tags and 'script' not in p.tags
    assert HOSTILE not in out and out.count(escape(HOSTILE)) >= 5


def test_workspace_page_escapes_the_handle_and_geometry_source(tmp_path):
    from sinaflex_master_analysis.reports.workspace import render_html
    code = main(['sweep', *SMALL, '--no-figures', '--no-interactive', '--out', str(tmp_path)],
                out=io.StringIO())
    assert code == 0
    s = json.loads((tmp_path / 'summary.json').read_text())
    plain = _parse(render_html(s, {})).tags
    s['handle'] = s['geometry_source'] = HOSTILE
    out = render_html(s, {})
    assert _parse(out).tags == plain                              # the same elements
    assert HOSTILE not in out and out.count(escape(HOSTILE)) == 2


def test_plotly_text_is_escaped_and_the_json_cannot_close_its_script():
    fs = interactive.FigureSet('t')
    import plotly.graph_objects as go
    div = fs.figure(go.Figure(go.Scatter(x=[0], y=[0], name=interactive.text(HOSTILE))))
    assert '</script>' not in div[:div.rindex('</script>')]    # only the closing tag
    assert '<b>' not in div and 'alert(1)' in div              # text kept, tags not


def test_interactive_pages_embed_plotly_once_and_no_interactive_gives_none(tmp_path):
    for flag, n_js in (([], 1), (['--no-interactive'], 0)):
        out = tmp_path / str(n_js)
        assert main(['sweep', *SMALL, '--no-figures', *flag, '--out', str(out)],
                    out=io.StringIO()) == 0
        text = (out / 'report.html').read_text()
        assert text.count('<script data-plotly=') == n_js
        assert text.count('* plotly.js ') == n_js                 # one copy of the library
        assert text.count('sxDraw("') == 2 * n_js                # 3-D clouds, iso planes
        assert not re.search(r'<script[^>]+src=', text)          # nothing fetched
        assert 'Paper vs this sweep' in text                    # today's tables stay


def _plotly_version(js):
    return re.match(r'/\*\*\s*\* plotly\.js [^\n]*?v(\d+\.\d+\.\d+)\n', js).group(1)


def test_plotly_bundles_match_the_python_package_and_cannot_close_their_script():
    from plotly.offline import get_plotlyjs
    full = _plotly_version(get_plotlyjs())
    for name, covered in interactive.BUNDLES:
        got, js = interactive.plotly_bundle(covered)
        assert got == name
        # plotly's Python package writes figures for its own plotly.js: a bundle of another
        # release may read them differently (tools/plotly_bundles/build.sh rebuilds them).
        assert _plotly_version(js) == full, name
        for trace in covered - {'scatter'}:
            assert f'"{trace}"' in js, (name, trace)       # the trace type is registered
        assert not re.search(r'</script|<!--|<script', js, re.IGNORECASE), name
    # The smallest that covers the page; the full bundle for a trace type none has.
    assert interactive.plotly_bundle({'scatter', 'box'})[0] == 'plotly-2d.min.js'
    assert interactive.plotly_bundle({'scatter3d', 'contour'})[0] == 'plotly-3d.min.js'
    name, js = interactive.plotly_bundle({'scatter3d', 'surface'})
    assert name == 'plotly.min.js' and js == get_plotlyjs()


def test_a_page_embeds_the_bundle_of_its_trace_types():
    import plotly.graph_objects as go
    for traces, bundle in (([go.Scatter(x=[0], y=[0]), go.Box(y=[1, 2])], 'plotly-2d.min.js'),
                           ([go.Scatter3d(x=[0], y=[0], z=[0])], 'plotly-3d.min.js'),
                           ([go.Surface(z=[[0, 1], [1, 0]])], 'plotly.min.js')):
        fs = interactive.FigureSet('t')
        for t in traces:
            fs.figure(go.Figure(t))
        assert fs.tail().startswith(f'<script data-plotly="{bundle}">'), bundle


def test_voxel_representatives_keep_one_real_point_per_occupied_voxel(
        rng=np.random.default_rng(3)):
    p = rng.normal(size=(40_000, 3)) * [0.2, 0.1, 0.05]
    idx, edge = interactive.voxel_representatives(p, budget=5_000, seed=1)
    assert 0 < len(idx) <= 5_000 and edge > 0
    cells = np.floor((p - p.min(axis=0)) / edge).astype(np.int64)
    occupied = {tuple(c) for c in cells}                         # brute force, as sets
    chosen = [tuple(c) for c in cells[idx]]
    assert len(set(chosen)) == len(chosen) == len(occupied)
    # The edge is within 8 % of the smallest that fits: 8 % smaller does not.
    finer = np.floor((p - p.min(axis=0)) / (edge / 1.08)).astype(np.int64)
    assert len({tuple(c) for c in finer}) > 5_000
    # Seeded: the same seed chooses the same points; another seed other points.
    assert np.array_equal(idx, interactive.voxel_representatives(p, 5_000, seed=1)[0])
    assert not np.array_equal(idx, interactive.voxel_representatives(p, 5_000, seed=2)[0])
    small = p[:100]
    assert np.array_equal(interactive.voxel_representatives(small, 5_000)[0], np.arange(100))
    # Few distinct positions (as the RCM's): one point each, whatever their multiplicity.
    repeated = np.repeat(p[:300], 50, axis=0)
    idx, edge = interactive.voxel_representatives(repeated, budget=1_000)
    assert edge == interactive.DISTINCT_EDGE_M and len(idx) == 300
    assert len({tuple(r) for r in repeated[idx]}) == 300


def test_min_max_buckets_keep_every_buckets_extremes(rng=np.random.default_rng(4)):
    v = rng.random(100_003)
    v[77_777] = -1.0                                              # a one-sample dip
    keep = interactive._min_max_buckets(v, 500)
    assert len(keep) <= 4 * 500 and np.all(np.diff(keep) > 0)
    assert 77_777 in keep and np.argmax(v) in keep
    edges = np.linspace(0, len(v), 501).astype(int)
    for a, b in zip(edges[:-1], edges[1:]):
        inside = keep[(keep >= a) & (keep < b)]
        assert v[inside].min() == v[a:b].min() and v[inside].max() == v[a:b].max()


def test_below_spans_cover_the_time_below_the_threshold(rng=np.random.default_rng(5)):
    from sinaflex_master_analysis.reports.replay import time_below
    t = np.cumsum(rng.uniform(0.001, 0.003, 5_000))
    t[2_500:] += 0.5                                              # a gap longer than 0.1 s
    v = np.sin(t * 7.0) * 0.5 + 0.5
    spans, gap = interactive.below_spans(t, v, 0.2)
    assert gap == 0.0
    total = sum(b - a for a, b in spans) - 1e-3 * (v[-1] < 0.2)
    assert total == pytest.approx(time_below((t * 1e9).astype(np.int64), v, 0.2), abs=1e-5)
    for a, b in spans:                                            # a brute-force look
        inside = (t >= a) & (t < b)
        assert np.all(v[inside] < 0.2)
    merged, gap = interactive.below_spans(t, v, 0.2, max_spans=3)
    assert len(merged) <= 3 and gap > 0
    assert merged[0][0] == spans[0][0] and merged[-1][1] == spans[-1][1]


def test_slab_maps_equal_a_loop_over_the_points(rng=np.random.default_rng(6)):
    p = rng.uniform(-0.2, 0.3, size=(3_000, 3))
    v = rng.random(3_000)
    xs, ys, offsets, maps = interactive.slab_maps(p, v, 0, 2, 1, slabs=4, cell_m=0.05)
    lo, hi = p.min(axis=0), p.max(axis=0)
    width = (hi[1] - lo[1]) / 4
    for s in (0, 3):
        for a in (0, 5):
            for b in (1, 7):
                sel = [n for n in range(len(p))
                       if min(int((p[n, 1] - lo[1]) // width), 3) == s
                       and min(int((p[n, 0] - lo[0]) // 0.05), len(xs) - 1) == a
                       and min(int((p[n, 2] - lo[2]) // 0.05), len(ys) - 1) == b]
                if sel:
                    assert maps[s, b, a] == pytest.approx(v[sel].mean())
                else:
                    assert np.isnan(maps[s, b, a])
    assert offsets[0] == pytest.approx((lo[1] + width / 2) * 1000)


def test_coverage_grids_are_per_handle_and_match_the_occupied_cells(
        rng=np.random.default_rng(7)):
    left = rng.uniform([0.0, 0.0, -0.1], [0.3, 0.4, 0.1], size=(2_000, 3))
    right = left * [-1, 1, 1]                                     # mirrored, as the handles
    (img_l, img_r), lo = plots.occupancy_grids([left, right], 0, 1, 0.02)
    for pts, img in ((left, img_l), (right, img_r)):
        cells = plots.occupied_cells(pts, 0, 1, 0.02)
        k = np.round((cells - lo) / 0.02).astype(int)
        assert img.sum() == len(cells) and img[k[:, 1], k[:, 0]].all()
    assert not (img_l & img_r).any()                              # disjoint halves


def test_coverage_figure_draws_each_handles_reachable_cells(tmp_path, monkeypatch):
    left = np.array([[0.1, 0.1, 0.0], [0.2, 0.2, 0.0]])
    drawn = []
    real = plots.occupancy_grids
    monkeypatch.setattr(plots, 'occupancy_grids',
                        lambda sets, *a: drawn.append([s.copy() for s in sets]) or real(sets, *a))
    plots.replay_coverage({'left': left, 'right': left * [-1, 1, 1]},
                          {'left': left, 'right': left * [-1, 1, 1]}, 0.02,
                          str(tmp_path / 'c.png'))
    reach = [d[0] for d in drawn]
    assert len(reach) == 4                                        # 2 handles x 2 views
    assert np.all(reach[2][:, 0] < 0) and np.all(reach[0][:, 0] > 0)
