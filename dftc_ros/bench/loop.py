"""``dftc bench loop``: what the closed loop costs, end to end, through the ROS nodes.

Cycle times are wall time over the timed cycles divided by their number (through ROS every
executor round, timer and publication included), the core's measured the same way.

Sections (``--sections``, all by default), each measured side by side in one run:

* ``cycle``: per scene (every shipped scene whose meshes are found, or ``--scenes``), the
  lockstep cycle (physics step -> state published -> collision answer -> forces applied) three
  ways: the ROS-free :class:`dftc_ros.core.world.Simulation` (the floor), both nodes in one
  process (``simulation``: direct calls) and the nodes as two processes over DDS. For two
  processes it also reports the latency from state publication to force reception as the
  physics node measures it (p50 / p99 over the timed cycles) against the target (deadline +
  0.5 ms at p99), the share of free-running steps (``real_time_factor`` 1) that applied fresh
  forces (``fresh_force_fraction``, counted by the physics node) and the lockstep cycle
  *loaded* by three dense_points subscribers in this process and 1 kHz pose commands (to the
  scene's first kinematic object, holding it at its start pose; scenes without one get the
  commands on a topic nobody reads, which loads only this process). All of these are
  ``lockstep_lag`` 0, the loop the core runs; last, the same two processes *pipelined*
  (``lockstep_lag`` 1: each step applies the answer to the state one step before, so the
  collision node answers while the physics steps), a different loop, reported in its own
  columns. With ``--out DIR`` the section writes ``DIR/loop.csv`` (columns
  :data:`CSV_COLUMNS`, the issue's) and ``DIR/pipelined.csv`` (:data:`PIPELINED_COLUMNS`).
* ``dense``: the dense-mesh publication rate of a physics node process (free-running, as fast
  as it can) for meshes of 5k / 50k / 100k / 500k vertices, with a subscriber in this process
  (taking the serialized bytes, so its own deserialization does not compete for the CPU),
  next to its step rate without any subscriber (no steering, no publication), both on the
  node's own clock (:mod:`dftc_ros.bench.loop_dense`). Target: 100k vertices at >= 100 Hz.
  The physics step itself (a small FEM) is part of each cycle.
* ``leave-out``: the one-process cycle of a base scene (``--base-scene``) and of variants
  where a leave-out rule applies or stops applying: dense subscribers on every object,
  marker subscribers, the second object static (no FEM), the objects far apart (the broad
  phase rules the pair out), no collision pair (no trees at all). ``--repeats`` interleaved
  rounds (every variant once per round, the order rotated), medians and the spread; each
  row says what leaving out should save there and whether the medians show it.

Medians are over ``--steps`` cycles after ``--warmup`` cycles. The machine's other load is not
controlled here: run it on a quiet machine and say if it was not.
"""

import argparse
import csv
import math
import os
from pathlib import Path
import tempfile
import time
from typing import Dict, List, Optional

from dftc_ros.bench.loop_dense import dense_section
from dftc_ros.bench.loop_support import diagnostics_listener, median_ms, node_process, Rclpy
from dftc_ros.bench.loop_support import ros_parameters, START_TIMEOUT_S
from dftc_ros.core.errors import DftcError
from dftc_ros.core.scene import find_scene, load_scene

DESCRIPTION = ('Closed-loop cycle per scene (core / one process / two processes), '
               'state->force latency, dense publication rate, leave-out effects.')

SECTIONS = ('cycle', 'dense', 'leave-out')
CSV_COLUMNS = ('scene', 'core_ms', 'one_process_ms', 'two_process_ms', 'latency_p50_ms',
               'latency_p99_ms', 'fresh_force_fraction', 'loaded_two_process_ms')
PIPELINED_COLUMNS = ('scene', 'core_ms', 'pipelined_two_process_ms', 'fresh_force_fraction',
                     'unanswered_states')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this benchmark's options."""
    parser.add_argument('--sections', nargs='+', choices=SECTIONS, default=list(SECTIONS),
                        help='what to measure (default: all)')
    parser.add_argument('--scenes', nargs='+', default=None,
                        help='scenes of the cycle section (default: default, tool_press, and '
                             'bunny_dragon when its meshes are found)')
    parser.add_argument('--base-scene', default='default',
                        help='scene whose variants the leave-out section runs (default: '
                             'default)')
    parser.add_argument('--steps', type=int, default=300,
                        help='timed cycles per measurement (default: 300)')
    parser.add_argument('--warmup', type=int, default=30,
                        help='cycles run before timing starts (default: 30)')
    parser.add_argument('--dense-sizes', type=int, nargs='+',
                        default=[5_000, 50_000, 100_000, 500_000],
                        help='dense vertex counts of the dense section (default: 5000 50000 '
                             '100000 500000)')
    parser.add_argument('--dense-seconds', type=float, default=3.0,
                        help='wall seconds each dense rate is measured (default: 3)')
    parser.add_argument('--out', default=None,
                        help='folder for loop.csv (the cycle section; created if needed)')
    parser.add_argument('--repeats', type=int, default=5,
                        help='interleaved rounds of the leave-out section (default: 5)')
    parser.add_argument('--free-seconds', type=float, default=3.0,
                        help='wall seconds of the free-running freshness run (default: 3)')
    parser.add_argument('--cache-dir', default='',
                        help='prepared-object cache root (default: $DFTC_CACHE_DIR or '
                             '~/.cache/dftc_ros)')


# ------------------------------------------------------------------- one-process measures

def core_cycle_ms(scene_path: Path, steps: int, warmup: int, cache_dir: str) -> Dict:
    """Median ROS-free closed-loop cycle (core Simulation) of a scene, ms."""
    from dftc_ros.nodes.node_support import make_cache
    from dftc_ros.core.world import Simulation

    scene = load_scene(scene_path)
    simulation = Simulation(scene, cache=make_cache(cache_dir))
    simulation.warm_up()
    for _ in range(warmup):
        simulation.cycle()
    start = time.perf_counter()
    times = [simulation.cycle().wall_s for _ in range(steps)]
    # the same measure as through ROS (wall time / cycles); the median for reference
    return {'cycle_ms': 1e3 * (time.perf_counter() - start) / steps,
            'median_ms': median_ms(times)}


def one_process_cycle(ros: Rclpy, scene_path: Path, steps: int, warmup: int, cache_dir: str,
                      subscribe=(), physics: Optional[Dict] = None) -> Dict:
    """Median lockstep cycle with both nodes in this process (the ``simulation`` way), ms.

    subscribe: (message type, topic, QoS profile) triples to subscribe to while timing.
    """
    from dftc_ros.nodes.simulation import Simulation

    common = {'scene': str(scene_path), 'cache_dir': cache_dir, 'diagnostics_period': 60.0,
              'statistics_window': max(10, steps)}
    simulation = Simulation(ros.context, ros_parameters({
        **common, 'mode': 'lockstep', 'real_time_factor': 0.0, **(physics or {})}),
        ros_parameters(common))
    listener = None
    try:
        if subscribe:
            listener = ros.rclpy.create_node('bench_listener', context=ros.context)
            for message_type, topic, profile in subscribe:
                listener.create_subscription(message_type, topic, lambda message: None,
                                             profile)
            simulation.executor.add_node(listener)
        world = simulation.physics.world
        marks = []
        for target in (warmup, warmup + steps):
            if not simulation.run_until(target, START_TIMEOUT_S):
                raise DftcError(f'{scene_path}: the one-process loop stalled at step '
                                f'{world.step_index}')
            marks.append((world.step_index, time.perf_counter()))
        (first_step, first_time), (last_step, last_time) = marks
        physics_step = simulation.physics.step_wall.percentile(50.0)
        world_step = simulation.physics.world_step_wall.percentile(50.0)
        query = simulation.collision.query_time.percentile(50.0)
        counters = simulation.collision.world.counters
        prepared = simulation.collision.prepared
        return {'cycle_ms': 1e3 * (last_time - first_time) / max(1, last_step - first_step),
                'traversed_share': counters.pairs_traversed / counters.pairs_considered
                if counters.pairs_considered else 0.0,
                'query_floor_ms': 1e3 * simulation.collision.world.query_floor_s,
                'fem_tets': [int(prepared[p.index].coarse.tets.shape[0])
                             if p.dynamics == 'fem' else 0
                             for p in simulation.physics.plan.objects],
                'physics_step_ms': math.nan if physics_step is None else 1e3 * physics_step,
                'world_step_ms': math.nan if world_step is None else 1e3 * world_step,
                'query_ms': math.nan if query is None else 1e3 * query,
                'deadline_s': simulation.collision.params['deadline'],
                'budget_mode': simulation.collision.params['budget_mode']}
    finally:
        if listener is not None:
            listener.destroy_node()
        simulation.close()


# --------------------------------------------------------------------- two-process measures

class _Load:
    """Three dense_points subscribers and 1 kHz pose commands, run by this process."""

    def __init__(self, ros: Rclpy, scene_path: Path):
        from dftc_ros.nodes import conversions as conv
        from dftc_ros.nodes import qos
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import PointCloud2

        scene = load_scene(scene_path)
        self.node = ros.rclpy.create_node('bench_load', context=ros.context)
        self.received = 0
        names = [spec.name for spec in scene.objects]
        for k in range(3):
            self.node.create_subscription(
                PointCloud2, f'{names[k % len(names)]}/dense_points', self._count,
                qos.dense_cloud_qos(), raw=True)
        kinematic = [spec for spec in scene.objects if spec.kind == 'kinematic']
        target = kinematic[0].name if kinematic else 'bench_no_kinematic_object'
        self.command = PoseStamped(header=conv.make_header('world', 0))
        if kinematic:
            position, orientation = kinematic[0].pose.position, kinematic[0].pose.orientation
            p = self.command.pose.position
            p.x, p.y, p.z = (float(v) for v in position)
            o = self.command.pose.orientation
            o.x, o.y, o.z, o.w = (float(v) for v in orientation)
        else:
            self.command.pose.orientation.w = 1.0
        self.publisher = self.node.create_publisher(PoseStamped, f'{target}/pose_command',
                                                    qos.command_qos())
        self.sent = 0
        self.node.create_timer(0.001, self._send)

    def _count(self, data) -> None:
        self.received += 1

    def _send(self) -> None:
        self.publisher.publish(self.command)
        self.sent += 1

    def close(self) -> None:
        self.node.destroy_node()


def seconds_per_step(first: Dict[str, str], last: Dict[str, str], min_steps: int) -> float:
    """Wall seconds per physics step between two ``dftc physics`` diagnostics samples.

    Both ends are the physics node's own readings (``step`` and ``wall_s``, taken together),
    never the time this process received them: a reader starved by the machine's load takes
    queued samples (depth 10) microseconds apart, which once gave 0.006 ms per cycle.

    Raises:
        DftcError: when a sample lacks ``step`` or ``wall_s``, the window holds fewer than
            ``min_steps`` steps, or its wall time is not positive.

    """
    try:
        first_step, last_step = int(first['step']), int(last['step'])
        first_wall, last_wall = float(first['wall_s']), float(last['wall_s'])
    except (KeyError, ValueError) as error:
        raise DftcError(f'physics diagnostics sample without a usable step / wall_s: '
                        f'{error!r}') from None
    steps = last_step - first_step
    if steps < min_steps:
        raise DftcError(f'measurement window holds {steps} physics steps '
                        f'({first_step} -> {last_step}), expected at least {min_steps}')
    if not last_wall > first_wall:
        raise DftcError(f'measurement window of {steps} steps has wall time '
                        f'{last_wall - first_wall:g} s, expected > 0')
    return (last_wall - first_wall) / steps


def two_process_cycle(ros: Rclpy, scene_path: Path, steps: int, warmup: int,
                      cache_dir: str, log_dir: Path, loaded: bool = False,
                      lockstep_lag: int = 0) -> Dict:
    """Lockstep with physics_node and collision_node as two processes over DDS.

    loaded: run :class:`_Load` (three dense subscribers, 1 kHz pose commands) meanwhile.
    lockstep_lag: the physics node's (1: pipelined; the collision node answers every state).
    """
    common = {'scene': str(scene_path), 'cache_dir': cache_dir, 'diagnostics_period': 0.2,
              'statistics_window': max(10, steps)}
    node, executor, latest, _ = diagnostics_listener(ros, 'bench_two_process')
    load = _Load(ros, scene_path) if loaded else None
    if load is not None:
        executor.add_node(load.node)  # one executor: it sleeps until a timer or a message
    collision = node_process('dftc_ros.nodes.collision_node', {
        **common, 'answer_every_state': lockstep_lag > 0}, log_dir)
    physics = None
    try:
        collision.wait_ready(START_TIMEOUT_S)
        physics = node_process('dftc_ros.nodes.physics_node', {
            **common, 'mode': 'lockstep', 'real_time_factor': 0.0,
            'lockstep_lag': lockstep_lag}, log_dir)
        physics.wait_ready(START_TIMEOUT_S)

        def step_now() -> int:
            return int(latest.get('dftc physics', {}).get('step', -1))

        marks: List[Dict[str, str]] = []
        for _ in range(2):
            # the window starts at the first sample after the warm-up and holds >= steps
            target = warmup if not marks else int(marks[0]['step']) + steps
            deadline = time.monotonic() + START_TIMEOUT_S
            # the second mark must come from a later diagnostics message than the first
            # (a short run can pass both targets within one diagnostics period)
            while step_now() < target or (marks and latest['dftc physics'] is marks[0]):
                executor.spin_once(timeout_sec=0.1)
                if time.monotonic() > deadline or physics.process.poll() is not None:
                    raise DftcError(f'two-process loop stalled at step {step_now()}:\n'
                                    f'{physics.log()}')
            marks.append(latest['dftc physics'])
        values = latest['dftc physics']
        collision_values = latest.get('dftc collision', {})
        return {
            'cycle_ms': 1e3 * seconds_per_step(marks[0], marks[1], steps),
            'latency_p50_ms': 1e3 * float(values.get('state_to_forces_p50_s', 'nan')),
            'latency_p99_ms': 1e3 * float(values.get('state_to_forces_p99_s', 'nan')),
            'physics_step_ms': 1e3 * float(values.get('step_p50_s', 'nan')),
            'query_ms': 1e3 * float(collision_values.get('query_p50_s', 'nan')),
            'answer_p99_ms': 1e3 * float(collision_values.get('state_to_answer_p99_s', 'nan')),
            'timeouts': int(values.get('lockstep_timeouts', 0)),
            'fresh_fraction': float(values.get('fresh_force_fraction', 'nan')),
            'unanswered': int(collision_values.get('steps_unanswered', 0)),
            'deadline_s': float(collision_values.get('deadline_s', 'nan')),
            'budget_mode': collision_values.get('budget_mode', '?'),
            'dense_received': load.received if load else 0,
            'commands_sent': load.sent if load else 0}
    finally:
        for process in (physics, collision):
            if process is not None:
                process.stop()
        executor.shutdown()
        if load is not None:
            load.close()
        node.destroy_node()


def free_running_freshness(ros: Rclpy, scene_path: Path, seconds: float, cache_dir: str,
                           log_dir: Path) -> float:
    """Share of free-running steps (real time) that applied fresh forces, two processes."""
    common = {'scene': str(scene_path), 'cache_dir': cache_dir, 'diagnostics_period': 0.2}
    node, executor, latest, arrivals = diagnostics_listener(ros, 'bench_free_running')
    collision = node_process('dftc_ros.nodes.collision_node', common, log_dir)
    physics = None
    try:
        collision.wait_ready(START_TIMEOUT_S)
        physics = node_process('dftc_ros.nodes.physics_node', {
            **common, 'mode': 'free_running', 'real_time_factor': 1.0}, log_dir)
        physics.wait_ready(START_TIMEOUT_S)

        def sample(after: float) -> Dict[str, str]:
            deadline = time.monotonic() + START_TIMEOUT_S
            while arrivals.get('dftc physics', -1.0) < after:
                executor.spin_once(timeout_sec=0.1)
                if time.monotonic() > deadline or physics.process.poll() is not None:
                    raise DftcError(f'no diagnostics from the physics node:\n{physics.log()}')
            return dict(latest['dftc physics'])

        first = sample(time.monotonic() + 1.0)  # a second to connect and settle
        last = sample(time.monotonic() + seconds)
        steps = int(last['steps']) - int(first['steps'])
        fresh = int(last['steps_with_forces']) - int(first['steps_with_forces'])
        return fresh / steps if steps > 0 else math.nan
    finally:
        for process in (physics, collision):
            if process is not None:
                process.stop()
        executor.shutdown()
        node.destroy_node()


# ----------------------------------------------------------------------------- sections

def _default_scenes() -> List[str]:
    """Return every shipped scene (config/*.yaml) whose meshes are found on this machine."""
    from dftc_ros.core.scene import config_dir

    scenes = []
    for path in sorted(config_dir().glob('*.yaml')):
        if path.stem.endswith('_params'):
            continue
        try:
            scene = load_scene(path)
        except DftcError:
            continue
        if all(spec.mesh is None or Path(spec.mesh).exists() for spec in scene.objects):
            scenes.append(path.stem)
    default_first = sorted(scenes, key=lambda name: (name != 'default', name))
    return default_first


def cycle_section(ros: Rclpy, args, folder: Path) -> List[str]:
    lines = ['## cycle: lockstep, physics step -> state -> collision answer -> forces applied',
             '',
             'Every two-process figure but the last two columns is lockstep_lag 0 (each step '
             'applies the answer to its own state, as the core does); "pipelined" is '
             'lockstep_lag 1 (the answer to the state one step before: the processes overlap, '
             'forces are one step old).', '',
             '| scene | budget | core ms | 1 process ms | 1p / core | 2 processes ms | '
             '2p / core | state->forces p50 ms | p99 ms | target p99 | | fresh forces '
             '(free-running) | loaded 2p ms | loaded / 2p | pipelined 2p ms | '
             'pipelined / core |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    rows, pipelined_rows = [], []
    for name in args.scenes or _default_scenes():
        path = find_scene(name)
        core = core_cycle_ms(path, args.steps, args.warmup, args.cache_dir)
        one = one_process_cycle(ros, path, args.steps, args.warmup, args.cache_dir)
        two = two_process_cycle(ros, path, args.steps, args.warmup, args.cache_dir, folder)
        fresh = free_running_freshness(ros, path, args.free_seconds, args.cache_dir, folder)
        loaded = two_process_cycle(ros, path, args.steps, args.warmup, args.cache_dir, folder,
                                   loaded=True)
        pipelined = two_process_cycle(ros, path, args.steps, args.warmup, args.cache_dir,
                                      folder, lockstep_lag=1)
        if two['budget_mode'] == 'wall':
            target = two['deadline_s'] * 1e3 + 0.5
            budget = f'deadline {two["deadline_s"] * 1e3:g} ms'
            verdict = 'met' if two['latency_p99_ms'] <= target else 'MISSED'
            target_text = f'{target:.3f}'
        else:
            budget, target_text, verdict = 'test count', '-', ''
        scene_name = load_scene(path).name
        lines.append(
            f'| {scene_name} | {budget} | {core["cycle_ms"]:.3f} | {one["cycle_ms"]:.3f} | '
            f'{one["cycle_ms"] / core["cycle_ms"]:.2f} | {two["cycle_ms"]:.3f} | '
            f'{two["cycle_ms"] / core["cycle_ms"]:.2f} | {two["latency_p50_ms"]:.3f} | '
            f'{two["latency_p99_ms"]:.3f} | {target_text} | {verdict} | {fresh:.3f} | '
            f'{loaded["cycle_ms"]:.3f} | {loaded["cycle_ms"] / two["cycle_ms"]:.2f} | '
            f'{pipelined["cycle_ms"]:.3f} | {pipelined["cycle_ms"] / core["cycle_ms"]:.2f} |')
        for run, label in ((two, 'unloaded'), (loaded, 'loaded'), (pipelined, 'pipelined')):
            if run['timeouts']:
                lines.append(f'({scene_name}, {label}: {run["timeouts"]} lockstep timeouts)')
        lines.append(f'({scene_name}, pipelined: fresh-force fraction '
                     f'{pipelined["fresh_fraction"]:.3f}, {pipelined["unanswered"]} states '
                     'left unanswered)')
        lines.append(f'({scene_name}, loaded: {loaded["dense_received"]} dense clouds '
                     f'received, {loaded["commands_sent"]} pose commands sent)')
        rows.append({'scene': scene_name, 'core_ms': core['cycle_ms'],
                     'one_process_ms': one['cycle_ms'], 'two_process_ms': two['cycle_ms'],
                     'latency_p50_ms': two['latency_p50_ms'],
                     'latency_p99_ms': two['latency_p99_ms'], 'fresh_force_fraction': fresh,
                     'loaded_two_process_ms': loaded['cycle_ms']})
        pipelined_rows.append({'scene': scene_name, 'core_ms': core['cycle_ms'],
                               'pipelined_two_process_ms': pipelined['cycle_ms'],
                               'fresh_force_fraction': pipelined['fresh_fraction'],
                               'unanswered_states': pipelined['unanswered']})
    lines += ['', 'Targets (quiet 2-core machine): 1p / core <= 1.15, 2p / core <= 1.5, p99 <= '
              'deadline + 0.5 ms, fresh forces >= 0.95, loaded / 2p <= 1.1.']
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        for name, columns, table in (('loop.csv', CSV_COLUMNS, rows),
                                     ('pipelined.csv', PIPELINED_COLUMNS, pipelined_rows)):
            with open(out / name, 'w', newline='') as handle:
                writer = csv.DictWriter(handle, fieldnames=list(columns))
                writer.writeheader()
                for row in table:
                    writer.writerow({key: (f'{value:.6g}' if isinstance(value, float)
                                           else value) for key, value in row.items()})
            lines.append(f'wrote {out / name}')
    return lines + ['']


def run(args) -> int:
    """Run the selected sections and print their tables (markdown)."""
    if args.steps < 2 or args.warmup < 0:
        raise DftcError('--steps must be >= 2 and --warmup >= 0')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ros = Rclpy()
    print(f'dftc bench loop: {args.steps} timed cycles after {args.warmup} warm-up cycles; '
          f'{os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.2f} at start')
    try:
        with tempfile.TemporaryDirectory(prefix='dftc_bench_loop_') as tmp:
            folder = Path(tmp)
            from dftc_ros.bench.loop_leave_out import leave_out_section

            for section, function in (('cycle', cycle_section), ('dense', dense_section),
                                      ('leave-out', leave_out_section)):
                if section in args.sections:
                    print('\n'.join(function(ros, args, folder)), flush=True)
    finally:
        ros.close()
    print(f'load average {os.getloadavg()[0]:.2f} at the end')
    return 0
