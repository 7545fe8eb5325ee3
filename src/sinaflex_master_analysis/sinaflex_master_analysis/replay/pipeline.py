"""
Replay a recorded session.

Pair motor and encoder samples per handle exactly as the live node does
(``sinaflex_master_kinematics.core.pairing``, the same code), then compute pose and indices of
every paired sample in batches.
"""

from array import array
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass, field
import gc
from itertools import chain, repeat
import os
from typing import Dict, List, Optional

import numpy as np


from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.kinematics import HandleModel
from sinaflex_master_kinematics.core.monitor import NON_FINITE_OUTPUT, stamp_ns, within_limits
from sinaflex_master_kinematics.core.pairing import (HandlePairer, PairedSample, Rejection,
                                                     new_stream_sample, stream_joints,
                                                     validate_samples)

from sinaflex_master_analysis.replay.options import bag_topic_key
from sinaflex_master_analysis.replay.workers import run_per_handle  # noqa: F401 (re-export)
from sinaflex_master_analysis.bag.joint_states import (JOINT_STATE, JointStateBatch,
                                                       decode_joint_state_rows,
                                                       decode_joint_states_bulk,
                                                       is_exact_joint_state, wire_stamp_ns)
from sinaflex_master_analysis.bag.layout import resolve_bag
from sinaflex_master_analysis.bag.mcap_read import MAX_CHUNK_BYTES, BagError, McapScan
from sinaflex_master_analysis.bag.record_walk import gather_rows

KINEMATICS_TYPE = 'sinaflex_master_msgs/msg/HandleKinematics'
FLUSH_EVERY = 65536     # payloads buffered per topic before they are decoded (bounded RAM)


class ReplayError(Exception):
    """A replay that cannot run (bad bag, no matching topics, mismatched schema)."""


@dataclass
class TopicData:
    """
    Decoded samples of one JointState topic, as blocks of messages that share a name list.

    A block is (seq, log_time_ns, stamp_ns, names, positions (k, n)); ``seq`` is each
    message's place in the topic's file order (malformed ones leave gaps).
    """

    topic: str
    blocks: List[tuple] = field(default_factory=list)
    delivered: int = 0              # messages handed over so far (the next seq)
    malformed: Counter = field(default_factory=Counter)
    decoded_by: Counter = field(default_factory=Counter)
    schema: object = None

    def add(self, seq, log_time_ns, stamp_ns, names, positions):
        """One block of decoded messages."""
        if len(seq):
            self.blocks.append((np.asarray(seq, np.int64), np.asarray(log_time_ns, np.int64),
                                np.asarray(stamp_ns, np.int64), tuple(names),
                                np.asarray(positions, float).reshape(len(seq), -1)))

    def in_file_order(self):
        """
        Return (order, log_time_ns) of all decoded messages.

        ``order`` sorts the blocks' concatenated rows into file order; the log times are in
        that order.
        """
        if not self.blocks:
            z = np.zeros(0, np.int64)
            return z, z
        order = np.argsort(np.concatenate([b[0] for b in self.blocks]), kind='stable')
        return order, np.concatenate([b[1] for b in self.blocks])[order]

    def log_time_span(self):
        """
        Return (first in file order, earliest, latest) log time [ns], or None.

        From the blocks, without sorting them; None when there is no message.
        """
        if not self.blocks:
            return None
        seq, lt = min(self.blocks, key=lambda b: b[0].min())[:2]
        return (int(lt[seq.argmin()]), min(int(b[1].min()) for b in self.blocks),
                max(int(b[1].max()) for b in self.blocks))


@dataclass
class HandleReplay:
    """Everything computed for one handle."""

    handle: str
    t_ns: np.ndarray                 # stamps of the paired samples
    q: np.ndarray                    # (N, 6)
    gripper: np.ndarray
    skew_ns: np.ndarray
    p_ee_m: np.ndarray
    p_rcm_m: np.ndarray
    indices: Dict[str, np.ndarray]
    within_limits: np.ndarray
    rejected: Counter
    noted: Counter
    recorded_comparison: Optional[dict] = None


class _Collector:
    """Receives payloads from the scan, decodes them in bounded batches."""

    def __init__(self, wanted_topics, kinematics_topics):
        self.wanted = set(wanted_topics)
        self.kinematics_topics = set(kinematics_topics)
        self.data: Dict[str, TopicData] = {t: TopicData(t) for t in wanted_topics}
        self.buffers: Dict[str, tuple] = {t: ([], [], []) for t in wanted_topics}
        self.row_blocks: Dict[str, list] = {t: [] for t in wanted_topics}
        self.pending = Counter()
        self.kinematics: Dict[str, list] = {t: [] for t in kinematics_topics}
        self.schema_kind: Dict[str, str] = {}
        self.kinematics_schema: Dict[str, object] = {}
        self.scan = None

    def counts_by_key(self, counts):
        """Message counts per resolved topic name (a bag may spell a topic either way)."""
        out = Counter()
        for topic, n in counts.items():
            out[bag_topic_key(topic)] += n
        return out

    def wanted_channel(self, ch):
        """Decide whether a channel's payloads are needed (by its resolved topic name)."""
        key = bag_topic_key(ch.topic)
        if key in self.kinematics_topics:
            schema = self.scan.schemas.get(ch.schema_id)
            if schema is not None and schema.name == KINEMATICS_TYPE:
                self.kinematics_schema[key] = schema
                return True
            return False
        if key not in self.wanted:
            return False
        schema = self.scan.schemas.get(ch.schema_id)
        if schema is None or schema.name != JOINT_STATE:
            found = schema.name if schema else f'no schema (id {ch.schema_id})'
            raise ReplayError(f'topic {ch.topic} carries {found}, expected {JOINT_STATE}')
        if ch.message_encoding != 'cdr':
            raise ReplayError(f'topic {ch.topic}: message encoding {ch.message_encoding!r}, '
                              f'expected cdr')
        self.schema_kind[key] = 'bulk' if is_exact_joint_state(schema) else 'library'
        self.data[key].schema = schema
        return True

    def on_message(self, ch, log_time, payload):
        """One wanted message (the one-by-one path)."""
        key = bag_topic_key(ch.topic)
        if key in self.kinematics:
            self.kinematics[key].append((log_time, bytes(payload)))
            return
        td = self.data[key]
        buf = self.buffers[key]
        buf[0].append(bytes(payload))
        buf[1].append(log_time)
        buf[2].append(td.delivered)
        td.delivered += 1
        self._pending(key, 1)

    def on_batch(self, ch, chunk, log_times, starts, ends):
        """
        Take the wanted messages of one chunk (McapScan's on_batch).

        Equal-length payloads are gathered into (k, L) arrays with no Python object per
        message.
        """
        key = bag_topic_key(ch.topic)
        if key in self.kinematics:
            for t, a, b in zip(log_times, starts, ends):
                self.kinematics[key].append((t, chunk[a:b].tobytes()))
            return
        td = self.data[key]
        starts = np.asarray(starts, np.int64)
        lengths = np.asarray(ends, np.int64) - starts
        log_times = np.asarray(log_times, np.int64)
        seq = td.delivered + np.arange(len(starts))
        td.delivered += len(starts)
        for length in np.unique(lengths).tolist():
            rows = np.flatnonzero(lengths == length)
            block = gather_rows(chunk, starts[rows], length)
            self.row_blocks[key].append((seq[rows], log_times[rows], block))
        self._pending(key, len(starts))

    def _pending(self, topic, n):
        self.pending[topic] += n
        if self.pending[topic] >= FLUSH_EVERY:
            self.flush(topic)

    def flush(self, topic):
        """Decode what is buffered for a topic (bounded RAM: every FLUSH_EVERY messages)."""
        td = self.data[topic]
        bulk = self.schema_kind.get(topic) == 'bulk'
        blocks = self.row_blocks[topic]
        buffered = self.buffers[topic]
        self.buffers[topic] = ([], [], [])
        self.row_blocks[topic] = []
        self.pending[topic] = 0
        if buffered[0]:
            self._one_by_one(td, bulk, *buffered)
        for seq, lt, rows in blocks:
            if bulk:
                # Rows of one (k, L) block that do not match its first row's layout take the
                # one-by-one path.
                match, stamps, names, pos = decode_joint_state_rows(rows)
                td.add(seq[match], lt[match], stamps[match], names or (), pos[match])
                td.decoded_by['numpy bulk'] += int(match.sum())
                rest = np.flatnonzero(~match)
            else:
                rest = np.arange(len(rows))
            # FLUSH_EVERY at a time: a chunk of a million tiny malformed payloads must not
            # become a million Python objects at once (it took 20x the chunk's size).
            for a in range(0, rest.size, FLUSH_EVERY):
                part = rest[a:a + FLUSH_EVERY]
                self._one_by_one(td, bulk, [rows[i].tobytes() for i in part.tolist()],
                                 lt[part].tolist(), seq[part].tolist())

    @staticmethod
    def _one_by_one(td, bulk, payloads, times, seqs):
        """Decode payloads that the (k, L) blocks could not, into ``td``'s blocks."""
        if bulk:
            batch = decode_joint_states_bulk(payloads, times)
            td.decoded_by['numpy bulk'] += len(payloads)
        else:
            batch = _library_decode(td.schema, payloads, times)
            td.decoded_by['library'] += len(payloads)
        groups: Dict[tuple, list] = {}
        for i, (reason, names, pos) in enumerate(zip(batch.malformed, batch.names,
                                                     batch.positions)):
            if reason:
                td.malformed['malformed_message'] += 1
            else:
                groups.setdefault((names, len(pos)), []).append(i)
        for (names, _), rows in groups.items():
            td.add([seqs[i] for i in rows], batch.log_time_ns[rows],
                   batch.stamp_ns[rows], names, [batch.positions[i] for i in rows])


def _library_decode(schema, payloads, times):
    """Decode JointStates whose schema text is not the standard layout: the mcap-ros2 decoder."""
    from mcap.records import Schema as McapSchema
    from mcap_ros2.decoder import DecoderFactory
    decoder = DecoderFactory().decoder_for('cdr', McapSchema(
        id=schema.id, name=schema.name, encoding=schema.encoding, data=schema.data))
    n = len(payloads)
    stamps, names, positions, malformed = np.zeros(n, np.int64), [()] * n, \
        [np.zeros(0)] * n, [''] * n
    for i, p in enumerate(payloads):
        try:
            m = decoder(p)
            stamps[i] = wire_stamp_ns(m.header.stamp.sec, m.header.stamp.nanosec)
            names[i] = tuple(m.name)
            positions[i] = np.asarray(m.position, dtype=float)
        except Exception as exc:  # noqa: BLE001 - any decoder failure = malformed message
            malformed[i] = str(exc)
    return JointStateBatch(np.asarray(times, np.int64), stamps, names, positions, malformed)


def _read_sqlite(folder, collector):
    """Read a sqlite3 rosbag2 folder through rosbags (every file; the same decode path)."""
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError
    counts, topics = Counter(), {}
    try:
        with Reader(folder) as reader:
            for conn in reader.connections:
                key = bag_topic_key(conn.topic)
                topics[conn.topic] = conn.msgtype
                if key in collector.wanted:
                    if conn.msgtype != JOINT_STATE:
                        raise ReplayError(f'topic {conn.topic} carries {conn.msgtype}, '
                                          f'expected {JOINT_STATE}')
                    collector.schema_kind[key] = 'bulk'
            for conn, t, raw in reader.messages():
                counts[conn.topic] += 1
                if bag_topic_key(conn.topic) in collector.wanted:
                    collector.on_message(conn, t, raw)
    except ReplayError:
        raise
    except ReaderError as exc:
        raise BagError(f'{folder}: {exc}') from None
    except Exception as exc:  # noqa: BLE001 - sqlite3.DatabaseError and kin: a damaged file
        raise BagError(f'{folder}: the sqlite3 storage cannot be read ({exc})') from None
    return counts, topics


def read_bag(path, wanted_topics, kinematics_topics, progress=None,
             max_chunk_bytes=MAX_CHUNK_BYTES):
    """
    Scan every file of a bag for the wanted JointState topics (and recorded kinematics).

    Returns (collector, messages per topic as written, {topic: type}, damage, files,
    rosbag2 metadata or None); ``damage`` lists every damaged byte range of every file
    (file, offset, end, reason, messages_lost), empty for an intact bag: a damaged file
    does not stop the others.
    """
    storage, files, meta = resolve_bag(path)
    collector = _Collector(wanted_topics, kinematics_topics)
    damage = []
    if storage == 'sqlite3':
        counts, topics = _read_sqlite(os.path.dirname(files[0]), collector)
    else:
        counts, topics = Counter(), {}
        for f in files:
            scan = McapScan(f, collector.on_message, on_progress=progress,
                            on_batch=collector.on_batch, max_chunk_bytes=max_chunk_bytes)
            collector.scan = scan
            scan.wanted = collector.wanted_channel
            scan.run()
            for cid, n in scan.counts.items():
                if n:
                    counts[scan.channels[cid].topic] += n
            for ch in scan.channels.values():
                schema = scan.schemas.get(ch.schema_id)
                topics[ch.topic] = schema.name if schema else '(no schema)'
            damage.extend({'file': f, 'offset': d.start, 'end': d.end, 'reason': d.reason,
                           'messages_lost': d.messages_lost} for d in scan.damage)
    for t in collector.wanted:
        collector.flush(t)
    return collector, counts, topics, damage, files, meta


def _validated(geometry, stream, td: TopicData):
    """
    Validate every sample of a topic with the node's rules, one block (name list) at a time.

    Returns (log times, stamps, joints (N, k), reasons list, notes list) in file order.
    """
    order, lt = td.in_file_order()
    n = lt.size
    k = len(stream_joints(stream))
    st = np.zeros(n, np.int64)
    joints = np.full((n, k), np.nan)
    reasons, notes = [None] * n, [()] * n
    place = np.empty(n, np.int64)
    place[order] = np.arange(n)        # row of the concatenated blocks -> file order
    start = 0
    for _, _, stamps, names, pos in td.blocks:
        rows = place[start:start + len(stamps)]
        start += len(stamps)
        st[rows] = stamps
        j, r, note = validate_samples(geometry, stream, stamps, names, pos)
        joints[rows] = j
        for i, reason in zip(rows.tolist(), r):
            reasons[i] = reason
            notes[i] = note
    return lt, st, joints, reasons, notes


@contextmanager
def gc_paused():
    """
    Pause the cyclic garbage collector.

    A replay makes millions of small acyclic objects (decoded names, samples), and collections
    that rescan them all halve its speed.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _cycle_offer(pairer):
    """
    Offer samples as the node does under the cycle policy, its timer driven by log time.

    The node's timer expires a sample whose partner has not come within the timeout; in a
    replay that is checked at each next sample's log time (nothing else happens in
    between). Returns a function (sample, log time) -> (expired output, output) or None.
    """
    timeout, expire, offer = pairer.timeout_ns, pairer.expire, pairer.offer

    def one(sample, now_ns):
        late = None
        if pairer.pending is not None and now_ns - pairer.pending_since_ns > timeout:
            late = expire(now_ns)
        out = offer(sample, now_ns)
        return None if late is None and out is None else (late, out)
    return one


def pair_handle(model: HandleModel, motor: TopicData, encoder: TopicData, policy, max_skew_ns,
                start_ns=None, end_ns=None, timeout_ns=5_000_000):
    """
    Feed one handle's samples, in log-time order, through the node's rules and HandlePairer.

    Returns (PairedColumns, rejected Counter, noted Counter).
    """
    geometry = model.geometry
    rejected, noted = Counter(), Counter()
    for td in (motor, encoder):
        rejected.update(td.malformed)
    streams = [(name, _validated(geometry, name, td))
               for name, td in (('motor', motor), ('encoder', encoder))]
    lt = np.concatenate([v[0] for _, v in streams])
    which = np.concatenate([np.full(v[0].size, s, dtype=np.int8)
                            for s, (_, v) in enumerate(streams)])
    idx = np.concatenate([np.arange(v[0].size) for _, v in streams])
    keep = np.ones(lt.size, bool)
    if start_ns is not None:
        keep &= lt >= start_ns
    if end_ns is not None:
        keep &= lt <= end_ns
    order = np.argsort(lt, kind='stable')
    order = order[keep[order]]
    # Validation rejections and notes are counted in bulk; the pairer sees every valid
    # sample, in log-time order, exactly as the node's callbacks would.
    seq_stream, seq_row = which[order], idx[order]
    tables = []
    for s, (name, (_, stamps, joints, reasons, notes)) in enumerate(streams):
        rows = seq_row[seq_stream == s].tolist()
        rejected.update(reasons[i].reason for i in rows if reasons[i] is not None)
        noted.update(n for i in rows if reasons[i] is None for n in notes[i])
        tables.append((name, stamps.tolist(), list(map(tuple, joints.tolist())), notes,
                       np.array([r is None for r in reasons], dtype=bool)))
    valid = np.zeros(seq_row.size, dtype=bool)
    for s, table in enumerate(tables):
        here = seq_stream == s
        valid[here] = table[4][seq_row[here]]
    times = lt[order][valid].tolist()
    seq_stream, seq_row = seq_stream[valid].tolist(), seq_row[valid].tolist()
    pairer = HandlePairer(policy, max_skew_ns, timeout_ns=timeout_ns)
    # Every stream's samples built by map, then offered by map in log-time order: no Python
    # loop of our own around the node's pairer (the replay's largest per-message cost).
    by_stream = [list(map(new_stream_sample,
                          zip(repeat(name), stamps, joints, notes, repeat(()), repeat(()))))
                 for name, stamps, joints, notes, _ in tables]
    offer = _cycle_offer(pairer) if policy == 'cycle' else pairer.offer
    # Compact columns instead of a million PairedSample objects (~300 B each), in blocks.
    paired = PairedColumns()
    block = 65536
    for k in range(0, len(seq_row), block):
        ordered = [by_stream[s][i] for s, i in zip(seq_stream[k:k + block],
                                                   seq_row[k:k + block])]
        results = list(filter(None, map(offer, ordered, times[k:k + block])))
        if policy == 'cycle':
            results = [r for pair in results for r in pair if r is not None]
        if k + block >= len(seq_row) and policy == 'cycle':
            last = pairer.expire(1 << 62)           # the last sample still waiting
            if last is not None:
                results.append(last)
        rejected.update(r.reason for r in results if type(r) is Rejection)
        paired.extend([r for r in results if type(r) is PairedSample])
    if pairer.resets:
        noted['stamp_reset'] += pairer.resets
    return paired, rejected, noted


class PairedColumns:
    """PairedSamples stored column-wise (array buffers: 64 bytes a sample)."""

    def __init__(self):
        self.stamp = array('q')
        self.q = array('d')
        self.gripper = array('d')
        self.skew = array('q')

    def extend(self, samples):
        """Append PairedSamples (a sequence)."""
        self.stamp.extend([p.stamp_ns for p in samples])
        self.q.extend(chain.from_iterable([p.q for p in samples]))
        self.gripper.extend([p.gripper_rad for p in samples])
        self.skew.extend([p.skew_ns for p in samples])

    def __len__(self):
        return len(self.stamp)

    def arrays(self):
        """(t_ns (N,), q (N, 6), gripper (N,), skew_ns (N,)) as numpy arrays."""
        n = len(self)
        return (np.frombuffer(self.stamp, dtype=np.int64).copy(),
                np.frombuffer(self.q, dtype=float).reshape(n, 6).copy(),
                np.frombuffer(self.gripper, dtype=float).copy(),
                np.frombuffer(self.skew, dtype=np.int64).copy())


def compute_handle(model, paired: PairedColumns, rejected, noted, characteristic_length_m=1.0,
                   chunk=65536, progress=None):
    """
    Compute the batched kinematics of the paired samples of one handle, as the node would.

    A sample whose joints are not finite after the transmissions (a glitch such as 1e308
    times a ratio), or whose indices come out non-finite, is rejected as the node rejects it
    (``non_finite_output``: nothing published) and counted in ``rejected``.
    """
    t, q, grip, skew = paired.arrays()
    finite = np.isfinite(q).all(axis=1) & np.isfinite(grip)
    if not finite.all():
        rejected[NON_FINITE_OUTPUT] += int((~finite).sum())
        t, q, grip, skew = t[finite], q[finite], grip[finite], skew[finite]
    names = ('manipulability', 'translational', 'rotational', 'sigma_min', 'condition_number')
    if not len(t):
        empty = np.zeros(0)
        return HandleReplay(model.name, t, q, grip, skew, np.zeros((0, 3)), np.zeros((0, 3)),
                            {k: empty for k in names}, np.zeros(0, bool), rejected, noted)
    st = evaluate(model, q, keep_jacobians=False, chunk=chunk,
                  characteristic_length_m=characteristic_length_m, progress=progress)
    idx = st.indices
    indices = dict(zip(names, (idx.manipulability, idx.translational_inverse_condition,
                               idx.rotational_inverse_condition, idx.sigma_min,
                               idx.condition_number)))
    p_ee, p_rcm = st.p_base_ee_m, st.p_base_rcm_m
    within = within_limits(model.geometry, st.within_limits, grip)
    # The node publishes only when these four indices are finite.
    ok = np.isfinite(idx.manipulability + idx.sigma_min + idx.translational_inverse_condition
                     + idx.rotational_inverse_condition)
    if not ok.all():
        rejected[NON_FINITE_OUTPUT] += int((~ok).sum())
        t, q, grip, skew, p_ee, p_rcm, within = (a[ok] for a in (t, q, grip, skew, p_ee,
                                                                 p_rcm, within))
        indices = {k: v[ok] for k, v in indices.items()}
    return HandleReplay(model.name, t, q, grip, skew, p_ee, p_rcm, indices, within, rejected,
                        noted)


def compare_recorded(model, hr: HandleReplay, records, schema, characteristic_length_m=1.0):
    """
    Compare recorded H/kinematics with the replay's recomputed samples (matched by stamp).

    The recorded messages are decoded with the schema the bag carries (mcap-ros2's decoder,
    no ROS installation); the same bag, geometry and pairing must give the same numbers.
    """
    from mcap.records import Schema as McapSchema
    from mcap_ros2.decoder import DecoderFactory
    decoder = DecoderFactory().decoder_for('cdr', McapSchema(
        id=schema.id, name=schema.name, encoding=schema.encoding, data=schema.data))
    by_stamp = {int(t): i for i, t in enumerate(hr.t_ns)}
    rec, rows, undecodable = [], [], 0
    for _, payload in records:
        try:
            m = decoder(payload)
            stamp = stamp_ns(int(m.header.stamp.sec), int(m.header.stamp.nanosec))
        except Exception:  # noqa: BLE001 - any decoder failure is counted, never fatal
            undecodable += 1
            continue
        i = by_stamp.get(stamp)
        if i is not None:
            rec.append(m)
            rows.append(i)
    worst = {'joint_positions': 0.0, 'jacobian': 0.0, 'manipulability': 0.0,
             'position_ee_m': 0.0}
    if rec:
        st = evaluate(model, hr.q[rows], characteristic_length_m=characteristic_length_m)
        for k, (m, i) in enumerate(zip(rec, rows)):
            p = m.ee_pose.position
            for key, diff in (
                    ('joint_positions', np.asarray(m.joint_positions, float) - hr.q[i]),
                    ('jacobian', np.asarray(m.jacobian, float).reshape(6, 6)
                     - st.jacobian_rcm_base[k]),
                    ('manipulability', m.manipulability - hr.indices['manipulability'][i]),
                    ('position_ee_m', np.array([p.x, p.y, p.z]) - hr.p_ee_m[i])):
                worst[key] = max(worst[key], float(np.abs(diff).max()))
    return {'recorded_messages': len(records), 'matched_by_stamp': len(rec),
            'undecodable': undecodable, 'max_abs_difference': worst,
            'same_numbers': bool(rec) and max(worst.values()) < 1e-9}
