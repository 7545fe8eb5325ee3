"""Message <-> array conversions (real rosidl types)."""

import numpy as np
import pytest

from sinaflex_master_kinematics.ros import conversions
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.kinematics import link_points, rotation_from_quaternion
from std_msgs.msg import Header


@pytest.fixture
def state(model):
    return evaluate(model, np.array([0.1, 0.2, 0.3, 0.4, -0.5, 0.6]))


def test_stamps_round_trip():
    for ns in (1, 999_999_999, 1_000_000_000, 1_797_269_809_065_123_456):
        assert conversions.stamp_to_ns(conversions.ns_to_stamp(ns)) == ns


def test_joint_state_round_trip():
    msg = conversions.make_joint_state(123_456_789_012, ['a', 'b'], [0.5, -1.25])
    assert conversions.joint_state_values(msg) == (123_456_789_012, ['a', 'b'], [0.5, -1.25])


def test_pose_stamped(state):
    header = Header(frame_id='console_base', stamp=conversions.ns_to_stamp(42))
    ps = conversions.pose_stamped(header, state.R_base_ee, state.p_base_ee_m)
    assert ps.header.frame_id == 'console_base'
    p = ps.pose.position
    assert [p.x, p.y, p.z] == state.p_base_ee_m.tolist()
    o = ps.pose.orientation
    assert np.allclose(rotation_from_quaternion([o.x, o.y, o.z, o.w]), state.R_base_ee,
                       atol=1e-15)


def test_handle_kinematics_message(state, model):
    header = Header(frame_id='console_base', stamp=conversions.ns_to_stamp(42))
    m = conversions.handle_kinematics(header, model.name, state, 0.2, True)
    assert m.handle == model.name and m.near_singular and m.gripper_position == 0.2
    assert np.array_equal(np.asarray(m.jacobian).reshape(6, 6), state.jacobian_rcm_base)
    assert np.array_equal(np.asarray(m.jacobian_ee).reshape(6, 6), state.jacobian_ee_base)
    assert np.array_equal(np.asarray(m.joint_positions), state.q)
    assert m.manipulability == float(state.indices.manipulability)
    assert m.jacobian_point == 'rcm' and m.jacobian_frame == 'console_base'
    assert [m.rcm_pose.position.x, m.rcm_pose.position.y, m.rcm_pose.position.z] == \
        state.p_base_rcm_m.tolist()
    d = conversions.dexterity(header, model.name, state, False, True)
    assert d.translational_inverse_condition == float(
        state.indices.translational_inverse_condition)


def test_markers_and_diagnostics(state, model):
    header = Header(frame_id='console_base')
    pts = link_points(model, state.q)
    links, ee = conversions.handle_markers(header, model.name, pts, 4)
    assert len(links.points) == 5 and links.id == 4 and ee.id == 5
    assert [ee.pose.position.x, ee.pose.position.y, ee.pose.position.z] == pts[-1].tolist()
    s = conversions.diagnostic_status('x', 1, 'msg', {'a': 1, 'b': 'two'})
    assert s.level == b'\x01'
    assert [(kv.key, kv.value) for kv in s.values] == [('a', '1'), ('b', 'two')]
