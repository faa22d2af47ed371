"""The platform-stall probe counts the runs a fake clock stalls, and only those."""

import math

from dftc_ros.bench.platform_stalls import fixed_work, hit_probability, platform_stalls
import numpy as np
import pytest


class SteppingClock:
    """A clock that advances 10 us per run of the work, 200 us more on every 50th run."""

    def __init__(self):
        self.now = 0.0
        self.runs = 0

    def __call__(self):
        return self.now

    def work(self, values):
        self.runs += 1
        self.now += 10e-6 + (200e-6 if self.runs % 50 == 0 else 0.0)


def test_stalls_of_a_fake_clock_are_counted_with_their_size_and_share():
    clock = SteppingClock()
    result = platform_stalls(clock, seconds=0.05, work=clock.work, size=4)
    runs = result['runs']
    assert result['run_s'] == pytest.approx(10e-6)
    assert result['stalls'] == (runs + 1) // 50  # the warm-up run is not timed
    assert result['largest_s'] == pytest.approx(200e-6)
    total = runs * 10e-6 + result['stalls'] * 200e-6
    assert result['stalls_per_s'] == pytest.approx(result['stalls'] / total)
    assert result['lost_fraction'] == pytest.approx(result['stalls'] * 200e-6 / total)


def test_a_clock_without_stalls_reports_none_and_bad_arguments_are_refused():
    clock = SteppingClock()
    clock.work = lambda values: setattr(clock, 'now', clock.now + 10e-6)
    result = platform_stalls(clock, seconds=0.01, work=clock.work, size=4)
    assert result['stalls'] == 0 and result['lost_fraction'] == 0.0
    with pytest.raises(ValueError, match='seconds'):
        platform_stalls(clock, seconds=0.0)
    assert fixed_work(np.ones(3)) == pytest.approx(3.0000003)


def test_hit_probability_is_poisson():
    assert hit_probability(0.0, 1.0) == 0.0
    assert hit_probability(100.0, 3e-4) == pytest.approx(1.0 - math.exp(-0.03))
    assert hit_probability(-1.0, 1.0) == 0.0
