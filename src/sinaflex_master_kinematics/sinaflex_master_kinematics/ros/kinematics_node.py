"""
Live kinematics of the console's handles: JointState in; poses, Jacobians, dexterity out.

A thin adapter: bytes -> plain values (wire) -> validation, pairing, limits, hysteresis and
health (core.monitor, core.pairing) -> kinematics (core.evaluation) -> bytes (wire encoders)
or messages (conversions). Parameters: ros/node_parameters.py; topics: docs/node.md.

usage: kinematics_node [--ros-args -p name:=value ...]
"""

import os
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from sinaflex_master_msgs.srv import ComputeKinematics
from std_msgs.msg import Header, String
from visualization_msgs.msg import MarkerArray

from sinaflex_master_kinematics.core import monitor
from sinaflex_master_kinematics.core.geometry import GeometryError, load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel
from sinaflex_master_kinematics.core.monitor import Rejection
from sinaflex_master_kinematics.core.urdf import console_urdf
from sinaflex_master_kinematics.ros import node_parameters
from sinaflex_master_kinematics.ros.handle_channel import (OUTPUTS, HandleChannel,
                                                           compute_response, handle_markers,
                                                           urdf_joint_state)
from sinaflex_master_kinematics.ros import spinning
from sinaflex_master_kinematics.ros.throttle import Throttle
from sinaflex_master_kinematics.wire.joint_state_cdr import JointStateReader, TooManyNames


def _read_error(exc: ValueError) -> Rejection:
    reason = monitor.TOO_MANY_JOINTS if isinstance(exc, TooManyNames) else monitor.MALFORMED
    return Rejection(reason, str(exc))


class KinematicsNode(Node):
    """One node for every handle (see the module doc)."""

    def __init__(self, **kwargs):
        super().__init__('sinaflex_kinematics', **kwargs)
        try:
            self.p = p = node_parameters.declare_and_read(self)
            self.geometry = load_geometry(p['geometry_file'] or None)
            unknown = [h for h in p['handles'] if h not in self.geometry.handles]
            if unknown:
                raise GeometryError(f'handles {unknown} are not in the geometry (it defines '
                                    f'{list(self.geometry.handles)})')
        except (node_parameters.ParameterError, GeometryError) as exc:
            # One line, bounded, whatever the error text holds.
            raise SystemExit(f'kinematics_node: {" ".join(str(exc).split())[:400]}') from None
        # Every repeated message goes through this first (throttle.py: an rclpy logger call
        # costs ~200 us even when rclpy's own throttle then drops it).
        self._throttle = Throttle(p['log_throttle_s'])
        out_qos, in_qos = node_parameters.output_qos(p), node_parameters.input_qos(p)
        self.channels = {}
        for h in p['handles']:
            ch = HandleChannel(h, HandleModel.from_geometry(self.geometry, h), p,
                               p['joint_names'][h], self._log)
            ns = p['topic_prefix_format'].format(handle=h)
            ch.set_publishers({k: self.create_publisher(kind, f'{ns}/{topic}', out_qos)
                               for k, (topic, kind) in OUTPUTS.items()})
            # raw: the CDR bytes, read by a JointStateReader (~1 us) instead of rclpy
            # building a JointState object (~20 us) for every message.
            for stream in ('motor', 'encoder') if p['input_topics'] == 'separate' else ():
                self.create_subscription(
                    JointState, f'{ns}/{stream}/joint_states',
                    lambda buf, ch=ch, s=stream: self._on_joint_state(ch, s, buf), in_qos,
                    raw=True)
            ch.refresh_listening()
            self.channels[h] = ch
        if p['input_topics'] == 'joint_states':
            self._all_joints = JointStateReader(max_names=monitor.MAX_JOINTS)
            self.create_subscription(JointState, 'joint_states', self._on_all_joints,
                                     in_qos, raw=True)
        # The first conversion of a message type loads its typesupport (~25 ms): now, not
        # when a subscriber first appears (a 25-ms stall drops samples at 1 kHz).
        for _, kind in OUTPUTS.values():
            serialize_message(kind())
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.marker_pub = self.create_publisher(MarkerArray, 'handles/markers', 1)
        # As robot_state_publisher: the URDF once, transient local, for late joiners.
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.create_publisher(String, 'robot_description', latched).publish(
            String(data=console_urdf(self.geometry, p['handles'])))
        # joint_states in the URDF's names for robot_state_publisher; when the drivers'
        # joint_states is the input, under urdf/ (remap robot_state_publisher to it).
        self.urdf_js_pub = self.create_publisher(JointState, 'urdf/joint_states'
                                                 if p['input_topics'] == 'joint_states'
                                                 else 'joint_states', 10)
        self.create_service(ComputeKinematics, 'compute_kinematics', self._on_compute)
        self.create_timer(1.0 / p['diagnostics_rate_hz'], self._publish_diagnostics)
        self.create_timer(min(0.05, p['input_deadline_s'] / 4.0), self._check_stale)
        for rate, callback in ((p['markers_rate_hz'], self._publish_markers),
                               (p['joint_states_rate_hz'], self._publish_urdf_joints),
                               (p['timer_rate_hz'] if p['pairing_policy'] == 'timer' else 0,
                                lambda: self._on_tick('timer')),
                               (1.0 / p['pairing_timeout_s'] if p['pairing_policy'] == 'cycle'
                                else 0, lambda: self._on_tick('timeout'))):
            if rate > 0:
                self.create_timer(1.0 / rate, callback)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"kinematics for {', '.join(self.channels)} (geometry {self.geometry.source}, "
            f"sha256 {self.geometry.sha256()[:12]}), inputs {p['input_topics']} "
            f"({p['input_qos']}), pairing {p['pairing_policy']}, max skew "
            f"{p['max_skew_s'] * 1e3:.1f} ms, Fast DDS profile "
            f"{os.environ.get(spinning.FASTDDS_PROFILES_ENV) or 'none'}")

    def _on_set_parameters(self, params):
        result, self.p = node_parameters.on_set(self.p, params)
        self._throttle.period_s = float(self.p['log_throttle_s'])
        for ch in self.channels.values():
            ch.apply_parameters(self.p)
        return result

    def _log(self, key, level, text):
        """Log text() (a callable: built only when printed) at most once per log_throttle_s."""
        if self._throttle.ready(key):
            getattr(self.get_logger(), level)(text())

    # --- inputs ---------------------------------------------------------------------------
    def _on_joint_state(self, ch, stream, payload):
        now = self._received(ch, stream)
        try:
            values = ch.readers[stream].read(payload)
        except ValueError as exc:
            ch.reject(stream, _read_error(exc))
            return
        ch.take(stream, values, now)

    def _on_all_joints(self, payload):
        try:
            values = self._all_joints.read(payload)
        except ValueError as exc:
            for ch in self.channels.values():
                self._received(ch, 'motor')
                ch.reject('joint_states', _read_error(exc))
            return
        for ch in self.channels.values():     # each handle takes its own joints
            for stream in ('motor', 'encoder'):
                ch.take(stream, values, self._received(ch, stream))

    def _received(self, ch, stream) -> int:
        if not ch.received:
            ch.refresh_listening()          # the first input: subscribers may be there now
        ch.received[stream] += 1
        ch.last_input_ns[stream] = now = time.monotonic_ns()
        return now

    def _on_tick(self, source):
        now = time.monotonic_ns()
        for ch in self.channels.values():
            ch.tick(source, now)

    def _publish_urdf_joints(self):
        if self.urdf_js_pub.get_subscription_count():       # built only when read
            msg = urdf_joint_state(self.channels.values(), self.get_clock().now().to_msg())
            if msg.name:
                self.urdf_js_pub.publish(msg)

    def _publish_markers(self):
        header = Header(stamp=self.get_clock().now().to_msg(), frame_id=self.p['base_frame'])
        markers = handle_markers(self.channels.values(), header)
        if markers.markers:
            self.marker_pub.publish(markers)

    def _on_compute(self, request, response):
        return compute_response(self.channels, request, response, self.p,
                                self.get_clock().now().to_msg())

    # --- health ---------------------------------------------------------------------------
    def _check_stale(self):
        for ch in self.channels.values():
            ch.refresh_listening()
            silent = ch.silence_s()
            stale = silent > self.p['input_deadline_s']
            if stale != ch.stale:
                ch.stale = stale
                if stale:
                    self.get_logger().error(f'{ch.name}: stale, no input for {silent:.3f} s '
                                            f'(deadline {self.p["input_deadline_s"]} s)')
                else:
                    self.get_logger().info(f'{ch.name}: inputs back')
                self._publish_diagnostics()

    def _publish_diagnostics(self):
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [ch.diagnostic_status() for ch in self.channels.values()]
        self.diag_pub.publish(arr)


def main(args=None):
    """Console script: ``kinematics_node [--ros-args -p name:=value ...]``."""
    argv = sys.argv if args is None else args
    if '-h' in argv[1:] or '--help' in argv[1:]:
        print(__doc__)
        return 0
    return spinning.run_node(argv, KinematicsNode, lambda n: spinning.make_executor(
        n.p['executor'], n.p['realtime_priority'], n.get_logger()))


if __name__ == '__main__':
    sys.exit(main())
