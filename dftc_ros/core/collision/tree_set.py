"""All objects' sphere trees packed into global arrays (:class:`TreeSet`), numba-friendly.

A sphere is named by its *global* index ``sphere_offsets[object] + local index``; coarse
vertices likewise by ``vertex_offsets[object] + local index``. Besides the topology the packing
keeps, per sphere, the contiguous range of its leaf descendants in ``leaf_order`` (leaves in
depth-first order), so a kernel can bound what the leaves beneath an untested pair could do
(:mod:`dftc_ros.core.collision.pending_bound`).
"""

from typing import NamedTuple, Optional, Sequence

from dftc_ros.core.errors import DftcError
from dftc_ros.core.spheretree.layout import SphereTree, validate_tree
from numba import njit
import numpy as np

INDEX_DTYPE = np.int32
OFFSET_DTYPE = np.int64
REAL_DTYPE = np.float64


@njit(cache=True)
def leaf_ranges(first_child, child_count, roots, leaf_order, leaf_start, leaf_stop):
    """List the leaves depth-first and give every sphere the range of its leaves.

    first_child, child_count: (S,) int32, global; roots: (N,) int64 -- root of each tree.
    leaf_order: (L,) int32 out -- global leaf indices, each subtree's leaves contiguous.
    leaf_start, leaf_stop: (S,) int64 out -- leaves of sphere s are
        ``leaf_order[leaf_start[s]:leaf_stop[s]]``. Returns the number of leaves.
    """
    stack = np.empty(first_child.shape[0] * 2 + 2, dtype=np.int64)
    count = 0
    for root in roots:
        stack[0] = root
        top = 1
        while top > 0:
            top -= 1
            entry = stack[top]
            if entry < 0:   # all children done: close the range
                leaf_stop[-entry - 1] = count
                continue
            s = entry
            leaf_start[s] = count
            if child_count[s] == 0:
                leaf_order[count] = s
                count += 1
                leaf_stop[s] = count
                continue
            stack[top] = -s - 1
            top += 1
            for k in range(child_count[s] - 1, -1, -1):
                stack[top] = first_child[s] + k
                top += 1
    return count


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
    leaf_order: (L,) int32 -- global leaves, depth-first: every subtree's leaves contiguous.
    leaf_start, leaf_stop: (S,) int64 -- sphere s's leaves are leaf_order[start:stop].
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
    leaf_order: np.ndarray
    leaf_start: np.ndarray
    leaf_stop: np.ndarray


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
        first_child = np.concatenate(first_child).astype(INDEX_DTYPE)
        child_count = np.concatenate([t.child_count for t in trees]).astype(INDEX_DTYPE)
        total = int(sphere_offsets[-1])
        leaf_order = np.empty(int(np.count_nonzero(child_count == 0)), dtype=INDEX_DTYPE)
        leaf_start = np.empty(total, dtype=OFFSET_DTYPE)
        leaf_stop = np.empty(total, dtype=OFFSET_DTYPE)
        leaf_ranges(first_child, child_count, sphere_offsets[:-1].copy(), leaf_order,
                    leaf_start, leaf_stop)
        self.packed = PackedTrees(
            first_child=first_child,
            child_count=child_count,
            level=np.concatenate([t.level for t in trees]).astype(INDEX_DTYPE),
            owner=np.repeat(np.arange(len(trees), dtype=INDEX_DTYPE), sphere_counts),
            sphere_offsets=sphere_offsets,
            assoc_start=np.concatenate(assoc_start).astype(OFFSET_DTYPE),
            assoc_vertices=np.concatenate(assoc_vertices).astype(INDEX_DTYPE),
            assoc_rest_distance=np.concatenate(
                [t.assoc_rest_distance for t in trees]).astype(REAL_DTYPE),
            vertex_offsets=vertex_offsets,
            vertex_owner=np.repeat(np.arange(len(trees), dtype=INDEX_DTYPE),
                                   [int(c) for c in coarse_vertex_counts]),
            leaf_order=leaf_order, leaf_start=leaf_start, leaf_stop=leaf_stop)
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
