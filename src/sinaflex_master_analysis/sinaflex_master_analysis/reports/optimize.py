"""The optimisation's outputs: optimization.json (after every batch) and a static report.html."""

import html
import itertools
import os

import numpy as np

from sinaflex_master_analysis.reports import plots
from sinaflex_master_analysis.reports.html import (Markup, escape, img, page, table,
                                                   write_json_atomic, write_text_atomic)
from sinaflex_master_analysis.workspace.optimize import OBJECTIVES, PAPER

plt = plots.plt
STATE = 'optimization.json'


def write_state(out_dir, record):
    """optimization.json, atomically (a run stopped at any moment leaves a readable one)."""
    write_json_atomic(os.path.join(out_dir, STATE), record)


def _objective_matrix(evaluations, names):
    ok = [e for e in evaluations if e['error'] is None]
    return ok, np.array([[e['objectives'][k] for k in names] for e in ok]).reshape(-1,
                                                                                   len(names))


def pareto_figure(record, path):
    """Every pair of objectives: all candidates, infeasible ones, the front, default, paper."""
    names = record['objectives_all'] if len(record['objectives']) < 2 \
        else record['objectives']
    pairs = list(itertools.combinations(names, 2))[:6]
    ok, values = _objective_matrix(record['evaluations'], names)
    feasible = np.array([e['feasible'] for e in ok], dtype=bool)
    on_front = np.array([e['number'] in set(record['pareto']) for e in ok], dtype=bool)
    fig, axes = plt.subplots(1, len(pairs), figsize=(5.2 * len(pairs), 4.4), squeeze=False)
    for ax, (a, b) in zip(axes[0], pairs):
        i, j = names.index(a), names.index(b)
        if len(ok):
            ax.scatter(values[~feasible, i], values[~feasible, j], s=8, c='#d88', marker='x',
                       label='infeasible')
            ax.scatter(values[feasible, i], values[feasible, j], s=8, c='#999',
                       label='feasible')
            ax.scatter(values[on_front, i], values[on_front, j], s=26, c='#1f77b4',
                       label='Pareto front')
        d = record.get('default')
        if d and d['error'] is None:
            ax.scatter([d['objectives'][a]], [d['objectives'][b]], s=140, c='#e6a000',
                       marker='*', label='default design', zorder=5)
        ax.scatter([PAPER[a]], [PAPER[b]], s=80, facecolors='none', edgecolors='k',
                   label='paper', zorder=5)
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    return plots.save(fig, path)


def convergence_figure(record, path):
    """Plot the best feasible value of each objective against the number of candidates."""
    names = record['objectives']
    fig, axes = plt.subplots(1, len(names), figsize=(4.6 * len(names), 3.6), squeeze=False)
    for ax, k in zip(axes[0], names):
        best, xs, ys = -np.inf, [], []
        for e in record['evaluations']:
            if e['error'] is None and e['feasible']:
                best = max(best, e['objectives'][k])
            xs.append(e['number'])
            ys.append(best if np.isfinite(best) else np.nan)
        ax.plot(xs, ys)
        d = record.get('default')
        if d and d['error'] is None:
            ax.axhline(d['objectives'][k], color='#e6a000', ls='--', label='default design')
        ax.set_xlabel('candidates')
        ax.set_ylabel(f'best feasible {k}')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return plots.save(fig, path)


def design_rows(record, limit=12):
    """
    Return the table's designs.

    The best per objective, then the front, beside default and paper.
    """
    by_number = {e['number']: e for e in record['evaluations']}
    chosen = []
    for k, n in record['best'].items():
        chosen.append((f'best {k}', by_number[n]))
    for n in record['pareto']:
        if len(chosen) >= limit:
            break
        if all(e['number'] != n for _, e in chosen):
            chosen.append(('Pareto', by_number[n]))
    if record.get('default'):
        chosen.append(('default design', record['default']))
    return chosen


def write_report(out_dir, record, interactive=True):
    """
    Write report.html: the Pareto front, the convergence and the best designs' parameters.

    ``interactive``: with the plotly view of the front (each candidate's parameters on
    hover, the default and the paper's design marked) above the static figures.
    """
    params = list(record['space']['parameters'])
    names = record['objectives_all']
    figures = {
        'pareto.png': pareto_figure(record, os.path.join(out_dir, 'pareto.png')),
        'convergence.png': convergence_figure(record, os.path.join(out_dir,
                                                                   'convergence.png')),
    }
    header = ['design', '#'] + params + names + ['x mm', 'y mm', 'z mm', 'feasible']
    rows = []
    for label, e in design_rows(record):
        rows.append([label, e.get('number', '-')]
                    + [e['parameters'].get(p, record['default_parameters'].get(p))
                       for p in params]
                    + [e['objectives'][k] if e['objectives'] else '-' for k in names]
                    + (e['extent_mm'] or ['-'] * 3) + ['yes' if e['feasible'] else 'no'])
    rows.append(['paper', '-'] + ['-'] * len(params) + [PAPER[k] for k in names]
                + PAPER['extent_mm'] + ['-'])
    done = len(record['evaluations'])
    feasible = sum(1 for e in record['evaluations'] if e['error'] is None and e['feasible'])
    failed = sum(1 for e in record['evaluations'] if e['error'] is not None)
    run = (f'{done} of {record["budget"]} candidates, {feasible} feasible, {failed} rejected by '
           f'the geometry; seed {record["seed"]}, batches of {record["batch_size"]}, sampler '
           f'{record["sampler"]} (optuna {record["optuna"]}); scheduler {record["scheduler"]}, '
           f'workers {", ".join(record["workers"])}')
    objectives = ''.join(f'<li>{html.escape(k)}: {html.escape(OBJECTIVES[k])}</li>'
                         for k in names)
    views, head, tail = [], '', ''
    if interactive and any(e['error'] is None for e in record['evaluations']):
        from sinaflex_master_analysis.reports import interactive as views_of
        figs = views_of.FigureSet('opt')
        fig, note = views_of.pareto_view(record, PAPER)
        views.append(('Interactive: the Pareto front', figs.figure(fig, 480) + Markup(
            f'<p class="note">{escape(note)}</p>')))
        head, tail = figs.head(), figs.tail()
    write_text_atomic(os.path.join(out_dir, 'report.html'), page('Design optimisation', [
        ('Run', f'<p>{html.escape(run)}</p><ul>{objectives}</ul>'),
        *views,
        ('Pareto front', img(figures['pareto.png'], 'Pareto front')),
        ('Best designs beside the default and the paper', table(header, rows)),
        ('Convergence', img(figures['convergence.png'], 'convergence')),
        ('Space and constraints', f'<pre>{html.escape(repr(record["space"]))}</pre>'),
    ], head, tail))
