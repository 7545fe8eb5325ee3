#!/usr/bin/env python3
"""
Benchmark of kinematics_node (run by hand: scripts/with-env python bench/node_bench.py).

Simulator and node in separate processes, and this observer in a third, both handles at RATE
Hz per stream for DURATION s. The observer is by default a recorder: it subscribes RELIABLE
to H/measured_cp, H/measured_js, H/spatial/jacobian and H/dexterity of both handles, as
``ros2 bag record`` or a pose display would (--observer dexterity: H/dexterity only, best
effort, as dexterity_monitor; --reliable-observer makes that one reliable). The simulator
starts once the observer sees every node publisher, so every output the node publishes is
owed to the observer. Prints messages sent (simulator), received (node, from its
diagnostics), published; input drops and output losses (published minus received here, per
topic); end-to-end latency from the input stamp to the output's arrival here (p50/p99/max);
the CPU % of the three processes; then, with --find-max, the highest per-stream rate
sustained without drops.
"""

import argparse
import gc
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test'))
from ros_harness import Harness, random_domain_id, start_process, stop_process  # noqa: E402

from rclpy.serialization import deserialize_message  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from sinaflex_master_msgs.msg import Dexterity  # noqa: E402

from sinaflex_master_kinematics.ros.conversions import stamp_to_ns  # noqa: E402


def rss_mib(pid):
    """Resident set size of a process [MiB]."""
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024
    return float('nan')


def cpu_seconds(pid):
    """Return utime + stime of a process [s]."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


# A fixed piece of pure-Python work, timed in CPU time by a small process beside the run: on
# this shared VM the same work takes up to twice as long in spells when the neighbours are
# busy, and everything in the chain slows down with it. The ratio to the same work timed
# before the run says how fast the host was while the figures were taken.
HOST_PROBE = """
import sys, time
def work():
    s = 0
    for i in range(2000):
        s += i * i
    return s
end = time.monotonic() + float(sys.argv[1])
out = []
while time.monotonic() < end:
    c = time.thread_time_ns()
    work()
    out.append(time.thread_time_ns() - c)
    time.sleep(float(sys.argv[2]))
print(' '.join(map(str, out)))
"""


def host_probe(seconds, period_s=0.01):
    """Start the probe: a Popen whose stdout will be the CPU times [ns] of its work units."""
    return subprocess.Popen([sys.executable, '-c', HOST_PROBE, str(seconds), str(period_s)],
                            stdout=subprocess.PIPE, text=True)


def probe_times(proc):
    """Return the probe's CPU times per work unit [us]."""
    out, _ = proc.communicate(timeout=60)
    return np.array([int(x) for x in out.split()]) / 1e3


RECORDED = ('measured_cp', 'measured_js', 'spatial/jacobian', 'dexterity')


def run(rate, duration, executor, policy, quiet=False, depth=100, rt=0, nice=0,
        best_effort_observer=True, save=None, params=(), observer='recorder'):
    domain = random_domain_id()
    tmp = tempfile.mkdtemp(prefix='node-bench-')
    reference = np.median(probe_times(host_probe(1.0, 0.002)))
    nice_args = ['nice', '-n', str(nice)] if nice else []
    node = start_process([*nice_args, 'kinematics_node', '--ros-args',
                          '-p', f'executor:={executor}', '-p', f'realtime_priority:={rt}',
                          '-p', f'pairing_policy:={policy}', '-p', 'markers_rate_hz:=0.0',
                          '-p', f'input_depth:={depth}',
                          *[a for p in params for a in ('-p', p)]],
                         domain, os.path.join(tmp, 'node.log'))
    # The observer stores the raw bytes and deserializes after the run: cheaper while the
    # node runs. A recorder reads reliable; the dexterity observer reads like a monitoring
    # screen (best effort unless --reliable-observer).
    topics = RECORDED if observer == 'recorder' else ('dexterity',)
    reliable = observer == 'recorder' or not best_effort_observer
    obs = Harness(domain, outputs=topics, events_executor=True, raw_outputs=True,
                  reliable_outputs=reliable)
    wanted = [f'/{h}/{t}' for h in ('left', 'right') for t in topics]
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not all(obs.node.count_publishers(t) for t in wanted):
        obs.spin(0.1)
    obs.spin(0.5)                  # and the node's next subscriber refresh (<= 50 ms)
    sim = start_process(['console_simulator', '--ros-args', '-p', f'rate_hz:={float(rate)}',
                         '-p', f'duration_s:={float(duration) + 1.0}', '-p',
                         'wait_for_subscribers:=true'],
                        domain, os.path.join(tmp, 'sim.log'))
    obs.spin(1.0)                                   # warm-up (first samples)
    probe = host_probe(duration)
    # The observer stands in for a recorder (rosbag2 is C++): its own garbage collections over
    # the growing lists of received messages stalled it for 50-90 ms (the runs' maximum
    # latencies), which is not the node's latency. Paused for the measured window.
    gc.disable()
    c0, t0 = cpu_seconds(node.pid), time.monotonic()
    rss0 = rss_mib(node.pid)
    c_sim0, c_obs0 = cpu_seconds(sim.pid), time.process_time()
    node_lat = []
    end = time.monotonic() + duration
    n_diag = 0
    while time.monotonic() < end:
        obs.spin(0.05)
        diags = obs.received['diagnostics']
        for _, arr in diags[n_diag:]:
            for st in arr.status:
                kv = {k.key: k.value for k in st.values}
                if 'latency_stamp_to_publish_p99_ms' in kv:
                    node_lat.append(float(kv['latency_stamp_to_publish_p99_ms']))
        n_diag = len(diags)
    t_end = time.monotonic()
    gc.enable()
    rss1 = rss_mib(node.pid)
    cpu = (cpu_seconds(node.pid) - c0) / (t_end - t0) * 100
    cpu_sim = (cpu_seconds(sim.pid) - c_sim0) / (t_end - t0) * 100
    cpu_obs = (time.process_time() - c_obs0) / (t_end - t0) * 100
    # Keep taking the outputs until the simulator has stopped: an observer that stops reading
    # while the node still publishes overflows its own queues (keep last 1000), and every
    # run then 'lost' the outputs of the last seconds at the observer, not at the node.
    while sim.poll() is None and time.monotonic() < t_end + 30:
        obs.spin(0.05)
    obs.spin(1.5)                                   # the last outputs and diagnostics
    slowdown = probe_times(probe) / reference
    lat = []
    rows = []
    wall_minus_mono = time.time_ns() - time.monotonic() * 1e9
    msgs = [(t, deserialize_message(m, Dexterity)) for h in ('left', 'right')
            for t, m in obs.received[(h, 'dexterity')]]
    msgs += [(t, deserialize_message(m, PoseStamped)) for h in ('left', 'right')
             for t, m in obs.received[(h, 'measured_cp')]]
    first = min(stamp_to_ns(m.header.stamp) for _, m in msgs)
    for t_rx, m in msgs:
        stamp = stamp_to_ns(m.header.stamp)
        # Steady state only: skip the first second, and what arrived after the window (it
        # waited in the queue while this process was not spinning).
        if stamp >= first + 1_000_000_000 and t_rx <= t_end:
            lat.append(wall_minus_mono + t_rx * 1e9 - stamp)
            rows.append((stamp, getattr(m, 'handle', '') == 'left'))
    lat = np.array(lat) / 1e6
    if save:
        stamps = np.array(rows, dtype=np.int64).reshape(-1, 2)
        np.savez(save, stamp_ns=stamps[:, 0], left=stamps[:, 1], latency_ms=lat)
    diag = {h: obs.latest_diagnostics(h)[2] for h in ('left', 'right')}
    # Every output published is owed to the observer (it matched before the first one).
    lost = {t: sum(int(diag[h]['published']) - len(obs.received[(h, t)])
                   for h in ('left', 'right')) for t in topics}
    obs.close()
    stop_process(node)
    sent = int(re.search(r'sent (\d+) messages', open(os.path.join(tmp, 'sim.log')).read())
               .group(1))
    received = sum(int(d['received_motor']) + int(d['received_encoder'])
                   for d in diag.values())
    published = sum(int(d['published']) for d in diag.values())
    # Per-second p99s from the node's diagnostics (the first window holds the start-up).
    node_p99 = float(np.median(node_lat[1:])) if len(node_lat) > 1 else float('nan')
    out = dict(rate=rate, sent=sent, received=received, published=published, node_p99=node_p99,
               drops=sent - received, lost=lost, cpu=cpu, p50=np.percentile(lat, 50),
               p99=np.percentile(lat, 99), max=lat.max(), n_lat=len(lat),
               rss_mib=(rss0, rss1), host_slowdown_p50=np.median(slowdown),
               host_slowdown_p90=np.percentile(slowdown, 90),
               host_slow_fraction=float(np.mean(slowdown > 1.5)),
               host_unit_us=float(reference))
    if not quiet:
        print(f"rate {rate:.0f} Hz/stream, {executor} executor, {policy}, depth {depth}"
              f"{f', SCHED_FIFO {rt}' if rt else ''}{f', nice {nice}' if nice else ''}, "
              f"{'reliable' if reliable else 'best-effort'} {observer} observer "
              f"({', '.join(topics)}): sent {sent}, node received {received}, published "
              f"{published} outputs, input drops {sent - received}"
              f" ({100 * (sent - received) / max(sent, 1):.2f} %), outputs lost at the "
              f"observer {lost}; latency p50 "
              f"{out['p50']:.2f} ms, p99 {out['p99']:.2f} ms, max {out['max']:.1f} ms "
              f"({len(lat)} outputs); inside the node (stamp to publish) p99 {node_p99:.2f} ms "
              f"(median of its 1-s windows); CPU: node {cpu:.0f} %, simulator {cpu_sim:.0f} %, "
              f"observer {cpu_obs:.0f} %; node RSS {rss0:.0f} -> {rss1:.0f} MiB; host: a fixed "
              f"work unit took {out['host_unit_us']:.0f} us before the run (comparable "
              f"between sessions), then {out['host_slowdown_p50']:.2f}x (median) / "
              f"{out['host_slowdown_p90']:.2f}x (p90) its time before the run, >1.5x in "
              f"{100 * out['host_slow_fraction']:.0f} % of the run")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--rate', type=float, default=1000.0, help='Hz per stream (default 1000)')
    ap.add_argument('--duration', type=float, default=30.0, help='seconds (default 30)')
    ap.add_argument('--executor', choices=('single', 'events'), default='events')
    ap.add_argument('--policy', default='cycle')
    ap.add_argument('--observer', choices=('recorder', 'dexterity'), default='recorder',
                    help='recorder (default): reliable H/measured_cp, H/measured_js, '
                         'H/spatial/jacobian, H/dexterity; dexterity: H/dexterity only')
    ap.add_argument('--depth', type=int, default=100,
                    help="the node's input_depth (default 100, the node's default)")
    ap.add_argument('--realtime-priority', type=int, default=0, metavar='P',
                    help='run the node with SCHED_FIFO priority P (needs the right to)')
    ap.add_argument('--nice', type=int, default=0, metavar='N',
                    help='run the node under nice -n N (negative needs the right to)')
    ap.add_argument('--reliable-observer', action='store_true',
                    help='the observer subscribes reliable (default: best effort, as '
                         'dexterity_monitor does)')
    ap.add_argument('--find-max', action='store_true',
                    help='then search the highest rate without drops (10-s runs, rising '
                         'until more than 0.1 %% are dropped)')
    ap.add_argument('--param', action='append', default=[], metavar='NAME:=VALUE',
                    help="one more parameter of the node (repeatable), e.g. "
                         "timer_rate_hz:=10.0")
    ap.add_argument('--json', action='store_true',
                    help='also print one JSON line per run (the figures, for scripts)')
    ap.add_argument('--save', metavar='NPZ',
                    help='write the per-output input stamps [ns], handles (1 = left) and '
                         'latencies [ms] of the main run')
    args = ap.parse_args()
    opts = dict(depth=args.depth, rt=args.realtime_priority, nice=args.nice,
                best_effort_observer=not args.reliable_observer, params=args.param,
                observer=args.observer)

    def report(r):
        if args.json:
            print(json.dumps({k: (list(v) if isinstance(v, tuple) else v)
                              for k, v in r.items()}, default=float))
        return r
    report(run(args.rate, args.duration, args.executor, args.policy, save=args.save, **opts))
    if args.find_max:
        # Strictly without drops, and (for comparison with earlier figures) below 0.1 %.
        best = tolerated = None
        clean = True                     # every rate so far without a single drop
        for rate in (250, 500, 750, 1000, 1500, 2000, 3000):
            r = report(run(rate, 10.0, args.executor, args.policy, **opts))
            clean = clean and r['drops'] == 0 and not any(r['lost'].values())
            if clean:
                best = rate
            if r['drops'] > 0.001 * r['sent']:
                break
            tolerated = rate
        print(f'highest per-handle rate without drops: {best} Hz per stream (with fewer than '
              f'0.1 % dropped: {tolerated} Hz)')


if __name__ == '__main__':
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(1))
    main()
