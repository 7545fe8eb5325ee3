"""
What every verb of ``sinaflex-workspace`` shares.

Exit codes, input errors, progress bars, the geometry, grid and output-folder arguments.
"""

import argparse
import contextlib
import math
import signal
import sys

from sinaflex_master_kinematics.core.geometry import GeometryError, load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel

EXIT_INPUT = 3
EXIT_DAMAGED = 4          # replay: the bag is truncated or corrupted; the report covers what
#                           was read before the damage
EXIT_INTERRUPTED = 130


class InputError(Exception):
    """Bad user input: reported on stderr with exit code 3."""


def progress(total, desc, enabled=True, unit='pt'):
    """Return a tqdm bar on stderr (shown on a terminal; ``enabled=False`` never shows it)."""
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, unit_scale=True,
                disable=None if enabled else True, file=sys.stderr, leave=False)


@contextlib.contextmanager
def sigterm_as_interrupt():
    """
    Within the block, SIGTERM raises KeyboardInterrupt (as Ctrl-C does).

    So that a terminated command cleans up as an interrupted one does (temporary files
    removed, workers stopped); the previous handler is restored after. Main thread only.
    """
    def interrupt(signum, frame):
        raise KeyboardInterrupt
    try:
        previous = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:          # not the main thread: leave the handler alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def geometry_and_model(args):
    try:
        geometry = load_geometry(args.geometry)
        return geometry, HandleModel.from_geometry(geometry, args.handle)
    except GeometryError as exc:
        raise InputError(f'geometry: {exc}') from None
    except ValueError as exc:
        raise InputError(str(exc)) from None


def output_folder(path):
    from sinaflex_master_analysis.reports.html import OutputError, prepare_out_dir
    try:
        return prepare_out_dir(path)
    except OutputError as exc:
        raise InputError(str(exc)) from None


def grid_of(geometry, args):
    from sinaflex_master_analysis.workspace.sweep import GridError, make_grid
    try:
        return make_grid(geometry, args.grid, args.include_roll, force=args.force)
    except GridError as exc:
        raise InputError(str(exc)) from None


def positive_length(text):
    v = float(text)
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError('must be a positive finite length [m]')
    return v


def add_sweep_options(p):
    from sinaflex_master_analysis.workspace.sweep import DEFAULT_COUNTS, INDEX_CHOICES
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
    p.add_argument('--characteristic-length', type=positive_length, default=1.0, metavar='M',
                   help='divide the linear rows by M [m] for the full-J index (default 1 = m)')
    p.add_argument('--force', action='store_true', help='allow grids over 20 M points')
