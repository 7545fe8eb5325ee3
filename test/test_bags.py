"""
Real recordings and written bags, checked with independent readers and writers (issue #11).

Bags written by rosbags' rosbag2 Writer (absolute names, MCAP and sqlite3 storage) replay with
no topic flags; every bag the project writes reads back through rosbags' rosbag2 Reader and
the mcap library; the output bag carries the node's rules (checked with rclpy's own
deserializer and core.monitor's hysteresis); damaged files lose only their damaged chunks.
"""

import hashlib
import io
import json
import os
from pathlib import Path
import struct

import numpy as np
import pytest
import yaml

from bag_factory import T0_NS, write_session
from sinaflex_master_analysis.cli import EXIT_DAMAGED, EXIT_INPUT, main
from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.sim.trajectory import driver_readings

JS = 'sensor_msgs/msg/JointState'
KIN = 'sinaflex_master_msgs/msg/HandleKinematics'
MOTOR = ('theta1', 'theta2', 'theta3')
ENCODER = ('yaw', 'pitch', 'roll', 'gripper')


def run(argv):
    out = io.StringIO()
    return main(argv, out=out), out.getvalue()


def _summary(out_dir):
    return json.loads((Path(out_dir) / 'summary.json').read_text())


@pytest.fixture(scope='module')
def geometry():
    return load_geometry()


@pytest.fixture(scope='module')
def typestore():
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
    from sinaflex_master_analysis.bag.cdr import msg_text
    ts = get_typestore(Stores.ROS2_JAZZY)
    for t in (KIN, 'sinaflex_master_msgs/msg/Dexterity'):
        ts.register(get_types_from_msg(msg_text(t), t))
    return ts


def _joint_state(ts, stamp_ns, names, positions):
    Time = ts.types['builtin_interfaces/msg/Time']
    Header = ts.types['std_msgs/msg/Header']
    msg = ts.types[JS](header=Header(stamp=Time(sec=stamp_ns // 10**9,
                                                nanosec=stamp_ns % 10**9), frame_id=''),
                       name=list(names), position=np.array(positions, float),
                       velocity=np.zeros(0), effort=np.zeros(0))
    return bytes(ts.serialize_cdr(msg, JS))


def _rosbags_session(folder, ts, geometry, storage='mcap', seconds=1.0, rate=100.0,
                     glitch=None, extra=()):
    """
    Write a session as `ros2 bag record` stores it, with rosbags.

    Absolute topic names, the node's four inputs, /rosout, and ``extra`` (topic, type,
    [(t, payload)]).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(Path(folder), version=9, storage_plugin=plugin) as w:
        conns = {(h, s): w.add_connection(f'/{h}/{s}/joint_states', JS, typestore=ts)
                 for h in ('left', 'right') for s in ('motor', 'encoder')}
        rosout = w.add_connection('/rosout', 'rcl_interfaces/msg/Log', typestore=ts)
        Log = ts.types['rcl_interfaces/msg/Log']
        Time = ts.types['builtin_interfaces/msg/Time']
        for k in range(int(seconds * rate)):
            t = T0_NS + int(k * 1e9 / rate)
            for h in ('left', 'right'):
                motor, enc = driver_readings(geometry, h, k / rate)
                if glitch is not None and glitch == (h, k):
                    motor[0] = 1e308
                w.write(conns[(h, 'motor')], t, _joint_state(ts, t, MOTOR, motor))
                w.write(conns[(h, 'encoder')], t + 200_000,
                        _joint_state(ts, t + 200_000, ENCODER, enc))
            if k % 10 == 0:
                log = Log(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), level=20,
                          name='console_simulator', msg='tick', file='x.py', function='f',
                          line=1)
                w.write(rosout, t, bytes(ts.serialize_cdr(log, 'rcl_interfaces/msg/Log')))
        for topic, type_name, items in extra:
            c = w.add_connection(topic, type_name, typestore=ts)
            for t, payload in items:
                w.write(c, t, payload)
    return folder


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_rosbags_recording_replays_with_no_topic_flags(tmp_path, typestore, geometry,
                                                         storage):
    bag = _rosbags_session(tmp_path / 'rec', typestore, geometry, storage)
    code, text = run(['replay', str(bag), '--out', str(tmp_path / 'r'), '--no-figures'])
    assert code == 0, text
    s = _summary(tmp_path / 'r')
    assert s['messages_read_per_topic']['/left/motor/joint_states'] == 100
    assert s['messages_read_per_topic']['/rosout'] == 10            # counted, not decoded
    for h in ('left', 'right'):
        assert s['handles'][h]['motor_topic'] == f'/{h}/motor/joint_states'
        assert s['handles'][h]['paired_samples'] >= 99
        assert s['handles'][h]['rejected'] == {}


def test_recorded_kinematics_are_compared_with_no_flags(tmp_path, typestore, geometry):
    # The node's outputs recorded beside its inputs: the replay's own output bag stands in
    # for them (decoded here with the bag's schema, no rclpy in the replay).
    inputs = _rosbags_session(tmp_path / 'in', typestore, geometry)
    code, _ = run(['replay', str(inputs), '--out', str(tmp_path / 'r0'), '--no-figures',
                   '--write-bag', str(tmp_path / 'outputs')])
    assert code == 0
    from rosbags.rosbag2 import Reader
    recorded = {}
    with Reader(tmp_path / 'outputs') as r:
        for c, t, raw in r.messages():
            if c.topic.endswith('/kinematics'):
                recorded.setdefault(c.topic, []).append((t, bytes(raw)))
    bag = _rosbags_session(tmp_path / 'rec', typestore, geometry,
                           extra=[(t, KIN, items) for t, items in recorded.items()])
    code, text = run(['replay', str(bag), '--out', str(tmp_path / 'r'), '--no-figures'])
    assert code == 0, text
    s = _summary(tmp_path / 'r')
    for h in ('left', 'right'):
        c = s['recorded_comparison'][h]
        assert c['matched_by_stamp'] == s['handles'][h]['paired_samples'] > 90
        assert c['same_numbers'] is True and c['undecodable'] == 0


def _read_with_rosbags(folder):
    from rosbags.rosbag2 import Reader
    with Reader(Path(folder)) as r:
        topics = {c.topic: (c.msgtype, c.msgcount, c.digest) for c in r.connections}
        read = {}
        for c, _, _ in r.messages():
            read[c.topic] = read.get(c.topic, 0) + 1
    return topics, read


def _read_with_mcap(path):
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = {}
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return summary, counts


def test_synthetic_bags_are_rosbag2_folders_that_rosbags_and_mcap_read(tmp_path, typestore):
    code, text = run(['synthetic-bag', str(tmp_path / 'session'), '--seconds', '1',
                      '--rate-hz', '100'])
    assert code == 0 and '400 JointStates' in text
    folder = tmp_path / 'session'
    assert sorted(os.listdir(folder)) == ['metadata.yaml', 'session_0.mcap']
    info = yaml.safe_load((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['session_0.mcap']
    topics, read = _read_with_rosbags(folder)
    for h in ('left', 'right'):
        for s in ('motor', 'encoder'):
            assert topics[f'/{h}/{s}/joint_states'][:2] == (JS, 100)
            assert read[f'/{h}/{s}/joint_states'] == 100
    for topic, (msgtype, count, digest) in topics.items():
        assert topic.startswith('/') and read.get(topic, 0) == count
        # Jazzy's type hash, as rosbags computes it from the definition.
        assert digest == typestore.hash_rihs01(msgtype)
    by_name = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert by_name['/left/motor/joint_states']['message_count'] == 100
    assert by_name['/left/motor/joint_states']['topic_metadata']['offered_qos_profiles'][0][
        'reliability'] == 'best_effort'
    summary, counts = _read_with_mcap(folder / 'session_0.mcap')
    assert counts == read
    ch = next(c for c in summary.channels.values() if c.topic == '/left/motor/joint_states')
    assert ch.metadata['topic_type_hash'] == typestore.hash_rihs01(JS)
    assert yaml.safe_load(ch.metadata['offered_qos_profiles'])[0]['depth'] == 10
    # A path ending in .mcap is one file, read alone.
    code, _ = run(['synthetic-bag', str(tmp_path / 'one.mcap'), '--seconds', '0.5'])
    assert code == 0 and (tmp_path / 'one.mcap').is_file()
    assert _read_with_mcap(tmp_path / 'one.mcap')[1]['/right/encoder/joint_states'] == 100


def test_the_output_bag_carries_what_the_node_publishes(tmp_path, geometry):
    from rclpy.serialization import deserialize_message
    from sinaflex_master_msgs.msg import Dexterity, HandleKinematics
    from geometry_msgs.msg import PoseStamped
    from sinaflex_master_kinematics.core.evaluation import evaluate
    from sinaflex_master_kinematics.core.kinematics import HandleModel
    from sinaflex_master_kinematics.core.monitor import SingularityHysteresis
    bag = tmp_path / 'in'
    write_session(str(bag), geometry, seconds=30.0, rate_hz=20.0)
    out = tmp_path / 'outputs'
    code, text = run(['replay', str(bag), '--out', str(tmp_path / 'r'), '--no-figures',
                      '--write-bag', str(out), '--base-frame', 'my_base'])
    assert code == 0, text
    s = _summary(tmp_path / 'r')
    npz = np.load(tmp_path / 'r' / 'samples.npz')
    topics, read = _read_with_rosbags(out)
    assert sorted(os.listdir(out)) == ['metadata.yaml', 'outputs_0.mcap']
    assert set(topics) == {f'/{h}/{t}' for h in ('left', 'right')
                           for t in ('measured_cp', 'dexterity', 'kinematics')}
    assert _read_with_mcap(out / 'outputs_0.mcap')[1] == read
    from rosbags.rosbag2 import Reader
    msgs = {}
    with Reader(out) as r:
        for c, t, raw in r.messages():
            cls = {'measured_cp': PoseStamped, 'dexterity': Dexterity,
                   'kinematics': HandleKinematics}[c.topic.rsplit('/', 1)[1]]
            msgs.setdefault(c.topic, []).append((t, deserialize_message(bytes(raw), cls)))
    near_total = 0
    for h in ('left', 'right'):
        t_ns = npz[f'{h}_t_ns']
        assert read[f'/{h}/kinematics'] == len(t_ns) == s['handles'][h]['paired_samples']
        near = SingularityHysteresis().run(npz[f'{h}_translational'])
        near_total += sum(near)
        kin = [m for _, m in msgs[f'/{h}/kinematics']]
        dex = [m for _, m in msgs[f'/{h}/dexterity']]
        cp = [m for _, m in msgs[f'/{h}/measured_cp']]
        assert [t for t, _ in msgs[f'/{h}/kinematics']] == t_ns.tolist()
        assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in kin] == \
            t_ns.tolist()
        assert {m.header.frame_id for m in kin + dex + cp} == {'my_base'}
        assert {m.jacobian_frame for m in kin} == {'my_base'} and {m.handle for m in kin} == {h}
        assert [m.near_singular for m in kin] == near == [m.near_singular for m in dex]
        assert [m.within_limits for m in kin] == npz[f'{h}_within_limits'].tolist()
        model = HandleModel.from_geometry(geometry, h)
        for i in (0, len(kin) // 2, len(kin) - 1):
            st = evaluate(model, npz[f'{h}_q'][i])
            assert np.array_equal(np.asarray(kin[i].jacobian).reshape(6, 6),
                                  st.jacobian_rcm_base)
            assert np.array_equal(np.asarray(kin[i].jacobian_ee).reshape(6, 6),
                                  st.jacobian_ee_base)
            p = cp[i].pose.position
            assert [p.x, p.y, p.z] == st.p_base_ee_m.tolist()
            # The replay's batch and the node's one-configuration path agree to rounding.
            assert dex[i].manipulability == npz[f'{h}_manipulability'][i]
            assert dex[i].manipulability == pytest.approx(float(st.indices.manipulability),
                                                          rel=1e-12, abs=1e-11)
            assert kin[i].gripper_position == npz[f'{h}_gripper'][i]
    assert near_total > 0                     # the right handle passes below 0.1 here
    assert s['output_bag']['near_singular_samples']['right'] == near_total


def test_write_bag_into_the_input_is_refused(tmp_path, geometry, capsys):
    bag = tmp_path / 'in'
    write_session(str(bag), geometry, seconds=0.2, rate_hz=50.0)
    before = {f: hashlib.sha256((bag / f).read_bytes()).hexdigest() for f in os.listdir(bag)}
    for target in (bag, bag / 'inside', tmp_path / 'in' / '.'):
        code, _ = run(['replay', str(bag), '--out', str(tmp_path / 'r'), '--write-bag',
                       str(target)])
        err = capsys.readouterr().err
        assert code == EXIT_INPUT and 'input bag' in err and err.count('\n') == 1
    assert {f: hashlib.sha256((bag / f).read_bytes()).hexdigest()
            for f in os.listdir(bag)} == before


# --- damage -------------------------------------------------------------------------------

def _chunks(path):
    """(start, end, messages per topic) of every chunk, from the mcap library's index."""
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    topic = {c.id: c.topic for c in summary.channels.values()}
    out = []
    with open(path, 'rb') as f:
        data = f.read()
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        per = {}
        for cid, offset in ci.message_index_offsets.items():
            n = struct.unpack_from('<I', data, offset + 9 + 2)[0] // 16
            per[topic[cid]] = per.get(topic[cid], 0) + n
        out.append((ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, per))
    return out


@pytest.fixture(scope='module')
def chunked(tmp_path_factory, geometry):
    path = str(tmp_path_factory.mktemp('chunked') / 'session.mcap')
    write_session(path, geometry, seconds=2.0, rate_hz=200.0, chunk_size=8192)
    return path, _chunks(path)


@pytest.mark.parametrize('summary', ['intact', 'lost'])
@pytest.mark.parametrize('which', ['first', 'middle', 'last'])
def test_a_flipped_byte_loses_only_its_chunk(tmp_path, chunked, which, summary):
    path, chunks = chunked
    assert len(chunks) > 10
    k = {'first': 0, 'middle': len(chunks) // 2, 'last': len(chunks) - 1}[which]
    start, end, lost = chunks[k]
    data = bytearray(open(path, 'rb').read())
    data[(start + end) // 2] ^= 0x10
    if summary == 'lost':
        data[-8:] = b'\0' * 8                 # no footer magic: the summary is not trusted
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    code, text = run(['replay', str(bad), '--out', str(tmp_path / 'r'), '--no-figures'])
    assert code == EXIT_DAMAGED, text
    s = _summary(tmp_path / 'r')
    total = {}
    for _, _, per in chunks:
        for t, n in per.items():
            total[t] = total.get(t, 0) + n
    expected = {t: n - lost.get(t, 0) for t, n in total.items() if n - lost.get(t, 0)}
    assert s['messages_read_per_topic'] == expected
    assert s['damage']['messages_recovered'] == sum(expected.values())
    (d,) = s['damage']['ranges']
    assert d['offset'] == start and start < d['end'] <= chunks[k + 1][0] \
        if k + 1 < len(chunks) else d['offset'] == start


def test_garbage_over_a_chunk_header_resynchronises_on_the_next_chunk(tmp_path, chunked):
    path, chunks = chunked
    start, end, lost = chunks[3]
    data = bytearray(open(path, 'rb').read())
    rng = np.random.default_rng(3)
    data[start:start + 64] = rng.integers(0, 256, 64, dtype=np.uint8).tobytes()
    data[-8:] = b'\0' * 8
    bad = tmp_path / 'garbage.mcap'
    bad.write_bytes(bytes(data))
    code, _ = run(['replay', str(bad), '--out', str(tmp_path / 'r'), '--no-figures'])
    s = _summary(tmp_path / 'r')
    assert code == EXIT_DAMAGED
    total = sum(sum(per.values()) for _, _, per in chunks)
    assert s['damage']['messages_recovered'] == total - sum(lost.values())
    (d,) = s['damage']['ranges']
    assert d['offset'] == start and d['end'] == chunks[4][0]


def _patch_chunk(path, out, k, patch):
    """
    Copy the bag with chunk k's header or records changed by ``patch(header, records)``.

    Uncompressed chunks; the CRC set to 0 = not checked.
    """
    data = bytearray(open(path, 'rb').read())
    start, end, _ = _chunks(path)[k]
    b0 = start + 9
    t0, t1, usize, _ = struct.unpack_from('<QQQI', data, b0)
    n = struct.unpack_from('<I', data, b0 + 28)[0]
    o = b0 + 32 + n
    rlen = struct.unpack_from('<Q', data, o)[0]
    records = bytearray(data[o + 8:o + 8 + rlen])
    head = {'usize': usize}
    records = patch(head, records)
    data[b0:b0 + 28] = struct.pack('<QQQI', t0, t1, head['usize'], 0)
    data[o + 8:o + 8 + rlen] = records
    Path(out).write_bytes(bytes(data))


@pytest.fixture(scope='module')
def plain(tmp_path_factory, geometry):
    # Uncompressed chunks, so that the tests can edit the records in place.
    path = str(tmp_path_factory.mktemp('plain') / 'plain.mcap')
    write_session(path, geometry, seconds=1.0, rate_hz=100.0, chunk_size=8192,
                  compression='none')
    return path


def test_messages_on_undeclared_channels_are_damage_not_a_crash(tmp_path, plain):
    def patch(head, records):
        # The first message record of the chunk moves to channel 999 (never declared).
        assert records[0] == 0x05
        records[9:11] = struct.pack('<H', 999)
        return records
    bad = tmp_path / 'undeclared.mcap'
    _patch_chunk(plain, bad, 2, patch)
    code, _ = run(['replay', str(bad), '--out', str(tmp_path / 'r'), '--no-figures'])
    s = _summary(tmp_path / 'r')
    assert code == EXIT_DAMAGED
    (d,) = s['damage']['ranges']
    assert 'undeclared' in d['reason'] and '999 (1)' in d['reason'] and d['messages_lost'] == 1
    full = sum(sum(per.values()) for _, _, per in _chunks(plain))
    assert s['damage']['messages_recovered'] == full - 1


@pytest.mark.parametrize('usize, reason', [(1 << 40, 'over the limit'),
                                           (None, 'declares')])
def test_absurd_declared_sizes_are_damage(tmp_path, plain, usize, reason):
    def patch(head, records):
        head['usize'] = usize if usize is not None else head['usize'] + 1
        return records
    bad = tmp_path / 'absurd.mcap'
    _patch_chunk(plain, bad, 1, patch)
    code, _ = run(['replay', str(bad), '--out', str(tmp_path / 'r'), '--no-figures'])
    s = _summary(tmp_path / 'r')
    assert code == EXIT_DAMAGED and reason in s['damage']['reason']
    assert s['handles']['left']['paired_samples'] > 30


@pytest.mark.parametrize('compression', ['zstd', 'lz4'])
def test_decompression_bombs_stop_at_the_declared_size(compression):
    from sinaflex_master_analysis.bag.mcap_read import decompress_bounded
    zeros = bytes(64 << 20)
    if compression == 'zstd':
        import zstandard
        bomb = zstandard.ZstdCompressor(level=1).compress(zeros)
    else:
        import lz4.frame
        bomb = lz4.frame.compress(zeros)
    assert len(bomb) < 1 << 20
    with pytest.raises(ValueError, match='more'):
        decompress_bounded(compression, bomb, 1000)              # claims 1000 bytes
    with pytest.raises(ValueError, match='over the limit'):
        decompress_bounded(compression, bomb, 64 << 20, cap=1 << 20)
    with pytest.raises(ValueError, match='1000 times'):
        decompress_bounded(compression, bomb[:1000], 64 << 20)   # ratio over 1000
    # An ordinary chunk (2 bits of entropy a byte) comes back whole.
    data = np.random.default_rng(1).integers(0, 4, 1 << 21, dtype=np.uint8).tobytes()
    packed = zstandard.ZstdCompressor().compress(data) if compression == 'zstd' else \
        lz4.frame.compress(data)
    assert decompress_bounded(compression, packed, len(data)) == data


def test_a_split_bag_reads_every_file_and_a_damaged_one_stops_nothing(tmp_path, geometry):
    folder = tmp_path / 'split'
    folder.mkdir()
    names = []
    for k in range(3):
        name = f'split_{k}.mcap'
        write_session(str(folder / name), geometry, seconds=0.5, rate_hz=100.0,
                      layout='file')
        names.append(name)
    data = (folder / names[1]).read_bytes()
    first_chunk = _chunks(str(folder / names[1]))[0][0]
    (folder / names[1]).write_bytes(data[:first_chunk + 100])
    (folder / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': {
        'version': 9, 'storage_identifier': 'mcap', 'relative_file_paths': names}}))
    code, _ = run(['replay', str(folder), '--out', str(tmp_path / 'r'), '--no-figures'])
    s = _summary(tmp_path / 'r')
    assert code == EXIT_DAMAGED
    assert [d['file'] for d in s['damage']['ranges']] == [str(folder / names[1])]
    n = sum(v for t, v in s['messages_read_per_topic'].items() if 'joint_states' in t)
    assert n == 400                         # files 0 and 2 whole; file 1 lost its chunk


def test_a_glitch_sample_is_rejected_as_the_node_rejects_it(tmp_path, typestore, geometry):
    from sinaflex_master_kinematics.core.geometry import default_geometry_path
    doc = yaml.safe_load(open(default_geometry_path()).read())
    doc['transmissions']['motor']['theta1']['ratio'] = 0.5      # 1e308 / 0.5 overflows
    geo = tmp_path / 'geometry.yaml'
    geo.write_text(yaml.safe_dump(doc))
    bag = _rosbags_session(tmp_path / 'rec', typestore, geometry, glitch=('left', 40))
    code, text = run(['replay', str(bag), '--geometry', str(geo), '--out',
                      str(tmp_path / 'r'), '--no-figures'])
    assert code == 0, text
    s = _summary(tmp_path / 'r')
    rejected = s['handles']['left']['rejected']
    assert sum(rejected.values()) >= 1
    assert set(rejected) <= {'non_finite_output', 'non_finite_position'}
    assert s['handles']['right']['rejected'] == {}


def test_the_replays_defaults_are_the_nodes():
    from sinaflex_master_analysis.replay import options
    from sinaflex_master_kinematics.core.monitor import SingularityHysteresis
    from sinaflex_master_kinematics.ros.node_parameters import BY_NAME
    assert options.DEFAULT_PAIRING_POLICY == BY_NAME['pairing_policy'].default
    assert options.DEFAULT_PAIRING_TIMEOUT_S == BY_NAME['pairing_timeout_s'].default
    assert options.DEFAULT_MAX_SKEW_S == BY_NAME['max_skew_s'].default
    assert options.DEFAULT_BASE_FRAME == BY_NAME['base_frame'].default
    h = SingularityHysteresis()
    assert (h.index, h.enter, h.leave) == (
        BY_NAME['singularity_index'].default, BY_NAME['singularity_enter_threshold'].default,
        BY_NAME['singularity_leave_threshold'].default)


def test_cycle_pairing_equals_the_nodes_timer_driven_pairer(tmp_path, geometry):
    # The node runs HandlePairer('cycle') and calls expire() from a timer; the replay drives
    # the same pairer by log time, as an ideal timer would: a waiting sample expires as soon
    # as its timeout has passed, before any later sample. A session where encoder samples go
    # missing and arrive late (so that the timeout matters) must pair the same either way.
    from sinaflex_master_analysis.replay.pipeline import pair_handle, read_bag
    from sinaflex_master_kinematics.core.kinematics import HandleModel
    from sinaflex_master_kinematics.core.pairing import (HandlePairer, PairedSample,
                                                         validate_sample)
    from sinaflex_master_analysis.bag.mcap_write import BagWriter
    from sinaflex_master_analysis.bag.cdr import FixedLayout
    rng = np.random.default_rng(7)
    events = []                                     # (log time, stream, stamp, positions)
    for k in range(400):
        t = T0_NS + k * 1_000_000
        motor, enc = driver_readings(geometry, 'left', k / 1000)
        events.append((t, 'motor', t, motor))
        if rng.random() < 0.8:                      # 20 % of the cycles lose the encoder
            lag = int(rng.choice([100_000, 3_030_000, 7_070_000]))   # no ties in log time
            events.append((t + lag, 'encoder', t + lag // 2, enc))
    events.sort(key=lambda e: e[0])
    bag = tmp_path / 'jitter.mcap'
    with BagWriter(str(bag), layout='file') as w:
        for stream, names in (('motor', MOTOR), ('encoder', ENCODER)):
            lay = FixedLayout(JS, {'header.frame_id': '', 'name': list(names),
                                   'position': len(names), 'velocity': 0, 'effort': 0})
            mine = [e for e in events if e[1] == stream]
            st = np.array([e[2] for e in mine])
            rows = lay.encode(len(mine), {'header.stamp.sec': st // 10**9,
                                          'header.stamp.nanosec': st % 10**9,
                                          'position': np.array([e[3] for e in mine])})
            cid = w.add_topic(f'/left/{stream}/joint_states', JS)
            w.write_samples(np.array([e[0] for e in mine]), [(cid, rows)])
    topics = ['/left/motor/joint_states', '/left/encoder/joint_states']
    collector, *_ = read_bag(str(bag), topics, [])
    model = HandleModel.from_geometry(geometry, 'left')
    paired, _, _ = pair_handle(model, collector.data[topics[0]], collector.data[topics[1]],
                               'cycle', 20_000_000)
    pairer, expected = HandlePairer('cycle', 20_000_000), []
    for log_time, stream, stamp, pos in events:
        due = pairer.pending_since_ns + pairer.timeout_ns + 1
        if pairer.pending is not None and due <= log_time:     # the ideal timer fires
            expected.append(pairer.expire(due))
        names = MOTOR if stream == 'motor' else ENCODER
        expected.append(pairer.offer(validate_sample(geometry, stream, stamp, names, pos),
                                     log_time))
    expected.append(pairer.expire(1 << 62))
    expected = [p for p in expected if type(p) is PairedSample]
    t, q, _, skew = paired.arrays()
    assert len(expected) > 350
    assert t.tolist() == [p.stamp_ns for p in expected]
    assert skew.tolist() == [p.skew_ns for p in expected]
    assert [tuple(r) for r in q.tolist()] == [p.q for p in expected]
