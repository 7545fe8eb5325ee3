"""Design study: how GCI, envelope and point count change with one or two geometry values."""

import csv
import itertools
import os

import numpy as np

from sinaflex_master_kinematics.core.geometry import GeometryError, set_value
from sinaflex_master_kinematics.core.kinematics import HandleModel

from sinaflex_master_analysis.reports import plots
from sinaflex_master_analysis.reports.html import write_json_atomic, write_text_atomic
from sinaflex_master_analysis.workspace.sweep import (envelope, index_statistics, make_grid,
                                                      run_sweep)


class StudyError(ValueError):
    """An invalid --vary specification."""


def parse_vary(spec: str):
    """``KEY=START:STOP:COUNT`` -> (key, values); StudyError with the reason otherwise."""
    if '=' not in spec:
        raise StudyError(f'--vary {spec!r}: expected KEY=START:STOP:COUNT')
    key, rng = spec.split('=', 1)
    parts = rng.split(':')
    if len(parts) != 3:
        raise StudyError(f'--vary {spec!r}: expected START:STOP:COUNT after "="')
    try:
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise StudyError(f'--vary {spec!r}: START and STOP must be numbers, COUNT an '
                         f'integer') from None
    if not 1 <= count <= 200:
        raise StudyError(f'--vary {spec!r}: COUNT must be between 1 and 200')
    if not (np.isfinite(start) and np.isfinite(stop)):
        raise StudyError(f'--vary {spec!r}: START and STOP must be finite')
    return key.strip(), np.linspace(start, stop, count)


def run_study(geometry, handle, varies, counts, index, roll_count=0, progress=None):
    """One sweep per combination of the varied values; returns the table rows."""
    keys = [k for k, _ in varies]
    rows = []
    for combo in itertools.product(*[v for _, v in varies]):
        g = geometry
        try:
            for key, value in zip(keys, combo):
                g = set_value(g, key, float(value))
        except GeometryError as exc:
            raise StudyError(str(exc)) from None
        model = HandleModel.from_geometry(g, handle)
        result = run_sweep(model, make_grid(g, counts, roll_count),
                           points=('rcm', 'ee') if index == 'manipulability_ee' else ('rcm',))
        stats = index_statistics(result.readings[index])
        rows.append({**dict(zip(keys, map(float, combo))), 'points': int(result.q.shape[0]),
                     'gci': stats['gci'], 'index_min': stats['min'], 'index_max': stats['max'],
                     'fraction_above_0_44': stats['fraction_above_0_44'],
                     'extent_mm': envelope(result.p_ee_m)['extent_mm'],
                     'gci_full_jacobian': float(result.readings['manipulability'].mean())})
        if progress is not None:
            progress(1)
    return rows


def write_study(out_dir, varies, rows, index, meta):
    """study.csv, study.json and study.png (GCI, envelope, points per value)."""
    keys = [k for k, _ in varies]
    with open(os.path.join(out_dir, 'study.csv'), 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(keys + ['points', f'gci_{index}', 'index_min', 'index_max',
                           'fraction_above_0_44', 'extent_x_mm', 'extent_y_mm', 'extent_z_mm',
                           'gci_full_jacobian'])
        for r in rows:
            w.writerow([r[k] for k in keys] + [r['points'], r['gci'], r['index_min'],
                                               r['index_max'], r['fraction_above_0_44'],
                                               *r['extent_mm'], r['gci_full_jacobian']])
    first = keys[0]
    plots.study_plot([r[first] for r in rows], rows, first,
                     os.path.join(out_dir, 'study.png'))
    best = max(rows, key=lambda r: r['gci'])
    write_json_atomic(os.path.join(out_dir, 'study.json'),
                      {**meta, 'varied': keys, 'index': index, 'rows': rows, 'best': best})
    write_text_atomic(os.path.join(out_dir, 'study.txt'), format_rows(keys, rows, index))
    return best


def format_rows(keys, rows, index):
    """A plain-text table of the study."""
    head = ''.join(f'{k:>28}' for k in keys) + f"{'points':>10}{'GCI ' + index:>22}" \
        + f"{'x mm':>8}{'y mm':>8}{'z mm':>8}"
    lines = [head]
    for r in rows:
        lines.append(''.join(f'{r[k]:>28.4f}' for k in keys) + f"{r['points']:>10,}"
                     f"{r['gci']:>22.4f}" + ''.join(f'{v:>8.1f}' for v in r['extent_mm']))
    return '\n'.join(lines) + '\n'
