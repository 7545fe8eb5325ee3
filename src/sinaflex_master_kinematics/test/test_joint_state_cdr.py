"""Raw JointState payloads: the per-stream reader against rclpy's own (de)serializer."""

import math

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from sinaflex_master_kinematics.ros.conversions import joint_state_values, make_joint_state
from sinaflex_master_kinematics.wire.joint_state_cdr import (JointStateReader, TooManyNames,
                                                             decode_joint_state)


def payload(stamp_ns, names, positions, frame_id='', velocity=(), effort=()):
    msg = make_joint_state(stamp_ns, names, positions, frame_id)
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return serialize_message(msg), msg


def read_values(reader, raw):
    """(stamp [ns], names, positions as a list) of one read, as joint_state_values gives."""
    sec, nanosec, names, positions, _, _ = reader.read(raw)
    return sec * 1_000_000_000 + nanosec, names, list(positions)


def test_reader_equals_the_message_values_over_a_stream(rng):
    reader = JointStateReader()
    names = ['theta2', 'theta1', 'theta3', 'extra_joint']
    for i in range(300):
        values = rng.normal(size=4).tolist()
        raw, msg = payload(1_797_000_000_000_000_000 + 1_000_000 * i, names, values, 'base')
        stamp, got_names, got = read_values(reader, raw)
        want = joint_state_values(msg)
        assert (stamp, list(got_names), got) == want


def test_a_change_of_names_or_layout_is_decoded_afresh():
    reader = JointStateReader()
    first = reader.read(payload(5, ['yaw', 'pitch', 'roll'], [1.0, 2.0, 3.0])[0])
    # Same length, other names: the template must not be reused.
    other = reader.read(payload(6, ['yaw', 'pitch', 'rolx'], [1.0, 2.0, 3.0])[0])
    assert first[2] == ('yaw', 'pitch', 'roll') and other[2] == ('yaw', 'pitch', 'rolx')
    # Velocity added: another layout.
    third = reader.read(payload(7, ['yaw', 'pitch', 'roll'], [4.0, 5.0, 6.0],
                                velocity=[0.1, 0.2, 0.3])[0])
    assert third == (0, 7, ('yaw', 'pitch', 'roll'), (4.0, 5.0, 6.0), (0.1, 0.2, 0.3), ())
    # Velocities and efforts, read through the template from the second message on.
    for stamp in (8, 9):
        raw, msg = payload(stamp, ['yaw', 'pitch', 'roll'], [1.5, 2.5, 3.5],
                           velocity=[0.5, -0.5, 0.25], effort=[1.0, 2.0, -3.0])
        assert reader.read(raw) == (0, stamp, ('yaw', 'pitch', 'roll'), (1.5, 2.5, 3.5),
                                    (0.5, -0.5, 0.25), (1.0, 2.0, -3.0))
    # And back to the first layout.
    assert reader.read(payload(10, ['yaw', 'pitch', 'roll'], [7.0, 8.0, 9.0])[0])[3] == \
        (7.0, 8.0, 9.0)


def test_one_reader_over_random_layouts_with_garbage_padding_equals_rclpy(rng):
    # The reader keeps one layout and reads the next payload of the same size with it: a
    # payload of another structure (names, counts, frame id) of the same size must not pass
    # as the kept one, and bytes outside the structure and the values (padding, slack:
    # uninitialised in Fast DDS's output) must not matter.
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    reader = JointStateReader()
    layouts = [(('theta1', 'theta2', 'theta3'), ''), (('theta1', 'theta2', 'theta4'), ''),
               (('yaw', 'pitch', 'roll', 'gripper'), 'base'), (('yaw', 'pitch'), 'base'),
               (('a', 'bb', 'ccc'), 'x'), (('a', 'bb', 'cc'), 'xy')]
    for i in range(400):
        names, frame_id = layouts[rng.integers(len(layouts))]
        n = len(names)
        velocity = rng.normal(size=n) if rng.random() < 0.3 else ()
        effort = rng.normal(size=n) if rng.random() < 0.2 else ()
        raw, _ = payload(1_797_000_000_000_000_000 + i, list(names), rng.normal(size=n),
                         frame_id, velocity, effort)
        d = decode_joint_state(raw)
        kept = sorted(d['content'] + [(4, 12)] + [(o, o + 8 * k) for o, k in d['offsets']])
        noisy = bytearray(raw)
        for k in range(len(noisy)):
            if not any(a <= k < b for a, b in kept):
                noisy[k] = int(rng.integers(256))
        want = deserialize_message(bytes(noisy), JointState)
        sec, nanosec, got_names, pos, vel, eff = reader.read(bytes(noisy))
        assert (sec, nanosec) == (want.header.stamp.sec, want.header.stamp.nanosec)
        assert got_names == tuple(want.name)
        assert (pos, vel, eff) == (tuple(want.position), tuple(want.velocity),
                                   tuple(want.effort))


def test_more_names_than_the_bound_raise_before_they_are_read():
    reader = JointStateReader(max_names=1000)
    names = [f'j{k}' for k in range(1001)]
    with pytest.raises(TooManyNames, match='1001 joint names'):
        reader.read(payload(5, names, [0.0] * 1001)[0])
    assert reader.read(payload(5, names[:1000], [0.0] * 1000)[0])[1] == 5


def test_non_finite_values_and_mismatched_lengths_pass_through_for_validation():
    reader = JointStateReader()
    stamp, names, pos = read_values(reader, payload(9, ['a', 'b'], [math.nan, math.inf])[0])
    assert math.isnan(pos[0]) and math.isinf(pos[1])
    raw, _ = payload(10, ['a', 'b'], [1.0])       # 2 names, 1 position: validation's job
    assert read_values(reader, raw)[1:] == (('a', 'b'), [1.0])


@pytest.mark.parametrize('cut', [3, 10, 17, 30])
def test_truncated_or_foreign_payloads_raise_value_error(cut):
    raw, _ = payload(11, ['theta1', 'theta2', 'theta3'], [0.1, 0.2, 0.3])
    reader = JointStateReader()
    reader.read(raw)
    with pytest.raises(ValueError):
        reader.read(raw[:cut])
    with pytest.raises(ValueError):
        decode_joint_state(b'\x07\x07' + raw[2:])


@pytest.mark.parametrize('string, at, byte, rclpy_reads', [
    ('frame_id', 4, b'X', 'baseX'), ('name', 6, b'X', 'theta3X'),     # the NUL replaced
    ('frame_id', 1, b'\0', 'b'), ('name', 1, b'\0', 't')])            # an early NUL
def test_a_damaged_string_is_malformed(string, at, byte, rclpy_reads):
    # rclpy's deserializer reads such strings leniently (the values above); the reader
    # refuses the payload instead of guessing.
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    raw, _ = payload(7, ['theta1', 'theta2', 'theta3'], [0.1, 0.2, 0.3], 'base')
    end = raw.index(b'base\0' if string == 'frame_id' else b'theta3\0') + at
    damaged = raw[:end] + byte + raw[end + 1:]
    want = deserialize_message(damaged, JointState)
    assert (want.header.frame_id if string == 'frame_id' else want.name[2]) == rclpy_reads
    reader = JointStateReader()
    reader.read(raw)                       # the layout is kept: the damaged one is not it
    with pytest.raises(ValueError, match='not a NUL-terminated string'):
        reader.read(damaged)
    with pytest.raises(ValueError, match='not a NUL-terminated string'):
        decode_joint_state(damaged)


def test_damaged_payloads_are_refused_or_read_as_rclpy_reads_them(rng):
    # 3,000 copies of a payload with 1-3 random bytes replaced, through one reader (so
    # through its kept layout and through full decodes): whenever the reader returns
    # values, rclpy's deserializer accepts the payload and gives the same ones, bit for bit.
    import struct
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    raw, _ = payload(1_797_000_000_123_456_789, ['theta1', 'theta2', 'theta3'],
                     [0.1, 0.2, 0.3], 'base', velocity=[1.0, 2.0, 3.0])
    reader = JointStateReader()
    read = 0
    for _ in range(3000):
        damaged = bytearray(raw)
        for at in rng.integers(len(raw), size=rng.integers(1, 4)):
            damaged[at] = rng.integers(256)
        try:
            got = reader.read(bytes(damaged))
        except ValueError:
            continue
        read += 1
        msg = deserialize_message(bytes(damaged), JointState)
        floats = [struct.pack(f'{len(v)}d', *v)
                  for v in (got[3], got[4], got[5], msg.position, msg.velocity, msg.effort)]
        assert got[:3] == (msg.header.stamp.sec, msg.header.stamp.nanosec, tuple(msg.name))
        assert floats[:3] == floats[3:]
    assert read > 500          # most damage falls on the values, which are read as they are


def test_decoder_agrees_with_the_message_on_every_field(rng):
    names = ['j%d' % k for k in range(5)]
    raw, msg = payload(12_345, names, rng.normal(size=5).tolist(), 'frame_x', velocity=[0.5])
    d = decode_joint_state(raw)
    assert d['frame_id'] == 'frame_x' and d['name'] == names
    assert np.array_equal(d['position'], msg.position)
    assert np.array_equal(d['velocity'], msg.velocity) and d['effort'].size == 0


@pytest.mark.parametrize('names, frame_id', [
    (('theta1', 'theta2', 'theta3'), ''),
    (('yaw', 'pitch', 'roll', 'gripper'), 'left_encoder'),
    (('a',), 'xy'),
    ((), ''),
])
def test_writer_equals_rclpy_serialization(names, frame_id, rng):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from sinaflex_master_kinematics.wire.joint_state_cdr import JointStateWriter
    writer = JointStateWriter(names, frame_id)
    reader = JointStateReader()
    for stamp in (0, 1, 999_999_999, 1_797_269_809_065_123_456):
        positions = rng.normal(size=len(names)).tolist()
        raw = writer.write(stamp, positions)
        want_raw, want = payload(stamp, names, positions, frame_id)
        assert deserialize_message(raw, JointState) == want
        # Fast DDS leaves padding uninitialised and slack at the end (ours: zeros, none):
        # the structure and the values must be byte for byte the same.
        ours, theirs = decode_joint_state(raw), decode_joint_state(want_raw)
        assert ours['content'] == theirs['content'] and ours['offsets'] == theirs['offsets']
        for a, b in ours['content'] + [(o, o + 8 * k) for o, k in ours['offsets']]:
            assert raw[a:b] == want_raw[a:b]
        assert len(raw) <= len(want_raw)
        assert all(raw[i] == 0 for i in range(len(raw)) if raw[i] != want_raw[i])
        assert read_values(reader, raw) == (stamp, tuple(names), positions)


def test_writer_refuses_a_wrong_number_of_positions():
    from sinaflex_master_kinematics.wire.joint_state_cdr import JointStateWriter
    with pytest.raises(ValueError, match='2 positions for 3 names'):
        JointStateWriter(('a', 'b', 'c')).write(5, [1.0, 2.0])
