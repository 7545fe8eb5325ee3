"""``sinaflex-workspace``: workspace sweeps, design studies and bag replays.

Examples::

    sinaflex-workspace sweep --out reports/workspace          # the paper's study
    sinaflex-workspace sweep --grid 5 5 5 8 8 --index manipulability --out /tmp/small
    sinaflex-workspace study --vary links.upper_arm_length_m=0.2:0.35:6 --out /tmp/study
"""

import argparse
import math
import os
import sys
import time

from sinaflex_master_kinematics.geometry import GeometryError, load_geometry
from sinaflex_master_kinematics.kinematics import HandleModel

EXIT_INPUT = 3
EXIT_INTERRUPTED = 130


class InputError(Exception):
    """Bad user input: reported on stderr with exit code 3."""


def _progress(total, desc):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit='pt', unit_scale=True, disable=None,
                file=sys.stderr, leave=False)


def _geometry_and_model(args):
    try:
        geometry = load_geometry(args.geometry)
        return geometry, HandleModel.from_geometry(geometry, args.handle)
    except GeometryError as exc:
        raise InputError(f'geometry: {exc}') from None
    except ValueError as exc:
        raise InputError(str(exc)) from None


def _out_dir(path):
    from .report import OutputError, prepare_out_dir
    try:
        return prepare_out_dir(path)
    except OutputError as exc:
        raise InputError(str(exc)) from None


def _grid(geometry, args):
    from .sweep import GridError, make_grid
    try:
        return make_grid(geometry, args.grid, args.include_roll, force=args.force)
    except GridError as exc:
        raise InputError(str(exc)) from None


def cmd_sweep(args, out):
    """The ``sweep`` subcommand."""
    from .sweep import run_sweep
    from .workspace_report import reading_statistics, write_report
    t_start = time.perf_counter()
    geometry, model = _geometry_and_model(args)
    grid = _grid(geometry, args)
    out_dir = _out_dir(args.out)
    with _progress(grid.full_size, f'sweep {args.handle}') as bar:
        result = run_sweep(model, grid, characteristic_length_m=args.characteristic_length,
                           progress=bar.update)
    if result.q.shape[0] == 0:
        raise InputError('no grid point satisfies the interference rule; widen '
                         'interference.theta2_minus_theta3_rad or the theta2/theta3 limits')
    readings, by_unit = reading_statistics(model, grid, args.characteristic_length)
    summary = write_report(out_dir, model, grid, result, args.index, readings, by_unit,
                           t_start, make_figures=not args.no_figures)
    ext = summary['extent_mm']
    out.write(
        f"{summary['points']:,} points ({summary['removed_by_interference']:,} removed by the "
        f"interference rule), envelope {ext[0]:.0f} x {ext[1]:.0f} x {ext[2]:.0f} mm\n"
        f"GCI ({args.index}) {summary['gci']:.4f}, range {summary['manipulability']['min']:.3f}"
        f" to {summary['manipulability']['max']:.3f}, above 0.44: "
        f"{100 * summary['fraction_above_0_44']:.1f} %\n"
        f"full-J manipulability (paper eq 6, metres): GCI "
        f"{summary['readings']['manipulability']['gci']:.4f}, max "
        f"{summary['readings']['manipulability']['max']:.4f} (ceiling ~0.436)\n"
        f"reading that matches the paper: {summary['reading_matching_the_paper']}\n"
        f"compute {summary['elapsed_s']['compute']:.2f} s, total "
        f"{summary['elapsed_s']['total']:.2f} s\n"
        f"report: {os.path.join(out_dir, 'report.html')}\n")
    return 0


def cmd_study(args, out):
    """The ``study`` subcommand."""
    from .study import StudyError, parse_vary, run_study, write_study
    geometry, _ = _geometry_and_model(args)
    try:
        varies = [parse_vary(v) for v in args.vary]
    except StudyError as exc:
        raise InputError(str(exc)) from None
    if len(varies) > 2:
        raise InputError('--vary may be given once or twice')
    _grid(geometry, args)   # validates the grid before the long run
    out_dir = _out_dir(args.out)
    total = math.prod(len(v) for _, v in varies)
    try:
        with _progress(total, 'study') as bar:
            rows = run_study(geometry, args.handle, varies, args.grid, args.index,
                             args.include_roll, progress=bar.update)
    except StudyError as exc:
        raise InputError(str(exc)) from None
    best = write_study(out_dir, varies, rows, args.index,
                       {'handle': args.handle, 'grid_counts': list(args.grid),
                        'geometry_sha256': geometry.sha256()})
    from .study import format_rows
    out.write(format_rows([k for k, _ in varies], rows, args.index))
    keys = ', '.join(f'{k} = {best[k]:.4f}' for k, _ in varies)
    out.write(f'best GCI ({args.index}) {best["gci"]:.4f} at {keys}\n'
              f'table: {os.path.join(out_dir, "study.csv")}, plot: '
              f'{os.path.join(out_dir, "study.png")}\n')
    return 0


def _positive_length(text):
    v = float(text)
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError('must be a positive finite length [m]')
    return v


def _add_sweep_options(p):
    from .sweep import DEFAULT_COUNTS, INDEX_CHOICES
    p.add_argument('--handle', choices=('left', 'right'), default='right',
                   help='handle (default right; both give the same numbers, mirrored)')
    p.add_argument('--geometry', metavar='FILE', help='geometry YAML (default: installed)')
    p.add_argument('--grid', nargs=5, type=int, default=list(DEFAULT_COUNTS),
                   metavar=('N1', 'N2', 'N3', 'NYAW', 'NPITCH'),
                   help='values per joint over its limits (default %(default)s: 508,200 '
                        'points after the interference rule)')
    p.add_argument('--include-roll', type=int, default=0, metavar='N',
                   help='also sweep roll with N values (default 0: left out by symmetry)')
    p.add_argument('--index', choices=INDEX_CHOICES, default='translational',
                   help='index reported as the GCI (default translational: the reading that '
                        'reproduces the paper; all readings are in the report)')
    p.add_argument('--characteristic-length', type=_positive_length, default=1.0, metavar='M',
                   help='divide the linear rows by M [m] for the full-J index (default 1 = m)')
    p.add_argument('--force', action='store_true', help='allow grids over 20 M points')


def build_parser():
    """The argument parser."""
    p = argparse.ArgumentParser(prog='sinaflex-workspace',
                                description='Workspace and dexterity analysis of the Sinaflex '
                                            'master handles.')
    sub = p.add_subparsers(dest='command', required=True)
    sw = sub.add_parser('sweep', help='the workspace sweep of the paper (section IV)',
                        description='Sweep the joint grid, write summary.json, points.npz, '
                                    'figures and a self-contained report.html into --out.')
    _add_sweep_options(sw)
    sw.add_argument('--out', default='reports/workspace', metavar='DIR',
                    help='output directory (default %(default)s)')
    sw.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    sw.set_defaults(func=cmd_sweep)
    st = sub.add_parser('study', help='vary one or two geometry values; GCI, envelope, points',
                        description='One sweep per value: writes study.csv/json/txt/png.')
    st.add_argument('--vary', action='append', required=True, metavar='KEY=START:STOP:COUNT',
                    help='a geometry value as in the YAML, e.g. '
                         'links.upper_arm_length_m=0.2:0.35:6 (once or twice)')
    _add_sweep_options(st)
    st.add_argument('--out', default='reports/study', metavar='DIR')
    st.set_defaults(func=cmd_study)
    return p


def main(argv=None, out=None):
    """Console-script entry point; returns the exit code."""
    out = out or sys.stdout
    args = build_parser().parse_args(argv)
    try:
        return args.func(args, out)
    except InputError as exc:
        print(f'sinaflex-workspace: error: {exc}', file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print('sinaflex-workspace: interrupted; no summary.json was written', file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == '__main__':
    sys.exit(main())
