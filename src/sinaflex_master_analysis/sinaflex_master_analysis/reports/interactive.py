"""
Interactive figures of the reports (plotly), embedded in self-contained pages.

A page that has figures carries plotly.js once, inline at its end (no CDN: the page works
offline); every figure is a <div> and a short script that queues its drawing. Large data sets are
reduced before they are embedded (one grid point per voxel, min/max per time bucket) and each
figure says how: a page stays within ``PAGE_BUDGET_BYTES``. Strings that reach a figure (names,
titles, hover text) are escaped: plotly renders a subset of HTML in its text.
"""

import html
import json
import os

import numpy as np

from sinaflex_master_analysis.reports.html import Markup, escape

PAGE_BUDGET_BYTES = 10 * 1024 * 1024
# Grid points per 3-D cloud: the shape reads (one per 18 mm voxel for the default grid), and
# the scene draws in ~1.4 s in software WebGL (24,000: ~1.8 s; an empty scene: ~0.9 s).
CLOUD_POINTS = 12_000
TIMELINE_BUCKETS = 3_000      # min/max buckets per handle's timeline (6,000 points)
PATH_POINTS = 6_000           # points per handle's 3-D path
MAX_SPANS = 400               # shaded near-singular spans per handle
INDEX_NAMES = ('translational', 'manipulability', 'rotational')
JOINT_NAMES = ('theta1', 'theta2', 'theta3', 'yaw', 'pitch', 'roll')
CONFIG = {'displaylogo': False, 'responsive': True, 'scrollZoom': True}

# The figures' scripts queue their drawing; plotly.js comes at the end of the page (the tables
# paint before it is parsed). Then a figure is drawn when it comes near the view (within one
# viewport height: an IntersectionObserver), one per task and in page order: a page opens
# with the figures a reader sees, and a 3-D scene further down costs nothing until the reader
# scrolls to it. Each drawn figure's <div> gets data-drawn="yes"; <body> says
# data-figures="rendered" when every figure near the view has drawn ("drawing" while one is
# drawn, "failed" for good after an error): for a reader's script, and for the tests.
# window.sxTimes: each figure's drawing [ms]; window.sxDrawnAt: when it drew (page clock).
_QUEUE_JS = """
window.sxQueue = []; window.sxTimes = {}; window.sxDrawnAt = {};
window.sxDraw = function (id, fig, config, after) {
  window.sxQueue.push([id, fig, config, after]);
};
"""
_DRAIN_JS = """
(function () {
  var body = document.body, pending = window.sxQueue.slice(), near = {}, busy = false;
  var failed = false;
  function state() {
    if (failed) { return; }
    var waiting = busy || pending.some(function (item) { return near[item[0]]; });
    body.dataset.figures = waiting ? 'drawing' : 'rendered';
  }
  function next() {
    if (busy || failed) { return; }
    var k = pending.findIndex(function (item) { return near[item[0]]; });
    if (k < 0) { state(); return; }
    var item = pending.splice(k, 1)[0], el = document.getElementById(item[0]);
    busy = true; state();
    // WebGL at the screen's pixel ratio: plotly renders 3-D scenes at 2x by default, four
    // times the pixels on a 1x screen (and in software rasterisers: headless chromium's).
    var config = Object.assign({plotGlPixelRatio: Math.min(2, window.devicePixelRatio || 1)},
                               item[2]);
    var t0 = performance.now();
    Plotly.newPlot(el, item[1].data, item[1].layout, config).then(function (gd) {
      window.sxTimes[item[0]] = Math.round(performance.now() - t0);
      window.sxDrawnAt[item[0]] = performance.now();
      el.dataset.drawn = 'yes';
      if (item[3]) { item[3](gd); }
      busy = false; state(); setTimeout(next, 0);
    }, function (err) {
      failed = true; body.dataset.figures = 'failed';
      console.error('figure ' + item[0] + ' failed: ' + err);
    });
  }
  if (!pending.length) { body.dataset.figures = 'rendered'; return; }
  if (!('IntersectionObserver' in window)) {
    pending.forEach(function (item) { near[item[0]] = true; });
    setTimeout(next, 0); return;
  }
  // The first callback reports every figure, near or not; later ones the changes.
  var seen = new IntersectionObserver(function (entries) {
    entries.forEach(function (e) { near[e.target.id] = e.isIntersecting; });
    state(); setTimeout(next, 0);
  }, {rootMargin: '100% 0px 100% 0px'});
  pending.forEach(function (item) { seen.observe(document.getElementById(item[0])); });
})();
"""

# The plotly.js bundles of reports/js/ (tools/plotly_bundles/build.sh builds them from the
# same plotly.js release as the Python package's): plotly.js with only these trace types
# parses and starts in a third of the full bundle's time. A page takes the smallest that has
# every trace type it draws, and the full bundle when none has.
BUNDLES = (('plotly-2d.min.js', frozenset({'scatter', 'box', 'contour'})),
           ('plotly-3d.min.js', frozenset({'scatter', 'box', 'contour', 'scatter3d'})))
BUNDLE_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'js')


def plotly_bundle(trace_types):
    """Return (name, JavaScript) of the smallest plotly.js bundle drawing ``trace_types``."""
    for name, covered in BUNDLES:
        path = os.path.join(BUNDLE_DIR, name)
        if set(trace_types) <= covered and os.path.exists(path):
            with open(path, encoding='utf-8') as f:
                return name, f.read()
    from plotly.offline import get_plotlyjs
    return 'plotly.min.js', get_plotlyjs()


def text(value) -> str:
    """Escape a string for plotly's text, which renders <b>, <i>, <a> (entities decode)."""
    return html.escape(str(value), quote=False)


class FigureSet:
    """The interactive figures of one page: each as a <div>, plotly.js once at the end."""

    def __init__(self, prefix='fig'):
        self.prefix = prefix
        self.count = 0
        self.trace_types = set()

    def head(self) -> Markup:
        """Return the <head> markup (the drawing queue), or nothing without figures."""
        if not self.count:
            return Markup('')
        return Markup('<script>' + _QUEUE_JS + '</script>')

    def tail(self) -> Markup:
        """Return the end-of-page markup: plotly.js inline, then the queued figures drawn."""
        if not self.count:
            return Markup('')
        name, js = plotly_bundle(self.trace_types)
        # A bundle's text holds no '</script' (minified JavaScript writes '<\/script>').
        return Markup(f'<script data-plotly="{escape(name)}">' + js + '</script><script>'
                      + _DRAIN_JS + '</script>')

    def figure(self, fig, height_px=560, after_js=None, div_id=None) -> Markup:
        """
        Return the <div> and the script that draws ``fig``.

        ``after_js``: the body of a JavaScript function of ``gd`` (the drawn figure's
        element), run once it is drawn (linking figures).
        """
        import plotly.io as pio
        self.count += 1
        div_id = div_id or f'{self.prefix}-{self.count}'
        data = fig.data if hasattr(fig, 'data') else fig.get('data', [])
        self.trace_types.update(
            (t.type if hasattr(t, 'type') else t.get('type')) or 'scatter' for t in data)
        # plotly's JSON escapes <, > and / (no </script> inside), numpy arrays go as typed
        # arrays (base64): a float32 costs 5.3 bytes, not ~10 as text.
        spec = pio.to_json(fig, validate=False)
        after = f'function (gd) {{ {after_js} }}' if after_js else 'null'
        return Markup(
            f'<div id="{escape(div_id)}" class="sx-figure" style="height:{int(height_px)}px">'
            f'</div><script>sxDraw({json.dumps(div_id)}, {spec}, {json.dumps(CONFIG)}, '
            f'{after});</script>')


def _layout_3d(title):
    # At most 5 ticks an axis: a 3-D scene's labels are turned into meshes glyph by glyph on
    # the CPU, each time the scene is drawn.
    axis = {'showbackground': True, 'backgroundcolor': '#eceef5', 'nticks': 5}
    return {'title': {'text': text(title), 'font': {'size': 14}},
            'margin': {'l': 0, 'r': 0, 't': 40, 'b': 0},
            'scene': {'xaxis': {'title': {'text': 'x [mm]'}, **axis},
                      'yaxis': {'title': {'text': 'y [mm]'}, **axis},
                      'zaxis': {'title': {'text': 'z [mm]'}, **axis},
                      'aspectmode': 'data'},
            'legend': {'x': 0, 'y': 1, 'bgcolor': 'rgba(255,255,255,0.7)'},
            'template': 'plotly_white'}


DISTINCT_EDGE_M = 1e-4        # voxels this small separate every distinct grid position


def voxel_representatives(points_m, budget=CLOUD_POINTS, seed=0, step=1.08):
    """
    Choose one point per occupied voxel, with the voxel as small as the budget allows.

    Returns (indices into ``points_m``, voxel edge [m]): 0.0 when every point fits, the edge
    within a factor ``step`` of the smallest that fits otherwise (a bisection), and
    ``DISTINCT_EDGE_M`` when the distinct positions fit (e.g. the RCM, which depends on three
    joints only). The representative of a voxel is a point drawn at random (seeded) among
    those inside it: a real grid point, whose joints and indices the figure can show.
    """
    n = len(points_m)
    order = np.random.default_rng(seed).permutation(n)     # order[r]: the point of rank r
    if n <= budget:
        return np.sort(order), 0.0
    lo = points_m.min(axis=0)
    ext = np.maximum(points_m.max(axis=0) - lo, 1e-9)
    shifted = points_m - lo
    ranks = np.arange(n)

    def keys_of(edge):
        span = np.floor(ext / edge).astype(np.int64) + 1
        cell = (shifted * (1.0 / edge)).astype(np.int64)      # >= 0: truncation is floor
        return (cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2]

    def count(edge):
        k = np.sort(keys_of(edge))
        return int(np.count_nonzero(np.diff(k))) + 1

    def choose(edge):
        ranked = np.sort(keys_of(edge)[order] * n + ranks)   # by voxel, then by rank
        return ranked[np.flatnonzero(np.diff(ranked // n, prepend=-1))] % n
    if count(DISTINCT_EDGE_M) <= budget:
        return np.sort(order[choose(DISTINCT_EDGE_M)]), DISTINCT_EDGE_M
    # The edge that would give ``budget`` voxels if the box were full brackets the answer.
    small = big = float(np.prod(ext) / budget) ** (1 / 3)
    while count(big) > budget:
        big *= 2
    while count(small) <= budget:
        small /= 2
    while big / small > step:
        mid = (big * small) ** 0.5
        if count(mid) <= budget:
            big = mid
        else:
            small = mid
    return np.sort(order[choose(big)]), big


def _nice_top(v):
    """Return the colour scale's top for an index whose maximum is ``v``."""
    if not np.isfinite(v) or v <= 0 or v > 0.5:
        return 1.0
    return float(np.ceil(v * 20) / 20)


def _box_lines(lo, hi):
    """x, y, z lists (None between segments) of the 12 edges of a box."""
    xs, ys, zs = [], [], []
    corners = [(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)]
    for i, p in enumerate(corners):
        for q in corners[i + 1:]:
            if sum(u != v for u, v in zip(p, q)) == 1:
                for c in (p, q):
                    xs.append(float((lo, hi)[c[0]][0]))
                    ys.append(float((lo, hi)[c[1]][1]))
                    zs.append(float((lo, hi)[c[2]][2]))
                xs.append(None)
                ys.append(None)
                zs.append(None)
    return xs, ys, zs


def workspace_clouds(q, clouds, readings, title, paper_extent_mm=None,
                     colour_by='translational', budget=CLOUD_POINTS, seed=0):
    """
    Build rotatable 3-D clouds coloured by a selectable index; return (figure, how reduced).

    ``q``: (N, J) joints [rad]; ``clouds``: [(name, (N, 3) positions [m])], the first shown,
    the others a legend click away; ``readings``: index name -> (N,) values. One scene for all
    of them (one WebGL context). Hovering a point shows its joints and indices. Each cloud's
    bounding box is drawn, and the paper's envelope (its size; the paper gives no position)
    centred on the first cloud's box when ``paper_extent_mm`` is given.
    """
    import plotly.graph_objects as go
    names = [k for k in INDEX_NAMES if k in readings]
    colour_by = colour_by if colour_by in names else names[0]
    joints = JOINT_NAMES[:q.shape[1]]
    # Colours as bytes (0..255 over 0..top of each index): 1.3 bytes a point on the page,
    # against 5.3 for a float; the hover shows the exact float32 values. The full-J index
    # tops out near 0.1, so each index gets its own top.
    tops = {k: _nice_top(float(np.max(readings[k]))) for k in names}
    ticks = {k: {'tickvals': [round(255 * f / 5) for f in range(6)],
                 'ticktext': [f'{tops[k] * f / 5:.3g}' for f in range(6)]} for k in names}
    points, boxes, colours, hows = [], [], {k: [] for k in names}, []
    for c, (point_name, p_m) in enumerate(clouds):
        idx, edge = voxel_representatives(p_m, budget, seed)
        p = (p_m[idx] * 1000.0).astype(np.float32)
        custom = np.column_stack([q[idx]] + [readings[k][idx] for k in names]) \
            .astype(np.float32)
        for k in names:
            colours[k].append(np.round(np.clip(readings[k][idx] / tops[k], 0.0, 1.0) * 255)
                              .astype(np.uint8))
        hover = '<br>'.join(
            [f'{text(point_name)} x %{{x:.1f}}, y %{{y:.1f}}, z %{{z:.1f}} mm']
            + [f'{j} %{{customdata[{k}]:.4f}} rad' for k, j in enumerate(joints)]
            + [f'{n} %{{customdata[{len(joints) + k}]:.4f}}' for k, n in enumerate(names)])
        marker = {'size': 2.2, 'color': colours[colour_by][c], 'colorscale': 'Viridis',
                  'cmin': 0, 'cmax': 255, 'opacity': 0.9, 'showscale': c == 0}
        if c == 0:
            marker['colorbar'] = {'title': {'text': text(colour_by)}, 'len': 0.75,
                                  **ticks[colour_by]}
        points.append(go.Scatter3d(
            x=p[:, 0], y=p[:, 1], z=p[:, 2], mode='markers',
            name=text(f'{point_name} points'), visible=True if c == 0 else 'legendonly',
            customdata=custom, hovertemplate=hover + '<extra></extra>', marker=marker))
        lo, hi = p.min(axis=0), p.max(axis=0)
        bx, by, bz = _box_lines(lo, hi)
        ext = hi - lo
        boxes.append(go.Scatter3d(
            x=bx, y=by, z=bz, mode='lines', line={'color': ('#444', '#8c564b')[c % 2],
                                                  'width': 3},
            visible=True if c == 0 else 'legendonly', hoverinfo='skip',
            name=text(f'{point_name} box {ext[0]:.0f} x {ext[1]:.0f} x {ext[2]:.0f} mm')))
        if c == 0 and paper_extent_mm is not None:
            centre = (lo + hi) / 2
            half = np.asarray(paper_extent_mm, float) / 2
            bx, by, bz = _box_lines(centre - half, centre + half)
            e = paper_extent_mm
            boxes.append(go.Scatter3d(
                x=bx, y=by, z=bz, mode='lines',
                line={'color': '#d62728', 'width': 4, 'dash': 'dash'}, hoverinfo='skip',
                name=text(f"paper's envelope {e[0]:g} x {e[1]:g} x {e[2]:g} mm (centred)")))
        if edge == DISTINCT_EDGE_M:
            hows.append(f'{point_name}: {len(idx):,} of {len(p_m):,} grid points shown, one '
                        f'per distinct position (chosen at random, seed {seed})')
        elif edge:
            hows.append(f'{point_name}: {len(idx):,} of {len(p_m):,} grid points shown, one '
                        f'per occupied {edge * 1000:.1f} mm voxel (chosen at random, seed '
                        f'{seed})')
        else:
            hows.append(f'{point_name}: all {len(p_m):,} grid points shown')
    n = len(points)
    buttons = [{'label': text(k), 'method': 'restyle',
                'args': [{'marker.color': colours[k],
                          'marker.colorbar.title.text': text(k),
                          'marker.colorbar.tickvals': [ticks[k]['tickvals']] * n,
                          'marker.colorbar.ticktext': [ticks[k]['ticktext']] * n},
                         list(range(n))]}
               for k in names]
    layout = _layout_3d(title)
    layout['updatemenus'] = [{'buttons': buttons, 'direction': 'down', 'x': 1.0, 'y': 1.0,
                              'xanchor': 'right', 'yanchor': 'top',
                              'active': names.index(colour_by), 'showactive': True}]
    layout['annotations'] = [{'text': 'colour by', 'x': 0.84, 'y': 0.985, 'xref': 'paper',
                              'yref': 'paper', 'showarrow': False, 'xanchor': 'right'}]
    fig = go.Figure(points + boxes, layout)
    how = ('; '.join(hows) + '. A voxel keeps one real grid point, so the cloud keeps its '
           'shape and every point shown has its own joints and indices.')
    return fig, how


def slab_maps(p_m, values, i, j, k, slabs=12, cell_m=0.012):
    """
    Mean of ``values`` over cells of the (i, j) plane, in slabs along axis k.

    Returns (centres of the i cells [mm], of the j cells [mm], slab offsets [mm], maps of shape
    (slabs, n_j, n_i) with NaN where no point lies).
    """
    lo, hi = p_m.min(axis=0), p_m.max(axis=0)
    ni = max(1, int(np.ceil((hi[i] - lo[i]) / cell_m)))
    nj = max(1, int(np.ceil((hi[j] - lo[j]) / cell_m)))
    ci = np.minimum(((p_m[:, i] - lo[i]) / cell_m).astype(np.int64), ni - 1)
    cj = np.minimum(((p_m[:, j] - lo[j]) / cell_m).astype(np.int64), nj - 1)
    width = (hi[k] - lo[k]) / slabs or 1.0
    ck = np.minimum(((p_m[:, k] - lo[k]) / width).astype(np.int64), slabs - 1)
    flat = (ck * nj + cj) * ni + ci
    total = np.bincount(flat, weights=values, minlength=slabs * nj * ni)
    count = np.bincount(flat, minlength=slabs * nj * ni)
    with np.errstate(invalid='ignore', divide='ignore'):
        maps = (total / count).reshape(slabs, nj, ni)
    xs = (lo[i] + (np.arange(ni) + 0.5) * cell_m) * 1000
    ys = (lo[j] + (np.arange(nj) + 0.5) * cell_m) * 1000
    offsets = (lo[k] + (np.arange(slabs) + 0.5) * width) * 1000
    return xs, ys, offsets, maps


def iso_planes(p_m, values, label, slabs=12, cell_m=0.012, levels=(0.1, 0.9, 0.1)):
    """
    Build the iso-index curves in the X-Y, Y-Z and X-Z planes, each with a slider for its offset.

    Each plane shows the mean index over a slab of the workspace (``slabs`` per axis) on
    ``cell_m`` cells, coloured, with iso-index lines at ``levels`` (start, end, step); the
    slider under a plane moves its slab along the third axis.
    """
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots
    planes = (('x', 'y', 0, 1, 2), ('y', 'z', 1, 2, 0), ('x', 'z', 0, 2, 1))
    fig = make_subplots(rows=1, cols=3, horizontal_spacing=0.07,
                        subplot_titles=[f'{a.upper()}-{b.upper()} plane'
                                        for a, b, *_ in planes])
    sliders = []
    trace = 0
    for col, (a, b, i, j, k) in enumerate(planes, start=1):
        xs, ys, offsets, maps = slab_maps(p_m, values, i, j, k, slabs, cell_m)
        axis_k = 'xyz'[k]
        first = trace
        for s in range(slabs):
            fig.add_trace(go.Contour(
                x=np.round(xs, 1), y=np.round(ys, 1), z=maps[s].astype(np.float32),
                zmin=0, zmax=1, colorscale='Viridis', connectgaps=False,
                visible=(s == slabs // 2),
                contours={'start': levels[0], 'end': levels[1], 'size': levels[2],
                          'coloring': 'heatmap'},
                line={'width': 1.2, 'color': 'rgba(255,255,255,0.8)'}, showscale=(col == 3),
                colorbar={'title': {'text': text(label)}, 'len': 0.8},
                name=text(f'{axis_k} = {offsets[s]:.0f} mm'),
                hovertemplate=(f'{a} %{{x:.0f}} mm, {b} %{{y:.0f}} mm, {axis_k} '
                               f'{offsets[s]:.0f} mm<br>{text(label)} %{{z:.3f}}<extra></extra>')),
                row=1, col=col)
        count = slabs
        steps = [{'method': 'restyle', 'label': f'{offsets[s]:.0f}',
                  'args': [{'visible': [m == s for m in range(count)]},
                           list(range(first, first + count))]} for s in range(slabs)]
        trace += count
        dom = fig.layout[f'xaxis{col if col > 1 else ""}'].domain
        sliders.append({'active': slabs // 2, 'steps': steps, 'x': dom[0],
                        'len': dom[1] - dom[0], 'y': -0.12, 'pad': {'t': 30},
                        'currentvalue': {'prefix': f'{axis_k} = ', 'suffix': ' mm',
                                         'font': {'size': 12}}})
        fig.update_xaxes(title_text=f'{a} [mm]', row=1, col=col)
        fig.update_yaxes(title_text=f'{b} [mm]', row=1, col=col, scaleanchor=f'x{col}',
                         scaleratio=1)
    fig.update_layout(sliders=sliders, template='plotly_white', showlegend=False,
                      margin={'l': 50, 'r': 20, 't': 40, 'b': 140})
    how = (f'Mean of {label} over {cell_m * 1000:.0f} mm cells in slabs 1/{slabs} of the '
           f'workspace thick (empty cells blank); iso-index lines every {levels[2]:g} from '
           f'{levels[0]:g} to {levels[1]:g}. The slider '
           f'under each plane moves its slab.')
    return fig, how


def _min_max_buckets(values, buckets):
    """Return the indices keeping the minimum and maximum of ``values`` in each bucket."""
    n = len(values)
    if n <= 2 * buckets:
        return np.arange(n)
    edges = np.linspace(0, n, buckets + 1).astype(np.int64)
    keep = [edges[:-1], np.minimum(edges[1:] - 1, n - 1)]
    lo = np.minimum.reduceat(values, edges[:-1])
    hi = np.maximum.reduceat(values, edges[:-1])
    # The first index in each bucket holding its min / max.
    owner = np.repeat(np.arange(buckets), np.diff(edges))
    pos = np.arange(n)
    for target in (lo, hi):
        hit = values == target[owner]
        first = np.full(buckets, n, np.int64)
        np.minimum.at(first, owner[hit], pos[hit])
        keep.append(first[first < n])
    return np.unique(np.concatenate(keep))


def below_spans(t_s, values, threshold, max_gap_s=0.1, max_spans=MAX_SPANS):
    """
    Return the time spans [s] where ``values`` is below ``threshold``, and the merge gap used.

    A sample holds until the next (at most ``max_gap_s``), as time_below counts it. Spans
    closer than the merge gap are merged, the gap growing until at most ``max_spans`` are
    left (0 when none were merged).
    """
    if len(t_s) == 0:
        return [], 0.0
    below = values < threshold
    t_end = np.append(np.minimum(t_s[1:], t_s[:-1] + max_gap_s), t_s[-1] + 1e-3)
    d = np.diff(np.concatenate([[0], below.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    spans = [(float(t_s[a]), float(t_end[b])) for a, b in zip(starts, stops)]
    gap = 0.0
    while len(spans) > max_spans:
        gap = max(gap * 2, 0.01)
        merged = [spans[0]]
        for a, b in spans[1:]:
            if a - merged[-1][1] <= gap:
                merged[-1] = (merged[-1][0], b)
            else:
                merged.append((a, b))
        spans = merged
    return spans, gap


def replay_views(series, warning_index, threshold, figures: FigureSet):
    """
    Build the zoomable dexterity timeline and the 3-D hand paths, linked; return the markup.

    ``series``: handle -> dict(t_s, p_ee_m, manipulability, warning). Hovering the timeline
    moves each handle's cursor along its path to the sample at that time; zooming the
    timeline draws the part of each path inside the time window thicker.
    """
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots
    handles = [h for h, s in series.items() if len(s['t_s'])]
    if not handles:
        return Markup('')
    tl = make_subplots(rows=len(handles), cols=1, shared_xaxes=True, vertical_spacing=0.06,
                       subplot_titles=[text(h) for h in handles])
    shapes, notes = [], []
    path_traces, link = [], []
    colours = ('#1f77b4', '#ff7f0e', '#2ca02c', '#9467bd')
    for row, h in enumerate(handles, start=1):
        s = series[h]
        t, w, m = s['t_s'], s['warning'], s['manipulability']
        keep = _min_max_buckets(w, TIMELINE_BUCKETS)
        tl.add_trace(go.Scatter(x=np.round(t[keep], 4), y=w[keep].astype(np.float32),
                                mode='lines', line={'width': 1, 'color': colours[0]},
                                name=text(warning_index),
                                legendgroup=text(warning_index), showlegend=(row == 1)),
                     row=row, col=1)
        if warning_index != 'manipulability':
            tl.add_trace(go.Scatter(x=np.round(t[keep], 4), y=m[keep].astype(np.float32),
                                    mode='lines', line={'width': 1, 'color': colours[2]},
                                    name='manipulability (full J)',
                                    legendgroup='manipulability', showlegend=(row == 1)),
                         row=row, col=1)
        spans, gap = below_spans(t, w, threshold)
        axis = '' if row == 1 else str(row)
        for a, b in spans:
            shapes.append({'type': 'rect', 'xref': f'x{axis}', 'yref': f'y{axis} domain',
                           'x0': a, 'x1': b, 'y0': 0, 'y1': 1, 'fillcolor': '#d62728',
                           'opacity': 0.18, 'line': {'width': 0}, 'layer': 'below'})
        shapes.append({'type': 'line', 'xref': f'x{axis} domain', 'yref': f'y{axis}',
                       'x0': 0, 'x1': 1, 'y0': threshold, 'y1': threshold,
                       'line': {'color': '#d62728', 'dash': 'dash', 'width': 1}})
        tl.update_yaxes(range=[0, 1], title_text=text(h), row=row, col=1)
        note = (f'{h}: {len(t):,} samples drawn as {len(keep):,} (the minimum and maximum '
                f'of {warning_index} in each of {TIMELINE_BUCKETS:,} time buckets, so no dip '
                f'is lost); {len(spans)} shaded spans')
        notes.append(note + (f' (spans closer than {gap * 1000:.0f} ms merged)' if gap else ''))
        step = max(1, int(np.ceil(len(t) / PATH_POINTS)))
        sel = np.arange(0, len(t), step)
        p = np.round(s['p_ee_m'][sel] * 1000.0, 2)
        k0 = len(path_traces)
        path_traces.append(go.Scatter3d(
            x=p[:, 0], y=p[:, 1], z=p[:, 2], mode='lines', name=text(f'{h} path'),
            line={'width': 3, 'color': w[sel].astype(np.float32), 'colorscale': 'Viridis',
                  'cmin': 0, 'cmax': 1,
                  'colorbar': {'title': {'text': text(warning_index)}, 'len': 0.6}
                  if k0 == 0 else None},
            customdata=np.column_stack([t[sel], w[sel]]).astype(np.float32),
            hovertemplate=(f'{text(h)}: t %{{customdata[0]:.3f}} s<br>x %{{x:.1f}}, '
                           f'y %{{y:.1f}}, z %{{z:.1f}} mm<br>{text(warning_index)} '
                           '%{customdata[1]:.3f}<extra></extra>')))
        path_traces.append(go.Scatter3d(
            x=[], y=[], z=[], mode='lines', name=text(f'{h}: time window'),
            line={'width': 9, 'color': colours[1 + row % 3]}, hoverinfo='skip'))
        path_traces.append(go.Scatter3d(
            x=[float(p[0, 0])], y=[float(p[0, 1])], z=[float(p[0, 2])],
            mode='markers', name=text(f'{h}: cursor'),
            marker={'size': 7, 'color': '#d62728', 'symbol': 'diamond'}, hoverinfo='skip'))
        link.append({'t': np.round(t[sel], 4).tolist(), 'x': p[:, 0].tolist(),
                     'y': p[:, 1].tolist(), 'z': p[:, 2].tolist(), 'window': k0 + 1,
                     'cursor': k0 + 2})
        notes[-1] += f'; path drawn every {step} samples ({len(sel):,} points)'
    tl.update_layout(shapes=shapes, template='plotly_white', hovermode='x',
                     height=240 * len(handles) + 80, margin={'l': 60, 'r': 20, 't': 40, 'b': 40},
                     legend={'orientation': 'h', 'y': 1.04 + 0.02 * len(handles),
                             'x': 1, 'xanchor': 'right'})
    tl.update_xaxes(title_text='time [s]', row=len(handles), col=1)
    paths = go.Figure(path_traces, _layout_3d('hand (EE) paths; the cursor follows the '
                                              'timeline'))
    path_id = f'{figures.prefix}-paths'
    link_js = (
        'var L = ' + json.dumps(link).replace('<', '\\u003c') + '; '
        'var P = ' + json.dumps(path_id) + '; '
        'function near(ts, t) { var lo = 0, hi = ts.length - 1; '
        '  while (lo < hi) { var mid = (lo + hi) >> 1; if (ts[mid] < t) { lo = mid + 1; } '
        '  else { hi = mid; } } return lo; } '
        # The paths figure may not be drawn yet (figures draw as they come near the view).
        'function ready() { var p = document.getElementById(P); return p && p._fullLayout; } '
        'gd.on("plotly_hover", function (ev) { if (!ready()) { return; } '
        '  var t = ev.points[0].x; '
        '  var xs = [], ys = [], zs = [], ids = []; '
        '  L.forEach(function (h) { var k = near(h.t, t); xs.push([h.x[k]]); '
        '    ys.push([h.y[k]]); zs.push([h.z[k]]); ids.push(h.cursor); }); '
        '  Plotly.restyle(P, {x: xs, y: ys, z: zs}, ids); }); '
        'gd.on("plotly_relayout", function (ev) { if (!ready()) { return; } '
        '  var r = ev["xaxis.range"] || [ev["xaxis.range[0]"], ev["xaxis.range[1]"]]; '
        '  if (r[0] === undefined && !ev["xaxis.autorange"]) { return; } '
        '  var xs = [], ys = [], zs = [], ids = []; '
        '  L.forEach(function (h) { var i = 0, j = 0; '
        '    if (r[0] !== undefined) { i = near(h.t, +r[0]); j = near(h.t, +r[1]) + 1; } '
        '    xs.push(h.x.slice(i, j)); ys.push(h.y.slice(i, j)); zs.push(h.z.slice(i, j)); '
        '    ids.push(h.window); }); '
        '  Plotly.restyle(P, {x: xs, y: ys, z: zs}, ids); });')
    # The paths first (the timeline's script links to them once both exist).
    out = [figures.figure(paths, 600, div_id=path_id),
           Markup('<p class="note">Drag on the timeline to zoom into a time window (double '
                  'click: all of it); hover to move the cursors on the paths. Red: '
                  f'{escape(warning_index)} below {threshold:g}.</p>'),
           figures.figure(tl, tl.layout.height, after_js=link_js,
                          div_id=f'{figures.prefix}-timeline')]
    out.append(Markup('<p class="note">How the data were reduced for the page: '
                      + '; '.join(escape(n) for n in notes) + '. Full data: samples.npz.</p>'))
    return Markup(''.join(out))


def _hover_lines(pairs):
    """One hover text from (label, value) pairs, every part escaped."""
    def fmt(v):
        if isinstance(v, float):
            return f'{v:.6g}'
        return str(v)
    return '<br>'.join(f'{text(k)}: {text(fmt(v))}' for k, v in pairs)


def pareto_view(record, paper, max_pairs=3):
    """
    Build the Pareto front of an optimisation: every candidate, each pair of objectives.

    ``record``: optimization.json's content; ``paper``: the paper's objective values. Hovering
    a candidate shows its number, parameters, objectives and feasibility; the front is drawn
    in blue and joined, the default design (a star) and the paper's values (a ring) are
    marked. Returns (figure, note).
    """
    import itertools

    import plotly.graph_objects as go
    from plotly.subplots import make_subplots
    names = list(record['objectives_all'] if len(record['objectives']) < 2
                 else record['objectives'])
    pairs = list(itertools.combinations(names, 2))[:max_pairs]
    params = list(record['space']['parameters'])
    front = set(record.get('pareto') or [])
    ok = [e for e in record['evaluations'] if e.get('error') is None and e.get('objectives')]
    groups = {
        'infeasible': ([e for e in ok if not e['feasible']],
                       {'size': 6, 'color': '#e08080', 'symbol': 'x'}),
        'feasible': ([e for e in ok if e['feasible'] and e['number'] not in front],
                     {'size': 6, 'color': '#9a9a9a'}),
        'Pareto front': ([e for e in ok if e['number'] in front],
                         {'size': 9, 'color': '#1f77b4', 'line': {'width': 1,
                                                                  'color': '#0b3d66'}}),
    }

    def hover(e, label):
        return _hover_lines([('design', label), ('#', e.get('number', '-'))]
                            + [(p, e['parameters'].get(
                                p, record.get('default_parameters', {}).get(p)))
                               for p in params]
                            + [(k, e['objectives'][k]) for k in names]
                            + [('feasible', 'yes' if e['feasible'] else 'no')])
    fig = make_subplots(rows=1, cols=len(pairs), horizontal_spacing=0.08)
    for col, (a, b) in enumerate(pairs, start=1):
        for label, (members, marker) in groups.items():
            if label == 'Pareto front':
                members = sorted(members, key=lambda e: e['objectives'][a])
            fig.add_trace(go.Scatter(
                x=[e['objectives'][a] for e in members],
                y=[e['objectives'][b] for e in members],
                mode='markers+lines' if label == 'Pareto front' and len(pairs) == 1
                else 'markers', marker=marker, line={'width': 1, 'dash': 'dot'},
                name=text(label), legendgroup=label, showlegend=(col == 1),
                hovertext=[hover(e, label) for e in members], hoverinfo='text'),
                row=1, col=col)
        d = record.get('default')
        if d and d.get('error') is None and d.get('objectives'):
            fig.add_trace(go.Scatter(
                x=[d['objectives'][a]], y=[d['objectives'][b]], mode='markers',
                marker={'size': 18, 'color': '#e6a000', 'symbol': 'star',
                        'line': {'width': 1, 'color': '#7a5500'}},
                name='default design', legendgroup='default', showlegend=(col == 1),
                hovertext=[hover(d, 'default design')], hoverinfo='text'), row=1, col=col)
        if a in paper and b in paper:
            fig.add_trace(go.Scatter(
                x=[paper[a]], y=[paper[b]], mode='markers',
                marker={'size': 14, 'color': 'rgba(0,0,0,0)', 'symbol': 'circle',
                        'line': {'width': 2.5, 'color': 'black'}},
                name="paper's design (its reported values)", legendgroup='paper',
                showlegend=(col == 1),
                hovertext=[_hover_lines([('design', "the paper's (reported values)")]
                                        + [(k, paper[k]) for k in names if k in paper])],
                hoverinfo='text'), row=1, col=col)
        fig.update_xaxes(title_text=text(a), row=1, col=col)
        fig.update_yaxes(title_text=text(b), row=1, col=col)
    fig.update_layout(template='plotly_white', hovermode='closest',
                      margin={'l': 60, 'r': 20, 't': 30, 'b': 50},
                      legend={'orientation': 'h', 'y': 1.12, 'x': 0})
    note = (f'{len(ok):,} evaluated candidates ({len(front)} on the front), every one drawn; '
            'hover a point for its parameters and objectives; drag to zoom, double click to '
            'reset; click a legend entry to hide a group.')
    return fig, note


def _session_index(out_dir, handle, index):
    """Return one session's per-sample ``index`` of ``handle`` (samples.npz), or None."""
    import os
    try:
        with np.load(os.path.join(out_dir, 'samples.npz')) as npz:
            return np.asarray(npz[f'{handle}_{index}'], float)
    except (OSError, KeyError, ValueError):
        return None


def fleet_views(rows, handles, index, threshold):
    """
    Build the fleet's interactive views: index distributions and sessions side by side.

    ``rows``: the fleet's sessions (name, status, out_dir, summary). Returns [(figure, note,
    after_js)]: box plots of ``index`` per session and handle (from each samples.npz: the
    quartiles, whiskers at the 1st and 99th percentiles, the mean dashed), and every session
    and handle placed by its time below the threshold and the workspace it visited; clicking
    a session opens its own report.
    """
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots
    live = [r for r in rows if r.get('status') != 'error' and r.get('summary')]
    box = make_subplots(rows=1, cols=len(handles), shared_yaxes=True,
                        subplot_titles=[text(f'{h} handle') for h in handles])
    for col, h in enumerate(handles, start=1):
        names, stats = [], []
        for r in live:
            v = _session_index(r['out_dir'], h, index)
            if v is None or not len(v):
                continue
            p = np.percentile(v, [1, 25, 50, 75, 99])
            names.append(text(r['name']))
            stats.append((p, float(v.mean()), len(v)))
        if names:
            box.add_trace(go.Box(
                x=names, q1=[s[0][1] for s in stats], median=[s[0][2] for s in stats],
                q3=[s[0][3] for s in stats], lowerfence=[s[0][0] for s in stats],
                upperfence=[s[0][4] for s in stats], mean=[s[1] for s in stats],
                boxmean=True, name=text(h),
                marker={'color': ('#1f77b4', '#ff7f0e')[(col - 1) % 2]},
                hovertemplate='%{x}<extra></extra>', showlegend=False), row=1, col=col)
        box.add_hline(y=threshold, line={'color': '#d62728', 'dash': 'dash', 'width': 1},
                      row=1, col=col)
    box.update_yaxes(title_text=text(index), row=1, col=1)
    box.update_layout(template='plotly_white', margin={'l': 60, 'r': 20, 't': 40, 'b': 90})
    points = go.Figure()
    links = []
    for k, h in enumerate(handles):
        xs, ys, texts, custom = [], [], [], []
        for r in live:
            d = r['summary']['handles'].get(h)
            if not d or not d.get('paired_samples'):
                continue
            tr = d.get('translational') or {}
            xs.append(d['time_below_warning_s'])
            ys.append(100 * d['coverage']['fraction'])
            texts.append(_hover_lines([
                ('session', r['name']), ('status', r['status']), ('handle', h),
                ('duration [s]', r['summary'].get('duration_s')),
                ('paired samples', d['paired_samples']),
                ('mean translational', tr.get('mean')),
                ('time below warning [s]', d['time_below_warning_s']),
                ('workspace visited [%]', 100 * d['coverage']['fraction'])]))
            custom.append(len(links))
            links.append(f"{r['name']}/report.html")
        points.add_trace(go.Scatter(
            x=xs, y=ys, mode='markers', name=text(f'{h} handle'), customdata=custom,
            hovertext=texts, hoverinfo='text',
            marker={'size': 12, 'symbol': ('circle', 'diamond')[k % 2],
                    'line': {'width': 1, 'color': '#333'}}))
    points.update_layout(template='plotly_white', hovermode='closest',
                         xaxis={'title': {'text': text(f'time below {threshold:g} [s]')}},
                         yaxis={'title': {'text': 'workspace visited [%]'}},
                         margin={'l': 60, 'r': 20, 't': 30, 'b': 50})
    # Relative links, encoded as URL parts (a session name is a folder name).
    open_js = ('var links = ' + json.dumps([_url_path(u) for u in links]).replace('<', '\\u003c')
               + '; gd.on("plotly_click", function (ev) { var k = ev.points[0].customdata; '
               'if (k !== undefined) { window.location.href = links[k]; } });')
    return [(box, f'{index} per session: boxes from the 25th to the 75th percentile, '
                  'whiskers at the 1st and 99th, the mean dashed; hover for the numbers.', None),
            (points, 'Each session and handle by its time below the warning threshold and '
                     'the workspace it visited; hover for the numbers, click to open the '
                     "session's report.", open_js)]


def _url_path(path):
    """Quote a relative path for a URL (each segment; the slashes kept)."""
    from urllib.parse import quote
    return '/'.join(quote(part) for part in path.split('/'))
