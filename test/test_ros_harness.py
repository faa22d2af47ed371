"""Check the conventions of conftest.py on real processes.

Subprocesses share the session's ROS domain, get their ``--ros-args`` parameters with the
right types and are stopped cleanly; a process in another domain is not heard.
"""

import os
import sys

import pytest

pytest.importorskip('rclpy')

from std_msgs.msg import String  # noqa: E402, I100

pytestmark = [pytest.mark.ros, pytest.mark.integration]

CHILD = """
import json
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import String


def main():
    rclpy.init()
    node = Node('harness_probe')
    values = {name: node.declare_parameter(name, default).value
              for name, default in (('greeting', ''), ('flag', 'x'), ('ratio', 0.0),
                                    ('sizes', [0]))}
    publisher = node.create_publisher(String, 'harness_probe', 10)
    text = json.dumps({**values, 'domain': node.context.get_domain_id()})
    node.create_timer(0.05, lambda: publisher.publish(String(data=text)))
    node.get_logger().info('probe ready')
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


main()
"""


def test_child_process_shares_domain_and_receives_parameters(ros, ros_process, ros_domain_id):
    import json

    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id)
    received = []
    ros.node('listener').create_subscription(String, 'harness_probe',
                                             lambda m: received.append(m.data), 10)
    child = ros_process.start(sys.executable, ['-c', CHILD], name='probe', parameters={
        'greeting': 'hello there', 'flag': 'true', 'ratio': 0.25, 'sizes': [1, 2, 3]})
    assert child.wait_for_log('probe ready', timeout_sec=20.0), child.log()
    assert ros.spin_until(lambda: received, timeout_sec=20.0), child.log()
    values = json.loads(received[0])
    assert values == {'greeting': 'hello there', 'flag': 'true', 'ratio': 0.25,
                      'sizes': [1, 2, 3], 'domain': ros_domain_id}
    assert child.stop() == 0, child.log()
    assert not child.running()


def test_other_domain_is_not_heard(ros, ros_process, ros_domain_id):
    received = []
    ros.node('listener').create_subscription(String, 'harness_probe',
                                             lambda m: received.append(m.data), 10)
    other = ros_domain_id + 1 if ros_domain_id < 100 else ros_domain_id - 1
    child = ros_process.start(sys.executable, ['-c', CHILD], name='elsewhere',
                              env={'ROS_DOMAIN_ID': str(other)})
    assert child.wait_for_log('probe ready', timeout_sec=20.0), child.log()
    ros.spin_for(1.5)  # ~30 publications in the other domain
    assert received == []
    assert child.running()
