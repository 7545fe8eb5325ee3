"""
Terminal monitor of the live dexterity topic: a small table refreshed a few times a second.

usage: dexterity_monitor [--duration S] [--handles left,right] [--ros-args ...]
"""

import argparse
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sinaflex_master_msgs.msg import Dexterity

from sinaflex_master_kinematics.ros.conversions import stamp_to_ns


class DexterityMonitor(Node):
    """Subscribes to H/dexterity and keeps the latest message and a rate per handle."""

    def __init__(self, handles, **kwargs):
        super().__init__('sinaflex_dexterity_monitor', **kwargs)
        self.latest = {h: None for h in handles}
        self.count = {h: 0 for h in handles}
        # (elapsed [s], counts) at the previous table: the rate shown is over the last
        # refresh period, not an average since start (which would include the wait for the
        # first message and hide a drop in rate).
        self._window = (0.0, dict(self.count))
        # Best effort: a display wants the latest sample, not retransmissions, and a
        # reliable reader would cost the node's writer acknowledgement work (13 % of a core
        # at 1 kHz per stream, bench/node_bench.py). The node's outputs stay reliable for
        # subscribers that need every sample (a recorder).
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        for h in handles:
            self.create_subscription(Dexterity, f'{h}/dexterity',
                                     lambda m, h=h: self._on(h, m), qos)

    def _on(self, handle, msg):
        self.latest[handle] = msg
        self.count[handle] += 1

    def table(self, elapsed):
        """
        Return the current table as text.

        ``elapsed``: seconds since start; msgs/s is the rate since the previous call.
        """
        t_prev, counts_prev = self._window
        dt = max(elapsed - t_prev, 1e-9)
        self._window = (elapsed, dict(self.count))
        lines = [f"{'handle':<7}{'msgs/s':>8}{'manip':>8}{'transl':>8}{'rot':>7}"
                 f"{'sigma_min':>10}  flags"]
        for h, m in self.latest.items():
            if m is None:
                lines.append(f'{h:<7}{"-":>8}  (waiting for {h}/dexterity)')
                continue
            flags = ('NEAR-SINGULAR ' if m.near_singular else '') + \
                ('' if m.within_limits else 'OUT-OF-LIMITS')
            rate = (self.count[h] - counts_prev[h]) / dt
            lines.append(f'{h:<7}{rate:>8.0f}{m.manipulability:>8.3f}'
                         f'{m.translational_inverse_condition:>8.3f}'
                         f'{m.rotational_inverse_condition:>7.3f}{m.sigma_min:>10.4f}  {flags}'
                         f'  t={stamp_to_ns(m.header.stamp) / 1e9:.3f}')
        return '\n'.join(lines)


def main(args=None):
    """Console script entry point."""
    argv = sys.argv if args is None else args
    from rclpy.utilities import remove_ros_args
    # The summary is the docstring's first non-blank line (pep257 D213 puts it on the second).
    ap = argparse.ArgumentParser(prog='dexterity_monitor',
                                 description=__doc__.strip().splitlines()[0])
    ap.add_argument('--duration', type=float, default=0.0, help='stop after S seconds')
    ap.add_argument('--handles', default='left,right')
    ap.add_argument('--refresh', type=float, default=0.5, help='table refresh period [s]')
    opts = ap.parse_args(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    node = DexterityMonitor([h for h in opts.handles.split(',') if h])
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    t0 = time.monotonic()
    last = 0.0
    tty = sys.stdout.isatty()
    code = 0
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic() - t0
            if now - last >= opts.refresh:
                last = now
                text = node.table(now)
                # Redraw in place on a terminal; plain successive tables in a log.
                print(('\033[H\033[J' if tty else '') + f'live dexterity ({now:.1f} s)\n' + text,
                      flush=True)
            if opts.duration and now >= opts.duration:
                break
        if all(v is None for v in node.latest.values()):
            print('dexterity_monitor: no dexterity message received', file=sys.stderr)
            code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
