"""
The reports in a real headless browser (Debian's chromium over the DevTools protocol).

Each report page must load without a console error and without a single network request,
every interactive figure must draw (its screenshot is not blank, the 3-D scenes included:
their WebGL panes show), the linked views must follow each other, and the file must stay
within the size target. Chromium is installed with apt-get when missing and the tests run as
root (as CI does); elsewhere they skip, saying why. ``SINAFLEX_REQUIRE_BROWSER=1`` turns the
skip into a failure; ``SINAFLEX_SCREENSHOT_DIR=DIR`` keeps a screenshot of each page there.
"""

import io
import json
import os
import sys
import time

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import headless_browser as hb  # noqa: E402

from sinaflex_master_analysis.reports.interactive import PAGE_BUDGET_BYTES  # noqa: E402

HOSTILE = '<b>x</b><img src=x onerror="console.error(1)">'
# The figures in view drew (or one failed); "drawing" while one near the view is drawn.
FIGURES_DRAWN = ("document.body && ['rendered', 'failed'].indexOf("
                 "document.body.dataset.figures) >= 0")
HOSTILE_FILE = 'a <b>&"x'           # a session (file) name with HTML in it


@pytest.fixture(scope='module')
def browser():
    exe = hb.find_chromium()
    notes = []
    if exe is None:
        exe = hb.install_chromium(notes.append)
    if exe is None:
        reason = ('no headless browser: chromium is not installed and could not be installed '
                  f'({"; ".join(notes)}); install Debian\'s chromium to run these tests')
        if os.environ.get('SINAFLEX_REQUIRE_BROWSER') == '1':
            pytest.fail(reason)
        print(f'\nSKIPPED: {reason}', file=sys.stderr)
        pytest.skip(reason)
    b = hb.Browser(exe)
    yield b
    b.close()


def _cli(*argv):
    """Run one sinaflex-workspace verb in its own process, as a user does; assert it succeeded."""
    r = hb.run_workspace_cli(*argv)
    assert r.returncode == 0, r.stderr[-2000:]


@pytest.fixture(scope='module')
def reports(tmp_path_factory, cluster):
    """Write the default sweep (its size matters), a short replay, an optimisation, a fleet."""
    base = tmp_path_factory.mktemp('reports')
    _cli('sweep', '--out', str(base / 'workspace'))
    bag = str(base / 'session.mcap')
    _cli('synthetic-bag', bag, '--seconds', '6', '--rate-hz', '200')
    _cli('replay', bag, '--out', str(base / 'replay'))
    # A small fleet: the session above and a shorter one, named so a hostile name shows.
    short = str(base / f'{HOSTILE_FILE}.mcap')
    _cli('synthetic-bag', short, '--seconds', '2', '--rate-hz', '200')
    _cli('replay', bag, short, '--no-figures', '--scheduler', cluster.address,
         '--out', str(base / 'fleet'))
    (base / 'space.yaml').write_text(hb.SMALL_DESIGN_SPACE)
    _cli('optimize', '--space', str(base / 'space.yaml'), '--budget', '8', '--batch-size', '4',
         '--workers', '1', '--grid', '3', '5', '5', '4', '4', '--out', str(base / 'optimize'))
    return {'workspace': base / 'workspace' / 'report.html',
            'replay': base / 'replay' / 'report.html',
            'optimize': base / 'optimize' / 'report.html',
            'fleet': base / 'fleet' / 'report.html'}


FIGURE_BOXES = """Array.from(document.querySelectorAll('.sx-figure')).map(function (d) {
  var r = d.getBoundingClientRect();
  return {id: d.id, x: r.left + window.scrollX, y: r.top + window.scrollY, w: r.width,
          h: r.height, drawn: !!d._fullLayout, webgl: d.querySelectorAll('canvas').length,
          traces: (d.data || []).length,
          scale: Math.max.apply(null, [0].concat(Array.from(d.querySelectorAll('canvas'))
            .filter(function (c) { return c.clientWidth > 0; })
            .map(function (c) { return c.width / c.clientWidth; })))};
})"""


def _check_page(browser, path, expected_figures, name, bundle):
    size = path.stat().st_size
    assert size <= PAGE_BUDGET_BYTES, f'{name}: {size:,} bytes'
    visit = browser.open(path.as_uri(), wait_for=FIGURES_DRAWN, timeout=150)
    try:
        assert visit.evaluate('document.body.dataset.figures') == 'rendered'
        # One plotly.js, the smallest bundle with the page's trace types.
        assert visit.evaluate("Array.from(document.querySelectorAll('script[data-plotly]'))"
                              ".map(function (s) { return s.dataset.plotly; })") == [bundle]
        # Figures draw as they come near the view (one viewport height around it): those in
        # view are drawn, those two viewports further down are not, until scrolled to.
        view = visit.evaluate('window.innerHeight')
        for b in visit.evaluate(FIGURE_BOXES):
            if b['y'] + b['h'] < view:
                assert b['drawn'], f"{b['id']} is in view and not drawn"
            elif b['y'] > 2.2 * view:
                assert not b['drawn'], f"{b['id']} is far below the view and drawn"
        visible_s = visit.ready_s
        drawn_after_scroll = {}
        for fid in expected_figures:
            t0 = time.monotonic()
            at = visit.evaluate('(function () { var t = performance.now(); document.'
                                f'getElementById({json.dumps(fid)}).scrollIntoView(); '
                                'return t; })()')
            # Its own mark: scrolling to it may bring the next one near, drawn after it.
            while visit.evaluate(f'document.getElementById({json.dumps(fid)}).dataset.drawn '
                                 "!== 'yes'"):
                assert visit.evaluate('document.body.dataset.figures') != 'failed', fid
                assert time.monotonic() - t0 < 150, f'{fid} not drawn after scrolling to it'
                time.sleep(0.05)
            # On the page's clock (an evaluate waits while the page draws the next one).
            drawn_after_scroll[fid] = max(0.0, visit.evaluate(
                f'window.sxDrawnAt[{json.dumps(fid)}]') - at) / 1000
        while visit.evaluate('document.body.dataset.figures') == 'drawing':
            assert time.monotonic() - t0 < 150, 'still drawing'
            time.sleep(0.05)
        visit.evaluate('window.scrollTo(0, 0)')
        assert visit.evaluate('document.body.dataset.figures') == 'rendered'
        assert visit.console_errors() == []
        assert visit.network_requests() == []
        boxes = visit.evaluate(FIGURE_BOXES)
        assert [b['id'] for b in boxes] == expected_figures
        shots = {}
        for b in boxes:
            assert b['drawn'] and b['traces'] > 0 and b['w'] > 500 and b['h'] > 300, b
            png = visit.screenshot((b['x'], b['y'], b['w'], b['h']))
            shots[b['id']] = png
            # A figure of lines on white inks ~5 % of its box; its axes alone under 1 %.
            assert hb.ink_fraction(png) > 0.02, f"{b['id']} is blank"
            assert hb.distinct_colours(png) > 40, f"{b['id']} has almost no colours"
            if b['webgl']:
                # WebGL at the screen's pixel ratio (headless: 1), not plotly's default 2x.
                assert b['scale'] == pytest.approx(
                    visit.evaluate('window.devicePixelRatio'), abs=0.02), b
                # The scene's middle: the WebGL panes and points, not the legend or the
                # colour bar (plain SVG, drawn even when WebGL fails).
                from PIL import Image
                img = Image.open(io.BytesIO(png))
                w, h = img.size
                mid = io.BytesIO()
                img.crop((int(w * 0.3), int(h * 0.3), int(w * 0.7), int(h * 0.7))).save(
                    mid, 'PNG')
                assert hb.ink_fraction(mid.getvalue(), tolerance=6) > 0.3, \
                    f"{b['id']}: the 3-D scene did not draw"
        keep = os.environ.get('SINAFLEX_SCREENSHOT_DIR')
        if keep:
            os.makedirs(keep, exist_ok=True)
            for fid, png in shots.items():
                with open(os.path.join(keep, f'{name}-{fid}.png'), 'wb') as f:
                    f.write(png)
        print(f'\n{name}: {size / 1e6:.2f} MB, load event {visit.load_s:.2f} s, the figures '
              f'in view drawn {visible_s:.2f} s after navigation; scrolled to, each drawn in '
              + ', '.join(f'{k} {v:.2f} s' for k, v in drawn_after_scroll.items()),
              file=sys.stderr)
        return visit
    except BaseException:
        visit.close()
        raise


def test_workspace_report_in_a_browser(browser, reports):
    visit = _check_page(browser, reports['workspace'], ['ws-1', 'ws-2'], 'workspace',
                        'plotly-3d.min.js')
    try:
        # The colour menu: each index recolours every cloud; the iso-plane sliders: one slab
        # visible per plane whichever step is chosen.
        menu = visit.evaluate("""(function () {
          var gd = document.getElementById('ws-1'), out = [];
          var buttons = gd.layout.updatemenus[0].buttons;
          return buttons.reduce(function (p, b) {
            return p.then(function () { return Plotly.restyle(gd, b.args[0], b.args[1]); })
              .then(function () {
                out.push([b.label, gd.data[0].marker.colorbar.title.text,
                          gd.data[1].marker.color[7] === b.args[0]['marker.color'][1][7]]);
              });
          }, Promise.resolve()).then(function () { return out; });
        })()""")
        assert [a for a, _, _ in menu] == ['translational', 'manipulability', 'rotational']
        assert all(a == b and same for a, b, same in menu), menu
        visible = visit.evaluate("""(function () {
          var gd = document.getElementById('ws-2'), s = gd.layout.sliders;
          var steps = s.map(function (sl) { return sl.steps[1]; });
          return steps.reduce(function (p, st) {
            return p.then(function () { return Plotly.restyle(gd, st.args[0], st.args[1]); });
          }, Promise.resolve()).then(function () {
            return gd.data.map(function (t) { return t.visible === true; }); });
        })()""")
        per = len(visible) // 3
        for k in range(3):
            assert visible[k * per:(k + 1) * per] == [i == 1 for i in range(per)]
        assert visit.console_errors() == []
    finally:
        visit.close()


def test_replay_report_in_a_browser_with_linked_views(browser, reports):
    visit = _check_page(browser, reports['replay'], ['rp-paths', 'rp-timeline'], 'replay',
                        'plotly-3d.min.js')
    try:
        samples = np.load(reports['replay'].parent / 'samples.npz')
        t0 = min(samples['left_t_ns'][0], samples['right_t_ns'][0])
        # Hover near 3 s: each handle's cursor goes to its first path sample at or after the
        # time under the mouse (the timeline's sample nearest 3 s).
        x, y = visit.evaluate("""(function () {
          var tl = document.getElementById('rp-timeline');
          window.sxHovered = null;
          tl.on('plotly_hover', function (ev) { window.sxHovered = ev.points[0].x; });
          tl.scrollIntoView();
          var r = tl.getBoundingClientRect(), fl = tl._fullLayout;
          return [r.left + fl._size.l + fl.xaxis.l2p(3.0),
                  r.top + fl._size.t + fl.yaxis._offset - fl._size.t + fl.yaxis._length / 2];
        })()""")
        visit.mouse_move(x, y)
        deadline = time.monotonic() + 10
        while visit.evaluate('window.sxHovered') is None and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
        hovered, got = visit.evaluate("""[window.sxHovered,
          document.getElementById('rp-paths').data
            .filter(function (t) { return /cursor/.test(t.name); })
            .map(function (t) { return [t.x[0], t.y[0], t.z[0]]; })]""")
        assert hovered == pytest.approx(3.0, abs=0.01) and len(got) == 2
        for h, xyz in zip(('left', 'right'), got):
            t = (samples[f'{h}_t_ns'] - t0) / 1e9
            step = int(np.ceil(len(t) / 6000))
            sel = np.arange(0, len(t), step)
            k = sel[np.searchsorted(np.round(t[sel], 4), hovered)]
            assert xyz == pytest.approx(samples[f'{h}_p_ee_m'][k] * 1000, abs=0.01)
        # Zoom the timeline to 1..2 s: the window traces hold the path inside it.
        lengths = visit.evaluate("""(function () {
          var tl = document.getElementById('rp-timeline');
          return Plotly.relayout(tl, {'xaxis.range': [1.0, 2.0]}).then(function () {
            var p = document.getElementById('rp-paths');
            return p.data.filter(function (t) { return /time window/.test(t.name); })
                         .map(function (t) { return t.x.length; }); });
        })()""")
        assert len(lengths) == 2 and all(n > 10 for n in lengths)
        assert visit.console_errors() == []
    finally:
        visit.close()


def test_optimize_report_in_a_browser(browser, reports):
    visit = _check_page(browser, reports['optimize'], ['opt-1'], 'optimize', 'plotly-2d.min.js')
    try:
        record = json.loads((reports['optimize'].parent / 'optimization.json').read_text())
        traces = visit.evaluate("""document.getElementById('opt-1').data.map(function (t) {
            return [t.name, t.hovertext || []]; })""")
        names = [n for n, _ in traces]
        assert 'Pareto front' in names and 'default design' in names
        assert any(n.startswith("paper") for n in names)
        # Every candidate's hover names its parameters with the values in the record.
        by_number = {e['number']: e for e in record['evaluations']}
        seen = 0
        for _, texts in traces:
            for t in texts:
                if '#: ' not in t or '#: -' in t:
                    continue
                number = int(t.split('#: ')[1].split('<br>')[0])
                for key, value in by_number[number]['parameters'].items():
                    assert f'{key}: {value:.6g}' in t
                seen += 1
        ok = [e for e in record['evaluations'] if e['error'] is None]
        assert seen == len(ok)
        # A real pointer over the default design shows its hover label.
        x, y = visit.evaluate("""(function () {
          var gd = document.getElementById('opt-1'); gd.scrollIntoView();
          var t = gd._fullData.filter(function (t) { return t.name === 'default design'; })[0];
          var xa = gd._fullLayout[t.xaxis.replace('x', 'xaxis')];
          var ya = gd._fullLayout[t.yaxis.replace('y', 'yaxis')];
          var r = gd.getBoundingClientRect();
          return [r.left + xa._offset + xa.l2p(t.x[0]), r.top + ya._offset + ya.l2p(t.y[0])];
        })()""")
        visit.mouse_move(x, y)
        deadline = time.monotonic() + 10
        label = ''
        while 'default design' not in label and time.monotonic() < deadline:
            time.sleep(0.1)
            label = visit.evaluate("Array.from(document.querySelectorAll('.hovertext'))"
                                   ".map(function (e) { return e.textContent; }).join('|')")
        assert 'default design' in label
        assert visit.console_errors() == []
    finally:
        visit.close()


def test_fleet_report_in_a_browser(browser, reports):
    visit = _check_page(browser, reports['fleet'], ['fl-1', 'fl-2'], 'fleet', 'plotly-2d.min.js')
    try:
        fleet = json.loads((reports['fleet'].parent / 'fleet.json').read_text())
        names = [s['name'] for s in fleet['sessions']]
        assert names == ['session', HOSTILE_FILE]
        # One box per session in each handle's plot, one point per session and handle; the
        # session names are text (no element made from them).
        boxes, points, elements = visit.evaluate("""[
          document.getElementById('fl-1').data.map(function (t) { return t.x; }),
          document.getElementById('fl-2').data.map(function (t) { return t.x.length; }),
          document.querySelectorAll('b').length]""")
        assert len(boxes) == 2 and all(len(x) == 2 for x in boxes) and elements == 0
        assert points == [2, 2]
        labels = visit.evaluate("Array.from(document.querySelectorAll('#fl-1 .xtick text'))"
                                ".map(function (e) { return e.textContent; })")
        assert HOSTILE_FILE in labels and 'session' in labels
        # Clicking a session's point opens its own report (a relative link that exists).
        visit.evaluate("""(function () {
          var gd = document.getElementById('fl-2');
          gd.emit('plotly_click', {points: [{customdata: gd.data[0].customdata[1]}]});
        })()""")
        deadline = time.monotonic() + 10
        href = ''
        while not href.endswith('/report.html') and time.monotonic() < deadline:
            time.sleep(0.1)
            href = visit.evaluate('window.location.href')
        assert href != reports['fleet'].as_uri() and href.endswith('/report.html')
        from urllib.parse import unquote, urlparse
        opened = urlparse(href).path
        assert unquote(opened) == str(reports['fleet'].parent / HOSTILE_FILE / 'report.html')
    finally:
        visit.close()


def test_hostile_names_stay_text_in_the_browser(browser, tmp_path):
    from sinaflex_master_analysis.reports.replay import render_html
    s = {'bag': HOSTILE, 'duration_s': 1.0, 'elapsed_s': 0.1,
         'messages_read_per_topic': {HOSTILE: 3},
         'damage': {'offset': 1, 'reason': HOSTILE, 'messages_recovered': 3},
         'warning': {'index': 'translational', 'threshold': 0.1},
         'handles': {HOSTILE: {'paired_samples': 1, 'manipulability': {'mean': 0.1},
                               'translational': {'mean': 0.2, 'min': 0.1},
                               'time_below_warning_s': 0.0, 'coverage': {'fraction': 0.1},
                               'rejected': {HOSTILE: 1}}}}
    path = tmp_path / 'hostile.html'
    path.write_text(render_html(s, {}), encoding='utf-8')
    visit = browser.open(path.as_uri())
    try:
        found = json.loads(visit.evaluate(
            "JSON.stringify([document.querySelectorAll('b, img').length, "
            "document.body.innerText.split(" + json.dumps(HOSTILE) + ").length - 1])"))
        assert found[0] == 0                 # no element came from a name
        assert found[1] >= 4                 # every name shown as the text it is
        assert visit.console_errors() == [] and visit.network_requests() == []
    finally:
        visit.close()
