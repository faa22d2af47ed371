"""The physics node in-process: topics, lockstep, stale forces, leave-out counters, bad input.

A test node plays the collision node where one is needed, so these tests control exactly
which answer arrives when.
"""

import time

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.core.errors import DftcError  # noqa: E402, I100
from dftc_ros.nodes import codec  # noqa: E402
from dftc_ros.nodes import conversions as conv  # noqa: E402
from dftc_ros.nodes import qos  # noqa: E402
from dftc_ros.nodes.scene_messages import SceneForcesWriter, SceneRows  # noqa: E402
from dftc_ros.nodes.scene_messages import SceneStateReader  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from node_scenes import diagnostics_values, leave_out_scene, Recorder  # noqa: E402
from node_scenes import set_remote_parameters, start_physics, tool_scene  # noqa: E402
from node_scenes import two_blobs_scene, write_scene  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from shape_msgs.msg import Mesh  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

pytestmark = pytest.mark.ros


def test_topology_is_sent_once_and_reaches_a_late_subscriber(ros, tmp_path, node_cache):
    physics = start_physics(ros, write_scene(tmp_path, two_blobs_scene()), node_cache,
                            real_time_factor=0.0)
    assert ros.spin_until(lambda: physics.world.step_index >= 20, timeout_sec=20.0)
    late = ros.node('late_viewer')
    meshes = Recorder()
    late.create_subscription(Mesh, 'right/mesh', meshes, qos.topology_qos())
    assert ros.spin_until(lambda: meshes.messages, timeout_sec=10.0)
    vertices, faces = conv.mesh_to_arrays(meshes.last)
    dense = physics.world.prepared[1].dense
    np.testing.assert_allclose(vertices, dense.vertices)
    np.testing.assert_array_equal(faces, dense.faces)
    ros.spin_for(0.3)
    assert len(meshes) == 1


def test_dense_points_flow_only_while_subscribed(ros, tmp_path, node_cache):
    physics = start_physics(ros, write_scene(tmp_path, two_blobs_scene()), node_cache,
                            real_time_factor=0.0)
    counters = physics.world.counters
    assert ros.spin_until(lambda: physics.world.step_index >= 20, timeout_sec=20.0)
    assert counters.dense_updates == [0, 0]
    viewer = ros.node('dense_viewer')
    clouds = Recorder()
    subscription = viewer.create_subscription(PointCloud2, 'left/dense_points', clouds,
                                              qos.dense_cloud_qos())
    assert ros.spin_until(lambda: len(clouds) >= 5, timeout_sec=10.0)
    count = physics.world.prepared[0].dense.vertices.shape[0]
    points = conv.cloud_to_points(clouds.last, expected_count=count)  # refuses NaN/inf
    assert points.shape == (count, 3)
    coarse = physics.world.coarse_positions(0)
    # the dense surface has the coarse model's size; the cloud is from a few steps before
    # the state read now (the sim runs on at full speed), so its place may trail by the
    # distance the blob travelled meanwhile (it flies at 0.5 m/s, slower after contact)
    np.testing.assert_allclose(np.ptp(points, axis=0), np.ptp(coarse, axis=0), atol=0.01)
    travelled = 0.5 * max(0.0, physics.world.step_index * 1e-3
                          - conv.time_to_nanoseconds(clouds.last.header.stamp) * 1e-9)
    assert np.linalg.norm(points.mean(axis=0) - coarse.mean(axis=0)) < 0.01 + travelled
    left = physics.objects[0]
    assert counters.dense_updates[1] == 0  # nobody asked for the right blob's dense mesh
    assert counters.dense_updates[0] == left.counts['dense_published'] >= 5
    viewer.destroy_subscription(subscription)
    assert ros.spin_until(lambda: left.dense_pub.get_subscription_count() == 0, 10.0)
    ros.spin_for(0.1)
    published = left.counts['dense_published']
    steps = physics.world.step_index
    assert ros.spin_until(lambda: physics.world.step_index >= steps + 20, timeout_sec=20.0)
    assert left.counts['dense_published'] == published == counters.dense_updates[0]


def test_surface_markers_flow_only_while_subscribed_at_marker_rate(
        ros, tmp_path, node_cache):
    physics = start_physics(ros, write_scene(tmp_path, two_blobs_scene()), node_cache,
                            real_time_factor=0.0, marker_rate=10.0)
    assert ros.spin_until(lambda: physics.world.step_index >= 20, timeout_sec=20.0)
    left, right = physics.objects
    assert left.counts['markers_published'] == right.counts['markers_published'] == 0
    viewer = ros.node('rviz_standin')
    markers = Recorder()
    viewer.create_subscription(Marker, 'right/surface_marker', markers, qos.markers_qos())
    assert ros.spin_until(lambda: len(markers) >= 3, timeout_sec=10.0)
    started = time.monotonic()
    assert ros.spin_until(lambda: len(markers) >= 6, timeout_sec=10.0)
    elapsed = time.monotonic() - started
    marker = markers.last
    assert marker.type == Marker.TRIANGLE_LIST and marker.ns == 'right'
    faces = physics.world.prepared[1].coarse.surface_faces
    assert len(marker.points) == 3 * faces.shape[0]
    corners = np.array([[p.x, p.y, p.z] for p in marker.points])
    assert np.isfinite(corners).all()
    coarse = physics.world.coarse_positions(1)
    assert np.all(corners.min(axis=0) >= coarse.min(axis=0) - 1e-9)
    # at 10 Hz: three more markers took at least about two periods, while the physics ran
    # hundreds of steps
    assert elapsed > 0.15
    assert right.counts['markers_published'] < physics.world.step_index / 10
    assert left.counts['markers_published'] == 0  # nobody listens to the left blob


def test_publish_dense_always_and_never_override_the_subscription_rule(ros, tmp_path,
                                                                       node_cache):
    physics = start_physics(ros, write_scene(tmp_path, two_blobs_scene()), node_cache,
                            real_time_factor=0.0, publish_dense='always', dense_rate=50.0)
    assert ros.spin_until(lambda: min(physics.world.counters.dense_updates) >= 5, 20.0)
    # at its own rate, not every step: nobody listens, the physics runs far faster
    assert physics.world.step_index > 2 * max(physics.world.counters.dense_updates)
    client = ros.node('dense_policy_client')
    result, = set_remote_parameters(ros, client, 'physics_node',
                                    [Parameter('publish_dense', value='never')])
    assert result.successful, result.reason
    viewer = ros.node('dense_viewer')
    clouds = Recorder()
    viewer.create_subscription(PointCloud2, 'left/dense_points', clouds, qos.dense_cloud_qos())
    ros.spin_for(0.2)
    updates = list(physics.world.counters.dense_updates)
    steps = physics.world.step_index
    assert ros.spin_until(lambda: physics.world.step_index >= steps + 20, timeout_sec=20.0)
    assert physics.world.counters.dense_updates == updates


def test_rigid_and_static_objects_run_no_fem_and_report_it(ros, tmp_path, node_cache):
    physics = start_physics(ros, write_scene(tmp_path, leave_out_scene()), node_cache,
                            real_time_factor=0.0, diagnostics_period=0.05)
    wall_start = physics.world.coarse_positions(1)
    ball_start = physics.world.coarse_positions(2)
    listener = ros.node('diagnostics_listener')
    diagnostics = Recorder()
    listener.create_subscription(DiagnosticArray, '/diagnostics', diagnostics,
                                 qos.diagnostics_qos())
    assert ros.spin_until(lambda: physics.world.step_index >= 30 and len(diagnostics) >= 2,
                          timeout_sec=20.0)
    values = {name: diagnostics_values(diagnostics.last, f'dftc physics: {name}')
              for name in ('soft', 'wall', 'ball')}
    assert values['soft']['dynamics'] == 'fem' and int(values['soft']['fem_steps']) > 0
    assert int(values['soft']['rigid_steps']) == 0
    for key in ('blowups', 'refused_steps', 'adapted_steps'):
        assert int(values['soft'][key]) == 0
    for name in ('wall', 'ball'):
        assert int(values[name]['fem_steps']) == 0
    assert values['wall']['dynamics'] == 'static' and int(values['wall']['pose_updates']) == 0
    assert int(values['wall']['rigid_steps']) == 0
    assert values['ball']['dynamics'] == 'rigid' and int(values['ball']['rigid_steps']) > 0
    assert values['ball']['sphere_tree'] == 'false'  # in no collision pair
    for name in values:  # no collision node: no state, no dense mesh, no pose is published
        for key in ('states_published', 'dense_published', 'poses_published',
                    'dense_updates'):
            assert values[name][key] == '0', (name, key)
    np.testing.assert_array_equal(physics.world.coarse_positions(1), wall_start)
    rise = physics.world.coarse_positions(2) - ball_start  # the ball moves up at 0.1 m/s
    np.testing.assert_allclose(rise, [[0.0, 0.0, 0.1 * physics.world.time]] * len(rise),
                               atol=1e-9)


class FakeCollision:
    """Answers the physics node's scene states as a collision node would, on request."""

    def __init__(self, ros, physics, force_per_vertex):
        self.node = ros.node('fake_collision')
        self.answering = True
        self.rows = physics.rows
        self.names = [physics.objects[i].name for i in self.rows.indices]
        self.force_per_vertex = {name: np.asarray(f, dtype=float)
                                 for name, f in force_per_vertex.items()}
        self.stamps = []
        self.reader = SceneStateReader(self.rows)
        self.writer = SceneForcesWriter(self.rows, 'world')
        self.publisher = self.node.create_publisher(PointCloud2, 'scene_forces',
                                                    qos.loop_qos())
        self.node.create_subscription(PointCloud2, 'scene_state', self._answer,
                                      qos.loop_qos(), raw=True)

    def _answer(self, data):
        stamp, _, positions, _ = self.reader.parse(data)
        self.stamps.append(stamp)
        if not self.answering:
            return
        forces = [None] * (max(self.rows.indices) + 1)
        for index, name, p in zip(self.rows.indices, self.names, positions):
            forces[index] = np.tile(self.force_per_vertex[name], (p.shape[0], 1))
        self.publisher.publish(self.writer.serialize(stamp, forces))


def test_lockstep_waits_for_each_answer_then_notices_a_lost_collision_node(
        ros, tmp_path, node_cache, capfd):
    physics = start_physics(ros, write_scene(tmp_path, two_blobs_scene()), node_cache,
                            mode='lockstep', real_time_factor=0.0, lockstep_timeout=60.0,
                            stale_force_steps=2)
    ros.spin_for(0.5)
    assert physics.world.step_index == 0  # no collision node: it waits, stepping nothing
    assert physics._tick_timer.is_canceled()  # and polls nothing: answers start the steps
    fake = FakeCollision(ros, physics, {'left': (0.0, 0.0, 0.02), 'right': (0.0, 0.0, 0.0)})
    assert ros.spin_until(lambda: physics.world.step_index >= 15, timeout_sec=30.0)
    fake.answering = False
    steps = physics.world.step_index
    ros.spin_for(0.3)
    assert physics.world.step_index == steps  # the unanswered state holds the loop
    assert physics.counters['lockstep_timeouts'] == 0
    assert fake.stamps == [k * 1_000_000 for k in range(len(fake.stamps))]  # each state once
    left, right = physics.objects
    assert left.counts['forces_applied'] == right.counts['forces_applied'] == steps
    assert physics.counters['steps_with_forces'] == steps
    assert physics.world.coarse_velocities(0)[:, 2].mean() > 0.0  # pushed up by +z forces
    assert abs(physics.world.coarse_velocities(1)[:, 2].mean()) < 1e-9
    client = ros.node('timeout_client')
    result, = set_remote_parameters(ros, client, 'physics_node',
                                    [Parameter('lockstep_timeout', value=0.05)])
    assert result.successful, result.reason
    # Lost after one timeout: logged once, counted, and the physics steps on by itself.
    assert ros.spin_until(lambda: physics.world.step_index >= steps + 30, timeout_sec=30.0)
    assert physics.counters['lockstep_timeouts'] == 1
    assert physics.counters['collision_lost'] == 1
    # Forces answer state `steps - 1`: applied while at most 2 steps old, then refused.
    assert left.counts['forces_applied'] == steps + 2
    assert left.counts['stale_forces'] >= 20
    assert capfd.readouterr().err.count('collision node lost') == 1
    # It answers again: counted, and lockstep resumes with fresh (0 steps old) forces.
    fake.answering = True
    assert ros.spin_until(lambda: physics.counters['collision_returned'] == 1, 30.0)
    ros.spin_for(0.1)
    applied, stale = left.counts['forces_applied'], left.counts['stale_forces']
    assert ros.spin_until(lambda: left.counts['forces_applied'] >= applied + 20, 30.0)
    assert left.counts['stale_forces'] == stale  # in lockstep again: every answer is fresh
    assert physics.counters['collision_lost'] == 1
    stats = physics.statistics()
    # between an answer and the next step the held forces answer the previous state
    assert stats['forces_age_steps'] <= 1 and stats['collision_lost_now'] is False


def test_free_running_applies_forces_up_to_stale_force_steps_old(ros, tmp_path, node_cache):
    # slow enough (one step per 20 ms of wall time) that the answer arrives within a step
    physics = start_physics(ros, write_scene(tmp_path, two_blobs_scene()), node_cache,
                            real_time_factor=0.05, stale_force_steps=3)
    fake = FakeCollision(ros, physics, {'left': (0.0, 0.0, 0.01), 'right': (0.0, 0.0, 0.0)})
    fake.answering = False
    assert ros.spin_until(lambda: len(fake.stamps) >= 2, timeout_sec=30.0)
    # answer exactly one state, then watch the physics use it for 3 more steps only
    stamp = physics._stamp_ns
    forces = [np.tile((0.0, 0.0, 0.01), (c, 1)) for c in physics.rows.counts]
    fake.publisher.publish(fake.writer.serialize(stamp, forces))
    left = physics.objects[0]
    assert ros.spin_until(lambda: left.counts['stale_forces'] >= 5, timeout_sec=30.0)
    assert left.counts['forces_applied'] == 4  # ages 0, 1, 2 and 3 steps
    assert physics.counters['steps_with_forces'] == 4


def test_real_time_factor_caps_the_pace(ros, tmp_path, node_cache):
    physics = start_physics(ros, write_scene(tmp_path, two_blobs_scene()), node_cache,
                            real_time_factor=0.2)
    start_sim, start_wall = physics.world.time, time.monotonic()
    ros.spin_for(1.0)
    elapsed = time.monotonic() - start_wall
    assert 0.0 < physics.world.time - start_sim <= 0.2 * elapsed + 0.002


def _scene_forces(physics, stamp_ns, poke=None):
    """Return serialized scene forces (zeros) for ``physics``; ``poke``: (float index, value)."""
    writer = SceneForcesWriter(physics.rows, 'world')
    forces = [np.zeros((o.vertex_count, 3)) for o in physics.objects]
    data = bytearray(writer.serialize(stamp_ns, forces))
    if poke is not None:
        offset = writer._writer.data_offset
        stride = codec.SCENE_FORCES_LAYOUT.stride
        view = np.frombuffer(data, dtype='<f8', offset=offset, count=stride * physics.rows.total)
        view[poke[0]] = poke[1]
    return bytes(data)


def test_bad_input_messages_are_dropped_with_a_reason_and_the_node_goes_on(
        ros, tmp_path, node_cache, capfd):
    physics = start_physics(ros, write_scene(tmp_path, tool_scene()), node_cache,
                            real_time_factor=0.0)
    block, tool = physics.objects
    total = physics.rows.total
    driver = ros.node('bad_driver')
    forces = driver.create_publisher(PointCloud2, 'scene_forces', qos.state_qos())
    commands = driver.create_publisher(PoseStamped, 'tool/pose_command', qos.command_qos())
    assert ros.wait_for_subscribers(forces) and ros.wait_for_subscribers(commands)
    assert ros.spin_until(lambda: physics.world.step_index >= 5, timeout_sec=20.0)

    def pose(x, y, z, q=(0.0, 0.0, 0.0, 1.0), frame='world'):
        message = PoseStamped(header=conv.make_header(frame, 0))
        message.pose.position.x, message.pose.position.y, message.pose.position.z = x, y, z
        o = message.pose.orientation
        o.x, o.y, o.z, o.w = q
        return message

    header = conv.make_header('world', 0)
    other_scene = SceneForcesWriter(SceneRows([0, 1], [total - 3, 3]), 'world')
    bad = [
        (forces, physics.forces_sub, _scene_forces(physics, 0, poke=(5, np.nan)), 'not finite'),
        (forces, physics.forces_sub, conv.arrays_to_cloud(
            header, ('fx', 'fy', 'fz'), np.zeros((5, 3)), dtype=np.float64),
         'wrong number of points'),
        (forces, physics.forces_sub, conv.arrays_to_cloud(
            header, ('fx', 'fy', 'fz'), np.zeros((total, 3)), dtype=np.float64),
         'missing field'),
        (forces, physics.forces_sub, other_scene.serialize(0, [np.zeros((total - 3, 3)),
                                                               np.zeros((3, 3))]),
         "differ from this node's scene"),
        (forces, physics.forces_sub, _scene_forces(physics, 10 ** 15),
         'later than the current sim time'),
        (commands, tool.command_sub, pose(float('nan'), 0.0, 0.1), 'not finite'),
        (commands, tool.command_sub, pose(0.0, 0.0, 0.1, q=(0.0, 0.0, 0.0, 0.0)),
         'quaternion is not unit-norm'),
        (commands, tool.command_sub, pose(0.0, 0.0, 0.1, frame='map'), 'another frame'),
    ]
    for publisher, subscription, message, reason in bad:
        topic = subscription.topic_name
        before = physics.guard.dropped.get(topic, 0)
        publisher.publish(message)
        assert ros.spin_until(lambda: physics.guard.dropped.get(topic, 0) > before, 10.0)
        assert reason in physics.guard.last_reason[topic]
    steps = physics.world.step_index
    assert ros.spin_until(lambda: physics.world.step_index > steps + 5, timeout_sec=20.0)
    assert physics.guard.internal_errors == 0
    assert block.counts['forces_applied'] == 0 and tool.counts['commands_received'] == 0
    log = capfd.readouterr().err
    assert 'dropped a message on /scene_forces' in log and 'not finite' in log
    assert 'dropped a message on /tool/pose_command' in log
    # A good command after all that is followed.
    states = Recorder()
    driver.create_subscription(PointCloud2, 'tool/coarse_state', states, qos.state_qos())
    commands.publish(pose(0.01, 0.0, 0.08))
    assert ros.spin_until(lambda: tool.counts['commands_received'] == 1, timeout_sec=10.0)
    assert ros.spin_until(lambda: states.messages and conv.cloud_to_state(
        states.last)[0].mean(axis=0)[2] > 0.07, timeout_sec=10.0)
    positions, velocities = conv.cloud_to_state(states.last)
    np.testing.assert_allclose(positions.mean(axis=0), [0.01, 0.0, 0.08], atol=2e-3)


def test_invalid_parameters_are_refused_and_the_node_keeps_running(ros, tmp_path, node_cache):
    path = write_scene(tmp_path, two_blobs_scene())
    with pytest.raises(DftcError, match='mode'):
        start_physics(ros, path, node_cache, mode='sideways')
    physics = start_physics(ros, path, node_cache, real_time_factor=0.0)
    client = ros.node('parameter_client')
    refused = [
        (Parameter('real_time_factor', value=-1.0), 'out of range'),
        (Parameter('real_time_factor', value=float('nan')), ''),
        (Parameter('mode', value='sideways'), "one of 'free_running', 'lockstep'"),
        (Parameter('frame_id', value=''), 'not a valid frame id'),
        (Parameter('lockstep_timeout', value='soon'), 'type'),
        (Parameter('scene', value='default'), 'read-only'),
    ]
    results = set_remote_parameters(ros, client, 'physics_node', [p for p, _ in refused])
    for (parameter, reason), result in zip(refused, results):
        assert not result.successful, parameter.name
        assert reason in result.reason, (parameter.name, result.reason)
    assert physics.params['real_time_factor'] == 0.0 and physics.params['mode'] == 'free_running'
    result, = set_remote_parameters(ros, client, 'physics_node',
                                    [Parameter('lockstep_timeout', value=2)])  # int -> float
    assert result.successful, result.reason
    assert physics.params['lockstep_timeout'] == 2.0
    steps = physics.world.step_index
    assert ros.spin_until(lambda: physics.world.step_index > steps + 5, timeout_sec=20.0)


def test_clock_drives_sim_time_listeners(ros, tmp_path, node_cache):
    physics = start_physics(ros, write_scene(tmp_path, two_blobs_scene()), node_cache,
                            real_time_factor=0.0)
    listener = ros.node('sim_time_user',
                        parameter_overrides=[Parameter('use_sim_time', value=True)])
    ticks = Recorder()
    listener.create_subscription(Clock, '/clock', ticks, qos.clock_qos())
    assert ros.spin_until(lambda: len(ticks) >= 10, timeout_sec=20.0)
    now = listener.get_clock().now().nanoseconds
    assert now > 0 and now % 1_000_000 == 0  # a whole number of 1 ms steps
    assert now <= physics.world.step_index * 1_000_000


def test_lockstep_with_nothing_to_wait_for_steps_freely(ros, tmp_path, node_cache):
    scene = two_blobs_scene()
    scene['collision']['pairs'] = []  # no pair: no collision answer to wait for
    physics = start_physics(ros, write_scene(tmp_path, scene), node_cache, mode='lockstep',
                            real_time_factor=0.0)
    assert physics._tick_timer.timer_period_ns == 0  # as fast as possible, not a watch tick
    assert ros.spin_until(lambda: physics.world.step_index >= 20, timeout_sec=20.0)
    assert physics.counters['lockstep_timeouts'] == 0
    assert [o.applies_forces for o in physics.objects] == [False, False]


def test_poses_go_out_at_pose_rate_from_the_newest_state_not_every_step(
        ros, tmp_path, node_cache):
    physics = start_physics(ros, write_scene(tmp_path, tool_scene()), node_cache,
                            real_time_factor=0.0, pose_rate=20.0)
    block, tool = physics.objects
    listener = ros.node('pose_listener')
    poses = Recorder()
    listener.create_subscription(PoseStamped, 'tool/pose', poses, qos.state_qos())
    assert ros.spin_until(lambda: len(poses) >= 2, timeout_sec=20.0)
    steps, count, started = physics.world.step_index, len(poses), time.monotonic()
    ros.spin_for(1.0)
    elapsed = time.monotonic() - started
    sent = len(poses) - count
    assert 5 <= sent <= 20.0 * elapsed + 3  # about 20 Hz
    assert physics.world.step_index - steps > 2 * sent  # the physics ran far more steps
    stamp = conv.time_to_nanoseconds(poses.last.header.stamp)
    assert 0 < stamp <= physics.world.step_index * 1_000_000
    assert block.counts['poses_published'] == 0  # nobody listens to the block's pose
    assert physics._listener_timers['marker'].is_canceled()  # no marker listener: no timer
