"""The real executables as subprocesses: two processes talking over DDS, and ``simulation``.

The test process only listens (and checks); the nodes get their parameters from the shipped
``config/*_params.yaml`` files plus ``-p`` overrides, as a user would start them.
"""

import os
from pathlib import Path
import signal

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import collision_node, physics_node  # noqa: E402, I100
from dftc_ros.nodes import conversions as conv  # noqa: E402
from dftc_ros.nodes import qos  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from node_scenes import diagnostics_values, latest_diagnostics_values  # noqa: E402
from node_scenes import Recorder, two_blobs_scene  # noqa: E402
from node_scenes import write_scene  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.integration]

CONFIG = Path(__file__).resolve().parents[2] / 'config'
PHYSICS_PARAMS = CONFIG / 'physics_node_params.yaml'
COLLISION_PARAMS = CONFIG / 'collision_node_params.yaml'
START_TIMEOUT_S = 400.0  # an upper bound only: a first start in a session builds the trees


def test_parameter_files_match_the_parameter_tables():
    assert PHYSICS_PARAMS.read_text() == physics_node.parameters_file(), (
        'config/physics_node_params.yaml is out of date: write physics_node.parameters_file()')
    assert COLLISION_PARAMS.read_text() == collision_node.parameters_file(), (
        'config/collision_node_params.yaml is out of date: write '
        'collision_node.parameters_file()')


def _by_stamp(messages):
    return {conv.time_to_nanoseconds(m.header.stamp): m for m in messages}


def test_two_processes_close_the_loop_over_dds_and_the_blobs_bounce(
        ros, ros_process, tmp_path, node_cache):
    scene = write_scene(tmp_path, two_blobs_scene(gap=0.03))
    common = {'scene': str(scene), 'cache_dir': node_cache}
    listener = ros.node('loop_listener')
    wrenches = {name: Recorder() for name in ('left', 'right')}
    states = {name: Recorder() for name in ('left', 'right')}
    subscriptions = []
    # every wrench of the run, even while this process is starved of CPU (a loaded machine):
    # the nodes' depth 1 would keep only the newest between two of our executor rounds, and
    # the contact lasts a few tens of ms of wall time (RELIABLE, a deeper queue matches)
    every_wrench = qos.state_qos()
    every_wrench.depth = 1000
    for name in wrenches:
        subscriptions.append(listener.create_subscription(
            WrenchStamped, f'{name}/wrench', wrenches[name], every_wrench))
        listener.create_subscription(PointCloud2, f'{name}/coarse_state', states[name],
                                     qos.state_qos())
    collision = ros_process.start('collision_node', params_files=[COLLISION_PARAMS],
                                  parameters={**common, 'diagnostics_period': 0.1})
    assert collision.wait_for_log(r'\bready\b', START_TIMEOUT_S), collision.log()
    # Hear every answer from the first one on: the physics node starts when we do.
    assert ros.spin_until(lambda: all(s.get_publisher_count() for s in subscriptions), 30.0)
    physics = ros_process.start('physics_node', params_files=[PHYSICS_PARAMS],
                                parameters={**common, 'mode': 'lockstep',
                                            'real_time_factor': 0.0})
    assert physics.wait_for_log(r'\bready\b', START_TIMEOUT_S), physics.log()
    end_ns = 150_000_000  # 0.15 s of simulated time

    def simulated_until():
        stamps = [conv.time_to_nanoseconds(m.header.stamp) for m in wrenches['left'].messages]
        return max(stamps, default=0)

    assert ros.spin_until(lambda: simulated_until() >= end_ns, timeout_sec=120.0), (
        physics.log())
    left, right = _by_stamp(wrenches['left'].messages), _by_stamp(wrenches['right'].messages)
    touching = []
    for stamp in sorted(set(left) & set(right)):
        f_left = conv.wrench_to_arrays(left[stamp])[0]
        f_right = conv.wrench_to_arrays(right[stamp])[0]
        if np.linalg.norm(f_left) > 0.0:
            touching.append(stamp)
            np.testing.assert_allclose(f_left, -f_right, atol=1e-9 * np.linalg.norm(f_left))
            assert f_left[0] < 0.0 < f_right[0]  # pushed apart along x
    assert len(touching) >= 5, 'the blobs never touched'
    assert max(touching) < end_ns - 20_000_000, 'still touching at the end'
    # our state subscriptions may have matched the physics node after its first steps: the
    # run goes on, so wait for a state (a later one is as good for what follows)
    assert ros.spin_until(lambda: states['left'].last and states['right'].last, 30.0)
    left_state, right_state = (conv.cloud_to_state(states[n].last) for n in ('left', 'right'))
    assert left_state[1][:, 0].mean() < 0.0 < right_state[1][:, 0].mean()  # they bounced
    gap = right_state[0][:, 0].mean() - left_state[0][:, 0].mean()
    assert gap > 0.06  # further apart than their 0.06 m of diameter: separated
    assert physics.running() and collision.running()
    assert 'collision node lost' not in physics.log()
    assert physics.stop() == 130 and collision.stop() == 130  # Ctrl-C: 128 + SIGINT


def test_simulation_executable_runs_both_nodes_in_one_process(
        ros, ros_process, tmp_path, node_cache):
    scene = write_scene(tmp_path, two_blobs_scene())
    simulation = ros_process.start(
        'simulation', params_files=[PHYSICS_PARAMS, COLLISION_PARAMS],
        parameters={'scene': str(scene), 'cache_dir': node_cache, 'mode': 'lockstep',
                    'real_time_factor': 0.0, 'diagnostics_period': 0.1})
    listener = ros.node('simulation_listener')
    diagnostics = Recorder()
    listener.create_subscription(DiagnosticArray, '/diagnostics', diagnostics,
                                 qos.diagnostics_qos())

    def seen(name):
        return any(diagnostics_values(m, name) for m in diagnostics.messages)

    assert simulation.wait_for_log(r'\[physics_node\]: ready', START_TIMEOUT_S), (
        simulation.log())
    assert ros.spin_until(lambda: seen('dftc physics') and seen('dftc collision'), 60.0), (
        simulation.log())
    physics = next(diagnostics_values(m, 'dftc physics') for m in reversed(diagnostics.messages)
                   if diagnostics_values(m, 'dftc physics'))
    assert physics['mode'] == 'lockstep' and int(physics['steps']) > 0
    assert '[collision_node]: ready' in simulation.log()
    assert simulation.stop() == 130


def test_an_invalid_start_parameter_stops_the_executable_with_its_reason(ros_process):
    physics = ros_process.start('physics_node', parameters={'mode': 'sideways'})
    assert physics.process.wait(timeout=120.0) == 2
    log = physics.log()
    assert "parameter 'mode'" in log and 'sideways' in log and "'lockstep'" in log


# Once in about seven full-suite runs (2026-12-18, fresh clone) the restarted collision node
# logged ready and the physics node never heard from it in 60 s (no answer taken, nothing
# dropped); alone it passed 5 of 5. Repeated with one core busy (2026-12-18, second
# session): 1 failure in 18 runs of main, none in 18 of the fast-phase branch; no answer
# reached the physics node's intake at all (a refused one is logged), so the suspect is
# DDS delivery to a restarted participant (Fast DDS shared memory after a SIGKILL). On a
# failure the message now shows both nodes' diagnostics and the graph. Rerun once while the
# cause is open (closing note).
@pytest.mark.flaky(reruns=1)
def test_a_killed_collision_node_is_noticed_and_the_loop_resumes_when_it_returns(
        ros, ros_process, tmp_path, node_cache):
    scene = write_scene(tmp_path, two_blobs_scene(gap=0.0, speed=0.05))  # touching
    common = {'scene': str(scene), 'cache_dir': node_cache}
    listener = ros.node('kill_listener')
    diagnostics = Recorder()
    listener.create_subscription(DiagnosticArray, '/diagnostics', diagnostics,
                                 qos.diagnostics_qos())
    collision = ros_process.start('collision_node', parameters=common, name='collision_a')
    assert collision.wait_for_log(r'\bready\b', START_TIMEOUT_S), collision.log()
    physics = ros_process.start('physics_node', parameters={
        **common, 'mode': 'lockstep', 'real_time_factor': 0.0, 'lockstep_timeout': 0.3,
        'stale_force_steps': 2, 'diagnostics_period': 0.1})
    assert physics.wait_for_log(r'\bready\b', START_TIMEOUT_S), physics.log()

    def physics_value(key):
        return int(latest_diagnostics_values(diagnostics, 'dftc physics').get(key, -1))

    assert ros.spin_until(lambda: physics_value('steps_with_forces') >= 20, 120.0), (
        physics.log())
    os.killpg(collision.pid, signal.SIGKILL)  # no goodbye to the DDS graph
    collision.process.wait(timeout=30.0)
    killed = physics_value('steps')
    # noticed within a bounded wall time, logged once, and the physics keeps going
    assert ros.spin_until(lambda: physics_value('collision_lost') == 1, 30.0), physics.log()
    assert ros.spin_until(lambda: physics_value('steps') >= killed + 50, 60.0), physics.log()
    with_forces = physics_value('steps_with_forces')
    ros.spin_for(0.5)
    assert physics_value('steps_with_forces') == with_forces  # no stale forces applied
    assert physics_value('steps_with_stale_forces') > 0
    assert physics.log().count('collision node lost') == 1
    restarted = ros_process.start('collision_node', parameters={
        **common, 'diagnostics_period': 0.1}, name='collision_b')
    assert restarted.wait_for_log(r'\bready\b', START_TIMEOUT_S), restarted.log()

    def what_both_saw():
        return (f"physics: {latest_diagnostics_values(diagnostics, 'dftc physics')}\n"
                f"collision: {latest_diagnostics_values(diagnostics, 'dftc collision')}\n"
                f"graph: scene_state {listener.count_publishers('/scene_state')} publishers "
                f"{listener.count_subscribers('/scene_state')} subscribers, scene_forces "
                f"{listener.count_publishers('/scene_forces')} publishers "
                f"{listener.count_subscribers('/scene_forces')} subscribers\n"
                f'{physics.log()}\n{restarted.log()}')

    assert ros.spin_until(lambda: physics_value('collision_returned') == 1, 60.0), (
        what_both_saw())
    assert ros.spin_until(lambda: physics_value('steps_with_forces') >= with_forces + 20,
                          60.0), physics.log()
    assert 'collision node answers again' in physics.log()
    assert physics_value('collision_lost') == 1
    assert physics.stop() == 130 and restarted.stop() == 130  # Ctrl-C: 128 + SIGINT


def _published_graph(node, names):
    """Return {(topic, type, node, reliability, durability, history, depth)} published by names."""
    graph = set()
    for topic, types in node.get_topic_names_and_types():
        for info in node.get_publishers_info_by_topic(topic):
            if info.node_name in names:
                profile = info.qos_profile
                graph.add((topic, tuple(types), info.node_name, profile.reliability.name,
                           profile.durability.name, profile.history.name, profile.depth))
    return graph


def test_simulation_publishes_every_topic_exactly_as_the_two_nodes(
        ros, ros_process, tmp_path, node_cache):
    scene = write_scene(tmp_path, two_blobs_scene())
    common = {'scene': str(scene), 'cache_dir': node_cache, 'mode': 'lockstep',
              'real_time_factor': 0.0}
    listener = ros.node('graph_listener')
    names = ('physics_node', 'collision_node')
    clocks = Recorder()
    listener.create_subscription(Clock, '/clock', clocks, qos.clock_qos())
    wrenches = Recorder()
    listener.create_subscription(WrenchStamped, 'left/wrench', wrenches, qos.state_qos())
    graphs = []
    for mode in ('one process', 'two processes'):
        if mode == 'one process':
            processes = [ros_process.start('simulation', parameters=common)]
            ready = [r'\[physics_node\]: ready']
        else:
            processes = [ros_process.start('collision_node', parameters=common),
                         ros_process.start('physics_node', parameters=common)]
            ready = [r'\bready\b', r'\bready\b']
        for process, pattern in zip(processes, ready):
            assert process.wait_for_log(pattern, START_TIMEOUT_S), process.log()
        clocks.messages.clear()
        wrenches.messages.clear()
        assert ros.spin_until(lambda: len(clocks) > 20 and len(wrenches) > 5, 60.0), (
            ros_process.logs())
        ros.spin_for(0.5)
        graphs.append(_published_graph(listener, names))
        # the wrench echoes a state (a whole step) the clock went through, in both modes
        stamp = conv.time_to_nanoseconds(wrenches.last.header.stamp)
        assert stamp % 1_000_000 == 0
        # (the clock and the wrench are two topics: DDS does not order deliveries across
        # topics, so the clock that went through the stamp may arrive just after the wrench)
        assert ros.spin_until(lambda: stamp <= max(
            conv.time_to_nanoseconds(m.clock) for m in clocks.messages), 10.0)
        for process in reversed(processes):
            assert process.stop() == 130  # Ctrl-C: 128 + SIGINT
        assert ros.spin_until(lambda: not _published_graph(listener, names), 30.0)
    one, two = graphs
    assert one == two, (sorted(one ^ two))
    topics_seen = {row[0] for row in one}
    assert {'/scene_state', '/scene_forces', '/left/contact_forces', '/left/dense_points',
            '/clock', '/diagnostics', '/right/wrench'} <= topics_seen


@pytest.mark.parametrize('real_time_factor', [1.0, 50.0])
def test_free_running_processes_step_on_real_time_and_apply_fresh_answers(
        ros, ros_process, tmp_path, node_cache, real_time_factor):
    # The physics_node executable steps on time in its fast phases (no executor round per
    # step) and takes the answers between steps: sim time keeps pace with the wall clock and
    # the answers are applied fresh. At 50x real time it is always behind and steps back to
    # back: the answers must still be taken before each step (not only at executor rounds,
    # 0.1 s apart, when they would be hundreds of steps old).
    scene = write_scene(tmp_path, two_blobs_scene(gap=0.0, speed=0.05))  # touching
    common = {'scene': str(scene), 'cache_dir': node_cache}
    listener = ros.node('free_running_listener')
    diagnostics = Recorder()
    listener.create_subscription(DiagnosticArray, '/diagnostics', diagnostics,
                                 qos.diagnostics_qos())
    collision = ros_process.start('collision_node', parameters=common)
    assert collision.wait_for_log(r'\bready\b', START_TIMEOUT_S), collision.log()
    physics = ros_process.start('physics_node', parameters={
        **common, 'mode': 'free_running', 'real_time_factor': real_time_factor,
        'stale_force_steps': 20, 'diagnostics_period': 0.1})
    assert physics.wait_for_log(r'\bready\b', START_TIMEOUT_S), physics.log()

    def physics_values():
        """Return the newest physics status and when it arrived (monotonic s)."""
        for message, arrived in zip(reversed(diagnostics.messages),
                                    reversed(diagnostics.times)):
            values = diagnostics_values(message, 'dftc physics')
            if values is not None:
                return values, arrived
        return {}, None

    assert ros.spin_until(
        lambda: int(physics_values()[0].get('steps_with_forces', 0)) > 100, 60.0), (
        physics.log())
    first, first_wall = physics_values()
    ros.spin_for(2.0)
    last, last_wall = physics_values()
    sim_s = float(last['sim_time_s']) - float(first['sim_time_s'])
    wall_s = last_wall - first_wall
    # bounds loose enough for a loaded 2-core machine; stepping as fast as it can (this
    # scene steps in ~0.3 ms) or never taking an answer would fail them
    fastest_s = 1.1 * real_time_factor * wall_s
    assert 0.2 * wall_s < sim_s < fastest_s, (sim_s, wall_s, physics.log())
    steps = int(last['steps']) - int(first['steps'])
    fresh = int(last['steps_with_forces']) - int(first['steps_with_forces'])
    assert fresh > 0.5 * steps, (fresh, steps, last)
    assert last['internal_errors'] == '0' and last['dropped_messages'] == '0'
    assert physics.stop() == 130 and collision.stop() == 130  # Ctrl-C: 128 + SIGINT
