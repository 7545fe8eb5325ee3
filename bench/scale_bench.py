#!/usr/bin/env python3
"""
Scaling of the Dask jobs.

Study and fleet replay on 1 vs 2 workers, scheduling overhead, and a 1,000-candidate
optimisation of 4 parameters.

Run by hand (one benchmark at a time on a shared machine):
    flock /tmp/bench.lock scripts/with-env python bench/scale_bench.py [--repeat 2]
    flock /tmp/bench.lock scripts/with-env python bench/scale_bench.py --optimize-budget 1000

Cluster start-up is left out of the throughputs (it is paid once per command: a LocalCluster
of 2 processes takes ~2-5 s); each measurement runs its tasks on an already connected client.
Scheduling overhead per task = 1 - (time the tasks spent computing) / (wall time x workers),
with one worker, so it counts everything between two tasks: submission, the scheduler's
round trips, pickling arguments and results.
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def study_configs(n):
    from sinaflex_master_analysis.workspace.study import parse_vary, study_configurations
    from sinaflex_master_kinematics.core.geometry import load_geometry
    return study_configurations(load_geometry(),
                                [parse_vary(f'links.upper_arm_length_m=0.15:0.22:{n}')])


def time_study(client, configs):
    from sinaflex_master_analysis.jobs.study import run_study
    from sinaflex_master_analysis.workspace.sweep import DEFAULT_COUNTS
    t0 = time.perf_counter()
    rows, _ = run_study(client, configs, ['links.upper_arm_length_m'], 'right',
                        DEFAULT_COUNTS, 'translational')
    return time.perf_counter() - t0, rows


def time_tasks(client, configs):
    """Wall time of the study's tasks and the time they spent computing (inside each)."""
    from sinaflex_master_analysis.jobs.cluster import run_tasks
    from sinaflex_master_analysis.workspace.sweep import DEFAULT_COUNTS
    tasks = [(f'c{k}', (g.to_dict(), 'right', DEFAULT_COUNTS, 'translational'))
             for k, (_, g) in enumerate(configs)]
    t0 = time.perf_counter()
    results = run_tasks(client, timed_configuration, tasks)
    wall = time.perf_counter() - t0
    return wall, sum(r.value for r in results.values())


def timed_configuration(*args):
    """evaluate_configuration, returning the seconds it took (for the overhead figure)."""
    from sinaflex_master_analysis.workspace.study import evaluate_configuration
    t0 = time.perf_counter()
    evaluate_configuration(*args)
    return time.perf_counter() - t0


def make_bags(folder, n, seconds, rate_hz):
    from sinaflex_master_analysis.replay.synthetic_session import write_session
    from sinaflex_master_kinematics.core.geometry import load_geometry
    g = load_geometry()
    paths = []
    for k in range(n):
        p = os.path.join(folder, f'session{k:02d}.mcap')
        write_session(p, g, seconds=seconds, rate_hz=rate_hz)
        paths.append(p)
    return paths


def time_fleet(client, bags, out_root):
    from sinaflex_master_analysis.cli.fleet import session_names
    from sinaflex_master_analysis.cli.replay import replay_bag
    from sinaflex_master_analysis.jobs.fleet import run_fleet
    from sinaflex_master_analysis.replay.options import ReplayOptions
    opts = ReplayOptions(figures=False, progress=False)
    t0 = time.perf_counter()
    rows, _ = run_fleet(client, replay_bag, list(zip(session_names(bags), bags)), out_root,
                        opts)
    assert all(r['status'] == 'ok' for r in rows), rows
    return time.perf_counter() - t0


def run_optimize(budget, out):
    space = os.path.join(ROOT, 'tools', 'design_space.yaml')
    cmd = ['sinaflex-workspace', 'optimize', '--space', space, '--budget', str(budget),
           '--seed', '0', '--workers', '2', '--out', out]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    with open(os.path.join(out, 'optimization.json')) as f:
        rec = json.load(f)
    return wall, rec


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--repeat', type=int, default=2)
    ap.add_argument('--configs', type=int, default=12, help='study configurations (default 12)')
    ap.add_argument('--bags', type=int, default=8, help='fleet bags (default 8)')
    ap.add_argument('--bag-seconds', type=float, default=20.0)
    ap.add_argument('--bag-rate-hz', type=float, default=500.0)
    ap.add_argument('--optimize-budget', type=int, default=0,
                    help='also time an optimisation of this many candidates (0: skip)')
    ap.add_argument('--skip-fleet', action='store_true')
    args = ap.parse_args()
    from sinaflex_master_analysis.jobs.cluster import open_client
    configs = study_configs(args.configs)
    tmp = tempfile.mkdtemp(prefix='scale-bench-')
    out = {'machine': f'{os.cpu_count()} cores (shared)', 'study': {}, 'fleet': {}}
    try:
        bags = [] if args.skip_fleet else make_bags(tmp, args.bags, args.bag_seconds,
                                                    args.bag_rate_hz)
        for workers in (1, 2):
            with open_client(workers=workers) as client:
                client.wait_for_workers(workers)
                time_study(client, configs[:2])         # warm the workers' imports
                st = [time_study(client, configs)[0] for _ in range(args.repeat)]
                out['study'][workers] = st
                print(f'study, {workers} worker(s): {len(configs)} configurations in '
                      + ', '.join(f'{t:.2f}' for t in st) + ' s', flush=True)
                if workers == 1:
                    over = []
                    for _ in range(args.repeat):
                        wall, busy = time_tasks(client, configs)
                        over.append(1 - busy / wall)
                    out['overhead_fraction'] = over
                    print('scheduling overhead per task (1 worker): '
                          + ', '.join(f'{100 * o:.1f} %' for o in over), flush=True)
                if bags:
                    time_fleet(client, bags[:2], os.path.join(tmp, 'warm'))
                    fl = [time_fleet(client, bags, os.path.join(tmp, f'fleet{workers}'))
                          for _ in range(args.repeat)]
                    out['fleet'][workers] = fl
                    print(f'fleet replay, {workers} worker(s): {len(bags)} bags in '
                          + ', '.join(f'{t:.2f}' for t in fl) + ' s', flush=True)
        s1, s2 = statistics.median(out['study'][1]), statistics.median(out['study'][2])
        print(f'study speed-up 2 vs 1 worker: {s1 / s2:.2f}x (target >= 1.7x)')
        if bags:
            f1, f2 = statistics.median(out['fleet'][1]), statistics.median(out['fleet'][2])
            print(f'fleet replay speed-up 2 vs 1 worker: {f1 / f2:.2f}x (target >= 1.7x)')
        if args.optimize_budget:
            wall, rec = run_optimize(args.optimize_budget, os.path.join(tmp, 'opt'))
            feasible = sum(1 for e in rec['evaluations'] if e['error'] is None
                           and e['feasible'])
            print(f'optimize: {args.optimize_budget} candidates of '
                  f'{len(rec["space"]["parameters"])} parameters in {wall:.1f} s '
                  f'(target <= 600 s), {feasible} feasible, front of {len(rec["pareto"])}')
            by = {e['number']: e for e in rec['evaluations']}
            for k, n in rec['best'].items():
                print(f'  best {k}: {by[n]["objectives"][k]:.4f} (default '
                      f'{rec["default"]["objectives"][k]:.4f}) {by[n]["parameters"]}')
            shutil.copy(os.path.join(tmp, 'opt', 'optimization.json'),
                        os.path.join(tempfile.gettempdir(), 'scale_bench_optimization.json'))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    sys.exit(main())
