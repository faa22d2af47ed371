"""The Python side of the one-call collision query: scratch kept between queries, packaging.

:class:`FusedQuery` holds everything :func:`~dftc_ros.core.collision.query_kernel.query_kernel`
needs besides the query's own coarse states: the TreeSet's arrays, the broad phase's and the
traversal's buffers, and scratch sized for every allowed pair and every list row (grown with
the lists, never per query). :meth:`FusedQuery.run` makes one kernel call in the common case;
it splits the query only when a list must grow or when the deadline is on a clock the kernel
cannot read (then the :class:`~dftc_ros.core.collision.traversal.Traverser`'s chunked driver
runs the traversal between the front and back stages). The arrays an answer keeps (forces,
per-pair totals, contacts, the traversal's lists) are its own: a later query never writes
into them.
"""

import time
from typing import NamedTuple, Optional

from dftc_ros.core.collision.buffer_ring import BufferRing
from dftc_ros.core.collision.clock import (CLOCK_THREAD_CPUTIME_ID, new_timer, NO_KERNEL_CLOCK,
                                           TIMER_MOVE_SECONDS, TIMER_MOVED, TIMER_READS,
                                           TIMER_ROW_COST, TIMER_SPHERE_COST)
from dftc_ros.core.collision.packed_update import object_rows, update_packed
from dftc_ros.core.collision.query_kernel import (
    CODE_FORCE_NOT_FINITE, CODE_LISTS_FULL, CODE_OK, CODE_POSITIONS_NOT_FINITE,
    CODE_SPHERES_NOT_FINITE, CODE_VELOCITIES_NOT_FINITE, query_kernel, RESULT_ACTIVE,
    RESULT_CODE, RESULT_LEAVES, RESULT_LENGTH, RESULT_LEVEL, RESULT_PAIRS, RESULT_PROCESSED,
    RESULT_ROW, RESULT_ROWS, RESULT_SPHERES, RESULT_STATUS, RESULT_UPDATED, STAGE_BACK,
    STAGE_FRONT, STAGE_TRAVERSE, STAGES_ALL, TIME_LENGTH, TIME_PENDING, TIME_RESPONDED,
    TIME_RESPONSE_MOVES, TIME_SPREAD, TIME_STOPPED, TIME_TRAVERSED)
from dftc_ros.core.collision.response import ContactResponse
from dftc_ros.core.collision.traversal import (Budget, STATUS_BUDGET, STATUS_DEADLINE,
                                               TraversalResult, Traverser)
from dftc_ros.core.errors import DftcError
import numpy as np

_UNLIMITED = np.iinfo(np.int64).max
_REASONS = {STATUS_DEADLINE: 'deadline', STATUS_BUDGET: 'test_budget'}


class FusedAnswer(NamedTuple):
    """What one fused query produced (traversal and response None: no candidate pair).

    timings: TIME_LENGTH floats, CLOCK_MONOTONIC seconds of the stage boundaries
    (query_kernel.TIME_*); used, used_centers, used_radii: the spheres of the active contacts
    (global indices, sorted) on the shown spheres; level: their deepest level (-1: none);
    spheres_updated: packed spheres the query moved; pending_leaves, pending_s: leaves
    beneath the PAIRLIST rows the response took and the seconds those rows took, sphere
    moves excluded; moved, move_s: spheres the timed lazy moves computed and the seconds they
    took (response_move_s of them in the response); processed, spread_s: response rows taken
    and the seconds their forces took to spread (the cost models learn from them).
    """

    traversal: Optional[TraversalResult]
    response: Optional[ContactResponse]
    timings: list
    used: np.ndarray
    used_centers: np.ndarray
    used_radii: np.ndarray
    level: int
    spheres_updated: int = 0
    pending_leaves: int = 0
    pending_s: float = 0.0
    moved: int = 0
    move_s: float = 0.0
    response_move_s: float = 0.0
    processed: int = 0
    spread_s: float = 0.0


class FusedQuery:
    """Buffers and driver of the one-call query for a collision world's trees.

    traverser, broad_phase: the world's (their buffers are used in place); packed: the
    world's PackedHeuristic or None; stiffness, damping: (N, N) per object pair; weights:
    (A,) association shares; limits: (inverse_mass, limits) or None; depth_centers /
    depth_radii: spheres the penetration is measured on (None: the trees'); shown spheres
    are the same ones.
    """

    def __init__(self, traverser: Traverser, broad_phase, packed, stiffness, damping, weights,
                 limits, depth_centers=None, depth_radii=None):
        self.traverser = traverser
        self.broad_phase = broad_phase
        self.trees = trees = traverser.trees
        self.packed = packed
        self.stiffness = np.ascontiguousarray(stiffness, dtype=np.float64)
        self.damping = np.ascontiguousarray(damping, dtype=np.float64)
        self.weights = weights
        if limits is None:
            self.inverse_mass, self.limits = np.zeros(0), np.zeros(5)
        else:
            self.inverse_mass = np.asarray(limits[0], dtype=np.float64)
            self.limits = np.asarray(limits[1], dtype=np.float64)
        self.depth_centers = trees.centers if depth_centers is None else depth_centers
        self.depth_radii = trees.radii if depth_radii is None else depth_radii
        vertices = trees.vertex_count
        self.allowed_count = max(int(np.count_nonzero(broad_phase.allowed)) // 2, 1)
        if traverser._queue.shape[0] < self.allowed_count:   # room for every root pair
            size = self.allowed_count
            traverser._queue = np.zeros((size, 3), dtype=np.int32)
            traverser._second_descends = np.zeros(size, dtype=np.uint8)
        self.pair_stiffness = np.zeros(self.allowed_count)
        self.pair_damping = np.zeros(self.allowed_count)
        self.uses = np.zeros(vertices)
        self.mark = np.zeros(trees.sphere_count, dtype=np.bool_)
        self.timer = new_timer()
        self.timings = np.zeros(TIME_LENGTH)
        self.result = np.zeros(RESULT_LENGTH, dtype=np.int64)
        # the lazy sphere update (packed_update): on when the penetration is measured on the
        # trees' own spheres (not the conservative update's heuristic copies)
        objects = trees.object_count
        self.object_stamp = np.zeros(objects, dtype=np.int64)
        self.epoch = np.zeros(2, dtype=np.int64)
        if packed is not None:
            self.object_start, self.object_stop = object_rows(packed, objects)
        else:
            self.object_start = self.object_stop = np.zeros(objects, dtype=np.int64)
        self.lazy = packed is not None and self.depth_centers is trees.centers \
            and self.depth_radii is trees.radii
        self._lazy_now = False
        self._leaf_cost = 0.0
        if packed is not None:
            self._update = (packed.rest_centers.shape[0], packed.rest_centers,
                            packed.rest_radii, packed.assoc_start, packed.assoc_vertices,
                            packed.assoc_weight, packed.assoc_inverse_sq, packed.rest_coarse,
                            packed.sphere_index, packed.displacement)
        else:
            self._update = (0, np.zeros((0, 3)), np.zeros(0), np.zeros(1, np.int64),
                            np.zeros(0, np.int64), np.zeros(0), np.zeros(0),
                            np.zeros((vertices, 3)), np.zeros(0, np.int64),
                            np.zeros((vertices, 3)))
        # the kernel's arguments that never change, in its order (one tuple each, built once:
        # ~95 attribute reads per query cost more than the tuples' unpacking)
        p = trees.packed
        b = broad_phase
        self._front_args = self._update + (self.object_stamp, self.epoch, self.object_start,
                                           self.object_stop)
        self._tree_args = (trees.centers, trees.radii, p.first_child, p.child_count, p.level,
                           p.owner, p.sphere_offsets, p.assoc_start, p.assoc_vertices,
                           self.weights, p.vertex_offsets, p.vertex_owner, p.leaf_order,
                           p.leaf_start, p.leaf_stop, b.margin, b.allowed, b._lower,
                           b._upper, b._order)
        self._depth_first = traverser.order == 'depth_first'
        self._response_args = (self.depth_centers, self.depth_radii, self.stiffness,
                               self.damping, self.inverse_mass, self.limits,
                               self.pair_stiffness, self.pair_damping)
        self._outputs = BufferRing(self._new_outputs)
        self._answer_rows = BufferRing(self._new_answer_rows)
        self._rows_capacity = 0
        self._ensure_rows()

    def _new_outputs(self, _key) -> tuple:
        """Return new arrays for the outputs of one query (see :meth:`run`)."""
        vertices = self.trees.vertex_count
        objects = self.trees.object_count
        pairs = self.allowed_count
        return (np.empty(pairs, dtype=np.int64), np.empty(pairs, dtype=np.int32),
                np.empty((vertices, 3)), np.empty(vertices, dtype=np.bool_),
                np.empty((objects, 3)), np.empty((objects, 3)), np.empty((objects, 3)),
                np.empty((pairs, 2), dtype=np.int32), np.empty((pairs, 3)), np.empty(pairs))

    def _ensure_rows(self) -> None:
        """Scratch for every row the lists can hold (PAIRLIST + COLLISIONLIST)."""
        t = self.traverser
        need = t._queue.shape[0] + t._collisions.shape[0]
        if need <= self._rows_capacity:
            return
        self._rows_capacity = need
        self.rows = np.zeros((need, 3), dtype=np.int32)
        self.active = np.zeros(need, dtype=np.bool_)

    @staticmethod
    def _new_answer_rows(need: int) -> tuple:
        """Return new per-row arrays an answer keeps the first rows of, for ``need`` rows.

        depth, normal, magnitude, contacts, from_pending (the response compacts its active
        contacts to their front) and used, used_centers, used_radii (two spheres a row).
        """
        return (np.empty(need), np.empty((need, 3)), np.empty(need),
                np.empty((need, 3), dtype=np.int32), np.empty(need, dtype=np.bool_),
                np.empty(2 * need, dtype=np.int64), np.empty((2 * need, 3)),
                np.empty(2 * need))

    def _take_answer_rows(self) -> tuple:
        """Take this query's answer rows (free ones of the current capacity) into the args."""
        rows = self._answer_rows.take(self._rows_capacity)
        depth, normal, magnitude, contacts, from_pending, used, used_centers, used_radii = rows
        self._rows_args = (self.rows, depth, normal, magnitude, self.active, contacts,
                           from_pending)
        self._shown_args = (self.depth_centers, self.depth_radii, self.mark, used,
                            used_centers, used_radii)
        return rows

    def update_all(self, positions: np.ndarray) -> None:
        """Move every packed sphere now (a query moves only the spheres it reads)."""
        if self.packed is not None:
            update_packed(self.packed, positions, self.trees.centers, self.trees.radii)
            self.epoch[0] += 1
            self.object_stamp[:] = self.epoch[0]

    def run(self, positions: np.ndarray, velocities: np.ndarray, budget: Budget,
            clock_id: int, start: float, reserve_fixed: float, reserve_row: float,
            answer_reserve: float, leaf_cost: float = 0.0, sphere_cost: float = 0.0,
            row_cost: float = 0.0) -> FusedAnswer:
        """Answer one query on the TreeSet's coarse rows (M, 3) float64 (checked shapes).

        budget: the query's; clock_id: the kernel clock of its deadline (NO_KERNEL_CLOCK for
        tests / exhaustive budgets or a clock the kernel cannot read); start: the deadline
        clock's reading at the query's start; reserve_fixed (s) and reserve_row (s per row):
        time the traversal leaves for the response and the answer; answer_reserve: time the
        response leaves for the answer; leaf_cost, sphere_cost, row_cost: the estimates of
        the seconds per leaf beneath a PAIRLIST row, per sphere a lazy move computes and per
        response row's spreading after the response's stop;
        beneath a PAIRLIST row. The packed spheres are updated lazily (only those the query
        reads) unless the traversal runs in the Python driver.
        """
        t = self.traverser
        t.fresh_lists()
        self._ensure_rows()
        answer_rows = self._take_answer_rows()
        trees = self.trees
        packed_trees = trees.packed
        seconds = budget.kind == 'seconds'
        timed = seconds and clock_id != NO_KERNEL_CLOCK
        end = start + budget.value if seconds else 0.0
        read_cost = t.read_cost(clock_id) if clock_id == CLOCK_THREAD_CPUTIME_ID else 0.0
        max_tests = int(budget.value) if budget.kind == 'tests' else _UNLIMITED
        # the answer's own arrays: a set no earlier answer holds any more, or new ones
        (pair_pushed, pair_level, forces, in_contact, net_force, net_torque, centers_of_mass,
         candidates, pair_force, pair_max_depth) = self._outputs.take(None)
        t._pair_pushed, t._pair_level = pair_pushed, pair_level   # for the chunked driver
        stages = STAGES_ALL if timed or not seconds else STAGE_FRONT
        self._lazy_now = self.lazy and stages == STAGES_ALL
        self._leaf_cost = float(leaf_cost)
        self.timer[TIMER_SPHERE_COST] = sphere_cost
        self.timer[TIMER_ROW_COST] = row_cost
        chunks = 0
        reason = 'complete'
        while True:
            self._call(stages, positions, velocities, candidates, pair_pushed, pair_level, timed,
                       max_tests, reserve_fixed, reserve_row, clock_id if timed else
                       NO_KERNEL_CLOCK, end, read_cost, forces, in_contact, net_force,
                       net_torque, centers_of_mass, pair_force, pair_max_depth,
                       answer_reserve)
            # one conversion to Python ints (numpy scalar reads cost ~0.1 us each)
            result = self.result.tolist()
            code = result[RESULT_CODE]
            if code == CODE_OK and stages & STAGE_TRAVERSE:
                chunks += 1
            if code == CODE_LISTS_FULL:
                chunks += 1
                if t._grow(result[RESULT_STATUS]):
                    self._ensure_rows()
                    answer_rows = self._take_answer_rows()
                    stages = STAGE_TRAVERSE | STAGE_BACK
                    continue
                reason = 'queue_limit'
                stages = STAGE_BACK
                continue
            if code != CODE_OK:
                self._refuse(code)
            found = result[RESULT_PAIRS]
            if found == 0:
                return FusedAnswer(None, None, self.timings.tolist(), np.zeros(0, np.int64),
                                   np.zeros((0, 3)), np.zeros(0), -1, result[RESULT_UPDATED])
            if stages == STAGE_FRONT:   # deadline on a clock only Python can read
                reason, chunks = t._run_timed(start, budget.value, budget.clock)
                self._ensure_rows()
                answer_rows = self._take_answer_rows()
                stages = STAGE_BACK
                continue
            break
        timings = self.timings.tolist()
        if reason == 'complete':
            reason = _REASONS.get(result[RESULT_STATUS], 'complete')
        traversal, _ = t.hand_over(candidates[:found], pair_pushed[:found], pair_level[:found],
                                   reason, chunks, 'kernel' if timed else
                                   ('driver' if seconds else ''),
                                   int(self.timer[TIMER_READS]) if timed else 0, timings[0],
                                   time.perf_counter, budget.value if seconds else None)
        kept = result[RESULT_ACTIVE]
        depth, normal, magnitude, contacts, from_pending, used, used_centers, used_radii = \
            answer_rows   # the answer's own (a BufferRing set): no copies
        response = ContactResponse(
            forces, net_force, net_torque, centers_of_mass, contacts[:kept], depth[:kept],
            normal[:kept], magnitude[:kept], from_pending[:kept], pair_force[:found],
            pair_max_depth[:found],
            in_contact, traversal, timings[TIME_RESPONDED] - timings[TIME_TRAVERSED],
            packed_trees.vertex_offsets, packed_trees.sphere_offsets, packed_trees.owner,
            result[RESULT_ROWS] - result[RESULT_PROCESSED])
        spheres = result[RESULT_SPHERES]
        move_s, moved = self.timer[TIMER_MOVE_SECONDS:TIMER_MOVED + 1].tolist()
        return FusedAnswer(traversal, response, timings, used[:spheres],
                           used_centers[:spheres], used_radii[:spheres], result[RESULT_LEVEL],
                           result[RESULT_UPDATED], result[RESULT_LEAVES],
                           timings[TIME_PENDING] - timings[TIME_RESPONSE_MOVES], int(moved),
                           move_s, timings[TIME_RESPONSE_MOVES], result[RESULT_PROCESSED],
                           timings[TIME_SPREAD] - timings[TIME_STOPPED])

    def _call(self, stages, positions, velocities, candidates, pair_pushed, pair_level, timed,
              max_tests,
              reserve_fixed, reserve_row, clock_id, end, read_cost, forces, in_contact,
              net_force, net_torque, centers_of_mass, pair_force, pair_max_depth,
              answer_reserve) -> None:
        t = self.traverser
        query_kernel(
            stages, positions, velocities, *self._front_args, self._lazy_now,
            *self._tree_args, candidates, t._queue, t._second_descends, t._collisions,
            t._counters, pair_pushed, pair_level, t._max_children, self._depth_first, timed,
            max_tests, reserve_fixed, reserve_row, t.check_every, self.timer, clock_id, end,
            read_cost, *self._response_args, *self._rows_args, self.uses, forces, net_force,
            net_torque, centers_of_mass, pair_force, pair_max_depth, in_contact,
            answer_reserve, self._leaf_cost, *self._shown_args, self.timings, self.result)

    def _refuse(self, code: int) -> None:
        trees = self.trees
        if code in (CODE_POSITIONS_NOT_FINITE, CODE_VELOCITIES_NOT_FINITE):
            row = int(self.result[RESULT_ROW])
            obj = int(trees.packed.vertex_owner[row])
            what = 'positions' if code == CODE_POSITIONS_NOT_FINITE else 'velocities'
            raise DftcError(f'{trees.names[obj]}: coarse {what} are not finite')
        if code == CODE_SPHERES_NOT_FINITE:
            raise DftcError('sphere boxes are not finite: check the sphere update')
        if code == CODE_FORCE_NOT_FINITE:
            raise DftcError('penalty response produced a non-finite force: check stiffness, '
                            'damping and sphere state')
        raise DftcError(f'collision query kernel: unknown result code {code}')
