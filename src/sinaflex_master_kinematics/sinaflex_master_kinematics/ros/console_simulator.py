"""
Console simulator: motor and encoder JointStates of both handles from a smooth trajectory.

Each joint follows a sum of two sines inside its limits (a Lissajous figure, different per
joint and per handle), so the handle moves smoothly through the workspace. Raw readings go
through the inverse of the geometry's transmissions, as a real driver would report them.

Fault injection (parameters, all off by default), for tests and demos:
  nan_burst_period_s / nan_burst_length  every period, `length` encoder samples carry a NaN
  drop_probability                       each message is dropped with this probability
  encoder_delay_s                        encoder stamps lag the motor stamps by this much
  silent_handle / silent_after_s         that handle's drivers stop publishing after t
"""


import random
import sys
import time

import rclpy

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState

from sinaflex_master_kinematics.ros.spinning import run_node
from sinaflex_master_kinematics.core.geometry import (ENCODER_JOINTS, MOTOR_JOINTS, GeometryError,
                                                      load_geometry)
from sinaflex_master_kinematics.sim.trajectory import driver_readings
from sinaflex_master_kinematics.wire.joint_state_cdr import JointStateWriter


class ConsoleSimulator(Node):
    """Publishes {handle}/motor/joint_states and {handle}/encoder/joint_states."""

    def __init__(self, **kwargs):
        super().__init__('sinaflex_console_simulator', **kwargs)

        def d(name, value, description, lo=None, hi=None):
            kw = dict(description=description)
            if lo is not None:
                kw['floating_point_range'] = [FloatingPointRange(from_value=lo, to_value=hi,
                                                                 step=0.0)]
            self.declare_parameter(name, value, ParameterDescriptor(**kw))
        d('geometry_file', '', 'geometry YAML; empty = the installed default')
        d('handles', ['left', 'right'], 'handles to simulate')
        d('rate_hz', 1000.0, 'samples per second per stream [Hz]', 1.0, 10000.0)
        d('reliable', False, 'publish reliable instead of sensor-data (best effort) QoS')
        d('nan_burst_period_s', 0.0, 'inject a NaN burst this often [s]; 0 = never',
          0.0, 3600.0)
        d('nan_burst_length', 5, 'encoder samples per NaN burst')
        d('drop_probability', 0.0, 'probability of dropping each message', 0.0, 1.0)
        d('encoder_delay_s', 0.0, 'encoder stamps lag the motor ones by this [s]', 0.0, 10.0)
        d('silent_handle', '', 'this handle goes silent after silent_after_s ("" = none)')
        d('silent_after_s', 1.0, 'when the silent handle stops [s]', 0.0, 3600.0)
        d('duration_s', 0.0, 'stop after this long [s]; 0 = run until stopped', 0.0, 1e6)
        d('seed', 0, 'random seed of the fault injection')
        d('wait_for_subscribers', False, 'publish only once every stream has a subscriber '
          '(benchmarks: no sample is lost to discovery)')
        d('subscriber_settle_s', 0.5, 'with wait_for_subscribers: then wait this long, for the '
          'subscribers to match the publishers too [s]', 0.0, 10.0)
        g = self.get_parameter
        try:
            self.geometry = load_geometry(g('geometry_file').value or None)
        except GeometryError as exc:
            raise SystemExit(f'console_simulator: {exc}') from None
        self.handles = list(g('handles').value)
        self.rate = g('rate_hz').value
        self.nan_period = g('nan_burst_period_s').value
        self.nan_length = int(g('nan_burst_length').value)
        self.drop_p = g('drop_probability').value
        self.delay_ns = int(g('encoder_delay_s').value * 1e9)
        self.silent = g('silent_handle').value
        self.silent_after = g('silent_after_s').value
        self.duration = g('duration_s').value
        self.rng = random.Random(g('seed').value)
        self.waiting = g('wait_for_subscribers').value
        self.settle_ns = int(g('subscriber_settle_s').value * 1e9)
        self.matched_ns = None
        if g('reliable').value:
            qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST)
        else:
            qos = qos_profile_sensor_data
        self.pubs = {(h, s): self.create_publisher(JointState, f'{h}/{s}/joint_states', qos)
                     for h in self.handles for s in ('motor', 'encoder')}
        # Serialized by hand (one struct.pack a message): the simulator shares the machine
        # with the node it feeds, 4,000 messages a second at 1 kHz per stream.
        self.writers = {'motor': JointStateWriter(MOTOR_JOINTS),
                        'encoder': JointStateWriter(ENCODER_JOINTS)}
        self.sent = 0
        self.dropped = 0
        self.t0 = self.get_clock().now().nanoseconds
        self.tick = 0
        self.nan_left = 0
        self.timer = self.create_timer(1.0 / self.rate, self._step)
        self.get_logger().info(f'simulating {", ".join(self.handles)} at {self.rate:g} Hz per '
                               f'stream')

    def _publish(self, key, msg):
        if self.drop_p and self.rng.random() < self.drop_p:
            self.dropped += 1
            return
        self.pubs[key].publish(msg)
        self.sent += 1

    def _step(self):
        now = self.get_clock().now().nanoseconds
        if self.waiting:
            if not all(p.get_subscription_count() for p in self.pubs.values()):
                self.t0, self.matched_ns = now, None
                return
            # A writer sees its reader before the reader has matched the writer; best-effort
            # samples sent in between are lost. Wait a little longer, then start.
            if self.matched_ns is None:
                self.matched_ns = now
            if now - self.matched_ns < self.settle_ns:
                self.t0 = now
                return
            self.waiting = False
        t = (now - self.t0) * 1e-9
        if self.duration and t > self.duration:
            # Linger before leaving: over shared memory the last samples live in this
            # process's segment until the subscribers have read them. Then shut the context
            # down rather than raise (the EventsExecutor logs any exception from a callback
            # as FATAL, even a SystemExit(0)).
            self.timer.cancel()
            time.sleep(0.25)
            rclpy.try_shutdown(context=self.context)
            return
        self.tick += 1
        if self.nan_period and self.tick % max(1, int(self.nan_period * self.rate)) == 0:
            self.nan_left = self.nan_length
        for h in self.handles:
            if h == self.silent and t > self.silent_after:
                continue
            motor, enc = driver_readings(self.geometry, h, t)
            if self.nan_left > 0:
                enc[1] = float('nan')
            self._publish((h, 'motor'), self.writers['motor'].write(now, motor))
            self._publish((h, 'encoder'), self.writers['encoder'].write(now - self.delay_ns,
                                                                        enc))
        if self.nan_left > 0:
            self.nan_left -= 1


def main(args=None):
    """Console script: ``console_simulator [--ros-args -p rate_hz:=1000.0 ...]``."""
    argv = sys.argv if args is None else args
    if '-h' in argv[1:] or '--help' in argv[1:]:
        print(__doc__ + '\nusage: console_simulator [--ros-args -p name:=value ...]')
        return 0

    def summary(node):
        # stderr, not the logger: after Ctrl-C the context (and /rosout) is gone.
        print(f'console_simulator: sent {node.sent} messages, dropped {node.dropped}',
              file=sys.stderr)

    def make_executor(_node):
        # Timers in C++: half the CPU of the SingleThreadedExecutor at 1 kHz (37 -> 19 %),
        # which the node, sharing the machine, gets back.
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return run_node(argv, ConsoleSimulator, make_executor, on_exit=summary)


if __name__ == '__main__':
    sys.exit(main())
