#!/usr/bin/env python3
"""
Benchmark of the workspace sweep (run by hand: scripts/with-env python bench/sweep_bench.py).

Each case runs in a fresh process so that its peak memory (max RSS) is its own:
- compute alone: the default 508,200-point sweep (EE and RCM positions, and the readings of
  the paper's RCM Jacobian: full-J manipulability, translational, rotational, Yoshikawa),
- the whole command: `sinaflex-workspace sweep` with figures, report.html and all outputs,
- a 10x finer grid (about 5 M points), compute alone, to show memory stays bounded.
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

CASE = r'''
import json, sys, time
from sinaflex_master_analysis.workspace.sweep import make_grid, run_sweep
from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel
g = load_geometry()
counts = json.loads(sys.argv[1])
m = HandleModel.from_geometry(g, 'right')
grid = make_grid(g, counts, force=True)
best = 1e9
for _ in range(int(sys.argv[2])):
    t0 = time.perf_counter()
    r = run_sweep(m, grid)
    best = min(best, time.perf_counter() - t0)
print(json.dumps({'points': int(r.q.shape[0]), 'seconds': best}))
'''


def child(cmd):
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # MiB (Linux: KiB)
    return out.stdout, wall, rss


def main():
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--repeat', type=int, default=3)
    ap.add_argument('--skip-fine', action='store_true', help='skip the ~5 M-point grid')
    args = ap.parse_args()
    out, _, rss = child([sys.executable, '-c', CASE, '[11, 11, 11, 20, 21]', str(args.repeat)])
    r = json.loads(out)
    print(f"compute alone: {r['points']:,} points in {r['seconds']:.3f} s "
          f"({r['points'] / r['seconds']:,.0f} points/s), peak RSS {rss:.0f} MiB "
          f"(best of {args.repeat})")
    with tempfile.TemporaryDirectory() as tmp:
        _, wall, rss2 = child(['sinaflex-workspace', 'sweep', '--out', tmp])
        s = json.load(open(os.path.join(tmp, 'summary.json')))
        print(f"whole command with figures and report: {wall:.2f} s wall (compute "
              f"{s['elapsed_s']['compute']:.2f} s, in-process total {s['elapsed_s']['total']:.2f}"
              f" s), peak RSS {max(rss, rss2):.0f} MiB")
    if not args.skip_fine:
        out, _, rss3 = child([sys.executable, '-c', CASE, '[17, 17, 17, 32, 33]', '1'])
        r = json.loads(out)
        print(f"fine grid: {r['points']:,} points in {r['seconds']:.2f} s "
              f"({r['points'] / r['seconds']:,.0f} points/s), peak RSS {rss3:.0f} MiB")


if __name__ == '__main__':
    main()
