"""
A test-side ROS participant: publishes driver JointStates, collects the node's outputs.

The node under test runs in its own process (``start_node``); this process is the driver and
the observer, over real rclpy and Fast DDS on a random domain, localhost only.
"""

import collections
import os
import random
import signal
import subprocess
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import JointState
from sinaflex_master_msgs.msg import Dexterity, HandleKinematics
from std_msgs.msg import Float64MultiArray

from sinaflex_master_kinematics.ros.conversions import make_joint_state

MOTOR = ('theta1', 'theta2', 'theta3')
ENCODER = ('yaw', 'pitch', 'roll', 'gripper')
OUTPUTS = {'measured_cp': PoseStamped, 'rcm/measured_cp': PoseStamped,
           'measured_js': JointState, 'spatial/jacobian': Float64MultiArray,
           'body/jacobian': Float64MultiArray, 'rcm/jacobian': Float64MultiArray,
           'kinematics': HandleKinematics, 'dexterity': Dexterity,
           'gripper/measured_js': JointState}
# Published only when the driver sends joint velocities (not in every test's outputs).
MEASURED_CV = {'measured_cv': TwistStamped}


def random_domain_id():
    """Return a domain id unlikely to collide with other runs (100-199 stays clear of 0)."""
    return random.SystemRandom().randint(100, 199)


def ros_env(domain_id):
    """Return the environment for child processes on this domain."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               RMW_IMPLEMENTATION='rmw_fastrtps_cpp', PYTHONUNBUFFERED='1')
    return env


def start_process(cmd, domain_id, log_path):
    """Start a console script in its own process group; output goes to log_path."""
    log = open(log_path, 'w')
    return subprocess.Popen(cmd, env=ros_env(domain_id), stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def stop_process(proc, timeout=10.0):
    """SIGINT (the Ctrl-C a user would send), then wait; returns the exit code."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode


class Harness:
    """Driver publishers and output subscriptions for the given handles."""

    def __init__(self, domain_id, handles=('left', 'right'), reliable_inputs=True,
                 outputs=tuple(OUTPUTS), events_executor=False, raw_outputs=False,
                 reliable_outputs=True):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('sinaflex_test_harness', context=self.context)
        if events_executor:
            # Cheaper per message (the benchmark's observer: it shares the two cores).
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor(context=self.context)
        else:
            self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        in_qos = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                            reliability=ReliabilityPolicy.RELIABLE if reliable_inputs
                            else ReliabilityPolicy.BEST_EFFORT)
        out_qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE
                             if reliable_outputs else ReliabilityPolicy.BEST_EFFORT)
        self.pubs = {(h, s): self.node.create_publisher(JointState, f'{h}/{s}/joint_states',
                                                        in_qos)
                     for h in handles for s in ('motor', 'encoder')}
        self._never = Future()
        self.outputs = tuple(outputs)
        self.received = collections.defaultdict(list)
        for h in handles:
            for topic in outputs:
                kind = {**OUTPUTS, **MEASURED_CV}[topic]
                # raw: the serialized bytes (deserialize_message later), cheaper on arrival.
                self.node.create_subscription(
                    kind, f'{h}/{topic}',
                    lambda m, key=(h, topic): self.received[key].append((time.monotonic(), m)),
                    out_qos, raw=raw_outputs)
        self.node.create_subscription(DiagnosticArray, '/diagnostics',
                                      lambda m: self.received['diagnostics'].append(
                                          (time.monotonic(), m)), 10)

    def publish(self, handle, stream, stamp_ns, names, positions, velocities=()):
        """Publish one driver sample."""
        msg = make_joint_state(stamp_ns, names, positions)
        msg.velocity = [float(v) for v in velocities]
        self.pubs[(handle, stream)].publish(msg)

    def spin(self, seconds):
        """Process callbacks for a while (in the executor's loop, not one event at a time)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_until_future_complete(self._never,
                                                     timeout_sec=max(end - time.monotonic(), 0))

    def spin_until(self, predicate, timeout=10.0):
        """Spin until predicate() is true; returns whether it became true."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def wait_for_node(self, handle='left', timeout=20.0):
        """Publish valid pairs until the node answers on every output (discovery done)."""
        stamp = time.time_ns()
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            stamp += 1_000_000
            self.publish(handle, 'motor', stamp, MOTOR, [0.0, 0.1, 0.3])
            self.publish(handle, 'encoder', stamp + 1000, ENCODER, [0.0, 0.2, 0.0, 0.1])
            if self.spin_until(lambda: all(self.received[(handle, t)] for t in self.outputs
                                           if t in OUTPUTS), 0.2):
                return True
        return False

    def latest_diagnostics(self, handle):
        """Return a handle's newest DiagnosticStatus as (level, message, {key: value})."""
        for _, arr in reversed(self.received['diagnostics']):
            for st in arr.status:
                if st.name.endswith(f'{handle} handle'):
                    return st.level[0], st.message, {kv.key: kv.value for kv in st.values}
        return None

    def close(self):
        """Tear down this participant."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
