"""The collision node in-process, alone (a test node plays physics) and in the closed loop."""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.core.collision.traversal import Budget  # noqa: E402, I100
from dftc_ros.core.prepare import PreparedCache  # noqa: E402
from dftc_ros.core.scene import load_scene  # noqa: E402
from dftc_ros.core.world import Simulation  # noqa: E402
from dftc_ros.nodes import conversions as conv  # noqa: E402
from dftc_ros.nodes import qos  # noqa: E402
from dftc_ros.nodes.scene_messages import SceneStateWriter  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from node_scenes import blob, diagnostics_values, leave_out_scene, Recorder  # noqa: E402
from node_scenes import set_remote_parameters, start_collision, start_physics  # noqa: E402
from node_scenes import tool_scene, two_blobs_scene, write_scene  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

pytestmark = pytest.mark.ros


class FakePhysics:
    """Publishes scene states of the tree objects, at chosen offsets from their rest shape."""

    def __init__(self, ros, collision, offsets):
        self.ros = ros
        self.collision = collision
        self.node = ros.node('fake_physics')
        self.offsets = {name: np.asarray(offset, dtype=float) for name, offset in offsets.items()}
        self.publisher = self.node.create_publisher(PointCloud2, 'scene_state', qos.state_qos())
        assert ros.wait_for_subscribers(self.publisher)
        self.names = [spec.name for spec in collision.scene.objects]
        self.stamp = 0

    def rest(self, name):
        return self.collision.prepared[self.names.index(name)].coarse.vertices

    def state(self, frame='world'):
        """Return the serialized state of every tree object at the next stamp."""
        self.stamp += 1_000_000
        positions = [self.rest(name) + self.offsets.get(name, 0.0) for name in self.names]
        writer = SceneStateWriter(self.collision.rows, frame)
        return writer.serialize(self.stamp, positions, [np.zeros_like(p) for p in positions])

    def publish(self, frame='world'):
        """Publish one state of every object (one message) and wait for its answer."""
        queries = self.collision.counters['queries']
        self.publisher.publish(self.state(frame))
        return self.ros.spin_until(lambda: self.collision.counters['queries'] > queries, 10.0)


def test_deadline_changed_at_run_time_changes_the_depth_reached(ros, tmp_path, node_cache,
                                                                capfd):
    path = write_scene(tmp_path, two_blobs_scene(budget_mode='wall'))
    collision = start_collision(ros, path, node_cache, deadline=0.5, diagnostics_period=0.02)
    physics = FakePhysics(ros, collision, {'left': (-0.025, 0.0, 0.0),
                                           'right': (0.025, 0.0, 0.0)})  # 1 cm overlap
    listener = ros.node('diagnostics_listener')
    diagnostics = Recorder()
    listener.create_subscription(DiagnosticArray, '/diagnostics', diagnostics,
                                 qos.diagnostics_qos())
    client = ros.node('deadline_client')

    def level_after_queries():
        first = len(diagnostics)
        for _ in range(3):
            assert physics.publish()
        count = len(diagnostics)
        assert ros.spin_until(lambda: len(diagnostics) > count + 1, timeout_sec=10.0)
        values = diagnostics_values(diagnostics.last, 'dftc collision: left-right')
        node = diagnostics_values(diagnostics.last, 'dftc collision')
        # the node's status over the reports of these queries: the worst level, its message
        statuses = [s for m in diagnostics.messages[first:] for s in m.status
                    if s.name == 'dftc collision']
        levels = [int.from_bytes(s.level, 'little') if isinstance(s.level, bytes)
                  else int(s.level) for s in statuses]
        worst = max(range(len(levels)), key=levels.__getitem__)
        node['status'] = (levels[worst], statuses[worst].message)
        return int(values['level_reached']), node

    deep, node = level_after_queries()
    assert node['last_interrupted'] == 'false' and float(node['deadline_s']) == 0.5
    assert node['status'][0] == 0, node['status']
    assert deep == 3  # the full depth of both trees
    floor = float(node['query_floor_s'])
    assert 0.0 < floor < 0.5 and node['deadline_below_floor'] == 'false'
    result, = set_remote_parameters(ros, client, 'collision_node',
                                    [Parameter('deadline', value=1e-6)])
    assert result.successful, result.reason
    shallow, node = level_after_queries()
    assert node['last_interrupted'] == 'true' and float(node['deadline_s']) == 1e-6
    assert shallow < deep
    # 1 us is below any query's floor: accepted, but flagged and warned about
    assert node['deadline_below_floor'] == 'true'
    assert 'is below the minimum query time of this scene' in capfd.readouterr().err
    level, message = node['status']   # WARN, saying why
    assert level == 1 and 'deadline missed in' in message, message
    result, = set_remote_parameters(ros, client, 'collision_node',
                                    [Parameter('deadline', value=0.5)])
    assert result.successful
    depth, node = level_after_queries()
    assert depth == deep
    assert node['status'][0] == 0, node['status']   # judged on the last period: OK again
    assert int(node['deadline_missed']) >= 3          # the counter itself keeps them


def test_invalid_collision_parameters_are_refused(ros, tmp_path, node_cache):
    collision = start_collision(ros, write_scene(tmp_path, two_blobs_scene()), node_cache)
    client = ros.node('parameter_client')
    refused = [
        (Parameter('deadline', value=0.0), 'out of range'),
        (Parameter('deadline', value=-0.001), 'out of range'),
        (Parameter('deadline', value=float('inf')), 'out of range'),
        (Parameter('deadline', value=60.0), 'out of range'),
        (Parameter('budget_mode', value='unlimited'), "one of 'wall', 'tests'"),
        (Parameter('test_budget', value=0), 'out of range'),
        (Parameter('tree_update', value='conservative'), 'read-only'),
    ]
    results = set_remote_parameters(ros, client, 'collision_node', [p for p, _ in refused])
    for (parameter, reason), result in zip(refused, results):
        assert not result.successful, parameter.name
        assert reason in result.reason, (parameter.name, result.reason)
    assert collision.params['deadline'] == 0.002  # the scene's value is kept
    physics = FakePhysics(ros, collision, {'left': (-0.1, 0.0, 0.0), 'right': (0.1, 0, 0)})
    assert physics.publish()  # still answering


def test_bad_states_are_dropped_and_answers_go_on(ros, tmp_path, node_cache, capfd):
    collision = start_collision(ros, write_scene(tmp_path, two_blobs_scene()), node_cache)
    physics = FakePhysics(ros, collision, {'left': (-0.1, 0.0, 0.0), 'right': (0.1, 0, 0)})
    assert physics.publish()
    publisher = physics.publisher
    topic = collision.state_sub.topic_name
    count = collision.rows.total
    header = conv.make_header('world', 5_000_000)
    nan_state = bytearray(physics.state())
    offset = len(nan_state) - 1 - 56 * count  # the points end one byte (is_dense) early
    nan_state[offset + 7 * 8:offset + 8 * 8] = np.array([np.inf]).tobytes()
    bad = [
        (bytes(nan_state), 'not finite'),
        (conv.state_to_cloud(np.zeros((3, 3)), np.zeros((3, 3)), header),
         'wrong number of points'),
        (conv.state_to_cloud(np.zeros((count, 3)), np.zeros((count, 3)), header),
         'missing field'),
        (physics.state(frame='map'), 'another frame'),
    ]
    for message, reason in bad:
        before = collision.guard.dropped.get(topic, 0)
        publisher.publish(message)
        assert ros.spin_until(lambda: collision.guard.dropped.get(topic, 0) > before, 10.0)
        assert reason in collision.guard.last_reason[topic]
    assert physics.publish()
    assert collision.guard.internal_errors == 0
    assert 'dropped a message on /scene_state' in capfd.readouterr().err
    physics.stamp = 0  # a restarted physics node: time goes back, the node starts over
    assert physics.publish()
    assert collision.counters['time_jumps'] == 1


def test_only_the_newest_state_is_answered_and_the_rest_are_counted(ros, tmp_path,
                                                                    node_cache):
    collision = start_collision(ros, write_scene(tmp_path, two_blobs_scene()), node_cache)
    physics = FakePhysics(ros, collision, {'left': (-0.1, 0.0, 0.0), 'right': (0.1, 0, 0)})
    assert physics.publish()
    queries = collision.counters['queries']
    for _ in range(4):  # four states before the node gets a turn: it answers the last one
        physics.publisher.publish(physics.state())
    assert ros.spin_until(lambda: collision.last_answer_stamp_ns == physics.stamp, 10.0)
    ros.spin_for(0.2)
    assert collision.counters['queries'] == queries + 1
    assert collision.counters['steps_unanswered'] == 3
    values = collision.statistics()
    assert values['steps_unanswered'] == 3 and values['queries'] == queries + 1


def test_a_repeated_state_gets_the_same_answer_again_without_a_query(ros, tmp_path,
                                                                     node_cache):
    # the lockstep physics node sends a state again when no answer came (BEST_EFFORT loop)
    collision = start_collision(ros, write_scene(tmp_path, two_blobs_scene()), node_cache)
    physics = FakePhysics(ros, collision, {'left': (-0.1, 0.0, 0.0), 'right': (0.1, 0, 0)})
    answers = []
    physics.node.create_subscription(PointCloud2, 'scene_forces', answers.append,
                                     qos.loop_qos(), raw=True)
    assert ros.spin_until(lambda: collision.forces_pub.get_subscription_count() > 0, 10.0)
    state = physics.state()
    physics.publisher.publish(state)
    assert ros.spin_until(lambda: len(answers) == 1, 10.0)
    queries = collision.counters['queries']
    physics.publisher.publish(state)
    assert ros.spin_until(lambda: len(answers) == 2, 10.0)
    assert answers[1] == answers[0]
    assert collision.counters['queries'] == queries
    assert collision.statistics()['answers_resent'] == 1


def _run_lockstep(ros, path, cache, steps, **physics_parameters):
    collision = start_collision(ros, path, cache, diagnostics_period=0.05)
    physics = start_physics(ros, path, cache, mode='lockstep', real_time_factor=0.0,
                            **physics_parameters)
    assert ros.spin_until(lambda: physics.world.step_index >= steps, timeout_sec=60.0)
    return physics, collision


def test_lockstep_over_ros_equals_the_rosfree_loop(ros, tmp_path, node_cache):
    path = write_scene(tmp_path, two_blobs_scene())
    steps = 40
    physics, collision = _run_lockstep(ros, path, node_cache, steps)
    assert physics.world.step_index == steps
    assert physics.counters['lockstep_timeouts'] == 0
    scene = load_scene(path)
    reference = Simulation(scene, cache=PreparedCache(f'{node_cache}/prepared'))
    reference.warm_up()
    budget = Budget.tests(scene.collision.test_budget)
    contacts = 0
    for _ in range(steps):
        contacts += reference.cycle(budget).answer.contact_count > 0
    assert contacts > 5  # the blobs did touch within these steps
    for index in range(2):
        np.testing.assert_allclose(physics.world.coarse_positions(index),
                                   reference.physics.coarse_positions(index),
                                   rtol=0.0, atol=1e-12)


def test_leave_out_counters_prove_what_did_not_run(ros, tmp_path, node_cache):
    path = write_scene(tmp_path, leave_out_scene())
    physics, collision = _run_lockstep(ros, path, node_cache, 30)
    soft, wall, ball = physics.objects
    assert collision.prepared[2].tree is None  # the ball is in no pair: no tree built
    assert [o.name for o in collision.objects] == ['soft', 'wall']
    assert collision.count_subscribers('ball/coarse_state') == 0  # nobody needs them
    assert collision.rows.indices == [0, 1]  # the scene state carries soft and wall
    assert ball.counts['states_published'] == 0
    listener = ros.node('leave_out_listener')
    diagnostics = Recorder()
    listener.create_subscription(DiagnosticArray, '/diagnostics', diagnostics,
                                 qos.diagnostics_qos())
    assert ros.spin_until(lambda: diagnostics_values(diagnostics.last or DiagnosticArray(),
                                                     'dftc collision') is not None, 10.0)
    node = diagnostics_values(diagnostics.last, 'dftc collision')
    queries = int(node['queries'])
    assert queries >= 30
    assert int(node['pairs_ruled_out']) == queries and int(node['pairs_traversed']) == 0
    pair = diagnostics_values(diagnostics.last, 'dftc collision: soft-wall')
    assert int(pair['traversed']) == 0 and int(pair['ruled_out']) == queries
    objects = {name: diagnostics_values(diagnostics.last, f'dftc collision: {name}')
               for name in ('soft', 'wall', 'ball')}
    assert objects['ball']['sphere_tree'] == 'false' and objects['ball']['tree_updates'] == '0'
    assert int(objects['soft']['tree_updates']) == queries
    assert int(objects['wall']['tree_updates']) == 1  # static: placed once
    assert objects['soft']['markers_published'] == '0'
    assert physics.world.counters.fem_steps == [physics.world.step_index, 0, 0]
    assert soft.counts['forces_applied'] == physics.world.step_index
    # Markers only while someone listens.
    markers = Recorder()
    listener.create_subscription(MarkerArray, 'soft/spheres', markers, qos.markers_qos())
    assert ros.spin_until(lambda: len(markers) >= 3, timeout_sec=10.0)
    assert collision.objects[0].counts['markers_published'] >= 3
    assert collision.objects[1].counts['markers_published'] == 0


def test_contact_spheres_go_out_at_most_at_marker_rate(ros, tmp_path, node_cache):
    path = write_scene(tmp_path, two_blobs_scene())
    collision = start_collision(ros, path, node_cache, marker_rate=10.0)
    physics = start_physics(ros, path, node_cache, mode='lockstep', real_time_factor=0.0)
    listener = ros.node('spheres_listener')
    markers = Recorder()
    listener.create_subscription(MarkerArray, 'left/spheres', markers, qos.markers_qos())
    assert ros.spin_until(lambda: len(markers) >= 2, timeout_sec=20.0)
    left = collision.objects[0]
    queries, published, started = (collision.counters['queries'],
                                   left.counts['markers_published'], markers.times[-1])
    ros.spin_for(1.0)
    elapsed = markers.times[-1] - started
    assert collision.counters['queries'] - queries > 30  # far more answers than markers
    assert 1 <= left.counts['markers_published'] - published <= 10.0 * elapsed + 2
    assert physics.world.step_index > 30


def test_a_driven_tool_feels_a_wrench_that_grows_with_depth(ros, tmp_path, node_cache):
    path = write_scene(tmp_path, tool_scene())
    physics, collision = _run_lockstep(ros, path, node_cache, 1)
    driver = ros.node('tool_driver')
    commands = driver.create_publisher(PoseStamped, 'tool/pose_command', qos.command_qos())
    wrenches = Recorder()
    driver.create_subscription(WrenchStamped, 'tool/wrench', wrenches, qos.state_qos())
    assert ros.wait_for_subscribers(commands)
    block_top, tool_reach = 0.03, 0.016  # capsule: half length + radius below its centre
    forces = []
    for depth in (-0.002, 0.001, 0.002, 0.003):
        command = PoseStamped(header=conv.make_header('world', 0))
        command.pose.position.z = block_top + tool_reach - depth
        command.pose.orientation.w = 1.0
        received = physics.objects[1].counts['commands_received']
        commands.publish(command)
        assert ros.spin_until(
            lambda: physics.objects[1].counts['commands_received'] > received, 10.0)
        steps = physics.world.step_index
        assert ros.spin_until(lambda: physics.world.step_index >= steps + 150, 60.0)
        recent = [conv.wrench_to_arrays(m)[0] for m in wrenches.messages[-20:]]
        forces.append(np.mean([f[2] for f in recent]))
    assert forces[0] == 0.0  # above the block: no contact
    assert 0.0 < forces[1] < forces[2] < forces[3]  # pushed up harder the deeper it goes


def test_free_running_loop_applies_the_newest_answers(ros, tmp_path, node_cache):
    path = write_scene(tmp_path, two_blobs_scene(gap=0.01))
    collision = start_collision(ros, path, node_cache)
    physics = start_physics(ros, path, node_cache, real_time_factor=0.0,
                            stale_force_steps=5)
    assert ros.spin_until(lambda: physics.world.time >= 0.08, timeout_sec=60.0)
    left, right = physics.objects
    assert collision.counters['queries'] > 0 and physics.latency.count > 0
    assert left.counts['forces_applied'] > 0 and right.counts['forces_applied'] > 0
    # every step either applied fresh-enough forces or counted them as stale, none silently
    steps = physics.world.step_index
    assert left.counts['forces_applied'] + left.counts['stale_forces'] <= steps
    assert collision.world.counters.pairs_traversed > 0
    assert physics.guard.internal_errors == collision.guard.internal_errors == 0
    assert physics.counters['lockstep_timeouts'] == 0


def _three_blobs_scene():
    scene = two_blobs_scene()
    scene['name'] = 'test_three_blobs'
    left, right = scene['objects']
    left['pose']['position'][0] = -0.064
    right['pose']['position'][0] = 0.064
    scene['objects'] = [left, blob('middle', (0.0, 0.0, 0.0), seed=3), right]
    scene['collision']['pairs'] = [['left', 'middle'], ['middle', 'right']]
    return scene


def test_two_shards_split_the_pairs_and_the_physics_sums_their_answers(
        ros, tmp_path, node_cache):
    from dataclasses import replace

    from dftc_ros.core.world import CollisionWorld, PhysicsWorld, plan_scene, prepare_scene
    from dftc_ros.nodes.collision_node import CollisionNode

    path = write_scene(tmp_path, _three_blobs_scene())
    shards = []
    for k in range(2):
        values = {'scene': str(path), 'cache_dir': node_cache, 'shard': [k, 2]}
        shards.append(ros.add(CollisionNode(
            f'collision_shard_{k}', context=ros.context,
            parameter_overrides=[Parameter(n, value=v) for n, v in values.items()])))
    assert [s.plan.pairs for s in shards] == [((0, 1),), ((1, 2),)]
    steps = 60
    physics = start_physics(ros, path, node_cache, mode='lockstep', real_time_factor=0.0)
    assert ros.spin_until(lambda: physics.world.step_index >= steps, timeout_sec=120.0)
    assert physics.counters['lockstep_timeouts'] == 0 and physics._shard_count == 2
    assert all(s.counters['queries'] >= steps for s in shards)
    assert physics.counters['steps_with_forces'] == physics.world.step_index
    # The same loop without ROS: the two shards' answers summed before each step.
    scene = load_scene(path)
    cache = PreparedCache(f'{node_cache}/prepared')
    plan = plan_scene(scene)
    prepared = prepare_scene(scene, cache, plan)
    worlds = [CollisionWorld(scene, prepared, replace(plan, pairs=s.plan.pairs))
              for s in shards]
    reference = PhysicsWorld(scene, prepared, plan)
    budget = Budget.tests(scene.collision.test_budget)
    middle_pushed = 0
    for _ in range(steps):
        positions, velocities = reference.coarse_states()
        answers = [w.answer(positions, velocities, budget) for w in worlds]
        forces = [answers[0].objects[i].forces + answers[1].objects[i].forces
                  for i in range(3)]
        middle_pushed += all(np.abs(a.objects[1].forces).sum() > 0 for a in answers)
        reference.step(forces)
    assert middle_pushed > 3  # the middle blob felt both shards' contacts at once
    for index in range(3):
        np.testing.assert_allclose(physics.world.coarse_positions(index),
                                   reference.coarse_positions(index), rtol=0.0, atol=1e-9)
