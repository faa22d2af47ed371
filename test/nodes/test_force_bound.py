"""The collision node never sends a per-vertex force its consumer would drop (deep presses)."""

import numpy as np
import pytest

from dftc_ros.nodes.force_bound import clamp_vertex_forces  # noqa: I100

pytest.importorskip('rclpy')

from dftc_ros.nodes import qos  # noqa: E402, I100
from dftc_ros.nodes.scene_messages import SceneForcesReader, SceneStateWriter  # noqa: E402
from node_scenes import start_collision, start_physics, tool_scene  # noqa: E402
from node_scenes import write_scene  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402


def test_clamping_scales_only_the_rows_above_the_bound_and_keeps_their_direction():
    forces = np.array([[0.0, 0.0, 50.0], [300.0, 400.0, 0.0], [0.0, -1e6, 0.0],
                       [60.0, 80.0, 0.0]])
    clamped, count, largest = clamp_vertex_forces(forces, 100.0)
    assert count == 2 and largest == 1e6
    np.testing.assert_allclose(np.linalg.norm(clamped, axis=1), [50.0, 100.0, 100.0, 100.0])
    assert np.linalg.norm(clamped, axis=1).max() <= 100.0
    np.testing.assert_allclose(clamped[1], [60.0, 80.0, 0.0])  # direction of (3, 4, 0)
    np.testing.assert_allclose(clamped[2], [0.0, -100.0, 0.0])
    np.testing.assert_array_equal(clamped[[0, 3]], forces[[0, 3]])
    assert forces[1, 0] == 300.0  # the input is not changed
    same, count, largest = clamp_vertex_forces(forces[[0, 3]], 100.0)
    assert same is not forces and count == 0 and largest == pytest.approx(100.0)
    assert clamp_vertex_forces(np.zeros((0, 3)), 1.0)[1:] == (0, 0.0)


def _press_scene(stiffness):
    scene = tool_scene()
    scene['contact'] = {'stiffness': stiffness, 'damping': 0.0}
    # The held contact force cannot exceed what one cycle moves (~ depth x V_i mass / dt^2,
    # contact_model): a press above 100 N per vertex needs heavy V_i, so the densest block
    # the scene schema allows (a few N per vertex at 800 kg/m^3).
    scene['objects'][0]['material']['density'] = 1.0e5
    return scene


@pytest.mark.ros
def test_a_deep_press_answer_stays_within_max_force_per_vertex(ros, tmp_path, node_cache):
    """A tool 1 cm deep in a dense block with a stiff contact: every sent force <= 100 N."""
    path = write_scene(tmp_path, _press_scene(2.0e5))
    collision = start_collision(ros, path, node_cache)
    assert collision.params['max_force_per_vertex'] == 100.0  # the physics node's default
    driver = ros.node('press_driver')
    states = driver.create_publisher(PointCloud2, 'scene_state', qos.loop_qos())
    answers = []
    driver.create_subscription(PointCloud2, 'scene_forces', answers.append, qos.loop_qos(),
                               raw=True)
    assert ros.wait_for_subscribers(states)
    rest = [p.coarse.vertices for p in collision.prepared]  # each about its own origin
    block_top, tool_reach = 0.03, 0.016  # capsule: half length + radius below its centre
    positions = [rest[0] + np.array([0.0, 0.0, 0.015]),
                 rest[1] + np.array([0.0, 0.0, block_top + tool_reach - 0.01])]
    writer = SceneStateWriter(collision.rows, 'world')
    states.publish(writer.serialize(1_000_000, positions, [np.zeros_like(p) for p in rest]))
    assert ros.spin_until(lambda: answers, 10.0)
    stamp, frame, forces, shard, shards = SceneForcesReader(collision.rows).parse(answers[-1])
    norms = np.concatenate([np.linalg.norm(f, axis=1) for f in forces])
    assert stamp == 1_000_000
    assert norms.max() <= 100.0
    assert norms.max() == pytest.approx(100.0)  # it was clamped, not absent
    values = collision.statistics()
    assert values['clamped_answers'] == 1 and values['clamped_vertices'] > 0
    assert values['clamped_vertices'] == sum(o.counts['clamped_vertices']
                                             for o in collision.objects)


@pytest.mark.ros
def test_a_press_above_the_bound_keeps_the_lockstep_loop_applying_forces(
        ros, tmp_path, node_cache):
    """The stuck state of a refused answer: every answer applied, none dropped, no timeout.

    The tool starts 3 mm inside the block; both nodes bound a vertex force at 0.05 N, far
    below this press, so every raw answer would exceed the physics node's bound.
    """
    path = write_scene(tmp_path, tool_scene(tool_z=0.043))
    bound = 0.05
    collision = start_collision(ros, path, node_cache, max_force_per_vertex=bound)
    physics = start_physics(ros, path, node_cache, mode='lockstep', real_time_factor=0.0,
                            max_force_per_vertex=bound, lockstep_timeout=1.0)
    rest = collision.prepared[0].coarse.vertices + np.array([0.0, 0.0, 0.015])
    assert ros.spin_until(lambda: physics.world.step_index >= 30, timeout_sec=20.0)
    block = physics.objects[0]
    assert physics.guard.dropped.get(physics.forces_sub.topic_name, 0) == 0
    assert physics.counters['lockstep_timeouts'] == 0
    assert physics.counters['steps_with_forces'] == physics.counters['steps']
    assert block.counts['forces_applied'] == physics.world.step_index
    assert collision.counters['clamped_answers'] > 0
    assert np.abs(physics.world.coarse_positions(0) - rest).max() > 1e-6  # it felt the tool
