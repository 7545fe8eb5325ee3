"""
What the viewers read, from the live node over real Fast DDS (node in its own process).

The shipped RViz config and Foxglove layout name topics; here the running node publishes each
with the type the viewer expects. Then the chain robot_state_publisher runs is done
independently: the URDF as received on /robot_description, loaded by Pinocchio, moved by the
node's /joint_states, puts every handle's ``H_ee`` frame where the node's ``H/measured_cp``
says the EE is.
"""

import json
import os
import time

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from ros_harness import ENCODER, MOTOR, Harness, random_domain_id, start_process, stop_process
from test_deployment import (FOXGLOVE_FILE, KIN_SHARE_SRC, RVIZ_FILE, VIEWER_TOPICS,
                             foxglove_topics, rviz_topics)

pytestmark = pytest.mark.ros
pin = pytest.importorskip('pinocchio')


@pytest.fixture(scope='module')
def system(tmp_path_factory):
    domain = random_domain_id()
    log = tmp_path_factory.mktemp('viewers') / 'kinematics_node.log'
    proc = start_process(['kinematics_node'], domain, str(log))
    harness = Harness(domain)
    try:
        assert harness.wait_for_node('left'), 'node did not answer: ' + log.read_text()
        assert harness.wait_for_node('right')
        yield harness
    finally:
        harness.close()
        code = stop_process(proc)
        assert code == 0 and 'Traceback' not in log.read_text(), log.read_text()


def test_the_node_publishes_every_topic_the_viewers_read(system):
    import yaml
    h = system
    layout_topics = foxglove_topics(json.load(open(os.path.join(KIN_SHARE_SRC, FOXGLOVE_FILE))))
    rviz = rviz_topics(yaml.safe_load(open(os.path.join(KIN_SHARE_SRC, RVIZ_FILE))))
    wanted = {t: VIEWER_TOPICS[t] for t in layout_topics | rviz}
    # robot_state_publisher's input, in the URDF's joint names.
    wanted['/joint_states'] = 'sensor_msgs/msg/JointState'

    def published():
        return {name: types for name, types in
                h.node.get_publisher_names_and_types_by_node('sinaflex_kinematics', '/')}
    assert h.spin_until(lambda: set(wanted) <= set(published()), 10), \
        set(wanted) - set(published())
    topics = published()
    for topic, kind in wanted.items():
        assert topics[topic] == [kind], (topic, topics[topic])


def test_the_received_urdf_moved_by_joint_states_puts_h_ee_at_measured_cp(system):
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    h = system
    got = {'urdf': [], 'js': [], 'cp': {'left': [], 'right': []}}
    # A late subscriber, as a viewer started after the node: transient local gets the model.
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE)
    h.node.create_subscription(String, '/robot_description',
                               lambda m: got['urdf'].append(m.data), latched)
    h.node.create_subscription(JointState, '/joint_states', lambda m: got['js'].append(m), 10)
    for handle in ('left', 'right'):
        h.node.create_subscription(PoseStamped, f'/{handle}/measured_cp',
                                   lambda m, k=handle: got['cp'][k].append(m), 100)
    assert h.spin_until(lambda: got['urdf'], 10)
    pmodel = pin.buildModelFromXML(got['urdf'][-1], mimic=True)
    pdata = pmodel.createData()
    q = {'left': [0.31, 0.52, 0.44, -0.12, 0.71, -1.3], 'right': [-0.2, 0.1, 0.6, 0.2, 0.3, 2.0]}
    stamp = time.time_ns()
    for handle, values in q.items():
        h.publish(handle, 'motor', stamp, MOTOR, values[:3])
        h.publish(handle, 'encoder', stamp + 1000, ENCODER, values[3:] + [0.1])

    def settled():
        if not got['js'] or not all(got['cp'].values()):
            return False
        last = dict(zip(got['js'][-1].name, got['js'][-1].position))
        return all(last.get(f'{k}_theta1') == v[0] and last.get(f'{k}_roll') == v[5]
                   for k, v in q.items())
    assert h.spin_until(settled, 10)
    joints = dict(zip(got['js'][-1].name, got['js'][-1].position))
    config = pin.neutral(pmodel)
    for jid in range(1, pmodel.njoints):
        if pmodel.joints[jid].nq:      # the mimic joint follows its primary
            config[pmodel.joints[jid].idx_q] = joints[pmodel.names[jid]]
    pin.framesForwardKinematics(pmodel, pdata, config)
    for handle in q:
        cp = [m for m in got['cp'][handle] if m.header.stamp.sec * 10 ** 9
              + m.header.stamp.nanosec == stamp + 1000]
        assert cp, handle
        pose = cp[-1].pose
        frame = pdata.oMf[pmodel.getFrameId(f'{handle}_ee')]
        assert np.allclose(frame.translation, [pose.position.x, pose.position.y,
                                               pose.position.z], atol=1e-9, rtol=0)
        o = pose.orientation
        quat = pin.Quaternion(frame.rotation)
        assert min(np.abs(np.array([quat.x, quat.y, quat.z, quat.w]) - s * np.array(
            [o.x, o.y, o.z, o.w])).max() for s in (1, -1)) < 1e-9
