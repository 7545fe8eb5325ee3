"""
How fast the report pages open in a real browser, and how big they are (run by hand).

Builds the default workspace report, a replay of a synthetic session, a small optimisation
and a fleet replay of three synthetic sessions (or takes the given report.html files), then
opens each page ``--runs`` times in a fresh tab of headless chromium and prints: the file
size, the time to the first paint (the tables readable), to the load event, until the
figures in view have drawn (figures draw as they come near the view; the page says so on
<body data-figures>), and until every figure has drawn when the reader scrolls to each as
soon as the one before drew (with the wait after each scroll). With ``--screenshots DIR`` it
also keeps one screenshot of each page's interactive views (docs/img/ takes them).

    flock /tmp/bench.lock scripts/with-env python bench/report_bench.py --runs 5
    scripts/with-env python bench/report_bench.py reports/workspace/report.html

Headless chromium draws WebGL with its software rasteriser (SwiftShader): a browser with a
GPU draws the 3-D figures faster than this measures.
"""

import argparse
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


# The figures in view drew (or one failed); a page without figures has nothing to wait for.
IN_VIEW_DRAWN = ("document.readyState === 'complete' && (!document.querySelector('.sx-figure')"
                 " || ['rendered', 'failed'].indexOf(document.body.dataset.figures) >= 0)")
FIGURE_IDS = ("Array.from(document.querySelectorAll('.sx-figure'))"
              '.map(function (d) { return d.id; })')
# A figure's own mark (scrolling to it may bring the next one near, drawn after it).
DRAWN = 'document.getElementById("%s").dataset.drawn === "yes"'
SCROLL_TO = ('(function () { var t = performance.now(); '
             'document.getElementById("%s").scrollIntoView(); return t; })()')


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


def _cli(*argv):
    """Run one sinaflex-workspace verb in its own process, as a user does; exit if it fails."""
    r = hb.run_workspace_cli(*argv, timeout=None)
    if r.returncode != 0:
        sys.exit(f'report_bench: sinaflex-workspace {" ".join(argv)} failed:\n'
                 f'{r.stderr[-2000:]}')


def build_reports(base):
    """
    Write the reports under ``base``; return name -> report.html.

    The default sweep, a 20-s synthetic session, a 24-candidate optimisation on a coarse grid
    and a fleet of three synthetic sessions (the 20-s one and two shorter).
    """
    _cli('sweep', '--out', os.path.join(base, 'workspace'))
    bags = [os.path.join(base, f'session-{s}s.mcap') for s in (20, 8, 12)]
    for bag, seconds in zip(bags, (20, 8, 12)):
        _cli('synthetic-bag', bag, '--seconds', str(seconds))
    _cli('replay', bags[0], '--out', os.path.join(base, 'replay'))
    with open(os.path.join(base, 'space.yaml'), 'w', encoding='utf-8') as f:
        f.write(hb.SMALL_DESIGN_SPACE)
    _cli('optimize', '--space', os.path.join(base, 'space.yaml'), '--budget', '24',
         '--batch-size', '8', '--workers', '1', '--grid', '3', '5', '5', '4', '4',
         '--out', os.path.join(base, 'optimize'))
    _cli('replay', *bags, '--workers', '1', '--out', os.path.join(base, 'fleet'))
    return {name: os.path.join(base, name, 'report.html')
            for name in ('workspace', 'replay', 'optimize', 'fleet')}


def main(argv=None):
    """Run the benchmark."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    ap.add_argument('pages', nargs='*', help='report.html files (default: build two)')
    ap.add_argument('--runs', type=int, default=3)
    ap.add_argument('--screenshots', metavar='DIR', help='keep one screenshot per page here')
    ap.add_argument('--figures-in-screenshot', type=int, default=2)
    ap.add_argument('--keep', metavar='DIR', help='build the reports here and keep them')
    args = ap.parse_args(argv)
    exe = hb.find_chromium()
    if not exe:
        sys.exit('report_bench: no chromium (apt-get install chromium)')
    with tempfile.TemporaryDirectory() as tmp:
        if args.keep:
            os.makedirs(args.keep, exist_ok=True)
        pages = ({os.path.basename(os.path.dirname(os.path.abspath(p))) or p: p
                  for p in args.pages} if args.pages else build_reports(args.keep or tmp))
        browser = hb.Browser(exe)
        try:
            for name, path in pages.items():
                loads, ready, paints, per_figure, every, scrolled = [], [], [], {}, [], {}
                for run in range(args.runs):
                    visit = browser.open('file://' + os.path.abspath(path),
                                         wait_for=IN_VIEW_DRAWN, timeout=300)
                    loads.append(visit.load_s)
                    paints.append((visit.evaluate(
                        '(performance.getEntriesByName("first-contentful-paint")[0] || '
                        '{startTime: NaN}).startTime') or float('nan')) / 1000)
                    ready.append(visit.ready_s)
                    t_nav = time.monotonic() - visit.ready_s
                    for fid in visit.evaluate(FIGURE_IDS):
                        t0 = time.monotonic()
                        # The wait on the page's clock: an evaluate waits for the page's
                        # thread, which may be drawing the next figure by then.
                        at = visit.evaluate(SCROLL_TO % fid)
                        while not visit.evaluate(DRAWN % fid):
                            if time.monotonic() - t0 > 300:
                                sys.exit(f'report_bench: {name}: {fid} never drew')
                            time.sleep(0.02)
                        drawn_at = visit.evaluate(f'window.sxDrawnAt["{fid}"]')
                        scrolled.setdefault(fid, []).append(max(0.0, drawn_at - at) / 1000)
                    every.append(time.monotonic() - t_nav)
                    while visit.evaluate('document.body.dataset.figures') == 'drawing':
                        time.sleep(0.02)
                    visit.evaluate('window.scrollTo(0, 0)')
                    # Each figure's own drawing time [ms] (Plotly.newPlot to its promise).
                    for fid, ms in (visit.evaluate('window.sxTimes || {}') or {}).items():
                        per_figure.setdefault(fid, []).append(ms)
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
                # Headless chromium sometimes records no first-contentful-paint entry.
                painted = [p for p in paints if p == p] or [float('nan')]
                print(f'{name}: {size / 1e6:.2f} MB; first paint {min(painted):.2f}-'
                      f'{max(painted):.2f} s (median {statistics.median(painted):.2f}, '
                      f'{len(painted)} runs with one), '
                      f'load event {min(loads):.2f}-'
                      f'{max(loads):.2f} s (median {statistics.median(loads):.2f}), figures '
                      f'in view drawn {min(ready):.2f}-{max(ready):.2f} s (median '
                      f'{statistics.median(ready):.2f}), every figure drawn (scrolled to '
                      f'each) {min(every):.2f}-{max(every):.2f} s (median '
                      f'{statistics.median(every):.2f}) over {args.runs} runs; console '
                      f'errors {len(errors)}, network requests {len(requests)}')
                if scrolled:
                    print(f'{name}: wait after scrolling to a figure, range [s]: ' + ', '.join(
                        f'{fid} {min(t):.2f}-{max(t):.2f}' for fid, t in scrolled.items()))
                if per_figure:
                    print(f'{name}: drawing per figure, median [ms]: ' + ', '.join(
                        f'{fid} {statistics.median(ms):.0f}' for fid, ms in per_figure.items()))
        finally:
            browser.close()


if __name__ == '__main__':
    main()
