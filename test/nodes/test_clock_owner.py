"""The physics node owns ``/clock``: it steps with ``use_sim_time`` and notices a second source.

Probe of 2026-12-18: ``physics_node -p use_sim_time:=true`` logged ``ready`` and then never
stepped, because its timers waited on the ROS clock that only its own ``/clock`` moves; and a
second ``/clock`` publisher went unnoticed. doc/reliability.md (``use_sim_time``, ``second
publisher``).
"""

import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import qos  # noqa: E402, I100
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from node_scenes import diagnostics_values, Recorder, start_physics  # noqa: E402
from node_scenes import two_blobs_scene, write_scene  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.integration]

START_TIMEOUT_S = 400.0  # an upper bound only: a first start compiles the kernels


def test_the_physics_node_executable_steps_with_use_sim_time(
        ros, ros_process, tmp_path, node_cache):
    scene = write_scene(tmp_path, two_blobs_scene(gap=0.02))
    listener = ros.node('sim_time_listener')
    clock, diagnostics = Recorder(), Recorder()
    listener.create_subscription(Clock, '/clock', clock, qos.clock_qos())
    listener.create_subscription(DiagnosticArray, '/diagnostics', diagnostics,
                                 qos.diagnostics_qos())
    physics = ros_process.start('physics_node', parameters={
        'scene': str(scene), 'cache_dir': node_cache, 'use_sim_time': True,
        'mode': 'free_running', 'real_time_factor': 1.0, 'diagnostics_period': 0.2})
    assert physics.wait_for_log(r'\bready\b', START_TIMEOUT_S), physics.log()
    assert ros.spin_until(lambda: len(clock) > 50, 30.0), physics.log()
    assert ros.spin_until(lambda: diagnostics.last is not None and diagnostics_values(
        diagnostics.last, 'dftc physics') is not None, 30.0), physics.log()
    values = diagnostics_values(diagnostics.last, 'dftc physics')
    assert int(values['steps']) > 0 and values['internal_errors'] == '0'
    assert physics.stop() == 130


def test_a_second_clock_publisher_is_reported(ros, tmp_path, node_cache):
    physics = start_physics(ros, write_scene(tmp_path, two_blobs_scene(gap=0.02)), node_cache,
                            mode='free_running', real_time_factor=1.0)
    assert physics.publisher_watch.check() == {}
    other = ros.node('second_clock').create_publisher(Clock, '/clock', qos.clock_qos())
    assert ros.spin_until(lambda: physics.count_publishers('/clock') == 2, 10.0)
    assert physics.publisher_watch.check() == {'/clock': 2}
    assert physics.statistics()['publishers /clock'] == 2
    assert other.topic_name == '/clock'
