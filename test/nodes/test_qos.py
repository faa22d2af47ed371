"""The QoS profiles behave as their docstrings claim, on real endpoints."""

from pathlib import Path
import time

import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import conversions as conv  # noqa: E402, I100
from dftc_ros.nodes import qos  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from rclpy.qos import ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from shape_msgs.msg import Mesh  # noqa: E402

pytestmark = pytest.mark.ros

DOC = Path(__file__).resolve().parents[2] / 'doc' / 'topics.md'


def test_doc_table_matches_the_profiles():
    assert qos.markdown_table() in DOC.read_text(), (
        'doc/topics.md is out of date: paste dftc_ros.nodes.qos.markdown_table() into it')


def test_factories_return_independent_profiles():
    first = qos.state_qos()
    first.depth = 50
    assert qos.state_qos().depth == 1


def test_best_effort_and_reliable_readers_both_get_dense_clouds(ros):
    source = ros.node('dense_source')
    reader = ros.node('dense_readers')
    best_effort, reliable = [], []
    reader.create_subscription(PointCloud2, 'dense_points', best_effort.append,
                               qos_profile_sensor_data)
    reader.create_subscription(PointCloud2, 'dense_points', reliable.append,
                               qos.dense_cloud_qos())
    publisher = source.create_publisher(PointCloud2, 'dense_points', qos.dense_cloud_qos())
    assert ros.wait_for_subscribers(publisher, count=2)
    publisher.publish(conv.points_to_cloud(
        [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]], conv.make_header('world', 0)))
    assert ros.spin_until(lambda: best_effort and reliable, timeout_sec=5.0)


def test_topology_reaches_a_late_transient_local_subscriber_only(ros):
    source = ros.node('topology_source')
    publisher = source.create_publisher(Mesh, 'mesh', qos.topology_qos())
    publisher.publish(conv.mesh_topology([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]))
    late = ros.node('late_subscriber')
    latched, volatile = [], []
    late.create_subscription(Mesh, 'mesh', latched.append, qos.topology_qos())
    volatile_profile = qos.topology_qos()
    volatile_profile.durability = DurabilityPolicy.VOLATILE
    late.create_subscription(Mesh, 'mesh', volatile.append, volatile_profile)
    assert ros.spin_until(lambda: latched, timeout_sec=5.0)
    assert len(latched[0].triangles) == 1
    ros.spin_for(0.5)
    assert volatile == []


def test_state_reader_sees_the_newest_sample_not_a_backlog(ros):
    source = ros.node('state_source')
    sink = ros.node('state_sink')
    received = []
    sink.create_subscription(PointCloud2, 'coarse_state', received.append, qos.state_qos())
    publisher = source.create_publisher(PointCloud2, 'coarse_state', qos.state_qos())
    assert ros.wait_for_subscribers(publisher)
    for step in range(5):
        publisher.publish(conv.points_to_cloud([[0.0, 0.0, float(step)]],
                                               conv.make_header('world', step)))
    time.sleep(0.3)  # let every sample reach the reader's history before taking any
    assert ros.spin_until(lambda: received, timeout_sec=5.0)
    ros.spin_for(0.2)
    stamps = [conv.time_to_nanoseconds(message.header.stamp) for message in received]
    assert stamps[-1] == 4
    assert len(stamps) < 5


def test_rclpy_time_source_follows_our_clock(ros):
    listener = ros.node('sim_time_listener',
                        parameter_overrides=[Parameter('use_sim_time', value=True)])
    source = ros.node('clock_source')
    publisher = source.create_publisher(Clock, '/clock', qos.clock_qos())
    assert ros.wait_for_subscribers(publisher)
    publisher.publish(conv.clock_message(5_250_000_000))
    assert ros.spin_until(
        lambda: listener.get_clock().now().nanoseconds == 5_250_000_000, timeout_sec=5.0)


def test_reliability_can_be_overridden_by_parameter(ros):
    name = 'qos_overrides./pose_command.subscription.reliability'
    node = ros.node('overridden', parameter_overrides=[Parameter(name, value='best_effort')])
    subscription = node.create_subscription(Clock, 'pose_command', lambda message: None,
                                            qos.command_qos(),
                                            qos_overriding_options=qos.overridable())
    assert subscription.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos.command_qos().reliability == ReliabilityPolicy.RELIABLE


def test_stale_after_converts_and_refuses():
    assert qos.stale_after(0.25).nanoseconds == 250_000_000
    for bad in (-1.0, float('nan'), float('inf')):
        with pytest.raises(ValueError):
            qos.stale_after(bad)
