"""The ``sweep`` verb: the paper's workspace sweep of one geometry (one process, no cluster)."""

import os
import threading
import time

from sinaflex_master_analysis.cli.cluster import check_grid
from sinaflex_master_analysis.cli.common import (InputError, add_sweep_options, geometry_and_model,
                                                 output_folder, progress)


def register(sub):
    """Add the verb's parser to ``sub``."""
    sw = sub.add_parser('sweep', help='the workspace sweep of the paper (section IV)',
                        description='Sweep the joint grid, write summary.json, points.npz, '
                                    'figures and a self-contained report.html into --out.')
    add_sweep_options(sw)
    sw.add_argument('--out', default='reports/workspace', metavar='DIR',
                    help='output directory (default %(default)s)')
    sw.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    sw.add_argument('--no-interactive', action='store_true',
                    help='report.html without the interactive (plotly) views')
    sw.set_defaults(func=run)


def check_out_dir(path):
    """Refuse an output folder whose summary.json (or report.html) is not a file."""
    for name in ('summary.json', 'report.html', 'points.npz'):
        target = os.path.join(path, name)
        if os.path.lexists(target) and not os.path.isfile(target):
            raise InputError(f'--out {path!r}: {name} there is not a regular file; choose '
                             f'another folder or remove it')


class _Ticking:
    """A tqdm bar of steps whose elapsed time refreshes while a long step runs."""

    def __init__(self, bar, period_s=0.5):
        self.bar, self.period_s = bar, period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._tick, daemon=True)

    def _tick(self):
        while not self._stop.wait(self.period_s):
            self.bar.refresh()

    def step(self, name):
        self.bar.set_postfix_str(name, refresh=False)
        self.bar.update(1)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def run(args, out):
    """Run the ``sweep`` subcommand."""
    from tqdm import tqdm
    import sys
    from sinaflex_master_analysis.reports.workspace import (REPORT_STEPS, reading_statistics,
                                                            write_report)
    from sinaflex_master_analysis.workspace.sweep import run_sweep
    t_start = time.perf_counter()
    geometry, model = geometry_and_model(args)
    grid = check_grid(geometry, args)
    check_out_dir(args.out)
    out_dir = output_folder(args.out)
    with progress(grid.full_size, f'sweep {args.handle}') as bar:
        result = run_sweep(model, grid, characteristic_length_m=args.characteristic_length,
                           points=('rcm', 'ee'), progress=bar.update)
    if result.q.shape[0] == 0:
        raise InputError('no grid point satisfies the interference rule; widen '
                         'interference.theta2_minus_theta3_rad or the theta2/theta3 limits')
    steps = 1 + (REPORT_STEPS if not args.no_figures else 3) + (not args.no_interactive)
    with tqdm(total=steps, desc='write', unit='step', disable=None, file=sys.stderr,
              leave=False) as bar, _Ticking(bar) as ticking:
        bar.set_postfix_str('readings per length unit', refresh=False)
        readings, by_unit = reading_statistics(model, grid, args.characteristic_length,
                                               result.readings)
        ticking.step('readings')
        summary = write_report(out_dir, model, grid, result, args.index, readings, by_unit,
                               t_start, make_figures=not args.no_figures, step=ticking.step,
                               interactive=not args.no_interactive)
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
