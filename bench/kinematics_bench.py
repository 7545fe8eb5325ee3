#!/usr/bin/env python3
"""Benchmark of the kinematics core.

Run by hand: scripts/with-env python bench/kinematics_bench.py

Prints
- scalar latency of one evaluation (FK + RCM Jacobian + all indices, then with the EE
  Jacobian as well) [us], median/p99,
- batched throughput over 508,200 random configurations [configurations/s, wall time] with
  and without keeping the (N, 6, 6) Jacobians, and the peak memory of each batch (tracemalloc),
- the time of each stage of the batch, and the arrowhead solver against LAPACK.
"""

import argparse
import os
import platform
import time
import timeit
import tracemalloc

import numpy as np

from sinaflex_master_kinematics.core import dexterity
from sinaflex_master_kinematics.core.dexterity import gram_singular_values
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.core.jacobian import rcm_jacobian_entries
from sinaflex_master_kinematics.core.kinematics import (HandleModel, assemble, forward_kinematics,
                                                        joint_trig)
from sinaflex_master_kinematics.core.straight_line import batch_program


def machine():
    cpu = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo') as f:
            cpu = next(ln.split(':', 1)[1].strip() for ln in f if ln.startswith('model name'))
    except (OSError, StopIteration):
        pass
    return (f'{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, '
            f'numpy {np.__version__}')


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--n', type=int, default=508_200, help='batch size (default 508,200)')
    ap.add_argument('--calls', type=int, default=20_000, help='scalar calls (default 20,000)')
    ap.add_argument('--repeat', type=int, default=3, help='batch repetitions (best is kept)')
    args = ap.parse_args()
    model = HandleModel.from_geometry(load_geometry(), 'right')
    rng = np.random.default_rng(1)
    lo, hi = model.geometry.limits_array()
    q_all = rng.uniform(lo, hi, size=(max(args.n, args.calls), 6))
    q = q_all[:args.n]
    print(f'machine: {machine()}')

    # Scalar path: one configuration at a time, as in the node's 1 kHz callback; with and
    # without the EE-point Jacobian (the node computes it only when H/kinematics has a
    # subscriber).
    qs = q_all[:args.calls]
    clock = time.perf_counter_ns
    for ee, what in ((False, 'FK + RCM Jacobian + indices'),
                     (True, 'FK + RCM and EE Jacobians + indices')):
        for i in range(200):
            evaluate(model, qs[i], ee_jacobian=ee)
        t = np.empty(args.calls)
        for i in range(args.calls):
            t0 = clock()
            evaluate(model, qs[i], ee_jacobian=ee)
            t[i] = clock() - t0
        t /= 1e3
        print(f'scalar {what}: median {np.median(t):.1f} us, p99 {np.percentile(t, 99):.1f} us, '
              f'max {t.max():.0f} us ({args.calls} calls)')
    fk_only = min(timeit.repeat(lambda: forward_kinematics(model, qs[0]), number=2000,
                                repeat=3)) / 2000 * 1e6
    print(f'scalar FK alone (interpreted, forward_kinematics): {fk_only:.1f} us')

    for keep in (False, True):
        best = min(_timed(lambda: evaluate(model, q, keep_jacobians=keep))
                   for _ in range(args.repeat))
        tracemalloc.start()
        evaluate(model, q, keep_jacobians=keep)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        what = 'with' if keep else 'without'
        print(f'batched {args.n:,} configurations {what} the (N,6,6) Jacobians: '
              f'{best:.3f} s, {args.n / best:,.0f} configurations/s, '
              f'peak {peak / 2**20:.0f} MiB')

    # Stage split of the batch (chunks of 16384, as evaluate does): the generated program
    # (FK, Jacobian entries, closed forms, the Gram arrowheads), then the 6x6 extreme
    # eigenvalues by the arrowhead solver, against LAPACK on the same Jacobians.
    chunk = 16384
    t_trig = t_program = t_lapack = t_arrow = 0.0
    uncertified = 0
    program = batch_program(model, keep_jacobians=False)
    for i in range(0, args.n, chunk):
        qc = q[i:i + chunk]
        t0 = time.perf_counter()
        c, s = joint_trig(qc)
        t1 = time.perf_counter()
        out = program(c, s)
        t2 = time.perf_counter()
        arrow = program.group(out, 'arrowhead')
        h1, h3, d0, d1, d2, d3, b11, b12, b13, b30, b31, b32, b33 = arrow
        upper = program.group(out, 'translational')[0] + program.group(out, 'rotational')[0]
        ok = dexterity.arrowhead_extreme_eigenvalues(h1, h3, (d0, d1, d2, d3),
                                                     (None, b11, b12, b13),
                                                     (b30, b31, b32, b33), upper=upper)[2]
        t3 = time.perf_counter()
        J = assemble(rcm_jacobian_entries(model, c, s), (6, 6))
        t4 = time.perf_counter()
        gram_singular_values(J)
        t_lapack += time.perf_counter() - t4
        t_trig += t1 - t0
        t_program += t2 - t1
        t_arrow += t3 - t2
        uncertified += int(np.count_nonzero(~ok))
    print(f'stages: joint cos/sin {t_trig:.3f} s, generated program ({program.n_operations} '
          f'operations: poses, Jacobian entries, 3x3 blocks, arrowheads) {t_program:.3f} s, '
          f'6x6 extremes by the arrowhead solver {t_arrow:.3f} s ({uncertified:,} rows '
          f'= {100 * uncertified / args.n:.1f} % left to LAPACK), the same by LAPACK eigvalsh '
          f'of J J^T {t_lapack:.3f} s')


def _timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == '__main__':
    main()
