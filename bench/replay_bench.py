#!/usr/bin/env python3
"""
Benchmark of the bag replay (run by hand: scripts/with-env python bench/replay_bench.py).

The realistic case by default: a rosbag2 folder as `ros2 bag record -s mcap` leaves it (absolute
topic names, metadata.yaml, the node's four input topics with velocities and efforts, and the
/rosout, /parameter_events and /chatter topics a recorder also picks up) of N JointState
messages (two handles, two streams each; default 1,000,000). Prints the replay throughput end
to end (messages/s, from the start of `sinaflex-workspace replay` to its summary.json), the
same with `--write-bag` (its cost against the plain replay), the throughput of merely decoding
the same bag with mcap-ros2-support and with rosbags, and peak memory; `--json` adds one
machine-readable line.
"""

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test'))
from bag_factory import write_session  # noqa: E402

from sinaflex_master_kinematics.core.geometry import load_geometry  # noqa: E402


def _replay(bag, out, *extra):
    t0 = time.perf_counter()
    subprocess.run(['sinaflex-workspace', 'replay', bag, '--out', out, *extra], check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _peak_rss_mib(before):
    """Peak RSS of the children so far [MiB] (ru_maxrss is the largest child's, ever)."""
    now = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return now if now > before else before


def main():
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--messages', type=int, default=1_000_000)
    ap.add_argument('--keep', metavar='DIR', help='keep the bag and reports here')
    ap.add_argument('--no-decoders', action='store_true',
                    help='skip the mcap-ros2 and rosbags decode-only comparisons')
    ap.add_argument('--json', action='store_true', help='also print one JSON line')
    args = ap.parse_args()
    tmp = args.keep or tempfile.mkdtemp(prefix='replay-bench-')
    os.makedirs(tmp, exist_ok=True)
    bag = os.path.join(tmp, 'session')
    shutil.rmtree(bag, ignore_errors=True)
    rate = 1000.0
    seconds = args.messages / (4 * rate)
    t0 = time.perf_counter()
    write_session(bag, load_geometry(), seconds=seconds, rate_hz=rate, extra_topics=True,
                  fill_velocity=True, keep_written=False)
    n = args.messages
    size = sum(os.path.getsize(os.path.join(bag, f)) for f in os.listdir(bag))
    print(f'bag: {n:,} JointStates (+ /rosout, /parameter_events, /chatter), rosbag2 folder '
          f'of {size / 2**20:.0f} MiB, written in {time.perf_counter() - t0:.1f} s')
    figures = {'messages': n}
    dt = _replay(bag, os.path.join(tmp, 'report'), '--no-figures')
    rss = _peak_rss_mib(0)
    print(f'replay end to end (to summary.json, no figures): {dt:.2f} s, {n / dt:,.0f} '
          f'messages/s, peak RSS {rss:.0f} MiB')
    figures.update(replay_s=dt, replay_messages_per_s=n / dt)
    out_bag = os.path.join(tmp, 'outputs')
    shutil.rmtree(out_bag, ignore_errors=True)
    dtw = _replay(bag, os.path.join(tmp, 'report-w'), '--no-figures', '--write-bag', out_bag)
    out_size = sum(os.path.getsize(os.path.join(out_bag, f)) for f in os.listdir(out_bag))
    print(f'replay with --write-bag: {dtw:.2f} s ({dtw / dt:.2f}x the replay without it), '
          f'output bag {out_size / 2**20:.0f} MiB')
    figures.update(replay_write_bag_s=dtw, write_bag_ratio=dtw / dt)
    dt2 = _replay(bag, os.path.join(tmp, 'report-f'))
    print(f'replay with figures and report.html: {dt2:.2f} s, {n / dt2:,.0f} messages/s')
    figures.update(replay_figures_s=dt2)
    if not args.no_decoders:
        _decoders(bag, figures)
    if args.json:
        print(json.dumps(figures))
    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)


def _decoders(bag, figures):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    mcap_file = os.path.join(bag, os.path.basename(bag) + '_0.mcap')
    t0 = time.perf_counter()
    with open(mcap_file, 'rb') as f:
        k = sum(1 for _ in make_reader(f, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages())
    dt = time.perf_counter() - t0
    print(f'decode only, mcap-ros2-support: {k:,} in {dt:.2f} s, {k / dt:,.0f} messages/s')
    figures['mcap_ros2_messages_per_s'] = k / dt
    from pathlib import Path

    from rosbags.highlevel import AnyReader
    t0 = time.perf_counter()
    with AnyReader([Path(bag)]) as r:
        k = sum(1 for c, _, raw in r.messages() if r.deserialize(raw, c.msgtype) is not None)
    dt = time.perf_counter() - t0
    print(f'decode only, rosbags: {k:,} in {dt:.2f} s, {k / dt:,.0f} messages/s')
    figures['rosbags_messages_per_s'] = k / dt
    t0 = time.perf_counter()
    with open(mcap_file, 'rb') as f:
        k = sum(1 for _ in make_reader(f).iter_messages())
    dt = time.perf_counter() - t0
    print(f'iterate records only, mcap library: {k:,} in {dt:.2f} s, {k / dt:,.0f} messages/s')
    figures['mcap_records_per_s'] = k / dt


if __name__ == '__main__':
    main()
