"""Small scenes and helpers for the node tests (scenes are written into temporary folders).

Every scene here is procedural and coarse (tens to a few hundred tetrahedra), so preparing,
building trees and stepping take well under a second per object. One prepared-object cache is
shared by the whole session, so each object is built once.
"""

from pathlib import Path
import time

import yaml

#: Sphere-tree parameters that build a small tree in a few seconds (the defaults aim at
#: quality and take minutes per object); depth 3 like the toolkit's trees.
FAST_TREE = {'branching': 8, 'depth': 3, 'surface_samples': 1000, 'medial_samples': 300,
             'adaptive_rounds': 0, 'distance_grid_cells': 32, 'sphere_samples': 1}

BLOB_MATERIAL = {'youngs_modulus': 3.0e4, 'poisson_ratio': 0.3, 'density': 1000.0,
                 'damping_psi': 2.0}


def blob(name, position, velocity=(0.0, 0.0, 0.0), seed=1, radius=0.03, kind='deformable'):
    """Return the scene entry of a small procedural soft ball (642 dense vertices)."""
    return {'name': name, 'kind': kind,
            'shape': {'type': 'blob', 'radius': radius, 'noise': 0.1, 'seed': seed,
                      'subdivisions': 3},
            'pose': {'position': list(position)}, 'velocity': {'linear': list(velocity)},
            'material': dict(BLOB_MATERIAL), 'coarse': {'target_faces': 120},
            'sphere_tree': dict(FAST_TREE)}


def two_blobs_scene(budget_mode='tests', test_budget=200000, speed=0.5, gap=0.004):
    """Return a scene: two soft 3 cm blobs ``gap`` metres apart flying at each other."""
    x = 0.03 + gap / 2.0
    return {
        'name': 'test_two_blobs', 'time_step': 0.001, 'duration': 0.2,
        'gravity': [0.0, 0.0, 0.0],
        'contact': {'stiffness': 400.0, 'damping': 1.0},
        'collision': {'deadline': 0.002, 'budget_mode': budget_mode,
                      'test_budget': test_budget, 'pairs': 'all'},
        'objects': [blob('left', (-x, 0.0, 0.0), (speed, 0.0, 0.0), seed=1),
                    blob('right', (x, 0.0, 0.0), (-speed, 0.0, 0.0), seed=2)]}


def tool_scene(tool_z=0.06):
    """Return a scene: a kinematic capsule tool above a soft block held at its base."""
    return {
        'name': 'test_tool', 'time_step': 0.001, 'duration': 1.0, 'gravity': [0.0, 0.0, 0.0],
        'contact': {'stiffness': 800.0, 'damping': 2.0},
        'collision': {'budget_mode': 'tests', 'test_budget': 200000,
                      'pairs': [['tool', 'block']]},
        'objects': [
            {'name': 'block', 'kind': 'deformable',
             'shape': {'type': 'box', 'extents': [0.06, 0.06, 0.03], 'resolution': 0.01},
             'pose': {'position': [0.0, 0.0, 0.015]},
             'material': {'youngs_modulus': 2.0e4, 'poisson_ratio': 0.35, 'density': 800.0,
                          'damping_psi': 2.0},
             'coarse': {'target_faces': 200}, 'fixed_below': 0.002,
             'sphere_tree': dict(FAST_TREE)},
            {'name': 'tool', 'kind': 'kinematic',
             'shape': {'type': 'capsule', 'radius': 0.006, 'length': 0.02, 'sections': 8},
             'pose': {'position': [0.0, 0.0, tool_z]}, 'coarse': {'target_faces': 60},
             'sphere_tree': dict(FAST_TREE)}]}


def leave_out_scene():
    """Return a scene with a rigid ball in no pair and a static wall the broad phase rules out."""
    ball = blob('ball', (0.0, 0.5, 0.0), seed=3, kind='rigid')
    ball['velocity'] = {'linear': [0.0, 0.0, 0.1]}
    return {
        'name': 'test_leave_out', 'time_step': 0.001, 'duration': 1.0,
        'gravity': [0.0, 0.0, 0.0],
        'collision': {'budget_mode': 'tests', 'test_budget': 100000,
                      'pairs': [['soft', 'wall']]},
        'objects': [
            blob('soft', (0.0, 0.0, 0.0), seed=4),
            {'name': 'wall', 'kind': 'static',
             'shape': {'type': 'box', 'extents': [0.02, 0.2, 0.2], 'resolution': 0.04},
             'pose': {'position': [1.0, 0.0, 0.0]}, 'coarse': {'target_faces': 60},
             'sphere_tree': {**FAST_TREE, 'depth': 2}},
            ball]}


def write_scene(folder: Path, mapping) -> Path:
    """Write a scene mapping as ``<folder>/<name>.yaml`` and return the path."""
    path = Path(folder) / f'{mapping["name"]}.yaml'
    path.write_text(yaml.safe_dump(mapping, sort_keys=False))
    return path


def diagnostics_values(message, name):
    """Return the key/value dict of the status called ``name`` in a DiagnosticArray, or None."""
    for status in message.status:
        if status.name == name:
            return {pair.key: pair.value for pair in status.values}
    return None


def latest_diagnostics_values(recorder, name):
    """Return the values of the newest status ``name`` a diagnostics Recorder holds ({})."""
    for message in reversed(recorder.messages):
        values = diagnostics_values(message, name)
        if values is not None:
            return values
    return {}


def spin_until_diagnostics(ros, recorder, names, sim_time_s, timeout_s=60.0):
    """Spin until the newest status of every name in ``names`` reports ``sim_time_s`` or later.

    A fixed listening time is not enough: DDS matches each writer with a reader on its own,
    and a lost discovery packet can hold one topic (/diagnostics) back by seconds while the
    others flow (a fresh-clone CI run heard no physics diagnostics in the 0.9 s its lockstep
    run lasted). Returns the newest values of each name, in order; fails the test on timeout.
    """
    def reported():
        return all(float(latest_diagnostics_values(recorder, name).get('sim_time_s', -1.0))
                   >= sim_time_s - 1e-9 for name in names)

    assert ros.spin_until(reported, timeout_s), (
        f'no diagnostics of {names} at sim time {sim_time_s} s within {timeout_s} s: '
        f'{[latest_diagnostics_values(recorder, name) for name in names]}')
    return [latest_diagnostics_values(recorder, name) for name in names]


class Recorder:
    """Collects messages of one subscription (a callable for ``create_subscription``)."""

    def __init__(self):
        self.messages = []
        self.times = []

    def __call__(self, message):
        """Store ``message`` with its arrival time (monotonic seconds)."""
        self.messages.append(message)
        self.times.append(time.monotonic())

    @property
    def last(self):
        """Return the newest message, or None."""
        return self.messages[-1] if self.messages else None

    def __len__(self):
        """Return how many messages arrived."""
        return len(self.messages)


def set_remote_parameters(ros, client_node, target: str, parameters, timeout_sec=10.0):
    """Set ``parameters`` on node ``target`` through its parameter service; return the results.

    ros: the test's RosHarness (spun while waiting). Each result has ``successful`` and
    ``reason``.
    """
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(client_node, target)
    assert client.wait_for_services(timeout_sec=timeout_sec), f'no parameter service on {target}'
    future = client.set_parameters(list(parameters))
    assert ros.spin_until(future.done, timeout_sec=timeout_sec), 'set_parameters timed out'
    return list(future.result().results)


def start_physics(ros, scene_path, cache_dir, **parameters):
    """Create a PhysicsNode on the harness's context with ``parameters`` and add it."""
    from dftc_ros.nodes.physics_node import PhysicsNode
    from rclpy.parameter import Parameter

    values = {'scene': str(scene_path), 'cache_dir': cache_dir, **parameters}
    node = PhysicsNode(context=ros.context,
                       parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
    return ros.add(node)


def start_collision(ros, scene_path, cache_dir, **parameters):
    """Create a CollisionNode on the harness's context with ``parameters`` and add it."""
    from dftc_ros.nodes.collision_node import CollisionNode
    from rclpy.parameter import Parameter

    values = {'scene': str(scene_path), 'cache_dir': cache_dir, **parameters}
    node = CollisionNode(context=ros.context,
                         parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
    return ros.add(node)
