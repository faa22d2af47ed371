"""The physics node refuses forces older than those it holds from the same collision shard.

doc/reliability.md (``scene_forces stamp``): an answer is dropped when its stamp is before the
stamp of the answer already held from the same shard; an answer as new as the held one (or
newer) replaces it, and an answer older than *another* shard's is not refused for that. The
physics node runs in lockstep with no collision node, and this test plays the collision
shards by hand, so it decides exactly which answer arrives when: the node steps only once
every shard has answered the current state, so every stamp below is a known state.
"""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import qos  # noqa: E402, I100
from dftc_ros.nodes.scene_messages import SceneForcesWriter  # noqa: E402
from node_scenes import start_physics, two_blobs_scene, write_scene  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

pytestmark = pytest.mark.ros

UP = (0.0, 0.0, 0.02)       # N per vertex on the left blob: what the held answers push
DOWN = (0.0, 0.0, -5.0)     # what the refused (older) answers would push, 250 times harder


class Shards:
    """Publishes hand-made ``scene_forces`` answers as collision shard k of n."""

    def __init__(self, ros, physics):
        self.ros = ros
        self.physics = physics
        self.node = ros.node('hand_shards')
        self.publisher = self.node.create_publisher(PointCloud2, 'scene_forces',
                                                    qos.loop_qos())
        # a reader of scene_state: lockstep sends each state once its answerer is there
        self.node.create_subscription(PointCloud2, 'scene_state', lambda data: None,
                                      qos.loop_qos(), raw=True)
        assert ros.wait_for_subscribers(self.publisher)
        self.dt_ns = physics._dt_ns
        self.left = physics.objects[0]
        self.topic = physics.forces_sub.topic_name

    def dropped(self) -> int:
        return self.physics.guard.dropped.get(self.topic, 0)

    def send(self, step: int, push=UP, shard: int = 0, shards: int = 1,
             stalled: bool = False) -> None:
        """Publish the answer to state ``step`` from shard ``shard`` of ``shards``."""
        writer = SceneForcesWriter(self.physics.rows, 'world', shard=shard, shards=shards)
        forces = [np.zeros((o.vertex_count, 3)) for o in self.physics.objects]
        forces[0][:] = push
        received = self.left.counts['forces_received']
        dropped = self.dropped()
        self.publisher.publish(writer.serialize(step * self.dt_ns, forces, stalled=stalled))
        assert self.ros.spin_until(
            lambda: self.left.counts['forces_received'] > received or self.dropped() > dropped,
            timeout_sec=10.0), f'answer to state {step} from shard {shard} of {shards} lost'

    def accepted(self, *args, **kwargs) -> None:
        before = self.dropped()
        self.send(*args, **kwargs)
        assert self.dropped() == before, self.physics.guard.last_reason.get(self.topic)

    def refused(self, *args, **kwargs) -> str:
        before = self.dropped()
        self.send(*args, **kwargs)
        assert self.dropped() == before + 1
        return self.physics.guard.last_reason[self.topic]

    def wait_step(self, step: int) -> None:
        assert self.ros.spin_until(lambda: self.physics.world.step_index == step, 10.0)
        self.ros.spin_for(0.05)
        assert self.physics.world.step_index == step  # lockstep: one answer, one step


def test_forces_older_than_the_ones_held_from_the_same_shard_are_refused(
        ros, tmp_path, node_cache):
    physics = start_physics(ros, write_scene(tmp_path, two_blobs_scene(speed=0.0, gap=0.02)),
                            node_cache, mode='lockstep', real_time_factor=0.0,
                            lockstep_timeout=60.0, stale_force_steps=4)
    hand = Shards(ros, physics)
    left = physics.objects[0]
    for step in range(5):  # one unsharded collision node answers states 0..4
        hand.accepted(step)
        hand.wait_step(step + 1)
    # An answer to state 2 while the answer to state 4 is held: refused, named, not applied.
    reason = hand.refused(2, push=DOWN)
    assert reason == ('older (0.002000 s) than the forces already held (0.004000 s) from '
                      'shard 0 of 1')
    assert physics.statistics()['forces_age_steps'] == 1  # the held answer is still state 4
    # As new as the held answer: taken (it replaces it), still waiting for state 5.
    hand.accepted(4)
    assert physics.world.step_index == 5
    hand.accepted(5)
    hand.wait_step(6)
    assert physics.guard.internal_errors == 0
    # Only the upward answers were applied (one DOWN step would have reversed the blob).
    assert physics.world.coarse_velocities(0)[:, 2].mean() > 0.0
    assert left.counts['forces_applied'] == 6

    # Two shards: each answer is judged against the one held from its own shard.
    hand.accepted(6, shard=0, shards=2)
    assert physics.world.step_index == 6  # shard 1 has not answered state 6 yet
    hand.accepted(6, shard=1, shards=2)
    hand.wait_step(7)
    hand.accepted(7, shard=0, shards=2)
    # older than shard 0's answer (state 7), as new as shard 1's own (state 6): taken
    hand.accepted(6, shard=1, shards=2)
    reason = hand.refused(5, push=DOWN, shard=1, shards=2)
    assert reason == ('older (0.005000 s) than the forces already held (0.006000 s) from '
                      'shard 1 of 2')
    assert physics.world.step_index == 7
    hand.accepted(7, shard=1, shards=2)
    hand.wait_step(8)
    assert physics.statistics()['collision_shards'] == 2
    assert physics.world.coarse_velocities(0)[:, 2].mean() > 0.0
    assert physics.guard.internal_errors == 0


def test_a_stalled_answer_holds_the_forces_before_it_while_they_are_fresh(
        ros, tmp_path, node_cache):
    """An answer marked stalled says nothing about the forces: no 0 N release for a step."""
    physics = start_physics(ros, write_scene(tmp_path, two_blobs_scene(speed=0.0, gap=0.02)),
                            node_cache, mode='lockstep', real_time_factor=0.0,
                            lockstep_timeout=60.0, stale_force_steps=1)
    hand = Shards(ros, physics)

    def held():
        return physics._shard_answers[0][1][0]

    hand.accepted(0)
    hand.wait_step(1)
    hand.accepted(1, push=(0.0, 0.0, 0.0), stalled=True)   # what a stalled query sends
    hand.wait_step(2)   # it answers the state: the step goes on, with the forces of state 0
    np.testing.assert_array_equal(held(), np.broadcast_to(UP, held().shape))
    values = physics.statistics()
    assert values['stalled_answers'] == 1 and values['stalled_forces_held'] == 1
    # the forces held are of state 0, two steps before state 2: older than
    # stale_force_steps 1, so a second stall gets its own (0 N), not UP again
    hand.accepted(2, push=(0.0, 0.0, 0.0), stalled=True)
    hand.wait_step(3)
    assert not np.any(held())
    values = physics.statistics()
    assert values['stalled_answers'] == 2 and values['stalled_forces_held'] == 1
    hand.accepted(3)   # an answer that is not stalled applies as it is
    hand.wait_step(4)
    np.testing.assert_array_equal(held(), np.broadcast_to(UP, held().shape))
    assert physics.guard.internal_errors == 0
