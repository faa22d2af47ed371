"""What the physics node publishes per step and per diagnostics period, and its endpoints.

Mixed into :class:`~dftc_ros.nodes.physics_node.PhysicsNode`: the publishers and
subscriptions of every object (:class:`ObjectIO`), the latched dense topology, the per-step
state (``/clock``, ``scene_state`` for the collision node, ``<object>/coarse_state`` only
while someone subscribes) and ``/diagnostics`` (the node, then one status per object). The
rate-limited listener topics are in :mod:`dftc_ros.nodes.physics_listeners`.
"""

import time
from typing import Dict, List, Optional

from dftc_ros.nodes import codec
from dftc_ros.nodes import conversions as conv
from dftc_ros.nodes import qos
from dftc_ros.nodes import topics
from dftc_ros.nodes.node_support import finite_statistics, ListenerCache, PeriodChanges
from dftc_ros.nodes.node_support import status_reasons
from dftc_ros.nodes.scene_messages import MAX_SHARDS, SceneForcesReader, SceneStateWriter
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
import numpy as np
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from shape_msgs.msg import Mesh
from visualization_msgs.msg import Marker


class ObjectIO:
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
        self.surface_faces: Optional[np.ndarray] = None
        self.command_sub = None
        self.command_topic = ''
        self.dense_buffer: Optional[np.ndarray] = None
        self.dense_writer: Optional[codec.CloudWriter] = None
        self.state_writer: Optional[codec.CloudWriter] = None
        self.vertex_count = 0
        #: stamps (ns) of the state last sent on each rate-limited topic
        self.sent = {'dense': -1, 'pose': -1, 'marker': -1}
        self.counts = {'states_published': 0, 'dense_published': 0, 'poses_published': 0,
                       'forces_received': 0, 'forces_applied': 0, 'stale_forces': 0,
                       'commands_received': 0, 'markers_published': 0}


class StatePublishing:
    """Endpoints, state and diagnostics of the physics node (a mixin of it)."""

    def _create_endpoints(self, prepared) -> None:
        watch = PublisherEventCallbacks(
            matched=lambda info: self._guarded(self._on_listeners_changed))
        for o in self.objects:
            name = o.name
            o.state_pub = self.create_publisher(
                PointCloud2, topics.object_topic(name, topics.COARSE_STATE), qos.state_qos())
            o.dense_pub = self.create_publisher(
                PointCloud2, topics.object_topic(name, topics.DENSE_POINTS),
                qos.dense_cloud_qos(), event_callbacks=watch)
            o.mesh_pub = self.create_publisher(
                Mesh, topics.object_topic(name, topics.MESH), qos.topology_qos())
            o.pose_pub = self.create_publisher(
                PoseStamped, topics.object_topic(name, topics.POSE), qos.state_qos(),
                event_callbacks=watch)
            o.marker_pub = self.create_publisher(
                Marker, topics.object_topic(name, topics.SURFACE_MARKER), qos.markers_qos(),
                event_callbacks=watch)
            o.surface_faces = np.ascontiguousarray(prepared[o.index].coarse.surface_faces)
            o.dense_buffer = np.empty_like(prepared[o.index].dense.vertices)
            o.vertex_count = int(prepared[o.index].coarse.vertices.shape[0])
            if o.dynamics == 'kinematic':
                o.command_sub = self.create_subscription(
                    PoseStamped, topics.object_topic(name, topics.POSE_COMMAND),
                    lambda message, o=o: self._guarded(self._on_command, message, o),
                    qos.command_qos(), qos_overriding_options=qos.overridable(), raw=True)
                o.command_topic = o.command_sub.topic_name  # (asking rcl costs ~3 us)
        self.scene_state_pub = None
        self.forces_sub = None
        self._forces_reader = None
        if self.rows.indices:
            self.scene_state_pub = self.create_publisher(
                PointCloud2, topics.SCENE_STATE, qos.loop_qos(),
                event_callbacks=PublisherEventCallbacks(
                    matched=lambda info: self._guarded(self._on_connection_changed)))
        if self._awaited and not self._direct:
            # Several collision shards publish on one topic: the reader keeps one sample per
            # shard (the writers share one keyless instance, so depth 1 would let one shard's
            # answer overwrite another's before it is taken). The newest of each wins below.
            answers = qos.loop_qos()
            answers.depth = MAX_SHARDS
            self.forces_sub = self.create_subscription(
                PointCloud2, topics.SCENE_FORCES, lambda data: self._guarded(self._on_forces,
                                                                             data),
                answers, raw=True,
                event_callbacks=SubscriptionEventCallbacks(
                    matched=lambda info: self._guarded(self._on_connection_changed)))
            self._forces_reader = SceneForcesReader(self.rows, self.forces_sub.topic_name)
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, qos.clock_qos())
        # /clock and each coarse_state go out only while someone subscribes (rcl asked every
        # LISTENER_REFRESH_S): a publication nobody reads still costs ~10 us a step
        self._coarse_listeners = ListenerCache([self.clock_pub]
                                               + [o.state_pub for o in self.objects])
        # in simulation only a logger reads scene_state: ask rcl for it every 50 ms only;
        # over topics the collision node reads it: it is sent from its first match on
        self._scene_state_listeners = ListenerCache([self.scene_state_pub],
                                                    ask_while_absent=not self._direct)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                     qos.diagnostics_qos())
        # counters at the last diagnostics report, node-wide and per object: a status is
        # judged on what happened since then
        self._period = PeriodChanges()
        self._object_periods = {o.index: PeriodChanges() for o in self.objects}

    def _publish_topology(self, prepared) -> None:
        """Send each object's dense topology once on its latched ``mesh`` topic."""
        for o in self.objects:
            dense = prepared[o.index].dense
            o.mesh_pub.publish(conv.mesh_topology(dense.vertices, dense.faces,
                                                  topic=o.mesh_pub.topic_name))

    def _publish_state(self) -> None:
        """Publish the current state (``/clock``, ``scene_state``, ``coarse_state``)."""
        now = time.monotonic()
        if self._started_wall is None:
            self._started_wall = now
            self._started_sim = self.world.time
        stamp = self._stamp_ns
        world = self.world
        clock_wanted, *coarse_wanted = self._coarse_listeners.wanted()
        try:
            # scene_state first: the collision node's answer closes the loop (the clock and
            # the per-object topics follow while it works on it)
            try:
                if self.scene_state_pub is not None and (
                        self._scene_state_listeners.wanted()[0]):
                    writer = self._state_writer
                    if writer is None or writer.frame_id != self.params['frame_id']:
                        writer = self._state_writer = SceneStateWriter(
                            self.rows, self.params['frame_id'], self.scene_state_pub.topic_name)
                    bodies = world.bodies
                    self._state_bytes = (stamp, writer.serialize(
                        stamp, [b.positions for b in bodies], [b.velocities for b in bodies]))
                    self.scene_state_pub.publish(self._state_bytes[1])
            finally:  # the clock goes out even for a state that is refused
                if clock_wanted:
                    self.clock_pub.publish(codec.clock_bytes(stamp))  # serialized: ~5x cheaper
            if True in coarse_wanted:
                self._publish_coarse_states(stamp, coarse_wanted)
        except conv.MessageError as error:  # a non-finite state is refused, never sent
            self.counters['publish_errors'] += 1
            self.get_logger().error(f'not published: {error}', throttle_duration_sec=1.0)
        self._published_at[stamp] = now
        if len(self._published_at) > 4000:
            self._published_at.popitem(last=False)
        self._state_out = True
        self._awaiting_since = now
        if self._local is None and self.params['mode'] == 'lockstep':
            self._arm_watchdog()

    def _publish_coarse_states(self, stamp: int, wanted) -> None:
        """Send ``<object>/coarse_state`` of each object whose ``wanted`` is True."""
        world = self.world
        for o, wanted in zip(self.objects, wanted):
            if not wanted:
                continue
            writer = o.state_writer
            if writer is None or writer.frame_id != self.params['frame_id']:
                writer = o.state_writer = codec.CloudWriter(
                    codec.STATE_LAYOUT, o.vertex_count, self.params['frame_id'],
                    o.state_pub.topic_name)
            writer.floats[:, 0:3] = world.coarse_positions(o.index)
            writer.floats[:, 3:6] = world.coarse_velocities(o.index)
            o.state_pub.publish(writer.serialize(stamp))
            o.counts['states_published'] += 1

    def statistics(self) -> Dict[str, object]:
        """Return the node-wide statistics published on ``/diagnostics``."""
        now = time.monotonic()
        values: Dict[str, object] = {
            'mode': self.params['mode'], 'sim_time_s': self.world.time,
            'step': self.world.step_index,
            # the steady clock read with `step`: rates over two samples need no receive time
            'wall_s': now}
        if self._started_wall is not None and now > self._started_wall:
            values['real_time_factor'] = ((self.world.time - self._started_sim)
                                          / (now - self._started_wall))
        values.update(self.counters)
        if self._awaited and self.counters['steps']:
            values['fresh_force_fraction'] = (self.counters['steps_with_forces']
                                              / self.counters['steps'])
        values['direct'] = self._local is not None
        values['collision_lost_now'] = self._lost
        values['collision_shards'] = self._shard_count
        values['collision_shards_lost_now'] = len(self._lost_shards)
        if self._force_stamp_ns is not None:
            values['forces_age_steps'] = (self._stamp_ns - self._force_stamp_ns) // self._dt_ns
        values['dropped_messages'] = self.guard.total
        values['internal_errors'] = self.guard.internal_errors
        values.update(self.publisher_watch.statistics())
        values.update(self.latency.summary('state_to_forces'))
        values['state_to_forces_samples'] = self.latency.count
        values.update(self.step_wall.summary('step'))
        values.update(self.world_step_wall.summary('world_step'))
        return values

    def _object_faults(self, o: ObjectIO) -> List[str]:
        """Return what went wrong with one object since the last report (blow-ups, refusals).

        Called once per report: the object's period moves on.
        """
        c = self.world.counters
        grown = self._object_periods[o.index].since_last(
            {'blowups': c.blowups[o.index], 'refused': c.refused_steps[o.index]})
        return status_reasons(grown, {'blowups': '%d blow-ups (state restored)',
                                      'refused': '%d refused steps'})

    def object_statistics(self, o: ObjectIO) -> Dict[str, object]:
        """Return one object's counters (what ran and what was left out)."""
        c = self.world.counters
        i = o.index
        values: Dict[str, object] = {
            'dynamics': o.dynamics, 'sphere_tree': o.has_tree,
            # read with the counts: a per-object rate over two samples needs nothing else
            'sim_time_s': self.world.time, 'wall_s': time.monotonic(),
            'fem_steps': c.fem_steps[i], 'rigid_steps': c.rigid_steps[i],
            'pose_updates': c.pose_updates[i], 'dense_updates': c.dense_updates[i],
            'substeps': c.substeps[i], 'refused_steps': c.refused_steps[i],
            'adapted_steps': c.adapted_steps[i], 'blowups': c.blowups[i]}
        values.update(o.counts)
        values.update(self.contact_statistics(i))  # (physics_springs)
        for sub in (self.forces_sub if o.applies_forces else None, o.command_sub):
            if sub is not None:
                values[f'dropped {sub.topic_name}'] = self.guard.dropped.get(sub.topic_name, 0)
        return values

    def publish_diagnostics(self) -> None:
        """Publish one DiagnosticArray: the node, then one status per object."""
        self.guard.flush()  # drops counted in a throttle period that has ended
        header = conv.make_header(self.params['frame_id'], self._stamp_ns)
        extra = self.publisher_watch.check()
        c = self.counters
        grown = self._period.since_last({
            'timeouts': c['lockstep_timeouts'], 'stale': c['steps_with_stale_forces'],
            'behind': c['behind_real_time'], 'dropped': self.guard.total,
            'publish_errors': c['publish_errors']})
        reasons = (['collision node lost'] if self._lost else []) + status_reasons(grown, {
            'timeouts': '%d lockstep timeouts', 'stale': '%d steps with stale forces',
            'behind': '%d steps behind real time', 'dropped': 'dropped %d messages',
            'publish_errors': '%d publish errors'})
        reasons += [f'{count} publishers on {topic}' for topic, count in extra.items()]
        faults = {o.index: self._object_faults(o) for o in self.objects}
        reasons += [f'{o.name}: blow-ups or refused steps' for o in self.objects
                    if faults[o.index]]
        statuses = [conv.diagnostic_status(
            'dftc physics', finite_statistics(self.statistics()),
            level=1 if reasons else 0,
            message='; '.join([f'{self.params["mode"]} at sim time {self.world.time:.3f} s']
                              + reasons),
            hardware_id=self.get_fully_qualified_name())]
        for o in self.objects:
            statuses.append(conv.diagnostic_status(
                f'dftc physics: {o.name}', finite_statistics(self.object_statistics(o)),
                level=1 if faults[o.index] else 0,
                message='; '.join([o.dynamics] + faults[o.index]), hardware_id=o.name))
        self.diagnostics_pub.publish(conv.diagnostic_array(header, statuses))
