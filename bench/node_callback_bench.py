#!/usr/bin/env python3
"""
The kinematics node's cost per input message in its own Python.

Run by hand: scripts/with-env python bench/node_callback_bench.py.

Calls the node's subscription callback directly, in one process, with the serialized
JointStates the simulator would send (both handles, the four streams interleaved as on the
wire), and H/dexterity published to a real Fast DDS writer. No middleware delivery is
measured: that is node_bench's end-to-end figure. Prints the median and p99 per message and
a cProfile of the hottest functions with --profile.

--thrash-mib M writes M MiB of memory between two messages, as the other processes and the
host's neighbours do between two samples in a live run: the node's working set (interpreter,
numpy, LAPACK, rclpy and Fast DDS code and data) then comes from memory again.
"""

import argparse
import cProfile
import os
import pstats
import time

import numpy as np
import rclpy
from rclpy.serialization import serialize_message

from sinaflex_master_kinematics.ros import conversions, spinning
from sinaflex_master_kinematics.sim.trajectory import driver_readings
from sinaflex_master_kinematics.core.geometry import ENCODER_JOINTS, MOTOR_JOINTS
from sinaflex_master_kinematics.ros.kinematics_node import KinematicsNode


def payloads(geometry, n_ticks, handles, rate_hz=1000.0):
    """Return the wire order of n_ticks simulator ticks: (handle, stream, CDR bytes)."""
    out = []
    t0 = time.time_ns()
    for k in range(n_ticks):
        stamp = t0 + int(k * 1e9 / rate_hz)
        for h in handles:
            motor, enc = driver_readings(geometry, h, k / rate_hz)
            out.append((h, 'motor', serialize_message(
                conversions.make_joint_state(stamp, MOTOR_JOINTS, motor))))
            out.append((h, 'encoder', serialize_message(
                conversions.make_joint_state(stamp, ENCODER_JOINTS, enc))))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--ticks', type=int, default=5000, help='simulator ticks (4 messages each)')
    ap.add_argument('--all-outputs', action='store_true',
                    help='as if every output topic had a subscriber (default: H/dexterity)')
    ap.add_argument('--recorder', action='store_true',
                    help="as if a recorder read H/measured_cp, H/measured_js, "
                         "H/spatial/jacobian and H/dexterity")
    ap.add_argument('--profile', action='store_true', help='print a cProfile of one pass')
    ap.add_argument('--thrash-mib', type=float, nargs='*', default=[], metavar='M',
                    help='then time passes with M MiB written between two messages')
    ap.add_argument('--param', action='append', default=[], metavar='NAME:=VALUE',
                    help="a node parameter (as after --ros-args -p), e.g. output_depth:=100")
    args = ap.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    spinning.use_package_dds_profile()          # as the node's console script does
    rclpy.init(args=['node_callback_bench', '--ros-args']
               + [a for p in args.param for a in ('-p', p)])
    node = KinematicsNode()
    msgs = payloads(node.geometry, args.ticks, list(node.channels))
    call = node._on_joint_state
    channels = node.channels
    work = [(channels[h], s, b) for h, s, b in msgs]

    def one_pass(thrash=None):
        # Every pass sends the same stamps again: the pairers, which refuse stamps that go
        # backwards, start afresh.
        for ch in channels.values():
            ch.pairer.latest = {'motor': None, 'encoder': None}
            ch.pairer.last_paired_stamp_ns = 0
            ch.pairer.pending = None
        times = np.empty(len(work))
        completed = np.zeros(len(work), dtype=bool)      # the input published an output
        clock = time.perf_counter_ns
        for i, (ch, stream, buf) in enumerate(work):
            if thrash is not None:
                thrash += 1.0
            before = ch.health.published
            t = clock()
            call(ch, stream, buf)
            times[i] = clock() - t
            completed[i] = ch.health.published != before
        return times / 1e3, completed

    one_pass()                                   # warm-up
    # After the warm-up: a channel's first input refreshes the subscriber counts (none here).
    for ch in channels.values():
        recorded = ('cp', 'js', 'spatial_jacobian', 'dexterity') if args.recorder else \
            ('dexterity',)
        ch.set_listening({k: args.all_outputs or k in recorded for k in ch.listening})
    best = None
    for _ in range(3):
        t, done = one_pass()
        if best is None or np.median(t) < np.median(best):
            best, completed = t, done
    published = sum(ch.health.published for ch in channels.values())
    rejected = sum(sum(ch.rejected.values()) for ch in channels.values())
    what = 'all outputs' if args.all_outputs else 'recorder topics' if args.recorder else \
        'H/dexterity only'
    print(f"node callback, {what}: "
          f"median {np.median(best):.1f} us, p99 {np.percentile(best, 99):.1f} us, max "
          f"{best.max():.0f} us per input message ({len(work)} messages, best of 3 passes; "
          f"{published} outputs, {rejected} rejected)")
    # Under cycle pairing half the inputs complete a cycle (and publish) and half wait for
    # their partner: the median above lies between the two.
    if completed.any() and not completed.all():
        print(f"  inputs that completed a cycle: median {np.median(best[completed]):.1f} us; "
              f"that waited: median {np.median(best[~completed]):.1f} us; per output (all "
              f"inputs' time / outputs) {best.sum() / completed.sum():.1f} us")
    for mib in args.thrash_mib:
        t, _ = one_pass(np.zeros(max(1, int(mib * 2**20 / 8))))
        print(f'  with {mib:g} MiB written between two messages: median {np.median(t):.1f} us, '
              f'p99 {np.percentile(t, 99):.1f} us')
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        one_pass()
        prof.disable()
        pstats.Stats(prof).sort_stats('tottime').print_stats(25)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
