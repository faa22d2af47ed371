"""Faults from the 2026-12-18 probe of the real executables that the nodes already survive.

A node frozen (SIGSTOP) longer than ``lockstep_timeout`` and then continued rejoins the loop;
a third publisher's ``scene_state`` stamped at the end of time costs one time jump: the
collision node answers it, the physics node drops that answer (it answers a state later than
its own time), the collision node starts over on the next real state and the loop goes on.
"""

import os
import signal

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import conversions as conv  # noqa: E402, I100
from dftc_ros.nodes import qos  # noqa: E402
from dftc_ros.nodes.scene_messages import SceneRows, SceneStateWriter  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from node_scenes import diagnostics_values, Recorder, two_blobs_scene  # noqa: E402
from node_scenes import write_scene  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.integration]

START_TIMEOUT_S = 400.0  # an upper bound only: a first start builds the trees
LAST_SECOND_NS = (2 ** 31 - 1) * 1_000_000_000  # the latest stamp a header can carry


class Watch:
    """Listens to /clock, left/wrench and /diagnostics of the nodes under test."""

    def __init__(self, ros):
        self.ros = ros
        self.node = ros.node('probe_listener')
        self.clock, self.wrenches, self.diagnostics = Recorder(), Recorder(), Recorder()
        self.node.create_subscription(Clock, '/clock', self.clock, qos.clock_qos())
        self.node.create_subscription(WrenchStamped, 'left/wrench', self.wrenches,
                                      qos.state_qos())
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics,
                                      qos.diagnostics_qos())

    def advances(self, timeout_sec=60.0) -> bool:
        """Whether sim time and the answers both move on from now within ``timeout_sec``."""
        clock, answers = len(self.clock), len(self.wrenches)
        return self.ros.spin_until(
            lambda: len(self.clock) > clock + 20 and len(self.wrenches) > answers + 20,
            timeout_sec)

    def value(self, status: str, key: str, default: str = '') -> str:
        for message in reversed(self.diagnostics.messages):
            values = diagnostics_values(message, status)
            if values:
                return values.get(key, default)
        return default


def _start(ros_process, executable, scene, cache, **parameters):
    process = ros_process.start(executable, parameters={
        'scene': str(scene), 'cache_dir': cache, 'diagnostics_period': 0.2, **parameters})
    assert process.wait_for_log(r'\bready\b', START_TIMEOUT_S), process.log()
    return process


def test_a_node_frozen_past_the_lockstep_timeout_rejoins_the_loop(
        ros, ros_process, tmp_path, node_cache):
    scene = write_scene(tmp_path, two_blobs_scene(gap=0.002, speed=0.05))
    watch = Watch(ros)
    collision = _start(ros_process, 'collision_node', scene, node_cache)
    physics = _start(ros_process, 'physics_node', scene, node_cache, mode='lockstep',
                     real_time_factor=0.0, lockstep_timeout=0.5)
    assert watch.advances(), physics.log()
    for frozen in (physics, collision):
        os.killpg(frozen.pid, signal.SIGSTOP)
        ros.spin_for(1.5)  # three lockstep timeouts
        os.killpg(frozen.pid, signal.SIGCONT)
        assert watch.advances(), frozen.log()  # the loop resumes, forces come back
    assert 'collision node answers again' in physics.log()  # the frozen collision node
    watch.diagnostics.messages.clear()
    assert ros.spin_until(lambda: watch.value('dftc physics', 'internal_errors') != '', 10.0)
    assert watch.value('dftc physics', 'internal_errors') == '0'
    assert ros.spin_until(lambda: watch.value('dftc collision', 'internal_errors') != '', 10.0)
    assert watch.value('dftc collision', 'internal_errors') == '0'
    assert physics.running() and collision.running()


def test_a_foreign_state_from_the_end_of_time_costs_one_time_jump(
        ros, ros_process, tmp_path, node_cache):
    scene = write_scene(tmp_path, two_blobs_scene(gap=0.002, speed=0.05))
    watch = Watch(ros)
    collision = _start(ros_process, 'collision_node', scene, node_cache)
    physics = _start(ros_process, 'physics_node', scene, node_cache, mode='free_running',
                     real_time_factor=1.0)
    assert watch.advances(), physics.log()
    counts = [int(v) for v in collision.wait_for_log(
        r'loaded left: sphere tree of \d+ spheres over (\d+) coarse vertices', 10.0).groups()]
    counts += [int(v) for v in collision.wait_for_log(
        r'loaded right: sphere tree of \d+ spheres over (\d+) coarse vertices', 10.0).groups()]
    foreign = watch.node.create_publisher(PointCloud2, 'scene_state', qos.state_qos())
    assert ros.wait_for_subscribers(foreign)
    writer = SceneStateWriter(SceneRows([0, 1], counts), 'world')
    zeros = [np.zeros((count, 3)) for count in counts]
    # published until the collision node has taken one (a real state may supersede it)
    assert ros.spin_until(lambda: foreign.publish(writer.serialize(
        LAST_SECOND_NS, zeros, zeros)) or 'time went back from 2147483647' in collision.log(),
        timeout_sec=20.0, step_sec=0.05), collision.log()
    assert physics.wait_for_log(r'answers a state at 2147483647\.0+ s, later than the '
                                r'current sim time', 10.0), physics.log()
    assert watch.advances(), collision.log()  # the real loop goes on
    stamp = conv.time_to_nanoseconds(watch.wrenches.last.header.stamp)
    assert stamp < LAST_SECOND_NS  # answers to the real states again
    watch.diagnostics.messages.clear()
    assert ros.spin_until(lambda: watch.value('dftc collision', 'time_jumps') != '', 10.0)
    assert int(watch.value('dftc collision', 'time_jumps')) >= 1
    assert watch.value('dftc collision', 'internal_errors') == '0'
    assert ros.spin_until(lambda: watch.value('dftc physics', 'internal_errors') != '', 10.0)
    assert watch.value('dftc physics', 'internal_errors') == '0'
