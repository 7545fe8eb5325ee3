"""The node and its helpers in-process: throttled warnings, the frozen start-up, the monitor."""

import time

import pytest
import rclpy
from rclpy.serialization import serialize_message

from sinaflex_master_kinematics.ros.conversions import make_joint_state
from sinaflex_master_kinematics.core.geometry import ENCODER_JOINTS, MOTOR_JOINTS
from sinaflex_master_kinematics.ros.kinematics_node import KinematicsNode

from ros_harness import random_domain_id

pytestmark = pytest.mark.ros


class CountingLogger:
    def __init__(self):
        self.calls = []

    def _log(self, level, msg, **kwargs):
        self.calls.append((level, msg, kwargs))

    def warn(self, msg, **kwargs):
        self._log('warn', msg, **kwargs)

    def info(self, msg, **kwargs):
        self._log('info', msg, **kwargs)

    def error(self, msg, **kwargs):
        self._log('error', msg, **kwargs)


@pytest.fixture
def node():
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=random_domain_id())
    n = KinematicsNode(context=context)
    logger = CountingLogger()
    n.get_logger = lambda: logger
    try:
        yield n, logger
    finally:
        n.destroy_node()
        rclpy.try_shutdown(context=context)


def _feed(n, handle, stream, stamp_ns, names, positions):
    n._on_joint_state(n.channels[handle], stream,
                      serialize_message(make_joint_state(stamp_ns, names, positions)))


def test_a_flood_of_out_of_limit_samples_reaches_the_logger_once(node):
    n, logger = node
    stamp = time.time_ns()
    for k in range(200):
        stamp += 1_000_000
        # theta1 = 3 rad is far outside its limit: every pair is computed and flagged.
        _feed(n, 'left', 'motor', stamp, MOTOR_JOINTS, [3.0, 0.1, 0.2])
        _feed(n, 'left', 'encoder', stamp, ENCODER_JOINTS, [0.0, 0.2, 0.0, 0.1])
    ch = n.channels['left']
    # One output per driver cycle (the cycle pairing policy).
    assert ch.noted['out_of_limits'] == 200 and ch.health.published == 200
    warned = [m for level, m, _ in logger.calls if 'outside their limits' in m]
    assert len(warned) == 1, warned
    # rclpy's own throttle is not used: it would still cost a logger call per sample.
    assert all('throttle_duration_sec' not in kw for *_, kw in logger.calls)


def test_a_flood_of_one_rejection_does_not_hide_another(node):
    n, logger = node
    stamp = time.time_ns()
    for _ in range(100):
        _feed(n, 'right', 'motor', stamp, MOTOR_JOINTS, [0.0, float('nan'), 0.2])
    _feed(n, 'right', 'motor', 0, MOTOR_JOINTS, [0.0, 0.1, 0.2])
    ch = n.channels['right']
    assert ch.rejected['non_finite_position'] == 100 and ch.rejected['zero_stamp'] == 1
    reasons = [m for level, m, _ in logger.calls if 'rejected' in m]
    assert len(reasons) == 2, reasons
    assert 'non_finite_position' in reasons[0] and 'zero_stamp' in reasons[1]


def test_run_node_freezes_what_start_up_built_before_spinning():
    import gc
    from sinaflex_master_kinematics.ros.spinning import run_node
    seen = {}

    class OneSliceExecutor:
        def add_node(self, node):
            pass

        def spin_until_future_complete(self, future, timeout_sec=None):
            seen['frozen'] = gc.get_freeze_count()
            seen['full_collection_s'] = time.perf_counter()
            gc.collect(2)
            seen['full_collection_s'] = time.perf_counter() - seen['full_collection_s']
            rclpy.shutdown()

    class Node:
        def destroy_node(self):
            pass
    try:
        assert run_node(["x"], Node, lambda _node: OneSliceExecutor()) == 0
    finally:
        gc.unfreeze()
    # The interpreter, numpy and rclpy alone are tens of thousands of objects.
    assert seen['frozen'] > 10_000
    assert seen['full_collection_s'] < 0.005


def test_dexterity_monitor_shows_the_rate_of_the_last_refresh_period():
    from sinaflex_master_kinematics.ros.dexterity_monitor import DexterityMonitor
    from sinaflex_master_msgs.msg import Dexterity
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=random_domain_id())
    mon = DexterityMonitor(['left'], context=context)
    try:
        assert 'waiting for left/dexterity' in mon.table(0.5)
        for _ in range(100):
            mon._on('left', Dexterity(handle='left'))
        rate = float(mon.table(1.5).splitlines()[1].split()[1])   # 100 in the last 1 s
        assert rate == 100.0
        for _ in range(20):
            mon._on('left', Dexterity(handle='left'))
        assert float(mon.table(2.0).splitlines()[1].split()[1]) == 40.0   # 20 in 0.5 s
    finally:
        mon.destroy_node()
        rclpy.try_shutdown(context=context)


def test_a_non_finite_result_is_counted_and_never_published(node, monkeypatch):
    import dataclasses
    import math
    n, logger = node
    # A NaN link length makes the compiled kernel's pose and Jacobian non-finite (its own
    # check then fails the evaluation).
    ch = n.channels['left']
    monkeypatch.setattr(ch, 'model', dataclasses.replace(ch.model, upper_arm_length_m=math.nan))
    published = []
    # Every output listened to, and kept so when the first input refreshes the counts.
    monkeypatch.setattr(ch, 'refresh_listening', lambda: None)
    ch.set_listening({k: True for k in ch.listening})
    for pub in ch.publishers.values():
        pub.publish = published.append
    ch.raw = {k: published.append for k in ch.raw}
    stamp = time.time_ns()
    _feed(n, 'left', 'motor', stamp, MOTOR_JOINTS, [0.0, 0.1, 0.2])
    _feed(n, 'left', 'encoder', stamp, ENCODER_JOINTS, [0.0, 0.2, 0.0, 0.1])
    assert ch.rejected['non_finite_output'] == 1 and ch.health.published == 0 and published == []
    assert any('non-finite' in m for _, m, _ in logger.calls)


@pytest.mark.parametrize('index', ['manipulability', 'translational', 'rotational'])
def test_published_dexterity_is_the_core_result_by_name(index):
    # The node reads the indices it publishes, and the one its hysteresis watches, by
    # position in the core's index values: compared here with evaluate's, by field name.
    import numpy as np
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message
    from sinaflex_master_msgs.msg import Dexterity
    from sinaflex_master_kinematics.core.evaluation import evaluate
    from sinaflex_master_kinematics.core.monitor import SingularityHysteresis
    rng = np.random.default_rng(7)
    n_cycles = 60
    # Raw driver values around the middle of the joint ranges (the transmissions map them).
    motor = rng.uniform(-0.3, 0.3, (n_cycles, 3)) + [0.0, 0.3, 0.5]
    encoder = np.column_stack([rng.uniform(-0.6, 0.6, (n_cycles, 3)), np.full(n_cycles, 0.1)])
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=random_domain_id())
    # Thresholds around the watched index's median, so that the near-singular flag changes.
    probe = KinematicsNode(context=context)
    values = []
    ch = probe.channels['left']
    stamp = time.time_ns()
    for m, e in zip(motor, encoder):
        stamp += 1_000_000
        _feed(probe, 'left', 'motor', stamp, MOTOR_JOINTS, m.tolist())
        _feed(probe, 'left', 'encoder', stamp, ENCODER_JOINTS, e.tolist())
        values.append(getattr(ch.last_state.indices,
                              SingularityHysteresis(index).field))
    probe.destroy_node()
    enter = float(np.median(values))
    leave = enter + 0.2 * float(np.std(values))
    n = KinematicsNode(context=context, parameter_overrides=[
        Parameter('singularity_index', value=index),
        Parameter('singularity_enter_threshold', value=enter),
        Parameter('singularity_leave_threshold', value=leave)])
    try:
        ch = n.channels['left']
        published = []
        ch.refresh_listening = lambda: None
        ch.set_listening({k: k == 'dexterity' for k in ch.listening})
        ch.raw = dict(ch.raw, dexterity=published.append)
        rule = SingularityHysteresis(index, enter, leave)
        expected = []
        stamp = time.time_ns()
        for m, e in zip(motor, encoder):
            stamp += 1_000_000
            _feed(n, 'left', 'motor', stamp, MOTOR_JOINTS, m.tolist())
            _feed(n, 'left', 'encoder', stamp, ENCODER_JOINTS, e.tolist())
            ref = evaluate(ch.model, np.array(ch.last_state.q)).indices
            rule.update(rule.value(ref))
            expected.append((ref.manipulability, ref.translational_inverse_condition,
                             ref.rotational_inverse_condition, ref.sigma_min,
                             rule.near_singular))
        got = [deserialize_message(b, Dexterity) for b in published]
        assert [(d.manipulability, d.translational_inverse_condition,
                 d.rotational_inverse_condition, d.sigma_min, d.near_singular)
                for d in got] == expected
        assert 0 < sum(x[-1] for x in expected) < n_cycles      # the flag did change
    finally:
        n.destroy_node()
        rclpy.try_shutdown(context=context)


SERVING = r'''
import json, time
import rclpy
from rclpy.serialization import serialize_message
from sinaflex_master_msgs.srv import ComputeKinematics
from sinaflex_master_kinematics.core.evaluation import _evaluate_one
from sinaflex_master_kinematics.core.geometry import ENCODER_JOINTS, MOTOR_JOINTS
from sinaflex_master_kinematics.ros.conversions import make_joint_state
from sinaflex_master_kinematics.ros.kinematics_node import KinematicsNode
rclpy.init()
n = KinematicsNode()
started = len(_evaluate_one.signatures)
stamp = time.time_ns()
for k in range(20):
    stamp += 1_000_000
    for stream, names, pos in (('motor', MOTOR_JOINTS, [0.0, 0.3, 0.5]),
                               ('encoder', ENCODER_JOINTS, [0.1, 0.2, 0.0, 0.1])):
        n._on_joint_state(n.channels['left'], stream,
                          serialize_message(make_joint_state(stamp, names, pos)))
req = ComputeKinematics.Request(handle='left', joint_positions=[0.1, 0.4, 0.6, 0.0, 0.1, 0.2])
ok = n._on_compute(req, ComputeKinematics.Response()).success
print(json.dumps({'started': started, 'served': len(_evaluate_one.signatures), 'ok': ok,
                  'published': n.channels['left'].health.published}))
'''


def test_serving_compiles_nothing_after_start_up(tmp_path):
    # A first call of a compiled function in a version not loaded yet stalls the executor
    # (~10 ms from numba's cache, ~1 s without it): start-up loads every version the inputs
    # (the pairer's tuple) and the compute_kinematics service (an array) use. A fresh
    # process, so that nothing else has loaded them before.
    import json
    import os
    import subprocess
    import sys
    env = dict(os.environ, ROS_DOMAIN_ID=str(random_domain_id()),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.pop('NUMBA_DISABLE_JIT', None)
    out = subprocess.run([sys.executable, '-c', SERVING], env=env, capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen['ok'] and seen['published'] == 20
    assert seen['served'] == seen['started'], seen


def test_package_dds_profile_is_used_unless_one_is_chosen():
    from sinaflex_master_kinematics.ros.spinning import (FASTDDS_PROFILES_ENV,
                                                         use_package_dds_profile)
    env = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'}
    path = use_package_dds_profile(env)
    assert path.endswith('fastdds_profiles.xml') and env[FASTDDS_PROFILES_ENV] == path
    assert use_package_dds_profile({}) is not None          # Jazzy's default RMW
    mine = {FASTDDS_PROFILES_ENV: '/etc/my_profiles.xml'}
    assert use_package_dds_profile(mine) is None and mine[FASTDDS_PROFILES_ENV] == \
        '/etc/my_profiles.xml'
    cyclone = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert use_package_dds_profile(cyclone) is None and FASTDDS_PROFILES_ENV not in cyclone


def _writer_with_profile(profile, tmp_path):
    """Output of a process that creates a reliable writer with Fast DDS reading profile."""
    import os
    import subprocess
    import sys
    code = ('import rclpy; from std_msgs.msg import String; rclpy.init(); '
            'n = rclpy.create_node("profile_check"); n.create_publisher(String, "t", 10); '
            'n.destroy_node(); rclpy.shutdown(); print("created")')
    env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile),
               ROS_DOMAIN_ID=str(random_domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               RMW_IMPLEMENTATION='rmw_fastrtps_cpp')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         timeout=60, cwd=tmp_path)
    return out.stdout + out.stderr


def test_fast_dds_parses_the_package_profile(tmp_path):
    import xml.etree.ElementTree as ET
    from sinaflex_master_kinematics.core.geometry import config_path
    path = config_path('fastdds_profiles.xml')
    ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    writer = ET.parse(path).getroot().find('p:publisher', ns)
    assert writer.get('is_default_profile') == 'true'
    for element, ns_value in (('nackSupressionDuration', 10_000_000),
                              ('heartbeatPeriod', 50_000_000)):
        duration = writer.find(f'p:times/p:{element}', ns)
        assert (int(duration.find('p:sec', ns).text),
                int(duration.find('p:nanosec', ns).text)) == (0, ns_value), element
    out = _writer_with_profile(path, tmp_path)
    assert 'created' in out and 'XMLPARSER' not in out, out
    # The check can fail: the same profile with a misspelt element is refused by Fast DDS.
    bad = tmp_path / 'bad.xml'
    bad.write_text(open(path).read().replace('<sec>0</sec>', '<secs>0</secs>'))
    assert 'XMLPARSER' in _writer_with_profile(bad, tmp_path)
