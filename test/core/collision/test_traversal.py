"""Tests of the interruptible sphere-tree traversal against the references."""

import time

from dftc_ros.core.collision.traversal import Budget, Traverser, TreeSet
from dftc_ros.core.errors import DftcError
import numpy as np
import pytest
from reference.naive_collision import (blob_tree, brute_force_leaf_pairs, descent_path,
                                       traversal_leaf_pairs)


def make_tree(seed, offset=(0.0, 0.0, 0.0), branching=4, depth=3, nested=True,
              min_points=3):
    tree, coarse = blob_tree(seed, offset, branching, depth, nested, min_points)
    return tree, coarse.shape[0]


def two_objects(gap, branching=4, depth=3, nested=True, min_points=3, seed=1):
    tree_a, m_a = make_tree(seed, (0.0, 0.0, 0.0), branching, depth, nested, min_points)
    tree_b, m_b = make_tree(seed + 1, (gap, 0.02, -0.01), branching, depth, nested, min_points)
    return TreeSet([tree_a, tree_b], [m_a, m_b])


def local_set(trees, rows):
    local = trees.local_index(rows[:, :2])
    return {(int(a), int(b)) for a, b in local}


@pytest.mark.parametrize('branching,depth,min_points', [(2, 5, 3), (4, 3, 3), (8, 2, 3),
                                                        (3, 4, 40)])
@pytest.mark.parametrize('nested', [True, False])
@pytest.mark.parametrize('gap', [0.05, 0.15, 0.22])
def test_exhaustive_equals_reference(branching, depth, min_points, nested, gap):
    trees = two_objects(gap, branching, depth, nested, min_points)
    tree_a, tree_b = trees.trees
    args = (tree_a, trees.centers_of(0), trees.radii_of(0),
            tree_b, trees.centers_of(1), trees.radii_of(1))
    expected = traversal_leaf_pairs(*args)
    for order in ('breadth_first', 'depth_first'):
        result = Traverser(trees, order=order).run([[0, 1]], Budget.exhaustive())
        assert not result.interrupted and result.reason == 'complete'
        found = local_set(trees, result.collisions)
        assert len(found) == result.collisions.shape[0]  # each leaf pair once
        assert found == expected
    if nested:  # parents enclose children: the hierarchy prunes nothing that collides
        assert expected == brute_force_leaf_pairs(*args)


def test_separated_objects_take_one_test():
    trees = two_objects(1.0)
    result = Traverser(trees).run([[0, 1]])
    assert result.tests == 1 and result.collisions.shape[0] == 0 and not result.interrupted


def test_wrapped_tree_can_prune_overlapping_leaves():
    # the reference semantics differ from brute force somewhere in this family, otherwise the
    # wrapped-tree test above would not test the path rule at all
    differs = 0
    for gap in np.linspace(0.05, 0.25, 9):
        trees = two_objects(gap, 4, 3, nested=False)
        a, b = trees.trees
        args = (a, trees.centers_of(0), trees.radii_of(0), b, trees.centers_of(1),
                trees.radii_of(1))
        differs += len(brute_force_leaf_pairs(*args) - traversal_leaf_pairs(*args))
    assert differs > 0


def generation(trees, rows):
    """Count the descents of each queued pair: the sum of the two sphere levels."""
    level = trees.packed.level
    return level[rows[:, 0]] + level[rows[:, 1]]


@pytest.mark.parametrize('order', ['breadth_first', 'depth_first'])
@pytest.mark.parametrize('nested', [True, False])
def test_interrupted_answer_covers_every_colliding_leaf_pair(order, nested):
    trees = two_objects(0.1, 4, 3, nested)
    tree_a, tree_b = trees.trees
    expected = traversal_leaf_pairs(tree_a, trees.centers_of(0), trees.radii_of(0),
                                    tree_b, trees.centers_of(1), trees.radii_of(1))
    total = Traverser(trees).run([[0, 1]]).tests
    assert total > 20
    for budget in range(0, total + 1, max(1, total // 23)):
        result = Traverser(trees, order=order).run([[0, 1]], Budget.tests(budget))
        assert result.tests == min(budget, total)
        found = local_set(trees, result.collisions)
        pending = local_set(trees, result.pending)
        assert found <= expected
        for leaf_pair in expected - found:
            path = descent_path(tree_a, tree_b, *leaf_pair)
            assert any(step in pending for step in path), (budget, leaf_pair)
        if result.interrupted:
            assert result.reason == 'test_budget' and result.tests == budget


def test_breadth_first_stops_level_by_level_depth_first_does_not():
    trees = two_objects(0.08, 4, 3, nested=True)
    total = Traverser(trees).run([[0, 1]]).tests
    spread_bfs, spread_dfs = [], []
    for budget in range(1, total, max(1, total // 17)):
        bfs = Traverser(trees).run([[0, 1]], Budget.tests(budget))
        dfs = Traverser(trees, order='depth_first').run([[0, 1]], Budget.tests(budget))
        if bfs.interrupted:
            gen = generation(trees, bfs.pending)
            spread_bfs.append(int(gen.max() - gen.min()))
        if dfs.interrupted:
            gen = generation(trees, dfs.pending)
            spread_dfs.append(int(gen.max() - gen.min()))
    assert max(spread_bfs) <= 1
    assert max(spread_dfs) >= 2


def test_global_fifo_shares_the_budget_level_by_level_over_pairs():
    trees_list, counts = [], []
    for k in range(4):
        tree, m = make_tree(10 + k, (0.09 * k, 0.01 * k, 0.0))
        trees_list.append(tree)
        counts.append(m)
    trees = TreeSet(trees_list, counts)
    pairs = np.array([[0, 1], [1, 2], [2, 3], [0, 2]])
    full = Traverser(trees).run(pairs)
    assert np.all(full.pair_collisions[:3] > 0)
    result = Traverser(trees).run(pairs, Budget.tests(full.tests // 3))
    assert result.interrupted
    gen = generation(trees, result.pending)
    assert gen.max() - gen.min() <= 1  # one global FIFO: no pair runs ahead of another
    assert np.all(result.pair_tests[:3] > 0)
    assert result.pair_tests.sum() == result.tests
    # every pair's collisions come oriented (sphere of pairs[p, 0], sphere of pairs[p, 1])
    owner = trees.packed.owner
    for rows in (full.collisions, result.pending):
        assert np.all(owner[rows[:, 0]] == pairs[rows[:, 2], 0])
        assert np.all(owner[rows[:, 1]] == pairs[rows[:, 2], 1])
    # per-pair answers of the joint run equal separate runs
    for p, pair in enumerate(pairs):
        alone = Traverser(trees).run([pair])
        assert local_set(trees, alone.collisions) == local_set(
            trees, full.collisions[full.collisions[:, 2] == p])
        assert alone.tests == full.pair_tests[p]
        assert alone.pair_level[0] == full.pair_level[p]


def test_deterministic_budget_is_reproducible_and_capacity_independent():
    trees = two_objects(0.06, 4, 3)
    budget = Budget.tests(157)
    first = Traverser(trees).run([[0, 1]], budget)
    tiny = Traverser(trees, initial_capacity=1).run([[0, 1]], budget)
    again = Traverser(trees).run([[0, 1]], budget)
    for other in (tiny, again):
        assert np.array_equal(first.collisions, other.collisions)
        assert np.array_equal(first.pending, other.pending)
        assert first.tests == other.tests and first.peak_queue == other.peak_queue
    assert tiny.queue_capacity >= tiny.peak_queue and tiny.chunks > 1


def test_queue_limit_interrupts_and_still_covers():
    trees = two_objects(0.05, 4, 3)
    full = Traverser(trees).run([[0, 1]])
    assert full.peak_queue > 8
    limited = Traverser(trees, initial_capacity=2, max_queue=8).run([[0, 1]])
    assert limited.interrupted and limited.reason == 'queue_limit'
    assert limited.peak_queue <= 8
    tree_a, tree_b = trees.trees
    found = local_set(trees, limited.collisions)
    pending = local_set(trees, limited.pending)
    for leaf_pair in local_set(trees, full.collisions) - found:
        assert any(step in pending for step in descent_path(tree_a, tree_b, *leaf_pair))


class MachineClock:
    """Injected clock of a pretend machine: fixed cost per call plus per sphere test."""

    def __init__(self, traverser, per_test=1e-8, per_call=2e-6):
        self.traverser = traverser
        self.per_test = per_test
        self.per_call = per_call
        self.calls = 0
        self.readings = []

    def __call__(self):
        self.calls += 1
        now = self.calls * self.per_call + self.traverser.tests_done * self.per_test
        self.readings.append(now)
        return now


@pytest.mark.parametrize('deadline', [3e-6, 2e-5, 1e-4, 1e-3])
def test_overshoot_accounting_with_injected_clock(deadline):
    trees = two_objects(0.05, 2, 6, min_points=2)
    traverser = Traverser(trees, min_chunk_tests=16, max_chunk_tests=4096)
    clock = MachineClock(traverser)
    full_tests = Traverser(trees).run([[0, 1]]).tests
    result = traverser.run([[0, 1]], Budget.seconds(deadline, clock))
    assert result.elapsed_s == pytest.approx(clock.readings[-1] - clock.readings[0])
    assert result.overshoot_s == pytest.approx(max(0.0, result.elapsed_s - deadline))
    assert result.deadline_s == deadline
    # the pretend machine costs 1e-8 s per test: a complete run needs full_tests * 1e-8 s
    needed = full_tests * clock.per_test
    if needed < 0.5 * deadline:
        assert not result.interrupted
    if needed > deadline:
        assert result.interrupted and result.reason == 'deadline'
        assert result.tests < full_tests
    # one chunk never runs past the deadline by more than its own allowance plus a call
    assert result.overshoot_s <= 4096 * clock.per_test + 3 * clock.per_call


def test_timed_mode_on_the_real_clock_completes_with_a_long_deadline():
    trees = two_objects(0.05)
    full = Traverser(trees).run([[0, 1]])
    traverser = Traverser(trees)
    traverser.warm_up()
    timed = traverser.run([[0, 1]], Budget.seconds(5.0))
    assert not timed.interrupted and timed.overshoot_s == 0.0
    assert np.array_equal(timed.collisions, full.collisions)


def test_bad_input_is_refused_with_a_named_error():
    trees = two_objects(0.05)
    traverser = Traverser(trees)
    with pytest.raises(DftcError, match='itself'):
        traverser.run([[1, 1]])
    with pytest.raises(DftcError, match='outside'):
        traverser.run([[0, 2]])
    with pytest.raises(DftcError, match='more than once'):
        traverser.run([[0, 1], [1, 0]])
    with pytest.raises(DftcError, match='deadline'):
        Budget.seconds(-1.0)
    with pytest.raises(DftcError, match='order'):
        Traverser(trees, order='sideways')
    with pytest.raises(DftcError, match='finite'):
        trees.set_spheres(0, np.full((trees.trees[0].sphere_count, 3), np.nan),
                          trees.radii_of(0))


def test_one_preempted_run_does_not_stall_the_next_ones():
    trees = two_objects(0.05, 2, 6, min_points=2)
    traverser = Traverser(trees, min_chunk_tests=16, max_chunk_tests=4096)
    full_tests = Traverser(trees).run([[0, 1]]).tests
    clock = MachineClock(traverser)
    for _ in range(5):
        traverser.run([[0, 1]], Budget.seconds(1e-3, clock))
    calm_rate = traverser.test_rate
    # a run where every clock reading jumps by 5 ms (the process lost the CPU)
    clock.per_call = 5e-3
    spiked = traverser.run([[0, 1]], Budget.seconds(1e-3, clock))
    assert spiked.overshoot_s > 0.0
    clock.per_call = 2e-6
    after = traverser.run([[0, 1]], Budget.seconds(1e-3, clock))
    assert traverser.test_rate >= 0.25 * calm_rate
    assert after.tests == full_tests and not after.interrupted


def test_pending_rows_of_a_kept_result_survive_later_runs():
    trees = two_objects(0.05, 4, 3)
    traverser = Traverser(trees)
    kept = traverser.run([[0, 1]], Budget.tests(40))
    snapshot = kept.pending.copy()
    assert snapshot.shape[0] > 0
    for budget in (10, 60, 200, 25):
        other = traverser.run([[0, 1]], Budget.tests(budget))
        assert other.pending.shape[0] > 0
    np.testing.assert_array_equal(kept.pending, snapshot)
    again = traverser.run([[0, 1]], Budget.tests(40))
    np.testing.assert_array_equal(again.pending, snapshot)


def test_in_kernel_clock_stops_before_the_first_test_when_no_time_is_left():
    trees = two_objects(0.05, 2, 6, min_points=2)
    traverser = Traverser(trees)
    for budget in (Budget.seconds(1e-9), Budget.cpu(1e-9)):
        result = traverser.run([[0, 1]], budget)
        assert result.clock == 'kernel' and result.clock_reads >= 1
        assert result.tests == 0 and result.interrupted and result.reason == 'deadline'
        assert result.pending.shape[0] == 1
    # a reserve larger than the deadline leaves the traversal nothing
    reserved = traverser.run([[0, 1]], Budget.seconds(1.0), reserve_fixed_s=10.0)
    assert reserved.tests == 0 and reserved.reason == 'deadline'
    # an injected clock keeps the chunked driver
    injected = traverser.run([[0, 1]], Budget.seconds(1.0, lambda: 0.0))
    assert injected.clock == 'driver' and not injected.interrupted


@pytest.mark.parametrize('budget', [Budget.seconds(5.0), Budget.cpu(5.0)])
def test_in_kernel_clock_with_a_long_deadline_gives_the_complete_answer(budget):
    trees = two_objects(0.05, 2, 6, min_points=2)
    full = Traverser(trees).run([[0, 1]])
    timed = Traverser(trees, check_every=7).run([[0, 1]], budget)
    assert timed.clock == 'kernel' and not timed.interrupted and timed.reason == 'complete'
    assert np.array_equal(timed.collisions, full.collisions) and timed.tests == full.tests
    assert timed.clock_reads >= full.tests // 7


def test_in_kernel_cpu_deadline_ends_close_to_the_deadline():
    """With the thread's CPU clock (no preemption counted) a deadline is kept to microseconds."""
    built = [make_tree(1 + k, (0.01 * k, 0.0, 0.0), 2, 9, min_points=2) for k in range(8)]
    trees = TreeSet([t for t, _ in built], [m for _, m in built])
    pairs = [[i, j] for i in range(8) for j in range(i + 1, 8)]
    traverser = Traverser(trees)
    traverser.warm_up()
    full_tests = traverser.run(pairs).tests
    over, tests = [], []
    for _ in range(30):
        result = traverser.run(pairs, Budget.cpu(3e-4))
        over.append(result.overshoot_s)
        tests.append(result.tests)
    assert np.median(tests) < full_tests   # the deadline really interrupts
    # generous for a loaded machine: one CPU clock read is microseconds in a virtual machine
    assert np.median(over) < 5e-5


def test_budget_counted_from_an_earlier_start_leaves_less_time():
    trees = two_objects(0.05, 2, 6, min_points=2)
    traverser = Traverser(trees)
    started = time.perf_counter() - 1.0   # a query that started a second ago
    late = traverser.run([[0, 1]], Budget.seconds(0.5).counted_from(started))
    assert late.tests == 0 and late.elapsed_s >= 1.0 and late.overshoot_s >= 0.5
