"""Per-shard liveness and shard layouts of the physics node's force intake (probe 2026-12-18).

doc/reliability.md (``collision shard lost``, ``shard layout change``): a shard that stops
answering while the others answer is reported lost once (naming it), counted in
``/diagnostics``, its held answer is dropped and the loop goes on with the live shards; it
rejoins when it answers again. A change of shard layout (an unsharded collision node next to
shards) drops every answer of the old layout, is counted and warned about, and a late answer
of another layout is refused. The collision shards are played by hand (``Shards`` of
test_held_forces), so each test decides exactly which answer arrives when.
"""

import time

import numpy as np
import pytest

pytest.importorskip('rclpy')

from node_scenes import start_physics, two_blobs_scene, write_scene  # noqa: E402, I100
from test_held_forces import DOWN, Shards, UP  # noqa: E402

pytestmark = pytest.mark.ros

TIMEOUT_S = 0.5


def _lockstep(ros, tmp_path, node_cache, **parameters):
    values = {'mode': 'lockstep', 'real_time_factor': 0.0, 'lockstep_timeout': TIMEOUT_S,
              'stale_force_steps': 4, **parameters}
    physics = start_physics(ros, write_scene(tmp_path, two_blobs_scene(speed=0.0, gap=0.02)),
                            node_cache, **values)
    return physics, Shards(ros, physics)


def test_a_silent_shard_is_lost_once_and_lockstep_goes_on_with_the_live_one(
        ros, tmp_path, node_cache):
    physics, hand = _lockstep(ros, tmp_path, node_cache)
    hand.accepted(0, shard=0, shards=2)
    hand.accepted(0, shard=1, shards=2)
    hand.wait_step(1)
    hand.accepted(1, shard=0, shards=2)  # shard 1 stays silent from now on
    assert ros.spin_until(lambda: physics.world.step_index == 2, 10.0)
    assert physics.counters['lockstep_timeouts'] == 1  # it waited for shard 1 once
    assert physics.counters['collision_shards_lost'] == 1
    assert physics.counters['collision_lost'] == 0 and not physics._lost
    assert physics.statistics()['collision_shards_lost_now'] == 1
    # from now on each answer of the live shard starts the next step, no timeout between
    for step in range(2, 12):
        hand.accepted(step, shard=0, shards=2)
        hand.wait_step(step + 1)
    assert physics.counters['lockstep_timeouts'] == 1
    assert physics.counters['collision_shards_lost'] == 1  # reported once, no flip-flop
    assert physics.counters['collision_lost'] == 0 and physics.counters['collision_returned'] == 0
    assert physics.counters['steps_with_stale_forces'] == 0  # its old answer was dropped
    # shard 1 answers again: it rejoins and is awaited again
    hand.accepted(12, shard=1, shards=2)
    assert physics.counters['collision_shards_returned'] == 1
    assert physics.statistics()['collision_shards_lost_now'] == 0
    assert physics.world.step_index == 12  # shard 0 has not answered state 12 yet
    hand.accepted(12, shard=0, shards=2)
    hand.wait_step(13)
    assert physics.counters['collision_shards_lost'] == 1
    assert physics.guard.internal_errors == 0


def test_a_silent_shard_is_lost_once_in_free_running_and_its_stale_answer_dropped(
        ros, tmp_path, node_cache):
    physics, hand = _lockstep(ros, tmp_path, node_cache, mode='free_running',
                              real_time_factor=1.0, stale_force_steps=1000000)

    def answer(shard):
        hand.accepted(physics._stamp_ns // hand.dt_ns, shard=shard, shards=2)

    answer(0)
    answer(1)  # shard 1 answers once, then stays silent
    until = time.monotonic() + 6 * TIMEOUT_S
    while time.monotonic() < until:
        answer(0)
        ros.spin_for(0.03)
    assert physics.counters['collision_shards_lost'] == 1
    assert physics.counters['collision_lost'] == 0
    assert physics.statistics()['collision_shards_lost_now'] == 1
    for _ in range(20):
        answer(0)
        ros.spin_for(0.03)
    # shard 1's old answer is no longer held: the oldest held answer is shard 0's, recent
    assert physics.statistics()['forces_age_steps'] < 0.5 * TIMEOUT_S / physics.scene.time_step
    answer(1)
    assert physics.counters['collision_shards_returned'] == 1
    assert physics.statistics()['collision_shards_lost_now'] == 0
    assert physics.guard.internal_errors == 0


def test_a_layout_change_drops_the_old_answers_and_refuses_late_ones_of_the_old_layout(
        ros, tmp_path, node_cache):
    physics, hand = _lockstep(ros, tmp_path, node_cache, lockstep_timeout=60.0)
    hand.accepted(0, push=DOWN)  # an unsharded collision node answers state 0
    hand.wait_step(1)
    hand.accepted(1, push=UP, shard=1, shards=2)  # then shard 1 of 2 answers state 1
    assert physics.counters['shard_layout_changes'] == 1
    assert physics.statistics()['collision_shards'] == 2
    # the unsharded answer (slot 0) is gone: only shard 1's forces are held, not both
    forces = physics._forces_for_step()[0]
    assert np.allclose(forces, UP)
    hand.accepted(1, push=UP, shard=0, shards=2)
    hand.wait_step(2)
    # the unsharded node's late answer to state 1 is refused: it does not flip the layout
    reason = hand.refused(1, push=DOWN)
    assert 'another layout' in reason and 'shard 0 of 1' in reason
    assert physics.statistics()['collision_shards'] == 2
    assert physics.counters['shard_layout_changes'] == 1
    # a newer answer of the other layout does switch it (counted again)
    hand.accepted(2, push=UP)
    assert physics.statistics()['collision_shards'] == 1
    assert physics.counters['shard_layout_changes'] == 2
    hand.wait_step(3)
    assert physics.guard.internal_errors == 0
