"""The ``synthetic-bag`` verb: a synthetic recorded session, to try replay without a console."""

import math
import os

from sinaflex_master_analysis.cli.common import InputError, progress, sigterm_as_interrupt
from sinaflex_master_kinematics.core.geometry import GeometryError, load_geometry

MAX_RATE_HZ = 10_000.0
MAX_SAMPLES = 50_000_000       # per stream (4 streams: 200 M messages, ~20 GB)


def register(sub):
    """Add the verb's parser to ``sub``."""
    sb = sub.add_parser('synthetic-bag', help='write a synthetic recorded session (to try '
                                              'replay without a console)',
                        description='The console simulator\'s trajectory as both handles\' '
                                    'motor and encoder JointStates, written as `ros2 bag '
                                    'record -s mcap` writes them (a rosbag2 folder, or one '
                                    '.mcap file when BAG ends in .mcap), with the /rosout, '
                                    '/parameter_events and /chatter topics a recorder also '
                                    'picks up (replay ignores them).')
    sb.add_argument('bag', help='the bag folder to create (or FILE.mcap)')
    sb.add_argument('--seconds', type=float, default=20.0, help='length (default 20 s)')
    sb.add_argument('--rate-hz', type=float, default=200.0,
                    help='samples per second per stream (default 200, at most 10 kHz)')
    sb.add_argument('--nan-every', type=int, default=0, metavar='K',
                    help='every K-th encoder sample carries a NaN (default 0: none)')
    sb.add_argument('--geometry', metavar='FILE', help='geometry YAML (default: installed)')
    sb.set_defaults(func=run)


def run(args, out):
    """Run the ``synthetic-bag`` subcommand."""
    from sinaflex_master_analysis.replay.synthetic_session import write_session
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise InputError(f'--seconds {args.seconds:g}: must be a finite number > 0')
    if not (math.isfinite(args.rate_hz) and 0 < args.rate_hz <= MAX_RATE_HZ):
        raise InputError(f'--rate-hz {args.rate_hz:g}: must be > 0 and at most '
                         f'{MAX_RATE_HZ:g} (a driver cycle)')
    samples = args.seconds * args.rate_hz
    if samples > MAX_SAMPLES:
        raise InputError(f'--seconds x --rate-hz = {samples:,.0f} samples per stream: over '
                         f'the {MAX_SAMPLES:,} this command writes')
    if args.nan_every < 0:
        raise InputError(f'--nan-every {args.nan_every}: must be >= 0')
    if os.path.lexists(args.bag):
        kind = 'a directory' if os.path.isdir(args.bag) else 'a file'
        raise InputError(f'{args.bag}: already exists ({kind}); the bag is written to a new '
                         f'path')
    parent = os.path.dirname(os.path.abspath(args.bag))
    if not os.path.isdir(parent):
        raise InputError(f'{parent}: no such directory')
    if not os.access(parent, os.W_OK):
        raise InputError(f'{parent}: not writable')
    try:
        geometry = load_geometry(args.geometry)
    except GeometryError as exc:
        raise InputError(f'geometry: {exc}') from None
    n = int(samples)
    with progress(4 * n + 3 * -(-n // 50), 'synthetic-bag', unit='msg') as bar, \
            sigterm_as_interrupt():
        try:
            write_session(args.bag, geometry, seconds=args.seconds, rate_hz=args.rate_hz,
                          nan_every=args.nan_every, extra_topics=True, progress=bar.update,
                          keep_written=False)
        except OSError as exc:
            raise InputError(f'{args.bag}: {exc.strerror or exc}') from None
    layout = 'one .mcap file' if args.bag.endswith('.mcap') else \
        'a rosbag2 folder (metadata.yaml + MCAP)'
    out.write(f'{args.bag}: {4 * n:,} JointStates ({args.seconds:g} s at {args.rate_hz:g} Hz '
              f'per stream, both handles) as {layout}\n')
    return 0
