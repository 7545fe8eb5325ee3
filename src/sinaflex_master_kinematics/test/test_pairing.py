"""Validation of driver samples (every rejection reason) and motor/encoder pairing."""

import math

import pytest

from sinaflex_master_kinematics.core.geometry import load_geometry, validate_geometry
from sinaflex_master_kinematics.core.pairing import (DUPLICATE_JOINT, LENGTH_MISMATCH,
                                                     MISSING_JOINT, NON_FINITE, SKEW,
                                                     STAMP_BACKWARDS, UNKNOWN_JOINT, ZERO_STAMP,
                                                     HandlePairer, PairedSample, Rejection,
                                                     StreamSample, validate_sample)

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
    (-3, MOTOR, [0.1, 0.2, 0.3], ZERO_STAMP),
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
        stamps = rng.integers(-2, 10, 200)
        joints, reasons, notes = validate_samples(geometry, stream, stamps, names, pos)
        for i in range(200):
            one = validate_sample(geometry, stream, int(stamps[i]), names, pos[i].tolist())
            if isinstance(one, Rejection):
                assert reasons[i] == one
            else:
                assert reasons[i] is None and tuple(joints[i]) == one.joints
                assert notes == one.notes
    j, r, _ = validate_samples(geometry, 'motor', [1, 2], MOTOR, np.zeros((2, 2)))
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
