"""The ``sweep`` verb: the paper's workspace sweep of one geometry."""

import os
import time

from sinaflex_master_analysis.cli.common import (InputError, add_sweep_options, geometry_and_model,
                                                 grid_of, output_folder, progress)


def register(sub):
    """Add the verb's parser to ``sub``."""
    sw = sub.add_parser('sweep', help='the workspace sweep of the paper (section IV)',
                        description='Sweep the joint grid, write summary.json, points.npz, '
                                    'figures and a self-contained report.html into --out.')
    add_sweep_options(sw)
    sw.add_argument('--out', default='reports/workspace', metavar='DIR',
                    help='output directory (default %(default)s)')
    sw.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    sw.set_defaults(func=run)


def run(args, out):
    """The ``sweep`` subcommand."""
    from sinaflex_master_analysis.workspace.sweep import run_sweep
    from sinaflex_master_analysis.reports.workspace import reading_statistics, write_report
    t_start = time.perf_counter()
    geometry, model = geometry_and_model(args)
    grid = grid_of(geometry, args)
    out_dir = output_folder(args.out)
    with progress(grid.full_size, f'sweep {args.handle}') as bar:
        result = run_sweep(model, grid, characteristic_length_m=args.characteristic_length,
                           points=('rcm', 'ee'), progress=bar.update)
    if result.q.shape[0] == 0:
        raise InputError('no grid point satisfies the interference rule; widen '
                         'interference.theta2_minus_theta3_rad or the theta2/theta3 limits')
    readings, by_unit = reading_statistics(model, grid, args.characteristic_length,
                                           result.readings)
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
