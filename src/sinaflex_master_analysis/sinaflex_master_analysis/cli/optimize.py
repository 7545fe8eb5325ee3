"""The ``optimize`` verb: search geometry values for the best workspace, on a Dask cluster."""

import argparse
import json
import math
import os

from sinaflex_master_analysis.cli.cluster import add_cluster_options, check_grid, open_cluster
from sinaflex_master_analysis.cli.common import InputError, geometry_and_model, output_folder

# What must match for --resume to continue a recorded run.
RESUME_KEYS = ('space_sha256', 'seed', 'batch_size', 'objectives', 'handle', 'grid_counts',
               'geometry_sha256', 'sampler')


def _budget(text):
    from sinaflex_master_analysis.workspace.optimize import MAX_BUDGET
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= MAX_BUDGET:
        raise argparse.ArgumentTypeError(f'must be an integer from 1 to {MAX_BUDGET:,}')
    return n


def _batch(text):
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 2 <= n <= 4096:
        raise argparse.ArgumentTypeError('must be an integer from 2 to 4096')
    return n


def _seed(text):
    try:
        n = int(text)
    except ValueError:
        n = -1
    if not 0 <= n < 2 ** 32:
        raise argparse.ArgumentTypeError('must be an integer from 0 to 2^32 - 1')
    return n


def register(sub):
    """Add the verb's parser to ``sub``."""
    from sinaflex_master_analysis.workspace.optimize import OBJECTIVES
    from sinaflex_master_analysis.workspace.sweep import DEFAULT_COUNTS
    op = sub.add_parser(
        'optimize', help='search geometry values for the best workspace (Dask cluster)',
        description='Each candidate is a full sweep, a task on the cluster; optuna proposes '
                    'them in batches (NSGA-II for several objectives, TPE for one). Writes '
                    'optimization.json (after every batch) and report.html into --out.')
    op.add_argument('--space', required=True, metavar='SPACE.yaml',
                    help='parameters (dotted geometry keys -> [min, max]), constraints, '
                         'objectives (docs/scaling.md)')
    op.add_argument('--budget', type=_budget, required=True, metavar='N',
                    help='candidates to evaluate in all')
    op.add_argument('--seed', type=_seed, default=0, metavar='S', help='default 0')
    op.add_argument('--batch-size', type=_batch, default=32, metavar='B',
                    help='candidates per batch, also NSGA-II\'s population (default 32; part '
                         'of the result like the seed: it does not follow the worker count)')
    op.add_argument('--objectives', nargs='+', choices=list(OBJECTIVES), metavar='NAME',
                    help='override the space file\'s objectives (all maximised): '
                         + ', '.join(OBJECTIVES))
    op.add_argument('--handle', choices=('left', 'right'), default='right')
    op.add_argument('--geometry', metavar='FILE', help='base geometry YAML (default: installed)')
    op.add_argument('--grid', nargs=5, type=int, default=list(DEFAULT_COUNTS),
                    metavar=('N1', 'N2', 'N3', 'NYAW', 'NPITCH'),
                    help='grid of every candidate\'s sweep (default %(default)s)')
    op.add_argument('--resume', action='store_true',
                    help='continue the run recorded in --out (nothing is evaluated twice)')
    add_cluster_options(op)
    op.add_argument('--out', default='reports/optimize', metavar='DIR')
    op.add_argument('--no-interactive', action='store_true',
                    help='report.html without the interactive (plotly) view')
    op.set_defaults(func=run, include_roll=0, force=False)


def _previous(out_dir, record):
    from sinaflex_master_analysis.reports.optimize import STATE
    path = os.path.join(out_dir, STATE)
    if not os.path.exists(path):
        return [], None
    try:
        with open(path, encoding='utf-8') as f:
            old = json.load(f)
        if not isinstance(old, dict) or not isinstance(old.get('evaluations'), list):
            raise ValueError('no evaluations list')
        for key in RESUME_KEYS:
            if old.get(key) != record[key]:
                raise InputError(f'--resume: {path} was made with another {key} '
                                 f'({old.get(key)!r}, now {record[key]!r}); use a fresh --out')
        evaluations = old['evaluations']
        for k, e in enumerate(evaluations):
            _check_evaluation(e, k, record['objectives'])
        default = old.get('default')
        if default is not None:
            _check_evaluation({**default, 'number': -1}, -1, record['objectives'])
        return evaluations, default
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(f'--resume: {path} is not a readable optimization record '
                         f'({exc})') from None


def _number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_evaluation(e, k, objectives):
    # What the search tells optuna again on resume: anything else is a damaged record.
    if not (isinstance(e, dict) and e.get('number') == k
            and isinstance(e.get('parameters'), dict) and 'error' in e):
        raise ValueError(f'evaluation {k}: no number {k}, parameters or error')
    if e['error'] is None:
        obj, cons = e.get('objectives'), e.get('constraints')
        if not (isinstance(obj, dict) and all(_number(obj.get(n)) for n in objectives)
                and isinstance(cons, dict) and all(_number(v) for v in cons.values())
                and all(_number(v) for v in e['parameters'].values())):
            raise ValueError(f'evaluation {k}: objectives, constraints or parameters are '
                             f'not numbers')


def run(args, out):
    """Run the ``optimize`` subcommand."""
    import optuna
    from sinaflex_master_analysis.jobs.cluster import ClusterError
    from sinaflex_master_analysis.jobs.optimize import run_optimize
    from sinaflex_master_analysis.reports.optimize import write_report, write_state
    from sinaflex_master_analysis.workspace.optimize import (
        OBJECTIVES, OptimizeError, PAPER, SpaceError, best_numbers, check_objectives,
        load_space, pareto_numbers, sampler_for)
    geometry, _ = geometry_and_model(args)
    check_grid(geometry, args)
    try:
        space = load_space(args.space, geometry)
        if args.objectives:
            space = type(space)(space.parameters, space.constraints,
                                check_objectives(args.objectives), space.sha256)
    except SpaceError as exc:
        raise InputError(str(exc)) from None
    out_dir = output_folder(args.out)
    objectives = list(space.objectives)
    record = {
        'space': space.describe(), 'space_file': os.path.abspath(args.space),
        'space_sha256': space.sha256, 'seed': args.seed, 'budget': args.budget,
        'batch_size': args.batch_size, 'objectives': objectives,
        'objectives_all': list(OBJECTIVES), 'directions': ['maximize'] * len(objectives),
        'sampler': type(sampler_for(objectives, 0, args.batch_size)).__name__,
        'optuna': optuna.__version__, 'handle': args.handle, 'grid_counts': list(args.grid),
        'geometry_sha256': geometry.sha256(),
        'default_parameters': {k: _value_at(geometry, k) for k in space.parameters},
        'paper': PAPER, 'scheduler': None, 'workers': [], 'complete': False,
        'evaluations': [], 'default': None, 'pareto': [], 'best': {},
    }
    previous, previous_default = _previous(out_dir, record) if args.resume else ([], None)

    def save(evaluations, default, n_new):
        record.update(evaluations=evaluations, default=default, evaluated_this_run=n_new)
        write_state(out_dir, record)
    try:
        with open_cluster(args) as client:
            evaluations, default, run_info = run_optimize(
                client, space, geometry, args.budget, args.seed, args.batch_size, args.handle,
                args.grid, previous, previous_default, on_batch=save)
    except (ClusterError, OptimizeError) as exc:
        raise InputError(str(exc)) from None
    workers = sorted({e['worker'] for e in evaluations if e.get('worker')})
    record.update(evaluations=evaluations, default=default, scheduler=run_info['scheduler'],
                  workers=workers, evaluated_this_run=run_info['evaluated'], complete=True,
                  reused_from_previous_run=len(evaluations) - run_info['evaluated'],
                  pareto=pareto_numbers(evaluations, objectives),
                  best=best_numbers(evaluations, objectives))
    write_report(out_dir, record, interactive=not args.no_interactive)
    write_state(out_dir, record)
    out.write(summary_text(record, out_dir))
    return 0


def _value_at(geometry, key):
    node = geometry.to_dict()
    for part in key.split('.'):
        node = node[int(part)] if isinstance(node, list) else node[part]
    return float(node)


def summary_text(record, out_dir):
    """Return what the command prints: counts, the best design beside the default."""
    by_number = {e['number']: e for e in record['evaluations']}
    lines = [f"{len(record['evaluations'])} candidates ({record['evaluated_this_run']} "
             f"evaluated now, {record['reused_from_previous_run']} from the record), "
             f"{sum(1 for e in record['evaluations'] if e['error'] is None and e['feasible'])}"
             f" feasible, Pareto front of {len(record['pareto'])}; "
             f"{len(record['workers'])} workers ({record['scheduler']})"]
    d = record['default']
    for k, n in record['best'].items():
        e = by_number[n]
        params = ', '.join(f'{p} = {v:.4f}' for p, v in e['parameters'].items())
        was = f" (default design {d['objectives'][k]:.4g})" if d and d['objectives'] else ''
        lines.append(f"best {k}: {e['objectives'][k]:.4g}{was} at #{n}: {params}")
    if not record['best']:
        lines.append('no feasible candidate: relax the constraints or widen the ranges')
    lines.append(f"record: {os.path.join(out_dir, 'optimization.json')}, report: "
                 f"{os.path.join(out_dir, 'report.html')}")
    return '\n'.join(lines) + '\n'
