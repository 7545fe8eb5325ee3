#!/usr/bin/env python3
"""Benchmark of the bag replay (run by hand: scripts/with-env python bench/replay_bench.py).

Generates a rosbag2-layout MCAP of N JointState messages (two handles, two streams each;
default 1,000,000), then prints the replay throughput end to end (messages/s, from the start
of `sinaflex-workspace replay` to its summary.json) beside the throughput of merely decoding
the same bag with mcap-ros2-support and with rosbags, and the replay's peak memory.
"""

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test'))
from bag_factory import write_session  # noqa: E402

from sinaflex_master_kinematics.core.geometry import load_geometry  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--messages', type=int, default=1_000_000)
    ap.add_argument('--keep', metavar='DIR', help='keep the bag and report here')
    args = ap.parse_args()
    tmp = args.keep or tempfile.mkdtemp(prefix='replay-bench-')
    os.makedirs(tmp, exist_ok=True)
    bag = os.path.join(tmp, 'session.mcap')
    rate = 1000.0
    seconds = args.messages / (4 * rate)
    t0 = time.perf_counter()
    # Full velocity/effort arrays: rosbags rejects rclpy's slack bytes after empty arrays.
    write_session(bag, load_geometry(), seconds=seconds, rate_hz=rate, extra_topics=False,
                  fill_velocity=True)
    n = args.messages
    print(f'bag: {n:,} messages, {os.path.getsize(bag) / 2**20:.0f} MiB, written in '
          f'{time.perf_counter() - t0:.1f} s')

    t0 = time.perf_counter()
    subprocess.run(['sinaflex-workspace', 'replay', bag, '--out', os.path.join(tmp, 'report'),
                    '--no-figures'], check=True, stdout=subprocess.DEVNULL)
    dt = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f'replay end to end (to summary.json, no figures): {dt:.2f} s, {n / dt:,.0f} '
          f'messages/s, peak RSS {rss:.0f} MiB')
    t0 = time.perf_counter()
    subprocess.run(['sinaflex-workspace', 'replay', bag, '--out', os.path.join(tmp, 'report'),
                    ], check=True, stdout=subprocess.DEVNULL)
    dt2 = time.perf_counter() - t0
    print(f'replay with figures and report.html: {dt2:.2f} s, {n / dt2:,.0f} messages/s')

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    t0 = time.perf_counter()
    with open(bag, 'rb') as f:
        k = sum(1 for _ in make_reader(f, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages())
    dt = time.perf_counter() - t0
    print(f'decode only, mcap-ros2-support: {k:,} in {dt:.2f} s, {k / dt:,.0f} messages/s')
    from pathlib import Path

    from rosbags.highlevel import AnyReader
    t0 = time.perf_counter()
    with AnyReader([Path(bag)]) as r:
        k = sum(1 for c, _, raw in r.messages() if r.deserialize(raw, c.msgtype) is not None)
    dt = time.perf_counter() - t0
    print(f'decode only, rosbags: {k:,} in {dt:.2f} s, {k / dt:,.0f} messages/s')
    t0 = time.perf_counter()
    with open(bag, 'rb') as f:
        k = sum(1 for _ in make_reader(f).iter_messages())
    dt = time.perf_counter() - t0
    print(f'iterate records only, mcap library: {k:,} in {dt:.2f} s, {k / dt:,.0f} messages/s')


if __name__ == '__main__':
    main()
