"""Buffers an answer holds are never handed out again; those of dropped answers are reused."""

from dftc_ros.core.collision.buffer_ring import BufferRing, unreferenced
from dftc_ros.core.collision.traversal import Budget
from dftc_ros.core.world import CollisionWorld
from four_blobs import four_blobs
import numpy as np
import pytest


def test_a_set_comes_back_only_when_nothing_holds_any_of_its_arrays():
    ring = BufferRing(lambda n: (np.empty(n), np.empty((n, 3))), size=3)
    first = ring.take(4)
    assert unreferenced(first)   # the ring's own tuple: nothing holds the arrays yet
    view = first[1][:2]   # a view holds its array
    a, b = first
    del first, a, b
    assert ring.take(4) is not None and ring.made == 2   # the view keeps set one busy
    del view
    again = ring.take(4)
    assert ring.made == 2 and again[0].shape == (4,)   # set one or two, both free now
    other = ring.take(5)   # another key: its own set
    assert other[0].shape == (5,) and ring.made == 3


def test_the_ring_replaces_its_oldest_set_when_every_set_is_held():
    ring = BufferRing(lambda n: (np.empty(n),), size=2)
    held = [ring.take(1)[0] for _ in range(3)]   # each taken set stays held
    assert ring.made == 3 and len({id(a) for a in held}) == 3
    del held[0]   # the oldest was replaced: the ring no longer has it
    assert ring.take(1)[0] is not held[0] and ring.made == 4


@pytest.fixture(scope='module')
def crowd(tmp_path_factory):
    """Four blobs on a square, close enough that neighbours press into each other."""
    return four_blobs(tmp_path_factory.mktemp('cache'), seed=5)


def _arrays(answer):
    r, t = answer.response, answer.traversal
    return [r.vertex_forces, r.net_force, r.net_torque, r.contacts, r.depth, r.normal,
            r.magnitude, r.from_pending, r.pair_force, r.pair_max_depth, r.vertex_in_contact,
            t.pairs, t.collisions, t.pending, t.pair_pushed, t.pair_level,
            answer.objects[0].sphere_centers]


def test_kept_answers_are_never_written_and_dropped_ones_are_reused(crowd):
    scene, prepared, positions, velocities = crowd
    world = CollisionWorld(scene, prepared)
    kept = world.answer(positions, velocities, Budget.tests(30))
    copies = [a.copy() for a in _arrays(kept)]
    assert kept.contact_count > 0 and kept.interrupted
    outputs = world._fused._outputs
    for k in range(8):   # other budgets, other states: dropped answers
        moved = [x + 0.0005 * (k % 3) for x in positions]
        world.answer(moved, velocities, Budget.exhaustive() if k % 2 else Budget.tests(5))
    for array, copy in zip(_arrays(kept), copies):
        np.testing.assert_array_equal(array, copy)
    assert outputs.made <= 3   # the dropped answers' outputs came back
    assert world.traverser._free_lists.made <= 3
