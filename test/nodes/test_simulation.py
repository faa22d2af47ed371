"""``simulation`` in this process: the direct loop is the core's loop, counted like topics."""

import time

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.core.collision.traversal import Budget  # noqa: E402, I100
from dftc_ros.core.prepare import PreparedCache  # noqa: E402
from dftc_ros.core.scene import load_scene  # noqa: E402
from dftc_ros.core.world import Simulation as CoreSimulation  # noqa: E402
from dftc_ros.nodes import conversions as conv  # noqa: E402
from dftc_ros.nodes import qos  # noqa: E402
from dftc_ros.nodes.simulation import Simulation  # noqa: E402
from node_scenes import Recorder, two_blobs_scene, write_scene  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.integration]


def _simulation(ros, path, cache):
    common = {'scene': str(path), 'cache_dir': cache, 'diagnostics_period': 60.0}
    physics = {**common, 'mode': 'lockstep', 'real_time_factor': 0.0}
    return Simulation(ros.context, [Parameter(k, value=v) for k, v in physics.items()],
                      [Parameter(k, value=v) for k, v in common.items()])


def _close(simulation, listener=None, listening=None):
    """Shut the listener's executor down, destroy the listener, close the simulation."""
    if listening is not None:
        listening.shutdown(timeout_sec=1.0)
    if listener is not None:
        listener.destroy_node()
    simulation.close()


def test_direct_loop_equals_the_rosfree_loop_and_counts_every_answer(
        ros, tmp_path, node_cache):
    path = write_scene(tmp_path, two_blobs_scene())
    steps = 40
    simulation = _simulation(ros, path, node_cache)
    try:
        assert simulation.run_until(steps, 60.0)
        physics, collision = simulation.physics, simulation.collision
        scene = load_scene(path)
        reference = CoreSimulation(scene, cache=PreparedCache(f'{node_cache}/prepared'))
        reference.warm_up()
        budget = Budget.tests(scene.collision.test_budget)
        contacts = sum(reference.cycle(budget).answer.contact_count > 0 for _ in range(steps))
        assert contacts > 5  # the blobs did touch within these steps
        for index in range(2):
            np.testing.assert_allclose(physics.world.coarse_positions(index),
                                       reference.physics.coarse_positions(index),
                                       rtol=0.0, atol=1e-12)
        # every step applied the fresh answer to its own state, and says so
        counters = physics.counters
        assert counters['steps'] == counters['steps_with_forces'] == steps
        assert counters['steps_without_answer'] == counters['steps_with_stale_forces'] == 0
        for o in physics.objects:
            assert o.counts['forces_received'] == o.counts['forces_applied'] == steps
        assert physics.latency.count == steps
        values = physics.statistics()
        assert values['fresh_force_fraction'] == 1.0 and values['direct'] is True
        assert values['forces_age_steps'] == 1  # the held answer is the previous state's
        assert collision.counters['queries'] == steps
    finally:
        simulation.close()


def test_contact_views_are_built_only_for_a_listener_of_the_extras(
        ros, tmp_path, node_cache, monkeypatch):
    from dftc_ros.core.collision.answer import AnswerObjects
    from geometry_msgs.msg import WrenchStamped

    built = []
    build = AnswerObjects._build
    monkeypatch.setattr(AnswerObjects, '_build',
                        lambda self, index: built.append(index) or build(self, index))
    path = write_scene(tmp_path, two_blobs_scene())
    simulation = _simulation(ros, path, node_cache)
    listener = listening = None
    try:
        assert simulation.run_until(40, 60.0)
        collision = simulation.collision
        # the blobs touched (see the test above), yet nobody listens: forces only, the
        # peak forces of the diagnostics from the response's net forces
        assert built == []
        assert all(o.peak_force_n > 0.0 for o in collision.objects)
        listener = Node('wrench_listener', context=ros.context)
        wrenches = Recorder()
        listener.create_subscription(WrenchStamped, 'left/wrench', wrenches, qos.state_qos())
        listening = SingleThreadedExecutor(context=ros.context)
        listening.add_node(listener)
        step, give_up = 40, time.monotonic() + 120.0
        while len(wrenches) < 3:
            step += 1
            assert time.monotonic() < give_up, f'{len(wrenches)} wrenches in {step - 40} steps'
            assert simulation.run_until(step, 60.0)
            listening.spin_once(timeout_sec=0.0)
        assert built and set(built) == {0}  # only the listened object's view
    finally:
        _close(simulation, listener, listening)


def test_clock_and_coarse_state_go_out_only_while_someone_listens(ros, tmp_path, node_cache):
    path = write_scene(tmp_path, two_blobs_scene())
    simulation = _simulation(ros, path, node_cache)
    listener = listening = None
    try:
        physics = simulation.physics
        left = physics.objects[0]
        assert simulation.run_until(20, 60.0)
        assert left.counts['states_published'] == 0  # nobody listens: nothing serialized
        listener = Node('direct_listener', context=ros.context)
        clocks, states = Recorder(), Recorder()
        listener.create_subscription(Clock, '/clock', clocks, qos.clock_qos())
        listener.create_subscription(PointCloud2, 'left/coarse_state', states, qos.state_qos())
        # its own executor: each round takes every message waiting for it (on the
        # simulation's executor, one callback per spin could keep serving /clock)
        listening = SingleThreadedExecutor(context=ros.context)
        listening.add_node(listener)
        # the graph knows the listener first (same context), then the steps publish to it
        give_up = time.monotonic() + 60.0
        while not (physics.clock_pub.get_subscription_count()
                   and left.state_pub.get_subscription_count()):
            assert time.monotonic() < give_up, 'the listener never matched'
            simulation.spin_once(timeout_sec=0.01)
        step = 20
        give_up = time.monotonic() + 120.0
        while not (len(clocks) > 5 and len(states) > 5):
            step += 1
            assert time.monotonic() < give_up, (
                f'{len(clocks)} /clock and {len(states)} coarse_state messages in '
                f'{step - 20} steps while subscribed')
            assert simulation.run_until(step, 60.0)
            for _ in range(2):  # one callback per round: the two subscriptions
                listening.spin_once(timeout_sec=0.0)
        # each message carries the stamp of the step it left at: the sim time of that step
        stamps = [conv.time_to_nanoseconds(m.clock) for m in clocks.messages]
        assert stamps == sorted(stamps) and all(s % 1_000_000 == 0 for s in stamps)
        state_stamps = [conv.time_to_nanoseconds(m.header.stamp) for m in states.messages]
        assert state_stamps == sorted(state_stamps) and state_stamps[-1] > 20_000_000
        assert left.counts['states_published'] >= len(states)
    finally:
        _close(simulation, listener, listening)
