"""Fault tests with the real executables (issue 11 item 3): kill -9, restarts, signals, order.

Each test runs a physics node and a collision node as processes on a small scene and listens
from this process: after a node is killed with SIGKILL and started again the loop resumes and
forces come back, answers to a dead physics node's states are never applied to the new one,
the start order does not matter, a node restarted on another scene refuses what does not fit
(with a reason, without dying), and SIGINT / SIGTERM end a node quietly with 130 / 143.
"""

import os
import signal

import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import conversions as conv  # noqa: E402, I100
from dftc_ros.nodes import qos  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from node_scenes import diagnostics_values, Recorder, two_blobs_scene  # noqa: E402
from node_scenes import write_scene  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.integration]

START_TIMEOUT_S = 400.0  # an upper bound only: a first start builds the trees


class Loop:
    """Listens to /clock, left/wrench and /diagnostics of the nodes under test."""

    def __init__(self, ros):
        self.ros = ros
        node = ros.node('fault_listener')
        self.clock, self.wrenches, self.diagnostics = Recorder(), Recorder(), Recorder()
        node.create_subscription(Clock, '/clock', self.clock, qos.clock_qos())
        node.create_subscription(WrenchStamped, 'left/wrench', self.wrenches, qos.state_qos())
        node.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics,
                                 qos.diagnostics_qos())

    def sim_ns(self) -> int:
        return conv.time_to_nanoseconds(self.clock.last.clock) if self.clock.last else -1

    def wrench_ns(self) -> int:
        last = self.wrenches.last
        return conv.time_to_nanoseconds(last.header.stamp) if last else -1

    def advances(self, timeout_sec=60.0, wrenches=True) -> bool:
        """Whether sim time (and the answers) move on from now within ``timeout_sec``."""
        clock, answers = len(self.clock), len(self.wrenches)
        return self.ros.spin_until(
            lambda: len(self.clock) > clock + 20 and (
                not wrenches or len(self.wrenches) > answers + 20), timeout_sec)

    def status(self, name):
        for message in reversed(self.diagnostics.messages):
            values = diagnostics_values(message, name)
            if values:
                return values
        return None


def _start(ros_process, executable, scene, cache, **parameters):
    process = ros_process.start(executable, parameters={
        'scene': str(scene), 'cache_dir': cache, 'diagnostics_period': 0.2, **parameters})
    assert process.wait_for_log(r'\bready\b', START_TIMEOUT_S), process.log()
    return process


def _kill(process):
    os.killpg(process.pid, signal.SIGKILL)
    assert process.process.wait(timeout=20.0) == -signal.SIGKILL


def _quiet_exit(process, sig, code):
    os.killpg(process.pid, sig)
    assert process.process.wait(timeout=30.0) == code
    assert 'Traceback' not in process.log(), process.log()


def test_lockstep_survives_kill_9_of_each_node_collision_started_first(
        ros, ros_process, tmp_path, node_cache):
    scene = write_scene(tmp_path, two_blobs_scene(gap=0.002, speed=0.05))
    loop = Loop(ros)
    lockstep = {'mode': 'lockstep', 'real_time_factor': 0.0, 'lockstep_timeout': 0.5}
    collision = _start(ros_process, 'collision_node', scene, node_cache)
    physics = _start(ros_process, 'physics_node', scene, node_cache, **lockstep)
    assert loop.advances(), physics.log()
    _kill(collision)
    stalled = loop.sim_ns()
    loop.ros.spin_for(0.3)
    assert loop.sim_ns() - stalled < 100_000_000  # without answers it only times out
    collision = _start(ros_process, 'collision_node', scene, node_cache)
    assert loop.advances(), collision.log()  # the loop resumes, forces come back
    assert loop.wrench_ns() > stalled
    _kill(physics)
    before = loop.sim_ns()
    physics = _start(ros_process, 'physics_node', scene, node_cache, **lockstep)
    assert loop.ros.spin_until(lambda: 0 <= loop.sim_ns() < before, 30.0)  # a new run
    assert loop.advances(), physics.log()
    assert ros.spin_until(lambda: (loop.status('dftc collision') or {}).get(
        'time_jumps', '0') != '0', 10.0)  # it noticed and started over
    assert ros.spin_until(lambda: loop.status('dftc physics') is not None, 10.0)
    assert loop.status('dftc physics')['internal_errors'] == '0'
    assert loop.status('dftc collision')['internal_errors'] == '0'
    _quiet_exit(physics, signal.SIGTERM, 143)
    _quiet_exit(collision, signal.SIGINT, 130)


def test_free_running_physics_first_then_restarts_and_another_scene(
        ros, ros_process, tmp_path, node_cache, capfd):
    scene = write_scene(tmp_path, two_blobs_scene(gap=0.002, speed=0.05))
    other = two_blobs_scene()
    other['name'] = 'test_other_blobs'
    for entry in other['objects']:
        entry['coarse'] = {'target_faces': 60}  # other coarse vertex counts, same names
    other_scene = write_scene(tmp_path, other)
    loop = Loop(ros)
    free = {'mode': 'free_running', 'real_time_factor': 1.0}
    physics = _start(ros_process, 'physics_node', scene, node_cache, **free)
    assert loop.advances(wrenches=False)  # free-running: steps without any collision node
    collision = _start(ros_process, 'collision_node', scene, node_cache)
    assert loop.advances(), collision.log()
    _kill(physics)
    physics = _start(ros_process, 'physics_node', other_scene, node_cache, **free)
    assert loop.advances(wrenches=False), physics.log()
    # the collision node (first scene) refuses the other scene's states, saying why
    assert collision.wait_for_log(r'wrong number of points', 30.0), collision.log()
    answered = len(loop.wrenches)
    loop.ros.spin_for(0.5)
    assert len(loop.wrenches) == answered and collision.running()
    _kill(physics)
    physics = _start(ros_process, 'physics_node', scene, node_cache, **free)
    assert loop.advances(), physics.log()  # the right scene again: answers resume
    _kill(collision)
    assert loop.advances(wrenches=False)  # free-running: the physics goes on alone
    collision = _start(ros_process, 'collision_node', scene, node_cache)
    assert loop.advances(), collision.log()  # and takes the new answers
    assert ros.spin_until(lambda: loop.status('dftc collision') is not None, 10.0)
    assert loop.status('dftc collision')['internal_errors'] == '0'
    _quiet_exit(collision, signal.SIGINT, 130)
    _quiet_exit(physics, signal.SIGINT, 130)
