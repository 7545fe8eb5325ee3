#!/usr/bin/env python3
"""
Benchmark of the kinematics core, with Pinocchio as the anchor.

Run by hand, one benchmark at a time on the machine:
  flock /tmp/bench.lock scripts/with-env python bench/kinematics_bench.py [--json]

Prints
- the first call's cost in a fresh process (compilation, or loading numba's cache),
- scalar latency of one evaluation from Python, result object included (FK + RCM Jacobian +
  every index; then with the EE Jacobian as well) [us], median / p99,
- Pinocchio on the same handle (its URDF from core/urdf.py): forward kinematics, the RCM
  frame's Jacobian and an SVD of it, one configuration from Python [us],
- 508,200 random configurations through evaluate (without and with the (N, 6, 6) Jacobians,
  the numba threads in use) and through Pinocchio in a Python loop (a 20,000 sample, scaled),
- the default workspace sweep's compute (run_sweep, 508,200 grid points).
``--json`` prints one line instead: {"scalar_median_us", "scalar_p99_us", "batch_508200_s",
"sweep_compute_s"} (best of the repeats for the batch and the sweep).
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time

import numba
import numpy as np

from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel

FIRST_CALL = r'''
import time
t0 = time.perf_counter()
import numpy as np
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel
model = HandleModel.from_geometry(load_geometry(), 'right')
t1 = time.perf_counter()
evaluate(model, np.full(6, 0.3), ee_jacobian=True)
print(t1 - t0, time.perf_counter() - t1)
'''


def machine():
    cpu = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo') as f:
            cpu = next(ln.split(':', 1)[1].strip() for ln in f if ln.startswith('model name'))
    except (OSError, StopIteration):
        pass
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    return (f'{cpu}, {os.cpu_count()} cores (load {load:.1f}), Python '
            f'{platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}')


def first_call():
    """(import + model, first evaluate) [s] in a fresh process."""
    out = subprocess.run([sys.executable, '-c', FIRST_CALL], capture_output=True, text=True,
                         check=True).stdout.split()
    return float(out[0]), float(out[1])


def scalar_latency(model, qs, ee):
    clock = time.perf_counter_ns
    for q in qs[:500]:
        evaluate(model, q, ee_jacobian=ee)
    t = np.empty(len(qs))
    for i, q in enumerate(qs):
        t0 = clock()
        evaluate(model, q, ee_jacobian=ee)
        t[i] = clock() - t0
    return t / 1e3


def pinocchio_case(geometry):
    """(per-call latencies [us], seconds per configuration in a loop), or None without pin."""
    try:
        import pinocchio as pin
    except ImportError:
        return None
    from sinaflex_master_kinematics.core.urdf import console_urdf
    pmodel = pin.buildModelFromXML(console_urdf(geometry, ('right',)), mimic=True)
    pdata = pmodel.createData()
    frame = pmodel.getFrameId('right_rcm')
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    qs = [pin.randomConfiguration(pmodel) for _ in range(20_000)]

    def one(q):
        pin.forwardKinematics(pmodel, pdata, q)
        pin.updateFramePlacement(pmodel, pdata, frame)
        J = pin.computeFrameJacobian(pmodel, pdata, q, frame, lwa)
        return np.linalg.svd(J, compute_uv=False)
    for q in qs[:500]:
        one(q)
    clock = time.perf_counter_ns
    t = np.empty(len(qs))
    for i, q in enumerate(qs):
        t0 = clock()
        one(q)
        t[i] = clock() - t0
    t0 = time.perf_counter()
    for q in qs:
        one(q)
    return t / 1e3, (time.perf_counter() - t0) / len(qs)


def best_of(repeat, fn):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), max(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--n', type=int, default=508_200, help='batch size (default 508,200)')
    ap.add_argument('--calls', type=int, default=20_000, help='scalar calls (default 20,000)')
    ap.add_argument('--repeat', type=int, default=5, help='batch and sweep repetitions')
    ap.add_argument('--json', action='store_true', help='print one JSON line of the targets')
    args = ap.parse_args()
    geometry = load_geometry()
    model = HandleModel.from_geometry(geometry, 'right')
    rng = np.random.default_rng(1)
    lo, hi = geometry.limits_array()
    q = rng.uniform(lo, hi, size=(max(args.n, args.calls), 6))
    qs = list(q[:args.calls])
    say = (lambda *a: None) if args.json else print
    say(f'machine: {machine()}; numba threads {numba.get_num_threads()}')
    imports, first = first_call()
    say(f'fresh process: imports + model {imports:.2f} s, first evaluate {first:.2f} s '
        f'(compiles, or loads numba\'s cache)')

    t = scalar_latency(model, qs, False)
    scalar = (float(np.median(t)), float(np.percentile(t, 99)))
    say(f'scalar FK + RCM Jacobian + indices, result object included: median {scalar[0]:.2f} '
        f'us, p99 {scalar[1]:.2f} us ({args.calls} calls; target <= 5 / 15 us)')
    t = scalar_latency(model, qs, True)
    say(f'scalar with the EE Jacobian too: median {np.median(t):.2f} us, p99 '
        f'{np.percentile(t, 99):.2f} us')
    pin_case = None if args.json else pinocchio_case(geometry)
    if pin_case is not None:
        t, per = pin_case
        say(f'Pinocchio FK + frame Jacobian (LOCAL_WORLD_ALIGNED) + SVD, one configuration: '
            f'median {np.median(t):.2f} us, p99 {np.percentile(t, 99):.2f} us; '
            f'{args.n:,} in a Python loop: {per * args.n:.2f} s (from 20,000)')

    batch = q[:args.n]
    evaluate(model, batch[:1000], keep_jacobians=False)
    evaluate(model, batch[:1000])
    runs = {}
    for keep in (False, True):
        runs[keep] = best_of(args.repeat, lambda: evaluate(model, batch, keep_jacobians=keep))
        what = 'with' if keep else 'without'
        say(f'batch {args.n:,} configurations {what} the (N, 6, 6) Jacobians: best '
            f'{runs[keep][0]:.3f} s, worst {runs[keep][1]:.3f} s ({args.repeat} runs; target '
            f'<= 0.25 s)')

    from sinaflex_master_analysis.workspace.sweep import make_grid, run_sweep
    grid = make_grid(geometry)
    points = run_sweep(model, grid).q.shape[0]
    sweep = best_of(args.repeat, lambda: run_sweep(model, grid))
    say(f'default sweep compute (run_sweep, {points:,} points): best '
        f'{sweep[0]:.3f} s, worst {sweep[1]:.3f} s (target <= 0.1 s)')
    if args.json:
        print(json.dumps({'scalar_median_us': round(scalar[0], 3),
                          'scalar_p99_us': round(scalar[1], 3),
                          'batch_508200_s': round(runs[False][0], 4),
                          'sweep_compute_s': round(sweep[0], 4)}))


if __name__ == '__main__':
    main()
