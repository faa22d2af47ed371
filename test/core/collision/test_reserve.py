"""Tests of the robust time reserve: one preempted sample cannot inflate it."""

from dftc_ros.core.collision.reserve import MissRateMargin, RobustReserve
from dftc_ros.core.errors import DftcError
import numpy as np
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


def _late_fraction(margin, overruns, deadline=1e-3):
    """Run queries whose end overshoots (deadline - margin) by each overrun; late share."""
    late = 0
    for overrun in overruns:
        is_late = overrun > margin.seconds(deadline)
        margin.record(is_late)
        late += is_late
    return late / len(overruns)


def test_the_margin_holds_the_target_miss_rate_on_a_stalling_platform():
    rng = np.random.default_rng(7)
    n = 40000
    # the work after the traversal overruns its reserve by a few us, and 4 % of the queries
    # are stalled by 20-150 us near their end (a VM's steal): 4 % late without a margin
    overruns = rng.normal(-5e-6, 3e-6, n)
    stalled = rng.random(n) < 0.04
    overruns[stalled] += rng.uniform(20e-6, 150e-6, stalled.sum())
    margin = MissRateMargin(target=0.01)
    _late_fraction(margin, overruns[:10000])      # learning
    late = _late_fraction(margin, overruns[10000:])
    assert 0.005 < late < 0.02
    expected = np.quantile(overruns, 0.99)        # the margin sits near the overrun's p99
    assert 0.5 * expected < margin.seconds(1e-3) < 1.6 * expected
    assert margin.seconds(1e-3) <= margin.cap * 1e-3


def test_a_quiet_platform_keeps_no_margin_and_one_stall_is_forgotten():
    margin = MissRateMargin(target=0.01, step=0.05)
    assert _late_fraction(margin, np.full(1000, -1e-5)) == 0.0
    assert margin.share == 0.0
    margin.record(True)                           # one query preempted for milliseconds
    assert margin.share == pytest.approx(0.05 * 0.99)
    _late_fraction(margin, np.full(99, -1e-5))    # 99 on-time queries take it back
    assert margin.share == pytest.approx(0.0, abs=1e-12)
    assert margin.peak == pytest.approx(0.05 * 0.99)   # what it reached is kept


def test_a_hopeless_platform_caps_the_margin():
    margin = MissRateMargin(target=0.01, cap=0.25)
    assert _late_fraction(margin, np.full(500, 1.0)) == 1.0   # every query preempted
    assert margin.share == pytest.approx(0.25)
    margin.reset()
    assert margin.share == 0.0 and margin.peak == 0.0 and margin.recorded == 0


@pytest.mark.parametrize('kwargs', [{'target': 0.0}, {'target': 1.0}, {'step': 0.0},
                                    {'cap': 1.0}, {'cap': -0.1}])
def test_bad_margin_settings_are_refused(kwargs):
    with pytest.raises(DftcError, match='MissRateMargin'):
        MissRateMargin(**kwargs)


def test_the_first_few_samples_cannot_let_one_stall_set_the_reserve():
    """A window of ten or fewer: its p90 was its largest sample, one preempted response."""
    reserve = RobustReserve(initial=1e-7, cap=1e-6, factor=1.5)
    reserve.add(6e-8)
    reserve.add(9e-7)   # a response preempted for 4 ms over its few thousand leaves
    assert reserve.value == pytest.approx(1.5 * 6e-8)
    reserve.add(7e-7)   # stalls come in bursts: two in three responses on a loaded machine
    assert reserve.value == pytest.approx(1.5 * 6e-8)
    for _ in range(7):
        reserve.add(5e-8)
    assert reserve.value == pytest.approx(1.5 * 6e-8)   # the two stalls left out
    for _ in range(40):
        reserve.add(8e-7)   # a lasting slow-down still moves it
    assert reserve.value == pytest.approx(1e-6)
