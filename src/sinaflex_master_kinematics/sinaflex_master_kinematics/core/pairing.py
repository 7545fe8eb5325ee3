"""
Pair the motor and encoder samples of one handle into configurations (pure; no rclpy).

One implementation serves the live node and the bag replay, so that a recorded session is
recomputed exactly as it was computed live. The samples come validated from
``core.monitor.SampleValidator``.

Policies (``HandlePairer.policy``):

- ``cycle`` (the node's default): one output per driver cycle. A sample waits for the other
  stream's sample of the same cycle (stamps within ``max_skew_ns``) and the two are paired once. A
  sample whose partner does not come (the other stream missed the cycle, or is silent) is
  paired with the other stream's latest sample when its own stream's next sample arrives,
  or when ``expire(now_ns)`` finds it older than ``timeout_ns`` (the node calls that from a
  timer), subject to the same skew rule.
- ``on_any``: every new sample is paired with the other stream's latest (two outputs a cycle,
  one of them pairing a fresh sample with a stale one).
- ``on_motor`` / ``on_encoder``: only that stream's arrival computes.
- ``timer``: ``pair()`` at a fixed rate pairs the latest of both.
"""

from dataclasses import dataclass, field
from functools import partial
from typing import Dict, NamedTuple, Optional, Tuple

from sinaflex_master_kinematics.core.monitor import (SKEW, STAMP_BACKWARDS, STREAM_JOINTS,
                                                     Rejection, SampleValidator, StreamSample,
                                                     new_stream_sample)

STREAMS = ('motor', 'encoder')
POLICIES = ('cycle', 'on_any', 'on_motor', 'on_encoder', 'timer')
_OTHER = {'motor': 'encoder', 'encoder': 'motor'}

__all__ = ['HandlePairer', 'PairedSample', 'POLICIES', 'Rejection', 'StreamSample',
           'new_stream_sample', 'stream_joints', 'validate_sample', 'validate_samples']


class PairedSample(NamedTuple):
    """A configuration ready for the kinematics."""

    stamp_ns: int                  # the newer of the two samples' stamps
    q: Tuple[float, ...]           # theta1 theta2 theta3 yaw pitch roll [rad]
    gripper_rad: float
    skew_ns: int                   # |motor stamp - encoder stamp|
    trigger: str                   # what produced it: a stream, 'timeout', or 'timer'
    qd: Tuple[float, ...] = ()     # joint velocities [rad/s] as q, () unless both streams sent
    effort: Tuple[float, ...] = ()  # joint efforts as q, () unless both streams sent


_new_paired_sample = partial(tuple.__new__, PairedSample)


def stream_joints(stream: str) -> Tuple[str, ...]:
    """Return the model's joint names a stream carries."""
    return STREAM_JOINTS[stream]


def validate_sample(geometry, stream, stamp, names, positions, joint_names=None):
    """Validate one sample (stamp [ns]) with a fresh :class:`SampleValidator`."""
    sec, nanosec = divmod(int(stamp), 1_000_000_000)
    return SampleValidator(geometry, stream, joint_names).check(sec, nanosec, names,
                                                                positions)


def validate_samples(geometry, stream, stamps_ns, names, positions, joint_names=None):
    """
    Validate a block of samples that share one name list (``SampleValidator.check_block``).

    Returns (joints (N, k), reasons: None or a Rejection each, notes).
    """
    return SampleValidator(geometry, stream, joint_names).check_block(stamps_ns, names,
                                                                      positions)


@dataclass
class HandlePairer:
    """
    The pairing rule of one handle (see the module doc for the policies).

    ``offer(sample, now_ns)`` stores a validated sample and returns a PairedSample when the
    policy says to compute now, a Rejection (stamp backwards or skew too large), or None.
    ``now_ns`` is the caller's clock (the node: monotonic time; the replay: log time), used
    only for the cycle policy's timeout.
    """

    policy: str = 'on_any'
    max_skew_ns: int = 20_000_000
    # A stamp this far behind the stream's last one is a driver restart or a clock reset,
    # not a late sample: both streams start afresh (noted as STAMP_RESET) instead of every
    # later sample being rejected until the clock catches up with the old one.
    reset_after_ns: int = 1_000_000_000
    timeout_ns: int = 5_000_000
    latest: Dict[str, Optional[StreamSample]] = field(
        default_factory=lambda: {'motor': None, 'encoder': None})
    last_paired_stamp_ns: int = 0
    resets: int = 0
    pending: Optional[StreamSample] = None     # cycle: the sample waiting for its partner
    pending_since_ns: int = 0

    def __post_init__(self):
        if self.policy not in POLICIES:
            raise ValueError(f'pairing policy must be one of {POLICIES}, got {self.policy!r}')
        if self.max_skew_ns < 0:
            raise ValueError('max_skew_ns must be >= 0')
        # The streams whose arrival triggers a computation under the latest-pairs policies.
        self._triggers = {'on_any': STREAMS, 'on_motor': ('motor',), 'cycle': (),
                          'on_encoder': ('encoder',), 'timer': ()}[self.policy]
        self._cycle = self.policy == 'cycle'

    def offer(self, sample: StreamSample, now_ns: int = 0):
        """Store a sample of its stream; maybe pair (see the class doc)."""
        latest, stream = self.latest, sample.stream
        previous = latest[stream]
        if previous is not None and sample.stamp_ns <= previous.stamp_ns:
            if previous.stamp_ns - sample.stamp_ns <= self.reset_after_ns:
                return Rejection(STAMP_BACKWARDS,
                                 f'{stream} stamp {sample.stamp_ns} ns is not after '
                                 f'the previous {previous.stamp_ns} ns')
            latest['motor'] = latest['encoder'] = previous = None
            self.pending = None
            self.last_paired_stamp_ns = 0
            self.resets += 1
        latest[stream] = sample
        if self._cycle:
            return self._offer_cycle(sample, previous, now_ns)
        if stream not in self._triggers:
            return None
        return self.pair(stream)

    def _offer_cycle(self, sample, before, now_ns):
        # before: this stream's sample before this one (None after a reset).
        waiting = self.pending
        if waiting is not None and waiting.stream != sample.stream and \
                abs(sample.stamp_ns - waiting.stamp_ns) <= self.max_skew_ns:
            self.pending = None
            return self._pair(waiting, sample, sample.stream)
        self.pending, self.pending_since_ns = sample, now_ns
        if waiting is None:
            return None
        # The waiting sample's partner did not come: pair it with the other stream's latest
        # sample before this one (for a waiting sample of the other stream, that is this
        # stream's previous sample).
        partner = before if waiting.stream != sample.stream else \
            self.latest[_OTHER[waiting.stream]]
        return None if partner is None else self._pair(waiting, partner, 'timeout')

    def expire(self, now_ns: int):
        """Pair a sample that has waited longer than ``timeout_ns`` (cycle policy)."""
        waiting = self.pending
        if waiting is None or now_ns - self.pending_since_ns <= self.timeout_ns:
            return None
        self.pending = None
        partner = self.latest[_OTHER[waiting.stream]]
        return None if partner is None else self._pair(waiting, partner, 'timeout')

    def pair(self, trigger: str = 'timer'):
        """Pair the latest samples now (the timer and latest-pairs policies)."""
        motor, encoder = self.latest['motor'], self.latest['encoder']
        if motor is None or encoder is None:
            return None
        if trigger == 'timer' and max(motor.stamp_ns, encoder.stamp_ns) <= \
                self.last_paired_stamp_ns:
            return None   # nothing new since the last tick
        return self._pair(motor, encoder, trigger)

    def _pair(self, a, b, trigger):
        motor, encoder = (a, b) if a.stream == 'motor' else (b, a)
        t_motor, t_encoder = motor.stamp_ns, encoder.stamp_ns
        skew = t_motor - t_encoder if t_motor > t_encoder else t_encoder - t_motor
        if skew > self.max_skew_ns:
            return Rejection(SKEW, f'motor and encoder samples are {skew / 1e6:.3f} ms apart '
                                   f'(max_skew {self.max_skew_ns / 1e6:.3f} ms)')
        stamp = t_motor if t_motor > t_encoder else t_encoder
        self.last_paired_stamp_ns = stamp
        yaw, pitch, roll, gripper = encoder.joints
        qd = motor.velocities + encoder.velocities[:3] \
            if motor.velocities and encoder.velocities else ()
        effort = motor.efforts + encoder.efforts[:3] if motor.efforts and encoder.efforts \
            else ()
        return _new_paired_sample((stamp, motor.joints + (yaw, pitch, roll), gripper, skew,
                                   trigger, qd, effort))
