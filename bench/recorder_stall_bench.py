#!/usr/bin/env python3
"""
What a recorder loses when its process stalls: samples missing per topic after SIGSTOPs.

Run by hand: scripts/with-env python bench/recorder_stall_bench.py [--profile FILE].

The node and the simulator (1 kHz per stream, both handles) run as in node_bench; a recorder
process subscribes reliable (keep last 1000) to H/measured_cp, H/measured_js,
H/spatial/jacobian and H/dexterity of both handles and counts what arrives. Every 2 s it is
stopped for --stall-ms (SIGSTOP, SIGCONT), as a recorder held off by a busy disk or host is:
meanwhile its shared-memory receive queue fills and the node's later samples to it are
discarded, to be resent on the recorder's NACK if still in the writer's history. Prints, per
topic, how many of the simulator's cycles never reached the recorder. ``--profile`` gives
the node a Fast DDS profile (default: the package's config/fastdds_profiles.xml).
"""

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test'))
from ros_harness import random_domain_id, ros_env, start_process, stop_process  # noqa: E402

TOPICS = ('measured_cp', 'measured_js', 'spatial/jacobian', 'dexterity')


def record(seconds):
    """Count messages per topic for ``seconds`` (the recorder process); print them as JSON."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from sinaflex_master_msgs.msg import Dexterity
    from std_msgs.msg import Float64MultiArray
    kinds = dict(zip(TOPICS, (PoseStamped, JointState, Float64MultiArray, Dexterity)))
    rclpy.init()
    node = rclpy.create_node('stall_recorder')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    counts = {}
    for handle in ('left', 'right'):
        for topic in TOPICS:
            key = f'{handle}/{topic}'
            counts[key] = 0

            def count(_payload, key=key):
                counts[key] += 1
            node.create_subscription(kinds[topic], '/' + key, count, qos, raw=True)
    executor = EventsExecutor()
    executor.add_node(node)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.5)
    print(json.dumps(counts), flush=True)


def run(profile, stall_ms, duration, params=()):
    """One run; return {topic: cycles missing at the recorder}."""
    if profile:
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = profile
    domain, tmp = random_domain_id(), tempfile.mkdtemp(prefix='stall-bench-')
    node = start_process(['kinematics_node', '--ros-args',
                          *[a for p in params for a in ('-p', p)]], domain, f'{tmp}/node.log')
    recorder = subprocess.Popen([sys.executable, __file__, '--record', str(duration + 15)],
                                env=ros_env(domain), stdout=subprocess.PIPE, text=True)
    time.sleep(5.0)            # the recorder matched with the node before the first sample
    sim = start_process(['console_simulator', '--ros-args', '-p', 'rate_hz:=1000.0',
                         '-p', 'wait_for_subscribers:=true'], domain, f'{tmp}/sim.log')
    start = time.monotonic()
    while time.monotonic() - start < duration:
        time.sleep(2.0)
        recorder.send_signal(signal.SIGSTOP)
        time.sleep(stall_ms / 1e3)
        recorder.send_signal(signal.SIGCONT)
    stop_process(sim)
    time.sleep(2.0)
    out, _ = recorder.communicate(timeout=60)
    stop_process(node)
    counts = json.loads(out.strip().splitlines()[-1])
    sent = int(re.search(r'sent (\d+) messages', open(f'{tmp}/sim.log').read()).group(1))
    cycles = sent // 4         # 2 handles x (motor, encoder) a tick; one output per handle
    return {k: max(0, cycles - v) for k, v in counts.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--profile', help='Fast DDS profile of the node (default: the package\'s)')
    ap.add_argument('--stall-ms', type=float, default=150.0, help='each stop (default 150)')
    ap.add_argument('--duration', type=float, default=12.0, help='seconds (default 12)')
    ap.add_argument('--runs', type=int, default=1)
    ap.add_argument('--param', action='append', default=[], metavar='NAME:=VALUE',
                    help='one more parameter of the node (repeatable), e.g. output_depth:=1000')
    ap.add_argument('--record', type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.record is not None:
        return record(args.record)
    for _ in range(args.runs):
        lost = run(args.profile, args.stall_ms, args.duration, args.param)
        print(f"profile {args.profile or 'package default'}: {args.stall_ms:.0f} ms stops "
              f"every 2 s for {args.duration:.0f} s; cycles missing per topic "
              f"{min(lost.values())}-{max(lost.values())} ({json.dumps(lost)})")


if __name__ == '__main__':
    main()
