"""Input bounds of both nodes over ROS (issue 11: D1, D3, D6, D7, D8 and the force bound).

A test node plays the other half; each hostile message must be dropped with its reason,
counted and logged briefly, and the node must go on.
"""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import conversions as conv  # noqa: E402, I100
from dftc_ros.nodes import qos  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from node_scenes import diagnostics_values, Recorder  # noqa: E402
from node_scenes import set_remote_parameters, start_collision, start_physics  # noqa: E402
from node_scenes import tool_scene, two_blobs_scene, write_scene  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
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


def _forces(count, force, frame='world', stamp_ns=0):
    return conv.forces_to_cloud(np.zeros((count, 3)), np.tile(force, (count, 1)),
                                conv.make_header(frame, stamp_ns), dtype=np.float64)


def test_implausible_forces_and_foreign_or_huge_frames_are_dropped(
        ros, tmp_path, node_cache, capfd):
    physics = start_physics(ros, write_scene(tmp_path, tool_scene()), node_cache,
                            real_time_factor=0.0)
    block, tool = physics.objects
    count = block.vertex_count
    driver = ros.node('force_driver')
    forces = driver.create_publisher(PointCloud2, 'block/contact_forces', qos.state_qos())
    commands = driver.create_publisher(PoseStamped, 'tool/pose_command', qos.command_qos())
    assert ros.wait_for_subscribers(forces) and ros.wait_for_subscribers(commands)
    assert ros.spin_until(lambda: physics.world.step_index >= 5, timeout_sec=20.0)
    _send(ros, physics, forces, block.force_sub, _forces(count, (0.0, 0.0, 1e3)),
          'max_force_per_vertex')
    _send(ros, physics, forces, block.force_sub, _forces(count, (0.0, 0.0, 0.1), 'map'),
          'forces is in another frame')
    huge = 'f' * 100_000
    reason = _send(ros, physics, forces, block.force_sub, _forces(count, (0, 0, 0.1), huge),
                   'frame_id too long')
    assert len(reason) < 500
    reason = _send(ros, physics, commands, tool.command_sub, _pose(0.0, 0.0, 0.06, 0, huge),
                   'frame_id too long')
    assert len(reason) < 500
    for _ in range(20):  # a flood: the log stays short (throttled, values shortened)
        commands.publish(_pose(0.0, 0.0, 0.06, 0, huge))
    ros.spin_for(0.5)
    assert len(capfd.readouterr().err) < 20_000
    assert block.counts['forces_applied'] == 0 and physics.guard.internal_errors == 0
    ros.node('second_driver').create_publisher(PoseStamped, 'tool/pose_command',
                                               qos.command_qos())
    assert ros.spin_until(lambda: physics.publisher_watch.check(), 10.0)  # D5
    assert physics.publisher_watch.extra == {tool.command_sub.topic_name: 2}
    good = _forces(count, (0.0, 0.0, 0.1), stamp_ns=physics.world.step_index * 1_000_000)
    forces.publish(good)
    assert ros.spin_until(lambda: block.counts['forces_received'] >= 1, 10.0)
    client = ros.node('frame_client')
    result, = set_remote_parameters(ros, client, 'physics_node',
                                    [Parameter('frame_id', value='a' * 300)])
    assert not result.successful and 'max_frame_id_length' in result.reason


def test_huge_or_byte_swapped_states_are_refused_at_the_input_check(
        ros, tmp_path, node_cache):
    collision = start_collision(ros, write_scene(tmp_path, two_blobs_scene()), node_cache)
    driver = ros.node('state_driver')
    left = driver.create_publisher(PointCloud2, 'left/coarse_state', qos.state_qos())
    right = driver.create_publisher(PointCloud2, 'right/coarse_state', qos.state_qos())
    assert ros.wait_for_subscribers(left) and ros.wait_for_subscribers(right)
    subscription = collision.objects[0].state_sub
    rest = [collision.prepared[i].coarse.vertices for i in (0, 1)]

    def state(index, stamp_ns, scale=1.0, offset=0.1):
        positions = rest[index] * scale + [offset * (2 * index - 1), 0.0, 0.0]
        return conv.state_to_cloud(positions, np.zeros_like(positions),
                                   conv.make_header('world', stamp_ns))

    queries = collision.counters['queries']
    left.publish(state(0, 2_000_000))
    right.publish(state(1, 2_000_000))
    assert ros.spin_until(lambda: collision.counters['queries'] > queries, 10.0)
    _send(ros, collision, left, subscription, state(0, 1_000_000, 1e300 / 0.05),
          'beyond max_coordinate')
    swapped = state(0, 1_000_000)
    swapped.is_bigendian = True  # little-endian bytes flagged big-endian
    reason = _send(ros, collision, left, subscription, swapped, '')
    assert 'beyond max_coordinate' in reason or 'not finite' in reason
    fast = state(0, 1_000_000)
    data = np.frombuffer(fast.data, dtype=np.float64).copy()
    data[3] = 1e300  # a velocity
    fast.data = data.tobytes()
    _send(ros, collision, left, subscription, fast, 'beyond max_state_speed')
    assert collision.counters['time_jumps'] == 0  # refused before the stamp was looked at
    assert collision.guard.internal_errors == 0
    queries = collision.counters['queries']
    left.publish(state(0, 3_000_000))
    right.publish(state(1, 3_000_000))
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
    first = ros.node('physics_one').create_publisher(PointCloud2, 'left/coarse_state',
                                                     qos.state_qos())
    assert ros.wait_for_subscribers(first)
    ros.spin_for(0.3)
    assert collision.publisher_watch.extra == {}
    second = ros.node('physics_two').create_publisher(PointCloud2, 'left/coarse_state',
                                                      qos.state_qos())
    assert ros.wait_for_subscribers(second)

    def reported():
        values = diagnostics.last and diagnostics_values(diagnostics.last, 'dftc collision')
        return values and values.get('topics_with_extra_publishers') == '1'

    assert ros.spin_until(reported, timeout_sec=10.0)
    values = diagnostics_values(diagnostics.last, 'dftc collision')
    assert values['publishers /left/coarse_state'] == '2'
    status = next(s for s in diagnostics.last.status if s.name == 'dftc collision')
    assert conv.status_level(status) == 1
    assert '/left/coarse_state has 2 publishers' in capfd.readouterr().err
