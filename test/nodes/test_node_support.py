"""The small helpers of both nodes: drop accounting, percentiles, frame ids, caches."""

from pathlib import Path

from dftc_ros.nodes.node_support import check_frame_id, InputGuard, make_cache
from dftc_ros.nodes.node_support import seconds_to_nanoseconds, Timings
import numpy as np
import pytest


class FakeLogger:
    """Keeps what would have been logged."""

    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(('warning', text))

    def error(self, text):
        self.lines.append(('error', text))


class FakeClock:
    """A clock that moves only when told."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_drops_are_all_counted_but_logged_at_most_once_per_period_per_topic():
    logger, clock = FakeLogger(), FakeClock()
    guard = InputGuard(logger, throttle_s=2.0, clock=clock)
    for index in range(5):
        guard.drop('/a', f'bad {index}')
    guard.drop('/b', 'other')
    assert guard.dropped == {'/a': 5, '/b': 1} and guard.total == 6
    assert guard.last_reason['/a'] == 'bad 4'
    assert [text for _, text in logger.lines] == ['dropped a message on /a: bad 0',
                                                  'dropped a message on /b: other']
    clock.now += 2.5
    guard.drop('/a', 'late')
    assert logger.lines[-1][1] == ('dropped a message on /a: late (4 more dropped since the '
                                   'last report: 4 x bad # (the last: bad 4))')


def test_drops_inside_a_period_are_reported_with_their_reasons_when_it_ends():
    logger, clock = FakeLogger(), FakeClock()
    guard = InputGuard(logger, throttle_s=2.0, clock=clock)
    guard.drop('/pose', 'zero quaternion')
    for value in ('nan', 'inf', '1e9'):
        guard.drop('/pose', f'pose.position.x = {value} is outside [-100, 100] m')
    guard.drop('/pose', "frame 'map' is not 'world'")
    for index in range(6):  # more kinds than kept (4): the rest count as other reasons
        guard.drop('/pose', f'kind{"abcdef"[index]} of defect')
    guard.flush()  # still inside the period: nothing logged yet
    assert len(logger.lines) == 1
    clock.now += 2.0
    guard.flush()
    assert logger.lines[-1] == ('warning', 'dropped messages on /pose: 10 more dropped since '
                                'the last report: 4 x other reasons (the last: kindf of '
                                'defect); 3 x pose.position.x = # is outside [#, #] m (the '
                                'last: pose.position.x = 1e9 is outside [-100, 100] m); '
                                "frame 'map' is not 'world'; "
                                'kinda of defect; kindb of defect')
    assert guard.dropped == {'/pose': 11}
    clock.now += 10.0
    guard.flush()  # nothing new: nothing logged
    assert len(logger.lines) == 2


def test_internal_errors_log_the_traceback_once_then_throttle():
    logger, clock = FakeLogger(), FakeClock()
    guard = InputGuard(logger, throttle_s=1.0, clock=clock)
    for _ in range(3):
        try:
            raise ValueError('boom')
        except ValueError as error:
            guard.internal_error('_step', error)
    assert guard.internal_errors == 3
    assert len(logger.lines) == 1 and 'Traceback' in logger.lines[0][1]
    clock.now += 1.5
    guard.internal_error('_step', ValueError('boom'))
    assert '2 more since the last report' in logger.lines[-1][1]
    assert 'Traceback' not in logger.lines[-1][1]


def test_timings_window_percentiles_match_numpy():
    timings = Timings(size=4)
    assert timings.percentile(50) is None and timings.summary('x') == {}
    for value in (5.0, 1.0, 2.0, 3.0, 4.0):
        timings.add(value)
    assert len(timings) == 4 and timings.count == 5  # the oldest sample left the window
    window = [1.0, 2.0, 3.0, 4.0]
    assert timings.percentile(50) == pytest.approx(np.percentile(window, 50))
    summary = timings.summary('q')
    assert summary['q_p99_s'] == pytest.approx(np.percentile(window, 99))
    assert summary['q_max_s'] == 4.0


@pytest.mark.parametrize('frame', ['world', 'map', 'robot_1/base_link', 'a.b-c'])
def test_valid_frame_ids_pass(frame):
    assert check_frame_id({'frame_id': frame}) is None


@pytest.mark.parametrize('frame', ['', '/world', ' world', 'two words', '-x', '.x'])
def test_invalid_frame_ids_are_refused_with_the_value(frame):
    reason = check_frame_id({'frame_id': frame})
    assert reason and repr(frame) in reason


def test_cache_folder_and_nanoseconds(tmp_path):
    assert make_cache(str(tmp_path)).root == Path(tmp_path) / 'prepared'
    assert make_cache('').root.name == 'prepared'
    assert seconds_to_nanoseconds(0.001) == 1_000_000
    assert seconds_to_nanoseconds(1.5e-9) == 2


class FakePublisher:
    """Counts how often rcl would be asked for its subscribers."""

    def __init__(self, subscribers=0):
        self.subscribers = subscribers
        self.asked = 0

    def get_subscription_count(self):
        self.asked += 1
        return self.subscribers


def test_listener_cache_asks_rcl_at_most_once_per_period_and_sees_changes_after_it():
    from dftc_ros.nodes.node_support import ListenerCache

    clock = FakeClock()
    quiet, heard = FakePublisher(0), FakePublisher(2)
    cache = ListenerCache([quiet, heard], period_s=0.05, clock=clock)
    assert cache.wanted() == [False, True] and cache.any
    for _ in range(100):  # many steps within one period: no further question
        assert cache.wanted() == [False, True]
    assert quiet.asked == heard.asked == 1
    quiet.subscribers, heard.subscribers = 1, 0
    clock.now += 0.049
    assert cache.wanted() == [False, True]  # not asked again yet
    clock.now += 0.002
    assert cache.wanted() == [True, False] and cache.any and quiet.asked == 2
    quiet.subscribers = 0
    clock.now += 0.051
    assert cache.wanted() == [False, False] and not cache.any


def test_a_loop_stream_cache_sees_its_first_subscriber_at_once_and_caches_only_presence():
    from dftc_ros.nodes.node_support import ListenerCache

    clock = FakeClock()
    stream = FakePublisher(0)
    cache = ListenerCache([stream], period_s=0.05, clock=clock, ask_while_absent=True)
    assert cache.wanted() == [False] and cache.wanted() == [False] and stream.asked == 2
    stream.subscribers = 1  # the peer matched: its first message goes out, no 50 ms delay
    assert cache.wanted() == [True] and stream.asked == 3
    for _ in range(100):  # while present: asked once per period only
        assert cache.wanted() == [True]
    assert stream.asked == 3
    stream.subscribers = 0
    clock.now += 0.051
    assert cache.wanted() == [False] and stream.asked == 4


class FakeSubscription:
    """Counts how often rcl would be asked for the publishers it hears."""

    def __init__(self, publishers=0):
        self.publishers = publishers
        self.asked = 0

    def get_publisher_count(self):
        self.asked += 1
        return self.publishers


def test_listener_cache_asks_subscriptions_for_their_senders_once_per_period():
    from dftc_ros.nodes.node_support import ListenerCache

    clock = FakeClock()
    commands = FakeSubscription(0)
    cache = ListenerCache([commands], period_s=0.05, clock=clock,
                          count=lambda sub: sub.get_publisher_count())
    assert cache.wanted() == [False] and not cache.any
    commands.publishers = 1  # a driver came: seen one period later, not before
    for _ in range(100):
        assert cache.wanted() == [False]
    assert commands.asked == 1
    clock.now += 0.051
    assert cache.wanted() == [True] and cache.any and commands.asked == 2


class FakeTimer:
    """A timer due in ``due_ns`` (None: canceled)."""

    def __init__(self, due_ns):
        self.due_ns = due_ns

    def time_until_next_call(self):
        return self.due_ns


class FakeNode:
    """A node that owns some timers."""

    def __init__(self, *timers):
        self.timers = list(timers)


def test_seconds_to_next_timer_takes_the_first_running_timer_of_every_node():
    from dftc_ros.nodes.fast_spin import seconds_to_next_timer

    tick = FakeTimer(0)
    physics = FakeNode(tick, FakeTimer(None), FakeTimer(30_000_000))
    collision = FakeNode(FakeTimer(20_000_000), FakeTimer(None))
    assert seconds_to_next_timer([physics, collision], (tick,)) == pytest.approx(0.02)
    assert seconds_to_next_timer([physics, collision]) == 0.0  # the tick is due now
    assert seconds_to_next_timer([physics], (tick,)) == pytest.approx(0.03)
    assert seconds_to_next_timer([FakeNode(FakeTimer(-5_000_000))]) == 0.0  # overdue
    assert seconds_to_next_timer([FakeNode(FakeTimer(None))]) == float('inf')


def test_preparation_notes_are_logged_by_what_the_user_must_know():
    from types import SimpleNamespace

    from dftc_ros.nodes.node_support import log_preparation_notes

    class Levels(FakeLogger):

        def info(self, text):
            self.lines.append(('info', text))

        def debug(self, text):
            self.lines.append(('debug', text))

    hint = 'part.stl: largest extent 60 m, read in metres; ...'
    part = SimpleNamespace(name='part', attention=(hint,),
                           dense=SimpleNamespace(repairs=('merged 3 duplicate vertices',)),
                           coarse=SimpleNamespace(notes=('lattice: 27 cells', hint)))
    logger = Levels()
    log_preparation_notes(logger, [part])
    assert logger.lines == [('warning', f'part: {hint}'),
                            ('info', 'part: mesh repaired: merged 3 duplicate vertices'),
                            ('debug', 'part: lattice: 27 cells')]


def test_an_extra_publisher_warning_names_the_likely_second_source():
    from dftc_ros.nodes.graph_watch import PublisherWatch

    class Graph:

        def __init__(self):
            self.logger = FakeLogger()

        def count_publishers(self, topic):
            return 2

        def get_logger(self):
            return self.logger

    node = Graph()
    watch = PublisherWatch(node, ['/scene_state', 'tool/pose_command'],
                           ['/scene_forces', 'left/wrench'], clock=FakeClock())
    assert set(watch.check()) == {'/scene_state', 'tool/pose_command', '/scene_forces',
                                  'left/wrench'}
    said = {text.split(' ', 1)[0]: text for _, text in node.logger.lines}
    assert 'second physics node' in said['/scene_state']
    assert 'second driver' in said['tool/pose_command']
    assert 'second collision node' in said['/scene_forces']
    assert 'second collision node' in said['left/wrench']


def test_help_and_stray_arguments_are_answered_before_any_start(capsys):
    from dftc_ros.nodes.node_support import command_line_status
    assert command_line_status('physics_node', ['physics_node', '--help']) == 0
    out = capsys.readouterr().out
    assert out.startswith('usage: physics_node') and 'physics_node_params.yaml' in out
    # rcl would take a bare name:=value as an old remap rule and ignore the parameter
    assert command_line_status('collision_node', ['x', 'deadline:=0.002']) == 2
    err = capsys.readouterr().err
    assert 'unexpected argument(s) deadline:=0.002' in err
    assert 'collision_node --ros-args -p deadline:=0.002' in err
    assert command_line_status('simulation', ['x', '--ros-args', '-p', 'scene:=default']) is None
    assert command_line_status('simulation', ['x', '--ros-args', '--', '--help']) is None


def test_an_executable_prints_its_usage_for_help_without_starting():
    import subprocess
    import sys
    done = subprocess.run([sys.executable, '-m', 'dftc_ros.nodes.simulation', '-h'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith('usage: simulation') and 'ready' not in done.stderr
