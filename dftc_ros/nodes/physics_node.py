"""The physics node: steps every object of a scene and publishes what it looks like.

Per physics step (the scene's ``time_step``) it applies the newest contact forces it received
when they answer a state at most ``stale_force_steps`` steps old, steps the coarse FEM of every
deformable object and the rigid bodies, moves kinematic objects (``pose_command`` or their
scripted motion) and publishes ``/clock`` (while someone subscribes, like every topic below
but ``scene_state`` over topics) and, for the collision node, the coarse state of every
object with a sphere tree in one serialized message, ``scene_state``; the answer comes
back as one ``scene_forces`` message (:mod:`dftc_ros.nodes.scene_messages`). Per object
(relative names, see :mod:`dftc_ros.nodes.topics`) it publishes only while someone subscribes:
``coarse_state`` every step, ``dense_points`` at ``dense_rate`` (``publish_dense``; no dense
steering otherwise), ``pose`` at ``pose_rate`` and ``surface_marker`` at ``marker_rate``, each
from the newest state, so listeners never hold the physics up. The dense topology goes out
once, latched, on ``mesh``.

Modes (parameter ``mode``):

* ``free_running``: the node steps at ``real_time_factor`` times real time (0: as fast as it
  can) and applies the newest forces it has; the collision node answers at its own pace.
* ``lockstep``: after publishing state k the node waits for the collision answer of state k,
  then steps: one wake-up per answer, no polling. Before the first step it waits until a
  collision node is connected. With the collision node's ``tests`` budget the run is
  deterministic. ``lockstep_lag: 1`` pipelines it: step k -> k+1 waits for (and applies) the
  answer to state k-1, so the collision node answers state k while the physics computes
  step k+1 (two processes on two cores overlap); the first step waits for (and applies)
  the answer to the first state, as lockstep does, so no state goes out before the loop
  carries messages both ways (:mod:`~dftc_ros.nodes.lockstep_wait`). It is
  deterministic as long as the collision node answers every state (its
  ``answer_every_state``; ``steps_unanswered`` stays 0: a state left unanswered is
  answered by the next one, which the step then applies).

In both modes a collision node that stays silent for ``lockstep_timeout`` (wall clock) counts
as lost: logged once, counted (``collision_lost``), the physics goes on without contact forces
(as fast as ``real_time_factor`` allows) and lockstep resumes with its next answer. With
several collision shards liveness is per shard: one silent while the others answer is lost
alone (logged once naming it, ``collision_shards_lost``) and the loop goes on with the live
shards until it answers again (:mod:`~dftc_ros.nodes.physics_forces`). Its timers run on the
steady clock: it owns ``/clock``, so ``use_sim_time`` cannot hold it up. Inside the
``simulation`` executable the collision node is called directly (:meth:`attach_collision`)
right before each step: no serialization, no executor hop, every answer is fresh.

Everything it leaves out is counted in ``/diagnostics`` (``fem_steps``, ``dense_updates``,
``dense_published``, ``states_published``...); bad input messages are dropped with a logged
reason and counted, never fatal.

The ``physics_node`` executable spins with fast phases (:mod:`dftc_ros.nodes.fast_spin`): in
lockstep each answer is taken from its own wait set and starts the next step, without an
executor round. The node is split by what it does: its parameters
(:mod:`~dftc_ros.nodes.physics_parameters`), the force intake
(:mod:`~dftc_ros.nodes.physics_forces`), what it publishes per step and its diagnostics
(:mod:`~dftc_ros.nodes.physics_publishing`), the rate-limited listener topics
(:mod:`~dftc_ros.nodes.physics_listeners`), the lockstep waits, resends and timeouts
(:mod:`~dftc_ros.nodes.lockstep_wait`); this module sets it up and steps.
"""

from collections import OrderedDict
import sys
import time
from typing import Dict, List, Optional, Tuple

from dftc_ros.core.limits import CommandRefused
from dftc_ros.core.world import PhysicsWorld, plan_scene, prepare_scene
from dftc_ros.nodes import conversions as conv
from dftc_ros.nodes import input_limits as limits
from dftc_ros.nodes import physics_listeners as listeners
from dftc_ros.nodes import topics
from dftc_ros.nodes.fast_spin import FAST_PHASE_S, seconds_to_next_timer
from dftc_ros.nodes.fast_spin import spin_with_fast_phases
from dftc_ros.nodes.fast_spin import SubscriptionWait
from dftc_ros.nodes.graph_watch import PublisherWatch
from dftc_ros.nodes.lockstep_wait import LockstepWait
from dftc_ros.nodes.node_support import call_guarded, check_frame_id
from dftc_ros.nodes.node_support import InputGuard, ListenerCache, log_preparation_notes
from dftc_ros.nodes.node_support import load_node_scene, start_or_destroy
from dftc_ros.nodes.node_support import make_cache, run_executable, take_pending
from dftc_ros.nodes.node_support import seconds_to_nanoseconds, Timings
from dftc_ros.nodes.parameters import declare_parameters
from dftc_ros.nodes.physics_forces import ForceIntake
from dftc_ros.nodes.physics_parameters import BURST_S, check_lockstep_lag
from dftc_ros.nodes.physics_parameters import parameters_file  # noqa: F401 (re-exported)
from dftc_ros.nodes.physics_parameters import PHYSICS_PARAMETERS
from dftc_ros.nodes.physics_publishing import ObjectIO, StatePublishing
from dftc_ros.nodes.physics_springs import SpringIntake
from dftc_ros.nodes.pose_codec import decode_pose_stamped
from dftc_ros.nodes.scene_messages import SceneRows
from dftc_ros.nodes.warm_up import warm_up_physics
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node


#: Wall seconds between two checks of the context while a burst steps (see :meth:`_tick`).
OK_CHECK_S = 0.01


class PhysicsNode(ForceIntake, SpringIntake, StatePublishing, LockstepWait, Node):
    """The physics half of the loop as a ROS 2 node (see the module docstring).

    Keyword arguments go to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``,
    ``namespace``...). Construction loads and prepares the scene, warms the kernels up and
    logs ``ready``; it raises :class:`DftcError` (or ParameterError) on a bad scene or
    parameter.
    """

    def __init__(self, node_name: str = 'physics_node', direct: bool = False, **kwargs):
        super().__init__(node_name, **kwargs)
        #: True inside ``simulation``: no scene_forces subscription, see attach_collision.
        self._direct = bool(direct)
        start_or_destroy(self, self._start)

    def _start(self) -> None:
        started = time.perf_counter()
        self.guard = InputGuard(self.get_logger())
        self.params = declare_parameters(self, PHYSICS_PARAMETERS,
                                         (check_frame_id, limits.check_frame_id_length,
                                          check_lockstep_lag), self._on_parameters)
        self.scene = load_node_scene(self.params['scene'])
        self.plan = plan_scene(self.scene)
        log = self.get_logger()
        log.info(f'scene {self.scene.name} ({self.scene.path}): {len(self.scene.objects)} '
                 f'objects, time step {self.scene.time_step:g} s')
        for line in self.plan.describe():
            log.info(f'plan: {line}')
        prepared = prepare_scene(self.scene, make_cache(self.params['cache_dir']),
                                 _without_trees(self.plan))
        log_preparation_notes(log, prepared)
        loaded = time.perf_counter()
        self.world = PhysicsWorld(self.scene, prepared, self.plan)
        limits.apply_command_limits(self.world, self.params)
        built = time.perf_counter()
        for warning in getattr(self.world, 'warnings', ()):
            log.warning(warning)
        self._dt_ns = seconds_to_nanoseconds(self.scene.time_step)
        self.objects: List[ObjectIO] = []
        for p in self.plan.objects:
            self.objects.append(ObjectIO(p.index, p.name, p.dynamics, p.sphere_tree))
        self._awaited = [o for o in self.objects if o.applies_forces]
        trees = [o for o in self.objects if o.has_tree]
        self.rows = SceneRows([o.index for o in trees],
                              [prepared[o.index].coarse.vertices.shape[0] for o in trees])
        self.counters = {'steps': 0, 'lockstep_timeouts': 0, 'collision_lost': 0,
                         'collision_returned': 0, 'steps_with_forces': 0,
                         'steps_with_stale_forces': 0, 'steps_without_answer': 0,
                         'behind_real_time': 0, 'publish_errors': 0,
                         'collision_shards_lost': 0, 'collision_shards_returned': 0,
                         'shard_layout_changes': 0, 'stalled_answers': 0,
                         'stalled_forces_held': 0, 'pipelined_resends': 0}
        self.latency = Timings(self.params['statistics_window'])
        self.step_wall = Timings(self.params['statistics_window'])
        #: the physics world's own step (FEM, rigid, kinematic), without query or publishing
        self.world_step_wall = Timings(self.params['statistics_window'])
        self._published_at: 'OrderedDict[int, float]' = OrderedDict()
        self._local = None  # the collision node called directly (simulation executable)
        #: newest answer of each collision shard: shard -> (stamp ns, forces by scene index)
        self._shard_answers: Dict[int, Tuple[int, List[Optional[np.ndarray]]]] = {}
        #: shard -> stamp (ns) of the answer its held forces came from (a stalled answer
        #: holds the forces before it, see physics_forces)
        self._forces_origin: Dict[int, int] = {}
        self._shard_count = 1
        #: shards of the current layout that stopped answering (lockstep goes on without them)
        self._lost_shards = set()
        #: shard -> wall time (monotonic) of its last answer; since when the layout holds
        self._shard_seen: Dict[int, float] = {}
        self._layout_since = time.monotonic()
        #: the node that owns /clock times itself on the steady clock, never on sim time
        self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        #: oldest stamp among the held answers (None before any)
        self._force_stamp_ns: Optional[int] = None
        #: pipelined lockstep: (bytes, arrival) of answers taken before their step
        self._parked: List[Tuple[bytes, float]] = []
        self._lost = False
        self._lost_since = 0.0
        self._last_answer_wall = time.monotonic()
        self._awaiting_since = time.monotonic()
        self._state_out = False
        self._stamp_ns = 0
        self._started_wall: Optional[float] = None
        self._started_sim = 0.0
        self._state_writer = None  # a SceneStateWriter once someone subscribes
        self._tick_timer = None
        self._watchdog = None
        self._diagnostics_timer = None
        self._listener_timers: Dict[str, object] = {}
        #: Wall seconds one tick may keep stepping (as fast as possible); 0: one step.
        self.burst_s = BURST_S
        #: Stop a burst at this step index (None: no limit), for runs of a set length.
        self.step_limit: Optional[int] = None
        #: True in the physics_node executable: at a real_time_factor > 0 its fast phases
        #: step on time and take the answers in between (no tick-timer round per step).
        self.paces_itself = False
        warm_up_physics(self.world, self.scene, self.objects, prepared)
        warmed = time.perf_counter()
        self._create_endpoints(prepared)
        #: the objects taking pose commands, and which had a publisher when last asked
        self._commanded = [o for o in self.objects if o.command_sub is not None]
        self._command_senders = ListenerCache([o.command_sub for o in self._commanded],
                                              count=lambda sub: sub.get_publisher_count())
        self._answer_wait = (SubscriptionWait(self.forces_sub, self.context)
                             if self.forces_sub is not None else None)
        # pose commands have one driver; our state topics have no other source (the forces
        # may come from several collision shards, so scene_forces is not watched)
        self.publisher_watch = PublisherWatch(
            self, [o.command_sub.topic_name for o in self.objects if o.command_sub is not None],
            [o.state_pub.topic_name for o in self.objects]
            + ([self.scene_state_pub.topic_name] if self.scene_state_pub is not None else [])
            + [self.clock_pub.topic_name])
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

    def attach_collision(self, collision) -> None:
        """Answer every state by calling ``collision.answer_state`` directly (one process).

        collision: a :class:`~dftc_ros.nodes.collision_node.CollisionNode` on the same
        executor, made with ``direct=True``. It still publishes every external topic itself.
        """
        self._local = collision
        self._set_timer_modes()
        if not self._state_out:
            self._publish_state()

    # --- set-up ---------------------------------------------------------------------------

    # --- parameters -----------------------------------------------------------------------

    def _on_parameters(self, changed, values) -> None:
        limits.apply_command_limits(self.world, values)
        if {'mode', 'real_time_factor', 'diagnostics_period', 'lockstep_timeout', 'dense_rate',
                'pose_rate', 'marker_rate', 'publish_dense'} & set(changed):
            self._reset_pacing()
            self._restart_timers()
            self.get_logger().info(
                'now ' + ', '.join(f'{k} = {v!r}' for k, v in sorted(changed.items())))
        if changed.get('mode') == 'lockstep' and self._state_out:
            self._awaiting_since = time.monotonic()  # the current state awaits its answer
            self._arm_watchdog()

    def _restart_timers(self) -> None:
        timers = [self._tick_timer, self._watchdog, self._diagnostics_timer]
        for timer in timers + list(self._listener_timers.values()):
            if timer is not None:
                self.destroy_timer(timer)
        rate = self.params['real_time_factor']
        period = max(self.scene.time_step / rate, 1e-5) if rate > 0.0 else 0.0
        self._tick_timer = self.create_timer(period, lambda: self._guarded(self._tick),
                                             clock=self._steady_clock)
        self._watchdog = self.create_timer(self.params['lockstep_timeout'],
                                           lambda: self._guarded(self._on_watchdog),
                                           clock=self._steady_clock)
        self._set_timer_modes()
        self._diagnostics_timer = self.create_timer(
            self.params['diagnostics_period'], lambda: self._guarded(self.publish_diagnostics),
            clock=self._steady_clock)
        self._listener_timers = {}
        self._listener_periods = {}
        self._listener_publish = {}
        for key, publish in (('dense', listeners.publish_dense),
                             ('pose', listeners.publish_poses),
                             ('marker', listeners.publish_markers)):
            period = 1.0 / self.params[f'{key}_rate']
            self._listener_periods[key] = period
            self._listener_publish[key] = publish
            self._listener_timers[key] = self.create_timer(
                period, lambda key=key, publish=publish: self._publish_listener(key, publish),
                clock=self._steady_clock)
        self._listener_due = dict.fromkeys(self._listener_timers, 0.0)
        self._listeners_next = 0.0
        self._on_listeners_changed()

    def _paced_in_fast_phases(self) -> bool:
        """Whether the fast phases step on time (see :meth:`fast_phase`)."""
        return (self.paces_itself and self._answer_wait is not None
                and self.params['real_time_factor'] > 0.0)

    def _set_timer_modes(self) -> None:
        """Run the tick timer unless the steps start from answers; watch only when needed."""
        if (self._waits_for_answers() and self.params['real_time_factor'] == 0.0) or (
                self._paced_in_fast_phases()):
            self._tick_timer.cancel()  # each answer (or the fast phase) starts the next step
        elif self._tick_timer.is_canceled():
            self._tick_timer.reset()
        if self._local is not None or not self._awaited or self._lost:
            self._watchdog.cancel()
        elif self._watchdog.is_canceled():
            self._watchdog.reset()

    def _on_listeners_changed(self) -> None:
        """Run each listener timer only while its topic has a subscriber (or always-dense)."""
        if not self._listener_timers:
            return
        dense = self.params['publish_dense']
        wanted = {
            'dense': dense == 'always' or (dense == 'auto' and any(
                o.dense_pub.get_subscription_count() for o in self.objects)),
            'pose': any(o.pose_pub.get_subscription_count() for o in self.objects),
            'marker': any(o.marker_pub.get_subscription_count() for o in self.objects)}
        for key, timer in self._listener_timers.items():
            if wanted[key] and timer.is_canceled():
                timer.reset()
            elif not wanted[key] and not timer.is_canceled():
                timer.cancel()

    def _publish_listener(self, key: str, publish) -> None:
        """Send one listener topic now (its timer fired, or a step found it due)."""
        self._guarded(publish, self)
        self._listener_due[key] = time.monotonic() + self._listener_periods[key]
        self._listeners_next = min(self._listener_due.values())

    def _publish_due_listeners(self) -> None:
        """From the step: send the listener topics that are due, then push their timers.

        A stepping node serves dense points, poses and markers here, without an executor
        round per publication; their timers (reset here) only fire while it does not step
        (lockstep waiting, a paused or lost loop), so a new subscriber still gets the state.
        """
        now = time.monotonic()
        if now < self._listeners_next:
            return
        for key, timer in self._listener_timers.items():
            if now >= self._listener_due[key]:
                if timer.is_canceled():  # nobody listens: look again one period later
                    self._listener_due[key] = now + self._listener_periods[key]
                    continue
                self._publish_listener(key, self._listener_publish[key])
                timer.reset()
        self._listeners_next = min(self._listener_due.values())

    def _reset_pacing(self) -> None:
        self._pace_wall = time.monotonic()
        self._pace_sim = self.world.time

    # --- callbacks --------------------------------------------------------------------------

    def _guarded(self, callback, *args):
        return call_guarded(self, self.guard, callback, *args)

    def _on_command(self, data: bytes, o: ObjectIO) -> None:
        """Hold one serialized PoseStamped command (decoded without a message object)."""
        topic = o.command_topic
        try:
            frame_id, header_stamp, position, orientation = decode_pose_stamped(data, topic)
            limits.check_frame(frame_id, self.params['frame_id'], self.params, topic, 'pose')
            position, orientation = conv.checked_pose_arrays(position, orientation, topic)
            stamp = conv.time_to_nanoseconds(header_stamp, topic)
            if not max(map(abs, position.tolist())) <= self.params['max_coordinate']:
                limits.check_positions(position, self.params, topic, 'pose.position')
            self.world.command_pose(o.index, position, orientation,
                                    stamp * 1e-9 if stamp > 0 else None)
        except (conv.MessageError, CommandRefused) as error:
            self.guard.drop(topic, str(error))
            return
        o.counts['commands_received'] += 1

    def _take_inputs(self, forces: bool = True) -> None:
        """Take commands (and answers) that already arrived, without an executor round."""
        # (a take costs ~5 us: asked only of subscriptions that had a sender lately)
        for o, sent in zip(self._commanded, self._command_senders.wanted()):
            if sent:
                message = take_pending(o.command_sub)
                if message is not None:
                    self._guarded(self._on_command, message, o)
        if forces and self.forces_sub is not None:
            data = take_pending(self.forces_sub)
            if data is not None:
                self._guarded(self._store_forces, data)

    # --- stepping -------------------------------------------------------------------------

    def collision_connected(self) -> bool:
        """Whether a collision node subscribes to the states and publishes the answers."""
        if self._local is not None:
            return True
        return (self.scene_state_pub is not None
                and self.scene_state_pub.get_subscription_count() > 0
                and self.forces_sub is not None and self.forces_sub.get_publisher_count() > 0)

    def _tick(self) -> None:
        """Tick timer: one paced step, or (as fast as possible) a burst of steps."""
        if self.params['real_time_factor'] > 0.0:
            self._advance()
            return
        nodes = [self] if self._local is None else [self, self._local]
        now = time.monotonic()
        until = now + min(self.burst_s, seconds_to_next_timer(nodes, (self._tick_timer,)))
        # the context is asked every OK_CHECK_S only (a locked rcl call, ~2 % of a small
        # scene's step): a shutdown ends the burst at most that much later
        ok_check = now + OK_CHECK_S
        while self._advance() and (
                self.step_limit is None or self.world.step_index < self.step_limit):
            now = time.monotonic()
            if now >= until:
                break
            if now >= ok_check:
                if not self.context.ok():
                    break
                ok_check = now + OK_CHECK_S
            self._take_inputs()

    def _advance(self) -> bool:
        """Step once if the mode allows it now; return whether it stepped."""
        now = time.monotonic()
        if self._waits_for_answers():
            if not self._state_out:
                if not self.collision_connected():
                    self.get_logger().info(
                        f'lockstep: waiting for a collision node on {topics.SCENE_STATE} / '
                        f'{topics.SCENE_FORCES}', throttle_duration_sec=5.0)
                    self._arm_watchdog()
                    return False
                self._publish_state()  # state k goes out once its answerer is there
            if not self._has_answer_for_step():
                return False
        rate = self.params['real_time_factor']
        if rate > 0.0:
            ahead = (self.world.time - self._pace_sim) - (now - self._pace_wall) * rate
            if ahead > 1e-9:
                return False
            if ahead < -0.1 * rate:  # more than 0.1 s (wall) behind: stop trying to catch up
                self.counters['behind_real_time'] += 1
                self.get_logger().warning(
                    f'simulation is slower than real_time_factor {rate:g}: each step takes '
                    f'longer than {self.scene.time_step * 1e3 / rate:.3g} ms of wall time; '
                    'it goes on as fast as it can (the measured factor is in /diagnostics)',
                    throttle_duration_sec=10.0)
                self._reset_pacing()
        self._step()
        return True

    def _step(self) -> None:
        started = time.perf_counter()
        forces = None
        # (the held answers answer the current state only if the oldest of them does)
        if self._local is not None and (self._force_stamp_ns != self._stamp_ns
                                        or not self._answered(self._stamp_ns)):
            forces = self._answer_locally()  # state k answered right before stepping to k+1
        if forces is None:
            forces = self._forces_for_step()
        stepping = time.perf_counter()
        report = self._world_step(forces)  # (with the contact springs, physics_springs)
        self.world_step_wall.add(time.perf_counter() - stepping)
        for event in report.events:
            self.get_logger().warning(f'step {report.step}: {event}',
                                      throttle_duration_sec=1.0)
        self.counters['steps'] += 1
        self._stamp_ns = self.world.step_index * self._dt_ns
        self._state_out = False
        self._publish_state()
        if self._parked:
            self._take_parked()  # pipelined: the answer the next step needs may be here
        if self._listener_timers:
            self._publish_due_listeners()
        self.step_wall.add(time.perf_counter() - started)


def _without_trees(plan):
    """Return ``plan`` with no sphere trees: the physics node never traverses them."""
    from dataclasses import replace

    return replace(plan, objects=tuple(replace(p, sphere_tree=False) for p in plan.objects))


def main(args=None) -> int:
    """Run the physics node until Ctrl-C or shutdown (``physics_node`` executable)."""
    return run_executable('physics_node', PhysicsNode, _spin_alone,
                          lambda node: node.destroy_node(), args)


def _spin_alone(node: PhysicsNode) -> None:
    """Spin the node of a physics_node process: long bursts, fast phases in lockstep.

    Alone in its process (no collision node on the same executor to starve), a node that
    steps as fast as it can keeps stepping until a timer is due or for FAST_PHASE_S; at a
    real_time_factor > 0 the fast phases step on time (no executor round per step).
    """
    node.burst_s = FAST_PHASE_S
    node.paces_itself = True
    node._set_timer_modes()
    spin_with_fast_phases(node, node.fast_phase)


if __name__ == '__main__':
    sys.exit(main())
