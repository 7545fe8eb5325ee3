"""Live kinematics of both handles: JointState in; poses, Jacobians and dexterity out.

A thin adapter: messages -> plain values (conversions) -> validation and pairing (pairing) ->
kinematics (evaluation) -> messages. Nothing here computes kinematics.

Topics per handle H (defaults; names are parameters):
  in   H/motor/joint_states, H/encoder/joint_states          sensor_msgs/JointState
  out  H/measured_cp, H/rcm/measured_cp                       geometry_msgs/PoseStamped
       H/jacobian                                             std_msgs/Float64MultiArray
       H/kinematics                                           sinaflex_master_msgs/HandleKinematics
       H/dexterity                                            sinaflex_master_msgs/Dexterity
       H/gripper/measured_js                                  sensor_msgs/JointState
  also /diagnostics (1 Hz), handles/markers (low rate), compute_kinematics (service).
"""

import math
import os
import sys
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from sinaflex_master_msgs.msg import Dexterity, HandleKinematics
from sinaflex_master_msgs.srv import ComputeKinematics
from std_msgs.msg import Float64MultiArray, Header
from geometry_msgs.msg import PoseStamped
from visualization_msgs.msg import MarkerArray

from sinaflex_master_kinematics.ros import conversions
from sinaflex_master_kinematics.ros.spinning import run_node
from sinaflex_master_kinematics.ros.throttle import Throttle
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.geometry import GeometryError, load_geometry
from sinaflex_master_kinematics.wire.joint_state_cdr import JointStateReader
from sinaflex_master_kinematics.core.kinematics import (HandleModel, link_points,
                                                        quaternion_from_rotation)
from sinaflex_master_kinematics.core import monitor
from sinaflex_master_kinematics.core.monitor import (NOTE_REASONS, OUT_OF_LIMITS,
                                                     REJECTION_REASONS, STAMP_RESET,
                                                     HandleHealth, Rejection, SampleValidator,
                                                     SingularityHysteresis, classify_health)
from sinaflex_master_kinematics.core.pairing import POLICIES, HandlePairer, PairedSample
from sinaflex_master_kinematics.wire.joint_state_cdr import TooManyNames

SINGULARITY_INDICES = tuple(monitor.SINGULARITY_INDICES)


def _float_range(lo, hi):
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


class HandleChannel:
    """Runtime state of one handle: pairing, counters, hysteresis, publishers."""

    def __init__(self, name, model, pairer, hysteresis):
        self.name = name
        self.model = model
        self.pairer = pairer
        self.hysteresis = hysteresis
        self.health = HandleHealth()
        self.rejected = self.health.rejected
        self.noted = self.health.noted
        self.received = self.health.received
        self.validators = {s: SampleValidator(model.geometry, s) for s in ('motor', 'encoder')}
        self.last_skew_ns = None
        self.last_input_monotonic = {'motor': None, 'encoder': None}
        self.stale = False
        self.last_state = None
        self.last_stamp_ns = None     # stamp of the last output (its input's)
        # Input stamp -> publish [ns] of the outputs since the last diagnostics.
        self.latency_ns = deque(maxlen=20000)
        self.last_out_of_limits = False
        self.window_started = time.monotonic()
        self.readers = {'motor': JointStateReader(), 'encoder': JointStateReader()}
        self.publishers = {}
        self.listening = {}         # publisher key -> has subscribers (refreshed <= 50 ms)


class KinematicsNode(Node):
    """One node for both handles (see the module doc for topics)."""

    def __init__(self, **kwargs):
        super().__init__('sinaflex_kinematics', **kwargs)
        self._declare_parameters()
        p = self._params()
        try:
            self.geometry = load_geometry(p['geometry_file'] or None)
        except GeometryError as exc:
            raise SystemExit(f'kinematics_node: {exc}') from None
        unknown = [h for h in p['handles'] if h not in self.geometry.handles]
        if unknown:
            raise SystemExit(f'kinematics_node: handles {unknown} are not in the geometry '
                             f'(it defines {list(self.geometry.handles)})')
        if p['pairing_policy'] not in POLICIES:
            raise SystemExit(f'kinematics_node: pairing_policy must be one of {POLICIES}')
        self.p = p
        self.started = time.monotonic()
        # Every repeated warning goes through this first (an rclpy logger call costs
        # ~200 us even when rclpy's own throttle then drops it: throttle.py).
        self._throttle = Throttle(p['log_throttle_s'])
        in_qos = self._input_qos(p)
        out_qos = QoSProfile(depth=p['output_depth'], reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST,
                             durability=DurabilityPolicy.VOLATILE)
        self.channels = {}
        for h in p['handles']:
            ch = HandleChannel(h, HandleModel.from_geometry(self.geometry, h),
                               HandlePairer(p['pairing_policy'],
                                            int(round(p['max_skew_s'] * 1e9)),
                                            int(round(p['stamp_reset_s'] * 1e9)),
                                            int(round(p['pairing_timeout_s'] * 1e9))),
                               SingularityHysteresis(p['singularity_index'],
                                                     p['singularity_enter_threshold'],
                                                     p['singularity_leave_threshold']))
            topic = p['topic_prefix_format'].format(handle=h)
            for stream in ('motor', 'encoder'):
                # raw: the CDR bytes, read by a per-stream JointStateReader (~1 us) instead
                # of rclpy building a JointState object (~20 us) for every message.
                self.create_subscription(
                    JointState, f'{topic}/{stream}/joint_states',
                    lambda buf, ch=ch, stream=stream: self._on_joint_state(ch, stream, buf),
                    in_qos, raw=True)
            ch.publishers = {
                'cp': self.create_publisher(PoseStamped, f'{topic}/measured_cp', out_qos),
                'rcm_cp': self.create_publisher(PoseStamped, f'{topic}/rcm/measured_cp',
                                                out_qos),
                'jacobian': self.create_publisher(Float64MultiArray, f'{topic}/jacobian',
                                                  out_qos),
                'kinematics': self.create_publisher(HandleKinematics, f'{topic}/kinematics',
                                                    out_qos),
                'dexterity': self.create_publisher(Dexterity, f'{topic}/dexterity', out_qos),
                'gripper': self.create_publisher(JointState, f'{topic}/gripper/measured_js',
                                                 out_qos),
            }
            # Outputs nobody subscribes to are skipped. The counts are refreshed with the
            # staleness check (<= 50 ms) and on a channel's first input. (Assuming every
            # topic listened to until the first refresh overloaded the node at 1 kHz: its
            # first 50 ms of samples built every message, and the queues overflowed.)
            self._refresh_listening(ch)
            self.channels[h] = ch
            # Warm up before the first sample: generating the programs (~3 ms each) and
            # LAPACK's first call would otherwise delay the first messages.
            lo, hi = self.geometry.limits_array()
            for ee in (False, True):
                evaluate(ch.model, 0.5 * (np.array(lo) + np.array(hi)), ee_jacobian=ee,
                         characteristic_length_m=p['characteristic_length_m'])
        # The first conversion of each message type loads its typesupport (~25 ms): do it
        # now, not when a subscriber first appears (a 25-ms stall drops samples at 1 kHz).
        for kind in (PoseStamped, Float64MultiArray, HandleKinematics, Dexterity, JointState,
                     DiagnosticArray, MarkerArray):
            serialize_message(kind())
        np.percentile([0.0], (50, 99))
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.marker_pub = self.create_publisher(MarkerArray, 'handles/markers', 1)
        self.create_service(ComputeKinematics, 'compute_kinematics', self._on_compute)
        self.create_timer(1.0 / p['diagnostics_rate_hz'], self._publish_diagnostics)
        self.create_timer(min(0.05, p['input_deadline_s'] / 4.0), self._check_stale)
        if p['markers_rate_hz'] > 0:
            self.create_timer(1.0 / p['markers_rate_hz'], self._publish_markers)
        if p['pairing_policy'] == 'timer':
            self.create_timer(1.0 / p['timer_rate_hz'], self._on_timer)
        if p['pairing_policy'] == 'cycle':
            self.create_timer(p['pairing_timeout_s'], self._on_expire)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"kinematics for {', '.join(self.channels)} (geometry {self.geometry.source}, "
            f"sha256 {self.geometry.sha256()[:12]}), pairing {p['pairing_policy']}, "
            f"max skew {p['max_skew_s'] * 1e3:.1f} ms, inputs {p['input_qos']}")

    # --- parameters -----------------------------------------------------------------------
    def _declare_parameters(self):
        def d(name, value, description, read_only=False, float_range=None, int_range=None,
              type_=None):
            kw = dict(description=description, read_only=read_only)
            if float_range:
                kw['floating_point_range'] = _float_range(*float_range)
            if int_range:
                kw['integer_range'] = [IntegerRange(from_value=int_range[0],
                                                    to_value=int_range[1], step=1)]
            if type_ is not None:
                kw['type'] = type_
            self.declare_parameter(name, value, ParameterDescriptor(**kw))
        d('geometry_file', '', 'geometry YAML; empty = the installed default', read_only=True)
        d('handles', ['left', 'right'], 'handles to serve', read_only=True,
          type_=ParameterType.PARAMETER_STRING_ARRAY)
        d('topic_prefix_format', '{handle}', 'topic namespace of a handle ({handle} is '
          'replaced by its name)', read_only=True)
        d('base_frame', 'console_base', 'frame_id of every output (the base frame)')
        d('pairing_policy', 'cycle', 'cycle: one output per driver cycle; on_any new sample, '
          'on_motor, on_encoder, or at a fixed rate (timer)', read_only=True)
        d('timer_rate_hz', 1000.0, 'output rate of the timer policy [Hz]', read_only=True,
          float_range=(1.0, 5000.0))
        d('max_skew_s', 0.02, 'largest motor/encoder stamp difference that is paired [s]',
          float_range=(0.0, 1.0))
        d('pairing_timeout_s', 0.005, 'cycle pairing: a sample whose partner has not come '
          'within this time is paired with the other stream\'s latest [s]', read_only=True,
          float_range=(0.0005, 1.0))
        d('stamp_reset_s', 1.0, 'a stamp this far behind its stream\'s last one is a driver '
          'restart: pairing restarts instead of rejecting every later sample [s]',
          float_range=(0.001, 3600.0))
        d('input_qos', 'sensor_data', 'input QoS: sensor_data (best effort) or reliable',
          read_only=True)
        d('input_depth', 10, 'input queue depth', read_only=True, int_range=(1, 1000))
        d('output_depth', 10, 'output queue depth (reliable, keep last)', read_only=True,
          int_range=(1, 1000))
        d('input_deadline_s', 0.1, 'a stream silent for longer marks its handle stale [s]',
          float_range=(0.005, 60.0))
        d('singularity_index', 'translational', 'index watched for the near-singularity '
          'warning: manipulability (full J), translational or rotational')
        d('singularity_enter_threshold', 0.10, 'near-singular when the index drops below',
          float_range=(0.0, 1.0))
        d('singularity_leave_threshold', 0.15, 'no longer near-singular above (> enter)',
          float_range=(0.0, 1.0))
        d('characteristic_length_m', 1.0, 'linear rows divided by this length for the '
          'full-J index [m]', float_range=(1e-6, 100.0))
        d('diagnostics_rate_hz', 1.0, '/diagnostics rate [Hz]', read_only=True,
          float_range=(0.1, 100.0))
        d('markers_rate_hz', 10.0, 'handles/markers rate [Hz]; 0 = off', read_only=True,
          float_range=(0.0, 100.0))
        d('log_throttle_s', 2.0, 'minimum period of repeated warnings [s]',
          float_range=(0.0, 3600.0))

    def _params(self):
        names = ['geometry_file', 'handles', 'topic_prefix_format', 'base_frame',
                 'pairing_policy', 'pairing_timeout_s', 'timer_rate_hz', 'max_skew_s',
                 'stamp_reset_s', 'input_qos', 'input_depth',
                 'output_depth', 'input_deadline_s', 'singularity_index',
                 'singularity_enter_threshold', 'singularity_leave_threshold',
                 'characteristic_length_m', 'diagnostics_rate_hz', 'markers_rate_hz',
                 'log_throttle_s']
        p = {n: self.get_parameter(n).value for n in names}
        self._check_params(p)
        return p

    @staticmethod
    def _check_params(p):
        if p['singularity_index'] not in SINGULARITY_INDICES:
            raise SystemExit(f'kinematics_node: singularity_index must be one of '
                             f'{SINGULARITY_INDICES}')
        if not p['singularity_leave_threshold'] > p['singularity_enter_threshold']:
            raise SystemExit('kinematics_node: singularity_leave_threshold must be greater '
                             'than singularity_enter_threshold')
        if p['input_qos'] not in ('sensor_data', 'reliable'):
            raise SystemExit("kinematics_node: input_qos must be 'sensor_data' or 'reliable'")

    def _on_set_parameters(self, params):
        new = dict(self.p)
        for prm in params:
            new[prm.name] = prm.value
        try:
            self._check_params(new)
        except SystemExit as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.p = new
        self._throttle.period_s = float(new['log_throttle_s'])
        for ch in self.channels.values():
            ch.pairer.max_skew_ns = int(round(new['max_skew_s'] * 1e9))
            ch.pairer.reset_after_ns = int(round(new['stamp_reset_s'] * 1e9))
        return SetParametersResult(successful=True)

    @staticmethod
    def _input_qos(p):
        # Sensor data by default: a late joint sample is worth less than the next one.
        # Deadline QoS is not requested: a finite requested deadline is incompatible with a
        # driver offering the default (infinite) one and would silently cut it off; the
        # node measures the silence itself (input_deadline_s).
        if p['input_qos'] == 'reliable':
            return QoSProfile(depth=p['input_depth'], reliability=ReliabilityPolicy.RELIABLE,
                              history=HistoryPolicy.KEEP_LAST)
        qos = QoSProfile(depth=p['input_depth'])
        qos.reliability = qos_profile_sensor_data.reliability
        qos.history = HistoryPolicy.KEEP_LAST
        qos.durability = qos_profile_sensor_data.durability
        return qos

    # --- inputs ---------------------------------------------------------------------------
    def _reject(self, ch, stream, rejection: Rejection):
        ch.rejected[rejection.reason] += 1
        # Throttled per handle and reason, so that a flood of one reason does not hide the
        # first occurrence of another.
        if self._throttle.ready((ch.name, rejection.reason)):
            self.get_logger().warn(f'{ch.name} {stream}: rejected ({rejection.reason}, '
                                   f'{ch.rejected[rejection.reason]} so far): '
                                   f'{rejection.detail}')

    def _on_joint_state(self, ch, stream, payload: bytes):
        if not ch.received:
            self._refresh_listening(ch)     # the first input: subscribers may be there now
        ch.received[stream] += 1
        ch.last_input_monotonic[stream] = time.monotonic()
        try:
            sample = ch.validators[stream].check(*ch.readers[stream].read(payload))
        except TooManyNames as exc:
            self._reject(ch, stream, Rejection(monitor.TOO_MANY_JOINTS, str(exc)))
            return
        except (TypeError, ValueError) as exc:   # malformed beyond the documented reasons
            self._reject(ch, stream, Rejection('malformed', str(exc)))
            return
        if isinstance(sample, Rejection):
            self._reject(ch, stream, sample)
            return
        for note in sample.notes:
            ch.noted[note] += 1
        resets = ch.pairer.resets
        result = ch.pairer.offer(sample, time.monotonic_ns())
        if ch.pairer.resets != resets:
            ch.noted[STAMP_RESET] += 1
            if self._throttle.ready((ch.name, STAMP_RESET)):
                self.get_logger().warn(f'{ch.name} {stream}: stamp jumped back by more '
                                       f'than {self.p["stamp_reset_s"]} s (driver restart or '
                                       f'clock reset): pairing restarted')
        self._handle_pair_result(ch, stream, result)

    def _on_expire(self):
        now = time.monotonic_ns()
        for ch in self.channels.values():
            self._handle_pair_result(ch, 'timeout', ch.pairer.expire(now))

    def _on_timer(self):
        for ch in self.channels.values():
            self._handle_pair_result(ch, 'timer', ch.pairer.pair())

    def _handle_pair_result(self, ch, stream, result):
        if isinstance(result, Rejection):
            self._reject(ch, stream, result)
            if result.reason == 'skew_too_large':
                m, e = ch.pairer.latest['motor'], ch.pairer.latest['encoder']
                ch.last_skew_ns = abs(m.stamp_ns - e.stamp_ns)
        elif isinstance(result, PairedSample):
            ch.last_skew_ns = result.skew_ns
            self._compute_and_publish(ch, result)

    # --- outputs --------------------------------------------------------------------------
    def _compute_and_publish(self, ch, paired: PairedSample):
        pubs, listening = ch.publishers, ch.listening
        # The EE Jacobian only goes out in H/kinematics: skip it when nobody listens.
        want_kinematics = listening['kinematics']
        # Finite joints give finite results; what should be impossible is still caught before
        # anything is published: evaluate checks the poses and Jacobians of one
        # configuration, and the published indices are checked here.
        try:
            state = evaluate(ch.model, paired.q, ee_jacobian=want_kinematics,
                             characteristic_length_m=self.p['characteristic_length_m'])
        except ValueError as exc:
            self._reject(ch, 'output', Rejection('non_finite_output', f'{exc}; not published'))
            return
        idx = state.indices
        if not math.isfinite(idx.manipulability + idx.sigma_min
                             + idx.translational_inverse_condition
                             + idx.rotational_inverse_condition):
            self._reject(ch, 'output', Rejection('non_finite_output', 'a dexterity index is '
                                                 'not finite; not published'))
            return
        within = bool(monitor.within_limits(self.geometry, state.within_limits,
                                            paired.gripper_rad))
        if not within:
            ch.noted[OUT_OF_LIMITS] += 1
            if self._throttle.ready((ch.name, OUT_OF_LIMITS)):
                self.get_logger().warn(f'{ch.name}: joints outside their limits '
                                       f'(q = {[round(x, 4) for x in paired.q]}, gripper '
                                       f'{paired.gripper_rad:.4f}); published with '
                                       f'within_limits = false')
        ch.last_out_of_limits = not within
        hy = ch.hysteresis
        value = hy.value(idx)
        # The hysteresis keeps a real handle from flapping; fuzzed input can still cross both
        # thresholds every sample, so the transitions are throttled too (the diagnostics
        # always carry the current state).
        change = hy.update(value)
        if change == monitor.ENTERED and self._throttle.ready((ch.name, change)):
            self.get_logger().warn(f'{ch.name}: near a singularity ({hy.index} {value:.3f} '
                                   f'< {hy.enter})')
        elif change == monitor.LEFT and self._throttle.ready((ch.name, change)):
            self.get_logger().info(f'{ch.name}: left the singularity region ({value:.3f})')
        # Serialising costs ~20 us a message: skip topics that nobody listens to (the
        # subscriber counts are refreshed with the staleness check, every <= 50 ms).
        if listening['dexterity']:
            # The live topic, 4,000 times a second at 1 kHz per stream: serialized by hand.
            pubs['dexterity'].publish(conversions.dexterity_encoder(
                self.p['base_frame'], ch.name).encode(
                paired.stamp_ns, float(idx.manipulability),
                float(idx.translational_inverse_condition),
                float(idx.rotational_inverse_condition), float(idx.sigma_min),
                ch.hysteresis.near_singular, within))
        if listening['cp'] or listening['rcm_cp'] or want_kinematics or listening['jacobian'] \
                or listening['gripper']:
            self._publish_messages(ch, paired, state, within, want_kinematics)
        ch.health.published += 1
        ch.last_state = state
        ch.last_stamp_ns = paired.stamp_ns
        ch.latency_ns.append(time.time_ns() - paired.stamp_ns)

    def _publish_messages(self, ch, paired, state, within, want_kinematics):
        """The outputs other than H/dexterity, as message objects (those with subscribers)."""
        pubs, listening = ch.publishers, ch.listening
        header = conversions.make_header(paired.stamp_ns, self.p['base_frame'])
        if listening['cp'] or listening['rcm_cp'] or want_kinematics:
            quat = quaternion_from_rotation(state.R_base_ee)
        if listening['cp']:
            pubs['cp'].publish(conversions.pose_stamped(header, state.R_base_ee,
                                                        state.p_base_ee_m, quat))
        if listening['rcm_cp']:
            pubs['rcm_cp'].publish(conversions.pose_stamped(header, state.R_base_ee,
                                                            state.p_base_rcm_m, quat))
        if listening['jacobian']:
            pubs['jacobian'].publish(conversions.jacobian_array(state.jacobian_rcm_base))
        if want_kinematics:
            kin = conversions.handle_kinematics(header, ch.name, state, paired.gripper_rad,
                                                ch.hysteresis.near_singular, quat)
            kin.within_limits = within
            pubs['kinematics'].publish(kin)
        if listening['gripper']:
            pubs['gripper'].publish(conversions.gripper_joint_state(header, ch.name,
                                                                    paired.gripper_rad))

    def _publish_markers(self):
        markers = MarkerArray()
        header = Header(stamp=self.get_clock().now().to_msg(), frame_id=self.p['base_frame'])
        for i, ch in enumerate(self.channels.values()):
            if ch.last_state is not None:
                pts = link_points(ch.model, ch.last_state.q)
                markers.markers.extend(conversions.handle_markers(header, ch.name, pts, 2 * i))
        if markers.markers:
            self.marker_pub.publish(markers)

    def _on_compute(self, request, response):
        q = np.array(request.joint_positions, dtype=float)
        ch = self.channels.get(request.handle)
        if ch is None:
            response.success = False
            response.message = (f'unknown handle {request.handle!r} (serving '
                                f'{", ".join(self.channels)})')
            return response
        if not (np.isfinite(q).all() and math.isfinite(request.gripper_position)):
            response.success = False
            response.message = 'joint_positions and gripper_position must be finite'
            return response
        try:
            state = evaluate(ch.model, q,
                             characteristic_length_m=self.p['characteristic_length_m'])
        except ValueError as exc:        # what finite joints cannot cause; never a crash
            response.success = False
            response.message = str(exc)
            return response
        header = Header(stamp=self.get_clock().now().to_msg(), frame_id=self.p['base_frame'])
        response.kinematics = conversions.handle_kinematics(header, ch.name, state,
                                                            request.gripper_position, False)
        response.success = True
        return response

    # --- health ---------------------------------------------------------------------------
    def _silence_s(self, ch, stream=None):
        """Seconds since the last input of a stream (of the quieter one when None).

        Before the first sample the node's start counts as the last input, so a handle is
        stale only once a driver has been silent for the whole deadline.
        """
        now = time.monotonic()
        streams = [stream] if stream else list(ch.last_input_monotonic)
        return max(now - (ch.last_input_monotonic[s] or self.started) for s in streams)

    @staticmethod
    def _refresh_listening(ch):
        ch.listening = {k: p.get_subscription_count() > 0 for k, p in ch.publishers.items()}

    def _check_stale(self):
        for ch in self.channels.values():
            self._refresh_listening(ch)
            silent = self._silence_s(ch)
            stale = silent > self.p['input_deadline_s']
            if stale and not ch.stale:
                waiting = [s for s in ch.last_input_monotonic
                           if self._silence_s(ch, s) > self.p['input_deadline_s']]
                self.get_logger().error(f'{ch.name}: stale, no {"/".join(waiting)} input for '
                                        f'{silent:.3f} s (deadline '
                                        f'{self.p["input_deadline_s"]} s)')
                ch.stale = True
                self._publish_diagnostics()
            elif not stale and ch.stale:
                self.get_logger().info(f'{ch.name}: inputs back')
                ch.stale = False
                self._publish_diagnostics()

    def _publish_diagnostics(self):
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        now = time.monotonic()
        levels = {monitor.OK: DiagnosticStatus.OK, monitor.WARN: DiagnosticStatus.WARN,
                  monitor.ERROR: DiagnosticStatus.ERROR}
        for ch in self.channels.values():
            dt = max(now - ch.window_started, 1e-6)
            ch.window_started = now
            win = ch.health.close_window()
            offset_s = None if ch.last_stamp_ns is None or ch.stale else \
                (time.time_ns() - ch.last_stamp_ns) / 1e9
            level, message = classify_health(win, ch.health.published, ch.stale,
                                             ch.hysteresis.near_singular,
                                             ch.last_out_of_limits, offset_s)
            values = {
                'motor_rate_hz': f"{win.received['motor'] / dt:.1f}",
                'encoder_rate_hz': f"{win.received['encoder'] / dt:.1f}",
                'output_rate_hz': f'{win.published / dt:.1f}',
                'received_motor': ch.received['motor'],
                'received_encoder': ch.received['encoder'],
                'published': ch.health.published,
                'last_skew_ms': ('n/a' if ch.last_skew_ns is None
                                 else f'{ch.last_skew_ns / 1e6:.3f}'),
                'time_since_last_motor_s': f"{self._silence_s(ch, 'motor'):.3f}",
                'time_since_last_encoder_s': f"{self._silence_s(ch, 'encoder'):.3f}",
                'near_singular': ch.hysteresis.near_singular,
                'stale': ch.stale,
                # Wall clock minus the last input stamp: large when the drivers' clock is
                # not synchronised with this machine's (their stamps are still used).
                'input_stamp_age_ms': ('n/a' if ch.last_stamp_ns is None else
                                       f'{(time.time_ns() - ch.last_stamp_ns) / 1e6:.1f}'),
            }
            if ch.latency_ns:
                lat = np.percentile(np.array(ch.latency_ns), (50, 99)) / 1e6
                values['latency_stamp_to_publish_p50_ms'] = f'{lat[0]:.3f}'
                values['latency_stamp_to_publish_p99_ms'] = f'{lat[1]:.3f}'
                ch.latency_ns.clear()
            for reason in REJECTION_REASONS:
                values[f'rejected_{reason}'] = ch.rejected[reason]
            for note in NOTE_REASONS:
                values[f'noted_{note}'] = ch.noted[note]
            if ch.last_state is not None:
                idx = ch.last_state.indices
                values['manipulability'] = f'{float(idx.manipulability):.4f}'
                values['translational_inverse_condition'] = \
                    f'{float(idx.translational_inverse_condition):.4f}'
            arr.status.append(conversions.diagnostic_status(
                f'sinaflex_kinematics: {ch.name} handle', levels[level][0], message, values))
        self.diag_pub.publish(arr)


def main(args=None):
    """Console script: ``kinematics_node [--executor single|events] [--ros-args ...]``."""
    argv = sys.argv if args is None else args
    from rclpy.utilities import remove_ros_args
    own = remove_ros_args(argv)[1:]
    # EventsExecutor by default: on the 2-core machine it cut the drops at 1 kHz per stream
    # from 49 % to 21 % (bench/node_bench.py); --executor single is the conservative choice.
    executor_kind = 'events'
    rt_priority = 0
    if '--realtime-priority' in own:
        i = own.index('--realtime-priority')
        try:
            rt_priority = int(own[i + 1])
        except (IndexError, ValueError):
            print('kinematics_node: --realtime-priority needs an integer 1-99',
                  file=sys.stderr)
            return 2
        del own[i:i + 2]
    if '--executor' in own:
        i = own.index('--executor')
        executor_kind = own[i + 1] if i + 1 < len(own) else ''
    if executor_kind not in ('single', 'events') or any(
            a not in ('--executor', executor_kind) for a in own):
        if '-h' in own or '--help' in own:
            print(__doc__ + '\nusage: kinematics_node [--executor single|events] '
                  '[--realtime-priority 1-99] [--ros-args -p name:=value ...]')
            return 0
        print(f'kinematics_node: unknown arguments {own} (usage: kinematics_node '
              f'[--executor single|events] [--ros-args ...])', file=sys.stderr)
        return 2
    if rt_priority:
        # SCHED_FIFO, as ros2_control does for its loop: the node is then not held off by
        # ordinary processes (the simulator, a recorder) long enough to overflow its queues.
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
        except (PermissionError, OSError) as exc:
            print(f'kinematics_node: cannot set SCHED_FIFO priority {rt_priority} '
                  f'({exc}); running with the normal scheduler', file=sys.stderr)

    def make_executor():
        if executor_kind == 'events':
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        return SingleThreadedExecutor()
    return run_node(argv, KinematicsNode, make_executor)


if __name__ == '__main__':
    sys.exit(main())
