"""Time-critical, interruptible sphere-tree traversal (paper Sec. 4.2, Fig. 7): the driver.

All objects' trees are packed into one set of global arrays (:class:`TreeSet`, in
:mod:`~dftc_ros.core.collision.tree_set`); the kernels are in
:mod:`~dftc_ros.core.collision.traversal_kernels`. One traversal handles every candidate object
pair at once: their root pairs start in a single FIFO (PAIRLIST), so the budget is shared
fairly, level by level (generation by generation) over all pairs.

Per popped pair ``(p1, p2)`` the kernel counts one sphere test; if the spheres overlap:

- both leaves: the pair goes to COLLISIONLIST;
- ``p2`` is not a leaf: ``(child, p1)`` is queued for every child of ``p2`` -- the descending
  tree alternates because the child moves to the first slot (Fig. 7);
- ``p2`` is a leaf, ``p1`` is not: ``(child, p2)`` is queued for every child of ``p1``. Fig. 7
  queues the swapped pair ``(p2, p1)`` instead and tests it again; going straight to the
  children gives the same pairs one redundant test earlier.

Budgets (:class:`Budget`): exhaustive (run to the end, the reference), a deterministic count of
sphere tests (exact, reproducible) or seconds on a clock:

- the wall clock (``time.perf_counter``, the default) or the thread's CPU clock
  (``time.thread_time``, :meth:`Budget.cpu`): the kernel reads that clock itself
  (:mod:`~dftc_ros.core.collision.clock`) every ``check_every`` tests and stops as soon as the
  time left is below the reserve for packaging (and, in a whole query, the response):
  ``reserve_fixed + reserve_row * rows`` for the rows then in PAIRLIST + COLLISIONLIST;
- any other callable (an injected clock, for deterministic tests): the kernel runs in bounded
  chunks from a Python driver, each chunk sized from the measured test rate so that it ends
  well before the deadline (at least ``min_chunk_tests``, at most ``max_chunk_tests``).

The packaging reserve is learned as the p90 of the last 32 runs (capped), so one preempted run
cannot inflate it (:class:`~dftc_ros.core.collision.reserve.RobustReserve`).

On an interrupt the pairs still queued are returned as ``pending`` (PAIRLIST: assumed colliding,
see :mod:`dftc_ros.core.collision.response`). ``order='depth_first'`` runs the same kernel
with a LIFO stack instead of the FIFO: the counter-example the paper argues against (branches
never tested).

PAIRLIST is a preallocated linear array (rows head..tail-1 queued); near its end the kernel
moves the queued rows to the front, and when they fill it the driver doubles it, up to
``max_queue`` entries; past that limit the traversal stops as if interrupted (reason
``'queue_limit'``), so memory stays bounded. COLLISIONLIST grows the same way. A pair that finds
no room is put back untested, so the answer never depends on the capacities. The peak PAIRLIST
size of every run is reported. A result's ``collisions`` and ``pending`` are the lists
themselves (no copy): the next run takes fresh lists.
"""

import time
from typing import Callable, NamedTuple, Optional

from dftc_ros.core.collision.buffer_ring import BufferRing
from dftc_ros.core.collision.clock import (CLOCK_THREAD_CPUTIME_ID, kernel_clock,
                                           measure_read_cost, new_timer, NO_KERNEL_CLOCK,
                                           start_timer, TIMER_READS)
from dftc_ros.core.collision.reserve import RobustReserve
from dftc_ros.core.collision.traversal_kernels import (  # noqa: F401 (re-exported)
    breadth_first_chunk, breadth_first_timed, CHECK_EVERY, COUNTER_COLLISIONS, COUNTER_HEAD,
    COUNTER_LENGTH, COUNTER_PEAK, COUNTER_TAIL, COUNTER_TESTS, depth_first_chunk,
    depth_first_timed, FINISH_ROWS, INDEX_DTYPE, OFFSET_DTYPE, ORDERS, REAL_DTYPE, REASONS,
    start_kernel, STATUS_BUDGET, STATUS_COLLISIONS_FULL, STATUS_DEADLINE, STATUS_DONE,
    STATUS_QUEUE_FULL)
from dftc_ros.core.collision.tree_set import PackedTrees, TreeSet  # noqa: F401 (re-exported)
from dftc_ros.core.errors import DftcError
from numba import njit
import numpy as np

_UNLIMITED = np.iinfo(np.int64).max


class Budget(NamedTuple):
    """How long a traversal may run.

    kind: 'exhaustive' (to the end), 'tests' (a number of sphere tests) or 'seconds'.
    value: the test count or the deadline in seconds (ignored when exhaustive).
    clock: for 'seconds', a callable returning seconds (default ``time.perf_counter``);
        ``time.perf_counter`` / ``time.monotonic`` and ``time.thread_time`` are read inside
        the kernel, any other callable by a chunked Python driver.
    start: for 'seconds', the clock reading the deadline counts from (default: the start
        of the call), so a caller can hand the traversal what is left of a longer query.
    """

    kind: str
    value: float = 0.0
    clock: Optional[Callable[[], float]] = None
    start: Optional[float] = None

    @staticmethod
    def exhaustive() -> 'Budget':
        return Budget('exhaustive')

    @staticmethod
    def tests(count: int) -> 'Budget':
        if int(count) != count or count < 0:
            raise DftcError(f'test budget must be a non-negative integer, got {count!r}')
        return Budget('tests', int(count))

    @staticmethod
    def seconds(deadline: float, clock: Optional[Callable[[], float]] = None) -> 'Budget':
        if not np.isfinite(deadline) or deadline <= 0.0:
            raise DftcError(f'deadline must be a positive finite number of seconds, '
                            f'got {deadline!r}')
        return Budget('seconds', float(deadline), clock)

    @staticmethod
    def cpu(deadline: float) -> 'Budget':
        """Seconds of this thread's CPU time (preemption by other processes not counted)."""
        return Budget.seconds(deadline, time.thread_time)

    def counted_from(self, start: float) -> 'Budget':
        """Return the same budget with its deadline counted from clock reading ``start``."""
        return self._replace(start=float(start))


class TraversalResult(NamedTuple):
    """The answer of one traversal; sphere indices are global (see :class:`TreeSet`).

    pairs: (P, 2) int32 -- the candidate object pairs (a, b) traversed.
    collisions: (K, 3) int32 -- COLLISIONLIST: (sphere of a, sphere of b, pair) leaf pairs
        that overlap, in the order found.
    pending: (Q, 3) int32 -- PAIRLIST left untested by an interrupt, same layout, queue order.
    tests: total sphere tests done.
    pair_pushed: (P,) int64 -- sphere pairs queued by each object pair's expansions.
    pair_level: (P,) int32 -- deepest tree level of a sphere in an *overlapping* tested pair,
        per object pair (-1: not even the root pair overlapped).
    peak_queue: largest PAIRLIST size during the run (entries of 12 bytes).
    queue_capacity: PAIRLIST capacity at the end (entries).
    interrupted: True when pending pairs remain.
    reason: 'complete', 'deadline', 'test_budget' or 'queue_limit'.
    order: 'breadth_first' or 'depth_first'.
    elapsed_s: wall time of the whole call, seconds, on the budget's clock (or perf_counter).
    deadline_s: the deadline in seconds, or None.
    overshoot_s: max(0, elapsed_s - deadline_s), 0 without a deadline.
    chunks: kernel calls made.
    clock: 'kernel' (the kernel read the clock), 'driver' (chunked, injected clock) or ''
        (no deadline).
    clock_reads: clock reads made by the kernel.
    """

    pairs: np.ndarray
    collisions: np.ndarray
    pending: np.ndarray
    tests: int
    pair_pushed: np.ndarray
    pair_level: np.ndarray
    peak_queue: int
    queue_capacity: int
    interrupted: bool
    reason: str
    order: str
    elapsed_s: float
    deadline_s: Optional[float]
    overshoot_s: float
    chunks: int
    clock: str = ''
    clock_reads: int = 0

    @property
    def pair_tests(self) -> np.ndarray:
        """(P,) int64: sphere tests per object pair (root pair + queued - still queued)."""
        return 1 + self.pair_pushed - self.pair_pending

    @property
    def pair_collisions(self) -> np.ndarray:
        """(P,) int64: COLLISIONLIST entries per object pair."""
        return np.bincount(self.collisions[:, 2], minlength=self.pairs.shape[0])

    @property
    def pair_pending(self) -> np.ndarray:
        """(P,) int64: PAIRLIST entries left per object pair."""
        return np.bincount(self.pending[:, 2], minlength=self.pairs.shape[0])


@njit(cache=True)
def _pair_defect(pairs, object_count):
    """Return (code, row) of the first bad pair: 1 out of range, 2 self pair, 3 repeated."""
    count = pairs.shape[0]
    keys = np.empty(count, dtype=np.int64)
    for row in range(count):
        a = pairs[row, 0]
        b = pairs[row, 1]
        if a < 0 or b < 0 or a >= object_count or b >= object_count:
            return 1, row
        if a == b:
            return 2, row
        keys[row] = min(a, b) * object_count + max(a, b)
    order = np.argsort(keys, kind='mergesort')
    first_repeat = count
    for i in range(1, count):
        if keys[order[i]] == keys[order[i - 1]]:
            first_repeat = min(first_repeat, max(order[i], order[i - 1]))
    if first_repeat < count:
        return 3, first_repeat
    return 0, -1


def check_pairs(pairs, object_count: int) -> np.ndarray:
    """Return candidate object pairs as (P, 2) int32 after checking them.

    Raises DftcError naming the first bad row: out of range, self pair or repeated.
    """
    pairs = np.asarray(pairs)
    if pairs.size == 0:
        return np.zeros((0, 2), dtype=INDEX_DTYPE)
    if pairs.ndim != 2 or pairs.shape[1] != 2 or not np.issubdtype(pairs.dtype, np.integer):
        raise DftcError(f'object pairs must be a (P, 2) integer array, got {pairs.shape} '
                        f'{pairs.dtype}')
    pairs = np.ascontiguousarray(pairs, dtype=np.int64)
    code, row = _pair_defect(pairs, int(object_count))
    if code:
        shown = (int(pairs[row, 0]), int(pairs[row, 1]))
        problem = {1: f'object index outside 0..{object_count - 1}',
                   2: 'an object cannot be paired with itself (self-collision is not '
                      'supported)',
                   3: 'is listed more than once'}[code]
        raise DftcError(f'object pair {row} = {shown}: {problem}')
    return pairs.astype(INDEX_DTYPE)


def _new_lists(capacities):
    """Return new (PAIRLIST, its flags, COLLISIONLIST) for (queue, collision) capacities."""
    queue, collisions = capacities
    return (np.empty((queue, 3), dtype=INDEX_DTYPE), np.empty(queue, dtype=np.uint8),
            np.empty((collisions, 3), dtype=INDEX_DTYPE))


class Traverser:
    """Reusable driver of the chunk kernels over a :class:`TreeSet`.

    trees: the packed trees; their current spheres are read at every :meth:`run`.
    order: 'breadth_first' (FIFO, the paper's) or 'depth_first' (LIFO counter-example).
    initial_capacity: starting PAIRLIST / COLLISIONLIST capacity, entries.
    max_queue: hard limit of either list, entries (memory bound).
    min_chunk_tests: smallest test allowance of one chunk in the wall-clock mode.
    max_chunk_tests: largest test allowance of one chunk in the wall-clock mode.
    chunk_fraction: share of the time left that one chunk may use (0 < f < 1).
    test_rate: initial estimate of sphere tests per second (refined from every timed chunk).
    check_every: sphere tests between two clock reads of the in-kernel deadline.
    """

    def __init__(self, trees: TreeSet, order: str = 'breadth_first',
                 initial_capacity: int = 4096, max_queue: int = 1 << 22,
                 min_chunk_tests: int = 64, max_chunk_tests: int = 8192,
                 chunk_fraction: float = 0.6, test_rate: float = 2.0e7,
                 check_every: int = CHECK_EVERY):
        if order not in ORDERS:
            raise DftcError(f'traversal order {order!r} unknown; expected one of {ORDERS}')
        if not 0.0 < chunk_fraction < 1.0:
            raise DftcError(f'chunk_fraction must lie in (0, 1), got {chunk_fraction!r}')
        if initial_capacity < 1 or max_queue < initial_capacity:
            raise DftcError(f'need 1 <= initial_capacity <= max_queue, got {initial_capacity}'
                            f' and {max_queue}')
        if min_chunk_tests < 1 or max_chunk_tests < min_chunk_tests:
            raise DftcError(f'need 1 <= min_chunk_tests <= max_chunk_tests, got '
                            f'{min_chunk_tests} and {max_chunk_tests}')
        if not np.isfinite(test_rate) or test_rate <= 0.0:
            raise DftcError(f'test_rate must be positive, got {test_rate!r}')
        if int(check_every) != check_every or check_every < 1:
            raise DftcError(f'check_every must be an integer >= 1, got {check_every!r}')
        self.trees = trees
        self.order = order
        self.max_queue = int(max_queue)
        self.min_chunk_tests = int(min_chunk_tests)
        self.max_chunk_tests = int(max_chunk_tests)
        self.chunk_fraction = float(chunk_fraction)
        self.test_rate = float(test_rate)
        self.check_every = int(check_every)
        # seconds to package an answer, per unit of (1 + queued rows / FINISH_ROWS): p90 of
        # the last 32 runs, at most 50 us
        self.finish_reserve = RobustReserve(initial=5e-6, cap=5e-5)
        self._kernel = depth_first_chunk if order == 'depth_first' else breadth_first_chunk
        self._timed_kernel = depth_first_timed if order == 'depth_first' \
            else breadth_first_timed
        self._timer = new_timer()
        self._read_costs = {}
        self._max_children = max(1, int(trees.packed.child_count.max()))
        capacity = int(initial_capacity)
        self._queue = np.zeros((capacity, 3), dtype=INDEX_DTYPE)
        self._second_descends = np.zeros(capacity, dtype=np.uint8)
        self._collisions = np.zeros((capacity, 3), dtype=INDEX_DTYPE)
        self._counters = np.zeros(COUNTER_LENGTH, dtype=np.int64)
        self._pair_pushed = np.zeros(0, dtype=np.int64)
        self._pair_level = np.zeros(0, dtype=INDEX_DTYPE)
        self._checked_pairs = None
        self._handed_over = False
        self._free_lists = BufferRing(_new_lists)

    @property
    def tests_done(self) -> int:
        """Sphere tests done so far in the current (or last) run."""
        return int(self._counters[COUNTER_TESTS])

    def warm_up(self) -> None:
        """Compile the kernels (if not cached) before anything is timed."""
        if self.trees.object_count >= 2:
            self.run(np.array([[0, 1]]), Budget.exhaustive())
            self.run(np.array([[0, 1]]), Budget.seconds(1e-3))
            self.run(np.array([[0, 1]]), Budget.cpu(1e-3))
            self.run(np.array([[0, 1]]), Budget.tests(1))

    def _call(self, allowance: int) -> int:
        packed = self.trees.packed
        return self._kernel(packed.first_child, packed.child_count, packed.level,
                            self.trees.centers, self.trees.radii, self._queue,
                            self._second_descends, self._collisions, self._counters,
                            self._pair_pushed, self._pair_level, allowance,
                            self._max_children)

    def kernel_seconds(self, pairs, clock: Callable[[], float] = time.perf_counter):
        """Run an exhaustive traversal and time only the kernel calls (for benchmarks).

        Returns (seconds inside the kernel, sphere tests). Python-side setup and packaging
        are left out, and so is list growth.
        """
        self._start(self._pairs(pairs))
        spent = 0.0
        while True:
            started = clock()
            status = self._call(_UNLIMITED)
            spent += clock() - started
            if status == STATUS_DONE:
                return spent, self.tests_done
            if not self._grow(status):
                raise DftcError('kernel_seconds: the lists hit max_queue')

    def _grow(self, status: int) -> bool:
        """Enlarge the list that is full; False when ``max_queue`` forbids it."""
        counters = self._counters
        if status == STATUS_QUEUE_FULL:
            capacity = self._queue.shape[0]
            if capacity >= self.max_queue:
                return False
            head = int(counters[COUNTER_HEAD])
            tail = int(counters[COUNTER_TAIL])
            size = min(2 * capacity, self.max_queue)
            queue = np.zeros((size, 3), dtype=INDEX_DTYPE)
            queue[:tail - head] = self._queue[head:tail]
            flags = np.zeros(size, dtype=np.uint8)
            flags[:tail - head] = self._second_descends[head:tail]
            self._queue, self._second_descends = queue, flags
            counters[COUNTER_HEAD] = 0
            counters[COUNTER_TAIL] = tail - head
            return True
        capacity = self._collisions.shape[0]
        if capacity >= self.max_queue:
            return False
        grown = np.zeros((min(2 * capacity, self.max_queue), 3), dtype=INDEX_DTYPE)
        grown[:capacity] = self._collisions
        self._collisions = grown
        return True

    def _pairs(self, pairs) -> np.ndarray:
        """Check the pairs, skipped when the caller passes the same unchanged array again."""
        last = self._checked_pairs
        if last is not None and pairs is last[0] and pairs.tobytes() == last[1]:
            return last[2]
        checked = check_pairs(pairs, self.trees.object_count)
        if isinstance(pairs, np.ndarray):
            self._checked_pairs = (pairs, pairs.tobytes(), checked)
        return checked

    def fresh_lists(self) -> None:
        """Replace the lists the last result kept by free ones of the same capacity.

        Free: lists of an earlier result that nothing holds any more (:class:`~dftc_ros.core.
        collision.buffer_ring.BufferRing`), else new ones.
        """
        if self._handed_over:
            self._queue, self._second_descends, self._collisions = self._free_lists.take(
                (self._queue.shape[0], self._collisions.shape[0]))
            self._handed_over = False

    def _start(self, pairs: np.ndarray) -> None:
        """Take a free queue big enough and queue the root pairs of ``pairs``."""
        self.fresh_lists()
        count = pairs.shape[0]
        if count > self._queue.shape[0]:
            if count > self.max_queue:
                raise DftcError(f'{count} object pairs exceed max_queue = {self.max_queue}')
            size = max(count, 2 * self._queue.shape[0])
            self._queue = np.zeros((size, 3), dtype=INDEX_DTYPE)
            self._second_descends = np.zeros(size, dtype=np.uint8)
        self._pair_pushed = np.empty(count, dtype=np.int64)
        self._pair_level = np.empty(count, dtype=INDEX_DTYPE)
        start_kernel(pairs, self.trees.packed.sphere_offsets, self._queue,
                     self._second_descends, self._counters, self._pair_pushed,
                     self._pair_level)

    def run(self, pairs, budget: Budget = Budget.exhaustive(), reserve_fixed_s: float = 0.0,
            reserve_row_s: float = 0.0, trusted_pairs: bool = False) -> TraversalResult:
        """Traverse every candidate object pair under one shared budget.

        pairs: (P, 2) int -- object pairs (a, b), a != b, each pair once.
        budget: see :class:`Budget`.
        reserve_fixed_s, reserve_row_s: for a deadline, time the caller needs after the
            traversal, seconds and seconds per PAIRLIST + COLLISIONLIST row (the response of
            a whole query); the traversal's own packaging reserve is added.
        trusted_pairs: the caller vouches that ``pairs`` is a valid (P, 2) int32 array (the
            broad phase's output): it is not checked again.
        """
        clock = budget.clock if budget.clock is not None else time.perf_counter
        kind = budget.kind
        if kind not in ('exhaustive', 'tests', 'seconds'):
            raise DftcError(f'budget kind {kind!r} unknown')
        start = budget.start if budget.start is not None and kind == 'seconds' else clock()
        if not trusted_pairs:
            pairs = self._pairs(pairs)
        self._start(pairs)
        counters = self._counters
        chunks = 0
        reason = 'complete'
        clock_kind = ''
        reads = 0
        if kind == 'seconds':
            clock_id = kernel_clock(budget.clock)
            if clock_id == NO_KERNEL_CLOCK:
                clock_kind = 'driver'
                reason, chunks = self._run_timed(start, budget.value, clock)
            else:
                clock_kind = 'kernel'
                reason, chunks = self._run_in_kernel(start + budget.value, clock_id,
                                                     reserve_fixed_s, reserve_row_s)
                reads = int(self._timer[TIMER_READS])
        else:
            limit = budget.value if kind == 'tests' else _UNLIMITED
            while True:
                status = self._call(limit - int(counters[COUNTER_TESTS]))
                chunks += 1
                if status == STATUS_DONE:
                    break
                if status == STATUS_BUDGET:
                    reason = 'test_budget'
                    break
                if not self._grow(status):
                    reason = 'queue_limit'
                    break
        finish_start = clock()
        rows = int(counters[COUNTER_TAIL] - counters[COUNTER_HEAD]
                   + counters[COUNTER_COLLISIONS])
        deadline = budget.value if kind == 'seconds' else None
        result, end = self.hand_over(pairs, self._pair_pushed, self._pair_level, reason,
                                     chunks, clock_kind, reads, start, clock, deadline)
        self.finish_reserve.add((end - finish_start) / (1.0 + rows / FINISH_ROWS))
        return result

    def hand_over(self, pairs: np.ndarray, pair_pushed: np.ndarray, pair_level: np.ndarray,
                  reason: str, chunks: int, clock_kind: str, reads: int, start: float,
                  clock: Callable[[], float], deadline: Optional[float]):
        """Package the lists of the run that just ended, take fresh ones for the next.

        Returns (TraversalResult, the reading of ``clock`` its elapsed time ends at).

        The lists are handed over as they are (no copy: PAIRLIST can hold 10^5 rows); the
        next run takes fresh ones (:meth:`fresh_lists`) before it starts, so the time after
        a deadline's traversal does not pay for them.
        pairs, pair_pushed, pair_level: the run's (P, ...) arrays; reason: why it ended
        ('complete' whenever PAIRLIST is empty); start: the reading of ``clock`` the
        elapsed time counts from; deadline: seconds or None.
        """
        # one conversion to Python ints (numpy scalar reads cost ~0.1 us each)
        head, tail, peak, tests, found = self._counters.tolist()
        queue = self._queue
        self._handed_over = True   # fresh lists at the start of the next run, not now
        if tail == head:
            reason = 'complete'
        end = clock()
        elapsed = end - start
        return TraversalResult(
            pairs, self._collisions[:found], queue[head:tail], tests, pair_pushed, pair_level,
            peak, queue.shape[0], tail > head, reason, self.order, elapsed, deadline,
            max(0.0, elapsed - deadline) if deadline is not None else 0.0, chunks,
            clock_kind, reads), end

    @property
    def finish_unit_s(self) -> float:
        """Seconds to package an answer, per unit of (1 + rows / FINISH_ROWS) (learned)."""
        return self.finish_reserve.value

    def finish_estimate(self, rows: int) -> float:
        """Estimate the seconds to package an answer of ``rows`` PAIRLIST + COLLISIONLIST rows."""
        return self.finish_unit_s * (1.0 + rows / FINISH_ROWS)

    def read_cost(self, clock_id: int) -> float:
        """Seconds one read of kernel clock ``clock_id`` costs (measured once)."""
        cost = self._read_costs.get(clock_id)
        if cost is None:
            cost = measure_read_cost(clock_id)
            self._read_costs[clock_id] = cost
        return cost

    def _run_in_kernel(self, end: float, clock_id: int, reserve_fixed: float,
                       reserve_row: float):
        """Run the timed kernel until done or ``end`` (absolute, on kernel clock ``clock_id``)."""
        packed = self.trees.packed
        unit = self.finish_unit_s
        fixed = unit + reserve_fixed
        per_row = unit / FINISH_ROWS + reserve_row
        if clock_id == CLOCK_THREAD_CPUTIME_ID:
            # the final reading of the caller's clock is one more CPU read
            fixed += self.read_cost(clock_id)
        start_timer(self._timer, clock_id, end, self.read_cost(clock_id)
                    if clock_id == CLOCK_THREAD_CPUTIME_ID else 0.0)
        chunks = 0
        while True:
            status = self._timed_kernel(
                packed.first_child, packed.child_count, packed.level, self.trees.centers,
                self.trees.radii, self._queue, self._second_descends, self._collisions,
                self._counters, self._pair_pushed, self._pair_level, self._max_children,
                self._timer, fixed, per_row, self.check_every)
            chunks += 1
            if status == STATUS_DONE:
                return 'complete', chunks
            if status == STATUS_DEADLINE:
                return 'deadline', chunks
            if not self._grow(status):
                return 'queue_limit', chunks

    def _run_timed(self, start: float, deadline: float, clock):
        counters = self._counters
        end_time = start + deadline
        chunks = 0
        now = clock()
        while True:
            queued = int(counters[COUNTER_TAIL] - counters[COUNTER_HEAD])
            found = int(counters[COUNTER_COLLISIONS])
            remaining = end_time - now - self.finish_estimate(2 * (queued + found))
            if remaining <= 0.0:
                return 'deadline', chunks
            # at least a minimal chunk while time is left, so a low rate estimate can recover
            allowance = int(remaining * self.test_rate * self.chunk_fraction)
            allowance = min(max(allowance, self.min_chunk_tests), self.max_chunk_tests)
            before = int(counters[COUNTER_TESTS])
            status = self._call(allowance)
            chunks += 1
            after = clock()
            done = int(counters[COUNTER_TESTS]) - before
            spent = after - now
            now = after
            if done >= self.min_chunk_tests and spent > 0.0:
                # move towards the measured rate, but by at most x0.5 / x1.25 per chunk: a
                # preempted chunk does not stall the next ones, a fast one does not overreach
                factor = done / spent / self.test_rate
                self.test_rate *= min(max(factor, 0.5), 1.25)
            if status == STATUS_DONE:
                return 'complete', chunks
            if status in (STATUS_QUEUE_FULL, STATUS_COLLISIONS_FULL) and not self._grow(status):
                return 'queue_limit', chunks
