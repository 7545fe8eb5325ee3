"""
Design study: how GCI, envelope and point count change with one or two geometry values.

The compute side only: the configurations (validated before anything runs) and the sweep of
one configuration, a plain function that a worker process calls. jobs/study.py runs them on the
cluster; reports/study.py writes the table and the figure.
"""

import itertools

import numpy as np

from sinaflex_master_kinematics.core.geometry import GeometryError, set_value, validate_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel

from sinaflex_master_analysis.workspace.sweep import (envelope, index_statistics, make_grid,
                                                      run_sweep)

MAX_CONFIGURATIONS = 200 * 200


class StudyError(ValueError):
    """An invalid --vary specification or a study that cannot give an answer."""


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


def study_configurations(geometry, varies):
    """
    Every combination of the varied values, as (values, validated geometry), in table order.

    The first key varies slowest. StudyError names the first combination the geometry rejects.
    """
    keys = [k for k, _ in varies]
    if len(set(keys)) != len(keys):
        raise StudyError('--vary: the same key twice')
    configs = []
    for combo in itertools.product(*[v for _, v in varies]):
        g = geometry
        try:
            for key, value in zip(keys, combo):
                g = set_value(g, key, float(value))
        except GeometryError as exc:
            raise StudyError(str(exc)) from None
        configs.append((tuple(float(v) for v in combo), g))
    return configs


def evaluate_configuration(geometry_data, handle, counts, index, roll_count=0,
                           characteristic_length_m=1.0):
    """
    Sweep one configuration (geometry as its dict) and return its table row.

    The row has ``points`` = 0 and None for every statistic when the interference rule
    leaves no grid point.
    """
    g = validate_geometry(geometry_data)
    model = HandleModel.from_geometry(g, handle)
    result = run_sweep(model, make_grid(g, counts, roll_count, force=True),
                       characteristic_length_m=characteristic_length_m,
                       points=('rcm', 'ee') if index == 'manipulability_ee' else ('rcm',))
    n = int(result.q.shape[0])
    if n == 0:
        return {'points': 0, 'gci': None, 'index_min': None, 'index_max': None,
                'fraction_above_0_44': None, 'extent_mm': [None, None, None],
                'gci_full_jacobian': None}
    stats = index_statistics(result.readings[index])
    return {'points': n, 'gci': stats['gci'], 'index_min': stats['min'],
            'index_max': stats['max'], 'fraction_above_0_44': stats['fraction_above_0_44'],
            'extent_mm': envelope(result.p_ee_m)['extent_mm'],
            'gci_full_jacobian': float(result.readings['manipulability'].mean())}


def best_row(rows):
    """Return the row with the highest GCI of those with points; StudyError when none has any."""
    with_points = [r for r in rows if r['points'] > 0]
    if not with_points:
        raise StudyError('no grid point survives the interference rule in any configuration; '
                         'widen interference.theta2_minus_theta3_rad or the varied ranges')
    return max(with_points, key=lambda r: r['gci'])


def format_rows(keys, rows, index):
    """Format a plain-text table of the study."""
    head = ''.join(f'{k:>28}' for k in keys) + f"{'points':>10}{'GCI ' + index:>22}" \
        + f"{'x mm':>8}{'y mm':>8}{'z mm':>8}"
    lines = [head]
    for r in rows:
        if r['points'] == 0:
            stats = f"{'-':>22}" + f"{'-':>8}" * 3
        else:
            stats = f"{r['gci']:>22.4f}" + ''.join(f'{v:>8.1f}' for v in r['extent_mm'])
        lines.append(''.join(f'{r[k]:>28.4f}' for k in keys) + f"{r['points']:>10,}" + stats)
    return '\n'.join(lines) + '\n'
