"""Validation of driver samples and motor/encoder pairing (pure; never imports rclpy).

One implementation serves the live node and the bag replay, so that a recorded session is
recomputed exactly as it was computed live.

A *sample* is what a sensor_msgs/JointState carries, as plain values: a stamp [ns], joint
names and positions. ``validate_sample`` turns it into joint angles through the geometry's
transmissions or rejects it with a reason. ``HandlePairer`` keeps the latest valid sample of
each stream of one handle and emits a paired configuration when the policy says so.
"""

from dataclasses import dataclass, field
from functools import partial
import math
from typing import Dict, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from sinaflex_master_kinematics.core.geometry import ENCODER_JOINTS, MOTOR_JOINTS, ConsoleGeometry

# Rejection reasons (the keys of the diagnostics' counters).
NON_FINITE = 'non_finite_position'
MISSING_JOINT = 'missing_joint'
DUPLICATE_JOINT = 'duplicate_joint_name'
LENGTH_MISMATCH = 'length_mismatch'
ZERO_STAMP = 'zero_stamp'
STAMP_BACKWARDS = 'stamp_backwards'
SKEW = 'skew_too_large'
REJECTION_REASONS = (NON_FINITE, MISSING_JOINT, DUPLICATE_JOINT, LENGTH_MISMATCH, ZERO_STAMP,
                     STAMP_BACKWARDS, SKEW)
# Noted but not rejections: the sample is used.
UNKNOWN_JOINT = 'unknown_joint_ignored'
OUT_OF_LIMITS = 'out_of_limits'
STAMP_RESET = 'stamp_reset'
NOTE_REASONS = (UNKNOWN_JOINT, OUT_OF_LIMITS, STAMP_RESET)

STREAMS = ('motor', 'encoder')
POLICIES = ('on_any', 'on_motor', 'on_encoder', 'timer')


class Rejection(NamedTuple):
    """Why a sample was not used, with a human-readable detail."""

    reason: str
    detail: str


class StreamSample(NamedTuple):
    """A validated sample of one stream: joint angles [rad] after the transmission.

    (NamedTuples, not dataclasses: the node makes thousands a second, the replay millions.)
    """

    stream: str
    stamp_ns: int
    joints: Tuple[float, ...]      # motor: theta1..3; encoder: yaw, pitch, roll, gripper
    notes: Tuple[str, ...] = ()    # UNKNOWN_JOINT when extra names were ignored


class PairedSample(NamedTuple):
    """A configuration ready for the kinematics."""

    stamp_ns: int                  # the newer of the two samples' stamps
    q: Tuple[float, ...]           # theta1 theta2 theta3 yaw pitch roll [rad]
    gripper_rad: float
    skew_ns: int                   # |motor stamp - encoder stamp|
    trigger: str                   # the stream whose arrival produced it ('timer' for timer)


# NamedTuple(...) goes through a Python-level __new__; tuple.__new__ builds the same object in
# half the time (the node makes one per input, the replay one per message).
new_stream_sample = partial(tuple.__new__, StreamSample)
_new_paired_sample = partial(tuple.__new__, PairedSample)


def stream_joints(stream: str) -> Tuple[str, ...]:
    """The joint names a stream must carry."""
    return MOTOR_JOINTS if stream == 'motor' else ENCODER_JOINTS


_NAME_PLANS: Dict[tuple, object] = {}


def _name_plan(stream, names, joint_names):
    """Where each expected joint sits in ``names``, or a Rejection; cached per name list
    (a driver sends the same names in every message)."""
    key = (stream, names, tuple(sorted(joint_names.items())) if joint_names else None)
    plan = _NAME_PLANS.get(key)
    if plan is not None:
        return plan
    expected = stream_joints(stream)
    wire = [joint_names.get(j, j) if joint_names else j for j in expected]
    index = {}
    plan = None
    for i, n in enumerate(names):
        if n in index:
            plan = Rejection(DUPLICATE_JOINT, f'joint {n!r} appears twice')
            break
        index[n] = i
    if plan is None:
        missing = [w for w in wire if w not in index]
        if missing:
            plan = Rejection(MISSING_JOINT, f'missing joint(s) {", ".join(missing)}')
        else:
            plan = (tuple(index[w] for w in wire), tuple(wire),
                    (UNKNOWN_JOINT,) if len(index) > len(wire) else ())
    if len(_NAME_PLANS) < 4096:   # bounded: fuzzed names must not grow it without end
        _NAME_PLANS[key] = plan
    return plan


def validate_sample(geometry: ConsoleGeometry, stream: str, stamp_ns: int, names: Sequence[str],
                    positions: Sequence[float], joint_names: Optional[Dict[str, str]] = None):
    """A StreamSample, or a Rejection naming what is wrong.

    ``joint_names`` maps the model's joint names to the names the driver uses (identity by
    default). Matching is by name: any order, extra joints ignored (and noted).
    """
    if len(names) != len(positions):
        return Rejection(LENGTH_MISMATCH, f'{len(names)} names but {len(positions)} positions')
    if stamp_ns <= 0:
        return Rejection(ZERO_STAMP, 'header.stamp is zero (driver did not stamp the sample)')
    plan = _name_plan(stream, tuple(names), joint_names)
    if isinstance(plan, Rejection):
        return plan
    where, wire, notes = plan
    table = geometry.motor_transmissions if stream == 'motor' else \
        geometry.encoder_transmissions
    joints = []
    for j, w, i in zip(stream_joints(stream), wire, where):
        raw = float(positions[i])
        if not math.isfinite(raw):
            return Rejection(NON_FINITE, f'{w} = {raw!r}')
        joints.append(table[j].to_joint(raw))
    return new_stream_sample((stream, int(stamp_ns), tuple(joints), notes))


def validate_samples(geometry: ConsoleGeometry, stream: str, stamps_ns, names: Sequence[str],
                     positions, joint_names: Optional[Dict[str, str]] = None):
    """:func:`validate_sample` for many samples that share one name list (a recording):
    the same rules, in the same order, vectorised. ``positions`` is (N, len(names)).

    Returns (joints (N, n_joints) [rad], reasons: list of None or a Rejection, notes).
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    pos = np.asarray(positions, dtype=float).reshape(len(stamps), -1)
    n = len(stamps)
    expected = stream_joints(stream)
    reasons = [None] * n
    joints = np.full((n, len(expected)), np.nan)
    if pos.shape[1] != len(names):
        return joints, [Rejection(LENGTH_MISMATCH, f'{len(names)} names but {pos.shape[1]} '
                                                   f'positions')] * n, ()
    zero = np.flatnonzero(stamps <= 0)
    zero_stamp = Rejection(ZERO_STAMP, 'header.stamp is zero (driver did not stamp the '
                                       'sample)')
    plan = _name_plan(stream, tuple(names), joint_names)
    if isinstance(plan, Rejection):
        zero_set = set(zero.tolist())
        return joints, [zero_stamp if i in zero_set else plan for i in range(n)], ()
    where, wire, notes = plan
    raw = pos[:, list(where)]
    table = geometry.motor_transmissions if stream == 'motor' else \
        geometry.encoder_transmissions
    for k, j in enumerate(expected):
        joints[:, k] = table[j].to_joint(raw[:, k])
    bad = ~np.isfinite(raw)
    for i in np.flatnonzero(bad.any(axis=1)):
        k = int(np.argmax(bad[i]))
        reasons[i] = Rejection(NON_FINITE, f'{wire[k]} = {float(raw[i, k])!r}')
    for i in zero:
        reasons[i] = zero_stamp
    return joints, reasons, notes


@dataclass
class HandlePairer:
    """Latest valid sample of each stream of one handle, and the pairing rule.

    ``offer(sample)`` stores a validated sample and returns a PairedSample when the policy
    says to compute now, a Rejection (stamp backwards or skew too large), or None (waiting
    for the other stream, or the policy does not trigger on this stream).
    """

    policy: str = 'on_any'
    max_skew_ns: int = 20_000_000
    # A stamp this far behind the stream's last one is a driver restart or a clock reset,
    # not a late sample: both streams start afresh (noted as STAMP_RESET) instead of every
    # later sample being rejected until the clock catches up with the old one.
    reset_after_ns: int = 1_000_000_000
    latest: Dict[str, Optional[StreamSample]] = field(
        default_factory=lambda: {'motor': None, 'encoder': None})
    last_paired_stamp_ns: int = 0
    resets: int = 0

    def __post_init__(self):
        if self.policy not in POLICIES:
            raise ValueError(f'pairing policy must be one of {POLICIES}, got {self.policy!r}')
        if self.max_skew_ns < 0:
            raise ValueError('max_skew_ns must be >= 0')
        # The streams whose arrival triggers a computation under this policy.
        self._triggers = {'on_any': STREAMS, 'on_motor': ('motor',),
                          'on_encoder': ('encoder',), 'timer': ()}[self.policy]

    def offer(self, sample: StreamSample):
        """Store a sample of its stream; maybe pair (see the class doc)."""
        latest, stream = self.latest, sample.stream
        previous = latest[stream]
        if previous is not None and sample.stamp_ns <= previous.stamp_ns:
            if previous.stamp_ns - sample.stamp_ns <= self.reset_after_ns:
                return Rejection(STAMP_BACKWARDS,
                                 f'{stream} stamp {sample.stamp_ns} ns is not after '
                                 f'the previous {previous.stamp_ns} ns')
            latest['motor'] = latest['encoder'] = None
            self.last_paired_stamp_ns = 0
            self.resets += 1
        latest[stream] = sample
        if stream not in self._triggers:
            return None
        return self.pair(stream)

    def pair(self, trigger: str = 'timer'):
        """Pair the latest samples now (the timer policy calls this)."""
        latest = self.latest
        motor, encoder = latest['motor'], latest['encoder']
        if motor is None or encoder is None:
            return None
        t_motor, t_encoder = motor.stamp_ns, encoder.stamp_ns
        skew = t_motor - t_encoder if t_motor > t_encoder else t_encoder - t_motor
        if skew > self.max_skew_ns:
            return Rejection(SKEW, f'motor and encoder samples are {skew / 1e6:.3f} ms apart '
                                   f'(max_skew {self.max_skew_ns / 1e6:.3f} ms)')
        stamp = t_motor if t_motor > t_encoder else t_encoder
        if trigger == 'timer' and stamp <= self.last_paired_stamp_ns:
            return None   # nothing new since the last tick
        self.last_paired_stamp_ns = stamp
        yaw, pitch, roll, gripper = encoder.joints
        return _new_paired_sample((stamp, motor.joints + (yaw, pitch, roll), gripper, skew,
                                   trigger))
