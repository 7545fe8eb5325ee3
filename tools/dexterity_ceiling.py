#!/usr/bin/env python3
"""
Establish the ceiling of the full-Jacobian manipulability (paper eq 6 on eq 8's J).

Run: scripts/with-env python tools/dexterity_ceiling.py [--starts 100]

Prints the analytic bound and the best inverse condition number a multi-start Nelder-Mead
finds (a) over a superset of the handle's Jacobians (any J_v, any unit angular columns) and
(b) over the handle itself (joint angles, link lengths in any unit, any mounting rotation).
The figures are quoted in docs/workspace.md.
"""

import argparse
import time

import numpy as np

from sinaflex_master_analysis.workspace.ceiling import (ANALYTIC_BOUND, handle_jacobian, maximise,
                                                        superset_jacobian)
from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel


def main():
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--starts', type=int, default=100, help='random starts per family')
    ap.add_argument('--seed', type=int, default=0)
    args = ap.parse_args()
    print(f'analytic bound: I2 <= sqrt(sqrt(2) - 1) = {ANALYTIC_BOUND:.4f}')
    template = HandleModel.from_geometry(load_geometry(), 'right')
    families = {
        'superset (any J_v, unit angular columns)': (superset_jacobian, 19),
        'the handle (angles, lengths in any unit, any mounting)':
            (lambda x: handle_jacobian(x, template), 9),
    }
    for name, (family, n) in families.items():
        t0 = time.perf_counter()
        best, x, reached = maximise(family, n, args.starts, np.random.default_rng(args.seed))
        s = np.linalg.svd(family(x), compute_uv=False)
        reached = np.sort(reached)[::-1]
        print(f'{name}: best {best:.5f} over {args.starts} starts '
              f'({time.perf_counter() - t0:.0f} s); top 5 {np.round(reached[:5], 4).tolist()}; '
              f'singular values at the best {np.round(s, 4).tolist()}')


if __name__ == '__main__':
    main()
