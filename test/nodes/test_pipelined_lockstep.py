"""Pipelined lockstep (``lockstep_lag: 1``) between the real executables over DDS.

Each step applies the answer to the state one step before it, so the collision node answers
state k while the physics computes step k+1. With the tests budget and a collision node that
answers every state in order (``answer_every_state``) the run is deterministic, one step
behind lockstep's.
"""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import conversions as conv  # noqa: E402, I100
from dftc_ros.nodes import qos  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from node_scenes import latest_diagnostics_values, Recorder, two_blobs_scene  # noqa: E402
from node_scenes import spin_until_diagnostics  # noqa: E402
from node_scenes import write_scene  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.integration]

START_TIMEOUT_S = 180.0
END_NS = 2_000_000_000  # 2 s of simulated time, 4 s of wall time at real_time_factor 0.5
COMPARED_FROM_NS = 1_500_000_000  # the listener has matched the physics node by then (a
# fresh-clone CI run saw its first coarse_state only after 0.9 s of simulated time)


def _run(ros, ros_process, scene, node_cache, lag, label, end_ns=END_NS):
    """Run both nodes to end_ns; return (coarse states of `left` by stamp, physics, collision)."""
    common = {'scene': str(scene), 'cache_dir': node_cache, 'diagnostics_period': 0.1}
    listener = ros.node(f'pipelined_listener_{label}')
    states, diagnostics = Recorder(), Recorder()
    history = qos.state_qos()
    history.depth = 2000  # every state, even when this process is slow to take them
    listener.create_subscription(PointCloud2, 'left/coarse_state', states, history)
    listener.create_subscription(DiagnosticArray, '/diagnostics', diagnostics,
                                 qos.diagnostics_qos())
    collision = ros_process.start('collision_node', name=f'collision_{label}', parameters={
        **common, 'answer_every_state': lag > 0})
    assert collision.wait_for_log(r'\bready\b', START_TIMEOUT_S), collision.log()
    # paced at half real time, so the listener keeps up; the physics publishes coarse_state
    # only once rcl reports the listener's subscription, which DDS discovery of the new
    # process can delay by seconds on a loaded machine: the compared stamps start late
    physics = ros_process.start('physics_node', name=f'physics_{label}', parameters={
        **common, 'mode': 'lockstep', 'real_time_factor': 0.5, 'lockstep_lag': lag})
    assert physics.wait_for_log(r'\bready\b', START_TIMEOUT_S), physics.log()

    def stamp_reached():
        return states.last is not None and conv.time_to_nanoseconds(
            states.last.header.stamp) >= end_ns

    assert ros.spin_until(stamp_reached, 90.0), physics.log()
    first_ns = min(conv.time_to_nanoseconds(m.header.stamp) for m in states.messages)
    assert end_ns < END_NS or first_ns < COMPARED_FROM_NS, f'first state at {first_ns} ns'
    # the diagnostics of the last steps (both nodes report every diagnostics_period)
    physics_values, = spin_until_diagnostics(ros, diagnostics, ('dftc physics',), end_ns * 1e-9)
    assert ros.spin_until(
        lambda: latest_diagnostics_values(diagnostics, 'dftc collision'), 30.0)
    by_stamp = {conv.time_to_nanoseconds(m.header.stamp): conv.cloud_to_state(m)[0]
                for m in states.messages}
    values = (physics_values, latest_diagnostics_values(diagnostics, 'dftc collision'))
    assert physics.stop() == 130 and collision.stop() == 130
    assert ros.spin_until(lambda: listener.count_publishers('/scene_state') == 0, 30.0)
    return by_stamp, values


def test_pipelined_lockstep_applies_the_previous_answer_and_is_deterministic(
        ros, ros_process, tmp_path, node_cache):
    scene = write_scene(tmp_path, two_blobs_scene(gap=0.0, speed=0.05))  # touching
    # a short run first: a kernel compiled in a node process (a cold numba cache) can round
    # differently (last bit) from the same kernel loaded from the cache, so the compared
    # runs both load what this one compiled
    _run(ros, ros_process, scene, node_cache, 1, 'warm', end_ns=100_000_000)
    runs = [_run(ros, ros_process, scene, node_cache, lag, label)
            for lag, label in ((1, 'a'), (1, 'b'), (0, 'lockstep'))]
    for (_, (physics, collision)), lag in zip(runs, (1, 1, 0)):
        assert physics['mode'] == 'lockstep' and int(physics['steps']) > 1900
        assert int(physics['lockstep_timeouts']) == 0 and physics['collision_lost_now'] == 'false'
        # every step applies fresh forces, answering the state `lag` steps before (one more
        # once it stepped, until the next answer comes); a pipelined run's first step waits
        # for the answer to the first state, as lockstep does
        assert lag <= int(physics['forces_age_steps']) <= lag + 1
        assert int(physics['steps_with_forces']) == int(physics['steps'])
        assert int(collision['states_superseded']) == 0
        assert int(collision['steps_unanswered']) == 0
        assert int(collision['answers_unsent']) == 0  # it waited for scene_forces to match
    (first, _), (second, _), (lockstep, _) = runs
    compared = sorted(s for s in set(first) & set(second) & set(lockstep)
                      if COMPARED_FROM_NS <= s <= END_NS)
    assert len(compared) > 100, (len(first), len(second), len(lockstep))
    for stamp in compared:
        np.testing.assert_array_equal(first[stamp], second[stamp], err_msg=f'at {stamp} ns')
    # the lag changes the trajectory (the blobs press on each other: forces matter)
    assert any(not np.array_equal(first[s], lockstep[s]) for s in compared)
