"""What the sections of ``dftc bench loop`` share: a private rclpy context, scene files, nodes.

:mod:`dftc_ros.bench.loop` (the cycle section), :mod:`dftc_ros.bench.loop_dense` and
:mod:`dftc_ros.bench.loop_leave_out` measure with these.
"""

import copy
import math
from pathlib import Path
import time
from typing import Dict, Sequence

from dftc_ros.bench.node_process import NodeProcess
from dftc_ros.core.scene import find_scene, load_scene
import numpy as np
import yaml

#: Longest wait (s) for a node to start (prepare, warm up) or a loop to reach a step.
START_TIMEOUT_S = 600.0


class Rclpy:
    """A private rclpy context for the measurements made in this process."""

    def __init__(self):
        import rclpy
        from rclpy.context import Context

        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, args=[])

    def close(self):
        """Shut the context down."""
        self.rclpy.try_shutdown(context=self.context)


def scene_mapping(name_or_path: str) -> Dict:
    """Return a scene's YAML mapping (validated), its mesh paths absolute."""
    path = find_scene(name_or_path)
    load_scene(path)  # validate first: errors name the file and field
    raw = yaml.safe_load(Path(path).read_text())
    for item in raw.get('objects', []):  # keep mesh paths valid from another folder
        if 'mesh' in item:
            item['mesh'] = load_scene(path).object_named(item['name']).mesh
    return raw


def write_scene(folder: Path, mapping: Dict, name: str) -> Path:
    """Write ``mapping`` as scene ``name`` to ``folder/<name>.yaml``; return the path."""
    mapping = copy.deepcopy(mapping)
    mapping['name'] = name
    path = folder / f'{name}.yaml'
    path.write_text(yaml.safe_dump(mapping, sort_keys=False))
    return path


def median_ms(values: Sequence[float]) -> float:
    """Return the median of durations in seconds, in ms (NaN when empty)."""
    return 1e3 * float(np.median(np.asarray(values))) if len(values) else math.nan


def ros_parameters(values: Dict):
    """Return ``rclpy.parameter.Parameter`` overrides for a name -> value mapping."""
    from rclpy.parameter import Parameter

    return [Parameter(name, value=value) for name, value in values.items()]


def node_process(module: str, parameters: Dict, log_dir: Path) -> NodeProcess:
    """Start one node executable, its log in ``log_dir/<node>.log``."""
    return NodeProcess(module, parameters, log_dir / f'{module.rsplit(".", 1)[-1]}.log')


def diagnostics_listener(ros: Rclpy, name: str):
    """Return (node, executor, latest, arrivals) of a ``/diagnostics`` reader.

    latest: status name -> its newest key/value pairs; arrivals: status name -> monotonic
    receive time. One spin of the executor takes one DiagnosticArray, so the statuses of one
    node (``dftc physics`` and ``dftc physics: <object>``) are from the same message after it.
    """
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
