"""Small helpers shared by the physics and collision nodes (they take a node, never subclass).

* :class:`InputGuard` drops a bad incoming message: counts it per topic, keeps the last reason
  and logs it (at most once per ``throttle_s`` per topic, so a flood of bad messages cannot
  flood the log).
* :func:`load_node_scene` and :func:`make_cache` turn the ``scene`` and ``cache_dir``
  parameters into a validated scene and a prepared-object cache.
* :class:`ListenerCache` says which publishers have subscribers, asking rcl at most every
  :data:`LISTENER_REFRESH_S`.
* :class:`Timings` keeps a bounded window of durations and reports percentiles.
* :func:`finite_statistics` drops what a diagnostic value cannot hold (None, NaN, inf).
* :func:`check_frame_id` is the ``frame_id`` validator of both nodes' parameter tables.
* :func:`take_pending` takes a message that already arrived without a trip through the
  executor.
* :func:`seconds_to_nanoseconds` rounds a duration to integer nanoseconds (stamps are ints).
* :func:`run_executable` is the ``main`` of every executable: init, spin, clean shutdown.
* :func:`start_or_destroy` and :func:`call_guarded`: a node that fails to start leaves the
  graph; a callback's unexpected error is logged and counted, never fatal.
"""

from collections import deque
import math
from pathlib import Path
import re
import sys
import tempfile
import time
import traceback
from typing import Callable, Dict, List, Optional, TypeVar

from dftc_ros.core.errors import DftcError
from dftc_ros.core.prepare import PreparedCache
from dftc_ros.core.scene import find_scene, load_scene, Scene
from dftc_ros.interrupts import Interrupts
import numpy as np
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException


_FRAME_ID = re.compile(r'^[A-Za-z0-9_][A-Za-z0-9_./-]*$')


def check_frame_id(values) -> Optional[str]:
    """Cross-field validator of a parameter table: refuse a malformed ``frame_id``."""
    frame = values.get('frame_id')
    if frame is not None and not _FRAME_ID.match(frame):
        return (f"parameter 'frame_id': {frame!r} is not a valid frame id (letters, digits, "
                '_ . / -; not empty; not starting with / . or -)')
    return None


def finite_statistics(values: Dict[str, object]) -> Dict[str, object]:
    """Return ``values`` without None and non-finite floats (diagnostics carry finite numbers)."""
    kept = {}
    for key, value in values.items():
        if value is None:
            continue
        if isinstance(value, float) and not math.isfinite(value):
            continue
        kept[key] = value
    return kept


def take_pending(subscription):
    """Take one message already waiting in ``subscription``, outside the executor (or None).

    A callback that needs a set of messages sent together (the states of every object, the
    answers for every object) gathers the rest at once instead of waiting for the executor's
    next round (a wait-set rebuild, ~0.1-0.2 ms each in rclpy). The executor copes: a
    subscription it saw ready but found empty is skipped.
    """
    with subscription.handle:
        taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
    return None if taken is None else taken[0]


def seconds_to_nanoseconds(seconds: float) -> int:
    """Return ``seconds`` (float, s) as the nearest integer number of nanoseconds."""
    return int(round(float(seconds) * 1e9))


def load_node_scene(name_or_path: str) -> Scene:
    """Find (path or shipped name) and validate the scene of a ``scene`` parameter."""
    return load_scene(find_scene(name_or_path))


class CacheDirError(DftcError):
    """The ``cache_dir`` parameter names a place that cannot hold the prepared-object cache."""


def make_cache(cache_dir: str) -> PreparedCache:
    """Return the prepared-object cache for a ``cache_dir`` parameter ('' = the default).

    Raises:
        CacheDirError: naming the parameter and the path, when the cache folder cannot be
            created or written (a file, /proc, no permission).

    """
    cache = PreparedCache() if not cache_dir else PreparedCache(
        Path(cache_dir).expanduser() / 'prepared')
    if getattr(cache, 'enabled', True):
        try:
            cache.root.mkdir(parents=True, exist_ok=True)
            tempfile.TemporaryFile(dir=cache.root).close()
        except OSError as error:
            given = repr(cache_dir) if cache_dir else "'' ($DFTC_CACHE_DIR or ~/.cache/dftc_ros)"
            raise CacheDirError(
                f"parameter 'cache_dir': {given} cannot hold the prepared-object cache: "
                f'{cache.root} is not a writable folder ({error.strerror or error}); '
                'expected a folder this process may create and write') from None
    return cache


def reason_kind(reason: str, length: int = 160) -> str:
    """Return ``reason`` with its numbers replaced by '#' (what kind of defect), shortened."""
    kind = _NUMBER.sub('#', reason)
    return kind if len(kind) <= length else kind[:length] + '...'


def _kind_text(kind: str, count: int, example: str) -> str:
    """Return one kind of drop reason for a report: the reason itself if it came once."""
    if count == 1:
        return example
    return f'{count} x {kind} (the last: {example})'


_NUMBER = re.compile(r'[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|\b(?:nan|inf)\b')


class InputGuard:
    """Counts and logs the messages a node drops, per input topic.

    logger: an rclpy logger. clock: wall seconds (monotonic), for the log throttle.
    """

    #: Longest reason kept and logged per dropped message.
    MAX_REASON_CHARACTERS = 400

    def __init__(self, logger, throttle_s: float = 2.0,
                 clock: Callable[[], float] = time.monotonic):
        self._logger = logger
        self._throttle_s = float(throttle_s)
        self._clock = clock
        self.dropped: Dict[str, int] = {}
        self.last_reason: Dict[str, str] = {}
        self.internal_errors = 0
        self._last_log: Dict[str, float] = {}
        self._suppressed: Dict[str, int] = {}
        # per topic: reason kind (numbers replaced by '#') -> [drops not logged yet, the
        # latest full reason of that kind (its values)]
        self._suppressed_kinds: Dict[str, Dict[str, list]] = {}

    #: Distinct reasons kept per topic between two reports (the rest are counted as other).
    MAX_REASON_KINDS = 4

    @property
    def total(self) -> int:
        """Return the number of messages dropped on every topic together."""
        return sum(self.dropped.values())

    def drop(self, topic: str, reason: str) -> None:
        """Count a dropped message on ``topic`` and log ``reason`` (throttled per topic).

        Within ``throttle_s`` of a report a drop is only counted, with its kind of reason
        (numbers left out); the next report, or :meth:`flush` once the period is over, logs
        how many were dropped for which reasons.
        """
        self.dropped[topic] = self.dropped.get(topic, 0) + 1
        if len(reason) > self.MAX_REASON_CHARACTERS:  # a flood of huge values: short logs
            reason = reason[:self.MAX_REASON_CHARACTERS] + f'... ({len(reason)} characters)'
        self.last_reason[topic] = reason
        now = self._clock()
        last = self._last_log.get(topic)
        if last is not None and now - last < self._throttle_s:
            self._suppressed[topic] = self._suppressed.get(topic, 0) + 1
            kinds = self._suppressed_kinds.setdefault(topic, {})
            kind = reason_kind(reason)
            if kind not in kinds and len(kinds) >= self.MAX_REASON_KINDS:
                kind = 'other reasons'
            seen = kinds.setdefault(kind, [0, reason])
            seen[0] += 1
            seen[1] = reason
            return
        more = self._take_suppressed(topic)
        more = f' ({more})' if more else ''
        self._logger.warning(f'dropped a message on {topic}: {reason}{more}')
        self._last_log[topic] = now

    def flush(self) -> None:
        """Log the drops counted but not reported yet on topics whose period is over.

        Call it periodically (the diagnostics timer): a burst of bad messages that ends
        inside a throttle period is reported then, not only with the next bad message.
        """
        now = self._clock()
        for topic in [t for t in self._suppressed if not t.startswith('internal:')]:
            if now - self._last_log.get(topic, -math.inf) >= self._throttle_s:
                text = self._take_suppressed(topic)
                self._logger.warning(f'dropped messages on {topic}: {text}')
                self._last_log[topic] = now

    def _take_suppressed(self, topic: str) -> str:
        """Return and forget the count and reasons of ``topic``'s unreported drops ('': none)."""
        skipped = self._suppressed.pop(topic, 0)
        kinds = self._suppressed_kinds.pop(topic, {})
        if not skipped:
            return ''
        listing = '; '.join(_kind_text(kind, count, example) for kind, (count, example)
                            in sorted(kinds.items(), key=lambda item: -item[1][0]))
        return f'{skipped} more dropped since the last report: {listing}'

    def internal_error(self, where: str, error: BaseException) -> None:
        """Log an unexpected exception of a callback; the node goes on.

        The first failure of each ``where`` is logged with its traceback, later ones at most
        once per ``throttle_s`` with the count since the last report.
        """
        self.internal_errors += 1
        key = f'internal:{where}'
        now = self._clock()
        last = self._last_log.get(key)
        if last is not None and now - last < self._throttle_s:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        skipped = self._suppressed.pop(key, 0)
        more = f' ({skipped} more since the last report)' if skipped else ''
        details = '' if last is not None else '\n' + ''.join(
            traceback.format_exception(type(error), error, error.__traceback__))
        self._logger.error(f'{where} failed ({type(error).__name__}: {error}){more}; the node '
                           f'keeps running{details}')
        self._last_log[key] = now


#: Wall seconds between two questions to rcl whether a publisher has subscribers (per-step
#: topics published only while someone listens; a new subscriber waits at most this long).
LISTENER_REFRESH_S = 0.05


class ListenerCache:
    """Which of ``publishers`` have subscribers, asked of rcl at most every ``period_s``.

    A per-step publication that goes out only while someone listens would otherwise ask rcl
    once per publisher and step (a few microseconds each, for topics nobody reads).
    ask_while_absent: ask rcl at every call while some publisher had no subscriber, so a
    subscriber is served from its first message on (the loop's own streams: a lockstep
    answer must not be left out because a cached answer predates its subscriber); only the
    presence is cached then (a publication to a subscriber that just left is harmless).
    count: how to ask one endpoint (default: its subscription count; for subscriptions,
    ``lambda s: s.get_publisher_count()`` tells which have a sender).
    """

    def __init__(self, publishers, period_s: float = LISTENER_REFRESH_S,
                 clock: Callable[[], float] = time.monotonic, ask_while_absent: bool = False,
                 count: Callable[[object], int] = lambda p: p.get_subscription_count()):
        self._publishers = list(publishers)
        self._count = count
        self._period_s = float(period_s)
        self._clock = clock
        self._ask_while_absent = bool(ask_while_absent)
        self._checked = -math.inf
        self._wanted = [False] * len(self._publishers)
        self.any = False
        self._all = False

    def wanted(self) -> List[bool]:
        """Return one bool per publisher: it had a subscriber when last asked."""
        now = self._clock()
        if now - self._checked >= self._period_s or (self._ask_while_absent
                                                     and not self._all):
            self._wanted = [self._count(p) > 0 for p in self._publishers]
            self.any = any(self._wanted)
            self._all = all(self._wanted)
            self._checked = now
        return self._wanted


class PeriodChanges:
    """How much each counter grew since the last diagnostics report (the status judges those).

    A status that looked at the totals would stay WARN for the rest of the run after one late
    query or one dropped message; judged per report period it says what is wrong now.
    """

    def __init__(self):
        self._seen: Dict[str, float] = {}

    def since_last(self, totals: Dict[str, float]) -> Dict[str, float]:
        """Return each counter's growth since the previous call (all of it the first time)."""
        grown = {name: value - self._seen.get(name, 0) for name, value in totals.items()}
        self._seen = dict(totals)
        return grown


def status_reasons(grown: Dict[str, float], wording: Dict[str, str]) -> List[str]:
    """Return ``wording[name] % count`` for every counter in ``wording`` that grew."""
    return [wording[name] % grown[name] for name in wording if grown.get(name, 0) > 0]


class Timings:
    """A bounded window of durations (seconds) with percentiles for diagnostics."""

    def __init__(self, size: int = 2000):
        self._values = deque(maxlen=int(size))
        self.count = 0

    def add(self, seconds: float) -> None:
        """Record one duration in seconds."""
        self._values.append(float(seconds))
        self.count += 1

    def clear(self) -> None:
        """Forget every recorded duration."""
        self._values.clear()
        self.count = 0

    def __len__(self) -> int:
        """Return how many durations the window holds."""
        return len(self._values)

    def percentile(self, q: float) -> Optional[float]:
        """Return the q-th percentile, q in 0..100, of the window (None when empty)."""
        if not self._values:
            return None
        return float(np.percentile(np.fromiter(self._values, dtype=np.float64), q))

    def summary(self, prefix: str) -> Dict[str, float]:
        """Return ``{prefix_p50_s, prefix_p99_s, prefix_max_s}`` (empty when no sample)."""
        if not self._values:
            return {}
        values = np.fromiter(self._values, dtype=np.float64)
        p50, p99 = np.percentile(values, [50.0, 99.0])
        return {f'{prefix}_p50_s': float(p50), f'{prefix}_p99_s': float(p99),
                f'{prefix}_max_s': float(values.max())}


Runnable = TypeVar('Runnable')


#: What each executable is, for its ``--help``.
EXECUTABLES = {
    'physics_node': ('steps the coarse FEM of a scene and publishes its states, dense '
                     'meshes and poses', 'physics_node_params.yaml'),
    'collision_node': ('answers each scene state with contact forces within the deadline',
                       'collision_node_params.yaml'),
    'simulation': ('both nodes in one process, the loop closed by direct calls',
                   'physics_node_params.yaml and collision_node_params.yaml'),
}


def command_line_status(program: str, argv: List[str]) -> Optional[int]:
    """Handle what is not a ROS argument: usage for -h / --help (0), a refusal (2), else None.

    argv: the whole command line (``sys.argv``). Parameters go after ``--ros-args``; a bare
    ``name:=value`` is what rcl would take as an old-style remap rule (the parameter would be
    silently ignored), so it is refused with the right spelling.
    """
    words = argv[1:]
    plain = words[:words.index('--ros-args')] if '--ros-args' in words else words
    what, params_file = EXECUTABLES.get(program, ('a dftc_ros executable', 'the config folder'))
    usage = (f'usage: {program} [--ros-args -p NAME:=VALUE ... --params-file FILE.yaml]\n'
             f'{program}: {what}.\nIts parameters, ranges and defaults: config/{params_file} '
             'of the package (e.g. -p scene:=tool_press -p deadline:=0.0005); its topics: '
             'doc/topics.md.')
    if '-h' in plain or '--help' in plain:
        print(usage)
        return 0
    if plain:
        hint = (f' (a parameter goes after --ros-args: {program} --ros-args -p {plain[0]})'
                if ':=' in plain[0] else '')
        print(f'{program}: error: unexpected argument(s) {" ".join(plain)}{hint}\n{usage}',
              file=sys.stderr)
        return 2
    return None


def run_executable(program: str, make: Callable[[], Runnable],
                   spin: Callable[[Runnable], None], close: Callable[[Runnable], None],
                   args=None) -> int:
    """Init rclpy, build with ``make()``, spin until Ctrl-C or shutdown, clean up.

    Returns the exit status: 0 after a shutdown from inside, 130 after Ctrl-C (SIGINT) and
    143 after SIGTERM (quietly, no traceback, whenever it comes: start-up included), or 2 when
    the start-up was refused (a bad scene, parameter or model, an unusable ``cache_dir``, a
    ROS parameter of the wrong type such as ``use_sim_time:=yes``: the reason is printed on
    stderr, prefixed with ``program``); ``-h`` / ``--help`` prints its usage (0), and any
    other argument before ``--ros-args`` is refused (2, :func:`command_line_status`).
    """
    status = command_line_status(program, list(sys.argv if args is None else args))
    if status is not None:
        return status
    with Interrupts() as interrupts:
        rclpy.init(args=args)
        made = None
        try:
            made = make()
            spin(made)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except (DftcError, ParameterException) as error:
            if interrupts.status is None:
                print(f'{program}: error: {error}', file=sys.stderr)
                return 2
        except Exception:
            if rclpy.ok() and interrupts.status is None:
                raise
            # Ctrl-C while starting up: the context was shut down under the constructor
        finally:
            try:
                if made is not None:
                    close(made)
                rclpy.try_shutdown()
            except KeyboardInterrupt:
                pass
    return interrupts.status or 0


def log_preparation_notes(log, prepared) -> None:
    """Log what preparation changed or chose for each object (``dftc prepare`` prints it too).

    What the user should know (``PreparedObject.attention``: a sphere-tree fallback, a unit
    hint) as warnings, the safe repairs of its mesh file at info, the coarse builder's
    routine notes (lattice size, volume, corner cuts) at debug.
    """
    for p in prepared:
        for note in p.attention:
            log.warning(f'{p.name}: {note}')
        for repair in p.dense.repairs:
            log.info(f'{p.name}: mesh repaired: {repair}')
        for note in p.coarse.notes:
            if note not in p.attention:
                log.debug(f'{p.name}: {note}')


def start_or_destroy(node, start: Callable[[], None]) -> None:
    """Run a node's start-up; on any failure destroy the node (no half-made node in the graph)."""
    try:
        start()
    except BaseException:
        node.destroy_node()
        raise


def call_guarded(node, guard: InputGuard, callback, *args):
    """Run a callback of ``node``, return its result; an error is logged, counted, not fatal.

    After an unexpected error the result is None.
    """
    try:
        return callback(*args)
    except Exception as error:  # noqa: B902 -- a node must survive its own bugs too
        if not node.context.ok():
            return  # shutting down (Ctrl-C) in the middle of a callback: nothing to report
        guard.internal_error(getattr(callback, '__name__', 'callback'), error)
