"""The collision node: answers "what touches what, with which forces" within a deadline.

It subscribes to ``scene_state`` (raw CDR bytes: the coarse state of every object that is in
a collision pair, one message per physics step; :mod:`dftc_ros.nodes.scene_messages`) and
answers only the newest state: one that arrives while it is busy supersedes the one waiting
(``states_superseded``; ``steps_unanswered`` counts the physics steps never answered), or
with ``answer_every_state`` each in order (:mod:`~dftc_ros.nodes.collision_states`). Each
answer is one query of :class:`dftc_ros.core.world.CollisionWorld`: sphere update, broad
phase, the time-critical breadth-first traversal under ``deadline`` (or a deterministic test
count, ``budget_mode: tests``) and the penalty response. The forces go back as one
``scene_forces`` message stamped with the state they answer; per object it publishes, only
while someone subscribes, ``contact_forces`` (x y z fx fy fz per coarse vertex), ``wrench``
(net force and torque about the object's centre of mass) and the contact spheres as red
markers on ``spheres`` (at most at ``marker_rate``). Inside the ``simulation`` executable the
physics node calls :meth:`CollisionNode.answer_state` directly instead. Statistics (time
used, interrupted or not, PAIRLIST / COLLISIONLIST sizes, level reached, and the counters of
what was left out) go to ``/diagnostics`` every ``diagnostics_period``.

``deadline``, ``budget_mode`` and ``test_budget`` may change at run time; their defaults are
the scene's ``collision`` section. A bad state message is dropped with a logged reason.
"""

from dataclasses import replace
import math
import sys
import time
from typing import Dict, List, Optional, Tuple

from dftc_ros.core.collision.contact_springs import sprung_contact
from dftc_ros.core.collision.shard_split import scene_shard_pairs
from dftc_ros.core.scene import BUDGET_MODES, TREE_UPDATES
from dftc_ros.core.world import CollisionAnswer, CollisionWorld, plan_scene, prepare_scene
from dftc_ros.nodes import codec
from dftc_ros.nodes import conversions as conv
from dftc_ros.nodes import input_limits as limits
from dftc_ros.nodes import qos
from dftc_ros.nodes import topics
from dftc_ros.nodes.collision_states import ANSWER_EVERY_STATE, StateIntake
from dftc_ros.nodes.fast_spin import spin_with_fast_phases
from dftc_ros.nodes.force_bound import bounded_contact, clamp_vertex_forces
from dftc_ros.nodes.graph_watch import PublisherWatch
from dftc_ros.nodes.node_support import call_guarded, check_frame_id, finite_statistics
from dftc_ros.nodes.node_support import InputGuard, ListenerCache, load_node_scene
from dftc_ros.nodes.node_support import log_preparation_notes, make_cache, PeriodChanges
from dftc_ros.nodes.node_support import run_executable, seconds_to_nanoseconds
from dftc_ros.nodes.node_support import start_or_destroy, status_reasons, Timings
from dftc_ros.nodes.parameters import CACHE_DIR, DEADLINE, declare_parameters
from dftc_ros.nodes.parameters import DIAGNOSTICS_PERIOD, ParameterSpec, SCENE
from dftc_ros.nodes.scene_messages import (CONTACT_SPRINGS, MAX_SHARDS, SceneForcesWriter,
                                           SceneRows)
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

#: Parameters read before the scene is known (start-up only).
STARTUP_PARAMETERS = (
    SCENE,
    CACHE_DIR,
    ParameterSpec(
        'shard', [0, 1],
        "[k, n]: this node answers the pairs of region k of n of the scene's layout "
        '(core/collision/shard_split.py); n collision nodes with k = 0 .. n-1 split the '
        'pairs and the physics node sums their answers', minimum=0, maximum=MAX_SHARDS,
        read_only=True,
        constraints='two integers, 0 <= k < n'),
)


def check_shard(values) -> Optional[str]:
    """Cross-field validator: ``shard`` is ``[k, n]`` with ``0 <= k < n``."""
    shard = values.get('shard')
    if shard is None:
        return None
    if len(shard) != 2 or not 0 <= shard[0] < shard[1] <= MAX_SHARDS:
        return (f"parameter 'shard': {list(shard)!r} is not [k, n] with 0 <= k < n <= "
                f'{MAX_SHARDS}')
    return None


#: Parameters whose defaults come from the scene's ``collision`` section (see
#: :func:`query_parameters`); the values here are those of the shipped default scene.
QUERY_PARAMETERS = (
    replace(DEADLINE, default=0.001),
    ParameterSpec(
        'budget_mode', 'wall',
        "wall: the query stops at 'deadline'; tests: after 'test_budget' sphere tests "
        '(deterministic, for tests and reports)', choices=BUDGET_MODES),
    ParameterSpec(
        'test_budget', 100000, "Sphere tests per query in budget_mode 'tests'",
        minimum=1, maximum=10 ** 12),
    ParameterSpec(
        'tree_update', 'heuristic',
        "How spheres follow the coarse mesh: 'heuristic' (the paper's, Sec. 4.4) or "
        "'conservative' (always covers the deformed surface)", choices=TREE_UPDATES,
        read_only=True),
    ParameterSpec(
        'marker_rate', 20.0,
        'Largest wall-clock rate of <object>/spheres (the contact spheres as RViz markers, '
        'from the newest answer, only while someone subscribes)', unit='Hz', minimum=0.01,
        maximum=10000.0),
    ParameterSpec(
        'frame_id', 'world',
        'Frame of the published forces and markers; incoming states must be in it',
        constraints='letters, digits, _ . / -; not empty'),
    CONTACT_SPRINGS,
    DIAGNOSTICS_PERIOD,
    ANSWER_EVERY_STATE,
    ParameterSpec(
        'statistics_window', 1000,
        'Query-time and latency percentiles in /diagnostics cover this many recent queries',
        minimum=10, maximum=1000000, read_only=True),
) + limits.COLLISION_LIMITS

COLLISION_PARAMETERS = STARTUP_PARAMETERS + QUERY_PARAMETERS


def query_parameters(scene) -> Tuple[ParameterSpec, ...]:
    """Return :data:`QUERY_PARAMETERS` with the defaults of ``scene``'s collision section."""
    c = scene.collision
    defaults = {'deadline': c.deadline, 'budget_mode': c.budget_mode,
                'test_budget': int(c.test_budget), 'tree_update': c.tree_update}
    return tuple(replace(spec, default=defaults[spec.name]) if spec.name in defaults else spec
                 for spec in QUERY_PARAMETERS)


def parameters_file() -> str:
    """Return the text of ``config/collision_node_params.yaml`` (every parameter documented)."""
    from dftc_ros.core.scene import find_scene, load_scene
    from dftc_ros.nodes.parameters import specs_to_yaml

    specs = STARTUP_PARAMETERS + query_parameters(load_scene(find_scene('default')))
    return ('# Parameters of collision_node (also read by the simulation executable):\n'
            '#   collision_node --ros-args --params-file config/collision_node_params.yaml\n'
            "# deadline, budget_mode, test_budget and tree_update default to the scene's "
            'collision section;\n'
            '# the values below are those of the default scene, and a params file wins.\n'
            '# Generated by dftc_ros.nodes.collision_node.parameters_file(); a test keeps it '
            'in sync.\n' + specs_to_yaml('collision_node', specs))


class _TreeObject:
    """Endpoints, latest state and counters of one object that has a sphere tree."""

    def __init__(self, index: int, name: str, vertex_count: int, sphere_count: int):
        self.index = index
        self.name = name
        self.vertex_count = vertex_count
        self.sphere_count = sphere_count
        self.force_pub = None
        self.force_writer = None
        self.wrench_pub = None
        self.marker_pub = None
        self.peak_force_n = 0.0
        #: wall time (monotonic) from which the next spheres marker may go out
        self.next_marker = 0.0
        self.counts = {'states_received': 0, 'markers_published': 0, 'answers_published': 0,
                       'forces_published': 0, 'clamped_vertices': 0}


class CollisionNode(StateIntake, Node):
    """The collision half of the loop as a ROS 2 node (see the module docstring).

    Keyword arguments go to :class:`rclpy.node.Node`. Construction loads the scene, prepares
    the sphere trees (from the cache when possible), warms the query kernels up and logs
    ``ready``; only then does it subscribe to the states, so a lockstep physics node waits for
    a collision node that can answer.
    """

    def __init__(self, node_name: str = 'collision_node', direct: bool = False, **kwargs):
        super().__init__(node_name, **kwargs)
        #: True inside ``simulation``: no scene_state subscription; the physics node calls
        #: :meth:`answer_state` instead.
        self._direct = bool(direct)
        start_or_destroy(self, self._start)

    def _start(self) -> None:
        started = time.perf_counter()
        log = self.get_logger()
        self.guard = InputGuard(log)
        startup = declare_parameters(self, STARTUP_PARAMETERS, (check_shard,))
        self.scene = load_node_scene(startup['scene'])
        self.params = declare_parameters(self, query_parameters(self.scene),
                                         (check_frame_id, limits.check_frame_id_length),
                                         self._on_parameters)
        self.shard, self.shards = (int(v) for v in startup['shard'])
        full = plan_scene(self.scene)
        log.info(f'scene {self.scene.name} ({self.scene.path}): {len(self.scene.objects)} '
                 f'objects')
        self.prepared = prepare_scene(self.scene, make_cache(startup['cache_dir']), full)
        log_preparation_notes(log, self.prepared)
        # a shard: every tree object (in the messages), its region's pairs (shard_split.py)
        self.plan = replace(full, pairs=tuple(scene_shard_pairs(
            self.scene, self.prepared, full.pairs, self.shard, self.shards)))
        if self.shards > 1:
            log.info(f'shard {self.shard} of {self.shards}: {len(self.plan.pairs)} of '
                     f'{len(full.pairs)} pairs')
        for line in self.plan.describe():
            log.info(f'plan: {line}')
        loaded = time.perf_counter()
        self.world = CollisionWorld(self.scene, self.prepared, self.plan,
                                    tree_update=self.params['tree_update'])
        for warning in getattr(self.world, 'warnings', ()):
            self.get_logger().warning(warning)
        self.world.warm_up()
        warmed = time.perf_counter()
        self.objects: List[_TreeObject] = []
        for p in self.plan.objects:
            if p.sphere_tree:
                prep = self.prepared[p.index]
                self.objects.append(_TreeObject(p.index, p.name, prep.coarse.vertices.shape[0],
                                                prep.tree.sphere_count))
        self._rest = [p.coarse.vertices for p in self.prepared]
        self._zero = [np.zeros_like(x) for x in self._rest]
        self._pair_names = [f'{self.scene.objects[a].name}-{self.scene.objects[b].name}'
                            for a, b in self.plan.pairs]
        self._pair_index = {pair: k for k, pair in enumerate(self.plan.pairs)}
        self._pair_counts = [{'traversed': 0, 'ruled_out': 0, 'level_reached': -1}
                             for _ in self.plan.pairs]
        self.rows = SceneRows([o.index for o in self.objects],
                              [o.vertex_count for o in self.objects])
        # a scene_state of every scene object in scene order goes to the query as it is
        self._rows_cover_scene = self.rows.indices == list(range(len(self.scene.objects)))
        self._dt_ns = max(1, seconds_to_nanoseconds(self.scene.time_step))
        self.counters = {'queries': 0, 'deadline_met': 0, 'time_jumps': 0, 'publish_errors': 0,
                         'states_superseded': 0, 'steps_unanswered': 0, 'answers_unsent': 0,
                         'answers_resent': 0,
                         'clamped_answers': 0, 'clamped_vertices': 0}
        self.answer_latency = Timings(self.params['statistics_window'])
        self.query_time = Timings(self.params['statistics_window'])
        self.last_answer: Optional[CollisionAnswer] = None
        #: (stamp, per-object contact planes or None) of the last answer (contact_springs)
        self.last_planes = None
        self._last_stamp_ns = -1
        self._forces_writer: Optional[SceneForcesWriter] = None
        self._budget_key = self._budget = None
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                     qos.diagnostics_qos())
        for o in self.objects:
            o.force_pub = self.create_publisher(
                PointCloud2, topics.object_topic(o.name, topics.CONTACT_FORCES),
                qos.state_qos())
            o.wrench_pub = self.create_publisher(
                WrenchStamped, topics.object_topic(o.name, topics.WRENCH), qos.state_qos())
            o.marker_pub = self.create_publisher(
                MarkerArray, topics.object_topic(o.name, topics.SPHERES), qos.markers_qos())
        self.forces_pub = self.create_publisher(PointCloud2, topics.SCENE_FORCES,
                                                qos.loop_qos())
        #: the scene_forces bytes last published (sent again for a repeated state)
        self._answer_bytes: Optional[bytes] = None
        # in simulation only a logger reads scene_forces: ask rcl for it every 50 ms only;
        # over topics the physics node waits for it: sent from its first match on
        self._forces_listeners = ListenerCache([self.forces_pub],
                                               ask_while_absent=not self._direct)
        self._extras = ListenerCache([p for o in self.objects
                                      for p in (o.force_pub, o.wrench_pub, o.marker_pub)])
        self.state_sub = self._state_wait = None
        if self.objects and not self._direct:  # subscribe last: from here on it answers
            self._subscribe_states()
        # one physics node feeds scene_state; our outputs have no other source unless the
        # pairs are sharded over several collision nodes (then each shard publishes them)
        self.publisher_watch = PublisherWatch(
            self, [self.state_sub.topic_name] if self.state_sub is not None else [],
            [] if self.shards > 1 else
            [self.forces_pub.topic_name] + [p.topic_name for o in self.objects
                                            for p in (o.force_pub, o.wrench_pub)])
        self._diagnostics_timer = None
        self._period = PeriodChanges()   # counters at the last diagnostics report
        self._restart_diagnostics()
        for o in self.objects:
            log.info(f'loaded {o.name}: sphere tree of {o.sphere_count} spheres over '
                     f'{o.vertex_count} coarse vertices')
        no_tree = [p.name for p in self.plan.objects if not p.sphere_tree]
        if no_tree:
            log.info('no sphere tree (in no collision pair): ' + ', '.join(no_tree))
        log.info(f'ready: {self._budget_text()}, tree update {self.world.tree_update}; '
                 f'minimum query time {1e6 * self.world.query_floor_s:.0f} us (sphere update, '
                 f'broad phase, response; no traversal); preparation {loaded - started:.2f} s, '
                 f'warm-up {warmed - loaded:.2f} s, total {time.perf_counter() - started:.2f} s')
        self._warn_if_below_floor()

    @property
    def last_answer_stamp_ns(self) -> int:
        """Return the stamp (sim time, ns) of the state last answered, -1 before any."""
        return self._last_stamp_ns

    # --- parameters -----------------------------------------------------------------------

    def _budget_text(self) -> str:
        if self.params['budget_mode'] == 'tests':
            return f'budget {self.params["test_budget"]} sphere tests per query'
        return f'deadline {self.params["deadline"]:g} s per query'

    def _on_parameters(self, changed, values) -> None:
        if 'diagnostics_period' in changed:
            self._restart_diagnostics()
        if {'deadline', 'budget_mode', 'test_budget'} & set(changed):
            self.get_logger().info(f'now {self._budget_text()}')
            self._warn_if_below_floor()

    def _deadline_below_floor(self) -> bool:
        return (self.params['budget_mode'] == 'wall'
                and self.params['deadline'] < self.world.query_floor_s)

    def _warn_if_below_floor(self) -> None:
        """Say so when the deadline is shorter than the shortest possible query."""
        if self._deadline_below_floor():
            floor = self.world.query_floor_s
            self.get_logger().warning(
                f'deadline {1e6 * self.params["deadline"]:.0f} us is below the minimum query '
                f'time of this scene, {1e6 * floor:.0f} us (sphere update, broad phase and '
                f'response, measured at start-up): queries will end about '
                f'{1e6 * (floor - self.params["deadline"]):.0f} us late and answer from the '
                f'root spheres; raise the deadline to at least {floor:.2g} s')

    def _restart_diagnostics(self) -> None:
        if self._diagnostics_timer is not None:
            self.destroy_timer(self._diagnostics_timer)
        self._diagnostics_timer = self.create_timer(
            self.params['diagnostics_period'], lambda: self._guarded(self.publish_diagnostics))

    # --- states in, answers out -----------------------------------------------------------

    def _guarded(self, callback, *args) -> None:
        call_guarded(self, self.guard, callback, *args)

    def _answer(self, stamp: int, received: float, positions, velocities,
                joined=None) -> Optional[List[np.ndarray]]:
        """Run one query on the states of time ``stamp`` and publish the answers.

        positions / velocities: per scene object; joined: None, or the same states as one
        (M, 3) array each, every scene object in scene order (what the query takes as is).
        """
        if stamp < self._last_stamp_ns:
            # Time went backwards (a restarted physics node, a replayed bag): start over.
            self.counters['time_jumps'] += 1
            self.get_logger().warning(
                f'{topics.SCENE_STATE}: time went back from {self._last_stamp_ns * 1e-9:.6f} s '
                f"to {stamp * 1e-9:.6f} s; starting over ({self.counters['time_jumps']} time "
                'jumps so far: a restarted physics node, or two on this scene and domain?)',
                throttle_duration_sec=2.0)
            self._last_stamp_ns = -1
        if self._last_stamp_ns >= 0:
            skipped = (stamp - self._last_stamp_ns) // self._dt_ns - 1
            self.counters['steps_unanswered'] += max(0, int(skipped))
        self._last_stamp_ns = stamp
        params = self.params
        key = (params['deadline'], params['test_budget'], params['budget_mode'])
        if self._budget_key != key:  # a Budget is immutable: made again only when changed
            self._budget = self.world.budget(deadline=key[0], test_budget=key[1], mode=key[2])
            self._budget_key = key
        budget = self._budget
        if joined is not None:
            answer = self.world.answer(joined[0], joined[1], budget)
        else:
            answer = self.world.answer(positions, velocities, budget)
        self.last_answer = answer
        self.counters['queries'] += 1
        if answer.deadline_s is None or answer.total_s <= answer.deadline_s:
            self.counters['deadline_met'] += 1
        self.query_time.add(answer.total_s)
        self._count_pairs(answer)
        forces, clamped = self._bounded_forces(answer, positions, stamp)
        planes = self.last_planes = None if not self.params['contact_springs'] else (
            stamp, self.world.contact_springs(answer, *(joined or (positions, velocities))))
        try:
            # Forces first: they close the loop (the physics node waits for them in
            # lockstep); the per-object topics follow, each only while someone listens.
            if self._forces_listeners.wanted()[0]:
                writer = self._forces_writer
                if writer is None or writer.frame_id != params['frame_id']:
                    writer = self._forces_writer = SceneForcesWriter(
                        self.rows, params['frame_id'], self.forces_pub.topic_name,
                        self.shard, self.shards, params['contact_springs'])
                self._answer_bytes = writer.serialize(stamp, forces, planes and planes[1],
                                                      answer.stalled)
                self.forces_pub.publish(self._answer_bytes)
            elif not self._direct:  # a state came, yet no scene_forces subscriber matched
                self.counters['answers_unsent'] += 1
            answered = time.monotonic()
            header = None
            wanted = self._extras.wanted()  # per object: forces, wrench, spheres
            for k, o in enumerate(self.objects):
                contact = clamped.get(o.index)
                if planes and planes[1] and planes[1][o.index] is not None:  # what acts
                    contact = sprung_contact(contact or answer.objects[o.index],
                                             *planes[1][o.index], positions[o.index])
                if contact is not None:
                    net_force = contact.net_force
                else:
                    net_force = self._net_force(answer, o.index)
                if net_force is not None:
                    o.peak_force_n = max(o.peak_force_n, math.sqrt(float(
                        net_force @ net_force)))
                if self._extras.any and True in wanted[3 * k:3 * k + 3]:
                    if contact is None:  # the full view only for a listener
                        contact = answer.objects[o.index]
                    header = self._publish_extras(o, contact, positions, stamp, header,
                                                  wanted[3 * k:3 * k + 3])
        except conv.MessageError as error:  # never publish a non-finite force
            self.counters['publish_errors'] += 1
            self.get_logger().error(f'answer not published: {error}',
                                    throttle_duration_sec=1.0)
            return None
        self.answer_latency.add(answered - received)
        return forces

    def _count_pairs(self, answer: CollisionAnswer) -> None:
        if not answer.candidate_pairs.shape[0]:  # the broad phase ruled every pair out
            for counts in self._pair_counts:
                counts['ruled_out'] += 1
                counts['level_reached'] = -1
            return
        traversed = {}
        for row, (a, b) in enumerate(answer.candidate_pairs.tolist()):
            traversed[self._pair_index[(min(a, b), max(a, b))]] = int(answer.level_reached[row])
        for k, counts in enumerate(self._pair_counts):
            if k in traversed:
                counts['traversed'] += 1
                counts['level_reached'] = traversed[k]
            else:
                counts['ruled_out'] += 1
                counts['level_reached'] = -1

    def _net_force(self, answer: CollisionAnswer, index: int) -> Optional[np.ndarray]:
        """Return the net contact force (N) on object ``index`` (None: no response)."""
        slot = self.world.slot_of.get(index)
        if answer.response is None or slot is None:
            return None
        return answer.response.net_force[slot]

    def _bounded_forces(self, answer: CollisionAnswer, positions,
                        stamp: int) -> Tuple[List[np.ndarray], Dict[int, object]]:
        """Return the per-object forces clamped to max_force_per_vertex, and what clamped.

        The physics node drops a whole answer with a larger per-vertex force: sending one
        would leave a deep press without any force (see :mod:`dftc_ros.nodes.force_bound`).
        Only the forces are read (the answer's per-object contact views, ~15 us each, are
        built only for an object with a clamped force or a listener of its extras). Returns
        the forces in scene order (zeros for objects without a tree) and, by scene index,
        the clamped contacts (forces, net force and torque of what is sent).
        """
        response = answer.response
        slot_of = self.world.slot_of
        # zeros without a response (every pair ruled out) or a tree
        forces = [answer.objects.forces(index) if response is not None and index in slot_of
                  else np.zeros_like(vertices) for index, vertices in enumerate(self._rest)]
        bound = self.params['max_force_per_vertex']
        clamped_contacts: Dict[int, object] = {}
        clamped_now = 0
        for o in self.objects if response is not None else ():
            slot = slot_of.get(o.index)
            if slot is None:
                continue  # no force at all
            rows = response.contact_vertices(slot)  # the only vertices with a force
            if not rows.shape[0] or not clamp_vertex_forces(forces[o.index][rows], bound)[1]:
                continue  # (the common case: no contact view built)
            contact, clamped, largest = bounded_contact(answer.objects[o.index],
                                                        positions[o.index], bound)
            clamped_contacts[o.index] = contact
            forces[o.index] = contact.forces
            o.counts['clamped_vertices'] += clamped
            clamped_now += clamped
            self.get_logger().warning(
                f'{o.name}: {clamped} coarse vertex force(s) up to {largest:.6g} N '
                f'clamped to max_force_per_vertex {bound:g} N (state at '
                f'{stamp * 1e-9:.6f} s; a deep penetration)', throttle_duration_sec=2.0)
        if clamped_now:
            self.counters['clamped_answers'] += 1
            self.counters['clamped_vertices'] += clamped_now
        return forces, clamped_contacts

    def _publish_extras(self, o: _TreeObject, contact, positions, stamp: int, header,
                        wanted):
        """Publish what someone listens to of ``o``: forces, wrench, contact spheres.

        wanted: three bools (forces, wrench, spheres have subscribers).
        """
        frame = self.params['frame_id']
        want_forces, want_wrench, want_markers = wanted
        if want_forces:
            writer = o.force_writer
            if writer is None or writer.frame_id != frame:
                writer = o.force_writer = codec.CloudWriter(
                    codec.FORCE_LAYOUT, o.vertex_count, frame, o.force_pub.topic_name)
            writer.floats[:, 0:3] = positions[o.index]
            writer.floats[:, 3:6] = contact.forces
            o.force_pub.publish(writer.serialize(stamp))
            o.counts['forces_published'] += 1
        if want_wrench:
            header = header or conv.make_header(frame, stamp)
            o.wrench_pub.publish(conv.wrench_stamped(header, contact.net_force,
                                                     contact.net_torque,
                                                     topic=o.wrench_pub.topic_name))
            o.counts['answers_published'] += 1
        now = time.monotonic()
        if want_markers and now >= o.next_marker:
            o.next_marker = now + 1.0 / self.params['marker_rate']
            header = header or conv.make_header(frame, stamp)
            radii = contact.sphere_radii
            o.marker_pub.publish(conv.sphere_markers(
                header, o.name, contact.sphere_centers, radii,
                colliding=np.ones(radii.shape[0], dtype=bool), show_free=False,
                topic=o.marker_pub.topic_name))
            o.counts['markers_published'] += 1
        return header

    # --- diagnostics ------------------------------------------------------------------------

    def statistics(self) -> Dict[str, object]:
        """Return the node-wide statistics published on ``/diagnostics``."""
        c = self.world.counters
        queries = self.counters['queries']
        values: Dict[str, object] = {
            'budget_mode': self.params['budget_mode'], 'deadline_s': self.params['deadline'],
            'test_budget': self.params['test_budget'], 'tree_update': self.world.tree_update,
            'query_floor_s': self.world.query_floor_s,
            'deadline_below_floor': self._deadline_below_floor(),
            'queries': queries,
            'deadline_met_percent': 100.0 * self.counters['deadline_met'] / queries
            if queries else 100.0,
            'interrupted': c.interrupted, 'deadline_missed': c.deadline_missed,
            'root_level_answers': c.root_level,
            'response_skipped_rows': c.response_skipped_rows,
            'stalled_answers': c.stalled, 'reserve_resets': c.reserve_resets,
            'deadline_margin_percent': 100.0 * self.world.deadline_margin.share,
            'pairs_considered': c.pairs_considered, 'pairs_ruled_out': c.pairs_ruled_out,
            'pairs_traversed': c.pairs_traversed,
            'tree_objects': len(self.objects),
            'objects_without_tree': len(self.scene.objects) - len(self.objects),
            'time_jumps': self.counters['time_jumps'],
            'states_superseded': self.counters['states_superseded'],
            'answers_unsent': self.counters['answers_unsent'],
            'answers_resent': self.counters['answers_resent'],
            'steps_unanswered': self.counters['steps_unanswered'],
            'clamped_answers': self.counters['clamped_answers'],
            'clamped_vertices': self.counters['clamped_vertices'],
            'max_force_per_vertex_n': self.params['max_force_per_vertex'],
            'direct': self._direct, 'shard': self.shard, 'shards': self.shards,
            'publish_errors': self.counters['publish_errors'],
            'dropped_messages': self.guard.total,
            'internal_errors': self.guard.internal_errors,
            **self.publisher_watch.statistics()}
        if self.last_answer is not None:
            last = self.last_answer.statistics()
            values.update({f'last_{key}': value for key, value in last.items()
                           if value is not None})
        values.update(self.query_time.summary('query'))
        values.update(self.answer_latency.summary('state_to_answer'))
        return values

    def publish_diagnostics(self) -> None:
        """Publish one DiagnosticArray: the node, each pair, each object."""
        self.guard.flush()  # drops counted in a throttle period that has ended
        stamp = max(self._last_stamp_ns, 0)
        header = conv.make_header(self.params['frame_id'], stamp)
        extra = self.publisher_watch.check()
        values = finite_statistics(self.statistics())
        # shards of one scene publish side by side: each names itself (shard k of n)
        prefix = 'dftc collision' + (f' (shard {self.shard}/{self.shards})'
                                     if self.shards > 1 else '')
        # WARN for what went wrong since the last report, saying what it was
        grown = self._period.since_last({
            'queries': self.counters['queries'],
            'missed': self.world.counters.deadline_missed, 'dropped': self.guard.total})
        reasons = []
        if grown['missed'] > 0.01 * max(grown['queries'], 1):   # twice the 0.5 % the margin holds
            reasons.append(f'deadline missed in {grown["missed"]:.0f} of '
                           f'{grown["queries"]:.0f} queries since the last report')
        reasons += status_reasons(grown, {'dropped': 'dropped %d messages'})
        reasons += [f'{count} publishers on {topic}' for topic, count in extra.items()]
        message = self._budget_text() + (f'; shard {self.shard} of {self.shards}'
                                         if self.shards > 1 else '')
        statuses = [conv.diagnostic_status(
            prefix, values, level=1 if reasons else 0,
            message='; '.join([message] + reasons),
            hardware_id=self.get_fully_qualified_name())]
        for name, counts in zip(self._pair_names, self._pair_counts):
            statuses.append(conv.diagnostic_status(f'{prefix}: {name}', counts,
                                                   message='pair', hardware_id=name))
        tree_updates = self.world.counters.tree_updates
        by_index = {o.index: o for o in self.objects}
        for p in self.plan.objects:
            o = by_index.get(p.index)
            values = {'sphere_tree': o is not None, 'tree_updates': tree_updates[p.index]}
            if o is not None:
                values.update({'spheres': o.sphere_count, 'peak_force_n': o.peak_force_n})
                values.update(o.counts)
            statuses.append(conv.diagnostic_status(
                f'{prefix}: {p.name}', finite_statistics(values),
                message=f'sphere tree ({p.tree_update} update)' if o else 'no sphere tree',
                hardware_id=p.name))
        self.diagnostics_pub.publish(conv.diagnostic_array(header, statuses))


def main(args=None) -> int:
    """Run the collision node until Ctrl-C or shutdown (``collision_node`` executable)."""
    return run_executable('collision_node', CollisionNode,
                          lambda node: spin_with_fast_phases(node, node.fast_phase),
                          lambda node: node.destroy_node(), args)


if __name__ == '__main__':
    sys.exit(main())
