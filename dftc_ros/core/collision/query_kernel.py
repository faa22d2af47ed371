"""One numba call for a whole collision query: update, broad phase, traversal, response.

A query used to be five or six kernel calls with Python between them (argument checks, small
allocations, named tuples): on two 5000-triangle models that Python was about half of the
query's floor, the time of a query whose traversal gets no time. :func:`query_kernel` chains
the same kernels in nopython code, in stages the caller picks:

- ``STAGE_FRONT``: refuse non-finite coarse states, the packed heuristic sphere update of
  :mod:`~dftc_ros.core.collision.packed_update` (lazy: each sphere is computed when a later
  stage first reads it, so a cut query pays only for the spheres it read; eager when the
  traversal runs outside the kernel), the broad phase on the root spheres
  (:func:`~dftc_ros.core.collision.broadphase.root_candidate_kernel`), the root pairs queued
  (:func:`~dftc_ros.core.collision.traversal_kernels.start_kernel`), and the deadline timer
  started (:mod:`~dftc_ros.core.collision.clock`);
- ``STAGE_TRAVERSE``: the time-critical traversal (the timed kernel that reads its own clock,
  or a test allowance), which leaves the response the time of its first row's honest answer
  (:func:`~dftc_ros.core.collision.traversal_kernels.first_row_cost`);
- ``STAGE_BACK``: the penalty response (:func:`~dftc_ros.core.collision.response_kernels.
  checked_response_kernel`: the response kernel without a second finiteness pass over the
  states the front stage checked, under the same timer) and the spheres of the active
  contacts (:func:`contact_spheres`).

A normal query is one call with every stage. The caller splits it only when it must act in
between: when PAIRLIST or COLLISIONLIST is full (the driver enlarges it and calls again with
the remaining stages) or when the deadline is on a clock the kernel cannot read (the chunked
Python driver of :class:`~dftc_ros.core.collision.traversal.Traverser` runs the traversal).
Scratch arrays are the caller's, allocated once; every stage writes its clock reading
(``CLOCK_MONOTONIC``, the clock of ``time.perf_counter``) into ``timings``; with a deadline on
the thread's CPU clock the first and the last stage also read that clock
(``TIME_CLOCK_START`` / ``TIME_CLOCK_DONE``), so the caller learns its cost models on the
deadline's clock: a query preempted half its wall time counts half its wall time.
"""

from dftc_ros.core.collision.broadphase import root_candidate_kernel
from dftc_ros.core.collision.clock import (CLOCK_MONOTONIC, clock_seconds,
                                           CLOCK_THREAD_CPUTIME_ID, NO_KERNEL_CLOCK,
                                           start_timer, TIMER_CPU_BASE, TIMER_MOVE_SECONDS,
                                           TIMER_MOVED)
from dftc_ros.core.collision.packed_update import heuristic_packed
from dftc_ros.core.collision.response_kernels import checked_response_kernel, first_non_finite
from dftc_ros.core.collision.traversal_kernels import (start_kernel, STATUS_COLLISIONS_FULL,
                                                       STATUS_QUEUE_FULL, traverse_lazy)
from dftc_ros.core.spheretree.update import coarse_displacement
from numba import njit
import numpy as np


def _inlined(kernel):
    """Return an ``inline='always'`` twin of numba kernel ``kernel`` (the same function).

    :func:`query_kernel` calls its stages through these: a call between compiled functions
    passes (and reference-counts) every array argument, ~27 ns an array on this machine, and
    the stages take 10 to 40 arrays each (several microseconds a query). The response is
    called as it is: numba cannot inline a call of more than 30 arguments (Python passes
    them as ``*args``). Its own stages are not inlined into it either: the sphere moves the
    penalty kernel makes for its depth bounds are fastmath code, and compiled into a larger
    function they round differently in the last bit (answers must equal the base's).
    """
    return njit(inline='always', nogil=True)(kernel.py_func)


_root_candidates = _inlined(root_candidate_kernel)
_start_lists = _inlined(start_kernel)
_traverse = _inlined(traverse_lazy)

STAGE_FRONT = 1
STAGE_TRAVERSE = 2
STAGE_BACK = 4
STAGES_ALL = STAGE_FRONT | STAGE_TRAVERSE | STAGE_BACK

# Slots of the int64 ``result`` array.
RESULT_CODE = 0        # one of the CODE_* values
RESULT_ROW = 1         # the global coarse row that is not finite (CODE_*_NOT_FINITE)
RESULT_PAIRS = 2       # candidate object pairs found by the broad phase
RESULT_STATUS = 3      # traversal status (traversal_kernels.STATUS_*)
RESULT_ACTIVE = 4      # active contacts of the response (the first rows of ``contacts``)
RESULT_PROCESSED = 5   # response rows processed before the timer ran out
RESULT_ROWS = 6        # COLLISIONLIST + PAIRLIST rows handed to the response
RESULT_SPHERES = 7     # distinct spheres in the active contacts
RESULT_LEVEL = 8       # deepest tree level of those spheres (-1: no contact)
RESULT_LEAVES = 9      # leaves beneath the PAIRLIST rows the response processed
RESULT_UPDATED = 10    # spheres the lazy update computed (every packed one when eager)
RESULT_LENGTH = 11

CODE_OK = 0
CODE_POSITIONS_NOT_FINITE = 1
CODE_VELOCITIES_NOT_FINITE = 2
CODE_SPHERES_NOT_FINITE = 3
CODE_FORCE_NOT_FINITE = 4
CODE_LISTS_FULL = 5    # the traversal needs a larger list: enlarge, call again

# Slots of the float64 ``timings`` array (CLOCK_MONOTONIC seconds).
TIME_START = 0
TIME_UPDATED = 1
TIME_SCREENED = 2
TIME_TRAVERSED = 3
TIME_RESPONDED = 4
TIME_DONE = 5
TIME_PENDING = 6       # seconds (not a clock reading) the response spent on PAIRLIST rows
TIME_STOPPED = 7       # the response's rows done (what follows grows with them)
TIME_SPREAD = 8        # their forces spread on the vertices (what follows is fixed work)
TIME_RESPONSE_MOVES = 9  # seconds (not a clock reading) of sphere moves in the response
TIME_CLOCK_START = 10  # the deadline clock's reading at TIME_START (CLOCK_MONOTONIC without one)
TIME_CLOCK_DONE = 11   # the deadline clock's reading at TIME_DONE (same)
TIME_LENGTH = 12


@njit(cache=True, nogil=True)
def contact_spheres(contacts, centers, radii, level, mark, used, used_centers, used_radii):
    """Copy the spheres of the active contacts, sorted, once each; return (count, deepest level).

    contacts: (A, 3) int32 (sphere a, sphere b, pair); centers (S, 3), radii (S,), level (S,)
    the spheres; mark: (S,) bool scratch, all False (left all False); used (2A,) int64,
    used_centers (2A, 3), used_radii (2A,) out. The level is -1 without contacts.
    Sorted by a scan of the marks between the lowest and the highest sphere when they are
    dense there (a crowd's contacts touch most of its trees: no sort, no allocation), else
    by a sort of the few.
    """
    count = 0
    low = mark.shape[0]
    high = -1
    for k in range(contacts.shape[0]):
        for side in range(2):
            s = contacts[k, side]
            if not mark[s]:
                mark[s] = True
                used[count] = s
                count += 1
                if s < low:
                    low = s
                if s > high:
                    high = s
    if count > 1:
        if high - low < 16 * count:
            count = 0
            for s in range(low, high + 1):
                if mark[s]:
                    used[count] = s
                    count += 1
        else:
            used[:count] = np.sort(used[:count])
    deepest = -1
    for k in range(count):
        s = used[k]
        mark[s] = False
        used_centers[k, 0] = centers[s, 0]
        used_centers[k, 1] = centers[s, 1]
        used_centers[k, 2] = centers[s, 2]
        used_radii[k] = radii[s]
        if level[s] > deepest:
            deepest = level[s]
    return count, deepest


_shown_spheres = _inlined(contact_spheres)


@njit(cache=True, nogil=True)
def query_kernel(stages, positions, velocities,
                 packed_count, rest_centers, rest_radii, packed_start, packed_vertices,
                 packed_weight, packed_inverse_sq, rest_coarse, sphere_index, displacement,
                 object_stamp, epoch, object_start, object_stop, lazy_update,
                 centers, radii, first_child, child_count, level, owner, sphere_offsets,
                 assoc_start, assoc_vertices, assoc_weights, vertex_offsets, vertex_owner,
                 leaf_order, leaf_start, leaf_stop,
                 margin, allowed, lower, upper, order, candidates,
                 queue, second_descends, collisions, counters, pair_pushed, pair_level,
                 max_children, depth_first, timed, max_tests, reserve_fixed, reserve_row,
                 check_every, timer, clock_id, end, read_cost,
                 depth_centers, depth_radii, stiffness, damping, inverse_mass, limits,
                 pair_stiffness, pair_damping, rows, depth, normal, magnitude, active,
                 contacts, from_pending, uses, forces, net_force, net_torque, centers_of_mass,
                 pair_force, pair_max_depth, in_contact, answer_reserve, leaf_cost,
                 shown_centers, shown_radii, mark, used, used_centers, used_radii,
                 timings, result):
    """Run the ``stages`` of one collision query (see the module docstring); fill ``result``.

    positions, velocities: (M, 3) float64, the TreeSet's coarse rows, metres and m/s.
    packed_count > 0: run the packed heuristic update with ``rest_centers`` ..
        ``displacement`` (:class:`~dftc_ros.core.collision.packed_update.PackedHeuristic`).
    object_stamp (N,) int64, epoch (2,) int64, object_start, object_stop (N,) int64: the
        lazy update's state (:mod:`~dftc_ros.core.collision.packed_update`); lazy_update:
        move an object's spheres when first needed (else all of them in the front stage).
        The front stage starts a new epoch.
    centers .. leaf_stop: the TreeSet's spheres and topology (``TreeSet.packed``), with
        ``assoc_weights`` the response's share of each association.
    margin .. candidates: the broad phase (:class:`~dftc_ros.core.collision.broadphase.
        BroadPhase`); candidates (C, 2) int32 must hold every allowed pair.
    queue .. pair_level: the traversal lists of
        :class:`~dftc_ros.core.collision.traversal.Traverser` (pair_pushed, pair_level with
        room for every candidate pair); depth_first: LIFO order; timed: stop on ``timer``
        (else after ``max_tests`` tests); reserve_fixed (s), reserve_row (s per row),
        check_every: as for the timed traversal kernels.
    timer, clock_id, end, read_cost: the front stage starts ``timer`` for deadline ``end``
        (absolute, on kernel clock ``clock_id``; NO_KERNEL_CLOCK: no deadline in the kernel).
    depth_centers, depth_radii: the spheres the penetration is measured on (the TreeSet's
        when lazy_update); stiffness, damping: (N, N) per object pair; inverse_mass, limits:
        the per-contact ceilings; pair_stiffness .. from_pending: scratch with room for every
        candidate pair and every list row; uses .. in_contact: outputs as for
        ``response_kernel``; answer_reserve: seconds the response leaves for building the
        answer; leaf_cost: the response's estimate, seconds per leaf beneath a PAIRLIST row.
    shown_centers, shown_radii, mark, used, used_centers, used_radii: as for
        :func:`contact_spheres` (room for two spheres per list row).
    timings: (TIME_LENGTH,) float64; result: (RESULT_LENGTH,) int64 out.
    """
    lazy_on = lazy_update and packed_count > 0
    lazy = (object_stamp if lazy_on else object_stamp[:0], epoch, object_start, object_stop,
            owner, sphere_index, rest_centers, rest_radii, packed_start, packed_vertices,
            packed_weight, packed_inverse_sq, displacement, positions)
    result[RESULT_CODE] = CODE_OK
    if stages & STAGE_FRONT:
        timings[TIME_START] = clock_seconds(CLOCK_MONOTONIC)
        timings[TIME_CLOCK_START] = timings[TIME_START]
        timings[TIME_PENDING] = 0.0
        result[RESULT_LEAVES] = 0
        if clock_id != NO_KERNEL_CLOCK:
            start_timer(timer, clock_id, end, read_cost)
            if clock_id == CLOCK_THREAD_CPUTIME_ID:
                timings[TIME_CLOCK_START] = timer[TIMER_CPU_BASE]
        else:
            timer[0] = NO_KERNEL_CLOCK
        timer[TIMER_MOVE_SECONDS] = 0.0
        timer[TIMER_MOVED] = 0.0
        row = first_non_finite(positions)
        if row >= 0:
            result[RESULT_CODE] = CODE_POSITIONS_NOT_FINITE
            result[RESULT_ROW] = row
            return
        row = first_non_finite(velocities)
        if row >= 0:
            result[RESULT_CODE] = CODE_VELOCITIES_NOT_FINITE
            result[RESULT_ROW] = row
            return
        epoch[0] += 1
        epoch[1] = 0
        if lazy_on:
            coarse_displacement(positions, rest_coarse, displacement)
        elif packed_count > 0:
            heuristic_packed(rest_centers, rest_radii, packed_start, packed_vertices,
                             packed_weight, packed_inverse_sq, rest_coarse, sphere_index,
                             positions, displacement, centers, radii)
        timings[TIME_UPDATED] = clock_seconds(CLOCK_MONOTONIC)
        found = _root_candidates(centers, radii, sphere_offsets, margin, allowed, lower, upper,
                                 order, candidates, lazy)
        if found < 0:
            result[RESULT_CODE] = CODE_SPHERES_NOT_FINITE
            return
        result[RESULT_PAIRS] = found
        result[RESULT_STATUS] = 0
        if found > 0:
            _start_lists(candidates[:found], sphere_offsets, queue, second_descends, counters,
                         pair_pushed[:found], pair_level[:found])
        timings[TIME_SCREENED] = clock_seconds(CLOCK_MONOTONIC)
        if found == 0:
            result[RESULT_UPDATED] = epoch[1] if lazy_on else packed_count
            return
    found = result[RESULT_PAIRS]
    if stages & STAGE_TRAVERSE:
        allowance = np.iinfo(np.int64).max if timed else max_tests - counters[3]
        status = _traverse(first_child, child_count, level, centers, radii, queue,
                           second_descends, collisions, counters, pair_pushed, pair_level,
                           allowance, max_children, depth_first, timed, timer, reserve_fixed,
                           reserve_row, check_every, lazy, leaf_start, leaf_stop, leaf_cost)
        result[RESULT_STATUS] = status
        if status == STATUS_QUEUE_FULL or status == STATUS_COLLISIONS_FULL:
            result[RESULT_CODE] = CODE_LISTS_FULL
            return
    if stages & STAGE_BACK:
        timings[TIME_TRAVERSED] = clock_seconds(CLOCK_MONOTONIC)
        head = counters[0]
        tail = counters[1]
        collided = counters[4]
        count = collided + tail - head
        for p in range(found):
            a = candidates[p, 0]
            b = candidates[p, 1]
            pair_stiffness[p] = stiffness[a, b]
            pair_damping[p] = damping[a, b]
        moves_before = timer[TIMER_MOVE_SECONDS]
        code, kept, processed, leaves, seconds, stopped, spread = checked_response_kernel(
            collisions[:collided], queue[head:tail], rows[:count], depth_centers, depth_radii,
            owner, assoc_start, assoc_vertices, assoc_weights, vertex_offsets, vertex_owner,
            positions, velocities, True, pair_stiffness[:found], pair_damping[:found],
            inverse_mass, limits, centers_of_mass, False, True, depth[:count], normal[:count],
            magnitude[:count], active[:count], uses, forces, net_force, net_torque,
            pair_force[:found], pair_max_depth[:found], contacts[:count], from_pending[:count],
            in_contact, leaf_order, leaf_start, leaf_stop, timer, answer_reserve, leaf_cost,
            lazy)
        timings[TIME_RESPONDED] = clock_seconds(CLOCK_MONOTONIC)
        timings[TIME_PENDING] = seconds
        timings[TIME_STOPPED] = stopped
        timings[TIME_SPREAD] = spread
        timings[TIME_RESPONSE_MOVES] = timer[TIMER_MOVE_SECONDS] - moves_before
        result[RESULT_LEAVES] = leaves
        if code != 0:
            result[RESULT_CODE] = CODE_FORCE_NOT_FINITE
            return
        result[RESULT_ACTIVE] = kept
        result[RESULT_PROCESSED] = processed
        result[RESULT_ROWS] = count
        spheres, deepest = _shown_spheres(contacts[:kept], shown_centers, shown_radii, level,
                                          mark, used, used_centers, used_radii)
        result[RESULT_SPHERES] = spheres
        result[RESULT_LEVEL] = deepest
        result[RESULT_UPDATED] = epoch[1] if lazy_on else packed_count
        timings[TIME_DONE] = clock_seconds(CLOCK_MONOTONIC)
        timings[TIME_CLOCK_DONE] = timings[TIME_DONE]
        if int(timer[0]) == CLOCK_THREAD_CPUTIME_ID:
            timings[TIME_CLOCK_DONE] = clock_seconds(CLOCK_THREAD_CPUTIME_ID)
