"""The two-process cycle and dense rates of ``dftc bench loop`` use the physics node's clock."""

from dftc_ros.bench.loop import seconds_per_step
from dftc_ros.core.errors import DftcError
import pytest


def sample(step: int, wall_s: float):
    """Return one ``dftc physics`` diagnostics sample as the bench keeps it (strings)."""
    return {'step': str(step), 'wall_s': repr(wall_s), 'mode': 'lockstep'}


def test_samples_taken_in_a_burst_still_give_the_physics_rate():
    # a starved reader takes two queued samples microseconds apart: 300 steps that the
    # physics node ran in 0.6 s are 2 ms each whatever the receive times were
    first, last = sample(30, 5000.0), sample(330, 5000.6)
    assert seconds_per_step(first, last, 300) == pytest.approx(0.002)


def test_a_window_with_too_few_steps_is_refused():
    with pytest.raises(DftcError, match='holds 0 physics steps .* at least 4'):
        seconds_per_step(sample(30, 1.0), sample(30, 1.2), 4)
    with pytest.raises(DftcError, match='holds 3 physics steps'):
        seconds_per_step(sample(30, 1.0), sample(33, 1.2), 4)


def test_a_window_without_wall_time_is_refused():
    with pytest.raises(DftcError, match='wall time 0 s'):
        seconds_per_step(sample(30, 7.5), sample(330, 7.5), 300)


def test_a_sample_without_the_physics_clock_is_refused():
    with pytest.raises(DftcError, match='wall_s'):
        seconds_per_step({'step': '30'}, sample(330, 1.0), 300)


def test_the_dense_rates_use_the_node_clock_not_the_receive_time():
    from dftc_ros.bench.loop_dense import node_rate

    # 250 publications over 2.5 s of the node's clock: 100 Hz, however the samples arrived
    first = {'wall_s': '100.0', 'dense_published': '40'}
    last = {'wall_s': '102.5', 'dense_published': '290'}
    assert node_rate(first, last, 'dense_published') == pytest.approx(100.0)
    with pytest.raises(DftcError, match='wall time 0 s'):
        node_rate(first, dict(last, wall_s='100.0'), 'dense_published')
    with pytest.raises(DftcError, match='fem_steps'):
        node_rate(first, last, 'fem_steps')
