"""
How fast the report pages open in a real browser, and how big they are (run by hand).

Builds the default workspace report and a replay of a synthetic session (or takes the given
report.html files), then opens each page ``--runs`` times in a fresh tab of headless chromium
and prints: the file size, the time to the first paint (the tables readable), to the load
event and until every interactive figure has drawn (the page says so on <body
data-figures>). With ``--screenshots DIR`` it also keeps one screenshot of each page's
interactive views (docs/img/ takes them).

    flock /tmp/bench.lock scripts/with-env python bench/report_bench.py --runs 5
    scripts/with-env python bench/report_bench.py reports/workspace/report.html

Headless chromium draws WebGL with its software rasteriser (SwiftShader): a browser with a
GPU draws the 3-D figures faster than this measures.
"""

import argparse
import io
import os
import statistics
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'test'))

import headless_browser as hb  # noqa: E402

SECTION_OF_FIGURES = """(function () {
  var figs = Array.from(document.querySelectorAll('.sx-figure'));
  if (!figs.length) { return null; }
  var first = figs[0], h = first.previousElementSibling;
  while (h && h.tagName !== 'H2') { h = h.previousElementSibling; }
  var top = (h || first).getBoundingClientRect().top + window.scrollY;
  var last = figs[Math.min(figs.length, %d) - 1].getBoundingClientRect();
  return [0, top - 8, document.documentElement.clientWidth,
          last.bottom + window.scrollY - top + 16];
})()"""


# Before the replay's screenshot: zoom the timeline around its first shaded span and hover
# its middle, so the picture shows the linked views at work.
SHOW_LINKING = """(function () {
  var tl = document.getElementById('rp-timeline');
  if (!tl) { return null; }
  var spans = (tl.layout.shapes || []).filter(function (s) { return s.type === 'rect'; });
  if (!spans.length) { return null; }
  var a = spans[0].x0 - 2, b = spans[0].x1 + 2, mid = (spans[0].x0 + spans[0].x1) / 2;
  return Plotly.relayout(tl, {'xaxis.range': [a, b]}).then(function () {
    var ax = tl._fullLayout[(spans[0].xref || 'x').replace('x', 'xaxis')];
    var ya = tl._fullLayout[ax._id.replace('x', 'yaxis')];
    var r = tl.getBoundingClientRect();
    return [r.left + ax._offset + ax.l2p(mid) + window.scrollX,
            r.top + ya._offset + ya._length / 2 + window.scrollY];
  });
})()"""


def build_reports(base):
    """Write the default sweep's and a 20-s synthetic session's reports under ``base``."""
    from sinaflex_master_analysis.cli import main
    out = io.StringIO()
    assert main(['sweep', '--out', os.path.join(base, 'workspace')], out=out) == 0
    bag = os.path.join(base, 'session.mcap')
    assert main(['synthetic-bag', bag, '--seconds', '20'], out=out) == 0
    assert main(['replay', bag, '--out', os.path.join(base, 'replay')], out=out) == 0
    return {'workspace': os.path.join(base, 'workspace', 'report.html'),
            'replay': os.path.join(base, 'replay', 'report.html')}


def main(argv=None):
    """Run the benchmark."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    ap.add_argument('pages', nargs='*', help='report.html files (default: build two)')
    ap.add_argument('--runs', type=int, default=3)
    ap.add_argument('--screenshots', metavar='DIR', help='keep one screenshot per page here')
    ap.add_argument('--figures-in-screenshot', type=int, default=2)
    args = ap.parse_args(argv)
    exe = hb.find_chromium()
    if not exe:
        sys.exit('report_bench: no chromium (apt-get install chromium)')
    with tempfile.TemporaryDirectory() as tmp:
        pages = ({os.path.basename(os.path.dirname(os.path.abspath(p))) or p: p
                  for p in args.pages} if args.pages else build_reports(tmp))
        browser = hb.Browser(exe)
        try:
            for name, path in pages.items():
                loads, ready, paints = [], [], []
                for run in range(args.runs):
                    visit = browser.open('file://' + os.path.abspath(path),
                                         wait_for='document.body && document.body.dataset'
                                                  '.figures', timeout=300)
                    loads.append(visit.load_s)
                    paints.append((visit.evaluate(
                        '(performance.getEntriesByName("first-contentful-paint")[0] || '
                        '{startTime: NaN}).startTime') or float('nan')) / 1000)
                    ready.append(visit.ready_s)
                    errors = visit.console_errors()
                    requests = visit.network_requests()
                    if run == 0 and args.screenshots:
                        at = visit.evaluate(SHOW_LINKING)
                        clip = visit.evaluate(SECTION_OF_FIGURES % args.figures_in_screenshot)
                        if at:
                            # The pointer moves in viewport pixels: scroll the spot into view.
                            visit.evaluate(f'window.scrollTo(0, {at[1] - 400})')
                            scroll = visit.evaluate('window.scrollY')
                            visit.mouse_move(at[0], at[1] - scroll)
                            time.sleep(1.0)
                        os.makedirs(args.screenshots, exist_ok=True)
                        shot = os.path.join(args.screenshots, f'report-{name}.png')
                        with open(shot, 'wb') as f:
                            f.write(visit.screenshot(tuple(clip) if clip else None))
                        print(f'{name}: screenshot {shot}')
                    visit.close()
                size = os.path.getsize(path)
                print(f'{name}: {size / 1e6:.2f} MB; first paint {min(paints):.2f}-'
                      f'{max(paints):.2f} s (median {statistics.median(paints):.2f}), '
                      f'load event {min(loads):.2f}-'
                      f'{max(loads):.2f} s (median {statistics.median(loads):.2f}), every '
                      f'figure drawn {min(ready):.2f}-{max(ready):.2f} s (median '
                      f'{statistics.median(ready):.2f}) over {args.runs} runs; console '
                      f'errors {len(errors)}, network requests {len(requests)}')
        finally:
            browser.close()


if __name__ == '__main__':
    main()
