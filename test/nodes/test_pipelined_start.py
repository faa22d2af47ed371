"""A pipelined run whose physics node starts first: no lockstep_timeout stall at the start.

The physics node (``lockstep_lag: 1``) waits for a collision node and sends state 0 once one
is connected. It used to step on to state 1 at once (the first step needed no answer): both
states could go out before the new collision node's reader had matched the physics node's
writer, lost (BEST_EFFORT), nothing would ever answer them, and the run stood still for a
whole ``lockstep_timeout``. Now the first step waits for the answer to state 0, which goes
again every RESEND_S while none comes (``pipelined_resends``), as in lockstep.
"""

import struct

import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import qos  # noqa: E402, I100
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from node_scenes import diagnostics_values, Recorder, two_blobs_scene  # noqa: E402
from node_scenes import write_scene  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.integration]

START_TIMEOUT_S = 180.0
END_NS = 1_000_000_000   # 1 s of simulated time


def test_a_pipelined_physics_node_started_first_does_not_stall_for_lockstep_timeout(
        ros, ros_process, tmp_path, node_cache):
    scene = write_scene(tmp_path, two_blobs_scene(gap=0.0, speed=0.05))  # touching
    common = {'scene': str(scene), 'cache_dir': node_cache, 'diagnostics_period': 0.1}
    listener = ros.node('pipelined_start_listener')
    diagnostics, answers = Recorder(), Recorder()
    listener.create_subscription(DiagnosticArray, '/diagnostics', diagnostics,
                                 qos.diagnostics_qos())
    listener.create_subscription(PointCloud2, 'scene_forces', answers, qos.loop_qos(),
                                 raw=True)
    physics = ros_process.start('physics_node', name='physics_first', parameters={
        **common, 'mode': 'lockstep', 'real_time_factor': 0.0, 'lockstep_lag': 1,
        'lockstep_timeout': 1.0})
    assert physics.wait_for_log(r'\bready\b', START_TIMEOUT_S), physics.log()
    collision = ros_process.start('collision_node', name='collision_second', parameters={
        **common, 'answer_every_state': True})
    assert collision.wait_for_log(r'\bready\b', START_TIMEOUT_S), collision.log()

    def physics_values():
        for message in reversed(diagnostics.messages):
            values = diagnostics_values(message, 'dftc physics')
            if values is not None:
                return values
        return {}

    def far_enough():
        values = physics_values()
        return values and float(values['sim_time_s']) * 1e9 >= END_NS

    assert ros.spin_until(far_enough, 120.0), physics.log() + collision.log()
    values = physics_values()
    # no wait ran out: the first answers came (or the newest state went again) in time
    assert int(values['lockstep_timeouts']) == 0, physics.log()
    assert int(values['collision_lost']) == 0 and values['collision_lost_now'] == 'false'
    assert int(values['steps_with_forces']) == int(values['steps'])   # the first one too
    # what came back on scene_forces: answers to the states from the first ones on
    # (DDS matches this listener's scene_forces reader on its own: it may hear the loop late)
    assert ros.spin_until(lambda: answers.messages, 60.0), 'no scene_forces heard'
    stamps = [_stamp_ns(data) for data in answers.messages]
    assert stamps and stamps == sorted(stamps)
    # sim time advanced steadily over wall time: no report of the physics node without a
    # step since the one before, once stepping began (a stall of 1 s would be 10 of them)
    steps = [(float(diagnostics_values(m, 'dftc physics')['wall_s']),
              int(diagnostics_values(m, 'dftc physics')['step']))
             for m in diagnostics.messages if diagnostics_values(m, 'dftc physics')]
    moving = [(wall, step) for wall, step in steps if step > 0]
    still = [b for a, b in zip(moving, moving[1:]) if b[1] == a[1] and b[1] * 1e6 < END_NS]
    assert len(still) <= 2, (still, physics.log())
    print('pipelined_resends', values.get('pipelined_resends'), 'states_resent',
          values.get('states_resent'))
    assert physics.stop() == 130 and collision.stop() == 130


def _stamp_ns(data: bytes) -> int:
    """Return the header stamp (ns) of a serialized PointCloud2 (after the encapsulation)."""
    sec, nanosec = struct.unpack_from('<iI', data, 4)
    return sec * 1_000_000_000 + nanosec
