#!/usr/bin/env python3
"""Tune the geometry's unknowns so that the default sweep reproduces the paper's workspace.

Run: scripts/with-env python tools/tune_geometry.py [--apply]

The paper gives no lengths or limits. Its results fix: 508,200 points, an EE envelope of
574 x 484 x 560 mm, and a manipulability between ~0.1 and ~0.9 with GCI 0.44 and more than
50 % of the points above 0.44. The full 6x6 Jacobian cannot produce these numbers (its inverse
condition number is capped near 0.42, see docs/workspace.md), the translational index can; so
the tuning matches the translational reading. Two stages, both deterministic (seeded):

1. Arm shape. The translational index depends only on (theta2, theta3) and the ratio
   L1 / (L2 + d_rcm) (it is unit-free and independent of theta1, yaw, pitch). Search the ratio
   and the theta2 / theta3 ranges over the 11 x 11 (theta2, theta3) grid, with the interference
   rule removing the 11 most folded pairs (theta2 - theta3 largest), so that 110 pairs remain:
   11 x 110 x 20 x 21 = 508,200 points exactly. Cost: (GCI - 0.44)^2, a shortfall of the
   fraction above 0.44 below 53 %, and the distance of min / max from 0.1 / 0.9.
2. Size. With the shape fixed, search the scale (L2 + d_rcm), r_EE (kept hand-sized, 0.05 to
   0.12 m) and the theta1, yaw and pitch ranges so that the EE envelope of the full default
   grid is 574 x 484 x 560 mm.

3. Together. Both costs at once, from the two stages' result (the arm shape also sets the
   envelope's proportions), Nelder-Mead.

Stages 1 and 2 are a seeded random search followed by Nelder-Mead (scipy). The result is printed
(and written into config/geometry.yaml with --apply, keeping its comments).
"""

import argparse
import os
import re

import numpy as np
from scipy.optimize import minimize

from sinaflex_master_analysis.workspace.sweep import (DEFAULT_COUNTS, envelope, grid_positions,
                                                      index_statistics, make_grid)
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.geometry import load_geometry, validate_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GEOMETRY_SRC = os.path.join(ROOT, 'src', 'sinaflex_master_kinematics', 'config', 'geometry.yaml')
PAPER_EXTENT_MM = np.array([574.0, 484.0, 560.0])
RCM_OFFSET_M = 0.05           # ee1 -> RCM; only L2 + d matters to the kinematics
PAIRS_REMOVED = 11            # 121 - 11 = 110 (theta2, theta3) pairs


def with_values(base, **kv):
    """A validated geometry with the tuned values set."""
    d = base.to_dict()
    lr = kv['lr']
    d['links'].update(upper_arm_length_m=kv['ratio'] * lr, forearm_length_m=lr - RCM_OFFSET_M,
                      rcm_offset_m=RCM_OFFSET_M, r_ee_m=kv['r_ee'])
    lim = d['joint_limits_rad']
    lim['theta1'] = [-kv['t1'], kv['t1']]
    lim['theta2'] = [kv['lo2'], kv['hi2']]
    lim['theta3'] = [kv['lo3'], kv['hi3']]
    lim['yaw'] = [-kv['yaw'], kv['yaw']]
    lim['pitch'] = [kv['lop'], kv['hip']]
    d['interference']['theta2_minus_theta3_rad'] = list(kv['interference'])
    return validate_geometry(d)


def interference_for(lo2, hi2, lo3, hi3, n2, n3):
    """A theta2 - theta3 range that removes exactly the PAIRS_REMOVED most folded grid pairs."""
    d = np.sort((np.linspace(lo2, hi2, n2)[:, None] - np.linspace(lo3, hi3, n3)[None, :]).ravel())
    keep_max, drop_min = d[-PAIRS_REMOVED - 1], d[-PAIRS_REMOVED]
    if drop_min - keep_max < 1e-6:
        return None               # ties on the lattice: no clean cut
    return (float(d[0] - 0.05), float(0.5 * (keep_max + drop_min)))


def shape_stats(base, x):
    """Translational-index statistics over the (theta2, theta3) pairs of an arm shape."""
    ratio, lo2, hi2, lo3, hi3 = x
    if not (0.3 < ratio < 3 and lo2 < hi2 and lo3 < hi3 and hi2 - lo2 < 2.6
            and hi3 - lo3 < 2.6 and max(abs(lo2), abs(hi2), abs(lo3), abs(hi3)) < 1.5):
        return None
    inter = interference_for(lo2, hi2, lo3, hi3, DEFAULT_COUNTS[1], DEFAULT_COUNTS[2])
    if inter is None:
        return None
    g = with_values(base, ratio=ratio, lr=0.3, r_ee=0.1, t1=0.5, lo2=lo2, hi2=hi2,
                    lo3=lo3, hi3=hi3, yaw=1.0, lop=-1.0, hip=1.0, interference=inter)
    grid = make_grid(g, (1, DEFAULT_COUNTS[1], DEFAULT_COUNTS[2], 1, 1))
    t2, t3 = np.meshgrid(grid.theta2, grid.theta3, indexing='ij')
    q = np.zeros((t2.size, 6))
    q[:, 1], q[:, 2] = t2.ravel(), t3.ravel()
    st = evaluate(HandleModel.from_geometry(g, 'right'), q, keep_jacobians=False)
    keep = st.interference_free
    return index_statistics(st.indices.translational_inverse_condition[keep]), inter


def shape_cost(s):
    """Distance of index statistics from the paper's (GCI 0.44, > 50 % above, 0.1 to 0.9)."""
    return (100 * (s['gci'] - 0.44) ** 2 + 100 * max(0.0, 0.53 - s['fraction_above_0_44']) ** 2
            + 10 * (s['min'] - 0.1) ** 2 + 10 * (s['max'] - 0.9) ** 2)


def stage1(base, rng):
    def stats(x):
        return shape_stats(base, x)

    def cost(x):
        out = stats(x)
        return 1e3 if out is None else shape_cost(out[0])

    best = min(([cost(x), x] for x in
                ([rng.uniform(0.5, 2), rng.uniform(-1.2, 0), rng.uniform(0, 1.4),
                  rng.uniform(-1.2, 0.3), rng.uniform(0.3, 1.4)] for _ in range(400))),
               key=lambda cx: cx[0])
    res = minimize(cost, best[1], method='Nelder-Mead',
                   options=dict(maxiter=4000, xatol=1e-7, fatol=1e-12))
    s, inter = stats(res.x)
    return res.x, inter, s


def stage2(base, shape, inter, rng):
    ratio, lo2, hi2, lo3, hi3 = shape

    def geometry(x):
        lr, r_ee, t1, yaw, lop, hip = x
        if not (0.1 < lr < 0.6 and 0.05 <= r_ee <= 0.12 and 0.05 < t1 < 1.5
                and 0.05 < yaw < 1.5 and -1.5 < lop < hip < 1.5):
            return None
        return with_values(base, ratio=ratio, lr=lr, r_ee=r_ee, t1=t1, lo2=lo2, hi2=hi2,
                           lo3=lo3, hi3=hi3, yaw=yaw, lop=lop, hip=hip, interference=inter)

    def extent(g):
        p_ee, _ = grid_positions(HandleModel.from_geometry(g, 'right'), make_grid(g))
        return np.array(envelope(p_ee)['extent_mm'])

    def cost(x):
        g = geometry(x)
        if g is None:
            return 1e6
        # The envelope fixes 3 of the 6 values; a weak pull towards a hand-sized handle
        # (r_EE ~ 0.1 m) and arm-sized links (~0.3 m) picks a plausible member of the family.
        return float(np.sum(((extent(g) - PAPER_EXTENT_MM) / PAPER_EXTENT_MM) ** 2)
                     + 1e-4 * ((x[1] - 0.1) / 0.1) ** 2 + 1e-4 * ((x[0] - 0.3) / 0.3) ** 2)

    starts = [[rng.uniform(0.2, 0.4), rng.uniform(0.06, 0.12), rng.uniform(0.3, 0.9),
               rng.uniform(0.4, 1.2), rng.uniform(-1.0, -0.2), rng.uniform(0.2, 1.0)]
              for _ in range(60)]
    best = min(([cost(x), x] for x in starts), key=lambda cx: cx[0])
    res = minimize(cost, best[1], method='Nelder-Mead',
                   options=dict(maxiter=1500, xatol=1e-6, fatol=1e-12))
    g = geometry(res.x)
    return res.x, g, extent(g)


def stage3(base, shape, size):
    """Refine shape and size together: index targets and envelope in one cost."""
    def split(x):
        return x[:5], x[5:]

    def cost(x):
        sh, sz = split(x)
        out = shape_stats(base, sh)
        if out is None:
            return 1e6
        lr, r_ee, t1, yaw, lop, hip = sz
        if not (0.1 < lr < 0.6 and 0.05 <= r_ee <= 0.15 and 0.05 < t1 < 1.5
                and 0.2 < yaw < 1.5 and -1.5 < lop < hip < 1.5):
            return 1e6
        g = with_values(base, ratio=sh[0], lr=lr, r_ee=r_ee, t1=t1, lo2=sh[1], hi2=sh[2],
                        lo3=sh[3], hi3=sh[4], yaw=yaw, lop=lop, hip=hip, interference=out[1])
        p_ee, _ = grid_positions(HandleModel.from_geometry(g, 'right'), make_grid(g))
        ext = np.array(envelope(p_ee)['extent_mm'])
        return (shape_cost(out[0]) + 10 * float(np.sum(((ext - PAPER_EXTENT_MM)
                                                        / PAPER_EXTENT_MM) ** 2))
                + 1e-4 * ((r_ee - 0.1) / 0.1) ** 2 + 1e-4 * ((lr - 0.3) / 0.3) ** 2)

    x0 = np.concatenate([shape, size])
    x0[8] = max(x0[8], 0.5)   # start the yaw range away from its lower bound
    res = minimize(cost, x0, method='Nelder-Mead',
                   options=dict(maxfev=2500, xatol=1e-6, fatol=1e-10))
    sh, sz = split(res.x)
    s, inter = shape_stats(base, sh)
    lr, r_ee, t1, yaw, lop, hip = sz
    g = with_values(base, ratio=sh[0], lr=lr, r_ee=r_ee, t1=t1, lo2=sh[1], hi2=sh[2],
                    lo3=sh[3], hi3=sh[4], yaw=yaw, lop=lop, hip=hip, interference=inter)
    p_ee, _ = grid_positions(HandleModel.from_geometry(g, 'right'), make_grid(g))
    return res.x, g, s, np.array(envelope(p_ee)['extent_mm'])


def apply_to_yaml(g, path):
    """Rewrite the tuned numbers in the YAML text, keeping its comments and layout."""
    text = open(path, encoding='utf-8').read()

    def sub(key, value):
        nonlocal text
        pattern = rf'(^\s*{key}:\s*)([^#\n]+?)(\s*(#.*)?)$'
        text, n = re.subn(pattern, lambda m: m.group(1) + value + m.group(3), text, count=1,
                          flags=re.M)
        assert n == 1, key

    def num(v):
        return f'{v:.4f}'
    sub('upper_arm_length_m', num(g.upper_arm_length_m))
    sub('forearm_length_m', num(g.forearm_length_m))
    sub('rcm_offset_m', num(g.rcm_offset_m))
    sub('r_ee_m', num(g.r_ee_m))
    for j in ('theta1', 'theta2', 'theta3', 'yaw', 'pitch'):
        lo, hi = g.joint_limits_rad[j]
        sub(j, f'[{num(lo)}, {num(hi)}]')
    lo, hi = g.theta2_minus_theta3_rad
    sub('theta2_minus_theta3_rad', f'[{num(lo)}, {num(hi)}]')
    with open(path, 'w', encoding='utf-8') as f:
        f.write(text)


def main():
    ap = argparse.ArgumentParser(description='Tune the default geometry to the paper.')
    ap.add_argument('--apply', action='store_true',
                    help=f'write the result into {os.path.relpath(GEOMETRY_SRC, ROOT)}')
    ap.add_argument('--seed', type=int, default=4)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    base = load_geometry(GEOMETRY_SRC)
    shape, inter, s1 = stage1(base, rng)
    print('stage 1 (arm shape): ratio L1/(L2+d) = %.4f, theta2 [%.4f, %.4f], theta3 [%.4f, '
          '%.4f], interference %s' % (*shape, inter))
    print('  translational index over the (theta2, theta3) pairs: GCI %.4f, above 0.44 %.1f %%,'
          ' min %.3f, max %.3f' % (s1['gci'], 100 * s1['fraction_above_0_44'], s1['min'],
                                   s1['max']))
    x2, g, ext = stage2(base, shape, inter, rng)
    print('stage 2 (size): L2+d = %.4f m, r_ee = %.4f m, theta1 +-%.4f, yaw +-%.4f, '
          'pitch [%.4f, %.4f]' % tuple(x2))
    print('  envelope %.1f x %.1f x %.1f mm (paper 574 x 484 x 560)' % tuple(ext))
    x3, g, s3, ext = stage3(base, shape, x2)
    print('stage 3 (together): ratio %.4f, theta2 [%.4f, %.4f], theta3 [%.4f, %.4f], '
          'L2+d %.4f m, r_ee %.4f m, theta1 +-%.4f, yaw +-%.4f, pitch [%.4f, %.4f]'
          % tuple(x3))
    print('  translational GCI %.4f, above 0.44 %.1f %%, min %.3f, max %.3f; envelope '
          '%.1f x %.1f x %.1f mm' % (s3['gci'], 100 * s3['fraction_above_0_44'], s3['min'],
                                     s3['max'], *ext))
    if args.apply:
        # Round as the YAML will, then re-check that the rounding kept the cut clean.
        apply_to_yaml(g, GEOMETRY_SRC)
        g2 = load_geometry(GEOMETRY_SRC)
        p_ee, _ = grid_positions(HandleModel.from_geometry(g2, 'right'), make_grid(g2))
        print(f'written to {GEOMETRY_SRC}: {p_ee.shape[0]:,} points, envelope '
              + ' x '.join(f'{v:.1f}' for v in envelope(p_ee)['extent_mm']) + ' mm')


if __name__ == '__main__':
    main()
