"""The physics node: steps every object of a scene and publishes what it looks like.

Per physics step (the scene's ``time_step``) it applies the newest contact forces it received
(unless they answer a state older than ``stale_force_age``), steps the coarse FEM of every
deformable object and the rigid bodies, moves kinematic objects (``pose_command`` or their
scripted motion), then publishes per object (relative names, see :mod:`dftc_ros.nodes.topics`):
``coarse_state`` (what the collision node consumes), ``dense_points`` (only while someone
subscribes, unless ``publish_dense`` says otherwise; no dense steering otherwise) and ``pose``
(while subscribed), plus ``/clock``. The dense topology goes out once, latched, on ``mesh``.

Modes (parameter ``mode``):

* ``free_running``: the node steps at ``real_time_factor`` times real time (0: as fast as it
  can) and applies the newest forces it has; the collision node answers at its own pace.
* ``lockstep``: after publishing state k the node waits for the collision answer of state k
  for every object whose forces it applies (bounded by ``lockstep_timeout``), then steps.
  Before the first step it waits until a collision node is connected. With the collision
  node's ``tests`` budget the run is deterministic.

Everything it leaves out is counted in ``/diagnostics`` (``fem_steps``, ``dense_updates``,
``dense_published``, ``states_published``...); bad input messages are dropped with a logged
reason and counted, never fatal.
"""

from collections import OrderedDict
import copy
import math
import sys
import time
from typing import Dict, List, Optional

from dftc_ros.core.world import PhysicsWorld, plan_scene, prepare_scene
from dftc_ros.nodes import conversions as conv
from dftc_ros.nodes import qos
from dftc_ros.nodes import topics
from dftc_ros.nodes.node_support import call_guarded, check_frame_id, finite_statistics
from dftc_ros.nodes.node_support import InputGuard, start_or_destroy
from dftc_ros.nodes.node_support import load_node_scene
from dftc_ros.nodes.node_support import make_cache, run_executable, take_pending
from dftc_ros.nodes.node_support import seconds_to_nanoseconds, Timings
from dftc_ros.nodes.parameters import CACHE_DIR, declare_parameters, DIAGNOSTICS_PERIOD
from dftc_ros.nodes.parameters import ParameterSpec, SCENE
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
import numpy as np
import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from shape_msgs.msg import Mesh
from visualization_msgs.msg import Marker

MODES = ('free_running', 'lockstep')
DENSE_POLICIES = ('auto', 'always', 'never')

#: Bounds of the tick timer's period when it only watches for lockstep timeouts (seconds,
#: wall): lockstep_timeout / 20 within them. The steps themselves start from the answers.
LOCKSTEP_WATCH_PERIOD_S = (0.002, 0.05)

PHYSICS_PARAMETERS = (
    SCENE,
    ParameterSpec(
        'mode', 'free_running',
        'free_running: step at real_time_factor, apply the newest forces; lockstep: wait for '
        'the collision answer of state k before computing state k+1', choices=MODES),
    ParameterSpec(
        'real_time_factor', 1.0,
        'Simulated seconds per wall-clock second; 0 steps as fast as possible (in lockstep a '
        'positive value caps the speed)', minimum=0.0, maximum=1000.0),
    ParameterSpec(
        'lockstep_timeout', 1.0,
        'Lockstep: longest wall-clock wait for the collision answer of a state before '
        'stepping without it (counted as a timeout)', unit='s', minimum=1e-3, maximum=600.0),
    ParameterSpec(
        'stale_force_age', 0.02,
        'Contact forces that answer a state older than this (simulated time) are not '
        'applied; they are counted and logged', unit='s', minimum=0.0, maximum=1000.0),
    ParameterSpec(
        'publish_dense', 'auto',
        'auto: steer and publish <object>/dense_points only while it has subscribers; '
        'always; never', choices=DENSE_POLICIES),
    ParameterSpec(
        'marker_period', 0.05,
        'Wall-clock time between two <object>/surface_marker messages (RViz view of the '
        'coarse surface), sent only while someone subscribes', unit='s', minimum=1e-3,
        maximum=3600.0),
    ParameterSpec(
        'frame_id', 'world',
        'Frame of every published cloud and pose; pose commands must be in it too',
        constraints='letters, digits, _ . / -; not empty'),
    CACHE_DIR,
    DIAGNOSTICS_PERIOD,
    ParameterSpec(
        'statistics_window', 1000,
        'Latency and step-time percentiles in /diagnostics cover this many recent cycles',
        minimum=10, maximum=1000000, read_only=True),
)


class _ObjectIO:
    """Publishers, subscriptions and counters of one object (scene order ``index``)."""

    def __init__(self, index: int, name: str, dynamics: str, has_tree: bool):
        self.index = index
        self.name = name
        self.dynamics = dynamics
        self.has_tree = has_tree
        self.applies_forces = has_tree and dynamics in ('fem', 'rigid')
        self.state_pub = None
        self.dense_pub = None
        self.mesh_pub = None
        self.pose_pub = None
        self.marker_pub = None
        self.marker_sent_at = -math.inf
        self.surface_faces: Optional[np.ndarray] = None
        self.force_sub = None
        self.command_sub = None
        self.dense_buffer: Optional[np.ndarray] = None
        self.vertex_count = 0
        self.force_stamp_ns: Optional[int] = None
        self.forces: Optional[np.ndarray] = None
        self.counts = {'states_published': 0, 'dense_published': 0, 'poses_published': 0,
                       'forces_received': 0, 'forces_applied': 0, 'stale_forces': 0,
                       'commands_received': 0, 'markers_published': 0}


class PhysicsNode(Node):
    """The physics half of the loop as a ROS 2 node (see the module docstring).

    Keyword arguments go to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``,
    ``namespace``...). Construction loads and prepares the scene, warms the kernels up and
    logs ``ready``; it raises :class:`DftcError` (or ParameterError) on a bad scene or
    parameter.
    """

    def __init__(self, node_name: str = 'physics_node', **kwargs):
        super().__init__(node_name, **kwargs)
        start_or_destroy(self, self._start)

    def _start(self) -> None:
        started = time.perf_counter()
        self.guard = InputGuard(self.get_logger())
        self.params = declare_parameters(self, PHYSICS_PARAMETERS, (check_frame_id,),
                                         self._on_parameters)
        self.scene = load_node_scene(self.params['scene'])
        self.plan = plan_scene(self.scene)
        log = self.get_logger()
        log.info(f'scene {self.scene.name} ({self.scene.path}): {len(self.scene.objects)} '
                 f'objects, time step {self.scene.time_step:g} s')
        for line in self.plan.describe():
            log.info(f'plan: {line}')
        prepared = prepare_scene(self.scene, make_cache(self.params['cache_dir']),
                                 _without_trees(self.plan))
        loaded = time.perf_counter()
        self.world = PhysicsWorld(self.scene, prepared, self.plan)
        built = time.perf_counter()
        for warning in getattr(self.world, 'warnings', ()):
            log.warning(warning)
        self._dt_ns = seconds_to_nanoseconds(self.scene.time_step)
        self.objects: List[_ObjectIO] = []
        for p in self.plan.objects:
            self.objects.append(_ObjectIO(p.index, p.name, p.dynamics, p.sphere_tree))
        self._awaited = [o for o in self.objects if o.applies_forces]
        self.counters = {'steps': 0, 'lockstep_timeouts': 0,
                         'behind_real_time': 0, 'publish_errors': 0}
        self.latency = Timings(self.params['statistics_window'])
        self.step_wall = Timings(self.params['statistics_window'])
        self._published_at: 'OrderedDict[int, float]' = OrderedDict()
        self._answers: Dict[int, int] = {}
        self._awaiting_since: Optional[float] = None
        self._state_out = False
        self._stamp_ns = 0
        self._started_wall: Optional[float] = None
        self._started_sim = 0.0
        self._tick_timer = None
        self._diagnostics_timer = None
        self._warm_up(prepared)
        warmed = time.perf_counter()
        self._create_endpoints(prepared)
        self._publish_topology(prepared)
        for p in prepared:
            stages = ', '.join(f'{stage} {result.seconds:.2f} s'
                               + (' (cache)' if result.cache_hit else '')
                               for stage, result in p.stages.items())
            log.info(f'loaded {p.name}: {p.dense.vertices.shape[0]} dense vertices, '
                     f'{p.coarse.vertices.shape[0]} coarse vertices, '
                     f'{p.coarse.tets.shape[0]} tets; {stages}')
        self._reset_pacing()
        self._restart_timers()
        if self.params['mode'] == 'free_running' or not self._awaited:
            self._publish_state()
        log.info(f'ready: {self.params["mode"]} at real_time_factor '
                 f'{self.params["real_time_factor"]:g}; preparation {loaded - started:.2f} s, '
                 f'model set-up {built - loaded:.2f} s, warm-up {warmed - built:.2f} s, '
                 f'total {time.perf_counter() - started:.2f} s')

    # --- set-up ---------------------------------------------------------------------------

    def _warm_up(self, prepared) -> None:
        """Compile the stepping and steering kernels on a throwaway copy of the world.

        The steering kernels are compiled on a few dense vertices: binding a whole dense mesh
        waits until someone subscribes to it.
        """
        from dftc_ros.core.coarse import steering

        scratch = copy.deepcopy(self.world)
        scratch.step()
        done = set()
        for o in self.objects:
            method = getattr(self.scene.objects[o.index], 'steering', 'rigid_links')
            if o.dynamics != 'fem' or method in done:
                continue
            done.add(method)
            prep = prepared[o.index]
            sample = prep.dense.vertices[:min(8, prep.dense.vertices.shape[0])]
            positions = scratch.coarse_positions(o.index)
            if method == 'barycentric':
                embedding = steering.bind_barycentric(sample, prep.coarse.vertices,
                                                      prep.coarse.tets)
                steering.steer_embedded(embedding, positions)
            else:
                links = steering.bind_rigid_links(sample, prep.coarse.vertices,
                                                  prep.coarse.surface_vertices,
                                                  source=prep.name)
                steering.steer_rigid_links(links, positions)

    def _create_endpoints(self, prepared) -> None:
        for o in self.objects:
            name = o.name
            o.state_pub = self.create_publisher(
                PointCloud2, topics.object_topic(name, topics.COARSE_STATE), qos.state_qos())
            o.dense_pub = self.create_publisher(
                PointCloud2, topics.object_topic(name, topics.DENSE_POINTS),
                qos.dense_cloud_qos())
            o.mesh_pub = self.create_publisher(
                Mesh, topics.object_topic(name, topics.MESH), qos.topology_qos())
            o.pose_pub = self.create_publisher(
                PoseStamped, topics.object_topic(name, topics.POSE), qos.state_qos())
            o.marker_pub = self.create_publisher(
                Marker, topics.object_topic(name, topics.SURFACE_MARKER), qos.markers_qos())
            o.surface_faces = np.ascontiguousarray(prepared[o.index].coarse.surface_faces)
            o.dense_buffer = np.empty_like(prepared[o.index].dense.vertices)
            o.vertex_count = int(prepared[o.index].coarse.vertices.shape[0])
            if o.applies_forces:
                o.force_sub = self.create_subscription(
                    PointCloud2, topics.object_topic(name, topics.CONTACT_FORCES),
                    lambda message, o=o: self._guarded(self._on_forces, message, o),
                    qos.state_qos())
            if o.dynamics == 'kinematic':
                o.command_sub = self.create_subscription(
                    PoseStamped, topics.object_topic(name, topics.POSE_COMMAND),
                    lambda message, o=o: self._guarded(self._on_command, message, o),
                    qos.command_qos(), qos_overriding_options=qos.overridable())
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, qos.clock_qos())
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                     qos.diagnostics_qos())

    def _publish_topology(self, prepared) -> None:
        """Send each object's dense topology once on its latched ``mesh`` topic."""
        for o in self.objects:
            dense = prepared[o.index].dense
            o.mesh_pub.publish(conv.mesh_topology(dense.vertices, dense.faces,
                                                  topic=o.mesh_pub.topic_name))

    # --- parameters -----------------------------------------------------------------------

    def _on_parameters(self, changed, values) -> None:
        if {'mode', 'real_time_factor', 'diagnostics_period', 'lockstep_timeout'} & set(changed):
            self._reset_pacing()
            self._restart_timers()
            self.get_logger().info(
                'now ' + ', '.join(f'{k} = {v!r}' for k, v in sorted(changed.items())))
        if changed.get('mode') == 'lockstep' and self._state_out:
            self._awaiting_since = time.monotonic()  # the current state awaits its answer

    def _restart_timers(self) -> None:
        for timer in (self._tick_timer, self._diagnostics_timer):
            if timer is not None:
                self.destroy_timer(timer)
        rate = self.params['real_time_factor']
        if rate > 0.0:
            period = max(self.scene.time_step / rate, 1e-5)
        elif self.params['mode'] == 'lockstep' and self._awaited:
            low, high = LOCKSTEP_WATCH_PERIOD_S  # steps start from the answer callbacks
            period = min(max(self.params['lockstep_timeout'] / 20.0, low), high)
        else:
            period = 0.0  # as fast as possible: a timer that is always ready
        self._tick_timer = self.create_timer(period, lambda: self._guarded(self._advance))
        self._diagnostics_timer = self.create_timer(
            self.params['diagnostics_period'], lambda: self._guarded(self.publish_diagnostics))

    def _reset_pacing(self) -> None:
        self._pace_wall = time.monotonic()
        self._pace_sim = self.world.time

    # --- callbacks --------------------------------------------------------------------------

    def _guarded(self, callback, *args) -> None:
        call_guarded(self, self.guard, callback, *args)

    def _on_forces(self, message: PointCloud2, o: _ObjectIO) -> None:
        stamp = self._store_forces(message, o)
        if stamp is None:
            return
        # The answers for the other objects were sent together: take them now.
        for other in self._awaited:
            while other.force_stamp_ns != stamp:
                pending = take_pending(other.force_sub)
                if pending is None or self._store_forces(pending, other) is None:
                    break
        if self._answered(stamp) and self.params['mode'] == 'lockstep' and (
                stamp == self._stamp_ns):
            self._advance()

    def _store_forces(self, message: PointCloud2, o: _ObjectIO) -> Optional[int]:
        """Check and keep one answer; return its stamp (ns), or None when it was dropped."""
        topic = o.force_sub.topic_name
        try:
            stamp = conv.time_to_nanoseconds(message.header.stamp, topic)
            _, forces = conv.cloud_to_forces(message, topic, expected_count=o.vertex_count)
        except conv.MessageError as error:
            self.guard.drop(topic, str(error))
            return None
        if stamp > self._stamp_ns:
            self.guard.drop(topic, f'answers a state at {stamp * 1e-9:.6f} s, later than the '
                            f'current sim time {self._stamp_ns * 1e-9:.6f} s')
            return None
        if o.force_stamp_ns is not None and stamp < o.force_stamp_ns:
            self.guard.drop(topic, f'older ({stamp * 1e-9:.6f} s) than the forces already held '
                            f'({o.force_stamp_ns * 1e-9:.6f} s)')
            return None
        o.counts['forces_received'] += 1
        repeated = stamp == o.force_stamp_ns
        o.force_stamp_ns = stamp
        o.forces = forces
        if not repeated:
            answered = self._answers.get(stamp, 0) + 1
            self._answers[stamp] = answered
            if answered == len(self._awaited):
                published = self._published_at.get(stamp)
                if published is not None:
                    self.latency.add(time.monotonic() - published)
                self._answers = {s: n for s, n in self._answers.items() if s > stamp}
        return stamp

    def _on_command(self, message: PoseStamped, o: _ObjectIO) -> None:
        topic = o.command_sub.topic_name
        try:
            position, orientation = conv.pose_to_arrays(
                message, topic, expected_frame=self.params['frame_id'])
            stamp = conv.time_to_nanoseconds(message.header.stamp, topic)
            if np.abs(position).max() > 1e4:
                raise conv.MessageError(topic, 'pose.position', 'outside the scene bounds',
                                        position.tolist(), '|coordinate| <= 1e4 m')
        except conv.MessageError as error:
            self.guard.drop(topic, str(error))
            return
        self.world.command_pose(o.index, position, orientation,
                                stamp * 1e-9 if stamp > 0 else None)
        o.counts['commands_received'] += 1

    # --- stepping -------------------------------------------------------------------------

    def collision_connected(self) -> bool:
        """Whether every object whose forces are applied has a collision node on both topics."""
        return all(o.state_pub.get_subscription_count() > 0
                   and o.force_sub.get_publisher_count() > 0 for o in self._awaited)

    def _advance(self) -> None:
        """Step once if the mode allows it now (called by the tick timer and by answers)."""
        now = time.monotonic()
        if self.params['mode'] == 'lockstep' and self._awaited:
            if not self._state_out:
                if not self.collision_connected():
                    self.get_logger().info(
                        'lockstep: waiting for a collision node on '
                        + ', '.join(o.state_pub.topic_name for o in self._awaited),
                        throttle_duration_sec=5.0)
                    return
                self._publish_state()  # state k goes out once its answerer is there
                return
            if not self._answered(self._stamp_ns):
                if now - self._awaiting_since < self.params['lockstep_timeout']:
                    return
                self.counters['lockstep_timeouts'] += 1
                self.get_logger().warning(
                    f'lockstep: no collision answer for the state at '
                    f'{self._stamp_ns * 1e-9:.6f} s within {self.params["lockstep_timeout"]:g}'
                    ' s; stepping with the newest forces held', throttle_duration_sec=2.0)
        rate = self.params['real_time_factor']
        if rate > 0.0:
            ahead = (self.world.time - self._pace_sim) - (now - self._pace_wall) * rate
            if ahead > 1e-9:
                return
            if ahead < -0.1 * rate:  # more than 0.1 s (wall) behind: stop trying to catch up
                self.counters['behind_real_time'] += 1
                self.get_logger().warning(
                    f'simulation is slower than real_time_factor {rate:g}: each step takes '
                    f'longer than {self.scene.time_step * 1e3 / rate:.3g} ms of wall time; '
                    'it goes on as fast as it can (the measured factor is in /diagnostics)',
                    throttle_duration_sec=10.0)
                self._reset_pacing()
        self._step()

    def _answered(self, stamp_ns: int) -> bool:
        return all(o.force_stamp_ns == stamp_ns for o in self._awaited)

    def _forces_for_step(self) -> List[Optional[np.ndarray]]:
        limit = seconds_to_nanoseconds(self.params['stale_force_age'])
        forces: List[Optional[np.ndarray]] = [None] * len(self.objects)
        for o in self._awaited:
            if o.forces is None:
                continue
            if self._stamp_ns - o.force_stamp_ns > limit:
                o.counts['stale_forces'] += 1
                self.get_logger().warning(
                    f'{o.name}: contact forces answer the state at {o.force_stamp_ns * 1e-9:.6f}'
                    f' s, {(self._stamp_ns - o.force_stamp_ns) * 1e-9:.6f} s old (limit '
                    f'stale_force_age {self.params["stale_force_age"]:g} s): not applied',
                    throttle_duration_sec=2.0)
                continue
            o.counts['forces_applied'] += 1
            forces[o.index] = o.forces
        return forces

    def _step(self) -> None:
        started = time.perf_counter()
        report = self.world.step(self._forces_for_step())
        for event in report.events:
            self.get_logger().warning(f'step {report.step}: {event}',
                                      throttle_duration_sec=1.0)
        self.counters['steps'] += 1
        self._stamp_ns = self.world.step_index * self._dt_ns
        self._state_out = False
        self._publish_state()
        self.step_wall.add(time.perf_counter() - started)

    def _publish_state(self) -> None:
        """Publish the current state (``coarse_state``, dense, pose, ``/clock``)."""
        now = time.monotonic()
        if self._started_wall is None:
            self._started_wall = now
            self._started_sim = self.world.time
        stamp = self._stamp_ns
        header = conv.make_header(self.params['frame_id'], stamp)
        try:
            self.clock_pub.publish(conv.clock_message(stamp))
            for o in self.objects:
                self._publish_object(o, header)
        except conv.MessageError as error:  # a non-finite state is refused, never sent
            self.counters['publish_errors'] += 1
            self.get_logger().error(f'not published: {error}', throttle_duration_sec=1.0)
        self._published_at[stamp] = now
        while len(self._published_at) > 4000:
            self._published_at.popitem(last=False)
        self._state_out = True
        self._awaiting_since = now

    def _publish_object(self, o: _ObjectIO, header) -> None:
        world = self.world
        if o.state_pub.get_subscription_count() > 0:
            o.state_pub.publish(conv.state_to_cloud(
                world.coarse_positions(o.index), world.coarse_velocities(o.index), header,
                topic=o.state_pub.topic_name))
            o.counts['states_published'] += 1
        policy = self.params['publish_dense']
        if policy == 'always' or (policy == 'auto' and o.dense_pub.get_subscription_count()):
            vertices = world.dense_vertices(o.index, o.dense_buffer)
            o.dense_pub.publish(conv.points_to_cloud(vertices, header,
                                                     topic=o.dense_pub.topic_name))
            o.counts['dense_published'] += 1
        if o.marker_pub.get_subscription_count() > 0:
            now = time.monotonic()
            if now - o.marker_sent_at >= self.params['marker_period']:
                o.marker_pub.publish(conv.surface_marker(
                    header, o.name, world.coarse_positions(o.index), o.surface_faces,
                    conv.SURFACE_COLOURS[o.index % len(conv.SURFACE_COLOURS)],
                    topic=o.marker_pub.topic_name))
                o.marker_sent_at = now
                o.counts['markers_published'] += 1
        if o.pose_pub.get_subscription_count() > 0:
            position, orientation = world.object_pose(o.index)
            o.pose_pub.publish(conv.arrays_to_pose(position, orientation, header,
                                                   topic=o.pose_pub.topic_name))
            o.counts['poses_published'] += 1

    # --- diagnostics ------------------------------------------------------------------------

    def statistics(self) -> Dict[str, object]:
        """Return the node-wide statistics published on ``/diagnostics``."""
        now = time.monotonic()
        values: Dict[str, object] = {
            'mode': self.params['mode'], 'sim_time_s': self.world.time,
            'step': self.world.step_index}
        if self._started_wall is not None and now > self._started_wall:
            values['real_time_factor'] = ((self.world.time - self._started_sim)
                                          / (now - self._started_wall))
        values.update(self.counters)
        values['dropped_messages'] = self.guard.total
        values['internal_errors'] = self.guard.internal_errors
        values.update(self.latency.summary('state_to_forces'))
        values['state_to_forces_samples'] = self.latency.count
        values.update(self.step_wall.summary('step'))
        return values

    def object_statistics(self, o: _ObjectIO) -> Dict[str, object]:
        """Return one object's counters (what ran and what was left out)."""
        c = self.world.counters
        i = o.index
        values: Dict[str, object] = {
            'dynamics': o.dynamics, 'sphere_tree': o.has_tree,
            'fem_steps': c.fem_steps[i], 'rigid_steps': c.rigid_steps[i],
            'pose_updates': c.pose_updates[i], 'dense_updates': c.dense_updates[i],
            'substeps': c.substeps[i], 'refused_steps': c.refused_steps[i],
            'adapted_steps': c.adapted_steps[i], 'blowups': c.blowups[i]}
        values.update(o.counts)
        for sub in (o.force_sub, o.command_sub):
            if sub is not None:
                values[f'dropped {sub.topic_name}'] = self.guard.dropped.get(sub.topic_name, 0)
        return values

    def publish_diagnostics(self) -> None:
        """Publish one DiagnosticArray: the node, then one status per object."""
        header = conv.make_header(self.params['frame_id'], self._stamp_ns)
        statuses = [conv.diagnostic_status(
            'dftc physics', finite_statistics(self.statistics()),
            level=1 if self.counters['lockstep_timeouts'] or self.guard.total else 0,
            message=f'{self.params["mode"]} at sim time {self.world.time:.3f} s',
            hardware_id=self.get_fully_qualified_name())]
        for o in self.objects:
            statuses.append(conv.diagnostic_status(
                f'dftc physics: {o.name}', finite_statistics(self.object_statistics(o)),
                message=o.dynamics, hardware_id=o.name))
        self.diagnostics_pub.publish(conv.diagnostic_array(header, statuses))


def parameters_file() -> str:
    """Return the text of ``config/physics_node_params.yaml`` (every parameter documented)."""
    from dftc_ros.nodes.parameters import specs_to_yaml

    return ('# Parameters of physics_node (also read by the simulation executable):\n'
            '#   physics_node --ros-args --params-file config/physics_node_params.yaml\n'
            '# Generated by dftc_ros.nodes.physics_node.parameters_file(); a test keeps it in '
            'sync.\n' + specs_to_yaml('physics_node', PHYSICS_PARAMETERS))


def _without_trees(plan):
    """Return ``plan`` with no sphere trees: the physics node never traverses them."""
    from dataclasses import replace

    return replace(plan, objects=tuple(replace(p, sphere_tree=False) for p in plan.objects))


def main(args=None) -> int:
    """Run the physics node until Ctrl-C or shutdown (``physics_node`` executable)."""
    return run_executable('physics_node', PhysicsNode, rclpy.spin,
                          lambda node: node.destroy_node(), args)


if __name__ == '__main__':
    sys.exit(main())
