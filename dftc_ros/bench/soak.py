"""``dftc bench soak``: the shipped scenes run for N minutes with listeners and a pose driver.

Per scene (``--scenes``, default ``tool_press`` and ``default``) a physics node and a collision
node run as two processes in a ROS domain of their own, free-running at real time. This process
listens to every object's streamed outputs -- ``coarse_state``, ``contact_forces``, ``wrench``,
``pose``, ``dense_points``, ``surface_marker`` and ``spheres`` (each is published only while
subscribed, so every publishing path runs, dense steering and the markers included) -- and to
``/diagnostics``, and drives every kinematic object through ``pose_command`` on sim time (a slow
up-and-down press into the scene). The clouds (``coarse_state``, ``contact_forces``,
``dense_points``) are taken serialized and checked by the nodes' own codec (layout, point
count, finite values) and their stamps must not go backwards.

After each minute it writes one row of ``soak.csv``:

* ``minute``: 1, 2, ...
* ``rss_mb``: resident memory of all node processes together, MiB, at the end of the minute;
* ``rtf``: simulated seconds per wall second over the minute (the slowest scene);
* ``deadline_met``: percent of the minute's collision queries that met their deadline
  (all scenes pooled);
* ``dropped``: input messages the nodes dropped during the minute;
* ``internal_errors``: callback failures the nodes logged during the minute.

A node process that ends during the soak stops it within a second: the row of that (partial)
minute is written, the node's last log lines are printed and the command returns 1.

and at the end ``listeners.csv``, one row per listened topic of every scene:

* ``scene``, ``topic`` (e.g. ``block/coarse_state``);
* ``messages``: messages received over the whole run (start-up included);
* ``refused``: messages the listener's check refused (malformed, wrong point count, not finite);
* ``stamps_backwards``: messages stamped before the previous one on that topic.

Targets (issue 11): RSS growth below 5 % after the first minute, internal_errors 0; every
listened topic received, nothing refused, no stamp backwards. The machine's other load is not
controlled: run it on a quiet machine and say if it was not.
"""

import argparse
import csv
import fcntl
import math
from pathlib import Path
import tempfile
import time
from typing import Callable, Dict, List, Optional

from dftc_ros.bench.node_process import NodeProcess
from dftc_ros.core.errors import DftcError
from dftc_ros.core.scene import find_scene, load_scene

DESCRIPTION = ('Soak: shipped scenes for N minutes with listeners and a pose driver; '
               'per-minute RSS, real-time factor, deadlines met, drops, internal errors.')

COLUMNS = ('minute', 'rss_mb', 'rtf', 'deadline_met', 'dropped', 'internal_errors')
LISTENER_COLUMNS = ('scene', 'topic', 'messages', 'refused', 'stamps_backwards')
START_TIMEOUT_S = 1200.0
#: Pose driver: depth (m) and period (s) of the press, commands per simulated second.
PRESS_DEPTH_M = 0.0125
PRESS_PERIOD_S = 4.0
COMMAND_RATE_HZ = 100.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this benchmark's options."""
    parser.add_argument('--minutes', type=float, default=10.0,
                        help='minutes to run after every node is ready (default: 10)')
    parser.add_argument('--out', required=True, help='folder for soak.csv and the node logs')
    parser.add_argument('--scenes', nargs='+', default=['tool_press', 'default'],
                        help='scenes to run side by side (default: tool_press default)')
    parser.add_argument('--cache-dir', default='',
                        help='prepared-object cache (default: $DFTC_CACHE_DIR or ~/.cache)')


def _claim_domains(count: int) -> List[object]:
    """Lock ``count`` ROS domain ids no dftc_ros test session holds (same lock files)."""
    handles = []
    for domain in range(10, 101):
        if len(handles) == count:
            break
        handle = open(Path(tempfile.gettempdir()) / f'dftc_ros_test_domain_{domain}.lock', 'a')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        handles.append((domain, handle))
    if len(handles) < count:
        raise DftcError('bench soak: no free ROS domain id in 10..100')
    return handles


def _node(module: str, parameters: Dict, domain: int, log_path: Path) -> NodeProcess:
    """Start one node executable of one scene, in that scene's domain."""
    return NodeProcess(module, parameters, log_path, {
        'ROS_DOMAIN_ID': str(domain), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'})


class _Listener:
    """Counts one output topic's messages; checks them with ``check`` when it is given.

    check(message) -> stamp in nanoseconds, or raises (the message is counted as refused).
    """

    def __init__(self, check: Optional[Callable[[object], int]] = None):
        self.check = check
        self.messages = 0
        self.refused = 0
        self.stamps_backwards = 0
        self.first_refusal = ''
        self._last_stamp_ns = -1

    def __call__(self, message) -> None:
        self.messages += 1
        if self.check is None:
            return
        try:
            stamp = self.check(message)
        except Exception as error:  # noqa: B902 -- any refusal is what this counts
            self.refused += 1
            if not self.first_refusal:
                self.first_refusal = f'{type(error).__name__}: {error}'
            return
        if stamp < self._last_stamp_ns:
            self.stamps_backwards += 1
        self._last_stamp_ns = stamp


def _cloud_check(layout, topic: str) -> Callable[[bytes], int]:
    """Return a check of serialized clouds in ``layout`` (the nodes' own reader)."""
    from dftc_ros.nodes import codec

    reader = codec.CloudReader(layout, topic=topic)
    return lambda data: reader.parse(data)[0]


def _pose_check(topic: str) -> Callable[[object], int]:
    """Return a check of PoseStamped messages: finite position, unit quaternion."""
    from dftc_ros.nodes import conversions as conv

    def check(message) -> int:
        conv.pose_to_arrays(message, topic)
        return conv.time_to_nanoseconds(message.header.stamp, topic)
    return check


class _SceneRun:
    """The nodes of one scene, and this process's listeners and pose driver in its domain."""

    def __init__(self, scene_name: str, domain: int, out: Path, cache_dir: str):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.scene = load_scene(find_scene(scene_name))
        self.name = self.scene.name
        common = {'scene': str(find_scene(scene_name)), 'cache_dir': cache_dir,
                  'diagnostics_period': 1.0}
        self.nodes = [
            _node('dftc_ros.nodes.collision_node', common, domain,
                  out / f'{self.name}_collision_node.log'),
            _node('dftc_ros.nodes.physics_node', {**common, 'mode': 'free_running',
                                                  'real_time_factor': 1.0},
                  domain, out / f'{self.name}_physics_node.log')]
        self.context = Context()
        rclpy.init(context=self.context, args=[], domain_id=domain)
        self.node = rclpy.create_node(f'soak_{self.name}', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.latest: Dict[str, Dict[str, str]] = {}
        self.listeners: Dict[str, _Listener] = {}
        self.commands_sent = 0
        self.sim_time_ns = 0
        # the press starts once both nodes are ready (a free-running physics node steps on
        # while the collision node still prepares: pressing then drives the tool through
        # the block with no contact to stop it), from its rest pose at that moment
        self.driving = False
        self._drive_start_ns = None
        self._listen()

    @property
    def received(self) -> int:
        """Messages received on every listened output topic."""
        return sum(listener.messages for listener in self.listeners.values())

    def _listen(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from dftc_ros.nodes import codec, qos, topics
        from geometry_msgs.msg import PoseStamped, WrenchStamped
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import PointCloud2
        from visualization_msgs.msg import Marker, MarkerArray

        def keep(message):
            for status in message.status:
                self.latest[status.name] = {pair.key: pair.value for pair in status.values}

        n = self.node
        n.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, keep, qos.diagnostics_qos())
        self.commanders = []
        clouds = ((topics.COARSE_STATE, codec.STATE_LAYOUT, qos.state_qos),
                  (topics.CONTACT_FORCES, codec.FORCE_LAYOUT, qos.state_qos),
                  (topics.DENSE_POINTS, codec.DENSE_LAYOUT, qos.dense_cloud_qos))
        for spec in self.scene.objects:
            name = spec.name
            for leaf, layout, profile in clouds:
                topic = topics.object_topic(name, leaf)
                listener = self.listeners[topic] = _Listener(_cloud_check(layout, topic))
                n.create_subscription(PointCloud2, topic, listener, profile(), raw=True)
            topic = topics.object_topic(name, topics.POSE)
            listener = self.listeners[topic] = _Listener(_pose_check(topic))
            n.create_subscription(PoseStamped, topic, listener, qos.state_qos())
            for message_type, leaf in ((WrenchStamped, topics.WRENCH),
                                       (Marker, topics.SURFACE_MARKER),
                                       (MarkerArray, topics.SPHERES)):
                topic = topics.object_topic(name, leaf)
                profile = qos.state_qos if leaf == topics.WRENCH else qos.markers_qos
                listener = self.listeners[topic] = _Listener()
                n.create_subscription(message_type, topic, listener, profile())
            if spec.kind == 'kinematic':
                self.commanders.append((spec, n.create_publisher(
                    PoseStamped, topics.object_topic(name, topics.POSE_COMMAND),
                    qos.command_qos())))
        self._next_command_ns = 0
        n.create_subscription(Clock, topics.CLOCK, self._on_clock, qos.clock_qos())

    def listener_rows(self) -> List[Dict]:
        """One ``listeners.csv`` row per listened topic."""
        return [{'scene': self.name, 'topic': topic, 'messages': listener.messages,
                 'refused': listener.refused, 'stamps_backwards': listener.stamps_backwards}
                for topic, listener in self.listeners.items()]

    def _on_clock(self, message) -> None:
        from dftc_ros.nodes import conversions as conv

        now = conv.time_to_nanoseconds(message.clock)
        self.sim_time_ns = now
        if not self.driving or now < self._next_command_ns or not self.commanders:
            return
        if self._drive_start_ns is None:
            self._drive_start_ns = now
        self._next_command_ns = now + int(1e9 / COMMAND_RATE_HZ)
        t = (now - self._drive_start_ns) * 1e-9
        depth = PRESS_DEPTH_M * (1.0 - math.cos(2.0 * math.pi * t / PRESS_PERIOD_S))
        for spec, publisher in self.commanders:
            x, y, z = spec.pose.position
            pose = conv.arrays_to_pose((x, y, z - depth), spec.pose.orientation,
                                       conv.make_header('world', now))
            publisher.publish(pose)
            self.commands_sent += 1

    def ready(self) -> bool:
        for node in self.nodes:
            if node.process.poll() is not None:
                raise DftcError(f'bench soak: {node.log_path.name} ended early:\n{node.log()}')
        return all('ready:' in node.log() for node in self.nodes)

    def ended(self) -> List[str]:
        """Describe each node process of this scene that no longer runs (none: all run)."""
        return [f'{node.log_path.stem} ended with status {node.process.poll()}; its last '
                'lines:\n' + '\n'.join(node.log().splitlines()[-5:])
                for node in self.nodes if node.process.poll() is not None]

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=seconds)

    def sample(self) -> Dict[str, float]:
        """Return the cumulative counters read from the newest diagnostics."""
        physics = self.latest.get('dftc physics', {})
        collision = self.latest.get('dftc collision', {})

        def number(values, key):
            try:
                return float(values.get(key, 0.0))
            except ValueError:
                return 0.0

        queries = number(collision, 'queries')
        return {
            'sim_time_s': number(physics, 'sim_time_s'),
            'queries': queries,
            'met': queries * number(collision, 'deadline_met_percent') / 100.0,
            'dropped': number(physics, 'dropped_messages') + number(collision,
                                                                    'dropped_messages'),
            'internal_errors': number(physics, 'internal_errors') + number(
                collision, 'internal_errors'),
            'rss_mb': sum(node.rss_mb() for node in self.nodes)}

    def close(self) -> List[Optional[int]]:
        codes = [node.stop() for node in reversed(self.nodes)]
        self.node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)
        self.context.try_shutdown()
        return codes


def _rows(before: Dict[str, Dict], after: Dict[str, Dict], wall_s: float, minute: int):
    queries = sum(after[s]['queries'] - before[s]['queries'] for s in after)
    met = sum(after[s]['met'] - before[s]['met'] for s in after)
    rtf = min((after[s]['sim_time_s'] - before[s]['sim_time_s']) / wall_s for s in after)
    return {'minute': minute, 'rss_mb': round(sum(a['rss_mb'] for a in after.values()), 1),
            'rtf': round(rtf, 3),
            'deadline_met': round(100.0 * met / queries, 2) if queries else 0.0,
            'dropped': int(round(sum(after[s]['dropped'] - before[s]['dropped'] for s in after))),
            'internal_errors': int(round(sum(after[s]['internal_errors']
                                             - before[s]['internal_errors'] for s in after)))}


def run(args) -> int:
    """Run the soak and write ``soak.csv``; print each minute and the targets."""
    if not 0.0 < args.minutes <= 24 * 60:
        raise DftcError(f'bench soak: --minutes {args.minutes} outside (0, 1440]')
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    domains = _claim_domains(len(args.scenes))
    runs: List[_SceneRun] = []
    rows = []
    ended: List[str] = []
    try:
        for scene, (domain, _) in zip(args.scenes, domains):
            runs.append(_SceneRun(scene, domain, out, args.cache_dir))
        started = time.monotonic()
        while not all(r.ready() for r in runs):
            if time.monotonic() - started > START_TIMEOUT_S:
                raise DftcError('bench soak: the nodes did not become ready in time')
            for r in runs:
                r.spin(0.05)
        print(f'soak: {", ".join(r.name for r in runs)} ready after '
              f'{time.monotonic() - started:.0f} s; running {args.minutes:g} min', flush=True)
        minutes = max(1, int(math.ceil(args.minutes)))
        minute_s = 60.0 * args.minutes / minutes
        for r in runs:  # first diagnostics before the first minute starts
            deadline = time.monotonic() + 10.0
            while 'dftc physics' not in r.latest and time.monotonic() < deadline:
                r.spin(0.05)
        before = {r.name: r.sample() for r in runs}
        for r in runs:
            r.driving = True
        mark = time.monotonic()
        for minute in range(1, minutes + 1):
            end = mark + minute_s
            check = mark + 1.0
            while time.monotonic() < end and not ended:
                for r in runs:
                    r.spin(0.002)
                if time.monotonic() > check:  # a node that died ends the soak at once
                    ended = [line for r in runs for line in r.ended()]
                    check += 1.0
            after = {r.name: r.sample() for r in runs}
            now = time.monotonic()
            row = _rows(before, after, now - mark, minute)
            rows.append(row)
            print('soak: ' + ', '.join(f'{k} {row[k]}' for k in COLUMNS), flush=True)
            before, mark = after, now
            if ended:
                for line in ended:
                    print(f'soak: stopped in minute {minute}: {line}', flush=True)
                break
    finally:
        codes = [code for r in runs for code in r.close()]
        for _, handle in domains:
            handle.close()
    with open(out / 'soak.csv', 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    listened = [row for r in runs for row in r.listener_rows()]
    with open(out / 'listeners.csv', 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=LISTENER_COLUMNS)
        writer.writeheader()
        writer.writerows(listened)
    silent = [f'{row["scene"]}:{row["topic"]}' for row in listened if not row['messages']]
    refusals = [f'{r.name}:{topic}: {listener.first_refusal}' for r in runs
                for topic, listener in r.listeners.items() if listener.refused]
    backwards = sum(row['stamps_backwards'] for row in listened)
    first = rows[0]['rss_mb']
    growth = 100.0 * (max(r['rss_mb'] for r in rows[1:]) - first) / first \
        if len(rows) > 1 and first else 0.0
    errors = sum(r['internal_errors'] for r in rows)
    print(f'soak: wrote {out / "soak.csv"}; RSS growth after minute 1: {growth:+.1f} % '
          f'(target < 5 %), internal errors {errors} (target 0), listener messages '
          f'{sum(r.received for r in runs)} on {len(listened)} topics (silent: '
          f'{", ".join(silent) or "none"}; refused: {sum(row["refused"] for row in listened)}; '
          f'stamps backwards: {backwards}), pose commands sent '
          f'{sum(r.commands_sent for r in runs)}, node exit codes {codes} (130 = Ctrl-C)')
    for line in refusals:
        print(f'soak: refused on {line}')
    return 1 if ended else 0
