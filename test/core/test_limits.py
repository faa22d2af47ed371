"""Plausibility bounds of core/limits.py and the pose-command twist of PosedBody (issue 11 D1)."""

from dftc_ros.core.limits import CommandLimits, CommandRefused, coordinate_problem
from dftc_ros.core.limits import force_problem
from dftc_ros.core.world import PosedBody
import numpy as np
import pytest

REST = np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1], [0.0, 0.0, 0.0]])
IDENTITY = (0.0, 0.0, 0.0, 1.0)


def _tool():
    return PosedBody(REST, (0.0, 0.0, 0.1), IDENTITY, name='tool')


def test_two_commands_one_nanosecond_apart_do_not_make_a_huge_velocity():
    body = _tool()
    body.command((0.0, 0.0, 0.1), IDENTITY, stamp=0.5)
    with pytest.raises(CommandRefused, match='max_command_speed'):
        body.command((0.005, 0.0, 0.1), IDENTITY, stamp=0.5 + 1e-9)  # 5 mm in 1 ns
    assert np.abs(body.velocities).max() == 0.0
    np.testing.assert_allclose(body.position, [0.0, 0.0, 0.1])
    # a small step 1 ns later moves the pose but is no interval to difference over
    body.command((0.0001, 0.0, 0.1), IDENTITY, stamp=0.5 + 2e-9)
    assert np.abs(body.linear).max() == 0.0
    np.testing.assert_allclose(body.position, [0.0001, 0.0, 0.1])


def test_a_stream_gives_its_velocity_over_min_interval():
    body = _tool()
    for k in range(5):  # 0.1 m/s along x, commands every 2 ms
        body.command((0.0002 * k, 0.0, 0.1), IDENTITY, stamp=0.002 * k)
    np.testing.assert_allclose(body.linear, [0.1, 0.0, 0.0], atol=1e-9)
    # ten commands 0.1 ms apart (below min_interval 1 ms): the estimate still spans >= 1 ms
    body = _tool()
    for k in range(30):
        body.command((1e-5 * k, 0.0, 0.1), IDENTITY, stamp=1e-4 * k)
    np.testing.assert_allclose(body.linear, [0.1, 0.0, 0.0], atol=1e-9)


def test_future_and_backward_stamps_are_refused_and_leave_no_stale_velocity():
    body = _tool()
    with pytest.raises(CommandRefused, match='ahead of the simulated time'):
        body.command((0.0, 0.0, 0.1), IDENTITY, stamp=float(2 ** 31 - 1))
    body.command((0.0, 0.0, 0.1), IDENTITY, stamp=0.010)
    body.command((0.001, 0.0, 0.1), IDENTITY, stamp=0.020)
    np.testing.assert_allclose(body.linear, [0.1, 0.0, 0.0], atol=1e-9)
    with pytest.raises(CommandRefused, match='older than the command already held'):
        body.command((0.002, 0.0, 0.1), IDENTITY, stamp=0.015)
    assert np.abs(body.linear).max() == 0.0  # no stale velocity kept
    np.testing.assert_allclose(body.position, [0.001, 0.0, 0.1])


def test_acceleration_and_angular_speed_are_bounded():
    limits = CommandLimits(max_acceleration=100.0)
    body = _tool()
    body.limits = limits
    body.command((0.0, 0.0, 0.1), IDENTITY, stamp=0.0)
    with pytest.raises(CommandRefused, match='max_command_acceleration'):
        body.command((0.0005, 0.0, 0.1), IDENTITY, stamp=0.001)  # 0 -> 0.5 m/s in 1 ms
    turn = (0.0, 0.0, np.sin(0.5), np.cos(0.5))  # 1 rad in 1 ms
    with pytest.raises(CommandRefused, match='max_command_angular_speed'):
        body.command((0.0, 0.0, 0.1), turn, stamp=0.001)
    body.command((0.00005, 0.0, 0.1), IDENTITY, stamp=0.001)  # 0.05 m/s: 50 m/s^2
    np.testing.assert_allclose(body.linear, [0.05, 0.0, 0.0], atol=1e-9)


def test_the_twist_expires_when_commands_stop():
    body = _tool()
    body.command((0.0, 0.0, 0.1), IDENTITY, stamp=0.0)
    body.command((0.0001, 0.0, 0.1), IDENTITY, stamp=0.002)
    assert body.linear[0] > 0.0
    for _ in range(4):  # sim time 4 ms: still within twice the 2 ms interval
        body.advance(0.001)
    assert body.linear[0] > 0.0
    for _ in range(3):
        body.advance(0.001)
    assert np.abs(body.velocities).max() == 0.0


def test_coordinate_and_force_bounds_name_the_value():
    assert coordinate_problem(np.zeros((4, 3)), 1e4) is None
    values = np.zeros((4, 3))
    values[2, 1] = 1e300
    reason = coordinate_problem(values, 1e4, 'positions')
    assert 'positions[2, 1]' in reason and '1e+300' in reason and '10000' in reason
    forces = np.zeros((3, 3))
    assert force_problem(forces, 100.0) is None
    forces[1] = [0.0, 0.0, 1e3]
    assert 'vertex 1' in force_problem(forces, 100.0)
    forces[1] = [1e300, 1e300, 0.0]  # its norm overflows: still refused, no warning
    assert 'vertex 1' in force_problem(forces, 100.0)
