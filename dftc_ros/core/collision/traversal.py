"""Time-critical, interruptible sphere-tree traversal (paper Sec. 4.2, Fig. 7).

All objects' trees are packed into one set of global arrays (:class:`TreeSet`); a sphere is
named by its *global* index ``sphere_offsets[object] + local index``. One traversal handles
every candidate object pair at once: their root pairs start in a single FIFO (PAIRLIST), so the
budget is shared fairly, level by level (generation by generation) over all pairs.

Per popped pair ``(p1, p2)`` the kernel counts one sphere test; if the spheres overlap:

- both leaves: the pair goes to COLLISIONLIST;
- ``p2`` is not a leaf: ``(child, p1)`` is queued for every child of ``p2`` -- the descending
  tree alternates because the child moves to the first slot (Fig. 7);
- ``p2`` is a leaf, ``p1`` is not: ``(child, p2)`` is queued for every child of ``p1``. Fig. 7
  queues the swapped pair ``(p2, p1)`` instead and tests it again; going straight to the
  children gives the same pairs one redundant test earlier.

Budgets (:class:`Budget`): exhaustive (run to the end, the reference), a deterministic count of
sphere tests (exact, reproducible) or wall-clock seconds. There is no clock inside numba code,
so the wall-clock mode runs the kernel in bounded chunks from a Python driver: each chunk gets a
test allowance sized from the measured test rate so that it ends well before the deadline (at
least ``min_chunk_tests``, at most ``max_chunk_tests``), and the driver stops when no time is
left after a learned reserve for packaging the answer (which grows with the PAIRLIST). The
overshoot is thus bounded by one minimal chunk plus one kernel call. The clock is injectable.

On an interrupt the pairs still queued are returned as ``pending`` (PAIRLIST: assumed colliding,
see :mod:`dftc_ros.core.collision.response`). ``order='depth_first'`` runs the same kernel
with a LIFO stack instead of the FIFO: the counter-example the paper argues against (branches
never tested).

PAIRLIST is a preallocated linear array (rows head..tail-1 queued); near its end the kernel
moves the queued rows to the front, and when they fill it the driver doubles it, up to
``max_queue`` entries; past that limit the traversal stops as if interrupted (reason
``'queue_limit'``), so memory stays bounded. COLLISIONLIST grows the same way. A pair that finds
no room is put back untested, so the answer never depends on the capacities. The peak PAIRLIST
size of every run is reported.
"""

import time
from typing import Callable, NamedTuple, Optional, Sequence

from dftc_ros.core.errors import DftcError
from dftc_ros.core.spheretree.layout import SphereTree, validate_tree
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


@njit(cache=True, nogil=True, inline='always')
def _traverse(first_child, child_count, level, centers, radii, queue, second_descends,
              collisions, counters, pair_pushed, pair_level, max_tests, max_children,
              depth_first):
    capacity = queue.shape[0]
    collision_capacity = collisions.shape[0]
    head = counters[0]
    tail = counters[1]
    peak = counters[2]
    found = counters[4]
    done = 0
    status = STATUS_DONE
    while head < tail:
        if done >= max_tests:
            status = STATUS_BUDGET
            break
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
    return _traverse(first_child, child_count, level, centers, radii, queue, second_descends,
                     collisions, counters, pair_pushed, pair_level, max_tests, max_children,
                     False)


@njit(cache=True, nogil=True)
def depth_first_chunk(first_child, child_count, level, centers, radii, queue,
                      second_descends, collisions, counters, pair_pushed, pair_level,
                      max_tests, max_children):
    """Do what :func:`breadth_first_chunk` does with a LIFO stack (the counter-example)."""
    return _traverse(first_child, child_count, level, centers, radii, queue, second_descends,
                     collisions, counters, pair_pushed, pair_level, max_tests, max_children,
                     True)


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


class PackedTrees(NamedTuple):
    """Topology of all objects' sphere trees in global arrays (N objects, S spheres in all).

    first_child: (S,) int32 -- global index of the first child, -1 for a leaf.
    child_count: (S,) int32 -- number of children.
    level: (S,) int32 -- depth of each sphere in its own tree (root 0).
    owner: (S,) int32 -- object of each sphere.
    sphere_offsets: (N + 1,) int64 -- first global sphere of each object, then S.
    assoc_start: (S + 1,) int64 -- CSR offsets into assoc_vertices.
    assoc_vertices: (K,) int32 -- V_i of each sphere as *global* coarse vertex indices.
    assoc_rest_distance: (K,) float64, metres -- rest distance of each association.
    vertex_offsets: (N + 1,) int64 -- first global coarse vertex of each object, then M.
    vertex_owner: (M,) int32 -- object of each global coarse vertex.
    """

    first_child: np.ndarray
    child_count: np.ndarray
    level: np.ndarray
    owner: np.ndarray
    sphere_offsets: np.ndarray
    assoc_start: np.ndarray
    assoc_vertices: np.ndarray
    assoc_rest_distance: np.ndarray
    vertex_offsets: np.ndarray
    vertex_owner: np.ndarray


class TreeSet:
    """The sphere trees of all objects of a scene plus their current spheres, packed.

    trees: one :class:`SphereTree` per object (validated here).
    coarse_vertex_counts: number of coarse vertices M_o of each object (V_i indices must be
        below it).
    names: optional object names used in error messages.

    The current spheres live in :attr:`centers` (S, 3) float64 metres and :attr:`radii` (S,)
    float64 metres, world frame; :meth:`centers_of` / :meth:`radii_of` return contiguous views
    of one object's rows that a sphere-update kernel can write into directly. They start at the
    rest spheres.
    """

    def __init__(self, trees: Sequence[SphereTree], coarse_vertex_counts: Sequence[int],
                 names: Optional[Sequence[str]] = None):
        if len(trees) == 0:
            raise DftcError('TreeSet: at least one sphere tree is required')
        if len(coarse_vertex_counts) != len(trees):
            raise DftcError(f'TreeSet: {len(trees)} trees but {len(coarse_vertex_counts)} '
                            'coarse vertex counts')
        self.names = list(names) if names is not None else [f'object {i}'
                                                            for i in range(len(trees))]
        if len(self.names) != len(trees):
            raise DftcError(f'TreeSet: {len(trees)} trees but {len(self.names)} names')
        for name, tree, count in zip(self.names, trees, coarse_vertex_counts):
            try:
                validate_tree(tree, int(count))
            except ValueError as error:
                raise DftcError(f'{name}: sphere tree: {error}') from None
        self.trees = list(trees)
        sphere_counts = [t.sphere_count for t in trees]
        sphere_offsets = np.zeros(len(trees) + 1, dtype=OFFSET_DTYPE)
        sphere_offsets[1:] = np.cumsum(sphere_counts)
        vertex_offsets = np.zeros(len(trees) + 1, dtype=OFFSET_DTYPE)
        vertex_offsets[1:] = np.cumsum([int(c) for c in coarse_vertex_counts])
        first_child, assoc_vertices, assoc_start = [], [], [np.zeros(1, dtype=OFFSET_DTYPE)]
        for i, tree in enumerate(trees):
            first_child.append(np.where(tree.first_child >= 0,
                                        tree.first_child + sphere_offsets[i], -1))
            assoc_vertices.append(tree.assoc_vertices.astype(np.int64) + vertex_offsets[i])
            base = assoc_start[-1][-1]
            assoc_start.append(tree.assoc_start[1:] + base)
        self.packed = PackedTrees(
            first_child=np.concatenate(first_child).astype(INDEX_DTYPE),
            child_count=np.concatenate([t.child_count for t in trees]).astype(INDEX_DTYPE),
            level=np.concatenate([t.level for t in trees]).astype(INDEX_DTYPE),
            owner=np.repeat(np.arange(len(trees), dtype=INDEX_DTYPE), sphere_counts),
            sphere_offsets=sphere_offsets,
            assoc_start=np.concatenate(assoc_start).astype(OFFSET_DTYPE),
            assoc_vertices=np.concatenate(assoc_vertices).astype(INDEX_DTYPE),
            assoc_rest_distance=np.concatenate(
                [t.assoc_rest_distance for t in trees]).astype(REAL_DTYPE),
            vertex_offsets=vertex_offsets,
            vertex_owner=np.repeat(np.arange(len(trees), dtype=INDEX_DTYPE),
                                   [int(c) for c in coarse_vertex_counts]))
        self.centers = np.ascontiguousarray(
            np.concatenate([t.rest_centers for t in trees]), dtype=REAL_DTYPE)
        self.radii = np.ascontiguousarray(
            np.concatenate([t.rest_radii for t in trees]), dtype=REAL_DTYPE)

    @property
    def object_count(self) -> int:
        return len(self.trees)

    @property
    def sphere_count(self) -> int:
        return int(self.packed.sphere_offsets[-1])

    @property
    def vertex_count(self) -> int:
        return int(self.packed.vertex_offsets[-1])

    def sphere_range(self, obj: int) -> slice:
        """Slice of object ``obj``'s spheres in the global arrays."""
        return slice(int(self.packed.sphere_offsets[obj]),
                     int(self.packed.sphere_offsets[obj + 1]))

    def vertex_range(self, obj: int) -> slice:
        """Slice of object ``obj``'s coarse vertices in the global vertex numbering."""
        return slice(int(self.packed.vertex_offsets[obj]),
                     int(self.packed.vertex_offsets[obj + 1]))

    def centers_of(self, obj: int) -> np.ndarray:
        """(S_o, 3) float64 view, metres: object ``obj``'s current sphere centres."""
        return self.centers[self.sphere_range(obj)]

    def radii_of(self, obj: int) -> np.ndarray:
        """(S_o,) float64 view, metres: object ``obj``'s current sphere radii."""
        return self.radii[self.sphere_range(obj)]

    def set_spheres(self, obj: int, centers: np.ndarray, radii: np.ndarray) -> None:
        """Copy object ``obj``'s current spheres: centers (S_o, 3), radii (S_o,), metres."""
        rows = self.sphere_range(obj)
        count = rows.stop - rows.start
        centers = np.asarray(centers, dtype=REAL_DTYPE)
        radii = np.asarray(radii, dtype=REAL_DTYPE)
        if centers.shape != (count, 3) or radii.shape != (count,):
            raise DftcError(f'{self.names[obj]}: spheres must be ({count}, 3) centres and '
                            f'({count},) radii, got {centers.shape} and {radii.shape}')
        if not (np.all(np.isfinite(centers)) and np.all(np.isfinite(radii))):
            raise DftcError(f'{self.names[obj]}: sphere centres and radii must be finite')
        self.centers[rows] = centers
        self.radii[rows] = radii

    def local_index(self, spheres: np.ndarray) -> np.ndarray:
        """Local (per-object) index of global sphere indices (any shape, int32)."""
        spheres = np.asarray(spheres)
        return (spheres - self.packed.sphere_offsets[self.packed.owner[spheres]]).astype(
            INDEX_DTYPE)

    def root_spheres(self):
        """Return the current root spheres: centers (N, 3) and radii (N,), metres."""
        roots = self.packed.sphere_offsets[:-1]
        return self.centers[roots], self.radii[roots]


class Budget(NamedTuple):
    """How long a traversal may run.

    kind: 'exhaustive' (to the end), 'tests' (a number of sphere tests) or 'seconds'.
    value: the test count or the deadline in seconds (ignored when exhaustive).
    clock: for 'seconds', a callable returning seconds (default ``time.perf_counter``).
    """

    kind: str
    value: float = 0.0
    clock: Optional[Callable[[], float]] = None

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
    """

    def __init__(self, trees: TreeSet, order: str = 'breadth_first',
                 initial_capacity: int = 4096, max_queue: int = 1 << 22,
                 min_chunk_tests: int = 64, max_chunk_tests: int = 8192,
                 chunk_fraction: float = 0.6, test_rate: float = 2.0e7):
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
        self.trees = trees
        self.order = order
        self.max_queue = int(max_queue)
        self.min_chunk_tests = int(min_chunk_tests)
        self.max_chunk_tests = int(max_chunk_tests)
        self.chunk_fraction = float(chunk_fraction)
        self.test_rate = float(test_rate)
        # seconds to package an answer, per unit of (1 + queued rows / FINISH_ROWS)
        self.finish_unit_s = 5e-6
        self._finish_outliers = 0
        self._kernel = depth_first_chunk if order == 'depth_first' else breadth_first_chunk
        self._max_children = max(1, int(trees.packed.child_count.max()))
        capacity = int(initial_capacity)
        self._queue = np.zeros((capacity, 3), dtype=INDEX_DTYPE)
        self._second_descends = np.zeros(capacity, dtype=np.uint8)
        self._collisions = np.zeros((capacity, 3), dtype=INDEX_DTYPE)
        self._counters = np.zeros(COUNTER_LENGTH, dtype=np.int64)
        self._pair_pushed = np.zeros(0, dtype=np.int64)
        self._pair_level = np.zeros(0, dtype=INDEX_DTYPE)
        self._checked_pairs = None

    @property
    def tests_done(self) -> int:
        """Sphere tests done so far in the current (or last) run."""
        return int(self._counters[COUNTER_TESTS])

    def warm_up(self) -> None:
        """Compile the kernels (if not cached) before anything is timed."""
        if self.trees.object_count >= 2:
            self.run(np.array([[0, 1]]), Budget.exhaustive())
            self.run(np.array([[0, 1]]), Budget.seconds(1e-3))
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

    def _start(self, pairs: np.ndarray) -> None:
        """Take a free queue big enough and queue the root pairs of ``pairs``."""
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

    def run(self, pairs, budget: Budget = Budget.exhaustive()) -> TraversalResult:
        """Traverse every candidate object pair under one shared budget.

        pairs: (P, 2) int -- object pairs (a, b), a != b, each pair once.
        budget: see :class:`Budget`.
        """
        clock = budget.clock if budget.clock is not None else time.perf_counter
        start = clock()
        pairs = self._pairs(pairs)
        kind = budget.kind
        if kind not in ('exhaustive', 'tests', 'seconds'):
            raise DftcError(f'budget kind {kind!r} unknown')
        self._start(pairs)
        counters = self._counters
        chunks = 0
        reason = 'complete'
        if kind == 'seconds':
            reason, chunks = self._run_timed(start, budget.value, clock)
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
        found = int(counters[COUNTER_COLLISIONS])
        head = int(counters[COUNTER_HEAD])
        tail = int(counters[COUNTER_TAIL])
        collisions = self._collisions[:found].copy()
        queue_capacity = int(self._queue.shape[0])
        pending = self._queue[head:tail].copy()   # rows are stored oriented: a plain copy
        if tail == head:
            reason = 'complete'
        end = clock()
        self._learn_finish(end - finish_start, tail - head + found)
        elapsed = end - start
        deadline = budget.value if kind == 'seconds' else None
        return TraversalResult(
            pairs=pairs, collisions=collisions, pending=pending,
            tests=int(counters[COUNTER_TESTS]), pair_pushed=self._pair_pushed,
            pair_level=self._pair_level, peak_queue=int(counters[COUNTER_PEAK]),
            queue_capacity=queue_capacity,
            interrupted=tail > head, reason=reason, order=self.order,
            elapsed_s=float(elapsed), deadline_s=deadline,
            overshoot_s=float(max(0.0, elapsed - deadline)) if deadline is not None else 0.0,
            chunks=chunks)

    def finish_estimate(self, rows: int) -> float:
        """Estimate the seconds to package an answer of ``rows`` PAIRLIST + COLLISIONLIST rows."""
        return self.finish_unit_s * (1.0 + rows / FINISH_ROWS)

    def _learn_finish(self, seconds: float, rows: int) -> None:
        # samples over twice the estimate are taken for preemption and skipped, unless they
        # keep coming (8 in a row): then the packaging really got slower
        sample = seconds / (1.0 + rows / FINISH_ROWS)
        if sample < 0.0:
            return
        if sample > 2.0 * self.finish_unit_s and self._finish_outliers < 8:
            self._finish_outliers += 1
            return
        self._finish_outliers = 0
        self.finish_unit_s = 0.9 * self.finish_unit_s + 0.1 * sample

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
