"""One kernel call that updates the spheres of every heuristic object of a crowd.

A crowd has tens of objects; one Python call per object and stage (sphere update, box, ...)
costs more than the work. :class:`PackedHeuristic` concatenates the paper's sphere update
(:func:`dftc_ros.core.spheretree.update.update_heuristic_kernel`: centre += weighted
displacement of V_i, radius *= largest distance ratio) of all heuristic objects of a
:class:`~dftc_ros.core.collision.tree_set.TreeSet` into global arrays, and
:func:`update_packed` runs it in one call on the global coarse positions.
"""

from typing import Sequence

from dftc_ros.core.spheretree.update import (coarse_displacement, heuristic_sphere,
                                             HeuristicBinding)
from numba import njit
import numpy as np


class PackedHeuristic:
    """Heuristic bindings of some objects of a TreeSet, in global numbering.

    bindings: one HeuristicBinding per object in ``slots`` (TreeSet object indices);
    sphere_offsets, vertex_offsets: the TreeSet's.
    """

    def __init__(self, bindings: Sequence[HeuristicBinding], slots: Sequence[int],
                 sphere_offsets: np.ndarray, vertex_offsets: np.ndarray):
        spheres, starts, vertices, weights, inverse = [], [np.zeros(1, np.int64)], [], [], []
        centers, radii, rest = [], [], np.zeros((int(vertex_offsets[-1]), 3))
        for binding, slot in zip(bindings, slots):
            first = int(sphere_offsets[slot])
            count = binding.rest_radii.shape[0]
            spheres.append(np.arange(first, first + count, dtype=np.int64))
            starts.append(binding.assoc_start[1:].astype(np.int64) + starts[-1][-1])
            vertices.append(binding.assoc_vertices.astype(np.int64) + int(vertex_offsets[slot]))
            weights.append(binding.assoc_weight)
            inverse.append(binding.assoc_inverse_sq)
            centers.append(binding.rest_centers)
            radii.append(binding.rest_radii)
            base = int(vertex_offsets[slot])
            rest[base:base + binding.rest_coarse.shape[0]] = binding.rest_coarse
        empty = not spheres
        self.sphere_index = np.concatenate(spheres) if not empty else np.zeros(0, np.int64)
        self.assoc_start = np.concatenate(starts)
        self.assoc_vertices = np.concatenate(vertices) if not empty else np.zeros(0, np.int64)
        self.assoc_weight = np.concatenate(weights) if not empty else np.zeros(0)
        self.assoc_inverse_sq = np.concatenate(inverse) if not empty else np.zeros(0)
        self.rest_centers = np.ascontiguousarray(np.concatenate(centers)) if not empty \
            else np.zeros((0, 3))
        self.rest_radii = np.concatenate(radii) if not empty else np.zeros(0)
        self.rest_coarse = rest
        #: spheres of each binding (its rows are contiguous, in binding order)
        self.binding_sizes = [int(b.rest_radii.shape[0]) for b in bindings]
        self.slots = [int(slot) for slot in slots]
        #: (M, 3) scratch of the update: current minus rest coarse positions
        self.displacement = np.empty_like(rest)


@njit(cache=True, nogil=True, fastmath=True)
def heuristic_packed(rest_centers, rest_radii, assoc_start, assoc_vertices, weight, inverse_sq,
                     rest_coarse, sphere_index, coarse, displacement, out_centers, out_radii):
    """Paper Sec. 4.4 for packed spheres: :func:`heuristic_sphere` per packed sphere.

    coarse: (M, 3) float64 m, global coarse positions; displacement: (M, 3) float64 scratch
    (receives coarse - rest_coarse); out_centers (S, 3) / out_radii (S,): the TreeSet's sphere
    arrays, rows ``sphere_index`` written.
    """
    coarse_displacement(coarse, rest_coarse, displacement)
    move_rows(0, rest_centers.shape[0], sphere_index, rest_centers, rest_radii, assoc_start,
              assoc_vertices, weight, inverse_sq, displacement, coarse, out_centers,
              out_radii)


def update_packed(packed: PackedHeuristic, coarse: np.ndarray, centers: np.ndarray,
                  radii: np.ndarray) -> None:
    """Update the packed spheres from global coarse positions (M, 3) float64, metres."""
    heuristic_packed(packed.rest_centers, packed.rest_radii, packed.assoc_start,
                     packed.assoc_vertices, packed.assoc_weight, packed.assoc_inverse_sq,
                     packed.rest_coarse, packed.sphere_index, coarse, packed.displacement,
                     centers, radii)


# --------------------------------------------------------------------------------------------
# The lazy update: an object's spheres are moved when a kernel first needs them in a query.
#
# The heuristic update of a sphere depends only on its own V_i, so a query can move an
# object's spheres when it first needs them and get exactly what the eager update gives: the
# broad phase moves every root, the traversal moves an object's whole tree the first time it
# descends into it (one call per object: a kernel call with this many arrays costs far more
# than a sphere test, so it is made per object, not per sphere), the response the trees
# beneath the PAIRLIST rows it bounds. Objects whose roots touch nothing are never moved
# beyond their root: a cut query pays for less, a shard only for its pairs' objects.
# The state is a plain tuple (numba types it once), unpacked once per kernel call:
#   (object_stamp (N,) int64, epochs (2,) int64, object_start (N,) int64, object_stop (N,)
#    int64, owner (S,) int32, sphere_index, rest_centers, rest_radii, assoc_start,
#    assoc_vertices, weight, inverse_sq, displacement, coarse)
# object_stamp[o] == epochs[0]: every sphere of object o is current in this query (epochs[1]
# counts the spheres computed in it); rows object_start[o] .. object_stop[o] - 1 of the
# PackedHeuristic arrays are object o's (empty: moved by someone else, e.g. a rigid or
# conservative object); displacement: coarse - rest_coarse. An empty object_stamp switches
# the lazy update off (every sphere is current).


@njit(cache=True, nogil=True)
def no_lazy():
    """Return the lazy-update tuple that switches it off (empty object_stamp)."""
    return (np.zeros(0, np.int64), np.zeros(2, np.int64), np.zeros(0, np.int64),
            np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros(0, np.int64),
            np.zeros((0, 3)), np.zeros(0), np.zeros(1, np.int64), np.zeros(0, np.int64),
            np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))


#: The same, built once in Python (for the per-call response of penalty_response).
NO_LAZY = no_lazy.py_func()


@njit(cache=True, nogil=True, fastmath=True, inline='always')
def move_row(p, sphere_index, rest_centers, rest_radii, assoc_start, assoc_vertices, weight,
             inverse_sq, displacement, coarse, centers, radii):
    """Compute packed row ``p`` into its global sphere (centres, radii written)."""
    cx, cy, cz, r = heuristic_sphere(p, rest_centers, rest_radii, assoc_start,
                                     assoc_vertices, weight, inverse_sq, displacement, coarse)
    s = sphere_index[p]
    centers[s, 0] = cx
    centers[s, 1] = cy
    centers[s, 2] = cz
    radii[s] = r


@njit(cache=True, nogil=True, fastmath=True)
def move_rows(first, stop, sphere_index, rest_centers, rest_radii, assoc_start,
              assoc_vertices, weight, inverse_sq, displacement, coarse, centers, radii):
    """Compute packed rows first .. stop - 1 into their global spheres; return how many."""
    for p in range(first, stop):
        move_row(p, sphere_index, rest_centers, rest_radii, assoc_start, assoc_vertices,
                 weight, inverse_sq, displacement, coarse, centers, radii)
    return max(stop - first, 0)


@njit(cache=True, nogil=True, inline='always')
def move_lazy_rows(lazy, first, stop, centers, radii):
    """:func:`move_rows` of packed rows first .. stop - 1 with the lazy-update tuple's arrays."""
    return move_rows(first, stop, lazy[5], lazy[6], lazy[7], lazy[8], lazy[9], lazy[10],
                     lazy[11], lazy[12], lazy[13], centers, radii)


@njit(cache=True, nogil=True)
def move_lazy_roots(lazy, centers, radii):
    """Make the root (first packed row) of every packed object not current yet current.

    Returns the spheres computed. One loop over the objects with the arrays taken out of the
    lazy-update tuple once: a :func:`move_lazy_rows` call per object passed its 13 arrays
    each time (~1 us a call, 30 us for the roots of a 32-object crowd).
    """
    object_stamp, epoch, object_start, object_stop = lazy[0], lazy[1][0], lazy[2], lazy[3]
    sphere_index, rest_centers, rest_radii, assoc_start, assoc_vertices, weight, \
        inverse_sq, displacement, coarse = (lazy[5], lazy[6], lazy[7], lazy[8], lazy[9],
                                            lazy[10], lazy[11], lazy[12], lazy[13])
    moved = 0
    for o in range(object_stamp.shape[0]):
        p = object_start[o]
        if object_stamp[o] == epoch or object_stop[o] <= p:
            continue
        move_row(p, sphere_index, rest_centers, rest_radii, assoc_start, assoc_vertices,
                 weight, inverse_sq, displacement, coarse, centers, radii)
        moved += 1
    return moved


def object_rows(packed: PackedHeuristic, object_count: int):
    """Return (start, stop) (N,) int64: each object's rows of the PackedHeuristic arrays.

    The rows of each binding are contiguous, in binding order; objects not packed get an
    empty range.
    """
    start = np.zeros(object_count, dtype=np.int64)
    stop = np.zeros(object_count, dtype=np.int64)
    row = 0
    for slot, size in zip(packed.slots, packed.binding_sizes):
        start[slot] = row
        stop[slot] = row + size
        row += size
    return start, stop
