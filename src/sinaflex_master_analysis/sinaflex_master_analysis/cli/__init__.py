"""
``sinaflex-workspace``: workspace sweeps, design studies and bag replays.

One file per verb in this folder; each has ``register(sub)`` (its parser) and ``run(args, out)``.

Examples::

    sinaflex-workspace sweep --out reports/workspace          # the paper's study
    sinaflex-workspace sweep --grid 5 5 5 8 8 --index manipulability --out /tmp/small
    sinaflex-workspace study --vary links.upper_arm_length_m=0.2:0.35:6 --out /tmp/study
    sinaflex-workspace optimize --space tools/design_space.yaml --budget 1000 --out /tmp/opt
"""

import argparse
import sys

from sinaflex_master_analysis.cli import optimize, replay, study, sweep, synthetic_bag
from sinaflex_master_analysis.cli.common import (EXIT_DAMAGED, EXIT_INPUT, EXIT_INTERRUPTED,
                                                 InputError)

__all__ = ['EXIT_DAMAGED', 'EXIT_INPUT', 'EXIT_INTERRUPTED', 'build_parser', 'main']
VERBS = (sweep, study, optimize, replay, synthetic_bag)


def build_parser():
    """Build the argument parser."""
    p = argparse.ArgumentParser(prog='sinaflex-workspace',
                                description='Workspace and dexterity analysis of the Sinaflex '
                                            'master handles.')
    sub = p.add_subparsers(dest='command', required=True)
    for verb in VERBS:
        verb.register(sub)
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
