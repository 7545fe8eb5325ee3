"""
The node's rules for its inputs and its health, shared with the bag replay (pure; no rclpy).

Four rules, each written once, so that a recorded session replayed offline carries exactly
what the live node would have published:

- ``stamp_ns`` / ``check_stamp``: a builtin_interfaces/Time as integer nanoseconds, and which
  stamps are usable (nanosec < 1e9, sec that the output messages can carry, not zero).
- ``SampleValidator``: one driver sample (stamp, names, positions, and velocities and
  efforts when sent) -> a StreamSample of joint angles [rad] through the geometry's
  transmissions, or a Rejection naming the reason. Matching is by name (any order; joints of
  other handles or streams ignored), with names mapped per handle (``joint_names``).
- ``within_limits``: the arm's limits and the gripper's, together.
- ``SingularityHysteresis``: near-singular below ``enter``, no longer above ``leave``, on the
  index the node is configured with.
- ``HandleHealth`` / ``classify_health``: counters of one handle and its health judged over
  the last diagnostics window (a handle returns to OK once its rejections stop).
"""

from collections import Counter
from functools import partial
import math
from typing import Callable, Dict, Mapping, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from sinaflex_master_kinematics.core.dexterity import INDEX_FIELDS
from sinaflex_master_kinematics.core.geometry import (ENCODER_JOINTS, MOTOR_JOINTS,
                                                      ConsoleGeometry)

NS_PER_S = 1_000_000_000
# builtin_interfaces/Time.sec is an int32: the largest stamp an output can carry.
SEC_MIN, SEC_MAX = -2 ** 31, 2 ** 31 - 1
# A JointState with more joints than this is rejected before its names are looked at (a
# console has 7 a handle; a whole robot's joint_states a few dozen).
MAX_JOINTS = 1000
# Bytes of joint names the per-stream cache of name lists may hold (a driver sends one list;
# fuzzed input many: beyond this the lists are still matched, just not remembered).
NAME_CACHE_BYTES = 1 << 20

# Rejection reasons of validation (keys of the diagnostics' counters, 'rejected_' + reason).
TOO_MANY_JOINTS = 'too_many_joints'
LENGTH_MISMATCH = 'length_mismatch'
INVALID_STAMP = 'invalid_stamp'
ZERO_STAMP = 'zero_stamp'
DUPLICATE_JOINT = 'duplicate_joint_name'
MISSING_JOINT = 'missing_joint'
NON_FINITE = 'non_finite_position'
MALFORMED = 'malformed'
NON_FINITE_OUTPUT = 'non_finite_output'
STAMP_BACKWARDS = 'stamp_backwards'      # pairing's (core.pairing)
SKEW = 'skew_too_large'                  # pairing's
REJECTION_REASONS = (TOO_MANY_JOINTS, LENGTH_MISMATCH, INVALID_STAMP, ZERO_STAMP,
                     DUPLICATE_JOINT, MISSING_JOINT, NON_FINITE, STAMP_BACKWARDS, SKEW,
                     MALFORMED, NON_FINITE_OUTPUT)
# Noted, not rejected: the sample is used.
UNKNOWN_JOINT = 'unknown_joint_ignored'
OUT_OF_LIMITS = 'out_of_limits'
STAMP_RESET = 'stamp_reset'              # pairing's
NOTE_REASONS = (UNKNOWN_JOINT, OUT_OF_LIMITS, STAMP_RESET)

STREAM_JOINTS = {'motor': MOTOR_JOINTS, 'encoder': ENCODER_JOINTS}


class Rejection(NamedTuple):
    """Why a sample was not used, with a human-readable detail."""

    reason: str
    detail: str


class StreamSample(NamedTuple):
    """
    A validated sample of one stream: joint values after the transmission.

    NamedTuples, not dataclasses: the node makes thousands a second, the replay millions.
    """

    stream: str
    stamp_ns: int
    joints: Tuple[float, ...]      # [rad] motor: theta1..3; encoder: yaw, pitch, roll, gripper
    notes: Tuple[str, ...] = ()    # UNKNOWN_JOINT when extra names were ignored
    velocities: Tuple[float, ...] = ()   # [rad/s] as joints, or () when not sent
    efforts: Tuple[float, ...] = ()      # [N m] as joints, or () when not sent


# NamedTuple(...) goes through a Python-level __new__; tuple.__new__ builds the same object in
# half the time. Give it all six fields.
new_stream_sample = partial(tuple.__new__, StreamSample)


def stamp_ns(sec, nanosec):
    """Return sec * 1e9 + nanosec: a stamp in integer nanoseconds (ints or int64 arrays)."""
    return sec * NS_PER_S + nanosec


def check_stamp(sec: int, nanosec: int) -> Optional[Rejection]:
    """Return None for a usable stamp, else the Rejection (invalid or zero)."""
    if not 0 <= nanosec < NS_PER_S or not 0 <= sec <= SEC_MAX:
        return Rejection(INVALID_STAMP, f'stamp sec {sec} nanosec {nanosec} is not a time '
                                        f'(nanosec must be < 1e9, sec in 0..{SEC_MAX})')
    if sec == 0 and nanosec == 0:
        return Rejection(ZERO_STAMP, 'header.stamp is zero (driver did not stamp the sample)')
    return None


class _Plan(NamedTuple):
    where: Tuple[int, ...]       # index in the message of each expected joint
    wire: Tuple[str, ...]        # the names the driver uses for them
    notes: Tuple[str, ...]
    terms: Tuple[Tuple[float, float, int], ...]    # (scale, offset, where) of each joint
    effort_terms: Tuple[Tuple[float, int], ...]     # (effort scale, where) of each joint


class SampleValidator:
    """
    Validate the samples of one stream ('motor' or 'encoder') of one handle.

    ``joint_names`` maps the model's joint names (theta1, ..., gripper) to the names the
    driver sends (identity for any joint not in it). ``note_unknown``: note a message that
    carries joints other than this stream's (off when one /joint_states carries everything).
    """

    def __init__(self, geometry: ConsoleGeometry, stream: str,
                 joint_names: Optional[Mapping[str, str]] = None, note_unknown: bool = True,
                 max_joints: int = MAX_JOINTS, cache_bytes: int = NAME_CACHE_BYTES):
        if stream not in STREAM_JOINTS:
            raise ValueError(f'stream must be motor or encoder, got {stream!r}')
        self.stream = stream
        self.joints = STREAM_JOINTS[stream]
        names = dict(joint_names or {})
        self.wire = tuple(names.get(j, j) for j in self.joints)
        table = geometry.motor_transmissions if stream == 'motor' else \
            geometry.encoder_transmissions
        # joint = sign * (raw - offset) / ratio; velocity scales alike; effort by power.
        self._scales = tuple(table[j].sign / table[j].ratio for j in self.joints)
        self._offsets = tuple(table[j].zero_offset_rad for j in self.joints)
        self._effort_scales = tuple(table[j].sign * table[j].ratio for j in self.joints)
        self.note_unknown = note_unknown
        self.max_joints = max_joints
        self.cache_bytes = cache_bytes
        self._plans: Dict[tuple, object] = {}
        self._cached_bytes = 0
        # The last name list and its plan: a driver sends the same list every time, and the
        # node's reader then passes the very same tuple (no hashing of the names).
        self._last_names, self._last_plan = None, None

    def plan(self, names: tuple):
        """Return where each expected joint sits in ``names`` (a _Plan), or a Rejection."""
        if names is self._last_names:
            return self._last_plan
        plan = self._plans.get(names)
        if plan is None:
            plan = self._new_plan(names)
        self._last_names, self._last_plan = names, plan
        return plan

    def _new_plan(self, names: tuple):
        plan = None
        index = {}
        for i, n in enumerate(names):
            if n in index:
                plan = Rejection(DUPLICATE_JOINT, f'joint {n[:64]!r} appears twice')
                break
            index[n] = i
        if plan is None:
            missing = [w for w in self.wire if w not in index]
            if missing:
                plan = Rejection(MISSING_JOINT, f'missing joint(s) {", ".join(missing)}')
            else:
                extra = self.note_unknown and len(index) > len(self.wire)
                where = tuple(index[w] for w in self.wire)
                plan = _Plan(where, self.wire, (UNKNOWN_JOINT,) if extra else (),
                             tuple(zip(self._scales, self._offsets, where)),
                             tuple(zip(self._effort_scales, where)))
        size = 64 + sum(len(n) + 56 for n in names)
        if self._cached_bytes + size <= self.cache_bytes:
            self._plans[names] = plan
            self._cached_bytes += size
        return plan

    def check(self, sec: int, nanosec: int, names: Sequence[str], positions: Sequence[float],
              velocities: Sequence[float] = (), efforts: Sequence[float] = ()):
        """
        Return a StreamSample of joint values, or a Rejection naming what is wrong.

        Checked in this order: joint count, lengths, stamp, names, finiteness (of the raw
        value and of the joint value after the transmission, which can overflow).
        Velocities and efforts are taken when the driver sent one per name.
        """
        n, m = len(names), len(positions)
        if n != m or n > self.max_joints:
            if n > self.max_joints or m > self.max_joints:
                return Rejection(TOO_MANY_JOINTS, f'{max(n, m)} joints (more than '
                                                  f'{self.max_joints})')
            return Rejection(LENGTH_MISMATCH, f'{n} names but {m} positions')
        if not (0 < sec <= SEC_MAX and 0 <= nanosec < NS_PER_S):   # a usual stamp, at a glance
            bad = check_stamp(sec, nanosec)                         # else the rule, and why
            if bad is not None:
                return bad
        plan = self.plan(names if type(names) is tuple else tuple(names))
        if type(plan) is Rejection:
            return plan
        # The same float operations as check_block's.
        joints = tuple([k * (positions[i] - o) for k, o, i in plan.terms])
        if not all(map(math.isfinite, joints)):
            k = [math.isfinite(v) for v in joints].index(False)
            return Rejection(NON_FINITE, f'{plan.wire[k]} = {positions[plan.where[k]]!r} '
                                         f'(joint value {joints[k]!r})')
        rates = torques = ()
        if velocities and len(velocities) == n:
            rates = tuple([k * velocities[i] for k, _, i in plan.terms])
            if not all(map(math.isfinite, rates)):
                rates = ()
        if efforts and len(efforts) == n:
            torques = tuple([k * efforts[i] for k, i in plan.effort_terms])
            if not all(map(math.isfinite, torques)):
                torques = ()
        return new_stream_sample((self.stream, stamp_ns(sec, nanosec), joints, plan.notes,
                                  rates, torques))

    def check_block(self, stamps_ns, names: Sequence[str], positions):
        """
        Return ``check`` of every row of a block of samples that share one name list.

        For the replay's millions of samples: (joints (N, k) [rad], NaN where rejected;
        reasons, None or a Rejection per row; the accepted rows' notes). The rows that pass
        the bulk tests (stamp, finiteness) get the transmission as ``check`` computes it, in
        the same float operations; every other row is decided by ``check`` itself, so each
        Rejection is ``check``'s own (test_pairing compares the two routes).
        """
        stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        n_rows = stamps.size
        names = tuple(names)
        pos = np.asarray(positions, dtype=float)
        pos = pos.reshape(n_rows, -1) if n_rows else pos.reshape(0, pos.size)
        joints = np.full((n_rows, len(self.joints)), np.nan)
        reasons = [None] * n_rows
        plan = self.plan(names) if len(names) <= self.max_joints and \
            pos.shape[1] == len(names) else None
        if type(plan) is _Plan:
            # divmod's sec: nanosec is then always in range; a zero stamp is stamps == 0.
            sec = stamps // NS_PER_S
            values = np.asarray(self._scales) * (pos[:, list(plan.where)]
                                                 - np.asarray(self._offsets))
            good = (sec >= 0) & (sec <= SEC_MAX) & (stamps != 0) & \
                np.isfinite(values).all(axis=1)
            joints[good] = values[good]
            undecided = np.flatnonzero(~good).tolist()
        else:
            undecided = range(n_rows)
        for i in undecided:
            sec, nanosec = divmod(int(stamps[i]), NS_PER_S)
            out = self.check(sec, nanosec, names, pos[i].tolist())
            if type(out) is Rejection:
                reasons[i] = out
            else:
                joints[i] = out.joints
        return joints, reasons, plan.notes if type(plan) is _Plan else ()


def within_limits(geometry: ConsoleGeometry, arm_within_limits, gripper_rad):
    """Return the arm's limit check combined with the gripper's (floats or arrays alike)."""
    return limits_check(geometry)(arm_within_limits, gripper_rad)


def limits_check(geometry: ConsoleGeometry) -> Callable:
    """Return :func:`within_limits` of one geometry: (arm_within_limits, gripper_rad)."""
    lo, hi = geometry.joint_limits_rad['gripper']

    def check(arm_within_limits, gripper_rad):
        return arm_within_limits & (lo <= gripper_rad) & (gripper_rad <= hi)
    return check


# The singularity index a node may watch -> its field in the core's DexterityIndices.
SINGULARITY_INDICES = {'manipulability': 'manipulability',
                       'translational': 'translational_inverse_condition',
                       'rotational': 'rotational_inverse_condition'}
ENTERED, LEFT = 'entered', 'left'


class SingularityHysteresis:
    """
    Near-singular when the watched index drops below ``enter``; clear once above ``leave``.

    ``index`` is one of SINGULARITY_INDICES (translational by default: the inverse condition
    number of the translational rows of the EE Jacobian). The gap between the thresholds
    keeps a handle resting near one of them from flapping.
    """

    def __init__(self, index: str = 'translational', enter: float = 0.10,
                 leave: float = 0.15, near_singular: bool = False):
        if index not in SINGULARITY_INDICES:
            raise ValueError(f'singularity index must be one of '
                             f'{tuple(SINGULARITY_INDICES)}, got {index!r}')
        if not leave > enter:
            raise ValueError(f'the leave threshold ({leave}) must be greater than the '
                             f'enter threshold ({enter})')
        self.index, self.field = index, SINGULARITY_INDICES[index]
        # Where the index sits in the core's index values (dexterity.INDEX_FIELDS order).
        self.position = INDEX_FIELDS.index(self.field)
        self.enter, self.leave = float(enter), float(leave)
        self.near_singular = near_singular

    def value(self, indices) -> float:
        """Return the watched index of a DexterityIndices."""
        return float(getattr(indices, self.field))

    def update(self, value: float) -> Optional[str]:
        """Take the next value of the index; return ENTERED, LEFT or None (no change)."""
        if not self.near_singular and value < self.enter:
            self.near_singular = True
            return ENTERED
        if self.near_singular and value > self.leave:
            self.near_singular = False
            return LEFT
        return None

    def run(self, values) -> list:
        """Return the state after each value of a series (the replay's use)."""
        out = []
        for v in values:
            self.update(float(v))
            out.append(self.near_singular)
        return out


# Levels as diagnostic_msgs/DiagnosticStatus numbers them.
OK, WARN, ERROR = 0, 1, 2


class WindowCounts(NamedTuple):
    """What one handle did during one diagnostics window."""

    received: Counter        # per stream
    rejected: Counter        # per reason
    noted: Counter           # per note
    published: int


class HandleHealth:
    """
    Counters of one handle: cumulative, and since the last diagnostics window closed.

    The node counts with ``receive``, ``reject``, ``note`` and ``publish``; every
    diagnostics period it calls ``close_window`` and judges the handle with
    :func:`classify_health` over that window's counts.
    """

    def __init__(self):
        self.received, self.rejected, self.noted = Counter(), Counter(), Counter()
        self.published = 0
        self._mark = WindowCounts(Counter(), Counter(), Counter(), 0)

    def window(self) -> WindowCounts:
        """Return the counts since the last window closed."""
        m = self._mark
        return WindowCounts(self.received - m.received, self.rejected - m.rejected,
                            self.noted - m.noted, self.published - m.published)

    def close_window(self) -> WindowCounts:
        """Return the counts of the window now ending, and start the next one."""
        counts = self.window()
        self._mark = WindowCounts(Counter(self.received), Counter(self.rejected),
                                  Counter(self.noted), self.published)
        return counts


def classify_health(window: WindowCounts, published_total: int, stale: bool,
                    near_singular: bool, out_of_limits: bool,
                    stamp_offset_s: Optional[float] = None) -> Tuple[int, str]:
    """
    Return (level, message) of one handle over the last window.

    ERROR when a driver is silent, or when nothing was ever published and this window's
    inputs were all rejected; WARN while waiting for the first pair, near a singularity,
    out of limits, with stamps more than 1 s off this clock, or with rejections in this
    window; else OK.
    """
    if stale:
        return ERROR, 'stale: a driver is silent'
    rejected = sum(window.rejected.values())
    if published_total == 0:
        if rejected:
            return ERROR, f'no output: all {rejected} inputs of the last window rejected'
        return WARN, 'waiting for both motor and encoder samples'
    problems = []
    if near_singular:
        problems.append('near singularity')
    if out_of_limits:
        problems.append('joints out of limits')
    if stamp_offset_s is not None and abs(stamp_offset_s) > 1.0:
        problems.append('input stamps more than 1 s off this clock (clocks not in sync?)')
    if rejected:
        problems.append('rejected in the last window: ' + ', '.join(
            f'{k} {v}' for k, v in sorted(window.rejected.items())))
    return (WARN, '; '.join(problems)) if problems else (OK, 'ok')
