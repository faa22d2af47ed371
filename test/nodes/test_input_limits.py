"""Input bounds of both nodes over ROS (issue 11: D1, D3, D6, D7, D8 and the force bound).

A test node plays the other half; each hostile message must be dropped with its reason,
counted and logged briefly, and the node must go on.
"""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import codec  # noqa: E402, I100
from dftc_ros.nodes import conversions as conv  # noqa: E402
from dftc_ros.nodes import qos, topics  # noqa: E402
from dftc_ros.nodes.scene_messages import SceneForcesWriter, SceneStateWriter  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from node_scenes import diagnostics_values, Recorder  # noqa: E402
from node_scenes import set_remote_parameters, start_collision, start_physics  # noqa: E402
from node_scenes import tool_scene, two_blobs_scene, write_scene  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

pytestmark = pytest.mark.ros


def _pose(x, y, z, stamp_ns, frame='world'):
    message = PoseStamped(header=conv.make_header(frame, stamp_ns))
    message.pose.position.x, message.pose.position.y, message.pose.position.z = x, y, z
    message.pose.orientation.w = 1.0
    return message


def _send(ros, node, publisher, subscription, message, reason):
    """Publish ``message`` and wait until ``node`` dropped it for ``reason``."""
    topic = subscription.topic_name
    before = node.guard.dropped.get(topic, 0)
    publisher.publish(message)
    assert ros.spin_until(lambda: node.guard.dropped.get(topic, 0) > before, 10.0), reason
    assert reason in node.guard.last_reason[topic], node.guard.last_reason[topic]
    return node.guard.last_reason[topic]


def test_pose_commands_one_nanosecond_apart_or_from_the_future_are_dropped(
        ros, tmp_path, node_cache):
    physics = start_physics(ros, write_scene(tmp_path, tool_scene()), node_cache,
                            real_time_factor=0.0)
    block, tool = physics.objects
    driver = ros.node('hostile_driver')
    commands = driver.create_publisher(PoseStamped, 'tool/pose_command', qos.command_qos())
    assert ros.wait_for_subscribers(commands)
    assert ros.spin_until(lambda: physics.world.step_index >= 5, timeout_sec=20.0)
    body = physics.world.bodies[tool.index]
    now = physics.world.step_index * 1_000_000
    commands.publish(_pose(0.0, 0.0, 0.06, now))
    assert ros.spin_until(lambda: tool.counts['commands_received'] == 1, 10.0)
    _send(ros, physics, commands, tool.command_sub, _pose(0.005, 0.0, 0.06, now + 1),
          'max_command_speed')  # 5 mm in 1 ns
    assert np.abs(body.linear).max() == 0.0
    _send(ros, physics, commands, tool.command_sub,
          _pose(0.0, 0.0, 0.06, conv.MAX_STAMP_NANOSECONDS), 'ahead of the simulated time')
    _send(ros, physics, commands, tool.command_sub, _pose(0.0, 0.0, 0.06, now - 1),
          'older than the command already held')
    _send(ros, physics, commands, tool.command_sub, _pose(2e4, 0.0, 0.06, now + 5_000_000),
          'max_coordinate')
    assert tool.counts['commands_received'] == 1
    # a sane stream (0.1 m/s, every 2 ms) is followed and gives its velocity
    for k in range(1, 4):
        commands.publish(_pose(0.0002 * k, 0.0, 0.06, now + 2_000_000 * k))
        assert ros.spin_until(lambda: tool.counts['commands_received'] == 1 + k, 10.0)
    np.testing.assert_allclose(body.linear, [0.1, 0.0, 0.0], atol=1e-6)
    assert physics.guard.internal_errors == 0


def _forces(node, force, frame='world', stamp_ns=0):
    """Return a serialized scene_forces answer pushing every vertex by ``force`` (N)."""
    writer = SceneForcesWriter(node.rows, frame, topics.SCENE_FORCES)
    counts = dict(zip(node.rows.indices, node.rows.counts))
    forces = [np.tile(force, (counts.get(i, 0), 1)).astype(np.float64)
              for i in range(len(node.objects))]
    return writer.serialize(stamp_ns, forces)


def test_implausible_forces_and_foreign_or_huge_frames_are_dropped(
        ros, tmp_path, node_cache, capfd):
    physics = start_physics(ros, write_scene(tmp_path, tool_scene()), node_cache,
                            real_time_factor=0.0)
    block, tool = physics.objects
    driver = ros.node('force_driver')
    forces = driver.create_publisher(PointCloud2, topics.SCENE_FORCES, qos.state_qos())
    commands = driver.create_publisher(PoseStamped, 'tool/pose_command', qos.command_qos())
    assert ros.wait_for_subscribers(forces) and ros.wait_for_subscribers(commands)
    assert ros.spin_until(lambda: physics.world.step_index >= 5, timeout_sec=20.0)
    _send(ros, physics, forces, physics.forces_sub, _forces(physics, (0.0, 0.0, 1e3)),
          'max_force_per_vertex')
    _send(ros, physics, forces, physics.forces_sub, _forces(physics, (0.0, 0.0, 0.1), 'map'),
          'forces is in another frame')
    long_frame = 'f' * 300  # beyond max_frame_id_length (256), decoded and refused by it
    reason = _send(ros, physics, forces, physics.forces_sub,
                   _forces(physics, (0, 0, 0.1), long_frame), 'max_frame_id_length 256')
    assert len(reason) < 500
    huge = 'f' * 100_000  # beyond anything the codec reads: refused unread
    reason = _send(ros, physics, forces, physics.forces_sub, _forces(physics, (0, 0, 0.1), huge),
                   'frame_id too long')
    assert 'max_frame_id_length' in reason and len(reason) < 500
    reason = _send(ros, physics, commands, tool.command_sub, _pose(0.0, 0.0, 0.06, 0, huge),
                   'frame_id too long')
    assert len(reason) < 500
    for _ in range(20):  # a flood: the log stays short (throttled, values shortened)
        commands.publish(_pose(0.0, 0.0, 0.06, 0, huge))
        forces.publish(_forces(physics, (0, 0, 0.1), huge))
    ros.spin_for(0.5)
    assert len(capfd.readouterr().err) < 20_000
    assert block.counts['forces_applied'] == 0 and physics.guard.internal_errors == 0
    assert block.counts['forces_received'] == 0
    ros.node('second_driver').create_publisher(PoseStamped, 'tool/pose_command',
                                               qos.command_qos())
    assert ros.spin_until(lambda: physics.publisher_watch.check(), 10.0)  # D5
    assert physics.publisher_watch.extra == {tool.command_sub.topic_name: 2}
    good = _forces(physics, (0.0, 0.0, 0.1), stamp_ns=physics.world.step_index * 1_000_000)
    forces.publish(good)
    assert ros.spin_until(lambda: block.counts['forces_received'] >= 1, 10.0)
    client = ros.node('frame_client')
    result, = set_remote_parameters(ros, client, 'physics_node',
                                    [Parameter('frame_id', value='a' * 300)])
    assert not result.successful and 'max_frame_id_length' in result.reason


def _big_endian_flagged(data):
    """Return the serialized cloud ``data`` with its ``is_bigendian`` flag set."""
    message = deserialize_message(data, PointCloud2)
    message.is_bigendian = True
    return message


def test_huge_or_byte_swapped_states_are_refused_at_the_input_check(
        ros, tmp_path, node_cache):
    collision = start_collision(ros, write_scene(tmp_path, two_blobs_scene()), node_cache)
    driver = ros.node('state_driver')
    states = driver.create_publisher(PointCloud2, topics.SCENE_STATE, qos.state_qos())
    assert ros.wait_for_subscribers(states)
    subscription = collision.state_sub
    writer = SceneStateWriter(collision.rows, 'world', topics.SCENE_STATE)
    rest = [collision.prepared[i].coarse.vertices for i in (0, 1)]

    def state(stamp_ns, scale=1.0, offset=0.1, speed=0.0):
        positions = [rest[i] * (scale if i == 0 else 1.0) + [offset * (2 * i - 1), 0.0, 0.0]
                     for i in (0, 1)]
        velocities = [np.zeros_like(p) for p in positions]
        velocities[0][0, 0] = speed
        return writer.serialize(stamp_ns, positions, velocities)

    queries = collision.counters['queries']
    states.publish(state(2_000_000))
    assert ros.spin_until(lambda: collision.counters['queries'] > queries, 10.0)
    _send(ros, collision, states, subscription, state(1_000_000, 1e300 / 0.05),
          'beyond max_coordinate')
    # little-endian bytes flagged big-endian: refused by the layout check
    _send(ros, collision, states, subscription, _big_endian_flagged(state(1_000_000)),
          'big-endian points')
    # big-endian bytes flagged little-endian: the values read are absurd or not finite
    swapped = bytearray(state(1_000_000))
    start = len(swapped) - 1 - collision.rows.total * codec.SCENE_STATE_LAYOUT.point_step
    words = np.frombuffer(swapped, dtype='<f8', offset=start,
                          count=collision.rows.total * codec.SCENE_STATE_LAYOUT.stride)
    floats = words.reshape(collision.rows.total, -1)[:, :3]
    floats[:] = floats.byteswap()
    reason = _send(ros, collision, states, subscription, bytes(swapped), '')
    assert 'beyond max_coordinate' in reason or 'not finite' in reason, reason
    _send(ros, collision, states, subscription, state(1_000_000, speed=1e300),
          'beyond max_state_speed')
    assert collision.counters['time_jumps'] == 0  # refused before the stamp was looked at
    assert collision.guard.internal_errors == 0
    queries = collision.counters['queries']
    states.publish(state(3_000_000))
    assert ros.spin_until(lambda: collision.counters['queries'] > queries, 10.0)


def test_collision_node_takes_an_integer_deadline(ros, tmp_path, node_cache):
    collision = start_collision(ros, write_scene(tmp_path, two_blobs_scene()), node_cache)
    client = ros.node('deadline_client')
    result, = set_remote_parameters(ros, client, 'collision_node',
                                    [Parameter('deadline', value=1)])
    assert result.successful, result.reason
    assert collision.params['deadline'] == 1.0
    assert isinstance(collision.get_parameter('deadline').value, float)


def test_a_second_source_on_a_single_source_topic_is_reported(ros, tmp_path, node_cache, capfd):
    collision = start_collision(ros, write_scene(tmp_path, two_blobs_scene()), node_cache,
                                diagnostics_period=0.05)
    listener = ros.node('diagnostics_listener')
    diagnostics = Recorder()
    listener.create_subscription(DiagnosticArray, '/diagnostics', diagnostics,
                                 qos.diagnostics_qos())
    first = ros.node('physics_one').create_publisher(PointCloud2, topics.SCENE_STATE,
                                                     qos.state_qos())
    assert ros.wait_for_subscribers(first)
    ros.spin_for(0.3)
    assert collision.publisher_watch.extra == {}
    second = ros.node('physics_two').create_publisher(PointCloud2, topics.SCENE_STATE,
                                                      qos.state_qos())
    assert ros.wait_for_subscribers(second)

    def reported():
        values = diagnostics.last and diagnostics_values(diagnostics.last, 'dftc collision')
        return values and values.get('topics_with_extra_publishers') == '1'

    assert ros.spin_until(reported, timeout_sec=10.0)
    values = diagnostics_values(diagnostics.last, 'dftc collision')
    assert values['publishers /scene_state'] == '2'
    status = next(s for s in diagnostics.last.status if s.name == 'dftc collision')
    assert conv.status_level(status) == 1
    assert '/scene_state has 2 publishers' in capfd.readouterr().err


def test_scene_checks_take_every_row_at_once_and_name_the_vertex_within_its_object():
    from dftc_ros.nodes import input_limits as limits
    from dftc_ros.nodes.scene_messages import SceneRows

    rows = SceneRows([0, 2], [3, 4])
    params = {'max_coordinate': 1.0, 'max_state_speed': 2.0, 'max_force_per_vertex': 5.0}
    positions, velocities, forces = np.zeros((7, 3)), np.zeros((7, 3)), np.ones((7, 3))
    limits.check_scene_state(positions, velocities, rows, params, '/scene_state')
    limits.check_scene_forces(forces, rows, params, '/scene_forces')
    velocities[4, 1] = 3.0  # second object, its vertex 1
    with pytest.raises(conv.MessageError, match=r'velocities\[1, 1\] = 3 m/s is beyond '
                       'max_state_speed'):
        limits.check_scene_state(positions, velocities, rows, params, '/scene_state')
    forces[5] = [0.0, 0.0, 6.0]  # second object, its vertex 2
    with pytest.raises(conv.MessageError, match='force on vertex 2 is 6 N'):
        limits.check_scene_forces(forces, rows, params, '/scene_forces')
    positions[0, 0] = np.nan
    with pytest.raises(conv.MessageError, match=r'positions\[0, 0\]'):
        limits.check_scene_state(positions, np.zeros((7, 3)), rows, params, '/scene_state')
    # the largest component decides at a glance only below bound / sqrt(3); above it the
    # norm does: (0.57, 0.57, 0.57) x 5 N has a norm of 4.94 N, (0.6, 0.6, 0.6) x 5 N of 5.2 N
    forces = np.zeros((7, 3))
    forces[1] = [4.99, 0.0, 0.0]
    forces[2] = [0.57 * 5.0] * 3
    limits.check_scene_forces(forces, rows, params, '/scene_forces')
    forces[6] = [0.6 * 5.0] * 3  # second object, its vertex 3
    with pytest.raises(conv.MessageError, match='force on vertex 3 is 5.196'):
        limits.check_scene_forces(forces, rows, params, '/scene_forces')
    forces[6] = [0.0, np.nan, 0.0]
    with pytest.raises(conv.MessageError, match='force on vertex 3'):
        limits.check_scene_forces(forces, rows, params, '/scene_forces')


def test_pose_commands_are_taken_as_bytes_broken_ones_dropped_good_ones_move_the_tool(
        ros, tmp_path, node_cache):
    # the node decodes the serialized command itself (no message object): broken bytes are
    # dropped naming the field, a good command still moves the tool
    physics = start_physics(ros, write_scene(tmp_path, tool_scene()), node_cache,
                            real_time_factor=0.0)
    block, tool = physics.objects
    assert tool.command_sub.raw
    driver = ros.node('byte_driver')
    commands = driver.create_publisher(PoseStamped, 'tool/pose_command', qos.command_qos())
    assert ros.wait_for_subscribers(commands)
    good = serialize_message(_pose(0.004, -0.002, 0.07, 0))
    _send(ros, physics, commands, tool.command_sub, good[:-8], 'wrong size for a PoseStamped')
    _send(ros, physics, commands, tool.command_sub, b'\x00\x00\x00\x00' + good[4:],
          'not a little-endian CDR PoseStamped')
    assert tool.counts['commands_received'] == 0
    commands.publish(good)
    assert ros.spin_until(lambda: tool.counts['commands_received'] == 1, 10.0)
    body = physics.world.bodies[tool.index]
    np.testing.assert_allclose(body.position, [0.004, -0.002, 0.07])
    assert physics.guard.internal_errors == 0
