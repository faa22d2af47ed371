"""The dense section of ``dftc bench loop``: how fast a physics node publishes dense points.

A physics node process free-running as fast as it can, one soft torus of 5k ... 500k dense
vertices (a small FEM, the same for every size); its step rate without any subscriber (no
steering, no publication), then with a subscriber in this process (taking the serialized
bytes, so its own deserialization does not compete for the CPU). Steps and publications are
counted by the node and timed on its own clock (``wall_s`` of its diagnostics, read with the
counters), never by when this process received them: a reader starved by the machine's load
takes queued samples close together. Only the received rate is this process's own (its
receive times). Target: 100k vertices at >= 100 Hz.
"""

import math
from pathlib import Path
import time
from typing import Dict, List, Tuple

from dftc_ros.bench.loop_support import diagnostics_listener, node_process, Rclpy
from dftc_ros.bench.loop_support import START_TIMEOUT_S, write_scene
from dftc_ros.core.errors import DftcError

#: Longest wait (s) for the next diagnostics sample of the physics node.
SAMPLE_TIMEOUT_S = 60.0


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


def node_rate(first: Dict[str, str], last: Dict[str, str], counter: str) -> float:
    """Per wall second of the node's own clock: how much ``counter`` grew between samples.

    first / last: ``{'wall_s': ..., counter: ...}`` (strings, as diagnostics carry them),
    the node's clock read with its counters.

    Raises:
        DftcError: when a sample lacks ``wall_s`` or the counter, or no wall time passed.

    """
    try:
        elapsed = float(last['wall_s']) - float(first['wall_s'])
        grown = int(last[counter]) - int(first[counter])
    except (KeyError, ValueError) as error:
        raise DftcError(f'physics diagnostics sample without a usable wall_s / {counter}: '
                        f'{error!r}') from None
    if not elapsed > 0.0:
        raise DftcError(f'dense measurement window has wall time {elapsed:g} s, expected > 0')
    return grown / elapsed


def dense_section(ros: Rclpy, args, folder: Path) -> List[str]:
    """Measure the dense publication rate for each of ``args.dense_sizes``; table lines."""
    from dftc_ros.nodes import qos
    from sensor_msgs.msg import PointCloud2

    lines = ['## dense: physics node process, free-running as fast as it can', '',
             '| dense vertices | steps/s, no subscriber | steps/s, subscribed | published Hz | '
             'received Hz | received MB/s | target |', '|---|---|---|---|---|---|---|']
    for size in args.dense_sizes:
        mapping, vertices = dense_scene(size)
        path = write_scene(folder, mapping, f'dense_{size}')
        node, executor, latest, arrivals = diagnostics_listener(ros, f'bench_dense_{size}')
        physics = node_process('dftc_ros.nodes.physics_node', {
            'scene': str(path), 'cache_dir': args.cache_dir, 'real_time_factor': 0.0,
            'diagnostics_period': 0.25, 'dense_rate': 10000.0}, folder)
        key = 'dftc physics: ring'
        try:
            physics.wait_ready(START_TIMEOUT_S)

            def next_sample() -> Tuple[Dict[str, str], float]:
                """Wait for the next diagnostics message; its ring counters + node clock."""
                start = time.monotonic()
                seen = arrivals.get(key)
                while arrivals.get(key) == seen:
                    executor.spin_once(timeout_sec=0.05)
                    if time.monotonic() - start > SAMPLE_TIMEOUT_S:
                        raise DftcError(f'no diagnostics from the physics node:\n'
                                        f'{physics.log()}')
                # one spin takes one message: both statuses are of the same one
                sample = dict(latest[key], wall_s=latest['dftc physics']['wall_s'])
                return sample, arrivals[key]

            def window():
                """Return two samples about ``dense_seconds`` apart and their receive times."""
                first, received = next_sample()
                while time.monotonic() - received < args.dense_seconds:
                    executor.spin_once(timeout_sec=0.05)
                last, last_received = next_sample()
                return first, last, received, last_received

            a, b, _, _ = window()
            quiet_rate = node_rate(a, b, 'fem_steps')
            received = []  # raw (serialized) messages: the reader's Python cost stays small
            node.create_subscription(PointCloud2, 'ring/dense_points',
                                     lambda message: received.append(time.monotonic()),
                                     qos.dense_cloud_qos(), raw=True)
            a, b, ta, tb = window()
            steps_rate = node_rate(a, b, 'fem_steps')
            published = node_rate(a, b, 'dense_published')
            inside = [t for t in received if ta <= t <= tb]
            rate = (len(inside) - 1) / (inside[-1] - inside[0]) if len(inside) > 1 else 0.0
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
