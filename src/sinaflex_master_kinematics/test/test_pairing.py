"""Validation of driver samples (every rejection reason) and motor/encoder pairing."""

import math

import pytest

from sinaflex_master_kinematics.core.geometry import load_geometry, validate_geometry
from sinaflex_master_kinematics.core.monitor import (DUPLICATE_JOINT, INVALID_STAMP,
                                                     LENGTH_MISMATCH, MISSING_JOINT, NON_FINITE,
                                                     SKEW, STAMP_BACKWARDS, UNKNOWN_JOINT,
                                                     ZERO_STAMP, Rejection, StreamSample)
from sinaflex_master_kinematics.core.pairing import (HandlePairer, PairedSample,
                                                     validate_sample)

MOTOR = ['theta1', 'theta2', 'theta3']
ENC = ['yaw', 'pitch', 'roll', 'gripper']
MS = 1_000_000


@pytest.fixture(scope='module')
def geometry():
    return load_geometry()


def test_valid_samples_in_any_order_with_extra_joints(geometry):
    s = validate_sample(geometry, 'motor', 5, ['theta3', 'extra', 'theta1', 'theta2'],
                        [0.3, 9.0, 0.1, 0.2])
    assert isinstance(s, StreamSample)
    assert s.joints == (0.1, 0.2, 0.3) and s.notes == (UNKNOWN_JOINT,)
    e = validate_sample(geometry, 'encoder', 5, ENC, [0.4, 0.5, 0.6, 0.1])
    assert e.joints == (0.4, 0.5, 0.6, 0.1) and e.notes == ()


@pytest.mark.parametrize('stamp, names, positions, reason', [
    (5, MOTOR, [0.1, float('nan'), 0.3], NON_FINITE),
    (5, MOTOR, [0.1, float('inf'), 0.3], NON_FINITE),
    (5, ['theta1', 'theta2'], [0.1, 0.2], MISSING_JOINT),
    (5, ['theta1', 'theta1', 'theta2', 'theta3'], [0.1, 0.1, 0.2, 0.3], DUPLICATE_JOINT),
    (5, MOTOR, [0.1, 0.2], LENGTH_MISMATCH),
    (5, MOTOR, [0.1, 0.2, 0.3, 0.4], LENGTH_MISMATCH),
    (0, MOTOR, [0.1, 0.2, 0.3], ZERO_STAMP),
    (-3, MOTOR, [0.1, 0.2, 0.3], INVALID_STAMP),
])
def test_rejections_name_their_reason(geometry, stamp, names, positions, reason):
    r = validate_sample(geometry, 'motor', stamp, names, positions)
    assert isinstance(r, Rejection) and r.reason == reason and r.detail


def test_transmissions_are_applied(geometry):
    d = geometry.to_dict()
    d['transmissions']['motor']['theta2'] = {'ratio': 4.0, 'sign': -1, 'zero_offset_rad': 0.5}
    g = validate_geometry(d)
    s = validate_sample(g, 'motor', 1, MOTOR, [0.0, 1.3, 0.0])
    assert s.joints[1] == pytest.approx(-(1.3 - 0.5) / 4.0)


def sample(stream, stamp_ms, joints=None):
    joints = joints or ((0.1, 0.2, 0.3) if stream == 'motor' else (0.4, 0.5, 0.6, 0.05))
    return StreamSample(stream, int(stamp_ms * MS), joints)


def test_on_any_pairs_every_new_sample_with_the_newer_stamp():
    p = HandlePairer('on_any', 20 * MS)
    assert p.offer(sample('motor', 100)) is None                  # waiting for the encoder
    out = p.offer(sample('encoder', 101))
    assert isinstance(out, PairedSample)
    assert out.stamp_ns == 101 * MS and out.skew_ns == 1 * MS and out.trigger == 'encoder'
    assert out.q == (0.1, 0.2, 0.3, 0.4, 0.5, 0.6) and out.gripper_rad == 0.05
    out = p.offer(sample('motor', 103))
    assert out.stamp_ns == 103 * MS and out.trigger == 'motor'


def test_on_motor_and_on_encoder_policies():
    p = HandlePairer('on_motor', 20 * MS)
    p.offer(sample('encoder', 100))
    assert isinstance(p.offer(sample('motor', 101)), PairedSample)
    assert p.offer(sample('encoder', 102)) is None
    p = HandlePairer('on_encoder', 20 * MS)
    p.offer(sample('motor', 100))
    assert isinstance(p.offer(sample('encoder', 101)), PairedSample)
    assert p.offer(sample('motor', 102)) is None


def test_timer_policy_pairs_only_when_something_is_new():
    p = HandlePairer('timer', 20 * MS)
    assert p.offer(sample('motor', 100)) is None and p.offer(sample('encoder', 100)) is None
    assert isinstance(p.pair(), PairedSample)
    assert p.pair() is None
    p.offer(sample('motor', 101))
    assert p.pair().stamp_ns == 101 * MS


def test_skew_and_stamp_order():
    p = HandlePairer('on_any', 5 * MS)
    p.offer(sample('motor', 100))
    r = p.offer(sample('encoder', 110))
    assert isinstance(r, Rejection) and r.reason == SKEW and '10.000 ms' in r.detail
    r = p.offer(sample('encoder', 109))
    assert r.reason == STAMP_BACKWARDS
    r = p.offer(sample('encoder', 110))
    assert r.reason == STAMP_BACKWARDS                            # equal is not newer
    assert isinstance(p.offer(sample('motor', 108)), PairedSample)  # skew 2 ms
    with pytest.raises(ValueError):
        HandlePairer('sometimes')


def test_gripper_is_reported_not_kinematic(geometry):
    e = validate_sample(geometry, 'encoder', 1, ENC, [0, 0, 0, math.pi])
    assert e.joints[3] == math.pi


def test_batch_validation_gives_the_same_outcome_as_one_by_one(geometry):
    import numpy as np
    from sinaflex_master_kinematics.core.pairing import validate_samples
    rng = np.random.default_rng(9)
    for names in (MOTOR, ['theta3', 'x', 'theta1', 'theta2'], ['theta1', 'theta1', 'theta2'],
                  ['theta1', 'theta2'], ENC + ['spare']):
        stream = 'encoder' if 'yaw' in names else 'motor'
        pos = rng.normal(size=(200, len(names)))
        pos[rng.random(pos.shape) < 0.05] = np.nan
        pos[rng.random(pos.shape) < 0.02] = np.inf
        # Finite raw values whose joint value overflows (1e308 through a ratio above 1).
        pos[rng.random(pos.shape) < 0.02] = 1.7e308
        stamps = rng.integers(-2, 10, 200)
        # Stamps at and beyond the largest sec an output can carry, and negative ones.
        edge = rng.random(200) < 0.1
        stamps[edge] = rng.choice([(2**31 - 1) * 10**9, 2**31 * 10**9, -10**9, 10**9 - 1],
                                  int(edge.sum()))
        joints, reasons, notes = validate_samples(geometry, stream, stamps, names, pos)
        for i in range(200):
            one = validate_sample(geometry, stream, int(stamps[i]), names, pos[i].tolist())
            if isinstance(one, Rejection):
                assert reasons[i] == one
            else:
                assert reasons[i] is None and tuple(joints[i]) == one.joints
                assert notes == one.notes
    j, r, _ = validate_samples(geometry, 'motor', [1, 2], MOTOR, np.zeros((2, 2)))
    j, r, _ = validate_samples(geometry, 'motor', [], MOTOR, np.zeros((0, 3)))
    assert j.shape == (0, 3) and r == []
    assert all(x.reason == LENGTH_MISMATCH for x in r)


def test_a_clock_reset_restarts_pairing_instead_of_blocking_it():
    p = HandlePairer('on_any', 20 * MS)
    p.offer(sample('motor', 5000))
    assert isinstance(p.offer(sample('encoder', 5001)), PairedSample)
    # 10 ms back: a late sample, rejected.
    assert p.offer(sample('motor', 4990)).reason == STAMP_BACKWARDS
    # 4 s back: the driver restarted. Pairing starts afresh from the new clock.
    assert p.offer(sample('motor', 1000)) is None and p.resets == 1
    assert p.latest['encoder'] is None
    out = p.offer(sample('encoder', 1001))
    assert isinstance(out, PairedSample) and out.stamp_ns == 1001 * MS


def test_cycle_policy_gives_one_output_per_driver_cycle_whichever_stream_comes_first():
    p = HandlePairer('cycle', 2 * MS)
    outputs = []
    for k in range(100):
        t = 1000 + k                                   # a 1 kHz driver cycle [ms]
        first, second = ('motor', 'encoder') if k % 3 else ('encoder', 'motor')
        for stream, dt in ((first, 0.0), (second, 0.1)):
            out = p.offer(sample(stream, t + dt))
            if out is not None:
                outputs.append(out)
    assert len(outputs) == 100 and all(isinstance(o, PairedSample) for o in outputs)
    assert all(o.skew_ns == pytest.approx(0.1 * MS, abs=1) for o in outputs)
    assert [o.stamp_ns for o in outputs] == sorted({o.stamp_ns for o in outputs})
    # on_any: two outputs a cycle, one of them pairing a fresh sample with a stale one.
    p = HandlePairer('on_any', 2 * MS)
    n = sum(isinstance(p.offer(sample(s, 1000 + k + dt)), PairedSample)
            for k in range(100) for s, dt in (('motor', 0.0), ('encoder', 0.1)))
    assert n == 199


def test_cycle_policy_with_a_silent_stream_still_gives_outputs_of_the_other():
    p = HandlePairer('cycle', 20 * MS, timeout_ns=5 * MS)
    p.offer(sample('motor', 100))
    assert isinstance(p.offer(sample('encoder', 100.2)), PairedSample)
    # The encoder goes silent: each motor sample is paired with its last sample when the
    # next motor sample comes (it missed the cycle), or when the timeout expires it.
    assert p.offer(sample('motor', 101), now_ns=0) is None
    out = p.offer(sample('motor', 102), now_ns=1 * MS)
    assert out.stamp_ns == 101 * MS and out.trigger == 'timeout' and out.skew_ns == 0.8 * MS
    assert p.expire(now_ns=5 * MS) is None                  # waited 4 ms: not yet
    out = p.expire(now_ns=7 * MS)
    assert out.stamp_ns == 102 * MS and p.pending is None
    assert p.expire(now_ns=100 * MS) is None
    # Beyond max_skew the stale partner is refused, as in every policy.
    p.offer(sample('motor', 130))
    assert p.offer(sample('motor', 131)).reason == SKEW


def test_cycle_policy_at_different_stream_rates():
    # Motor at 1 kHz, encoder at 500 Hz: every motor sample gives one output.
    p = HandlePairer('cycle', 3 * MS)
    outs = []
    for k in range(40):
        for s in (('motor', 'encoder') if k % 2 == 0 else ('motor',)):
            out = p.offer(sample(s, 1000 + k + (0.1 if s == 'encoder' else 0.0)))
            outs.append(out) if out is not None else None
    outs.append(p.expire(10 ** 12))
    assert len(outs) == 40 and all(isinstance(o, PairedSample) for o in outs)
    assert [o.stamp_ns for o in outs] == sorted(o.stamp_ns for o in outs)


def test_velocities_and_efforts_are_paired_when_both_streams_send_them():
    p = HandlePairer('cycle', 2 * MS)
    m = StreamSample('motor', 100 * MS, (0.1, 0.2, 0.3), (), (1.0, 2.0, 3.0), (4.0, 5.0, 6.0))
    e = StreamSample('encoder', 100 * MS, (0.4, 0.5, 0.6, 0.05), (), (7.0, 8.0, 9.0, 0.5),
                     (1.5, 2.5, 3.5, 0.1))
    p.offer(m)
    out = p.offer(e)
    assert out.qd == (1.0, 2.0, 3.0, 7.0, 8.0, 9.0)
    assert out.effort == (4.0, 5.0, 6.0, 1.5, 2.5, 3.5)
    p.offer(StreamSample('motor', 101 * MS, (0.1, 0.2, 0.3)))
    assert p.offer(StreamSample('encoder', 101 * MS, (0.4, 0.5, 0.6, 0.05), (),
                                (7.0, 8.0, 9.0, 0.5))).qd == ()
