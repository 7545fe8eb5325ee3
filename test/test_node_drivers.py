"""
kinematics_node with real drivers' conventions, over real rclpy and Fast DDS (own process).

One /joint_states carrying both handles' joints under configured names (as ros2_control's
joint_state_broadcaster publishes), velocities -> measured_cv, the URDF on robot_description
and joint_states in its names, stamps that do not fit a message, too many joints, and health
returning to OK once rejections stop.
"""

import math
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel
from sinaflex_master_kinematics.core.urdf import urdf_joint_positions
from sinaflex_master_kinematics.ros.conversions import stamp_to_ns

from ros_harness import Harness, random_domain_id, start_process, stop_process

pytestmark = pytest.mark.ros
JOINTS = ('theta1', 'theta2', 'theta3', 'yaw', 'pitch', 'roll', 'gripper')


def driver_name(handle, joint):
    return f'{handle}_{joint}_drv'


@pytest.fixture(scope='module')
def node(tmp_path_factory):
    """Start the node on one joint_states input with every joint renamed."""
    domain = random_domain_id()
    log = tmp_path_factory.mktemp('node') / 'kinematics_node.log'
    names = [a for h in ('left', 'right') for j in JOINTS
             for a in ('-p', f'{h}.joint_names.{j}:={driver_name(h, j)}')]
    proc = start_process(['kinematics_node', '--ros-args', '-p', 'input_topics:=joint_states',
                          '-p', 'diagnostics_rate_hz:=5.0', '-p', 'log_throttle_s:=0.2',
                          '-p', 'joint_states_rate_hz:=20.0', *names], domain, str(log))
    h = Harness(domain, outputs=('measured_js', 'measured_cv', 'dexterity', 'kinematics'))
    h.joint_states = h.node.create_publisher(
        JointState, 'joint_states', QoSProfile(depth=100,
                                               reliability=ReliabilityPolicy.RELIABLE))
    h.node.create_subscription(JointState, 'urdf/joint_states',
                               lambda m: h.received['urdf'].append(m), 10)
    try:
        yield h, proc, log
    finally:
        h.close()
        code = stop_process(proc)
        text = log.read_text()
        assert 'Traceback' not in text and code == 0, text


def all_joints_msg(stamp_ns, q, gripper, qd=None):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    names, positions, velocities = [], [], []
    for h in ('right', 'left'):                  # any order, matched by name
        names += [driver_name(h, j) for j in JOINTS]
        positions += list(q[h]) + [gripper]
        if qd is not None:
            velocities += list(qd[h]) + [0.0]
    msg.name, msg.position, msg.velocity = names, positions, velocities
    return msg


def find(h, handle, topic, stamp):
    for _, m in h.received[(handle, topic)]:
        if stamp_to_ns(m.header.stamp) == stamp:
            return m
    return None


def feed_until_answered(h, handle='left', topic='kinematics', timeout=20.0):
    q = {'left': [0.0, 0.1, 0.3, 0.0, 0.2, 0.0], 'right': [0.0, 0.1, 0.3, 0.0, 0.2, 0.0]}
    end = time.monotonic() + timeout
    stamp = time.time_ns()
    while time.monotonic() < end:
        stamp += 1_000_000
        h.joint_states.publish(all_joints_msg(stamp, q, 0.1, q))
        if h.spin_until(lambda: h.received[(handle, topic)], 0.2):
            return True
    return False


def test_one_joint_states_topic_with_configured_names_feeds_both_handles(node):
    h, proc, log = node
    assert feed_until_answered(h, 'left') and feed_until_answered(h, 'right', 'measured_cv')
    g = load_geometry()
    models = {hd: HandleModel.from_geometry(g, hd) for hd in ('left', 'right')}
    rng = np.random.default_rng(3)
    lo, hi = g.limits_array()
    sent = []
    base = time.time_ns() + 1_000_000_000
    for k in range(10):
        q = {hd: rng.uniform(np.array(lo) * 0.7, np.array(hi) * 0.7).tolist()
             for hd in ('left', 'right')}
        for hd in q:
            q[hd][1] = q[hd][2] + 0.1
        qd = {hd: rng.normal(size=6).tolist() for hd in ('left', 'right')}
        stamp = base + k * 2_000_000
        h.joint_states.publish(all_joints_msg(stamp, q, 0.1, qd))
        sent.append((stamp, q, qd))
        h.spin(0.005)
    for stamp, q, qd in sent:
        for hd in ('left', 'right'):
            assert h.spin_until(lambda: find(h, hd, 'measured_cv', stamp) is not None and
                                find(h, hd, 'measured_js', stamp) is not None and
                                find(h, hd, 'kinematics', stamp) is not None, 5), (hd, stamp)
            want = evaluate(models[hd], np.array(q[hd]), ee_jacobian=True)
            js = find(h, hd, 'measured_js', stamp)
            assert js.name == [driver_name(hd, j) for j in JOINTS[:6]]
            assert list(js.position) == q[hd] and list(js.velocity) == qd[hd]
            kin = find(h, hd, 'kinematics', stamp)
            assert np.array_equal(np.asarray(kin.joint_positions), q[hd])
            # The EE twist: J qd, checked against a finite difference of the EE pose.
            cv = find(h, hd, 'measured_cv', stamp).twist
            twist = [cv.linear.x, cv.linear.y, cv.linear.z, cv.angular.x, cv.angular.y,
                     cv.angular.z]
            dt = 1e-7
            ahead = evaluate(models[hd], np.array(q[hd]) + dt * np.array(qd[hd]))
            behind = evaluate(models[hd], np.array(q[hd]) - dt * np.array(qd[hd]))
            v_fd = (ahead.p_base_ee_m - behind.p_base_ee_m) / (2 * dt)
            dR = (ahead.R_base_ee - behind.R_base_ee) / (2 * dt) @ want.R_base_ee.T
            w_fd = [dR[2, 1], dR[0, 2], dR[1, 0]]
            assert np.allclose(twist, np.concatenate([v_fd, w_fd]), atol=1e-5)
            assert np.allclose(twist, want.jacobian_ee_base @ qd[hd], rtol=0, atol=1e-12)
    text = log.read_text()
    assert 'unknown_joint' not in text and 'missing_joint' not in text


def test_robot_description_and_urdf_joint_states(node):
    h, _, _ = node
    got = []
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE)
    # A late subscriber still gets the description (transient local, as robot_state_publisher).
    h.node.create_subscription(String, 'robot_description', lambda m: got.append(m), latched)
    assert h.spin_until(lambda: got, 10)
    robot = ET.fromstring(got[0].data)
    links = {link.get('name') for link in robot.iter('link')}
    assert {'console_base', 'left_rcm', 'left_ee', 'right_rcm', 'right_ee'} <= links
    movable = {j.get('name') for j in robot.iter('joint') if j.get('type') != 'fixed'}
    q = [0.05, 0.15, 0.35, 0.1, 0.2, 0.3]
    stamp = time.time_ns() + 5_000_000_000
    h.joint_states.publish(all_joints_msg(stamp, {'left': q, 'right': q}, 0.1))
    model = HandleModel.from_geometry(load_geometry(), 'left')
    want = urdf_joint_positions(model, q)

    def matches():
        for m in h.received['urdf'][-3:]:
            values = dict(zip(m.name, m.position))
            if all(values.get(k) == v for k, v in want.items()):
                return set(m.name) == movable
        return False
    assert h.spin_until(matches, 5), h.received['urdf'][-1:]


def test_bad_stamps_and_too_many_joints_are_rejected_and_health_returns_to_ok(node):
    h, proc, log = node
    q = {'left': [0.0, 0.1, 0.3, 0.0, 0.2, 0.0], 'right': [0.0, 0.1, 0.3, 0.0, 0.2, 0.0]}
    bad = all_joints_msg(0, q, 0.1)
    bad.header.stamp.sec, bad.header.stamp.nanosec = 2147483647, 1500000000   # issue #13
    h.joint_states.publish(bad)
    big = JointState()
    big.header.stamp.sec = int(time.time())
    big.name = [f'j{k}' for k in range(1001)]
    big.position = [0.0] * 1001
    h.joint_states.publish(big)

    def counted():
        d = h.latest_diagnostics('left')
        return d is not None and int(d[2]['rejected_invalid_stamp']) >= 1 and \
            int(d[2]['rejected_too_many_joints']) >= 1
    assert h.spin_until(counted, 5), h.latest_diagnostics('left')
    assert proc.poll() is None
    # Valid input from now on: the next windows have no rejection, the handle is OK again
    # although the cumulative counters keep the old rejections.
    stamp = time.time_ns()
    end = time.monotonic() + 3.0
    ok = None
    while time.monotonic() < end and ok is None:
        stamp += 2_000_000
        h.joint_states.publish(all_joints_msg(stamp, q, 0.1))
        h.spin(0.01)
        d = h.latest_diagnostics('left')
        if d[0] == 0:
            ok = d
    assert ok is not None, h.latest_diagnostics('left')
    assert ok[1] == 'ok' and int(ok[2]['rejected_invalid_stamp']) >= 1
    assert math.isfinite(float(ok[2]['manipulability']))
    text = log.read_text()
    assert 'rejected (invalid_stamp' in text and 'rejected (too_many_joints' in text
