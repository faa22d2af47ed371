"""Lockstep over BEST_EFFORT loop streams: a lost state or answer is repaired by a resend."""

import time

import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import qos  # noqa: E402, I100
from dftc_ros.nodes.fast_spin import RESEND_S  # noqa: E402
from dftc_ros.nodes.physics_forces import ForceIntake  # noqa: E402
from rclpy.qos import ReliabilityPolicy  # noqa: E402


class _Waits:
    """A wait set whose first ``silent`` waits time out (sleeping their timeout), then ready."""

    def __init__(self, silent, sleeps=True):
        self.silent = silent
        self.sleeps = sleeps
        self.timeouts = []

    def wait(self, timeout_s):
        self.timeouts.append(timeout_s)
        if len(self.timeouts) > self.silent:
            return True
        if self.sleeps:
            time.sleep(timeout_s)
        return False


class _Publisher:

    def __init__(self):
        self.sent = []

    def publish(self, data):
        self.sent.append(data)


class _Context:

    def ok(self):
        return True


class _Intake(ForceIntake):
    """Just what ForceIntake._wait_resending reads of a physics node."""

    def __init__(self, silent, stamp_ns=7, state_stamp_ns=7, lag=0):
        self.params = {'lockstep_lag': lag}
        self._answer_wait = _Waits(silent)
        self.scene_state_pub = _Publisher()
        self.counters = {}
        self.context = _Context()
        self._stamp_ns = stamp_ns
        self._state_bytes = (state_stamp_ns, b'state bytes')


def test_the_current_state_goes_again_after_each_silent_resend_interval():
    intake = _Intake(silent=3)
    assert intake._wait_resending(10.0)
    assert intake.scene_state_pub.sent == [b'state bytes'] * 3
    assert intake.counters['states_resent'] == 3
    assert max(intake._answer_wait.timeouts) <= RESEND_S


def test_an_early_wakeup_without_an_answer_ends_the_wait_and_is_counted():
    intake = _Intake(silent=5)
    intake._answer_wait.sleeps = False  # "nothing ready" at once
    assert not intake._wait_resending(10.0)
    assert intake.scene_state_pub.sent == []
    assert intake.counters['early_wakeups'] == 1


def test_an_answer_in_time_sends_nothing_again():
    intake = _Intake(silent=0)
    assert intake._wait_resending(10.0)
    assert intake.scene_state_pub.sent == [] and intake.counters['states_resent'] == 0


def test_an_older_state_is_never_sent_again():
    # the last state was refused (not finite): the bytes held are of an earlier step
    intake = _Intake(silent=2, stamp_ns=8, state_stamp_ns=7)
    assert intake._wait_resending(10.0)
    assert intake.scene_state_pub.sent == []


def test_a_pipelined_node_never_sends_its_last_state_again():
    # it awaits the answer to the state before: a resend could push that one out
    intake = _Intake(silent=2, lag=1)
    assert intake._wait_resending(10.0)
    assert intake.scene_state_pub.sent == []


def test_a_wait_shorter_than_the_interval_ends_without_a_resend():
    intake = _Intake(silent=100)
    assert not intake._wait_resending(0.5 * RESEND_S)
    assert intake.scene_state_pub.sent == []


def test_the_loop_streams_are_best_effort_depth_one():
    profile = qos.loop_qos()
    assert profile.reliability == ReliabilityPolicy.BEST_EFFORT and profile.depth == 1
    assert qos.state_qos().reliability == ReliabilityPolicy.RELIABLE  # the external ones
