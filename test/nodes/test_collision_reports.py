"""What the collision node reports: time jumps rate-limited, shards named in /diagnostics.

Probe of 2026-12-18: with a second physics node the ``time went back ... starting over``
warning was written at every state (515 lines in 10 s), and every shard published the same
status name ``dftc collision``. doc/reliability.md (``time went back``), doc/topics.md
(``/diagnostics``).
"""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import qos  # noqa: E402, I100
from dftc_ros.nodes.scene_messages import SceneRows, SceneStateWriter  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from node_scenes import diagnostics_values, Recorder, start_collision  # noqa: E402
from node_scenes import two_blobs_scene, write_scene  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.integration]

START_TIMEOUT_S = 400.0  # an upper bound only: a first start builds the trees


def test_time_jumps_back_and_forth_are_counted_and_logged_at_most_every_2_s(
        ros, ros_process, tmp_path, node_cache):
    scene = write_scene(tmp_path, two_blobs_scene(gap=0.02))
    collision = ros_process.start('collision_node', parameters={
        'scene': str(scene), 'cache_dir': node_cache, 'diagnostics_period': 0.2})
    assert collision.wait_for_log(r'\bready\b', START_TIMEOUT_S), collision.log()
    counts = [int(collision.wait_for_log(
        rf'loaded {name}: sphere tree of \d+ spheres over (\d+) coarse vertices', 10.0).group(1))
        for name in ('left', 'right')]
    node = ros.node('two_physics')
    diagnostics = Recorder()
    node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics,
                             qos.diagnostics_qos())
    states = node.create_publisher(PointCloud2, 'scene_state', qos.state_qos())
    assert ros.wait_for_subscribers(states, timeout_sec=20.0)
    writer = SceneStateWriter(SceneRows([0, 1], counts), 'world')
    zeros = [np.zeros((count, 3)) for count in counts]
    for k in range(100):  # two physics nodes: one at 50 ms, one at 10 ms, interleaved
        states.publish(writer.serialize((50 + k if k % 2 else 10 + k) * 1_000_000, zeros,
                                        zeros))
        ros.spin_for(0.02)

    def time_jumps():
        values = diagnostics.last and diagnostics_values(diagnostics.last, 'dftc collision')
        return int(values['time_jumps']) if values else 0

    assert ros.spin_until(lambda: time_jumps() >= 20, 20.0), collision.log()
    assert 1 <= collision.log().count('time went back') <= 3, collision.log()
    assert collision.stop() == 130


def test_each_shard_names_itself_in_its_diagnostics(ros, tmp_path, node_cache):
    scene = write_scene(tmp_path, two_blobs_scene(gap=0.02))
    diagnostics = Recorder()
    ros.node('shard_listener').create_subscription(DiagnosticArray, '/diagnostics', diagnostics,
                                                   qos.diagnostics_qos())
    collision = start_collision(ros, scene, node_cache, shard=[1, 2], diagnostics_period=0.1)
    assert ros.spin_until(lambda: diagnostics.last is not None, 20.0)
    status = next(s for s in diagnostics.last.status if s.name.startswith('dftc collision'))
    assert status.name == 'dftc collision (shard 1/2)'
    assert status.hardware_id == collision.get_fully_qualified_name()
    names = [s.name for s in diagnostics.last.status]
    assert 'dftc collision (shard 1/2): left' in names  # the per-object statuses too
    assert not any(name.startswith('dftc collision:') for name in names)
