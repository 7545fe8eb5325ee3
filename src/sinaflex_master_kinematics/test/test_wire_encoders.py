"""The hand CDR serializers of wire/encoders.py against rclpy's serialize_message."""

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from sinaflex_master_msgs.msg import Dexterity
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from sinaflex_master_kinematics.wire import encoders

STAMPS = (1, 999_999_999, 1_797_269_809_065_123_456, (2 ** 31 - 1) * 10 ** 9 + 999_999_999)


def stamp(ns):
    return Time(sec=ns // 10 ** 9, nanosec=ns % 10 ** 9)


def same_bytes(raw, msg, kind):
    """
    Check that ours equals rclpy's but for padding and slack at the end.

    Padding: Fast DDS leaves it uninitialised, ours is zero. And rclpy reads ours back as
    the message.
    """
    want = serialize_message(msg)
    assert 0 <= len(want) - len(raw) <= 8
    differ = [i for i in range(len(raw)) if raw[i] != want[i]]
    assert all(raw[i] == 0 for i in differ), differ
    assert deserialize_message(raw, kind) == msg


@pytest.mark.parametrize('frame', ['', 'b', 'console_base', 'a_longer_frame_id'])
def test_pose_and_twist(frame, rng):
    pose_enc, twist_enc = encoders.PoseStampedEncoder(frame), encoders.TwistStampedEncoder(frame)
    for ns in STAMPS:
        p, quat, twist = rng.normal(size=3), rng.normal(size=4), rng.normal(size=6)
        msg = PoseStamped()
        msg.header.stamp, msg.header.frame_id = stamp(ns), frame
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p.tolist()
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = quat.tolist()
        pose = np.concatenate([p, quat])
        same_bytes(pose_enc.encode(ns, pose), msg, PoseStamped)
        assert pose_enc.encode(ns, pose.tolist()) == pose_enc.encode(ns, pose)
        # A view of a bigger buffer (the core's pose_base_ee), not contiguous, or not float64.
        buffer = np.concatenate([[9.0], pose, [9.0]])
        assert pose_enc.encode(ns, buffer[1:8]) == pose_enc.encode(ns, pose)
        assert pose_enc.encode(ns, np.repeat(pose, 2)[::2]) == pose_enc.encode(ns, pose)
        assert pose_enc.encode(ns, pose.astype('>f8')) == pose_enc.encode(ns, pose)
        tw = TwistStamped()
        tw.header.stamp, tw.header.frame_id = stamp(ns), frame
        (tw.twist.linear.x, tw.twist.linear.y, tw.twist.linear.z, tw.twist.angular.x,
         tw.twist.angular.y, tw.twist.angular.z) = twist.tolist()
        same_bytes(twist_enc.encode(ns, twist.tolist()), tw, TwistStamped)


def test_wrong_sizes_are_refused():
    with pytest.raises(ValueError, match='7 values'):
        encoders.PoseStampedEncoder('b').encode(1, np.zeros(6))
    with pytest.raises(ValueError, match='36 entries'):
        encoders.JacobianEncoder().encode(np.zeros((6, 5)))


def test_jacobian_array(rng):
    j = rng.normal(size=(6, 6))
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=encoders.JACOBIAN_ROWS, size=6, stride=36),
                      MultiArrayDimension(label=encoders.JACOBIAN_COLS, size=6, stride=6)]
    msg.data = j.ravel().tolist()
    raw = encoders.JacobianEncoder().encode(j)
    same_bytes(raw, msg, Float64MultiArray)
    assert encoders.JacobianEncoder().encode(j.ravel().tolist()) == raw
    # Row-major whatever the memory order (a transposed view is laid out column-major).
    assert encoders.JacobianEncoder().encode(np.ascontiguousarray(j.T).T) == raw
    assert np.array_equal(np.array(deserialize_message(raw, Float64MultiArray).data)
                          .reshape(6, 6), j)


@pytest.mark.parametrize('names, frame', [(('left_outer_yaw', 'b', 'theta3', 'yaw', 'pitch',
                                            'roll'), ''), (('g',), 'console_base'), ((), 'x')])
def test_joint_state_every_layout(names, frame, rng):
    enc = encoders.JointStateEncoder(names, frame)
    n = len(names)
    for ns in STAMPS[:3]:
        for with_v, with_e in ((False, False), (True, False), (False, True), (True, True)):
            pos = rng.normal(size=n).tolist()
            vel = rng.normal(size=n).tolist() if with_v else []
            eff = rng.normal(size=n).tolist() if with_e else []
            msg = JointState()
            msg.header.stamp, msg.header.frame_id = stamp(ns), frame
            msg.name, msg.position, msg.velocity, msg.effort = list(names), pos, vel, eff
            same_bytes(enc.encode(ns, pos, vel, eff), msg, JointState)
    with pytest.raises(ValueError):
        enc.encode(1, [0.0] * (n + 1))


@pytest.mark.parametrize('frame,handle', [('console_base', 'left'), ('b', 'right'),
                                          ('a_longer_frame_id', 'x')])
def test_dexterity(frame, handle, rng):
    for ns in STAMPS:
        for near, within in ((False, True), (True, False)):
            vals = rng.random(4).tolist()
            msg = Dexterity()
            msg.header.stamp, msg.header.frame_id, msg.handle = stamp(ns), frame, handle
            (msg.manipulability, msg.translational_inverse_condition,
             msg.rotational_inverse_condition, msg.sigma_min) = vals
            msg.near_singular, msg.within_limits = near, within
            same_bytes(encoders.DexterityEncoder(frame, handle).encode(ns, *vals, near, within),
                       msg, Dexterity)
