"""The ``study`` verb: one sweep per value of one or two geometry keys."""

import math
import os

from sinaflex_master_analysis.cli.common import (InputError, add_sweep_options, geometry_and_model,
                                                 grid_of, output_folder, progress)


def register(sub):
    """Add the verb's parser to ``sub``."""
    st = sub.add_parser('study', help='vary one or two geometry values; GCI, envelope, points',
                        description='One sweep per value: writes study.csv/json/txt/png.')
    st.add_argument('--vary', action='append', required=True, metavar='KEY=START:STOP:COUNT',
                    help='a geometry value as in the YAML, e.g. '
                         'links.upper_arm_length_m=0.2:0.35:6 (once or twice)')
    add_sweep_options(st)
    st.add_argument('--out', default='reports/study', metavar='DIR')
    st.set_defaults(func=run)


def run(args, out):
    """The ``study`` subcommand."""
    from sinaflex_master_analysis.workspace.study import (StudyError, parse_vary, run_study,
                                                          write_study)
    geometry, _ = geometry_and_model(args)
    try:
        varies = [parse_vary(v) for v in args.vary]
    except StudyError as exc:
        raise InputError(str(exc)) from None
    if len(varies) > 2:
        raise InputError('--vary may be given once or twice')
    grid_of(geometry, args)   # validates the grid before the long run
    out_dir = output_folder(args.out)
    total = math.prod(len(v) for _, v in varies)
    try:
        with progress(total, 'study') as bar:
            rows = run_study(geometry, args.handle, varies, args.grid, args.index,
                             args.include_roll, progress=bar.update)
    except StudyError as exc:
        raise InputError(str(exc)) from None
    best = write_study(out_dir, varies, rows, args.index,
                       {'handle': args.handle, 'grid_counts': list(args.grid),
                        'geometry_sha256': geometry.sha256()})
    from sinaflex_master_analysis.workspace.study import format_rows
    out.write(format_rows([k for k, _ in varies], rows, args.index))
    keys = ', '.join(f'{k} = {best[k]:.4f}' for k, _ in varies)
    out.write(f'best GCI ({args.index}) {best["gci"]:.4f} at {keys}\n'
              f'table: {os.path.join(out_dir, "study.csv")}, plot: '
              f'{os.path.join(out_dir, "study.png")}\n')
    return 0
