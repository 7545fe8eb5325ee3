"""The ``synthetic-bag`` verb: a synthetic recorded session, to try replay without a console."""

import os

from sinaflex_master_analysis.cli.common import InputError
from sinaflex_master_kinematics.core.geometry import GeometryError, load_geometry


def register(sub):
    """Add the verb's parser to ``sub``."""
    sb = sub.add_parser('synthetic-bag', help='write a synthetic recorded session (to try '
                                              'replay without a console)',
                        description='The console simulator\'s trajectory as both handles\' '
                                    'motor and encoder JointStates, in the MCAP layout '
                                    'rosbag2 writes (plus a /chatter topic that replay must '
                                    'ignore).')
    sb.add_argument('bag', help='the .mcap file to write')
    sb.add_argument('--seconds', type=float, default=20.0, help='length (default 20 s)')
    sb.add_argument('--rate-hz', type=float, default=200.0,
                    help='samples per second per stream (default 200)')
    sb.add_argument('--nan-every', type=int, default=0, metavar='K',
                    help='every K-th encoder sample carries a NaN (default 0: none)')
    sb.add_argument('--geometry', metavar='FILE', help='geometry YAML (default: installed)')
    sb.set_defaults(func=run)


def run(args, out):
    """The ``synthetic-bag`` subcommand."""
    from sinaflex_master_analysis.replay.synthetic_session import write_session
    try:
        geometry = load_geometry(args.geometry)
    except GeometryError as exc:
        raise InputError(f'geometry: {exc}') from None
    if not (args.seconds > 0 and args.rate_hz > 0):
        raise InputError('--seconds and --rate-hz must be positive')
    parent = os.path.dirname(os.path.abspath(args.bag))
    if not os.path.isdir(parent):
        raise InputError(f'{parent}: no such directory')
    written = write_session(args.bag, geometry, seconds=args.seconds, rate_hz=args.rate_hz,
                            nan_every=args.nan_every, extra_topics=True)
    out.write(f'{args.bag}: {len(written):,} JointStates ({args.seconds:g} s at '
              f'{args.rate_hz:g} Hz per stream, both handles) in rosbag2 MCAP layout\n')
    return 0
