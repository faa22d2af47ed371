"""Numba kernels of the time-critical traversal (paper Fig. 7); the driver is in traversal.py.

One kernel, :func:`traverse_pairs`, pops and tests queued sphere pairs FIFO (breadth-first) or LIFO
(depth-first, the counter-example), until the queue is empty, a test allowance is used up,
a list is full, or -- for the timed kernels -- the deadline comes closer than the reserve
the caller needs to package and answer: the kernel reads its clock itself
(:mod:`dftc_ros.core.collision.clock`) every ``check_every`` tests, so it stops within one
check interval plus one expansion of the moment it should. With the lazy sphere update
(:mod:`~dftc_ros.core.collision.packed_update`, the one-call query) a popped pair's spheres
are current: the broad phase moves the roots, the first descent into an object its whole tree
(when the time left allows it: ``timer[TIMER_SPHERE_COST]`` seconds per sphere), and each
sphere computed counts as ``UPDATE_TESTS`` tests towards the next clock reading.

The reserve the timed kernels leave is the caller's (``reserve_fixed + reserve_row * rows``)
plus, while COLLISIONLIST is empty, what the response's first row costs beyond its per-row
share (:func:`first_row_cost`): the response takes PAIRLIST from its end, and a root row's
honest answer is a pass over both trees' leaves (its depth bound), so a traversal cut at the
roots leaves the response the time to answer at least that row instead of none.
"""

from dftc_ros.core.collision.clock import (add_move, CLOCK_MONOTONIC, clock_seconds, time_left,
                                           TIMER_SPHERE_COST)
from dftc_ros.core.collision.packed_update import move_lazy_rows, no_lazy
from numba import njit
import numpy as np

INDEX_DTYPE = np.int32
OFFSET_DTYPE = np.int64
REAL_DTYPE = np.float64

# Kernel return codes.
STATUS_DONE = 0             # PAIRLIST is empty: the answer is complete
STATUS_BUDGET = 1           # the chunk's test allowance is used up
STATUS_QUEUE_FULL = 2       # the next expansion does not fit into the queue
STATUS_COLLISIONS_FULL = 3  # the next leaf pair does not fit into COLLISIONLIST
STATUS_DEADLINE = 4         # the timer says the time left is below the reserve

# Slots of the int64 ``counters`` array shared by the kernel and its driver.
COUNTER_HEAD = 0        # queue row of the first queued pair
COUNTER_TAIL = 1        # queue row after the last queued pair
COUNTER_PEAK = 2        # largest queue size seen
COUNTER_TESTS = 3       # sphere tests done
COUNTER_COLLISIONS = 4  # entries in COLLISIONLIST
COUNTER_LENGTH = 5

ORDERS = ('breadth_first', 'depth_first')
REASONS = ('complete', 'deadline', 'test_budget', 'queue_limit')
_UNLIMITED = np.iinfo(np.int64).max
FINISH_ROWS = 4096  # the packaging cost model: unit * (1 + rows copied / FINISH_ROWS)
CHECK_EVERY = 64    # sphere tests between two clock reads of the timed kernels
UPDATE_TESTS = 8    # a lazy sphere update costs about this many sphere tests
_NO_LEAVES = np.zeros(0, dtype=np.int64)   # no first-row reserve (leaf_cost 0)


@njit(cache=True, nogil=True, inline='always')
def first_row_cost(queue, head, tail, found, leaf_start, leaf_stop, leaf_cost, sphere_cost,
                   lazy):
    """Return the seconds the response's first row costs beyond its per-row share.

    0 when COLLISIONLIST holds a row (the response starts with that leaf pair) or PAIRLIST
    is empty; else the last PAIRLIST row (queue row ``tail - 1``, the response's first)
    costs ``leaf_cost`` seconds per leaf beneath its two spheres (``leaf_start`` /
    ``leaf_stop``, the TreeSet's; its depth bound reads them) and, with the lazy update
    (``lazy``, packed_update), ``sphere_cost`` seconds per sphere of its objects not moved
    yet. ``leaf_cost`` 0: not estimated (0).
    """
    if found > 0 or tail <= head or leaf_cost <= 0.0:
        return 0.0
    a = queue[tail - 1, 0]
    b = queue[tail - 1, 1]
    cost = leaf_cost * (leaf_stop[a] - leaf_start[a] + leaf_stop[b] - leaf_start[b])
    object_stamp = lazy[0]
    if object_stamp.shape[0] > 0:
        epoch = lazy[1][0]
        o = lazy[4][a]
        if object_stamp[o] != epoch:
            cost += sphere_cost * (lazy[3][o] - lazy[2][o])
        o_b = lazy[4][b]
        if o_b != o and object_stamp[o_b] != epoch:
            cost += sphere_cost * (lazy[3][o_b] - lazy[2][o_b])
    return cost


@njit(cache=True, nogil=True, inline='always')
def traverse_pairs(first_child, child_count, level, centers, radii, queue, second_descends,
                   collisions, counters, pair_pushed, pair_level, max_tests, max_children,
                   depth_first, timed, timer, reserve_fixed, reserve_row, check_every, lazy,
                   leaf_start, leaf_stop, leaf_cost):
    """Pop and test queued pairs (arguments as for the kernels below; lazy: packed_update).

    leaf_start, leaf_stop, leaf_cost: for the reserve of the response's first row
    (:func:`first_row_cost`; leaf_cost 0: none).
    """
    object_stamp, epochs, object_start, object_stop, sphere_owner = (
        lazy[0], lazy[1], lazy[2], lazy[3], lazy[4])
    epoch = epochs[0]
    lazy_on = object_stamp.shape[0] > 0
    computed_all = 0
    capacity = queue.shape[0]
    collision_capacity = collisions.shape[0]
    head = counters[0]
    tail = counters[1]
    peak = counters[2]
    found = counters[4]
    done = 0
    status = STATUS_DONE
    next_check = 0
    while head < tail:
        if done >= max_tests:
            status = STATUS_BUDGET
            break
        if timed and done >= next_check:
            # leave what packaging and answering (the response) this many rows will need,
            # and what its first row's honest answer costs beyond its share
            needed = reserve_fixed + reserve_row * (tail - head + found) + first_row_cost(
                queue, head, tail, found, leaf_start, leaf_stop, leaf_cost,
                timer[TIMER_SPHERE_COST], lazy)
            if time_left(timer, needed) < needed:
                status = STATUS_DEADLINE
                break
            next_check = done + check_every
        if not depth_first and head > 0 and (capacity - tail) < 64 * max_children:
            for i in range(tail - head):  # move the queued rows to the front
                queue[i, 0] = queue[head + i, 0]
                queue[i, 1] = queue[head + i, 1]
                queue[i, 2] = queue[head + i, 2]
                second_descends[i] = second_descends[head + i]
            tail -= head
            head = 0
        # tests that surely fit: each pushes at most max_children rows and one collision
        safe = min((capacity - tail) // max_children, collision_capacity - found,
                   max_tests - done)
        checked = safe <= 0
        if checked:
            safe = 1
        if timed and next_check - done < safe:
            safe = next_check - done
        stop = done + safe
        while head < tail and done < stop:
            if depth_first:
                tail -= 1
                slot = tail
            else:
                slot = head
                head += 1
            sa = queue[slot, 0]
            sb = queue[slot, 1]
            done += 1
            dx = centers[sa, 0] - centers[sb, 0]
            dy = centers[sa, 1] - centers[sb, 1]
            dz = centers[sa, 2] - centers[sb, 2]
            reach = radii[sa] + radii[sb]
            if dx * dx + dy * dy + dz * dz > reach * reach:
                continue
            count_a = child_count[sa]
            count_b = child_count[sb]
            pair = queue[slot, 2]
            if count_a == 0 and count_b == 0:
                if checked and found >= collision_capacity:
                    status = STATUS_COLLISIONS_FULL
                    break
                collisions[found, 0] = sa
                collisions[found, 1] = sb
                collisions[found, 2] = pair
                found += 1
            else:
                # Fig. 7: the pair's second sphere descends, its children take the first slot
                # (so the other tree descends next); a leaf second lets the first descend
                flag = second_descends[slot]
                descend_b = count_b > 0 if flag else count_a == 0
                # when p.2 descends the roles swap (the flag flips); when p.1 does they stay
                if descend_b == (flag == 1):
                    next_flag = 1 - flag
                else:
                    next_flag = flag
                if descend_b:
                    count = count_b
                    first = first_child[sb]
                else:
                    count = count_a
                    first = first_child[sa]
                if checked and tail + count > capacity:
                    status = STATUS_QUEUE_FULL
                    break
                if lazy_on:
                    o = sphere_owner[first]
                    if object_stamp[o] != epoch:
                        # the first descent into object o: move its whole tree now, if the
                        # time left allows it (else the pair goes back untested)
                        spheres = object_stop[o] - object_start[o]
                        if timed:
                            needed = (reserve_fixed + reserve_row * (tail - head + found)
                                      + timer[TIMER_SPHERE_COST] * spheres + first_row_cost(
                                          queue, head, tail, found, leaf_start, leaf_stop,
                                          leaf_cost, timer[TIMER_SPHERE_COST], lazy))
                            if time_left(timer, needed) < needed:
                                status = STATUS_DEADLINE
                                break
                        object_stamp[o] = epoch
                        moving = clock_seconds(CLOCK_MONOTONIC)
                        computed = move_lazy_rows(lazy, object_start[o], object_stop[o],
                                                  centers, radii)
                        add_move(timer, moving, computed)
                        # the updates' work brings the next clock reading closer
                        stop -= UPDATE_TESTS * computed
                        next_check -= UPDATE_TESTS * computed
                        computed_all += computed
                for k in range(count):
                    # depth-first pushes the last child first: the first child pops first
                    child = first + (count - 1 - k if depth_first else k)
                    if descend_b:
                        queue[tail, 0] = sa
                        queue[tail, 1] = child
                    else:
                        queue[tail, 0] = child
                        queue[tail, 1] = sb
                    queue[tail, 2] = pair
                    second_descends[tail] = next_flag
                    tail += 1
                pair_pushed[pair] += count
                if tail - head > peak:
                    peak = tail - head
            deepest = level[sa] if level[sa] > level[sb] else level[sb]
            if deepest > pair_level[pair]:
                pair_level[pair] = deepest
        if status != STATUS_DONE:
            # no room: give the pair back untested, so capacities never change the answer
            done -= 1
            if depth_first:
                tail += 1
            else:
                head -= 1
            break
    counters[0] = head
    counters[1] = tail
    counters[2] = peak
    counters[3] += done
    counters[4] = found
    epochs[1] += computed_all
    return status


@njit(cache=True, nogil=True)
def breadth_first_chunk(first_child, child_count, level, centers, radii, queue,
                        second_descends, collisions, counters, pair_pushed, pair_level,
                        max_tests, max_children):
    """Pop and test up to ``max_tests`` queued sphere pairs, FIFO (one bounded chunk).

    first_child: (S,) int32 -- global index of the first child, -1 for a leaf.
    child_count: (S,) int32 -- number of children.
    level: (S,) int32 -- depth of each sphere in its own tree.
    centers: (S, 3) float64, metres; radii: (S,) float64, metres -- current spheres.
    queue: (C, 3) int32 -- rows head..tail-1 are queued: (sphere of the pair's first object,
        sphere of its second object, object pair).
    second_descends: (C,) uint8 -- per queue row, 1 when the second column is Fig. 7's p.2
        (the sphere that descends next), 0 when the first column is.
    collisions: (K, 3) int32 -- COLLISIONLIST rows, same layout as the queue.
    counters: (5,) int64 -- head, tail, peak, tests, collisions (updated in place).
    pair_pushed: (P,) int64 -- pairs queued by each object pair's expansions (in place).
    pair_level: (P,) int32 -- deepest sphere level found overlapping per pair (in place).
    max_tests: int -- test allowance of this chunk.
    max_children: int >= 1 -- largest child_count of any sphere.

    Returns one of the STATUS_* codes. Runs of tests that surely fit are done without room
    checks; near the end of the queue the queued rows move to the front, and a pair that needs
    room that is not there is put back untested, so the sequence of tests never depends on
    the capacities.
    """
    return traverse_pairs(first_child, child_count, level, centers, radii, queue,
                          second_descends, collisions, counters, pair_pushed, pair_level,
                          max_tests, max_children, False, False, np.zeros(1), 0.0, 0.0, 1,
                          no_lazy(), _NO_LEAVES, _NO_LEAVES, 0.0)


@njit(cache=True, nogil=True)
def depth_first_chunk(first_child, child_count, level, centers, radii, queue,
                      second_descends, collisions, counters, pair_pushed, pair_level,
                      max_tests, max_children):
    """Do what :func:`breadth_first_chunk` does with a LIFO stack (the counter-example)."""
    return traverse_pairs(first_child, child_count, level, centers, radii, queue,
                          second_descends, collisions, counters, pair_pushed, pair_level,
                          max_tests, max_children, True, False, np.zeros(1), 0.0, 0.0, 1,
                          no_lazy(), _NO_LEAVES, _NO_LEAVES, 0.0)


@njit(cache=True, nogil=True)
def breadth_first_timed(first_child, child_count, level, centers, radii, queue,
                        second_descends, collisions, counters, pair_pushed, pair_level,
                        max_children, timer, reserve_fixed, reserve_row, check_every):
    """Do what :func:`breadth_first_chunk` does until the deadline of ``timer`` is near.

    timer: (TIMER_LENGTH,) float64 -- see :mod:`dftc_ros.core.collision.clock`.
    reserve_fixed: seconds; reserve_row: seconds per PAIRLIST + COLLISIONLIST row -- the
        kernel stops (STATUS_DEADLINE) when less than ``reserve_fixed + reserve_row * rows``
        is left, checked before the first test and then every ``check_every`` tests.
    """
    return traverse_pairs(first_child, child_count, level, centers, radii, queue,
                          second_descends, collisions, counters, pair_pushed, pair_level,
                          np.iinfo(np.int64).max, max_children, False, True, timer,
                          reserve_fixed, reserve_row, check_every, no_lazy(), _NO_LEAVES,
                          _NO_LEAVES, 0.0)


@njit(cache=True, nogil=True)
def depth_first_timed(first_child, child_count, level, centers, radii, queue,
                      second_descends, collisions, counters, pair_pushed, pair_level,
                      max_children, timer, reserve_fixed, reserve_row, check_every):
    """Do what :func:`breadth_first_timed` does with a LIFO stack (the counter-example)."""
    return traverse_pairs(first_child, child_count, level, centers, radii, queue,
                          second_descends, collisions, counters, pair_pushed, pair_level,
                          np.iinfo(np.int64).max, max_children, True, True, timer,
                          reserve_fixed, reserve_row, check_every, no_lazy(), _NO_LEAVES,
                          _NO_LEAVES, 0.0)


@njit(cache=True, nogil=True)
def traverse_lazy(first_child, child_count, level, centers, radii, queue, second_descends,
                  collisions, counters, pair_pushed, pair_level, max_tests, max_children,
                  depth_first, timed, timer, reserve_fixed, reserve_row, check_every, lazy,
                  leaf_start, leaf_stop, leaf_cost):
    """Run the traversal of the one-call query: either order, timed or by test allowance.

    Arguments as for :func:`breadth_first_timed` (max_tests: the test allowance when not
    timed); lazy: the lazy sphere update (:mod:`~dftc_ros.core.collision.packed_update`):
    an object's tree is moved at the first descent into it. leaf_start, leaf_stop (S,)
    int64, the TreeSet's leaf ranges, and leaf_cost (seconds per leaf): the reserve of the
    response's first row (:func:`first_row_cost`).
    """
    if depth_first:
        return traverse_pairs(first_child, child_count, level, centers, radii, queue,
                              second_descends, collisions, counters, pair_pushed, pair_level,
                              max_tests, max_children, True, timed, timer, reserve_fixed,
                              reserve_row, check_every, lazy, leaf_start, leaf_stop,
                              leaf_cost)
    return traverse_pairs(first_child, child_count, level, centers, radii, queue,
                          second_descends, collisions, counters, pair_pushed, pair_level,
                          max_tests, max_children, False, timed, timer, reserve_fixed,
                          reserve_row, check_every, lazy, leaf_start, leaf_stop, leaf_cost)


@njit(cache=True)
def start_kernel(pairs, sphere_offsets, queue, second_descends, counters, pair_pushed,
                 pair_level):
    """Queue the root pair of every object pair and reset the counters.

    pairs: (P, 2) int32; sphere_offsets: (N + 1,) int64; queue: (C >= P, 3) int32;
    second_descends: (C,) uint8; counters: (5,) int64; pair_pushed: (P,) int64 out;
    pair_level: (P,) int32 out.
    """
    count = pairs.shape[0]
    for p in range(count):
        queue[p, 0] = sphere_offsets[pairs[p, 0]]
        queue[p, 1] = sphere_offsets[pairs[p, 1]]
        queue[p, 2] = p
        second_descends[p] = 1   # Fig. 7 starts with p.1 = root of a, p.2 = root of b
        pair_pushed[p] = 0
        pair_level[p] = -1
    counters[0] = 0
    counters[1] = count
    counters[2] = count
    counters[3] = 0
    counters[4] = 0
