"""
The fleet replay's comparison of sessions: fleet.json and report.html.

The page has the tables, the static figures and (unless ``options.interactive`` is off) the
interactive views of :func:`interactive.fleet_views`: the index per session, and each
session by its time below the warning threshold and the workspace it visited.
"""

import html
import os

import numpy as np

from sinaflex_master_analysis.reports import plots
from sinaflex_master_analysis.reports.html import (Markup, escape, img, page, table,
                                                   write_json_atomic, write_text_atomic)
from sinaflex_master_analysis.reports.replay import VOXEL_M, voxel_ids
from sinaflex_master_analysis.workspace.sweep import grid_positions, make_grid

plt = plots.plt


def visited_voxels(out_dir, handle):
    """Return the voxel ids a session's EE visited (from its samples.npz), or None without one."""
    path = os.path.join(out_dir, 'samples.npz')
    try:
        with np.load(path) as npz:
            p = npz[f'{handle}_p_ee_m']
    except (OSError, KeyError, ValueError):
        return None
    return np.unique(voxel_ids(p)) if len(p) else np.zeros(0, np.int64)


def union_coverage(rows, models):
    """Per handle: the reachable voxels (default sweep) visited by any session, and each's."""
    out = {}
    for h, model in models.items():
        reachable_pts, _ = grid_positions(model, make_grid(model.geometry))
        reachable = np.unique(voxel_ids(reachable_pts))
        union = np.zeros(0, np.int64)
        for r in rows:
            if r['status'] == 'error':
                continue
            v = visited_voxels(r['out_dir'], h)
            if v is not None:
                union = np.union1d(union, np.intersect1d(v, reachable))
        out[h] = {'voxel_m': VOXEL_M, 'reachable_voxels': int(reachable.size),
                  'visited_reachable_voxels': int(union.size),
                  'fraction': float(union.size / max(reachable.size, 1))}
    return out


def session_table(rows):
    """One row per session and handle: samples, rejected, index quantiles, time below."""
    out = []
    for r in rows:
        if r['status'] == 'error':
            out.append({'session': r['name'], 'status': 'error', 'handle': '-',
                        'error': r['error']})
            continue
        s = r['summary']
        for h, d in s['handles'].items():
            tr = d.get('translational') or {}
            q = tr.get('quantiles', {})
            out.append({'session': r['name'], 'status': r['status'], 'handle': h,
                        'duration_s': s['duration_s'], 'paired_samples': d['paired_samples'],
                        'rejected': int(sum(d['rejected'].values())),
                        'translational_p05': q.get('p05'), 'translational_median': q.get('p50'),
                        'translational_mean': tr.get('mean'),
                        'time_below_warning_s': d['time_below_warning_s'],
                        'coverage_fraction': d['coverage']['fraction'], 'worker': r['worker'],
                        'error': None})
    return out


def distributions_figure(rows, handles, index, path):
    """Box plots of one index per session and handle (from each session's samples.npz)."""
    fig, axes = plt.subplots(1, len(handles), figsize=(6 * len(handles), 4), squeeze=False)
    for ax, h in zip(axes[0], handles):
        data, labels = [], []
        for r in rows:
            if r['status'] == 'error':
                continue
            try:
                with np.load(os.path.join(r['out_dir'], 'samples.npz')) as npz:
                    v = npz[f'{h}_{index}']
            except (OSError, KeyError, ValueError):
                continue
            if len(v):
                data.append(v)
                labels.append(r['name'])
        if data:
            ax.boxplot(data, showfliers=False)
            ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha='right',
                          fontsize=8)
        ax.set_title(f'{h} handle')
        ax.set_ylabel(index)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return plots.save(fig, path)


def sessions_figure(table_rows, path):
    """Time below the warning threshold and workspace coverage per session and handle."""
    ok = [t for t in table_rows if t['status'] != 'error']
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.8))
    labels = [f"{t['session']}\n{t['handle']}" for t in ok]
    x = np.arange(len(ok))
    axes[0].bar(x, [t['time_below_warning_s'] for t in ok])
    axes[0].set_ylabel('time below warning [s]')
    axes[1].bar(x, [100 * t['coverage_fraction'] for t in ok])
    axes[1].set_ylabel('workspace visited [%]')
    for ax in axes:
        ax.set_xticks(x, labels, fontsize=7)
        ax.grid(alpha=0.3, axis='y')
    fig.tight_layout()
    return plots.save(fig, path)


def interactive_views(rows, handles, options):
    """Build the fleet's interactive views; return (FigureSet, [(heading, markup)])."""
    from sinaflex_master_analysis.reports import interactive
    figs = interactive.FigureSet('fl')
    views = interactive.fleet_views(rows, handles, options.warning_index,
                                    options.warning_threshold)
    headings = (f'Interactive: {options.warning_index} per session',
                'Interactive: time below the warning threshold and coverage')
    sections = []
    for heading, (fig, note, after_js) in zip(headings, views):
        sections.append((heading, figs.figure(fig, 460, after_js=after_js)
                         + Markup(f'<p class="note">{escape(note)}</p>')))
    return figs, sections


def write_fleet(out_root, rows, models, run, options):
    """
    Write fleet.json and report.html comparing the sessions; return the fleet record.

    ``options.interactive``: with the interactive views (plotly) above the static figures.
    """
    table_rows = session_table(rows)
    union = union_coverage(rows, models)
    record = {**run, 'sessions': rows, 'table': table_rows, 'union_coverage': union,
              'warning': {'index': options.warning_index,
                          'threshold': options.warning_threshold},
              'counts': {s: sum(1 for r in rows if r['status'] == s)
                         for s in ('ok', 'damaged', 'error')}}
    handles = list(models)
    figs = {'distributions.png': distributions_figure(
        rows, handles, options.warning_index, os.path.join(out_root, 'distributions.png')),
        'sessions.png': sessions_figure(table_rows, os.path.join(out_root, 'sessions.png'))}
    header = ['session', 'status', 'handle', 'duration s', 'paired', 'rejected',
              'p05', 'median', 'mean', 'below warning s', 'visited %', 'worker / error']
    body = []
    for t in table_rows:
        if t['status'] == 'error':
            body.append([t['session'], 'error', '-'] + ['-'] * 8 + [t['error']])
            continue
        body.append([t['session'], t['status'], t['handle'], t['duration_s'],
                     t['paired_samples'], t['rejected']]
                    + ['-' if t[k] is None else t[k] for k in
                       ('translational_p05', 'translational_median', 'translational_mean')]
                    + [t['time_below_warning_s'], 100 * t['coverage_fraction'], t['worker']])
    union_rows = [[h, u['visited_reachable_voxels'], u['reachable_voxels'],
                   100 * u['fraction']] for h, u in union.items()]
    links = ''.join(f'<li><a href="{html.escape(r["name"])}/report.html">'
                    f'{html.escape(r["name"])}</a> ({html.escape(r["status"])})</li>'
                    for r in rows if r['status'] != 'error')
    run_text = (f"{len(rows)} sessions ({record['counts']['ok']} ok, "
                f"{record['counts']['damaged']} damaged, {record['counts']['error']} failed);"
                f" scheduler {run['scheduler']}, workers {', '.join(run['workers'])}")
    views, view_sections = (interactive_views(rows, handles, options)
                            if options.interactive else (None, []))
    write_text_atomic(os.path.join(out_root, 'report.html'), page('Fleet replay', [
        ('Run', f'<p>{html.escape(run_text)}</p>'),
        ('Sessions', table(header, body)),
        ('Workspace coverage, all sessions together',
         table(['handle', 'visited voxels', 'reachable voxels', 'visited %'], union_rows)),
        *view_sections,
        (f'{options.warning_index} per session',
         img(figs['distributions.png'], 'distributions')),
        ('Time below the warning threshold and coverage',
         img(figs['sessions.png'], 'sessions')),
        ('Session reports', f'<ul>{links}</ul>'),
    ], views.head() if views else '', views.tail() if views else ''))
    write_json_atomic(os.path.join(out_root, 'fleet.json'), record)
    return record
