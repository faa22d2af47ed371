"""Broad phase: cheap candidate object pairs for the sphere-tree traversal.

Two bounding volumes per object, both computed from the current spheres:

- ``'root_spheres'``: the root sphere of each tree. The traversal tests the root pair first,
  so this rules out exactly the pairs the traversal would stop at after one test.
- ``'aabb'``: the axis-aligned box around *every* sphere of the tree. It contains the root
  sphere, so it never rejects a pair the root test would keep, and it also bounds wrapped
  trees whose children stick out of their parents.

Pairs are found by sweep and prune on the boxes' x extent (numba), then filtered by the pairs
the scene allows (``Scene.collision_pairs()``; None allows every pair) and, for root spheres,
by the exact sphere test. The result is sorted (i < j, lexicographic) whatever the method.
"""

from typing import Optional

from dftc_ros.core.collision.packed_update import move_lazy_roots
from dftc_ros.core.collision.traversal import TreeSet
from dftc_ros.core.errors import DftcError
from numba import njit
import numpy as np

METHODS = ('root_spheres', 'aabb')


@njit(cache=True)
def sweep_and_prune(lower, upper, order, allowed, out):
    """Find the overlapping box pairs that ``allowed`` permits.

    lower, upper: (N, 3) float64, metres -- box corners.
    order: (N,) int64 -- objects sorted by lower[:, 0].
    allowed: (N, N) bool -- symmetric; False excludes the pair.
    out: (C, 2) int32 -- receives the first C pairs (i < j).

    Returns the number of pairs found (may exceed C: call again with room for all).
    """
    count = 0
    n = order.shape[0]
    for p in range(n):
        i = order[p]
        for q in range(p + 1, n):
            j = order[q]
            if lower[j, 0] > upper[i, 0]:
                break
            if (lower[j, 1] > upper[i, 1] or lower[i, 1] > upper[j, 1]
                    or lower[j, 2] > upper[i, 2] or lower[i, 2] > upper[j, 2]):
                continue
            if not allowed[i, j]:
                continue
            if count < out.shape[0]:
                out[count, 0] = min(i, j)
                out[count, 1] = max(i, j)
            count += 1
    return count


@njit(cache=True)
def tree_boxes(centers, radii, sphere_offsets, lower, upper):
    """Box around all spheres of each object.

    centers: (S, 3) float64, metres; radii: (S,) float64, metres.
    sphere_offsets: (N + 1,) int64 -- global sphere range of each object.
    lower, upper: (N, 3) float64 out, metres.
    """
    for o in range(sphere_offsets.shape[0] - 1):
        for axis in range(3):
            lower[o, axis] = np.inf
            upper[o, axis] = -np.inf
        for s in range(sphere_offsets[o], sphere_offsets[o + 1]):
            r = radii[s]
            for axis in range(3):
                low = centers[s, axis] - r
                high = centers[s, axis] + r
                if low < lower[o, axis]:
                    lower[o, axis] = low
                if high > upper[o, axis]:
                    upper[o, axis] = high


def allowed_matrix(object_count: int, allowed_pairs=None) -> np.ndarray:
    """(N, N) bool: True where a pair may collide; None allows every pair of two objects.

    allowed_pairs: (P, 2) int -- object index pairs in any order.
    """
    if allowed_pairs is None:
        allowed = np.ones((object_count, object_count), dtype=np.bool_)
    else:
        allowed = np.zeros((object_count, object_count), dtype=np.bool_)
        pairs = np.asarray(allowed_pairs, dtype=np.int64).reshape(-1, 2)
        bad = np.nonzero((pairs < 0).any(axis=1) | (pairs >= object_count).any(axis=1))[0]
        if bad.size:
            raise DftcError(f'allowed pair {bad[0]} = {tuple(pairs[bad[0]])}: object index '
                            f'outside 0..{object_count - 1}')
        allowed[pairs[:, 0], pairs[:, 1]] = True
        allowed[pairs[:, 1], pairs[:, 0]] = True
    np.fill_diagonal(allowed, False)
    return allowed


def box_pairs(lower, upper, allowed_pairs=None, margin: float = 0.0) -> np.ndarray:
    """Return overlapping box pairs (Q, 2) int32, i < j, sorted, among the allowed pairs.

    lower, upper: (N, 3) float, metres; margin: grows every box by this much, metres.
    """
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    count = lower.shape[0]
    if lower.shape != (count, 3) or upper.shape != (count, 3):
        raise DftcError(f'boxes must be (N, 3) lower and upper corners, got {lower.shape} '
                        f'and {upper.shape}')
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise DftcError('box corners must be finite')
    if np.any(lower > upper):
        row = int(np.nonzero((lower > upper).any(axis=1))[0][0])
        raise DftcError(f'box {row}: lower corner {lower[row]} above upper {upper[row]}')
    if not np.isfinite(margin) or margin < 0.0:
        raise DftcError(f'broad-phase margin must be finite and >= 0, got {margin!r}')
    lower = np.ascontiguousarray(lower - margin)
    upper = np.ascontiguousarray(upper + margin)
    allowed = allowed_matrix(count, allowed_pairs)
    order = np.argsort(lower[:, 0], kind='stable').astype(np.int64)
    out = np.zeros((max(4 * count, 16), 2), dtype=np.int32)
    found = sweep_and_prune(lower, upper, order, allowed, out)
    if found > out.shape[0]:
        out = np.zeros((found, 2), dtype=np.int32)
        sweep_and_prune(lower, upper, order, allowed, out)
    out = out[:found]
    return out[np.lexsort((out[:, 1], out[:, 0]))]


def sphere_pairs(centers, radii, allowed_pairs=None, margin: float = 0.0) -> np.ndarray:
    """Return overlapping sphere pairs (Q, 2) int32, i < j, sorted, among the allowed pairs.

    centers: (N, 3) float, metres; radii: (N,) float, metres; margin: added to every radius.
    """
    centers = np.asarray(centers, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    if radii.shape != (centers.shape[0],) or np.any(radii < 0.0):
        raise DftcError(f'sphere radii must be ({centers.shape[0]},) and >= 0')
    reach = radii + margin
    pairs = box_pairs(centers - reach[:, None], centers + reach[:, None], allowed_pairs)
    gap = np.sum((centers[pairs[:, 0]] - centers[pairs[:, 1]]) ** 2, axis=1)
    keep = gap <= (reach[pairs[:, 0]] + reach[pairs[:, 1]]) ** 2
    return pairs[keep]


def candidate_pairs(trees: TreeSet, allowed_pairs=None, method: str = 'aabb',
                    margin: float = 0.0) -> np.ndarray:
    """Return candidate object pairs (Q, 2) int32 of a TreeSet's current spheres.

    allowed_pairs: (P, 2) int or None (every pair); method: 'aabb' or 'root_spheres';
    margin: metres added around every bounding volume.
    """
    if method == 'root_spheres':
        centers, radii = trees.root_spheres()
        return sphere_pairs(centers, radii, allowed_pairs, margin)
    if method == 'aabb':
        lower, upper = object_boxes(trees)
        return box_pairs(lower, upper, allowed_pairs, margin)
    raise DftcError(f'broad-phase method {method!r} unknown; expected one of {METHODS}')


def object_boxes(trees: TreeSet, out: Optional[tuple] = None):
    """Return (lower, upper) (N, 3) float64 boxes around all current spheres of each object."""
    if out is None:
        out = (np.empty((trees.object_count, 3)), np.empty((trees.object_count, 3)))
    tree_boxes(trees.centers, trees.radii, trees.packed.sphere_offsets, out[0], out[1])
    return out


@njit(cache=True, nogil=True)
def order_by_lower_x(lower, order, n):
    """Fill ``order[:n]`` with objects 0..n-1 sorted by their box's lower x.

    Insertion sort: the boxes are nearly sorted from one cycle to the next.
    """
    for o in range(n):
        order[o] = o
    for p in range(1, n):
        item = order[p]
        q = p - 1
        while q >= 0 and lower[order[q], 0] > lower[item, 0]:
            order[q + 1] = order[q]
            q -= 1
        order[q + 1] = item


@njit(cache=True, nogil=True)
def candidate_kernel(centers, radii, sphere_offsets, margin, allowed, lower, upper, order,
                     out):
    """Boxes around every object's spheres, sweep and prune on x, sorted pairs: one call.

    centers (S, 3), radii (S,) float64 metres; sphere_offsets (N + 1,) int64; margin: metres;
    allowed: (N, N) bool; lower, upper: (N, 3) float64 scratch; order: (N,) int64 scratch;
    out: (C, 2) int32. Returns the number of pairs (may exceed C: call again with room for
    all), or -1 when a sphere is not finite. Pairs are (i < j), sorted lexicographically.
    """
    n = sphere_offsets.shape[0] - 1
    for o in range(n):
        for axis in range(3):
            lower[o, axis] = np.inf
            upper[o, axis] = -np.inf
        for s in range(sphere_offsets[o], sphere_offsets[o + 1]):
            r = radii[s]
            if not np.isfinite(r):
                return -1
            for axis in range(3):
                c = centers[s, axis]
                if not np.isfinite(c):
                    return -1
                if c - r < lower[o, axis]:
                    lower[o, axis] = c - r
                if c + r > upper[o, axis]:
                    upper[o, axis] = c + r
        for axis in range(3):
            lower[o, axis] -= margin
            upper[o, axis] += margin
    order_by_lower_x(lower, order, n)
    count = sweep_and_prune(lower, upper, order, allowed, out)
    if count > out.shape[0]:
        return count
    sort_pairs(out, count, n)
    return count


@njit(cache=True, nogil=True)
def root_candidate_kernel(centers, radii, sphere_offsets, margin, allowed, lower, upper, order,
                          out, lazy):
    """Candidate pairs of the root spheres in one call: what ``'root_spheres'`` returns.

    The traversal tests every candidate's root pair first and stops there when the roots do
    not overlap, so these candidates give the traversal and the response exactly what the
    ``'aabb'`` candidates give (a superset: its boxes contain the roots), while only the root
    spheres have to be current (``lazy``, :mod:`~dftc_ros.core.collision.packed_update`:
    the roots are made current here). Arguments and result as for :func:`candidate_kernel`
    (-1 when a root sphere is not finite); pairs whose root spheres, grown by ``margin``, do
    not overlap are left out.
    """
    n = sphere_offsets.shape[0] - 1
    if lazy[0].shape[0] > 0:   # the root is each object's first packed row
        lazy[1][1] += move_lazy_roots(lazy, centers, radii)
    for o in range(n):
        s = sphere_offsets[o]
        r = radii[s] + margin
        if not np.isfinite(r):
            return -1
        for axis in range(3):
            c = centers[s, axis]
            if not np.isfinite(c):
                return -1
            lower[o, axis] = c - r
            upper[o, axis] = c + r
    order_by_lower_x(lower, order, n)
    count = sweep_and_prune(lower, upper, order, allowed, out)
    if count > out.shape[0]:
        return count
    kept = 0
    for p in range(count):
        a = sphere_offsets[out[p, 0]]
        b = sphere_offsets[out[p, 1]]
        dx = centers[a, 0] - centers[b, 0]
        dy = centers[a, 1] - centers[b, 1]
        dz = centers[a, 2] - centers[b, 2]
        reach = radii[a] + radii[b] + 2.0 * margin
        if dx * dx + dy * dy + dz * dz <= reach * reach:
            out[kept, 0] = out[p, 0]
            out[kept, 1] = out[p, 1]
            kept += 1
    sort_pairs(out, kept, n)
    return kept


@njit(cache=True, nogil=True)
def sort_pairs(out, count, n):
    """Sort the first ``count`` rows (i < j < n) of ``out`` (C, 2) int32 lexicographically.

    By the key i n + j (quicksort, O(count log count): the sweep emits pairs in x order, so
    an insertion sort would be quadratic in a crowd).
    """
    if count < 2:
        return
    keys = np.empty(count, dtype=np.int64)
    for p in range(count):
        keys[p] = np.int64(out[p, 0]) * n + out[p, 1]
    keys.sort()
    for p in range(count):
        out[p, 0] = keys[p] // n
        out[p, 1] = keys[p] % n


class BroadPhase:
    """Candidate pairs of one TreeSet, cycle after cycle, without per-call set-up.

    The allowed-pair matrix and the output buffers are built once; :meth:`pairs` then costs
    one kernel call (boxes, sweep and prune over an insertion-sorted x order, sorted pairs).
    Results equal :func:`candidate_pairs` with ``'aabb'``.
    trees: the TreeSet; allowed_pairs: (P, 2) int or None (every pair); margin: metres.
    """

    def __init__(self, trees: TreeSet, allowed_pairs=None, margin: float = 0.0):
        if not np.isfinite(margin) or margin < 0.0:
            raise DftcError(f'broad-phase margin must be finite and >= 0, got {margin!r}')
        self.trees = trees
        self.margin = float(margin)
        count = trees.object_count
        self.allowed = allowed_matrix(count, allowed_pairs)
        self._lower = np.empty((count, 3))
        self._upper = np.empty((count, 3))
        # room for every allowed pair: the kernel never has to be called twice
        self._out = np.zeros((max(int(np.count_nonzero(self.allowed)) // 2, 1), 2),
                             dtype=np.int32)
        self._order = np.zeros(count, dtype=np.int64)

    def pairs(self) -> np.ndarray:
        """Find the candidate object pairs of the current spheres: (Q, 2) int32, i < j, sorted."""
        t = self.trees
        found = candidate_kernel(t.centers, t.radii, t.packed.sphere_offsets, self.margin,
                                 self.allowed, self._lower, self._upper, self._order,
                                 self._out)
        if found < 0:
            raise DftcError('sphere boxes are not finite: check the sphere update')
        if found > self._out.shape[0]:
            self._out = np.zeros((found, 2), dtype=np.int32)
            found = candidate_kernel(t.centers, t.radii, t.packed.sphere_offsets, self.margin,
                                     self.allowed, self._lower, self._upper, self._order,
                                     self._out)
        return self._out[:found].copy()
