"""sinaflex-workspace replay: rosbag2-layout bags, second readers, damage, pairing parity."""

import io
import json
import os
import re
import shutil
import sqlite3

import numpy as np
import pytest

from bag_factory import T0_NS, write_session
from sinaflex_master_analysis.bag.cdr import FixedLayout
from sinaflex_master_analysis.bag.joint_states import decode_joint_states_bulk, top_level_fields
from sinaflex_master_analysis.bag.mcap_read import McapScan
from sinaflex_master_analysis.bag.mcap_write import BagWriter
from sinaflex_master_kinematics.wire.joint_state_cdr import decode_joint_state
from sinaflex_master_analysis.cli import EXIT_DAMAGED, EXIT_INPUT, main
from sinaflex_master_analysis.replay.pipeline import (gc_paused, pair_handle, read_bag,
                                                      run_per_handle)
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel
from sinaflex_master_kinematics.core.pairing import HandlePairer, Rejection, validate_sample


@pytest.fixture(scope='module')
def geometry():
    return load_geometry()


@pytest.fixture(scope='module')
def session(tmp_path_factory, geometry):
    path = str(tmp_path_factory.mktemp('bag') / 'session.mcap')
    written = write_session(path, geometry, seconds=2.0, rate_hz=200.0, nan_every=40,
                            chunk_size=16384)
    return path, written


def _add_left_pair(writer, chans, t, encoder_lag_ns, theta3):
    """One motor and one encoder JointState of the left handle (an mcap Writer)."""
    from rclpy.serialization import serialize_message
    from sinaflex_master_kinematics.ros.conversions import make_joint_state
    writer.add_message(chans['motor'], t, serialize_message(make_joint_state(
        t, ['theta1', 'theta2', 'theta3'], [0.1, 0.2, theta3])), t)
    te = t + encoder_lag_ns
    writer.add_message(chans['encoder'], te, serialize_message(make_joint_state(
        te, ['yaw', 'pitch', 'roll', 'gripper'], [0.1, 0.2, 0.3, 0.1])), te)


def _replay_left(bag, tmp_path):
    """Replay the left handle of a bag (no figures); its summary.json."""
    code, text = run(['replay', str(bag), '--handle', 'left', '--out', str(tmp_path / 'r'),
                      '--no-figures'])
    assert code == 0, text
    return json.loads((tmp_path / 'r' / 'summary.json').read_text())


def run(argv):
    out = io.StringIO()
    return main(argv, out=out), out.getvalue()


def test_the_bag_has_the_rosbag2_layout(session):
    path, _ = session
    scan = McapScan(path, lambda *a: None).run()
    assert scan.damage == []
    assert scan.header['profile'] == 'ros2'
    assert 'rosbag2' in scan.metadata and 'serialized_metadata' in scan.metadata['rosbag2']
    js = [s for s in scan.schemas.values() if s.name == 'sensor_msgs/msg/JointState'][0]
    text = js.data.decode()
    assert js.encoding == 'ros2msg' and 'MSG: std_msgs/Header' in text
    assert 'MSG: builtin_interfaces/Time' in text
    ch = next(c for c in scan.channels.values() if c.topic == '/left/motor/joint_states')
    assert ch.message_encoding == 'cdr' and 'offered_qos_profiles' in ch.metadata


def test_decoded_values_match_two_other_readers(tmp_path, geometry):
    # rosbags rejects the slack bytes rclpy leaves after an empty last array (it wants the
    # exact size), so this bag fills velocity and effort; mcap-ros2 reads either.
    path = str(tmp_path / 'full.mcap')
    write_session(path, geometry, seconds=0.5, rate_hz=100.0, fill_velocity=True,
                  extra_topics=False)
    ours = {}

    def on(ch, lt, payload):
        ours.setdefault(ch.topic, []).append((lt, decode_joint_state(bytes(payload))))
    McapScan(path, on).run()
    from pathlib import Path

    from rosbags.highlevel import AnyReader
    with AnyReader([Path(path)]) as reader:
        seen = {}
        for conn, t, raw in reader.messages():
            m = reader.deserialize(raw, conn.msgtype)
            lt, d = ours[conn.topic][seen.setdefault(conn.topic, 0)]
            seen[conn.topic] += 1
            assert lt == t
            assert (d['sec'], d['nanosec']) == (m.header.stamp.sec, m.header.stamp.nanosec)
            assert d['frame_id'] == m.header.frame_id and d['name'] == list(m.name)
            for f in ('position', 'velocity', 'effort'):
                assert np.array_equal(d[f], getattr(m, f))
    from mcap_ros2.reader import read_ros2_messages
    counts = {}
    for m in read_ros2_messages(path):
        i = counts.setdefault(m.channel.topic, 0)
        counts[m.channel.topic] += 1
        _, d = ours[m.channel.topic][i]
        assert d['name'] == list(m.ros_msg.name)
        assert np.array_equal(d['position'], m.ros_msg.position)


def test_bulk_and_single_message_decoders_agree_on_every_field(session):
    path, _ = session
    payloads = {}
    McapScan(path, lambda ch, lt, p: payloads.setdefault(ch.topic, []).append(
        (lt, bytes(p)))).run()
    for topic, items in payloads.items():
        if 'joint_states' not in topic:
            continue
        data = [p for _, p in items]
        batch = decode_joint_states_bulk(data, [lt for lt, _ in items])
        for i, p in enumerate(data):
            d = decode_joint_state(p)
            assert batch.stamp_ns[i] == d['sec'] * 10**9 + d['nanosec']
            assert batch.names[i] == tuple(d['name'])
            assert np.array_equal(batch.positions[i], d['position'], equal_nan=True)
    # rclpy's own deserialiser (the real typesupport) as the reference of the CDR layout.
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    for p in data[:50]:
        m = deserialize_message(p, JointState)
        d = decode_joint_state(p)
        assert d['name'] == list(m.name)
        assert np.array_equal(d['position'], np.array(m.position), equal_nan=True)


def test_replay_outputs_and_recomputed_values(session, geometry, tmp_path):
    path, written = session
    out = tmp_path / 'r'
    code, text = run(['replay', path, '--out', str(out), '--no-figures'])
    assert code == 0, text
    s = json.loads((out / 'summary.json').read_text())
    assert s['messages_read_per_topic']['/left/motor/joint_states'] == 400
    assert s['messages_read_per_topic']['/chatter'] > 0          # listed, not decoded
    for h in ('left', 'right'):
        d = s['handles'][h]
        assert d['rejected']['non_finite_position'] == 10         # every 40th encoder sample
        assert d['paired_samples'] > 380          # one per driver cycle (cycle policy)
    npz = np.load(out / 'samples.npz')
    model = HandleModel.from_geometry(geometry, 'left')
    st = evaluate(model, npz['left_q'])
    assert np.array_equal(st.p_base_ee_m, npz['left_p_ee_m'])
    assert np.allclose(st.indices.manipulability, npz['left_manipulability'], rtol=1e-12)
    code, _ = run(['replay', path, '--out', str(tmp_path / 'fig')])
    html = (tmp_path / 'fig' / 'report.html').read_text()
    assert code == 0
    assert len(re.findall(r'<img alt="[^"<>]*" src="data:image/png;base64,', html)) == 4
    for fig in ('timeline.png', 'paths.png', 'coverage.png', 'histograms.png'):
        assert (tmp_path / 'fig' / fig).stat().st_size > 1000
    rows = (out / 'samples.csv').read_text().splitlines()
    assert len(rows) == 1 + s['handles']['left']['paired_samples'] + \
        s['handles']['right']['paired_samples']
    # The CSV (written by one process per handle) holds the NPZ's numbers to 9 digits.
    header = rows[0].split(',')
    for h in ('left', 'right'):
        table = np.array([r.split(',')[1:] for r in rows[1:] if r.startswith(h + ',')],
                         dtype=float)
        col = {c: table[:, k] for k, c in enumerate(header[1:])}
        assert np.allclose(col['t_s'], npz[f'{h}_t_ns'] / 1e9, rtol=0, atol=1e-6)
        assert np.allclose(col['theta2'], npz[f'{h}_q'][:, 1], rtol=1e-8, atol=1e-12)
        assert np.allclose(col['ee_z_m'], npz[f'{h}_p_ee_m'][:, 2], rtol=1e-8, atol=1e-12)
        assert np.allclose(col['manipulability'], npz[f'{h}_manipulability'], rtol=1e-8)
        assert np.array_equal(col['within_limits'], npz[f'{h}_within_limits'])


def _square(k):
    if k == 2:
        raise ValueError('job 2 failed')
    return k * k, os.getpid()


def test_per_handle_jobs_run_in_parallel_and_report_failures():
    results = run_per_handle(_square, 2, workers=2)
    assert [r[0] for r in results] == [0, 1]
    assert all(r[1] != os.getpid() for r in results)      # in worker processes
    assert run_per_handle(_square, 2, workers=1)[1] == (1, os.getpid())
    with pytest.raises(ValueError, match='job 2 failed'):
        run_per_handle(_square, 3, workers=2)


def test_gc_paused_restores_the_collector():
    import gc
    assert gc.isenabled()
    with gc_paused():
        assert not gc.isenabled()
    assert gc.isenabled()


def test_chunk_batches_decode_like_one_message_at_a_time(session, geometry):
    # read_bag gathers each chunk's payloads into (k, L) arrays (McapScan.on_batch); the
    # one-message-at-a-time path (on_message, as for .db3 bags) must give the same samples.
    from sinaflex_master_analysis.replay import pipeline as replay
    path, _ = session
    topics = ['/left/motor/joint_states', '/left/encoder/joint_states']
    batched, *_ = read_bag(path, topics, [])
    single = replay._Collector(topics, [])
    scan = McapScan(path, single.on_message)
    single.scan, scan.wanted = scan, single.wanted_channel
    scan.run()
    for t in topics:
        single.flush(t)
    for t, stream in zip(topics, ('motor', 'encoder')):
        a = replay._validated(geometry, stream, batched.data[t])
        b = replay._validated(geometry, stream, single.data[t])
        assert len(a[0]) > 300 and np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
        assert np.array_equal(a[2], b[2], equal_nan=True)
        assert [r and r.reason for r in a[3]] == [r and r.reason for r in b[3]]
        assert batched.data[t].malformed == single.data[t].malformed


def test_pairing_equals_the_nodes_pairer_on_the_same_sequence(session, geometry):
    path, written = session
    collector, *_ = read_bag(path, ['/left/motor/joint_states', '/left/encoder/joint_states'],
                             [])
    model = HandleModel.from_geometry(geometry, 'left')
    paired, rejected, _ = pair_handle(model, collector.data['/left/motor/joint_states'],
                                      collector.data['/left/encoder/joint_states'], 'on_any',
                                      20_000_000)
    # The node's path: the same messages, in the order they were written, one by one.
    pairer, expected = HandlePairer('on_any', 20_000_000), []
    for h, stream, stamp, names, pos in written:
        if h != 'left':
            continue
        sample = validate_sample(geometry, stream, stamp, names, pos)
        if isinstance(sample, Rejection):
            continue
        r = pairer.offer(sample)
        if r is not None and not isinstance(r, Rejection):
            expected.append(r)
    t, q, grip, skew = paired.arrays()
    assert t.tolist() == [p.stamp_ns for p in expected]
    assert [tuple(r) for r in q.tolist()] == [p.q for p in expected]
    assert grip.tolist() == [p.gripper_rad for p in expected]
    assert skew.tolist() == [p.skew_ns for p in expected]


def test_written_mcap_reads_back_with_both_readers(session, tmp_path):
    path, _ = session
    out_bag = tmp_path / 'computed'
    code, _ = run(['replay', path, '--out', str(tmp_path / 'r'), '--no-figures',
                   '--write-bag', str(out_bag)])
    assert code == 0
    out_mcap = out_bag / 'computed_0.mcap'
    from mcap_ros2.reader import read_ros2_messages
    topics = {}
    for m in read_ros2_messages(str(out_mcap)):
        topics[m.channel.topic] = topics.get(m.channel.topic, 0) + 1
    assert set(topics) == {f'/{h}/{t}' for h in ('left', 'right')
                           for t in ('measured_cp', 'dexterity', 'kinematics')}
    from pathlib import Path

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([Path(out_mcap)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        n = sum(1 for conn, _, raw in r.messages()
                if r.deserialize(raw, conn.msgtype) is not None)
    assert n == sum(topics.values())
    # Recorded kinematics in a bag are compared with the recomputed ones.
    merged = tmp_path / 'with_kinematics.mcap'
    _merge(path, str(out_mcap), str(merged))
    code, _ = run(['replay', str(merged), '--out', str(tmp_path / 'r2'), '--no-figures'])
    s = json.loads((tmp_path / 'r2' / 'summary.json').read_text())
    c = s['recorded_comparison']['left']
    assert c['matched_by_stamp'] > 0 and c['same_numbers'] is True


def _merge(a, b, out):
    """Write a bag with the messages of a and b (as a session recorded with the node running)."""
    from mcap.reader import make_reader
    with BagWriter(out, layout='file') as w:
        for src in (a, b):
            with open(src, 'rb') as f:
                for schema, channel, message in make_reader(f).iter_messages():
                    cid = w.add_topic(channel.topic, schema.name)
                    w.write(cid, message.log_time, message.data)


@pytest.mark.parametrize('fraction', [0.35, 0.6, 0.97])
def test_truncated_bags_keep_what_was_read(session, tmp_path, fraction):
    path, _ = session
    data = open(path, 'rb').read()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:int(len(data) * fraction)])
    code, text = run(['replay', str(cut), '--out', str(tmp_path / 'r'), '--no-figures'])
    assert code == EXIT_DAMAGED
    s = json.loads((tmp_path / 'r' / 'summary.json').read_text())
    assert 0 < s['damage']['offset'] <= int(len(data) * fraction)
    assert s['damage']['messages_recovered'] > 0
    assert s['handles']['left']['paired_samples'] > 0
    # A cut inside the summary section (after DataEnd) loses no message, but is still damage.
    full = McapScan(path, lambda *a: None).run()
    assert s['damage']['messages_recovered'] <= sum(full.counts.values())
    if fraction < 0.9:
        assert s['damage']['messages_recovered'] < sum(full.counts.values())


def test_flipped_bytes_are_reported_as_damage(session, tmp_path):
    path, _ = session
    data = bytearray(open(path, 'rb').read())
    data[len(data) // 2] ^= 0xFF           # inside a chunk: its CRC no longer matches
    bad = tmp_path / 'flipped.mcap'
    bad.write_bytes(bytes(data))
    code, _ = run(['replay', str(bad), '--out', str(tmp_path / 'r'), '--no-figures'])
    assert code == EXIT_DAMAGED
    s = json.loads((tmp_path / 'r' / 'summary.json').read_text())
    assert 'CRC' in s['damage']['reason'] or 'cannot be read' in s['damage']['reason']


@pytest.mark.parametrize('content, message', [
    (None, 'no such file'), (b'', 'empty file'), (b'hello world, not a bag', 'not an MCAP'),
])
def test_unreadable_inputs(tmp_path, capsys, content, message):
    p = tmp_path / 'x.mcap'
    if content is not None:
        p.write_bytes(content)
    code, _ = run(['replay', str(p), '--out', str(tmp_path / 'r')])
    assert code == EXIT_INPUT and message in capsys.readouterr().err
    assert not (tmp_path / 'r' / 'summary.json').exists()


def test_no_matching_topics_lists_what_is_there(session, tmp_path, capsys):
    path, _ = session
    code, _ = run(['replay', path, '--handle', 'left', '--motor-topic', 'left=/nothing',
                   '--encoder-topic', 'left=/none', '--out', str(tmp_path / 'r')])
    err = capsys.readouterr().err
    assert code == EXIT_INPUT
    assert '/left/motor/joint_states (sensor_msgs/msg/JointState): 400 messages' in err
    assert '/chatter (std_msgs/msg/String)' in err


def test_mismatched_schema_is_an_error(tmp_path, capsys):
    p = tmp_path / 'wrong.mcap'
    with BagWriter(str(p), layout='file') as w:
        cid = w.add_topic('/left/motor/joint_states', 'std_msgs/msg/String')
        w.write(cid, T0_NS, FixedLayout('std_msgs/msg/String', {'data': 'x'}).encode(1, {})[0])
    code, _ = run(['replay', str(p), '--out', str(tmp_path / 'r')])
    assert code == EXIT_INPUT
    assert 'carries std_msgs/msg/String, expected sensor_msgs/msg/JointState' in \
        capsys.readouterr().err


def test_other_writers_schema_text_and_library_fallback(tmp_path, geometry):
    # A writer that embeds a shorter schema (no comments, dependencies in another order) is
    # still the standard layout; one with an extra field goes through the library decoder.
    short = ('std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n'
             'float64[] effort\n')
    assert top_level_fields(short) == top_level_fields(
        '# comment\nstd_msgs/Header header # c\nstring[] name\nfloat64[] position\n'
        'float64[] velocity\nfloat64[] effort\n')
    from mcap.writer import Writer
    p = tmp_path / 'other.mcap'
    with open(p, 'wb') as f:
        w = Writer(f)
        w.start(profile='ros2', library='other-writer')
        deps = ('=' * 80 + '\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n'
                + '=' * 80 + '\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\n'
                'string frame_id\n')
        sid = w.register_schema('sensor_msgs/msg/JointState', 'ros2msg',
                                (short + deps).encode())
        chans = {s: w.register_channel(f'left/{s}/joint_states', 'cdr', sid)
                 for s in ('motor', 'encoder')}
        for k in range(50):
            t = T0_NS + k * 5_000_000
            _add_left_pair(w, chans, t, 1000, 0.3)
        w.finish()
    s = _replay_left(p, tmp_path)
    assert s['handles']['left']['paired_samples'] == 50      # one per cycle
    assert 'numpy bulk' in s['handles']['left']['decoded_by']['/left/motor/joint_states']


def test_sqlite3_bag_through_rosbags(tmp_path, geometry, session):
    # Convert the MCAP session to a rosbag2 sqlite3 bag with rosbags' writer.
    from pathlib import Path

    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    from mcap.reader import make_reader
    path, _ = session
    folder = tmp_path / 'db3bag'
    ts = get_typestore(Stores.ROS2_JAZZY)
    with Writer(Path(folder), version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {}
        with open(path, 'rb') as f:
            for schema, channel, message in make_reader(f).iter_messages():
                if 'joint_states' not in channel.topic:
                    continue
                if channel.topic not in conns:
                    conns[channel.topic] = w.add_connection(channel.topic, schema.name,
                                                            typestore=ts)
                w.write(conns[channel.topic], message.log_time, message.data)
    assert any(f.endswith('.db3') for f in os.listdir(folder))
    sqlite3.connect(str(next(folder.glob('*.db3')))).close()
    code, text = run(['replay', str(folder), '--out', str(tmp_path / 'r'), '--no-figures'])
    assert code == 0, text
    s = json.loads((tmp_path / 'r' / 'summary.json').read_text())
    assert s['handles']['left']['paired_samples'] > 380
    shutil.rmtree(folder)


def test_topics_without_a_decodable_schema_are_listed_not_fatal(tmp_path, geometry):
    # A service-event topic and a channel without a schema (schema id 0) beside the joints.
    from mcap.writer import Writer

    from sinaflex_master_analysis.bag.cdr import message_definition
    p = tmp_path / 'mixed.mcap'
    with open(p, 'wb') as f:
        w = Writer(f)
        w.start(profile='ros2', library='rosbag2')
        js = w.register_schema('sensor_msgs/msg/JointState', 'ros2msg',
                               message_definition('sensor_msgs/msg/JointState').encode())
        svc = w.register_schema('rcl_interfaces/srv/GetParameters_Event', 'ros2msg',
                                b'# not parseable here\nservice_msgs/ServiceEventInfo info\n')
        c_svc = w.register_channel('/node/get_parameters/_service_event', 'cdr', svc)
        c_raw = w.register_channel('/raw_blob', 'cdr', 0)
        chans = {s: w.register_channel(f'left/{s}/joint_states', 'cdr', js)
                 for s in ('motor', 'encoder')}
        for k in range(30):
            t = T0_NS + k * 5_000_000
            w.add_message(c_svc, t, b'\x00\x01\x00\x00garbage', t)
            w.add_message(c_raw, t, b'\xde\xad\xbe\xef', t)
            _add_left_pair(w, chans, t, 1, 0.4)
        w.finish()
    s = _replay_left(p, tmp_path)
    assert s['messages_read_per_topic']['/raw_blob'] == 30
    assert s['topic_types']['/raw_blob'] == '(no schema)'
    assert s['topic_types']['/node/get_parameters/_service_event'] == \
        'rcl_interfaces/srv/GetParameters_Event'
    assert s['handles']['left']['paired_samples'] == 30


def test_a_valid_but_empty_bag(tmp_path, capsys):
    p = tmp_path / 'empty.mcap'
    BagWriter(str(p), layout='file').close()
    code, _ = run(['replay', str(p), '--out', str(tmp_path / 'r')])
    err = capsys.readouterr().err
    assert code == EXIT_INPUT and 'no messages on the expected topics' in err
    assert '(no topics)' in err


def test_library_decoder_agrees_with_the_bulk_decoder(session):
    from sinaflex_master_analysis.replay.pipeline import _library_decode
    path, _ = session
    items, schema = [], {}

    def on(ch, lt, p):
        if ch.topic == '/left/encoder/joint_states':
            items.append((lt, bytes(p)))
    scan = McapScan(path, on).run()
    schema = next(s for s in scan.schemas.values() if s.name == 'sensor_msgs/msg/JointState')
    payloads, times = [p for _, p in items], [t for t, _ in items]
    bulk = decode_joint_states_bulk(payloads, times)
    lib = _library_decode(schema, payloads, times)
    assert np.array_equal(bulk.stamp_ns, lib.stamp_ns)
    assert bulk.names == lib.names
    for a, b in zip(bulk.positions, lib.positions):
        assert np.array_equal(a, b, equal_nan=True)


def test_time_window(session, tmp_path):
    path, _ = session
    code, _ = run(['replay', path, '--start', '0.5', '--end', '1.0', '--handle', 'left',
                   '--out', str(tmp_path / 'w'), '--no-figures'])
    assert code == 0
    s = json.loads((tmp_path / 'w' / 'summary.json').read_text())
    t = np.load(tmp_path / 'w' / 'samples.npz')['left_t_ns']
    assert t.min() >= T0_NS + 0.5e9 - 1e6 and t.max() <= T0_NS + 1.0e9 + 1e6
    assert 90 < s['handles']['left']['paired_samples'] < 110       # ~0.5 s x 200 Hz


def test_time_below_and_coverage_by_hand(geometry):
    from sinaflex_master_analysis.reports.replay import coverage, time_below
    from sinaflex_master_analysis.workspace.sweep import grid_positions, make_grid
    t = np.array([0, 10, 20, 30, 40, 1040]) * 1_000_000          # ns
    v = np.array([0.5, 0.05, 0.06, 0.5, 0.05, 0.5])
    # below 0.1 from 10 to 30 ms (20 ms) and from 40 ms on, a gap capped at 0.1 s
    assert time_below(t, v, 0.1) == pytest.approx(0.020 + 0.1)
    model = HandleModel.from_geometry(geometry, 'right')
    reach, _ = grid_positions(model, make_grid(geometry))
    full, _ = coverage(model, reach)
    assert full['fraction'] == 1.0
    half, _ = coverage(model, reach[reach[:, 0] < np.median(reach[:, 0])])
    assert 0.3 < half['fraction'] < 0.7
    none, _ = coverage(model, np.zeros((0, 3)))
    assert none['fraction'] == 0.0


def test_synthetic_bag_command_writes_a_session_replay_reads(tmp_path):
    bag = str(tmp_path / 'synthetic.mcap')
    code, text = run(['synthetic-bag', bag, '--seconds', '1', '--rate-hz', '100',
                      '--nan-every', '25'])
    assert code == 0 and '400 JointStates' in text
    code, text = run(['replay', bag, '--out', str(tmp_path / 'r'), '--no-figures'])
    assert code == 0, text
    s = json.loads((tmp_path / 'r' / 'summary.json').read_text())
    assert s['messages_read_per_topic']['/right/encoder/joint_states'] == 100
    assert s['handles']['right']['rejected'] == {'non_finite_position': 4}
    assert s['handles']['left']['paired_samples'] > 90
    code, _ = run(['synthetic-bag', str(tmp_path / 'nope' / 'x.mcap')])
    assert code == EXIT_INPUT


@pytest.mark.parametrize('batched', [True, False])
def test_damage_inside_a_chunk_keeps_the_messages_before_it(batched):
    # A chunk whose 4th record runs past its end: the three messages before are handed over
    # (per chunk batch or one by one), then the damage is raised with the chunk's offset.
    import struct
    from sinaflex_master_analysis.bag import mcap_read as bag_io
    ch = bag_io.Channel(7, 1, 'left/motor/joint_states', 'cdr')
    got = []
    scan = McapScan('unused.mcap', lambda c, t, p: got.append((t, bytes(p))),
                    on_batch=(lambda c, chunk, ts, a, b: got.extend(
                        (t, chunk[i:j].tobytes()) for t, i, j in zip(ts, a, b)))
                    if batched else None)
    scan._declare_channel(ch)
    records = b''
    for k in range(3):
        payload = bytes([k]) * (5 + k)
        body = struct.pack('<HIQQ', 7, k, 1000 + k, 1000 + k) + payload
        records += bytes([bag_io.OP_MESSAGE]) + struct.pack('<Q', len(body)) + body
    records += bytes([bag_io.OP_MESSAGE]) + struct.pack('<Q', 10_000) + b'\x00' * 30
    with pytest.raises(bag_io._Broken) as broken:
        scan._chunk_records(records, 4321)
    assert broken.value.start == 4321 and 'past the end' in broken.value.reason
    assert got == [(1000 + k, bytes([k]) * (5 + k)) for k in range(3)]
    assert scan.counts == {7: 3}


def test_log_time_span_equals_the_sorted_log_times(session):
    # The CLI's window origin and duration come from the blocks without sorting them.
    path, _ = session
    topics = ['/left/motor/joint_states', '/left/encoder/joint_states']
    collector, *_ = read_bag(path, topics, [])
    for t in topics:
        td = collector.data[t]
        _, lt = td.in_file_order()
        assert td.log_time_span() == (int(lt[0]), int(lt.min()), int(lt.max()))
