"""
sensor_msgs/msg/JointState payloads of a bag, decoded in bulk with numpy.

Messages of one topic share their layout byte for byte, except the stamp and the numbers, so
a block of equal-length payloads is decoded as one (k, L) uint8 array: the first row in full
(the template, by the wire decoder), the stamps and positions of every row that matches it as
array views. The schema must be exactly sensor_msgs/msg/JointState (matched by name and
field layout, whatever the writer's comments or dependency order).
"""

from dataclasses import dataclass
import re
from typing import List

import numpy as np

from sinaflex_master_kinematics.core.monitor import NS_PER_S, stamp_ns
from sinaflex_master_kinematics.wire.joint_state_cdr import decode_joint_state

JOINT_STATE = 'sensor_msgs/msg/JointState'
NOT_A_TIME_NS = -1      # a stamp whose nanosec is 1e9 or more: negative, so never a time
JOINT_STATE_FIELDS = [('std_msgs/Header', 'header'), ('string[]', 'name'),
                      ('float64[]', 'position'), ('float64[]', 'velocity'),
                      ('float64[]', 'effort')]


def wire_stamp_ns(sec, nanosec):
    """
    Return header.stamp (sec, nanosec) as integer nanoseconds, negative if it is not a time.

    The node rejects nanosec >= 1e9 as INVALID_STAMP, but sec * 1e9 + nanosec would merge it
    into a valid-looking time (sec - 1 and nanosec + 1e9 are the same nanoseconds): such a
    stamp becomes NOT_A_TIME_NS, which check and check_block reject as INVALID_STAMP too (as
    they do any negative stamp). Ints or int64 arrays alike.
    """
    if isinstance(nanosec, np.ndarray):
        return np.where(nanosec < NS_PER_S, stamp_ns(sec, nanosec), NOT_A_TIME_NS)
    return stamp_ns(sec, nanosec) if nanosec < NS_PER_S else NOT_A_TIME_NS


def top_level_fields(schema_text: str):
    """(type, name) of the main message's fields, ignoring comments and constants."""
    main = re.split(r'^={10,}\s*$', schema_text, flags=re.M)[0]
    out = []
    for line in main.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line or '=' in line:      # blank, comment or constant
            continue
        parts = line.split()
        if len(parts) >= 2:
            t = parts[0]
            if t == 'Header':
                t = 'std_msgs/Header'
            out.append((t.replace('/msg/', '/'), parts[1]))
    return out


def is_exact_joint_state(schema) -> bool:
    """
    Tell whether a schema is sensor_msgs/msg/JointState with the standard field layout.

    Then the fixed CDR layout applies, whatever the writer's comments or dependency order.
    """
    if schema.name != JOINT_STATE or schema.encoding != 'ros2msg':
        return False
    try:
        return top_level_fields(schema.data.decode('utf-8')) == JOINT_STATE_FIELDS
    except UnicodeDecodeError:
        return False


@dataclass
class JointStateBatch:
    """Decoded JointStates of one topic (row i = i-th message in file order)."""

    log_time_ns: np.ndarray
    stamp_ns: np.ndarray
    names: List[tuple]             # per message
    positions: List[np.ndarray]    # per message (lengths may differ)
    malformed: List[str]           # per message: '' or the reason


def decode_joint_state_rows(rows):
    """
    Decode equal-length JointState payloads given as the rows of a (k, L) uint8 array.

    The first row is decoded in full (the template); every row whose structural bytes (lengths,
    counts, names; not padding or slack) equal the template's shares its names and layout, and
    its stamp and positions are read for all rows at once. Returns (match (k,), stamp_ns (k,),
    names or None, positions (k, n)); rows with match False need decode_joint_state one by one.
    """
    k, length = rows.shape
    none = (np.zeros(k, dtype=bool), np.zeros(k, dtype=np.int64), None, np.zeros((k, 0)))
    try:
        tmpl = decode_joint_state(rows[0].tobytes())
    except ValueError:
        return none
    if not tmpl['little_endian']:
        return none
    fixed = np.zeros(length, dtype=bool)
    for a, b in tmpl['content']:
        fixed[a:b] = True
    match = (rows[:, fixed] == rows[0, fixed]).all(axis=1)
    st = np.ascontiguousarray(rows[:, 4:12]).view('<i4')
    stamps = wire_stamp_ns(st[:, 0].astype(np.int64), st[:, 1].view('<u4').astype(np.int64))
    off, n = tmpl['offsets'][0]
    positions = np.ascontiguousarray(rows[:, off:off + 8 * n]).view('<f8').astype(float)
    return match, stamps, tuple(tmpl['name']), positions


def decode_joint_states_bulk(payloads, log_times):
    """
    Decode many JointState payloads.

    numpy over rows that share the first one's template.

    Rows of the same length whose bytes outside the stamp and the float arrays equal the
    template's are read as 2-D array views; the others one by one (decode_joint_state).
    """
    n = len(payloads)
    stamps = np.zeros(n, dtype=np.int64)
    names: List[tuple] = [()] * n
    positions: List[np.ndarray] = [np.zeros(0)] * n
    malformed = [''] * n
    lengths = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=n)
    done = np.zeros(n, dtype=bool)
    for length in np.unique(lengths):
        rows = np.flatnonzero(lengths == length)
        if len(rows) < 8:
            continue
        arr = np.frombuffer(b''.join(payloads[i] for i in rows), dtype=np.uint8).reshape(
            len(rows), int(length))
        match, st, name, pos = decode_joint_state_rows(arr)
        good = rows[match]
        stamps[good] = st[match]
        for j, i in zip(np.flatnonzero(match), good):
            names[i] = name
            positions[i] = pos[j]
        done[good] = True
    for i in np.flatnonzero(~done):
        try:
            d = decode_joint_state(payloads[i])
        except ValueError as exc:
            malformed[i] = str(exc)
            continue
        stamps[i] = wire_stamp_ns(d['sec'], d['nanosec'])
        names[i] = tuple(d['name'])
        positions[i] = d['position']
    return JointStateBatch(np.asarray(log_times, dtype=np.int64), stamps, names, positions,
                           malformed)
