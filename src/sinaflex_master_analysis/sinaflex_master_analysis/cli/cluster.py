"""Shared by the many-task verbs (study, optimize, fleet replay): cluster and grid options."""

import argparse
import math
import os

from sinaflex_master_analysis.cli.common import InputError


def positive_workers(text):
    """Argparse type: a worker count from 1 to 512."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= 512:
        raise argparse.ArgumentTypeError('must be an integer from 1 to 512')
    return n


def add_cluster_options(p):
    """--scheduler and --workers: where the many tasks of a job run."""
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='a running Dask scheduler (tcp://HOST:PORT; default '
                        '$DASK_SCHEDULER_ADDRESS, else a local cluster)')
    p.add_argument('--workers', type=positive_workers, metavar='N',
                   help='worker processes of the local cluster (default: one per core)')


def open_cluster(args):
    """Open the Client context of ``args`` (InputError when the scheduler cannot be reached)."""
    from sinaflex_master_analysis.jobs.cluster import open_client
    if args.scheduler is not None and not args.scheduler.strip():
        raise InputError('--scheduler: empty address')
    return open_client(args.scheduler, args.workers)


def check_grid(geometry, args):
    """Validate --grid before any work: the size in exact integers, then the grid itself."""
    from sinaflex_master_analysis.workspace.sweep import (GridError, MAX_POINTS_WITHOUT_FORCE,
                                                          make_grid)
    counts = [int(c) for c in args.grid]
    if any(c < 1 for c in counts):
        bad = min(counts)
        raise InputError(f'grid counts must be positive integers, got {bad}')
    total = math.prod(counts) * max(1, int(args.include_roll))
    if total > MAX_POINTS_WITHOUT_FORCE and not args.force:
        raise InputError(f'grid of {total:,} points exceeds {MAX_POINTS_WITHOUT_FORCE:,}; '
                         f'pass --force to run it anyway')
    limit = max_points_in_memory()
    if total > limit:
        raise InputError(f'grid of {total:,} points needs more memory than this machine has '
                         f'(at most ~{limit:,} points fit)')
    try:
        return make_grid(geometry, counts, args.include_roll, force=args.force)
    except GridError as exc:
        raise InputError(str(exc)) from None


# What a sweep keeps per grid point (joints, two positions, readings, temporaries), measured
# on the 4.78 M-point grid (687 MiB) with a margin.
BYTES_PER_POINT = 200


def max_points_in_memory():
    """Return the most grid points a sweep can hold in half of this machine's memory."""
    try:
        total = os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES')
    except (ValueError, OSError, AttributeError):
        total = 8 << 30
    return int(total // 2 // BYTES_PER_POINT)
