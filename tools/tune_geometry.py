#!/usr/bin/env python3
r"""
Fit the geometry's unknowns to the paper's workspace: a documented use of ``optimize``.

Run: scripts/with-env python tools/tune_geometry.py [--budget 600] [--seed 0] [--apply]
     [--scheduler tcp://HOST:PORT]

It is exactly

    sinaflex-workspace optimize --space tools/paper_fit_space.yaml --objectives paper_match \
        --budget 600 --seed 0 --out reports/tune_geometry

(TPE, one full default-grid sweep per candidate, on a local Dask cluster or the given one;
``--resume`` continues a stopped fit), then prints the best candidate beside the installed
geometry and, with --apply, writes its values into config/geometry.yaml keeping the file's
comments. paper_match is minus the weighted distance of the translational GCI, the fraction
above 0.44, the largest index and the envelope from the paper's (workspace/optimize.py).
The installed geometry came from an earlier staged Nelder-Mead fit of the same targets
(docs/workspace.md); the parameters not in the space file (theta2, theta3 and the
interference rule) keep its values.
"""

import argparse
import io
import json
import os
import re
import sys

from sinaflex_master_analysis.cli import main as workspace_main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GEOMETRY_SRC = os.path.join(ROOT, 'src', 'sinaflex_master_kinematics', 'config', 'geometry.yaml')
SPACE = os.path.join(ROOT, 'tools', 'paper_fit_space.yaml')


def apply_to_yaml(parameters, path):
    """Rewrite the fitted numbers in the YAML text, keeping its comments and layout."""
    text = open(path, encoding='utf-8').read()
    for key, value in parameters.items():
        parts = key.split('.')
        if len(parts) == 2:           # links.NAME: value
            pattern = rf'(^\s*{parts[1]}:\s*)([^#\n]+?)(\s*(#.*)?)$'
            text, n = re.subn(pattern, lambda m: m.group(1) + f'{value:.4f}' + m.group(3),
                              text, count=1, flags=re.M)
        else:                         # joint_limits_rad.JOINT.INDEX: one end of [lo, hi]
            pattern = rf'(^\s*{parts[1]}:\s*\[)([^,\]]+),\s*([^\]]+)(\].*)$'

            def sub(m, i=int(parts[2]), v=value):
                ends = [m.group(2).strip(), m.group(3).strip()]
                ends[i] = f'{v:.4f}'
                return m.group(1) + ', '.join(ends) + m.group(4)
            text, n = re.subn(pattern, sub, text, count=1, flags=re.M)
        if n != 1:
            raise SystemExit(f'{key}: not found in {path}')
    with open(path, 'w', encoding='utf-8') as f:
        f.write(text)


def main():
    ap = argparse.ArgumentParser(description='Fit the default geometry to the paper.')
    ap.add_argument('--budget', type=int, default=600)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--out', default=os.path.join(ROOT, 'reports', 'tune_geometry'))
    ap.add_argument('--scheduler', help='a running Dask scheduler (default: local cluster)')
    ap.add_argument('--resume', action='store_true')
    ap.add_argument('--apply', action='store_true',
                    help=f'write the result into {os.path.relpath(GEOMETRY_SRC, ROOT)}')
    args = ap.parse_args()
    argv = ['optimize', '--space', SPACE, '--objectives', 'paper_match', '--budget',
            str(args.budget), '--seed', str(args.seed), '--out', args.out]
    argv += ['--scheduler', args.scheduler] if args.scheduler else []
    argv += ['--resume'] if args.resume else []
    text = io.StringIO()
    code = workspace_main(argv, out=text)
    sys.stdout.write(text.getvalue())
    if code:
        return code
    with open(os.path.join(args.out, 'optimization.json'), encoding='utf-8') as f:
        record = json.load(f)
    if 'paper_match' not in record['best']:
        print('no feasible candidate')
        return 1
    best = next(e for e in record['evaluations']
                if e['number'] == record['best']['paper_match'])
    d = record['default']
    for label, e in (('installed', d), ('best fit', best)):
        print(f"{label}: paper_match {e['objectives']['paper_match']:.5f}, GCI "
              f"{e['objectives']['translational_gci']:.4f}, above 0.44 "
              f"{100 * e['objectives']['fraction_above_0_44']:.1f} %, envelope "
              + ' x '.join(f'{v:.1f}' for v in e['extent_mm']) + ' mm')
    if args.apply:
        apply_to_yaml(best['parameters'], GEOMETRY_SRC)
        print(f'written to {GEOMETRY_SRC}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
