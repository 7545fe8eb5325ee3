"""kinematics_node over real rclpy and Fast DDS: node in its own process, random domain id."""

import math
import time

import numpy as np
import pytest

from sinaflex_master_kinematics.ros.conversions import stamp_to_ns
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel

from ros_harness import (ENCODER, MOTOR, OUTPUTS, Harness, random_domain_id, start_process,
                         stop_process)

pytestmark = pytest.mark.ros
DEADLINE_S = 0.3


@pytest.fixture(scope='module')
def system(tmp_path_factory):
    domain = random_domain_id()
    log = tmp_path_factory.mktemp('node') / 'kinematics_node.log'
    proc = start_process(['kinematics_node', '--ros-args', '-p',
                          f'input_deadline_s:={DEADLINE_S}', '-p', 'log_throttle_s:=0.5'],
                         domain, str(log))
    harness = Harness(domain)
    try:
        assert harness.wait_for_node('left'), 'node did not answer: ' + log.read_text()
        assert harness.wait_for_node('right')
        # The package's Fast DDS profile is in use (config/fastdds_profiles.xml), and Fast DDS
        # parsed it (a bad element is an 'XMLPARSER Error' line, and the default is used).
        start = log.read_text()
        assert 'Fast DDS profile ' in start and 'fastdds_profiles.xml' in start, start
        assert 'XMLPARSER' not in start, start
        yield harness, proc, log
    finally:
        harness.close()
        code = stop_process(proc)
        text = log.read_text()
        assert 'Traceback' not in text, text
        assert code == 0, f'exit code {code}: {text}'


def _models():
    g = load_geometry()
    return {h: HandleModel.from_geometry(g, h) for h in ('left', 'right')}


def _send_pair(h, handle, stamp_ns, q, gripper=0.1):
    h.publish(handle, 'motor', stamp_ns, MOTOR, q[:3])
    h.publish(handle, 'encoder', stamp_ns + 1000, list(reversed(ENCODER)),
              [gripper, q[5], q[4], q[3]])                       # any order, matched by name


def _find(h, handle, topic, stamp_ns):
    for _, m in h.received[(handle, topic)]:
        if hasattr(m, 'header') and stamp_to_ns(m.header.stamp) == stamp_ns:
            return m
    return None


def test_outputs_equal_the_core_for_both_handles(system):
    h, _, _ = system
    models = _models()
    rng = np.random.default_rng(5)
    g = load_geometry()
    lo, hi = g.limits_array()
    sent = []
    base = time.time_ns()
    for k in range(20):
        for handle in ('left', 'right'):
            q = rng.uniform(np.array(lo) * 0.8, np.array(hi) * 0.8).tolist()
            q[1] = q[2] + 0.1          # inside the interference rule
            stamp = base + k * 5_000_000
            _send_pair(h, handle, stamp, q)
            sent.append((handle, stamp + 1000, q))
        h.spin(0.01)
    for handle, stamp, q in sent:
        # One message per output and driver cycle, on every topic (they arrive in any order).
        stamped = [t for t in h.outputs if t in OUTPUTS and not t.endswith('jacobian')]
        assert h.spin_until(lambda: all(_find(h, handle, t, stamp) is not None
                                        for t in stamped), 10), \
            [t for t in stamped if _find(h, handle, t, stamp) is None]
        expected = evaluate(models[handle], np.array(q), ee_jacobian=True)
        kin = _find(h, handle, 'kinematics', stamp)
        assert kin.header.frame_id == 'console_base' and kin.handle == handle
        assert np.array_equal(np.asarray(kin.joint_positions), np.array(q))
        assert np.array_equal(np.asarray(kin.jacobian).reshape(6, 6),
                              expected.jacobian_rcm_base)
        assert np.array_equal(np.asarray(kin.jacobian_ee).reshape(6, 6),
                              expected.jacobian_ee_base)
        assert kin.manipulability == float(expected.indices.manipulability)
        cp = _find(h, handle, 'measured_cp', stamp)
        p = cp.pose.position
        assert [p.x, p.y, p.z] == expected.p_base_ee_m.tolist()
        assert cp.header.frame_id == 'console_base'
        rcm = _find(h, handle, 'rcm/measured_cp', stamp).pose.position
        assert [rcm.x, rcm.y, rcm.z] == expected.p_base_rcm_m.tolist()
        dex = _find(h, handle, 'dexterity', stamp)
        assert dex.translational_inverse_condition == float(
            expected.indices.translational_inverse_condition)
        grip = _find(h, handle, 'gripper/measured_js', stamp)
        assert grip.position[0] == 0.1
        js = _find(h, handle, 'measured_js', stamp)
        assert js.name == list(MOTOR + ENCODER[:3]) and list(js.position) == q
        assert list(js.velocity) == [] and list(js.effort) == []
        assert js.header.frame_id == 'console_base'
    # The Jacobian topics (no header) carry the matrices, labelled, row-major, one per cycle:
    # the last one is the last configuration sent.
    for handle in ('left', 'right'):
        q = [q for hh, _, q in sent if hh == handle][-1]
        expected = evaluate(models[handle], np.array(q), ee_jacobian=True)
        R, J = expected.R_base_ee, expected.jacobian_ee_base
        for topic, want in (('spatial/jacobian', J),
                            ('body/jacobian', np.vstack((R.T @ J[:3], R.T @ J[3:]))),
                            ('rcm/jacobian', expected.jacobian_rcm_base)):
            def last():
                got = h.received[(handle, topic)]
                return got and np.allclose(np.array(got[-1][1].data).reshape(6, 6), want,
                                           rtol=0, atol=1e-12)
            assert h.spin_until(last, 5), (handle, topic)
            arr = h.received[(handle, topic)][-1][1]
            assert arr.layout.dim[0].label.startswith('rows') and len(arr.data) == 36


def test_every_bad_input_is_counted_and_never_yields_nan(system):
    h, proc, log = system
    handle = 'right'
    base = time.time_ns() + 10_000_000_000
    nan = float('nan')
    bad = [
        ('motor', base + 1, MOTOR, [0.0, nan, 0.2], 'rejected_non_finite_position'),
        ('encoder', base + 2, ENCODER, [0.0, math.inf, 0.0, 0.1], 'rejected_non_finite_position'),
        ('motor', base + 3, ('theta1', 'theta2'), [0.0, 0.1], 'rejected_missing_joint'),
        ('motor', base + 4, ('theta1', 'theta1', 'theta2', 'theta3'), [0, 0, 0.1, 0.2],
         'rejected_duplicate_joint_name'),
        ('motor', base + 5, MOTOR, [0.0, 0.1], 'rejected_length_mismatch'),
        ('motor', 0, MOTOR, [0.0, 0.1, 0.2], 'rejected_zero_stamp'),
        ('motor', base + 7, MOTOR + ('spare',), [0.0, 0.1, 0.2, 9.0],
         'noted_unknown_joint_ignored'),
        ('motor', base + 6, MOTOR, [0.0, 0.1, 0.2], 'rejected_stamp_backwards'),
    ]
    h.spin_until(lambda: h.latest_diagnostics(handle) is not None, 5)
    before = h.latest_diagnostics(handle)[2]
    for stream, stamp, names, positions, _ in bad:
        h.publish(handle, stream, stamp, names, positions)
        h.spin(0.02)
    # An out-of-limit sample is computed and flagged, and a skewed pair is refused.
    h.publish(handle, 'encoder', base + 8, ENCODER, [0.0, 0.2, 0.0, 0.1])
    h.publish(handle, 'motor', base + 1_000_000_000, MOTOR, [3.0, 0.1, 0.2])
    h.spin(0.05)
    h.publish(handle, 'encoder', base + 1_000_000_001, ENCODER, [0.0, 0.2, 0.0, 0.1])
    stamp_oob = base + 1_000_000_001
    # A motor sample whose encoder partner never comes is paired with the encoder's latest
    # sample, 1 s older (at the next motor sample or the pairing timeout): refused.
    h.spin(0.05)
    h.publish(handle, 'motor', base + 2_000_000_000, MOTOR, [0.0, 0.1, 0.2])
    h.publish(handle, 'motor', base + 2_001_000_000, MOTOR, [0.0, 0.1, 0.2])

    def counted():
        d = h.latest_diagnostics(handle)
        if d is None:
            return False
        vals = d[2]
        return all(int(vals[key]) > int(before[key]) for *_, key in bad) and \
            int(vals['rejected_skew_too_large']) > int(before['rejected_skew_too_large']) and \
            int(vals['noted_out_of_limits']) > int(before['noted_out_of_limits'])
    assert h.spin_until(counted, 5), h.latest_diagnostics(handle)
    kin = _find(h, handle, 'kinematics', stamp_oob)
    assert kin is not None and kin.within_limits is False
    for key in (('right', 'kinematics'), ('right', 'dexterity')):
        for _, m in h.received[key]:
            if hasattr(m, 'jacobian'):
                assert np.isfinite(np.asarray(m.jacobian)).all()
                assert np.isfinite(np.asarray(m.joint_positions)).all()
            assert math.isfinite(m.manipulability)
    level, message, _ = h.latest_diagnostics(handle)
    assert level >= 1 and ('rejected' in message or 'stale' in message)
    assert proc.poll() is None
    # Each reason is logged at least once (throttled per reason, not per call site).
    text = log.read_text()
    for reason in ('non_finite_position', 'missing_joint', 'duplicate_joint_name',
                   'length_mismatch', 'zero_stamp', 'stamp_backwards', 'skew_too_large'):
        assert any(f'right {source}: rejected ({reason}' in text
                   for source in ('motor', 'encoder', 'timeout')), reason
    assert 'joints outside their limits' in text


def test_fuzzed_joint_states_leave_the_node_alive_and_publishing(system):
    h, proc, _ = system
    rng = np.random.default_rng(2026)
    names_pool = list(MOTOR + ENCODER) + ['x', '', 'theta1 ', 'ROLL']
    specials = [math.nan, math.inf, -math.inf, 0.0, 1e308, -1e308, 5e-324, 1e6]
    base = time.time_ns() + 20_000_000_000
    for i in range(10_000):
        n = int(rng.integers(0, 9))
        names = [names_pool[k] for k in rng.integers(0, len(names_pool), n)]
        m = n if rng.random() < 0.6 else int(rng.integers(0, 9))
        pos = rng.normal(0, 1, m) * 10.0 ** rng.integers(-3, 3)
        if m and rng.random() < 0.3:
            pos[int(rng.integers(0, m))] = specials[int(rng.integers(0, len(specials)))]
        stamp = 0 if rng.random() < 0.05 else base + int(rng.integers(-10**9, 10**9))
        stream = 'motor' if rng.random() < 0.5 else 'encoder'
        h.publish(str(rng.choice(['left', 'right'])), stream, stamp, names, pos.tolist())
        if i % 200 == 0:
            h.spin(0.005)
    h.spin(0.5)
    assert proc.poll() is None, 'node died under fuzzing'
    for key, msgs in list(h.received.items()):
        if key != 'diagnostics' and key[1] == 'kinematics':
            for _, m in msgs:
                assert np.isfinite(np.asarray(m.jacobian)).all()
                assert math.isfinite(m.manipulability)
    # ... and still computing valid input.
    n_before = len(h.received[('left', 'kinematics')])
    stamp = base + 5 * 10**9
    _send_pair(h, 'left', stamp, [0.1, 0.2, 0.3, 0.1, 0.2, 0.3])
    assert h.spin_until(lambda: len(h.received[('left', 'kinematics')]) > n_before, 5)


def test_corrupt_payloads_are_rejected_as_malformed(system):
    """The node reads raw CDR bytes itself: garbage on the wire is its parser's to refuse."""
    from rclpy.serialization import serialize_message
    from sinaflex_master_kinematics.ros.conversions import make_joint_state
    h, proc, _ = system
    handle = 'left'
    rng = np.random.default_rng(7)
    good = serialize_message(make_joint_state(time.time_ns(), MOTOR, [0.1, 0.2, 0.3]))
    corrupt = [b'', b'\x00', b'\x07\x07\x00\x00' + good[4:], good[:9], good[:20],
               good[:-9]] + [rng.bytes(int(n)) for n in rng.integers(1, 120, 40)]
    h.spin_until(lambda: h.latest_diagnostics(handle) is not None, 5)
    before = int(h.latest_diagnostics(handle)[2]['rejected_malformed'])
    for raw in corrupt:
        h.pubs[(handle, 'motor')].publish(raw)
    assert h.spin_until(lambda: int(h.latest_diagnostics(handle)[2]['rejected_malformed'])
                        >= before + 6, 5), h.latest_diagnostics(handle)
    assert proc.poll() is None
    n_before = len(h.received[(handle, 'kinematics')])
    _send_pair(h, handle, time.time_ns() + 30_000_000_000, [0.1, 0.2, 0.3, 0.1, 0.2, 0.3])
    assert h.spin_until(lambda: len(h.received[(handle, 'kinematics')]) > n_before, 5)


def test_a_silenced_driver_turns_its_handle_stale_within_the_deadline(system):
    h, _, _ = system
    # Keep both handles fed, then silence the left encoder only.
    stamp = time.time_ns() + 40_000_000_000
    for _ in range(20):
        stamp += 5_000_000
        for handle in ('left', 'right'):
            _send_pair(h, handle, stamp, [0.1, 0.2, 0.3, 0.1, 0.2, 0.3])
        h.spin(0.005)
    assert h.spin_until(lambda: h.latest_diagnostics('left')[2]['stale'] == 'False', 3)
    t_silenced = time.monotonic()

    def stale():
        for t, arr in h.received['diagnostics']:
            if t < t_silenced:
                continue
            for st in arr.status:
                if st.name.endswith('left handle') and st.level[0] == 2 and \
                        'stale' in st.message:
                    h.stale_report = arr
                    return t
        return None
    while time.monotonic() - t_silenced < 3 and stale() is None:
        stamp += 5_000_000
        _send_pair(h, 'right', stamp, [0.1, 0.2, 0.3, 0.1, 0.2, 0.3])
        h.publish('left', 'motor', stamp, MOTOR, [0.1, 0.2, 0.3])
        h.spin(0.005)
    t_stale = stale()
    assert t_stale is not None
    # Within the deadline plus the check period (deadline / 4) and delivery.
    assert t_stale - t_silenced < DEADLINE_S + DEADLINE_S / 4 + 0.25
    # The report that turned the left handle stale has the right one fed and fine.
    right = [st for st in h.stale_report.status if st.name.endswith('right handle')]
    assert {kv.key: kv.value for kv in right[0].values}['stale'] == 'False'


def test_service_computes_like_the_core(system):
    h, _, _ = system
    from sinaflex_master_msgs.srv import ComputeKinematics
    client = h.node.create_client(ComputeKinematics, 'compute_kinematics')
    assert client.wait_for_service(timeout_sec=5)
    req = ComputeKinematics.Request(handle='left', joint_positions=[0.1, 0.2, 0.3, 0.4, 0.5,
                                                                    0.6])
    fut = client.call_async(req)
    assert h.spin_until(fut.done, 5)
    res = fut.result()
    assert res.success
    expected = evaluate(_models()['left'], np.array(req.joint_positions))
    assert np.array_equal(np.asarray(res.kinematics.jacobian).reshape(6, 6),
                          expected.jacobian_rcm_base)
    fut = client.call_async(ComputeKinematics.Request(handle='middle'))
    assert h.spin_until(fut.done, 5)
    assert not fut.result().success and 'unknown handle' in fut.result().message


def test_simulator_faults_reach_the_node_diagnostics(tmp_path):
    """
    console_simulator -> kinematics_node, three processes: NaN bursts are rejected and counted.

    The silenced left driver turns the left handle stale, the right stays fine.
    """
    domain = random_domain_id()
    node = start_process(['kinematics_node', '--ros-args', '-p', 'input_deadline_s:=0.3'],
                         domain, str(tmp_path / 'node.log'))
    sim = start_process(['console_simulator', '--ros-args', '-p', 'rate_hz:=200.0', '-p',
                         'nan_burst_period_s:=0.5', '-p', 'nan_burst_length:=3', '-p',
                         'silent_handle:=left', '-p', 'silent_after_s:=2.5', '-p',
                         'wait_for_subscribers:=true'], domain, str(tmp_path / 'sim.log'))
    h = Harness(domain, outputs=('dexterity',))
    try:
        assert h.spin_until(lambda: h.received[('right', 'dexterity')], 20)
        # One diagnostics report with the left handle stale and the right one fed (a single
        # sample could catch a scheduling hiccup of the simulator on a loaded machine).

        def left_stale_right_fed():
            left, right = h.latest_diagnostics('left'), h.latest_diagnostics('right')
            return bool(left and right and left[2].get('stale') == 'True'
                        and right[2].get('stale') == 'False')
        assert h.spin_until(left_stale_right_fed, 15)
        d = h.latest_diagnostics('right')
        assert d[2]['stale'] == 'False'
        assert int(d[2]['rejected_non_finite_position']) > 0
        assert int(d[2]['published']) > 100
        assert h.latest_diagnostics('left')[0] == 2
    finally:
        h.close()
        assert stop_process(sim) == 0
        assert stop_process(node) == 0
    for log in ('node.log', 'sim.log'):
        assert 'Traceback' not in (tmp_path / log).read_text()
