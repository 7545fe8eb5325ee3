"""Per-key log throttling (throttle.py)."""

import pytest

from sinaflex_master_kinematics.ros.throttle import Throttle


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_first_message_of_each_key_passes_then_once_per_period():
    clock = FakeClock()
    th = Throttle(2.0, clock)
    assert th.ready('a') and th.ready('b')          # keys are independent
    assert not th.ready('a')
    clock.t += 1.999
    assert not th.ready('a') and not th.ready('b')
    clock.t += 0.001                                # exactly one period later
    assert th.ready('a')
    assert not th.ready('a')                        # the period restarted
    assert th.ready('b')


def test_period_zero_lets_everything_through_and_can_change_at_run_time():
    clock = FakeClock()
    th = Throttle(0.0, clock)
    assert all(th.ready('x') for _ in range(5))
    th.period_s = 10.0
    assert not th.ready('x')
    clock.t += 10.0
    assert th.ready('x')


@pytest.mark.parametrize('bad', [-1.0, float('nan')])
def test_negative_or_nan_period_is_refused(bad):
    with pytest.raises(ValueError, match='period_s'):
        Throttle(bad)
