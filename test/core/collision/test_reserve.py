"""Tests of the robust time reserve: one preempted sample cannot inflate it."""

from dftc_ros.core.collision.reserve import RobustReserve
from dftc_ros.core.errors import DftcError
import pytest


def test_one_preempted_sample_does_not_move_the_reserve():
    reserve = RobustReserve(initial=1e-5, cap=2e-4)
    for _ in range(40):
        reserve.add(2e-5)
    assert reserve.value == pytest.approx(2e-5)
    reserve.add(4.7e-3)   # the process lost the CPU during one response
    for _ in range(3):
        reserve.add(2e-5)
    assert reserve.value == pytest.approx(2e-5)


def test_a_lasting_slow_down_moves_the_reserve_but_never_past_the_cap():
    reserve = RobustReserve(initial=1e-5, cap=2e-4)
    for _ in range(40):
        reserve.add(5e-5)
    assert reserve.value == pytest.approx(5e-5)
    for _ in range(40):
        reserve.add(1.0)
    assert reserve.value == pytest.approx(2e-4)
    reserve.reset()
    assert reserve.value == pytest.approx(1e-5) and reserve.samples == 0


def test_bad_samples_are_ignored_and_bad_settings_refused():
    reserve = RobustReserve(initial=1e-5, cap=1e-4)
    reserve.add(float('nan'))
    reserve.add(-1.0)
    reserve.add(float('inf'))
    assert reserve.samples == 0 and reserve.value == pytest.approx(1e-5)
    with pytest.raises(DftcError, match='initial'):
        RobustReserve(initial=1.0, cap=0.5)
