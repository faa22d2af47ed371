"""A query with no time left for its response: its answer is marked stalled, not 0 N.

A query stalled (preempted) near its deadline, or given a deadline below its floor, ends its
traversal and skips every response row: its forces read 0 N although the objects press into
each other. The answer says so (``stalled``), the world counts it, and the closed loop holds
the forces it had instead of releasing the contacts for that step. The traversal also leaves
the response the time its first row's honest answer costs (a root row: its leaf bound).
"""

import time

from dftc_ros.core.collision.clock import CLOCK_MONOTONIC, new_timer, start_timer
from dftc_ros.core.collision.packed_update import NO_LAZY
from dftc_ros.core.collision.traversal import (Budget, COUNTER_TESTS, STATUS_DEADLINE,
                                               STATUS_DONE, Traverser)
from dftc_ros.core.collision.traversal_kernels import first_row_cost, traverse_lazy
from dftc_ros.core.world import CollisionWorld, Simulation
from four_blobs import four_blobs
import numpy as np
import pytest


@pytest.fixture(scope='module')
def crowd(tmp_path_factory):
    """Four blobs on a square, close enough that neighbours press into each other."""
    return four_blobs(tmp_path_factory.mktemp('cache'), seed=3)


def test_a_query_without_time_for_its_response_answers_0_n_and_says_it_stalled(crowd):
    scene, prepared, positions, velocities = crowd
    world = CollisionWorld(scene, prepared)
    world.warm_up()
    timely = world.answer(positions, velocities, Budget.seconds(1.0))
    assert timely.contact_count > 0 and not timely.stalled
    assert np.abs(timely.response.net_force).max() > 0.0
    # the deadline passes before the response's first row (as a stall near it does)
    late = world.answer(positions, velocities, Budget.seconds(1e-9))
    rows = late.traversal.collisions.shape[0] + late.traversal.pending.shape[0]
    assert rows > 0 and late.skipped_rows == rows
    assert not np.any(late.response.vertex_forces)   # 0 N while the blobs press
    assert late.stalled and late.statistics()['stalled']
    assert world.counters.stalled == 1
    cut = world.answer(positions, velocities, Budget.tests(3))   # cut, but answered
    assert cut.interrupted and not cut.stalled and world.counters.stalled == 1


def test_the_traversal_leaves_the_time_of_the_first_root_rows_leaf_bound(crowd):
    """Stop when the time left would not cover the reserve plus the first row's leaf pass."""
    scene, prepared, _, _ = crowd
    trees = CollisionWorld(scene, prepared).trees
    packed = trees.packed
    traverser = Traverser(trees)
    roots = packed.sphere_offsets[:2]
    span = int(sum(packed.leaf_stop[r] - packed.leaf_start[r] for r in roots))
    assert span > 0

    def traverse(leaf_cost, left_s=1.0, reserve_s=0.5):
        traverser._start(np.array([[0, 1]], dtype=np.int32))
        timer = new_timer()
        start_timer(timer, CLOCK_MONOTONIC, time.perf_counter() + left_s, 0.0)
        status = traverse_lazy(
            packed.first_child, packed.child_count, packed.level, trees.centers, trees.radii,
            traverser._queue, traverser._second_descends, traverser._collisions,
            traverser._counters, traverser._pair_pushed, traverser._pair_level,
            np.iinfo(np.int64).max, traverser._max_children, False, True, timer, reserve_s,
            0.0, 64, NO_LAZY, packed.leaf_start, packed.leaf_stop, leaf_cost)
        return status, int(traverser._counters[COUNTER_TESTS])

    traverse(0.0)   # compiled (a cold numba cache) outside the timed calls below
    # the root row's leaf bound at 0.3 s: 0.5 s + 0.3 s fit into 1 s, the traversal runs
    assert traverse(0.3 / span) == (STATUS_DONE, traverse(0.0)[1])
    # at 0.6 s they do not: no test, the response keeps the time to answer the root row
    assert traverse(0.6 / span) == (STATUS_DEADLINE, 0)
    # leaf pairs found: the response starts with one of them, no leaf pass reserved
    queue = np.array([[roots[0], roots[1], 0]], dtype=np.int32)
    assert first_row_cost(queue, 0, 1, 1, packed.leaf_start, packed.leaf_stop, 1.0, 0.0,
                          NO_LAZY) == 0.0
    assert first_row_cost(queue, 0, 1, 0, packed.leaf_start, packed.leaf_stop, 1.0, 0.0,
                          NO_LAZY) == span


def test_the_closed_loop_holds_the_last_forces_over_a_stalled_answer(crowd):
    scene, prepared, _, _ = crowd
    simulation = Simulation(scene, prepared, stalled_hold_steps=2)
    simulation.warm_up()
    applied = []
    step = simulation.physics.step

    def recording(forces, **options):
        applied.append([None if f is None else np.array(f) for f in forces])
        return step(forces, **options)

    simulation.physics.step = recording
    first = simulation.cycle(Budget.seconds(1.0))
    assert first.answer.contact_count > 0 and not first.answer.stalled
    assert any(np.any(f) for f in applied[0])
    for k in range(3):
        report = simulation.cycle(Budget.seconds(1e-9))
        assert report.answer.stalled
        if k < 2:   # the forces of the last answer not stalled, not 0 N
            for held, given in zip(applied[0], applied[-1]):
                np.testing.assert_array_equal(held, given)
        else:       # older than stalled_hold_steps: not held any more
            assert not any(np.any(f) for f in applied[-1])
    assert simulation.stalled_held == 2
    fresh = simulation.cycle(Budget.seconds(1.0))
    assert not fresh.answer.stalled and simulation.stalled_held == 2


def test_an_inflated_reserve_that_stalls_a_query_early_is_forgotten(crowd):
    """A reserve gets samples only from the work it lets run: inflated, it must not lock.

    The leaf reserve (seconds per leaf beneath a PAIRLIST row) at a value the platform's
    stalls could teach it: the root row's leaf bound then looks longer than the deadline,
    the traversal makes no test, the response skips the root row, and the answer is stalled
    after a few microseconds. Before, no later query gave a sample (nothing ran), so every
    answer stayed stalled; now the world forgets reserves that cut a query with half its
    deadline unused, and the next query answers.
    """
    scene, prepared, positions, velocities = crowd
    world = CollisionWorld(scene, prepared)
    world.warm_up()
    deadline = 5e-3
    packed = world.trees.packed
    roots = packed.sphere_offsets[:-1]
    span = int(max(packed.leaf_stop[r] - packed.leaf_start[r] for r in roots))
    world.leaf_reserve.value = 4.0 * deadline / span
    stalled = world.answer(positions, velocities, Budget.seconds(deadline))
    assert stalled.stalled and stalled.total_s < 0.5 * deadline
    assert world.counters.reserve_resets == 1
    answers = [world.answer(positions, velocities, Budget.seconds(deadline)) for _ in range(3)]
    assert not any(a.stalled for a in answers)
    assert all(a.contact_count > 0 for a in answers)
    assert world.leaf_reserve.value < 2.0 * deadline / span
