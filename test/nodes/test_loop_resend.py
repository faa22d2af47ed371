"""Lockstep over BEST_EFFORT loop streams: a lost state or answer is repaired by a resend."""

import time

import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import qos  # noqa: E402, I100
from dftc_ros.nodes.fast_spin import RESEND_S  # noqa: E402
from dftc_ros.nodes.lockstep_wait import LockstepWait  # noqa: E402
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


class _Logger:

    def __init__(self):
        self.warnings = []

    def warning(self, text, **_):
        self.warnings.append(text)


class _Intake(ForceIntake, LockstepWait):
    """Just what ForceIntake._wait_resending reads of a physics node."""

    def __init__(self, silent, stamp_ns=7, state_stamp_ns=7, lag=0, timeout=1.0):
        self.params = {'lockstep_lag': lag, 'lockstep_timeout': timeout}
        self._dt_ns = 1
        self._local = None
        self._answer_wait = _Waits(silent)
        self.scene_state_pub = _Publisher()
        self.counters = {'pipelined_resends': 0}
        self.context = _Context()
        self._stamp_ns = stamp_ns
        self._state_bytes = (state_stamp_ns, b'state bytes')
        self.logger = _Logger()

    def get_logger(self):
        return self.logger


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


def test_a_pipelined_first_step_sends_its_first_state_again_as_lockstep_does():
    """Lag 1, first step: it waits for the answer to state 0, resent every RESEND_S.

    The first state can be lost while DDS matches the two nodes: nothing else would ever
    be answered, and the run stood still for a lockstep_timeout. Counted, logged once.
    """
    intake = _Intake(silent=3, lag=1, stamp_ns=0, state_stamp_ns=0)
    assert intake._required_stamp() == 0 and intake._resend_interval_s() == RESEND_S
    assert intake._wait_resending(10.0)
    assert intake.scene_state_pub.sent == [b'state bytes'] * 3
    assert intake.counters['pipelined_resends'] == intake.counters['states_resent'] == 3
    assert len(intake.logger.warnings) == 1 and 'pipelined' in intake.logger.warnings[0]


def test_a_pipelined_node_waits_half_a_timeout_before_it_sends_its_newest_state_again():
    """Later steps await the answer to the state before: a resend could push that one out.

    A slow collision node may still hold it queued; only two losses in a row (or a lost
    answer) need the resend, after half of lockstep_timeout (at least RESEND_S).
    """
    intake = _Intake(silent=2, lag=1, timeout=1.0)
    assert intake._required_stamp() == 6 and intake._resend_interval_s() == 0.5
    assert intake._wait_resending(10.0)   # 2 x RESEND_S silent: not overdue
    assert intake.scene_state_pub.sent == []
    slow = _Intake(silent=12, lag=1, timeout=1.0)
    assert slow._wait_resending(10.0)     # 12 x RESEND_S = 0.6 s silent: once
    assert slow.scene_state_pub.sent == [b'state bytes']
    assert _Intake(silent=0, lag=1, timeout=0.01)._resend_interval_s() == RESEND_S


def test_a_wait_shorter_than_the_interval_ends_without_a_resend():
    intake = _Intake(silent=100)
    assert not intake._wait_resending(0.5 * RESEND_S)
    assert intake.scene_state_pub.sent == []


def test_the_loop_streams_are_best_effort_depth_one():
    profile = qos.loop_qos()
    assert profile.reliability == ReliabilityPolicy.BEST_EFFORT and profile.depth == 1
    assert qos.state_qos().reliability == ReliabilityPolicy.RELIABLE  # the external ones
