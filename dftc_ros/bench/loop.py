"""``dftc bench loop``: what the closed loop costs, end to end, through the ROS nodes.

Sections (``--sections``, all by default), each measured side by side in one run:

* ``cycle``: per scene, the lockstep cycle (physics step -> state published -> collision
  answer -> forces applied) three ways: the ROS-free :class:`dftc_ros.core.world.Simulation`
  (the floor), both nodes in one process (``simulation``) and the nodes as two processes over
  DDS. For two processes it also reports the latency from state publication to force
  reception as the physics node measures it (p50 / p99 over the timed cycles) against the
  target: within the deadline + 1 ms at p99.
* ``dense``: the dense-mesh publication rate of a physics node process (free-running, as fast
  as it can) for meshes of 5k / 50k / 100k / 500k vertices, with a subscriber in this process
  (taking the serialized bytes, so its own deserialization does not compete for the CPU),
  next to its step rate without any subscriber (no steering, no publication). Target: 100k
  vertices at >= 100 Hz. The physics step itself (a small FEM) is part of each cycle.
* ``leave-out``: the one-process cycle of a base scene (``--base-scene``) and of variants
  where a leave-out rule applies or stops applying: dense subscribers on every object,
  marker subscribers, the second object static (no FEM), the objects far apart (the broad
  phase rules the pair out), no collision pair (no trees at all).

Medians are over ``--steps`` cycles after ``--warmup`` cycles. The machine's other load is not
controlled here: run it on a quiet machine and say if it was not.
"""

import argparse
import copy
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional, Sequence

from dftc_ros.core.errors import DftcError
from dftc_ros.core.scene import find_scene, load_scene
import numpy as np
import yaml

DESCRIPTION = ('Closed-loop cycle per scene (core / one process / two processes), '
               'state->force latency, dense publication rate, leave-out effects.')

SECTIONS = ('cycle', 'dense', 'leave-out')
START_TIMEOUT_S = 600.0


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
    parser.add_argument('--cache-dir', default='',
                        help='prepared-object cache root (default: $DFTC_CACHE_DIR or '
                             '~/.cache/dftc_ros)')


# ------------------------------------------------------------------------------- helpers

def _scene_mapping(name_or_path: str) -> Dict:
    path = find_scene(name_or_path)
    load_scene(path)  # validate first: errors name the file and field
    raw = yaml.safe_load(Path(path).read_text())
    for item in raw.get('objects', []):  # keep mesh paths valid from another folder
        if 'mesh' in item:
            item['mesh'] = load_scene(path).object_named(item['name']).mesh
    return raw


def _write(folder: Path, mapping: Dict, name: str) -> Path:
    mapping = copy.deepcopy(mapping)
    mapping['name'] = name
    path = folder / f'{name}.yaml'
    path.write_text(yaml.safe_dump(mapping, sort_keys=False))
    return path


def _median_ms(values: Sequence[float]) -> float:
    return 1e3 * float(np.median(np.asarray(values))) if len(values) else math.nan


def _ms(value: Optional[float]) -> str:
    return '-' if value is None or not math.isfinite(value) else f'{value * 1e3:.3f}'


class _Rclpy:
    """A private rclpy context for the measurements made in this process."""

    def __init__(self):
        import rclpy
        from rclpy.context import Context

        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, args=[])

    def close(self):
        self.rclpy.try_shutdown(context=self.context)


def _parameters(values: Dict):
    from rclpy.parameter import Parameter

    return [Parameter(name, value=value) for name, value in values.items()]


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
    times = [simulation.cycle().wall_s for _ in range(steps)]
    return {'cycle_ms': _median_ms(times)}


def one_process_cycle(ros: _Rclpy, scene_path: Path, steps: int, warmup: int, cache_dir: str,
                      subscribe=(), physics: Optional[Dict] = None) -> Dict:
    """Median lockstep cycle with both nodes in this process (the ``simulation`` way), ms.

    subscribe: (message type, topic, QoS profile) triples to subscribe to while timing.
    """
    from dftc_ros.nodes.simulation import Simulation

    common = {'scene': str(scene_path), 'cache_dir': cache_dir, 'diagnostics_period': 60.0,
              'statistics_window': max(10, steps)}
    simulation = Simulation(ros.context, _parameters({
        **common, 'mode': 'lockstep', 'real_time_factor': 0.0, **(physics or {})}),
        _parameters(common))
    listener = None
    try:
        if subscribe:
            listener = ros.rclpy.create_node('bench_listener', context=ros.context)
            for message_type, topic, profile in subscribe:
                listener.create_subscription(message_type, topic, lambda message: None,
                                             profile)
            simulation.executor.add_node(listener)
        world = simulation.physics.world
        stamps: List[float] = []
        last = world.step_index
        deadline = time.monotonic() + START_TIMEOUT_S
        while world.step_index < warmup + steps + 1:
            simulation.spin_once(timeout_sec=0.1)
            if world.step_index != last:
                last = world.step_index
                if last > warmup:
                    stamps.append(time.perf_counter())
            if time.monotonic() > deadline:
                raise DftcError(f'{scene_path}: the one-process loop stalled at step {last}')
        physics_step = simulation.physics.step_wall.percentile(50.0)
        query = simulation.collision.query_time.percentile(50.0)
        return {'cycle_ms': _median_ms(np.diff(stamps)),
                'physics_step_ms': math.nan if physics_step is None else 1e3 * physics_step,
                'query_ms': math.nan if query is None else 1e3 * query,
                'deadline_s': simulation.collision.params['deadline'],
                'budget_mode': simulation.collision.params['budget_mode']}
    finally:
        if listener is not None:
            listener.destroy_node()
        simulation.close()


# --------------------------------------------------------------------- two-process measures

class _Process:
    """One node executable started by the benchmark (stopped by its own process group)."""

    def __init__(self, module: str, parameters: Dict, log_dir: Path):
        arguments = ['--ros-args']
        for name, value in parameters.items():
            text = yaml.safe_dump(value, default_flow_style=True).strip()
            if text.endswith('...'):
                text = text[:-3].strip()
            arguments += ['-p', f'{name}:={text}']
        self.log_path = log_dir / f'{module.rsplit(".", 1)[-1]}.log'
        self._log = open(self.log_path, 'wb')
        import dftc_ros

        # The child runs the same dftc_ros as this process (a source tree or an install).
        root = str(Path(dftc_ros.__file__).resolve().parents[1])
        path = [root] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]
        env = dict(os.environ, PYTHONUNBUFFERED='1', RCUTILS_LOGGING_BUFFERED_STREAM='0',
                   PYTHONPATH=os.pathsep.join(path))
        self.process = subprocess.Popen([sys.executable, '-m', module] + arguments,
                                        stdin=subprocess.DEVNULL, stdout=self._log,
                                        stderr=subprocess.STDOUT, env=env,
                                        start_new_session=True)

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors='replace')

    def wait_ready(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while 'ready:' not in self.log():
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise DftcError(f'{self.log_path.stem} did not become ready:\n{self.log()}')
            time.sleep(0.1)

    def stop(self) -> None:
        for sig in (signal.SIGINT, signal.SIGKILL):
            if self.process.poll() is not None:
                break
            try:
                os.killpg(self.process.pid, sig)
                self.process.wait(timeout=10.0)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                pass
        self._log.close()


def _diagnostics_listener(ros: _Rclpy, name: str):
    from diagnostic_msgs.msg import DiagnosticArray
    from dftc_ros.nodes import qos
    from rclpy.executors import SingleThreadedExecutor

    node = ros.rclpy.create_node(name, context=ros.context)
    latest: Dict[str, Dict[str, str]] = {}
    arrivals: Dict[str, float] = {}

    def keep(message):
        for status in message.status:
            latest[status.name] = {pair.key: pair.value for pair in status.values}
            arrivals[status.name] = time.monotonic()

    node.create_subscription(DiagnosticArray, '/diagnostics', keep, qos.diagnostics_qos())
    executor = SingleThreadedExecutor(context=ros.context)
    executor.add_node(node)
    return node, executor, latest, arrivals


def two_process_cycle(ros: _Rclpy, scene_path: Path, steps: int, warmup: int,
                      cache_dir: str, log_dir: Path) -> Dict:
    """Lockstep with physics_node and collision_node as two processes over DDS."""
    common = {'scene': str(scene_path), 'cache_dir': cache_dir, 'diagnostics_period': 0.2,
              'statistics_window': max(10, steps)}
    node, executor, latest, arrivals = _diagnostics_listener(ros, 'bench_two_process')
    collision = _Process('dftc_ros.nodes.collision_node', common, log_dir)
    physics = None
    try:
        collision.wait_ready(START_TIMEOUT_S)
        physics = _Process('dftc_ros.nodes.physics_node', {
            **common, 'mode': 'lockstep', 'real_time_factor': 0.0}, log_dir)
        physics.wait_ready(START_TIMEOUT_S)

        def step_now() -> int:
            return int(latest.get('dftc physics', {}).get('step', -1))

        marks = []
        for target in (warmup, warmup + steps):
            deadline = time.monotonic() + START_TIMEOUT_S
            while step_now() < target:
                executor.spin_once(timeout_sec=0.1)
                if time.monotonic() > deadline or physics.process.poll() is not None:
                    raise DftcError(f'two-process loop stalled at step {step_now()}:\n'
                                    f'{physics.log()}')
            marks.append((step_now(), arrivals['dftc physics']))
        values = latest['dftc physics']
        collision_values = latest.get('dftc collision', {})
        (first_step, first_time), (last_step, last_time) = marks
        return {
            'cycle_ms': 1e3 * (last_time - first_time) / max(1, last_step - first_step),
            'latency_p50_ms': 1e3 * float(values.get('state_to_forces_p50_s', 'nan')),
            'latency_p99_ms': 1e3 * float(values.get('state_to_forces_p99_s', 'nan')),
            'physics_step_ms': 1e3 * float(values.get('step_p50_s', 'nan')),
            'query_ms': 1e3 * float(collision_values.get('query_p50_s', 'nan')),
            'answer_p99_ms': 1e3 * float(collision_values.get('state_to_answer_p99_s', 'nan')),
            'timeouts': int(values.get('lockstep_timeouts', 0)),
            'deadline_s': float(collision_values.get('deadline_s', 'nan')),
            'budget_mode': collision_values.get('budget_mode', '?')}
    finally:
        for process in (physics, collision):
            if process is not None:
                process.stop()
        executor.shutdown()
        node.destroy_node()


# ----------------------------------------------------------------------------- sections

def _default_scenes() -> List[str]:
    scenes = ['default', 'tool_press']
    try:
        scene = load_scene(find_scene('bunny_dragon'))
        if all(spec.mesh is None or Path(spec.mesh).exists() for spec in scene.objects):
            scenes.append('bunny_dragon')
    except DftcError:
        pass
    return scenes


def cycle_section(ros: _Rclpy, args, folder: Path) -> List[str]:
    lines = ['## cycle: lockstep, physics step -> state -> collision answer -> forces applied',
             '',
             '| scene | budget | core ms | 1 process ms | 2 processes ms | 2p / core | '
             'physics step ms | query ms | state->forces p50 ms | p99 ms | target p99 | |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|']
    for name in args.scenes or _default_scenes():
        path = find_scene(name)
        core = core_cycle_ms(path, args.steps, args.warmup, args.cache_dir)
        one = one_process_cycle(ros, path, args.steps, args.warmup, args.cache_dir)
        two = two_process_cycle(ros, path, args.steps, args.warmup, args.cache_dir, folder)
        if two['budget_mode'] == 'wall':
            target = two['deadline_s'] * 1e3 + 1.0
            budget = f'deadline {two["deadline_s"] * 1e3:g} ms'
            verdict = 'met' if two['latency_p99_ms'] <= target else 'MISSED'
            target_text = f'{target:.3f}'
        else:
            budget, target_text, verdict = 'test count', '-', ''
        lines.append(
            f'| {load_scene(path).name} | {budget} | {core["cycle_ms"]:.3f} | '
            f'{one["cycle_ms"]:.3f} | {two["cycle_ms"]:.3f} | '
            f'{two["cycle_ms"] / core["cycle_ms"]:.2f} | {two["physics_step_ms"]:.3f} | '
            f'{two["query_ms"]:.3f} | {two["latency_p50_ms"]:.3f} | '
            f'{two["latency_p99_ms"]:.3f} | {target_text} | {verdict} |')
        if two['timeouts']:
            lines.append(f'({load_scene(path).name}: {two["timeouts"]} lockstep timeouts)')
    return lines + ['']


def dense_scene(vertex_count: int):
    """Return (scene mapping, exact vertex count): one soft torus of about ``vertex_count``.

    The torus grid has major x minor sections vertices (minor ~ sqrt(count / 2)); its coarse
    model stays small (200 faces), so the FEM costs the same for every size.
    """
    minor = max(8, int(round(math.sqrt(vertex_count / 2.0))))
    major = max(16, int(round(vertex_count / minor)))
    mapping = {'name': f'dense_{vertex_count}', 'time_step': 0.001,
               'gravity': [0.0, 0.0, 0.0], 'collision': {'pairs': []},
               'objects': [{'name': 'ring', 'kind': 'deformable',
                            'shape': {'type': 'torus', 'major_radius': 0.1,
                                      'minor_radius': 0.035, 'major_sections': major,
                                      'minor_sections': minor},
                            'coarse': {'target_faces': 200}}]}
    return mapping, major * minor


def dense_section(ros: _Rclpy, args, folder: Path) -> List[str]:
    from dftc_ros.nodes import qos
    from sensor_msgs.msg import PointCloud2

    lines = ['## dense: physics node process, free-running as fast as it can', '',
             '| dense vertices | steps/s, no subscriber | steps/s, subscribed | published Hz | '
             'received Hz | received MB/s | target |', '|---|---|---|---|---|---|---|']
    for size in args.dense_sizes:
        mapping, vertices = dense_scene(size)
        path = _write(folder, mapping, f'dense_{size}')
        node, executor, latest, arrivals = _diagnostics_listener(ros, f'bench_dense_{size}')
        physics = _Process('dftc_ros.nodes.physics_node', {
            'scene': str(path), 'cache_dir': args.cache_dir, 'real_time_factor': 0.0,
            'diagnostics_period': 0.25}, folder)
        key = 'dftc physics: ring'
        try:
            physics.wait_ready(START_TIMEOUT_S)

            def sample():
                """Return (counters, arrival) of two diagnostics ~dense_seconds apart."""
                start = time.monotonic()
                seen = arrivals.get(key)
                while arrivals.get(key) == seen:
                    executor.spin_once(timeout_sec=0.05)
                    if time.monotonic() - start > 60.0:
                        raise DftcError(f'no diagnostics from the physics node:\n'
                                        f'{physics.log()}')
                first = (dict(latest[key]), arrivals[key])
                while time.monotonic() - first[1] < args.dense_seconds:
                    executor.spin_once(timeout_sec=0.05)
                seen = arrivals[key]
                while arrivals[key] == seen:
                    executor.spin_once(timeout_sec=0.05)
                return first, (dict(latest[key]), arrivals[key])

            (a, ta), (b, tb) = sample()
            quiet_rate = (int(b['fem_steps']) - int(a['fem_steps'])) / (tb - ta)
            received = []  # raw (serialized) messages: the reader's Python cost stays small
            node.create_subscription(PointCloud2, 'ring/dense_points',
                                     lambda message: received.append(time.monotonic()),
                                     qos.dense_cloud_qos(), raw=True)
            (a, ta), (b, tb) = sample()
            steps_rate = (int(b['fem_steps']) - int(a['fem_steps'])) / (tb - ta)
            published = (int(b['dense_published']) - int(a['dense_published'])) / (tb - ta)
            window = [t for t in received if ta <= t <= tb]
            rate = (len(window) - 1) / (window[-1] - window[0]) if len(window) > 1 else 0.0
            verdict = ''
            if 90_000 <= vertices <= 110_000:
                verdict = 'met (>= 100 Hz)' if published >= 100.0 else 'MISSED (< 100 Hz)'
            lines.append(f'| {vertices} | {quiet_rate:.0f} | {steps_rate:.0f} | '
                         f'{published:.0f} | {rate:.0f} | {rate * vertices * 12 / 1e6:.0f} | '
                         f'{verdict} |')
        finally:
            physics.stop()
            executor.shutdown()
            node.destroy_node()
    return lines + ['']


def leave_out_section(ros: _Rclpy, args, folder: Path) -> List[str]:
    from dftc_ros.nodes import qos
    from sensor_msgs.msg import PointCloud2
    from visualization_msgs.msg import MarkerArray

    base = _scene_mapping(args.base_scene)
    names = [item['name'] for item in base['objects']]
    dense = [(PointCloud2, f'{name}/dense_points', qos.dense_cloud_qos()) for name in names]
    markers = [(MarkerArray, f'{name}/spheres', qos.markers_qos()) for name in names]
    variants = [('as shipped (dense and markers left out: nobody listens)', base, ()),
                ('+ a dense_points subscriber per object (steering + publication)', base,
                 dense),
                ('+ a spheres (markers) subscriber per object', base, markers)]
    if len(names) >= 2:
        static = copy.deepcopy(base)
        static['objects'][1]['kind'] = 'static'
        for key in ('velocity', 'material', 'integrator', 'fixed_below', 'motion'):
            static['objects'][1].pop(key, None)
        variants.append((f'{names[1]} static (its FEM left out)', static, ()))
        apart = copy.deepcopy(base)
        for index, item in enumerate(apart['objects']):
            for key in ('velocity', 'motion', 'fixed_below'):
                item.pop(key, None)
            item['pose'] = {'position': [10.0 * index, 0.0, 0.0]}
        apart['gravity'] = [0.0, 0.0, 0.0]
        apart['ground'] = None
        variants.append(('objects far apart at rest (broad phase rules every pair out)',
                         apart, ()))
        no_pairs = copy.deepcopy(base)
        no_pairs.setdefault('collision', {})['pairs'] = []
        variants.append(('no collision pair (no sphere trees, no query work)', no_pairs, ()))
    lines = [f'## leave-out: one-process lockstep cycle of {base["name"]} and variants', '',
             '| variant | cycle ms | vs as shipped | physics step ms | query ms |',
             '|---|---|---|---|---|']
    reference = None
    for index, (label, mapping, subscribe) in enumerate(variants):
        path = _write(folder, mapping, f'leave_out_{index}')
        result = one_process_cycle(ros, path, args.steps, args.warmup, args.cache_dir,
                                   subscribe=subscribe)
        reference = reference or result['cycle_ms']
        lines.append(f'| {label} | {result["cycle_ms"]:.3f} | '
                     f'{result["cycle_ms"] / reference:.2f} | {result["physics_step_ms"]:.3f} | '
                     f'{result["query_ms"]:.3f} |')
    return lines + ['']


def run(args) -> int:
    """Run the selected sections and print their tables (markdown)."""
    if args.steps < 2 or args.warmup < 0:
        raise DftcError('--steps must be >= 2 and --warmup >= 0')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ros = _Rclpy()
    print(f'dftc bench loop: {args.steps} timed cycles after {args.warmup} warm-up cycles; '
          f'{os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.2f} at start')
    try:
        with tempfile.TemporaryDirectory(prefix='dftc_bench_loop_') as tmp:
            folder = Path(tmp)
            for section, function in (('cycle', cycle_section), ('dense', dense_section),
                                      ('leave-out', leave_out_section)):
                if section in args.sections:
                    print('\n'.join(function(ros, args, folder)), flush=True)
    finally:
        ros.close()
    print(f'load average {os.getloadavg()[0]:.2f} at the end')
    return 0
