"""The node's rules in core.monitor: stamps, validation, limits, hysteresis, health."""

from collections import Counter
import math

import numpy as np
import pytest

from sinaflex_master_kinematics.core.dexterity import INDEX_FIELDS
from sinaflex_master_kinematics.core.geometry import load_geometry, validate_geometry
from sinaflex_master_kinematics.core import monitor
from sinaflex_master_kinematics.core.monitor import (ERROR, OK, SINGULARITY_INDICES, WARN,
                                                     HandleHealth, Rejection,
                                                     SampleValidator, SingularityHysteresis,
                                                     StreamSample, check_stamp,
                                                     classify_health, stamp_ns, within_limits)

MOTOR = ('theta1', 'theta2', 'theta3')


@pytest.fixture(scope='module')
def geometry():
    return load_geometry()


def test_stamp_ns_on_ints_and_int64_arrays():
    assert stamp_ns(2, 5) == 2_000_000_005
    sec = np.array([0, 1, 2 ** 31 - 1], np.int64)
    nsec = np.array([1, 999_999_999, 999_999_999], np.int64)
    got = stamp_ns(sec, nsec)
    assert got.tolist() == [int(s) * 10 ** 9 + int(n) for s, n in zip(sec, nsec)]


@pytest.mark.parametrize('sec, nanosec, reason', [
    (2147483647, 1_500_000_000, monitor.INVALID_STAMP),   # killed the node (issue #13)
    (5, 1_000_000_000, monitor.INVALID_STAMP),
    (-1, 0, monitor.INVALID_STAMP),
    (2 ** 31, 0, monitor.INVALID_STAMP),
    (0, 0, monitor.ZERO_STAMP),
    (0, 1, None),
    (2147483647, 999_999_999, None),
])
def test_check_stamp(sec, nanosec, reason):
    r = check_stamp(sec, nanosec)
    assert (r is None) if reason is None else (r.reason == reason and r.detail)


def test_names_are_mapped_and_velocities_efforts_go_through_the_transmission(geometry):
    d = geometry.to_dict()
    d['transmissions']['motor']['theta2'] = {'ratio': 4.0, 'sign': -1, 'zero_offset_rad': 0.5}
    g = validate_geometry(d)
    v = SampleValidator(g, 'motor', {'theta1': 'left_outer_yaw', 'theta2': 'left_m2'})
    names = ('theta3', 'left_m2', 'left_outer_yaw')
    s = v.check(3, 7, names, [0.3, 1.3, 0.1], [0.03, 0.8, 0.01], [3.0, 2.0, 1.0])
    assert isinstance(s, StreamSample) and s.stamp_ns == 3_000_000_007
    t = g.motor_transmissions['theta2']
    assert s.joints == (0.1, pytest.approx(t.to_joint(1.3)), 0.3)
    # velocity: the derivative of to_joint; effort: power conserved (tau_j * w_j = tau_r * w_r)
    h = 1e-6
    dq_draw = (t.to_joint(1.3 + h) - t.to_joint(1.3 - h)) / (2 * h)
    assert s.velocities == pytest.approx((0.01, dq_draw * 0.8, 0.03))
    assert s.efforts[1] * s.velocities[1] == pytest.approx(2.0 * 0.8)
    # The model's names are not the driver's any more.
    assert v.check(3, 7, MOTOR, [0.1, 0.2, 0.3]).reason == monitor.MISSING_JOINT
    # Velocities not one per name are ignored, not an error.
    assert v.check(3, 8, names, [0.3, 1.3, 0.1], [1.0]).velocities == ()


def test_overflow_through_the_transmission_is_rejected(geometry):
    d = geometry.to_dict()
    d['transmissions']['motor']['theta1'] = {'ratio': 0.5, 'sign': 1, 'zero_offset_rad': 0.0}
    v = SampleValidator(validate_geometry(d), 'motor')
    r = v.check(1, 0, MOTOR, [1e308, 0.0, 0.0])
    assert isinstance(r, Rejection) and r.reason == monitor.NON_FINITE


def test_too_many_joints_and_the_name_cache_bound(geometry):
    v = SampleValidator(geometry, 'motor', cache_bytes=4096)
    names = tuple(f'j{k}' for k in range(1001))
    assert v.check(1, 0, names, [0.0] * 1001).reason == monitor.TOO_MANY_JOINTS
    for k in range(500):          # fuzzed name lists: matched, but the cache stays bounded
        r = v.check(1, 0, MOTOR + (f'extra{k}' * 20,), [0.1, 0.2, 0.3, 0.0])
        assert r.notes == (monitor.UNKNOWN_JOINT,)
    assert v._cached_bytes <= 4096 and len(v._plans) < 500


def test_joint_states_mode_does_not_note_other_handles_joints(geometry):
    v = SampleValidator(geometry, 'encoder', note_unknown=False)
    s = v.check(1, 0, ('theta1', 'yaw', 'pitch', 'roll', 'gripper'), [9, 1, 2, 3, 0.1])
    assert s.joints == (1.0, 2.0, 3.0, 0.1) and s.notes == ()


def test_within_limits_includes_the_gripper_for_floats_and_arrays(geometry):
    lo, hi = geometry.joint_limits_rad['gripper']
    grips = [lo - 1e-9, lo, 0.5 * (lo + hi), hi, hi + 1e-9]
    arm = [True, True, True, False, True]
    one_by_one = [bool(within_limits(geometry, a, g)) for a, g in zip(arm, grips)]
    assert one_by_one == [False, True, True, False, False]
    assert within_limits(geometry, np.array(arm), np.array(grips)).tolist() == one_by_one


def test_hysteresis_enters_below_and_leaves_above():
    hy = SingularityHysteresis('translational', enter=0.10, leave=0.15)
    series = [0.2, 0.11, 0.099, 0.12, 0.149, 0.151, 0.12, 0.05]
    assert [hy.update(v) for v in series] == [None, None, monitor.ENTERED, None, None,
                                              monitor.LEFT, None, monitor.ENTERED]
    assert SingularityHysteresis(enter=0.1, leave=0.15).run(series) == \
        [False, False, True, True, True, False, False, True]
    with pytest.raises(ValueError):
        SingularityHysteresis(enter=0.2, leave=0.1)
    with pytest.raises(ValueError):
        SingularityHysteresis('yoshikawa')


def test_hysteresis_watches_the_configured_index():
    class Idx:
        manipulability, translational_inverse_condition = 0.01, 0.9
        rotational_inverse_condition = 0.5
    assert SingularityHysteresis('manipulability').value(Idx) == 0.01
    assert SingularityHysteresis('translational').value(Idx) == 0.9
    # position: where the node finds the index in the core's index values.
    for index, field in SINGULARITY_INDICES.items():
        assert INDEX_FIELDS[SingularityHysteresis(index).position] == field


def test_health_returns_to_ok_once_rejections_stop():
    h = HandleHealth()
    h.received['motor'] += 10
    h.rejected['stamp_backwards'] += 1
    h.published += 9
    level, message = classify_health(h.close_window(), h.published, False, False, False)
    assert level == WARN and 'stamp_backwards 1' in message
    h.published += 10                      # a clean window
    win = h.close_window()
    assert win.published == 10 and not win.rejected
    assert classify_health(win, h.published, False, False, False) == (OK, 'ok')
    assert h.rejected == Counter({'stamp_backwards': 1})     # cumulative kept for counters


def test_health_levels():
    h = HandleHealth()
    assert classify_health(h.window(), 0, False, False, False)[0] == WARN   # waiting
    h.rejected['zero_stamp'] += 3
    assert classify_health(h.window(), 0, False, False, False)[0] == ERROR
    assert classify_health(h.close_window(), 5, True, False, False)[0] == ERROR  # stale
    w = h.window()
    assert classify_health(w, 5, False, True, False) == (WARN, 'near singularity')
    assert classify_health(w, 5, False, False, True) == (WARN, 'joints out of limits')
    assert 'clocks' in classify_health(w, 5, False, False, False, stamp_offset_s=-2.0)[1]
    assert classify_health(w, 5, False, False, False, stamp_offset_s=0.5)[0] == OK
    assert math.isfinite(OK + WARN + ERROR)
