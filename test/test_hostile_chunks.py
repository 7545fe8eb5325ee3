"""
Hostile and damaged MCAP chunks against the replay's reader (issue #11 s2).

Every undamaged file is read twice, by the replay's reader (``read_bag``: the compiled walk,
the bulk runs of messages, the (k, L) payload gathers) and by the mcap library's reader with
mcap-ros2's decoder, and both must give the same messages per topic, log times, stamps, names
and positions. Damaged files must lose only their damaged part, say so, and never crash.
Files come from the mcap library's Writer, or are framed by hand (below) where a Writer
cannot make them (a chunk with no message, a Channel after its messages, ...).
"""

import io
import json
import os
from pathlib import Path
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest

from sinaflex_master_analysis.cli import EXIT_DAMAGED, main
from sinaflex_master_analysis.replay.pipeline import read_bag

JS = 'sensor_msgs/msg/JointState'
MOTOR, ENCODER = '/left/motor/joint_states', '/left/encoder/joint_states'
MOTOR_NAMES = ('theta1', 'theta2', 'theta3')
ENCODER_NAMES = ('yaw', 'pitch', 'roll', 'gripper')
MAGIC = b'\x89MCAP0\r\n'
T0_NS = 1_700_000_000_000_000_000


@pytest.fixture(scope='module')
def typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def joint_state(ts, stamp_ns, names, positions, sec_nanosec=None, frame_id='base'):
    """
    Serialise a JointState with rosbags (a CDR writer that is not the project's).

    ``sec_nanosec`` overrides the stamp's two fields as they go on the wire.
    """
    Time = ts.types['builtin_interfaces/msg/Time']
    Header = ts.types['std_msgs/msg/Header']
    sec, nanosec = sec_nanosec or divmod(stamp_ns, 10**9)
    msg = ts.types[JS](header=Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame_id),
                       name=list(names), position=np.asarray(positions, float),
                       velocity=np.zeros(0), effort=np.zeros(0))
    return bytes(ts.serialize_cdr(msg, JS))


def schema_text(ts, type_name=JS):
    """Return the schema text with its dependencies, as rosbags writes it (not the project)."""
    return ts.generate_msgdef(type_name, ros_version=2)[0]


# --- reading the same file twice ----------------------------------------------------------

def read_with_mcap(path, seeking=True):
    """
    Return (messages per topic, decoded JointStates per topic) as the mcap library reads them.

    The decoded ones are (log time, stamp [ns], names, positions) in file order.
    """
    from mcap.reader import NonSeekingReader, make_reader
    from mcap_ros2.decoder import DecoderFactory
    counts, decoded = {}, {}
    decoders = DecoderFactory()
    with open(path, 'rb') as f:
        reader = make_reader(f) if seeking else NonSeekingReader(f)
        for schema, channel, m in reader.iter_messages(log_time_order=False):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if schema is None or schema.name != JS:
                continue
            msg = decoders.decoder_for('cdr', schema)(m.data)
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            decoded.setdefault(channel.topic, []).append(
                (m.log_time, stamp, tuple(msg.name), list(msg.position)))
    return counts, decoded


def read_with_replay(path, topics=(MOTOR, ENCODER)):
    """Return (messages per topic, decoded JointStates per topic, damage) as the replay reads."""
    collector, counts, _, damage, _, _ = read_bag(str(path), list(topics), ['/left/kinematics'])
    decoded = {}
    for topic, td in collector.data.items():
        rows = []
        for seq, lt, stamps, names, pos in td.blocks:
            rows += [(int(s), (int(t), int(st), tuple(names), p.tolist()))
                     for s, t, st, p in zip(seq, lt, stamps, pos)]
        if rows:
            decoded[topic] = [r for _, r in sorted(rows)]
    return dict(counts), decoded, damage


def assert_same_as_mcap(path, seeking=True):
    """Both readers give the same messages; returns the replay's damage list."""
    counts, decoded, damage = read_with_replay(path)
    ref_counts, ref_decoded = read_with_mcap(path, seeking)
    assert counts == ref_counts
    assert decoded.keys() == {t for t in ref_decoded if t in (MOTOR, ENCODER)}
    for topic, rows in decoded.items():
        assert rows == ref_decoded[topic], topic
    return damage


# --- files from the mcap library's Writer -------------------------------------------------

def start_joint_state_mcap(f, ts, **options):
    """Return an mcap Writer started on f, and its motor and encoder JointState channels."""
    from mcap.writer import Writer
    w = Writer(f, **options)
    w.start('ros2', 'test_hostile_chunks')
    js = w.register_schema(JS, 'ros2msg', schema_text(ts).encode())
    motor, encoder = (w.register_channel(t, 'cdr', js) for t in (MOTOR, ENCODER))
    return w, motor, encoder


def write_with_mcap(path, ts, n=60, chunk_size=1024, compression='none', vary_lengths=False,
                    log_time=None):
    """
    Two interleaved JointState topics of different payload lengths, and a std_msgs/String.

    ``vary_lengths``: the encoder's names change length from message to message (so do its
    payloads). ``log_time(k)`` overrides the k-th motor message's log time.
    """
    from mcap.writer import CompressionType
    comp = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
            'lz4': CompressionType.LZ4}[compression]
    String = ts.types['std_msgs/msg/String']
    rng = np.random.default_rng(7)
    with open(path, 'wb') as f:
        w, motor, encoder = start_joint_state_mcap(f, ts, chunk_size=chunk_size,
                                                   compression=comp)
        st = w.register_schema('std_msgs/msg/String', 'ros2msg',
                               schema_text(ts, 'std_msgs/msg/String').encode())
        chatter = w.register_channel('/chatter', 'cdr', st)
        for k in range(n):
            t = T0_NS + k * 5_000_000
            lt = t if log_time is None else log_time(k)
            w.add_message(motor, lt, joint_state(ts, t, MOTOR_NAMES, rng.normal(size=3)), t)
            names = ENCODER_NAMES if not vary_lengths else \
                tuple(name + '_' * (k % 5) for name in ENCODER_NAMES)
            w.add_message(encoder, t + 7, joint_state(ts, t + 3, names, rng.normal(size=4)),
                          t + 7)
            if k % 3 == 0:
                text = 'x' * int(rng.integers(0, 40))
                w.add_message(chatter, t + 9, bytes(ts.serialize_cdr(
                    String(data=text), 'std_msgs/msg/String')), t + 9)
        w.finish()
    return path


@pytest.mark.parametrize('compression', ['none', 'zstd', 'lz4'])
@pytest.mark.parametrize('chunk_size', [600, 1 << 20], ids=['many-chunks', 'one-chunk'])
@pytest.mark.parametrize('vary_lengths', [False, True], ids=['fixed', 'varying'])
def test_writer_files_read_as_the_mcap_library_reads_them(tmp_path, typestore, compression,
                                                          chunk_size, vary_lengths):
    path = write_with_mcap(tmp_path / 'w.mcap', typestore, chunk_size=chunk_size,
                           compression=compression, vary_lengths=vary_lengths)
    assert assert_same_as_mcap(path) == []


def _chunk_indexes(path):
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    return sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


def _records_of_chunk(data, start):
    """(offset of the chunk's records, their length) in an uncompressed chunk at ``start``."""
    b0 = start + 9
    n = struct.unpack_from('<I', data, b0 + 28)[0]
    o = b0 + 32 + n
    return o + 8, struct.unpack_from('<Q', data, o)[0]


def _record_offsets(data, a, length):
    out, o = [], a
    while o < a + length:
        out.append(o)
        o += 9 + struct.unpack_from('<Q', data, o + 1)[0]
    return out


@pytest.mark.parametrize('length, where', [
    (None, 'last'),              # the chunk ends mid-record: its last record runs past it
    (2**64 - 1, 'middle'),       # a length that wraps a 64-bit offset
    (2**63, 'middle'),           # a length that is negative as int64
    (0, 'middle'),               # a zero-length Message record (shorter than its header)
])
def test_a_bad_record_length_in_a_chunk_loses_only_the_rest_of_that_chunk(tmp_path, typestore,
                                                                          length, where):
    path = write_with_mcap(tmp_path / 'w.mcap', typestore, chunk_size=2000)
    chunks = _chunk_indexes(path)
    assert len(chunks) >= 5
    data = bytearray(path.read_bytes())
    k = 2
    ci = chunks[k]
    a, n = _records_of_chunk(data, ci.chunk_start_offset)
    offsets = _record_offsets(data, a, n)
    messages = [o for o in offsets if data[o] == 0x05]
    bad = messages[-1] if where == 'last' else messages[len(messages) // 2]
    old = struct.unpack_from('<Q', data, bad + 1)[0]
    struct.pack_into('<Q', data, bad + 1, old + 1 if length is None else length)
    struct.pack_into('<I', data, ci.chunk_start_offset + 9 + 24, 0)     # CRC 0: unchecked
    bad_path = tmp_path / 'bad.mcap'
    bad_path.write_bytes(bytes(data))
    counts, decoded, damage = read_with_replay(bad_path)
    ref_counts, ref_decoded = read_with_mcap(path)
    kept = messages.index(bad)              # messages of the chunk before the bad one
    (d,) = damage
    assert d['offset'] == ci.chunk_start_offset
    assert d['end'] == ci.chunk_start_offset + ci.chunk_length
    # The chunk index counts every message of the chunk; those read before the damage are
    # recovered, not lost.
    assert d['messages_lost'] == len(messages) - kept
    assert sum(counts.values()) == sum(ref_counts.values()) - (len(messages) - kept)
    # Every message outside the damaged part is the mcap library's, in order.
    lost_log_times = {struct.unpack_from('<Q', data, o + 9 + 6)[0] for o in messages[kept:]}
    for topic, rows in ref_decoded.items():
        if topic in (MOTOR, ENCODER):
            expect = [r for r in rows if r[0] not in lost_log_times]
            assert decoded[topic] == expect


@pytest.mark.parametrize('compression', ['none', 'zstd'])
def test_log_times_past_int64_are_damage_not_wrapped(tmp_path, typestore, compression):
    # rosbag2's times are int64 ns; the walk reads them as uint64. 2**63 - 1 is kept as is,
    # 2**63 and above would wrap to negative int64 times: counted as damage instead.
    late = {5: 2**63, 6: 2**64 - 1, 7: 2**63 - 1}
    path = write_with_mcap(tmp_path / 'late.mcap', typestore, n=20, compression=compression,
                           log_time=lambda k: late.get(k, T0_NS + k * 5_000_000))
    counts, decoded, damage = read_with_replay(path)
    ref_counts, ref_decoded = read_with_mcap(path, seeking=False)
    assert counts[MOTOR] == ref_counts[MOTOR] - 2
    assert decoded[MOTOR] == [r for r in ref_decoded[MOTOR] if r[0] < 2**63]
    assert max(r[0] for r in decoded[MOTOR]) == 2**63 - 1
    assert decoded[ENCODER] == ref_decoded[ENCODER]
    assert sum(d['messages_lost'] for d in damage) == 2
    assert all('2**63' in d['reason'] for d in damage)
    out = io.StringIO()
    code = main(['replay', str(path), '--out', str(tmp_path / 'r'), '--no-figures',
                 '--handle', 'left'], out=out)
    summary = json.loads((tmp_path / 'r' / 'summary.json').read_text())
    assert code == EXIT_DAMAGED
    assert summary['messages_read_per_topic'][MOTOR] == ref_counts[MOTOR] - 2
    # From the first log time to 2**63 - 1 (a wrapped time would make it ~2**64 ns).
    assert summary['duration_s'] == pytest.approx((2**63 - 1 - T0_NS) / 1e9)


# --- files framed by hand -----------------------------------------------------------------

def rec(op, body):
    """Return one MCAP record: opcode, u64 length, body."""
    return struct.pack('<BQ', op, len(body)) + body


def prefixed(text):
    """Return an MCAP string or bytes field: u32 length, then the bytes."""
    raw = text.encode() if isinstance(text, str) else text
    return struct.pack('<I', len(raw)) + raw


def schema_rec(sid=1, body=None):
    """Return a JointState Schema record (or one with the given body)."""
    if body is None:
        from rosbags.typesys import Stores, get_typestore
        body = struct.pack('<H', sid) + prefixed(JS) + prefixed('ros2msg') + \
            prefixed(schema_text(get_typestore(Stores.ROS2_JAZZY)))
    return rec(0x03, body)


def channel_rec(cid, topic, sid=1):
    """Return a cdr Channel record with no metadata."""
    return rec(0x04, struct.pack('<HH', cid, sid) + prefixed(topic) + prefixed('cdr')
               + struct.pack('<I', 0))


def message_rec(cid, seq, log_time_ns, payload):
    """Return a Message record (publish time = log time)."""
    return rec(0x05, struct.pack('<HIQQ', cid, seq, log_time_ns, log_time_ns) + payload)


def chunk_rec(records, compression=''):
    """Return a Chunk record holding ``records`` (with their CRC)."""
    raw = b''.join(records)
    if compression == 'zstd':
        import zstandard
        packed = zstandard.ZstdCompressor().compress(raw)
    elif compression == 'lz4':
        import lz4.frame
        packed = lz4.frame.compress(raw)
    else:
        packed = raw
    return rec(0x06, struct.pack('<QQQI', 0, 0, len(raw), zlib.crc32(raw))
               + prefixed(compression) + struct.pack('<Q', len(packed)) + packed)


def mcap_bytes(data_records, summary_records=()):
    """
    Return a whole file: magic, header, the data records, data end, summary, footer, magic.

    The summary holds ``summary_records`` and a chunk index per chunk (no message indexes:
    the spec allows them to be missing, so the index does not know the chunk's count).
    """
    out = bytearray(MAGIC + rec(0x01, prefixed('ros2') + prefixed('hand')))
    chunks = []
    for r in data_records:
        if r[0] == 0x06:
            chunks.append((len(out), len(r)))
        out += r
    out += rec(0x0F, struct.pack('<I', 0))
    summary_start = len(out)
    for r in summary_records:
        out += r
    for start, length in chunks:
        out += rec(0x08, struct.pack('<QQQQ', 0, 0, start, length) + struct.pack('<I', 0)
                   + struct.pack('<Q', 0) + prefixed('') + struct.pack('<QQ', 0, 0))
    out += rec(0x02, struct.pack('<QQI', summary_start, 0, 0)) + MAGIC
    return bytes(out)


def js_messages(ts, cid, n, t0_ns=T0_NS, names=MOTOR_NAMES, seed=0):
    """Return ``n`` JointState Message records 1 ms apart (random positions)."""
    rng = np.random.default_rng(seed)
    return [message_rec(cid, k, t0_ns + k * 10**6,
                        joint_state(ts, t0_ns + k * 10**6, names, rng.normal(size=len(names))))
            for k in range(n)]


DEFINITIONS = 'definitions'


def _crafted(ts, case):
    """Return (data records, summary records) of a hand-framed undamaged case."""
    defs = [schema_rec(), channel_rec(1, MOTOR), channel_rec(2, ENCODER)]
    motor = js_messages(ts, 1, 6)
    encoder = js_messages(ts, 2, 5, names=ENCODER_NAMES, seed=1)
    later = js_messages(ts, 1, 4, t0_ns=T0_NS + 10**9, seed=2)
    meta = rec(0x0C, prefixed('notes') + struct.pack('<I', 0))
    return {
        # Channels declared only in the summary: the chunks hold messages and nothing else.
        'summary-only-channels': ([chunk_rec(motor + encoder), chunk_rec(later)], defs),
        'summary-only-channels-zstd': ([chunk_rec(encoder + motor, 'zstd'),
                                        chunk_rec(later, 'zstd')], defs),
        # The Channel record arrives after messages that use it, in the same chunk (the
        # summary declares it): no message before it may be dropped.
        'channel-after-its-messages': ([chunk_rec([schema_rec()] + motor[:3]
                                                  + [channel_rec(1, MOTOR)] + motor[3:])],
                                       defs),
        'empty-chunks': ([chunk_rec(defs), chunk_rec([]), chunk_rec(motor), chunk_rec([]),
                          chunk_rec([], 'zstd'), chunk_rec([], 'lz4'), chunk_rec(encoder)],
                         defs),
        'only-non-message-records': ([chunk_rec(defs), chunk_rec([meta, meta]),
                                      chunk_rec(motor + encoder), chunk_rec([meta])], defs),
        'zero-length-unknown-records': ([chunk_rec(defs + [rec(0x80, b''), rec(0x00, b'')]
                                                   + motor + [rec(0x81, b'')] + encoder)],
                                        defs),
        'interleaved-one-by-one': ([chunk_rec(defs + [m for pair in zip(motor, encoder)
                                                      for m in pair])], defs),
    }[case]


@pytest.mark.parametrize('case', ['summary-only-channels', 'summary-only-channels-zstd',
                                  'channel-after-its-messages', 'empty-chunks',
                                  'only-non-message-records', 'zero-length-unknown-records',
                                  'interleaved-one-by-one'])
def test_hand_framed_chunks_read_as_the_mcap_library_reads_them(tmp_path, typestore, case):
    data, summary = _crafted(typestore, case)
    path = tmp_path / f'{case}.mcap'
    path.write_bytes(mcap_bytes(data, summary))
    assert assert_same_as_mcap(path) == []
    counts, decoded, _ = read_with_replay(path)
    assert counts[MOTOR] >= 4 and len(decoded[MOTOR]) == counts[MOTOR]


def test_a_channel_after_its_messages_with_no_summary_is_counted_damage(tmp_path, typestore):
    motor = js_messages(typestore, 1, 6)
    chunks = [chunk_rec([schema_rec()] + motor[:2] + [channel_rec(1, MOTOR)] + motor[2:]),
              chunk_rec(js_messages(typestore, 1, 3, t0_ns=T0_NS + 10**9))]
    path = tmp_path / 'late-channel.mcap'
    path.write_bytes(mcap_bytes(chunks))
    counts, decoded, damage = read_with_replay(path)
    (d,) = damage
    assert 'undeclared' in d['reason'] and d['messages_lost'] == 2
    assert counts == {MOTOR: 7}
    # The mcap library refuses the file (a message before its channel): the same file with
    # the two early messages left out is what must have been read.
    fixed = tmp_path / 'fixed.mcap'
    fixed.write_bytes(mcap_bytes([chunk_rec([schema_rec(), channel_rec(1, MOTOR)]
                                            + motor[2:]), chunks[1]]))
    assert decoded[MOTOR] == read_with_mcap(fixed, seeking=False)[1][MOTOR]


@pytest.mark.parametrize('bad', [b'', b'\x01\x00\xff\xff\xff\xff'],
                         ids=['zero-length', 'string-past-its-record'])
def test_a_malformed_schema_record_in_a_chunk_loses_no_message(tmp_path, typestore, bad):
    # The walk found the record's framing intact: the records after it are where their
    # lengths say, and are read on.
    defs = [schema_rec(), channel_rec(1, MOTOR)]
    motor = js_messages(typestore, 1, 8)
    path = tmp_path / 'bad-schema.mcap'
    path.write_bytes(mcap_bytes([chunk_rec(defs + motor[:3] + [schema_rec(body=bad)]
                                           + motor[3:])]))
    counts, decoded, damage = read_with_replay(path)
    (d,) = damage
    assert 'malformed' in d['reason'] and d['messages_lost'] == 0
    good = tmp_path / 'good.mcap'
    good.write_bytes(mcap_bytes([chunk_rec(defs + motor)]))
    assert counts == {MOTOR: 8}
    assert decoded[MOTOR] == read_with_mcap(good, seeking=False)[1][MOTOR]


def test_an_unknown_count_is_not_reported_as_zero_lost(tmp_path, typestore):
    # The summary's chunk indexes carry no message index here: the count of the damaged
    # chunk is unknown (None), never 0.
    defs = [schema_rec(), channel_rec(1, MOTOR)]
    records = b''.join(defs + js_messages(typestore, 1, 5))
    path = tmp_path / 'cut.mcap'
    path.write_bytes(mcap_bytes([chunk_rec([records[:-30]]),
                                 chunk_rec(js_messages(typestore, 1, 3, T0_NS + 10**9))]))
    counts, _, damage = read_with_replay(path)
    (d,) = damage
    assert d['messages_lost'] is None and 'past the end of the chunk' in d['reason']
    assert counts == {MOTOR: 4 + 3}


def test_a_first_read_that_compiles_the_walk_closes_its_file(tmp_path, typestore):
    # An empty numba cache makes the first walk compile (as on a fresh install) with the
    # collector paused, as the replay runs it: the reader must still close its mmap (a view
    # of it kept alive by the compiler's frames made close() raise BufferError).
    path = write_with_mcap(tmp_path / 'w.mcap', typestore, n=10, compression='none')
    code = (
        'import gc, sys\n'
        'from sinaflex_master_analysis.replay.pipeline import read_bag\n'
        'gc.disable()\n'
        f'_, counts, _, damage, _, _ = read_bag(sys.argv[1], {[MOTOR, ENCODER]!r}, [])\n'
        'print(sum(counts.values()), len(damage))\n')
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / 'numba-cache'))
    done = subprocess.run([sys.executable, '-c', code, str(path)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == [str(sum(read_with_mcap(path)[0].values())), '0']
    assert Path(tmp_path / 'numba-cache').is_dir()


@pytest.mark.parametrize('op', [0x80, 0x03], ids=['unknown-opcode', 'zero-length-schema'])
def test_a_chunk_of_tiny_records_costs_memory_in_proportion_to_the_chunk(tmp_path, op):
    # 8 MiB of 9-byte records (zstd, within the 1000x ratio: 8 KiB of noise pads it) in a
    # 9 KiB file: the walk skips unknown records and counts Schemas too short to parse, so
    # memory stays a small multiple of the chunk (it was a Python list entry and a call per
    # record: over 20x the chunk, and seconds).
    import tracemalloc
    size = 8 << 20
    noise = np.random.default_rng(5).integers(0, 256, size // 900, np.uint8).tobytes()
    defs = [schema_rec(), channel_rec(1, MOTOR)]
    path = tmp_path / 'tiny.mcap'
    path.write_bytes(mcap_bytes([chunk_rec(defs), chunk_rec([rec(0x80, noise),
                                                             rec(op, b'') * (size // 9)],
                                                            'zstd'),
                                 chunk_rec(defs)]))
    assert path.stat().st_size < 64 << 10
    warm = tmp_path / 'warm.mcap'                # imports and numba's cache, not counted
    warm.write_bytes(mcap_bytes([chunk_rec(defs + [rec(op, b'')])]))
    read_with_replay(warm)
    tracemalloc.start()
    try:
        counts, _, damage = read_with_replay(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 5 * size, f'{peak / size:.1f} x the chunk'
    if op == 0x80:
        assert damage == []
    else:
        (d,) = damage
        assert f'{size // 9:,} malformed' in d['reason'] and d['messages_lost'] == 0


def test_a_stamp_that_is_not_a_time_is_rejected_as_the_node_rejects_it(tmp_path, typestore):
    # nanosec >= 1e9 (or sec < 0) is INVALID_STAMP for the node. As one integer, sec - 1 and
    # nanosec + 1e9 are the same nanoseconds as a valid stamp: the replay must not accept it.
    from sinaflex_master_kinematics.core.geometry import load_geometry
    from sinaflex_master_kinematics.core.monitor import SampleValidator
    from sinaflex_master_kinematics.sim.trajectory import driver_readings
    geometry = load_geometry()
    path = tmp_path / 'stamps.mcap'
    bad = {3: 'nanosec', 11: 'nanosec', 12: 'negative', 40: 'nanosec'}
    with open(path, 'wb') as f:
        w, motor, encoder = start_joint_state_mcap(f, typestore, chunk_size=4096)
        for k in range(60):
            t = T0_NS + k * 10_000_000
            q_motor, q_encoder = driver_readings(geometry, 'left', k / 100)
            sec, nanosec = divmod(t, 10**9)
            fields = {'nanosec': (sec - 1, nanosec + 10**9), 'negative': (-1, nanosec),
                      None: None}[bad.get(k)]
            w.add_message(motor, t, joint_state(typestore, t, MOTOR_NAMES, q_motor, fields), t)
            w.add_message(encoder, t + 100_000, joint_state(typestore, t + 100_000,
                                                            ENCODER_NAMES, q_encoder),
                          t + 100_000)
        w.finish()
    # The node's own check of every message, as mcap-ros2 decodes it.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    expected = {}
    validators = {MOTOR: SampleValidator(geometry, 'motor'),
                  ENCODER: SampleValidator(geometry, 'encoder')}
    with open(path, 'rb') as f:
        for schema, channel, m in make_reader(f).iter_messages():
            msg = DecoderFactory().decoder_for('cdr', schema)(m.data)
            out = validators[channel.topic].check(msg.header.stamp.sec,
                                                  msg.header.stamp.nanosec, tuple(msg.name),
                                                  list(msg.position))
            if hasattr(out, 'reason'):
                expected[out.reason] = expected.get(out.reason, 0) + 1
    assert expected == {'invalid_stamp': len(bad)}
    code = main(['replay', str(path), '--out', str(tmp_path / 'r'), '--no-figures',
                 '--handle', 'left'], out=io.StringIO())
    summary = json.loads((tmp_path / 'r' / 'summary.json').read_text())
    assert code == 0
    rejected = summary['handles']['left']['rejected']
    assert rejected.get('invalid_stamp', 0) == len(bad), rejected


def test_payload_lengths_and_name_orders_varying_per_message_replay_the_same(
        tmp_path, typestore):
    # The same samples twice: once with one layout per topic, once with frame_id lengths
    # and the encoder's name order changing from message to message (so its payloads fall
    # into many (k, L) blocks, and rows of one length into several templates). The node's
    # rules do not depend on either: every replayed number must be the same.
    from sinaflex_master_kinematics.core.geometry import load_geometry
    from sinaflex_master_kinematics.sim.trajectory import driver_readings
    geometry = load_geometry()
    orders = [(0, 1, 2, 3), (3, 2, 1, 0), (1, 0, 3, 2), (2, 3, 0, 1)]

    def write(path, varying):
        with open(path, 'wb') as f:
            w, motor, encoder = start_joint_state_mcap(f, typestore, chunk_size=3000)
            for k in range(120):
                t = T0_NS + k * 10_000_000
                q_motor, q_encoder = driver_readings(geometry, 'left', k / 100)
                order = orders[k % 4] if varying else orders[0]
                frame = 'b' * (k % 7) if varying else 'base'
                w.add_message(motor, t, joint_state(typestore, t, MOTOR_NAMES, q_motor,
                                                    frame_id=frame), t)
                w.add_message(encoder, t + 100_000, joint_state(
                    typestore, t + 100_000, [ENCODER_NAMES[i] for i in order],
                    [q_encoder[i] for i in order], frame_id=frame[::-1] + 'x' * (k % 3)),
                    t + 100_000)
            w.finish()
        return path

    results = []
    for varying in (False, True):
        bag = write(tmp_path / f'{varying}.mcap', varying)
        out = tmp_path / f'r{varying}'
        assert main(['replay', str(bag), '--out', str(out), '--no-figures', '--handle',
                     'left'], out=io.StringIO()) == 0
        summary = json.loads((out / 'summary.json').read_text())
        results.append((summary['handles']['left'], dict(np.load(out / 'samples.npz'))))
    (fixed, fixed_arrays), (varied, varied_arrays) = results
    assert fixed['paired_samples'] >= 100
    for key in ('paired_samples', 'rejected', 'noted', 'manipulability', 'translational'):
        assert varied[key] == fixed[key], key
    assert varied_arrays.keys() == fixed_arrays.keys()
    for key, value in fixed_arrays.items():
        assert np.array_equal(varied_arrays[key], value), key


@pytest.mark.parametrize('where', ['chunk', 'top-level'])
def test_a_channel_id_declared_as_two_channels_is_damage_not_the_first_topic(tmp_path,
                                                                             typestore, where):
    # Chunk 2 declares id 1 again, as the right handle's motor topic: its messages were the
    # left handle's samples, silently. They are damage now; the earlier ones are kept.
    right = '/right/motor/joint_states'
    first = [schema_rec(), channel_rec(1, MOTOR)] + js_messages(typestore, 1, 3)
    second = [channel_rec(1, right)] + js_messages(typestore, 1, 4, t0_ns=T0_NS + 10**9)
    data = [chunk_rec(first), chunk_rec(second)] if where == 'chunk' else first + second
    path = tmp_path / 'two-channels.mcap'
    path.write_bytes(mcap_bytes(data))
    counts, decoded, damage = read_with_replay(path)
    ref_counts, ref_decoded = read_with_mcap(path, seeking=False)
    assert ref_counts == {MOTOR: 3, right: 4}
    assert counts == {MOTOR: 3} and decoded[MOTOR] == ref_decoded[MOTOR]
    assert sum(d['messages_lost'] or 0 for d in damage) == 4
    assert any('declared again' in d['reason'] for d in damage)


@pytest.mark.parametrize('summary', ['intact', 'lost'])
@pytest.mark.parametrize('damage', ['longer', 'longer-and-flipped', 'shorter'])
def test_a_damaged_chunk_length_loses_no_other_chunk(tmp_path, typestore, damage, summary):
    # The length of chunk 2's record made to run ~two chunks further (or to stop inside
    # it): the walk resumed at that length's end, and the chunk(s) in between were lost with
    # a damage range that did not even contain them.
    path = write_with_mcap(tmp_path / 'w.mcap', typestore, chunk_size=2000,
                           compression='zstd')
    chunks = _chunk_indexes(path)
    k = 2
    ci = chunks[k]
    data = bytearray(path.read_bytes())
    length = ci.chunk_length - 9
    new = {'longer': length + chunks[k + 2].chunk_start_offset
           - chunks[k + 1].chunk_start_offset + 100,
           'shorter': length - 50}.get(damage, length + 3 * ci.chunk_length)
    struct.pack_into('<Q', data, ci.chunk_start_offset + 1, new)
    if damage == 'longer-and-flipped':
        data[ci.chunk_start_offset + ci.chunk_length // 2] ^= 0x40
    if summary == 'lost':
        data[-8:] = bytes(8)
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    counts, decoded, damaged = read_with_replay(bad)
    ref_counts, ref_decoded = read_with_mcap(path)
    # Log times rise through the file: chunk k's messages are those of its time range.
    in_chunk = {t for rows in ref_decoded.values() for t, *_ in rows
                if ci.message_start_time <= t <= ci.message_end_time}
    in_chunk_all = sum(1 for t in _all_log_times(path)
                       if ci.message_start_time <= t <= ci.message_end_time)
    lost = 0 if damage == 'longer' else in_chunk_all
    assert in_chunk_all > 0
    assert sum(ref_counts.values()) - sum(counts.values()) == lost, damaged
    assert damaged and all(ci.chunk_start_offset <= d['offset']
                           < chunks[k + 1].chunk_start_offset for d in damaged)
    for topic in (MOTOR, ENCODER):
        assert decoded[topic] == [r for r in ref_decoded[topic]
                                  if not lost or r[0] not in in_chunk]


def _all_log_times(path):
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        return [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
