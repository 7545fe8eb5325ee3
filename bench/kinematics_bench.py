#!/usr/bin/env python3
"""Benchmark of the kinematics core.

Run by hand: scripts/with-env python bench/kinematics_bench.py

Prints
- scalar latency of one evaluation (FK + RCM and EE Jacobians + all indices) [us], median/p99,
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

from sinaflex_master_kinematics import dexterity
from sinaflex_master_kinematics.dexterity import gram_singular_values
from sinaflex_master_kinematics.evaluation import evaluate
from sinaflex_master_kinematics.geometry import load_geometry
from sinaflex_master_kinematics.jacobian import chain_entries
from sinaflex_master_kinematics.kinematics import HandleModel, forward_kinematics, joint_trig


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

    # Scalar path: one configuration at a time, as in the node's 1 kHz callback.
    qs = q_all[:args.calls]
    for i in range(200):
        evaluate(model, qs[i])
    t = np.empty(args.calls)
    clock = time.perf_counter_ns
    for i in range(args.calls):
        t0 = clock()
        evaluate(model, qs[i])
        t[i] = clock() - t0
    t /= 1e3
    fk_only = min(timeit.repeat(lambda: forward_kinematics(model, qs[0]), number=2000,
                                repeat=3)) / 2000 * 1e6
    print(f'scalar FK + Jacobians + indices: median {np.median(t):.1f} us, '
          f'p99 {np.percentile(t, 99):.1f} us, max {t.max():.0f} us ({args.calls} calls); '
          f'FK alone {fk_only:.1f} us')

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

    # Stage split of the batch (chunks of 16384, as evaluate does): the 6x6 extreme
    # eigenvalues by the arrowhead solver against LAPACK on the same Jacobians.
    chunk = 16384
    t_fk = t_lapack = t_arrow = t_blocks = 0.0
    uncertified = 0
    xp = dexterity.ARRAY_MATH
    for i in range(0, args.n, chunk):
        qc = q[i:i + chunk]
        t0 = time.perf_counter()
        c, s = joint_trig(qc)
        _, _, _, jac = chain_entries(model, c, s)
        t1 = time.perf_counter()
        trans, rot = (dexterity._rcm_linear_eigenvalues(jac, xp),
                      dexterity._block_eigenvalues(jac, 3, xp, dexterity.RCM_ANGULAR_COLUMNS))
        t2 = time.perf_counter()
        ok = dexterity.arrowhead_extreme_eigenvalues(*dexterity.rcm_gram_arrowhead(jac),
                                                     upper=trans[0] + rot[0])[2]
        t3 = time.perf_counter()
        J = np.moveaxis(np.array(jac).reshape(6, 6, -1), -1, 0)
        t4 = time.perf_counter()
        gram_singular_values(J)
        t_lapack += time.perf_counter() - t4
        t_fk += t1 - t0
        t_blocks += t2 - t1
        t_arrow += t3 - t2
        uncertified += int(np.count_nonzero(~ok))
    print(f'stages: FK + Jacobian entries {t_fk:.3f} s, 3x3 block eigenvalues {t_blocks:.3f} s, '
          f'6x6 extremes by the arrowhead solver {t_arrow:.3f} s ({uncertified:,} rows '
          f'= {100 * uncertified / args.n:.1f} % left to LAPACK), the same by LAPACK eigvalsh '
          f'of J J^T {t_lapack:.3f} s')


def _timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == '__main__':
    main()
