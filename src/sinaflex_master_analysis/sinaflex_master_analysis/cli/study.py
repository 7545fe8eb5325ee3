"""The ``study`` verb: one sweep per value of one or two geometry keys, on a Dask cluster."""

import os

from sinaflex_master_analysis.cli.cluster import add_cluster_options, check_grid, open_cluster
from sinaflex_master_analysis.cli.common import (InputError, add_sweep_options, geometry_and_model,
                                                 output_folder)


def register(sub):
    """Add the verb's parser to ``sub``."""
    st = sub.add_parser('study', help='vary one or two geometry values; GCI, envelope, points',
                        description='One sweep per value, each a task on a Dask cluster: '
                                    'writes study.csv/json/txt/png and report.html.')
    st.add_argument('--vary', action='append', required=True, metavar='KEY=START:STOP:COUNT',
                    help='a geometry value as in the YAML, e.g. '
                         'links.upper_arm_length_m=0.2:0.35:6 (once or twice)')
    add_sweep_options(st)
    add_cluster_options(st)
    st.add_argument('--out', default='reports/study', metavar='DIR')
    st.set_defaults(func=run)


def run(args, out):
    """Run the ``study`` subcommand."""
    from sinaflex_master_analysis.jobs.cluster import ClusterError
    from sinaflex_master_analysis.jobs.study import run_study
    from sinaflex_master_analysis.reports.study import write_study
    from sinaflex_master_analysis.workspace.study import (StudyError, format_rows, parse_vary,
                                                          study_configurations)
    geometry, _ = geometry_and_model(args)
    try:
        varies = [parse_vary(v) for v in args.vary]
    except StudyError as exc:
        raise InputError(str(exc)) from None
    if len(varies) > 2:
        raise InputError('--vary may be given once or twice')
    keys = [k for k, _ in varies]
    check_grid(geometry, args)      # validates the grid before the long run
    try:
        configs = study_configurations(geometry, varies)
    except StudyError as exc:
        raise InputError(str(exc)) from None
    out_dir = output_folder(args.out)
    try:
        with open_cluster(args) as client:
            rows, run_info = run_study(client, configs, keys, args.handle, args.grid,
                                       args.index, args.include_roll,
                                       args.characteristic_length)
    except ClusterError as exc:
        raise InputError(str(exc)) from None
    meta = {'handle': args.handle, 'grid_counts': list(args.grid),
            'include_roll': args.include_roll,
            'characteristic_length_m': args.characteristic_length,
            'geometry_sha256': geometry.sha256(), **run_info}
    try:
        best = write_study(out_dir, keys, rows, args.index, meta)
    except StudyError as exc:
        raise InputError(str(exc)) from None
    out.write(format_rows(keys, rows, args.index))
    empty = sum(1 for r in rows if r['points'] == 0)
    if empty:
        out.write(f'{empty} of {len(rows)} configurations keep no grid point after the '
                  f'interference rule (left blank)\n')
    values = ', '.join(f'{k} = {best[k]:.4f}' for k in keys)
    out.write(f'best GCI ({args.index}) {best["gci"]:.4f} at {values}\n'
              f'{len(rows)} configurations on {len(run_info["workers"])} workers '
              f'({run_info["scheduler"]})\n'
              f'table: {os.path.join(out_dir, "study.csv")}, plot: '
              f'{os.path.join(out_dir, "study.png")}, report: '
              f'{os.path.join(out_dir, "report.html")}\n')
    return 0
