"""
One handle's state in the kinematics node: its rules, counters, publishers and encoders.

The node (kinematics_node.py) owns one HandleChannel per handle; the rules come from the core
(validation, pairing, hysteresis, health in core.monitor and core.pairing), the bytes from
the wire encoders, so nothing here decides anything about the kinematics.
"""

from collections import deque
import math
import time

import numpy as np

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from sinaflex_master_msgs.msg import Dexterity, HandleKinematics
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from sinaflex_master_kinematics.core.crtk import ee_twist_base
from sinaflex_master_kinematics.core.dexterity import INDEX_FIELDS
from sinaflex_master_kinematics.core.evaluation import HandleData, evaluate, evaluate_into
from sinaflex_master_kinematics.core.jacobian import jacobian_in_ee_frame
from sinaflex_master_kinematics.core.geometry import KINEMATIC_JOINTS
from sinaflex_master_kinematics.core import monitor
from sinaflex_master_kinematics.core.kinematics import link_points
from sinaflex_master_kinematics.core.monitor import (NOTE_REASONS, REJECTION_REASONS,
                                                     HandleHealth, SampleValidator,
                                                     SingularityHysteresis, classify_health)
from sinaflex_master_kinematics.core.monitor import Rejection
from sinaflex_master_kinematics.core.pairing import HandlePairer, PairedSample
from sinaflex_master_kinematics.core.urdf import urdf_joint_positions
from sinaflex_master_kinematics.ros import conversions
from sinaflex_master_kinematics.wire import encoders
from sinaflex_master_kinematics.wire.joint_state_cdr import JointStateReader

# key -> (topic under the handle's namespace, message type). Every output is reliable,
# keep last output_depth, volatile; one message per paired sample (per driver cycle).
OUTPUTS = {
    'cp': ('measured_cp', PoseStamped),                     # EE pose, base frame
    'rcm_cp': ('rcm/measured_cp', PoseStamped),             # RCM position, EE axes
    'js': ('measured_js', JointState),                      # the six joints, driver names
    'cv': ('measured_cv', TwistStamped),                    # EE twist, base axes
    'spatial_jacobian': ('spatial/jacobian', Float64MultiArray),   # EE point, base axes
    'body_jacobian': ('body/jacobian', Float64MultiArray),  # EE point, EE axes
    'rcm_jacobian': ('rcm/jacobian', Float64MultiArray),    # paper eq (8), base axes
    'kinematics': ('kinematics', HandleKinematics),
    'dexterity': ('dexterity', Dexterity),
    'gripper': ('gripper/measured_js', JointState),
}


# Where the published indices sit in the core's index values.
_MANIPULABILITY, _TRANSLATIONAL, _ROTATIONAL, _SIGMA_MIN = (
    INDEX_FIELDS.index(f) for f in ('manipulability', 'translational_inverse_condition',
                                    'rotational_inverse_condition', 'sigma_min'))

_LEVELS = {monitor.OK: DiagnosticStatus.OK, monitor.WARN: DiagnosticStatus.WARN,
           monitor.ERROR: DiagnosticStatus.ERROR}


class HandleChannel:
    """Runtime state of one handle (see the module doc)."""

    def __init__(self, name, model, p, joint_names, log):
        self.name, self.model, self.log = name, model, log     # log(key, level, text())
        self.pairer = HandlePairer(p['pairing_policy'], int(round(p['max_skew_s'] * 1e9)),
                                   int(round(p['stamp_reset_s'] * 1e9)),
                                   int(round(p['pairing_timeout_s'] * 1e9)))
        self.hysteresis = SingularityHysteresis(p['singularity_index'],
                                                p['singularity_enter_threshold'],
                                                p['singularity_leave_threshold'])
        one_topic = p['input_topics'] == 'joint_states'
        self.limits = monitor.limits_check(model.geometry)
        self.validators = {s: SampleValidator(model.geometry, s, joint_names,
                                              note_unknown=not one_topic)
                           for s in ('motor', 'encoder')}
        self.readers = {'motor': JointStateReader(), 'encoder': JointStateReader()}
        self.health = HandleHealth()
        self.rejected, self.noted, self.received = (self.health.rejected, self.health.noted,
                                                    self.health.received)
        self.last_skew_ns = self.last_state = self.last_stamp_ns = None
        self.last_input_ns = {'motor': None, 'encoder': None}       # monotonic clock
        self.stale = self.last_out_of_limits = False
        self.latency_ns = deque(maxlen=20000)     # input stamp -> publish [ns], this window
        # Before the first sample the channel's creation counts as the last input.
        self.started_ns, self.window_started = time.monotonic_ns(), time.monotonic()
        self.frame = frame = p['base_frame']
        self.characteristic_length_m = p['characteristic_length_m']
        self._spare = HandleData(model, 'rcm', self.characteristic_length_m)
        self.pose = encoders.PoseStampedEncoder(frame)
        self.twist = encoders.TwistStampedEncoder(frame)
        self.jacobian = encoders.JacobianEncoder()
        self.dexterity = encoders.DexterityEncoder(frame, name)
        self.joints = encoders.JointStateEncoder([joint_names[j] for j in KINEMATIC_JOINTS],
                                                 frame)
        self.gripper = encoders.JointStateEncoder([f'{name}_gripper'], frame)
        self.publishers, self.raw = {}, {}
        self.set_listening({k: False for k in OUTPUTS})
        # Warm up before the first sample (a first call loads its compiled code: ~10 ms, and
        # ~1 s if numba's cache is gone): a tuple of floats as the pairer gives, an array as
        # the compute_kinematics service does.
        lo, hi = model.geometry.limits_array()
        middle = 0.5 * (np.array(lo) + np.array(hi))
        for q in (tuple(middle.tolist()), middle):
            for ee in (False, True):
                evaluate(model, q, ee_jacobian=ee,
                         characteristic_length_m=self.characteristic_length_m)

    def reject(self, source, rejection):
        """Count a rejection and log it (throttled per handle and reason)."""
        self.rejected[rejection.reason] += 1
        self.log((self.name, rejection.reason), 'warn', lambda: (
            f'{self.name} {source}: rejected ({rejection.reason}, '
            f'{self.rejected[rejection.reason]} so far): {rejection.detail}'))

    # --- per sample (the 1 kHz path). The log calls sit in small methods of their own: a
    # lambda in a method makes Python create a cell per captured variable on every call.
    def take(self, stream, values, now_ns):
        """
        Validate one input and pair it; compute and publish the pair it completes, if any.

        The rules are core.monitor's and core.pairing's. ``values``: (sec, nanosec, names,
        positions, velocities, efforts) as the wire reader gives them; ``now_ns``: the
        monotonic clock (the cycle policy's timeout). Rejections and notes are counted and
        logged here.
        """
        sample = self.validators[stream].check(*values)
        if type(sample) is Rejection:
            self.reject(stream, sample)
            return
        if sample.notes:
            for note in sample.notes:
                self.noted[note] += 1
        pairer = self.pairer
        resets = pairer.resets
        result = pairer.offer(sample, now_ns)
        if pairer.resets != resets:
            self._note_reset(stream)
        if result is not None:
            self._paired(stream, result)

    def tick(self, source, now_ns):
        """Pair on the pairer's timer (source 'timer' or 'timeout'), then as take."""
        pairer = self.pairer
        result = pairer.pair() if source == 'timer' else pairer.expire(now_ns)
        if result is not None:
            self._paired(source, result)

    def _paired(self, source, result):
        if type(result) is PairedSample:
            self.compute_and_publish(result)
        else:
            self.reject(source, result)

    def compute_and_publish(self, paired):
        """Compute one paired sample (core.evaluation), judge it and publish its outputs."""
        self.last_skew_ns = paired.skew_ns
        # Computed into the spare data; it becomes last_state once it is good.
        data = self._spare
        try:
            v = evaluate_into(self.model, data, paired.q,
                              self._ee_read or (self.listening['cv'] and bool(paired.qd)))
            # evaluate_into checks the poses and Jacobians; the published indices, here.
            if not math.isfinite(v[_MANIPULABILITY] + v[_SIGMA_MIN] + v[_ROTATIONAL]
                                 + v[_TRANSLATIONAL]):
                raise ValueError('a dexterity index is not finite')
        except ValueError as exc:
            self.reject('output', Rejection(monitor.NON_FINITE_OUTPUT,
                                            f'{exc}; not published'))
            return
        # The limits (gripper included) and the hysteresis (core.monitor).
        within = bool(self.limits(data.within_limits, paired.gripper_rad))
        if not within:
            self._note_out_of_limits(paired)
        self.last_out_of_limits = not within
        hy = self.hysteresis
        value = v[hy.position]
        change = hy.update(value)
        if change:
            self._note_singularity(change, value)
        self.publish(paired, data, v, within)
        self.health.published += 1
        previous, self.last_state = self.last_state, data
        self._spare = previous if previous is not None else \
            HandleData(self.model, 'rcm', self.characteristic_length_m)
        self.last_stamp_ns = t = paired.stamp_ns
        self.latency_ns.append(time.time_ns() - t)

    def _note_reset(self, stream):
        self.noted[monitor.STAMP_RESET] += 1
        self.log((self.name, monitor.STAMP_RESET), 'warn', lambda: (
            f'{self.name} {stream}: stamp jumped back by more than '
            f'{self.pairer.reset_after_ns / 1e9} s: pairing restarted'))

    def _note_out_of_limits(self, paired):
        self.noted[monitor.OUT_OF_LIMITS] += 1
        self.log((self.name, monitor.OUT_OF_LIMITS), 'warn', lambda: (
            f'{self.name}: joints outside their limits (q = '
            f'{[round(x, 4) for x in paired.q]}, gripper {paired.gripper_rad:.4f}); '
            f'published with within_limits = false'))

    def _note_singularity(self, change, value):
        # The hysteresis keeps a real handle from flapping; fuzzed input need not: throttled.
        hy = self.hysteresis
        self.log((self.name, change), 'warn', lambda: (
            f'{self.name}: {change} the near-singular region ({hy.index} {value:.3f}; '
            f'enter < {hy.enter}, leave > {hy.leave})'))

    def apply_parameters(self, p):
        """Take the new values of the parameters that may change while running."""
        self.pairer.max_skew_ns = int(round(p['max_skew_s'] * 1e9))
        self.pairer.reset_after_ns = int(round(p['stamp_reset_s'] * 1e9))
        self.hysteresis.enter = p['singularity_enter_threshold']
        self.hysteresis.leave = p['singularity_leave_threshold']

    def set_publishers(self, publishers):
        """Take the output publishers (keys of OUTPUTS)."""
        self.publishers = publishers
        # The hand-serialized outputs go to the publisher's publish_raw directly:
        # Publisher.publish's type checks and handle context cost as much again as the
        # C++ call (~1 us), 8,000 times a second for a recorder at 1 kHz.
        self.raw = {k: pub.handle.publish_raw for k, pub in publishers.items()}

    def refresh_listening(self):
        """Note which outputs have subscribers (outputs nobody reads are not built)."""
        self.set_listening({k: p.get_subscription_count() > 0
                            for k, p in self.publishers.items()})

    def set_listening(self, listening):
        """Take which outputs (keys of OUTPUTS) have subscribers."""
        self.listening = L = dict(listening)
        self._ee_read = L['kinematics'] or L['spatial_jacobian'] or L['body_jacobian']
        # Whether an output other than H/dexterity is read (a viewer of the dexterity alone
        # then skips the other nine tests per sample).
        self._beyond_dexterity = any(v for k, v in L.items() if k != 'dexterity')

    def publish(self, paired, state, values, within):
        """Publish every listened-to output of one sample: its HandleData, index values."""
        L, R, t = self.listening, self.raw, paired.stamp_ns
        near = self.hysteresis.near_singular
        if L['dexterity']:
            R['dexterity'](self.dexterity.encode(
                t, values[_MANIPULABILITY], values[_TRANSLATIONAL], values[_ROTATIONAL],
                values[_SIGMA_MIN], near, within))
        if not self._beyond_dexterity:
            return
        if L['cp']:
            R['cp'](self.pose.encode(t, state.pose_base_ee))
        if L['rcm_cp']:
            rcm_pose = np.concatenate((state.p_base_rcm_m, state.pose_base_ee[3:]))
            R['rcm_cp'](self.pose.encode(t, rcm_pose))
        if L['js']:
            R['js'](self.joints.encode(t, paired.q, paired.qd, paired.effort))
        if L['cv'] and paired.qd:
            R['cv'](self.twist.encode(t, ee_twist_base(state.jacobian_ee_base, paired.qd)))
        if L['spatial_jacobian']:
            R['spatial_jacobian'](self.jacobian.encode(state.jacobian_ee_base))
        if L['body_jacobian']:
            R['body_jacobian'](self.jacobian.encode(
                jacobian_in_ee_frame(state.jacobian_ee_base, state.R_base_ee)))
        if L['rcm_jacobian']:
            R['rcm_jacobian'](self.jacobian.encode(state.jacobian_rcm_base))
        if L['kinematics']:
            header = conversions.make_header(t, self.frame)
            kin = conversions.handle_kinematics(header, self.name, state, paired.gripper_rad,
                                                near)
            kin.within_limits = within
            self.publishers['kinematics'].publish(kin)
        if L['gripper']:
            R['gripper'](self.gripper.encode(t, (paired.gripper_rad,)))

    def silence_s(self, stream=None) -> float:
        """Return the seconds since the last input of a stream (of the quieter when None)."""
        now = time.monotonic_ns()
        streams = [stream] if stream else list(self.last_input_ns)
        return max(now - (self.last_input_ns[s] or self.started_ns) for s in streams) / 1e9

    def diagnostic_status(self) -> DiagnosticStatus:
        """Close the diagnostics window; return the handle's status judged over it."""
        now = time.monotonic()
        dt, self.window_started = max(now - self.window_started, 1e-6), now
        win = self.health.close_window()
        offset_s = None if self.last_stamp_ns is None or self.stale else \
            (time.time_ns() - self.last_stamp_ns) / 1e9
        level, message = classify_health(win, self.health.published, self.stale,
                                         self.hysteresis.near_singular,
                                         self.last_out_of_limits, offset_s)
        return conversions.diagnostic_status(f'sinaflex_kinematics: {self.name} handle',
                                             _LEVELS[level][0], message,
                                             self.diagnostic_values(win, dt))

    def diagnostic_values(self, win, dt) -> dict:
        """Return the key/values of this handle's diagnostics for one window."""
        silence_s = self.silence_s
        values = {
            'motor_rate_hz': f"{win.received['motor'] / dt:.1f}",
            'encoder_rate_hz': f"{win.received['encoder'] / dt:.1f}",
            'output_rate_hz': f'{win.published / dt:.1f}',
            'received_motor': self.received['motor'],
            'received_encoder': self.received['encoder'],
            'published': self.health.published,
            'last_skew_ms': ('n/a' if self.last_skew_ns is None
                             else f'{self.last_skew_ns / 1e6:.3f}'),
            'time_since_last_motor_s': f"{silence_s('motor'):.3f}",
            'time_since_last_encoder_s': f"{silence_s('encoder'):.3f}",
            'near_singular': self.hysteresis.near_singular,
            'stale': self.stale,
            # Wall clock minus the last input stamp: large when the drivers' clock is not
            # synchronised with this machine's (their stamps are still used).
            'input_stamp_age_ms': ('n/a' if self.last_stamp_ns is None else
                                   f'{(time.time_ns() - self.last_stamp_ns) / 1e6:.1f}'),
        }
        if self.latency_ns:
            lat = sorted(self.latency_ns)
            values['latency_stamp_to_publish_p50_ms'] = f'{lat[len(lat) // 2] / 1e6:.3f}'
            values['latency_stamp_to_publish_p99_ms'] = \
                f'{lat[min(len(lat) - 1, int(0.99 * len(lat)))] / 1e6:.3f}'
            self.latency_ns.clear()
        for reason in REJECTION_REASONS:
            values[f'rejected_{reason}'] = self.rejected[reason]
            values[f'window_rejected_{reason}'] = win.rejected[reason]
        for note in NOTE_REASONS:
            values[f'noted_{note}'] = self.noted[note]
        if self.last_state is not None:
            idx = self.last_state.indices
            values['manipulability'] = f'{float(idx.manipulability):.4f}'
            values['translational_inverse_condition'] = \
                f'{float(idx.translational_inverse_condition):.4f}'
        return values


def handle_markers(channels, header) -> MarkerArray:
    """Return the links and EE point of every handle's last configuration as markers."""
    markers = MarkerArray()
    for i, ch in enumerate(channels):
        if ch.last_state is not None:
            markers.markers.extend(conversions.handle_markers(
                header, ch.name, link_points(ch.model, ch.last_state.q), 2 * i))
    return markers


def urdf_joint_state(channels, stamp) -> JointState:
    """Return every handle's last configuration in the URDF's joint names (mimic included)."""
    msg = JointState(header=Header(stamp=stamp))
    for ch in channels:
        if ch.last_state is not None:
            for name, value in urdf_joint_positions(ch.model, ch.last_state.q).items():
                msg.name.append(name)
                msg.position.append(value)
    return msg


def compute_response(channels, request, response, p, stamp):
    """Answer a compute_kinematics request (never raises: a bad request is a message)."""
    ch = channels.get(request.handle)
    q = np.array(request.joint_positions, dtype=float)
    response.success = False
    if ch is None:
        response.message = f'unknown handle {request.handle!r} (serving {", ".join(channels)})'
        return response
    if not (np.isfinite(q).all() and math.isfinite(request.gripper_position)):
        response.message = 'joint_positions and gripper_position must be finite'
        return response
    try:
        state = evaluate(ch.model, q, characteristic_length_m=p['characteristic_length_m'])
    except ValueError as exc:        # what finite joints cannot cause; never a crash
        response.message = str(exc)
        return response
    response.kinematics = conversions.handle_kinematics(
        Header(stamp=stamp, frame_id=p['base_frame']), ch.name, state,
        request.gripper_position, False)
    response.success = True
    return response
