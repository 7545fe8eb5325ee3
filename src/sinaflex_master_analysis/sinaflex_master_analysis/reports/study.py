"""The design study's outputs: study.csv/json/txt, study.png and a static report.html."""

import csv
import html
import os

import numpy as np

from sinaflex_master_analysis.reports import plots
from sinaflex_master_analysis.reports.html import (img, page, table, write_json_atomic,
                                                   write_text_atomic)
from sinaflex_master_analysis.workspace.study import best_row, format_rows

plt = plots.plt


def _nan(v):
    return np.nan if v is None else v


def study_figure_one(keys, rows, path):
    """GCI, envelope and point count against the one varied value."""
    key = keys[0]
    x = [r[key] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    axes[0].plot(x, [_nan(r['gci']) for r in rows], 'o-')
    axes[0].set_ylabel('GCI')
    for k, name in enumerate('xyz'):
        axes[1].plot(x, [_nan(r['extent_mm'][k]) for r in rows], 'o-', label=name)
    axes[1].set_ylabel('envelope [mm]')
    axes[1].legend()
    axes[2].plot(x, [r['points'] for r in rows], 'o-')
    axes[2].set_ylabel('points')
    for ax in axes:
        ax.set_xlabel(key)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return plots.save(fig, path)


def study_grid(keys, rows, field):
    """(values of key 1, values of key 2, 2-D array of ``field``), NaN where there is none."""
    a = sorted({r[keys[0]] for r in rows})
    b = sorted({r[keys[1]] for r in rows})
    z = np.full((len(a), len(b)), np.nan)
    for r in rows:
        v = field(r) if callable(field) else r[field]
        z[a.index(r[keys[0]]), b.index(r[keys[1]])] = _nan(v)
    return np.array(a), np.array(b), z


def study_figure_two(keys, rows, path):
    """
    Plot a heat map of the GCI over both varied values.

    Beside it, GCI and envelope, a line per second value.
    """
    a, b, gci = study_grid(keys, rows, 'gci')
    _, _, vol = study_grid(keys, rows, lambda r: None if r['points'] == 0 else
                           float(np.prod(r['extent_mm'])) * 1e-6)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))

    def edges(v):
        if len(v) == 1:
            return np.array([v[0] - 0.5, v[0] + 0.5])
        mid = 0.5 * (v[1:] + v[:-1])
        return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])
    mesh = axes[0].pcolormesh(edges(b), edges(a), np.ma.masked_invalid(gci), shading='flat',
                              cmap='viridis')
    fig.colorbar(mesh, ax=axes[0], label='GCI')
    axes[0].set_xlabel(keys[1])
    axes[0].set_ylabel(keys[0])
    axes[0].set_title('GCI (blank: no point survives the interference rule)', fontsize=9)
    for j, v in enumerate(b):
        axes[1].plot(a, gci[:, j], 'o-', label=f'{keys[1]} = {v:.4g}')
        axes[2].plot(a, vol[:, j], 'o-', label=f'{keys[1]} = {v:.4g}')
    axes[1].set_ylabel('GCI')
    axes[2].set_ylabel('envelope box volume [dm^3]')
    for ax in axes[1:]:
        ax.set_xlabel(keys[0])
        ax.grid(alpha=0.3)
        if len(b) <= 10:
            ax.legend(fontsize=7)
    fig.tight_layout()
    return plots.save(fig, path)


def write_study(out_dir, keys, rows, index, meta):
    """study.csv, study.txt, study.png, report.html, then study.json last; returns the best."""
    best = best_row(rows)
    with open(os.path.join(out_dir, 'study.csv'), 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(keys + ['points', f'gci_{index}', 'index_min', 'index_max',
                           'fraction_above_0_44', 'extent_x_mm', 'extent_y_mm', 'extent_z_mm',
                           'gci_full_jacobian', 'worker'])
        for r in rows:
            w.writerow([r[k] for k in keys] + [
                '' if r[c] is None else r[c] for c in
                ('points', 'gci', 'index_min', 'index_max', 'fraction_above_0_44')]
                + ['' if v is None else v for v in r['extent_mm']]
                + ['' if r['gci_full_jacobian'] is None else r['gci_full_jacobian'],
                   r.get('worker', '')])
    figure = (study_figure_two if len(keys) == 2 else study_figure_one)(
        keys, rows, os.path.join(out_dir, 'study.png'))
    text = format_rows(keys, rows, index)
    write_text_atomic(os.path.join(out_dir, 'study.txt'), text)
    header = keys + ['points', f'GCI ({index})', 'min', 'max', 'above 0.44', 'x mm', 'y mm',
                     'z mm', 'worker']
    stats = ('gci', 'index_min', 'index_max', 'fraction_above_0_44')
    body = [[r[k] for k in keys] + [r['points']]
            + ['-' if r[c] is None else r[c] for c in stats]
            + ['-' if v is None else v for v in r['extent_mm']] + [r.get('worker', '')]
            for r in rows]
    run = ', '.join(f'{k}: {meta[k]}' for k in ('scheduler', 'workers') if k in meta)
    write_text_atomic(os.path.join(out_dir, 'report.html'), page(
        'Design study', [('Figure', img(figure, 'study')), ('Table', table(header, body)),
                         ('Run', f'<pre>{html.escape(run)}</pre>')]))
    write_json_atomic(os.path.join(out_dir, 'study.json'),
                      {**meta, 'varied': keys, 'index': index, 'rows': rows, 'best': best})
    return best
