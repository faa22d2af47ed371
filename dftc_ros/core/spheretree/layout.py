"""Flat, numba-friendly layout of a sphere tree (the contract between builders and traversal).

A tree is stored breadth-first: level ``l`` holds spheres ``level_offsets[l]`` to
``level_offsets[l + 1] - 1``; the root is sphere 0 at level 0. The children of sphere ``i`` are
the contiguous range ``first_child[i] .. first_child[i] + child_count[i] - 1`` on level
``level[i] + 1``. A leaf has ``child_count == 0`` and ``first_child == -1``; leaves may sit on
any level (a branch the builder could not or need not refine stops early).

Each sphere ``i`` is associated with a set V_i of coarse-mesh vertices (paper Sec. 4.4):
``assoc_vertices[assoc_start[i]:assoc_start[i + 1]]`` with their rest distances to the rest
centre in ``assoc_rest_distance`` (same slice). Every sphere has at least one association.

Index dtypes: ``int32`` for sphere and vertex indices, ``int64`` for offsets into the
association array. Geometry is ``float64`` in metres, in the object's own rest frame (the frame
of the coarse rest vertices).
"""

from typing import NamedTuple, Optional

import numpy as np

INDEX_DTYPE = np.int32
OFFSET_DTYPE = np.int64
REAL_DTYPE = np.float64


class SphereTree(NamedTuple):
    """Arrays of one sphere tree; pass the tuple straight into numba kernels.

    rest_centers: (S, 3) float64, metres -- centres in the rest configuration.
    rest_radii: (S,) float64, metres -- radii in the rest configuration.
    level: (S,) int32 -- depth of each sphere, root 0.
    level_offsets: (L + 1,) int64 -- first sphere of each level, then S.
    parent: (S,) int32 -- parent sphere, -1 for the root.
    first_child: (S,) int32 -- first child, -1 for a leaf.
    child_count: (S,) int32 -- number of children, 0 for a leaf.
    assoc_start: (S + 1,) int64 -- CSR offsets into assoc_vertices / assoc_rest_distance.
    assoc_vertices: (K,) int32 -- coarse vertex indices of every V_i, concatenated.
    assoc_rest_distance: (K,) float64, metres -- |rest centre - rest coarse vertex|.
    """

    rest_centers: np.ndarray
    rest_radii: np.ndarray
    level: np.ndarray
    level_offsets: np.ndarray
    parent: np.ndarray
    first_child: np.ndarray
    child_count: np.ndarray
    assoc_start: np.ndarray
    assoc_vertices: np.ndarray
    assoc_rest_distance: np.ndarray

    @property
    def sphere_count(self) -> int:
        return int(self.rest_radii.shape[0])

    @property
    def depth(self) -> int:
        """Count the levels below the root (a root-only tree has depth 0)."""
        return int(self.level_offsets.shape[0]) - 2

    def is_leaf(self) -> np.ndarray:
        """(S,) bool: True where the sphere has no children."""
        return self.child_count == 0


def tree_from_levels(centers_per_level, radii_per_level, parent_per_level,
                     assoc_vertices_per_sphere=None, rest_coarse_vertices=None) -> SphereTree:
    """Assemble a :class:`SphereTree` from per-level arrays (a convenience for builders).

    centers_per_level: list of (S_l, 3) float arrays, level 0 first (one root sphere).
    radii_per_level: list of (S_l,) float arrays.
    parent_per_level: list of (S_l,) int arrays: index *within the previous level* of each
        sphere's parent (ignored for level 0). Spheres of a level are reordered so that
        siblings are contiguous and follow their parents' order (stable).
    assoc_vertices_per_sphere: optional list (one per level) of lists of int arrays: V_i of
        each sphere, in the order given. Omitted: V_i stays empty and must be filled by
        :func:`with_associations` before the tree is used.
    rest_coarse_vertices: (M, 3) float array, needed to compute the rest distances when
        associations are given.
    """
    centers, radii, levels, parents = [], [], [], []
    assoc = []
    order_prev = np.zeros(1, dtype=np.int64)  # new index within level -> given index
    offset_prev = 0
    offset = 0
    for lvl, (c, r) in enumerate(zip(centers_per_level, radii_per_level)):
        c = np.asarray(c, dtype=REAL_DTYPE).reshape(-1, 3)
        r = np.asarray(r, dtype=REAL_DTYPE).reshape(-1)
        if lvl == 0:
            if c.shape[0] != 1:
                raise ValueError('level 0 must hold exactly one root sphere')
            order = np.zeros(1, dtype=np.int64)
            par_new = np.full(1, -1, dtype=np.int64)
        else:
            given_parent = np.asarray(parent_per_level[lvl], dtype=np.int64).reshape(-1)
            # parents were renumbered on the previous level: map given -> new
            new_of_given_prev = np.empty_like(order_prev)
            new_of_given_prev[order_prev] = np.arange(order_prev.shape[0])
            par_new_unsorted = new_of_given_prev[given_parent]
            order = np.argsort(par_new_unsorted, kind='stable')
            par_new = par_new_unsorted[order]
        centers.append(c[order])
        radii.append(r[order])
        levels.append(np.full(order.shape[0], lvl, dtype=INDEX_DTYPE))
        parents.append(np.where(par_new >= 0, par_new + offset_prev, -1))
        if assoc_vertices_per_sphere is not None:
            assoc.extend(np.asarray(assoc_vertices_per_sphere[lvl][g], dtype=INDEX_DTYPE)
                         for g in order)
        offset_prev = offset
        offset += order.shape[0]
        order_prev = order
    count = offset
    parent = np.concatenate(parents).astype(INDEX_DTYPE)
    first_child = np.full(count, -1, dtype=INDEX_DTYPE)
    child_count = np.zeros(count, dtype=INDEX_DTYPE)
    for i in range(count - 1, 0, -1):
        p = parent[i]
        first_child[p] = i
        child_count[p] += 1
    level = np.concatenate(levels)
    level_offsets = np.zeros(len(centers) + 1, dtype=OFFSET_DTYPE)
    level_offsets[1:] = np.cumsum([c.shape[0] for c in centers])
    rest_centers = np.ascontiguousarray(np.concatenate(centers))
    rest_radii = np.ascontiguousarray(np.concatenate(radii))
    tree = SphereTree(rest_centers, rest_radii, level, level_offsets, parent, first_child,
                      child_count, np.zeros(count + 1, dtype=OFFSET_DTYPE),
                      np.zeros(0, dtype=INDEX_DTYPE), np.zeros(0, dtype=REAL_DTYPE))
    if assoc_vertices_per_sphere is not None:
        if rest_coarse_vertices is None:
            raise ValueError('rest_coarse_vertices is needed to compute rest distances')
        tree = with_associations(tree, assoc, rest_coarse_vertices)
    return tree


def with_associations(tree: SphereTree, assoc_per_sphere,
                      rest_coarse_vertices: np.ndarray) -> SphereTree:
    """Return ``tree`` with V_i set: ``assoc_per_sphere[i]`` int array for sphere ``i``.

    rest_coarse_vertices: (M, 3) float64, metres -- coarse rest positions.
    """
    if len(assoc_per_sphere) != tree.sphere_count:
        raise ValueError('one association array per sphere is required')
    counts = np.array([len(a) for a in assoc_per_sphere], dtype=OFFSET_DTYPE)
    if np.any(counts == 0):
        raise ValueError('every sphere needs at least one associated coarse vertex')
    start = np.zeros(tree.sphere_count + 1, dtype=OFFSET_DTYPE)
    start[1:] = np.cumsum(counts)
    verts = np.concatenate([np.asarray(a, dtype=INDEX_DTYPE) for a in assoc_per_sphere])
    owner = np.repeat(np.arange(tree.sphere_count), counts)
    rest = np.asarray(rest_coarse_vertices, dtype=REAL_DTYPE)
    dist = np.linalg.norm(rest[verts] - tree.rest_centers[owner], axis=1)
    return tree._replace(assoc_start=start, assoc_vertices=verts,
                         assoc_rest_distance=dist.astype(REAL_DTYPE))


def validate_tree(tree: SphereTree, coarse_vertex_count: Optional[int] = None,
                  require_associations: bool = True) -> None:
    """Raise ValueError naming the first broken invariant of the flat layout.

    require_associations=False accepts a tree whose V_i are not filled in yet (e.g. one read
    from a ``.sph`` file); everything else is checked the same.
    """
    s = tree.sphere_count
    if tree.rest_centers.shape != (s, 3) or tree.rest_centers.dtype != REAL_DTYPE:
        raise ValueError('rest_centers must be (S, 3) float64')
    for name in ('level', 'parent', 'first_child', 'child_count'):
        arr = getattr(tree, name)
        if arr.shape != (s,) or arr.dtype != INDEX_DTYPE:
            raise ValueError(f'{name} must be ({s},) int32')
    if not np.all(np.isfinite(tree.rest_centers)) or not np.all(np.isfinite(tree.rest_radii)):
        raise ValueError('sphere centres and radii must be finite')
    if np.any(tree.rest_radii < 0):
        raise ValueError('sphere radii must be non-negative')
    if tree.level_offsets[0] != 0 or tree.level_offsets[-1] != s or tree.level_offsets[1] != 1:
        raise ValueError('level_offsets must start 0, 1 (one root) and end at S')
    for i in range(s):
        n = tree.child_count[i]
        f = tree.first_child[i]
        if n == 0:
            if f != -1:
                raise ValueError(f'leaf {i} has first_child {f}, expected -1')
            continue
        kids = np.arange(f, f + n)
        if np.any(tree.parent[kids] != i) or np.any(tree.level[kids] != tree.level[i] + 1):
            raise ValueError(f'children of sphere {i} are not its contiguous next-level range')
    if not require_associations and tree.assoc_vertices.shape[0] == 0:
        return
    if tree.assoc_start.shape != (s + 1,) or tree.assoc_start[-1] != tree.assoc_vertices.shape[0]:
        raise ValueError('assoc_start must be (S + 1,) CSR offsets into assoc_vertices')
    if np.any(np.diff(tree.assoc_start) <= 0):
        raise ValueError('every sphere needs at least one associated coarse vertex')
    if tree.assoc_rest_distance.shape != tree.assoc_vertices.shape:
        raise ValueError('assoc_rest_distance must match assoc_vertices')
    if coarse_vertex_count is not None and tree.assoc_vertices.size:
        if tree.assoc_vertices.min() < 0 or tree.assoc_vertices.max() >= coarse_vertex_count:
            raise ValueError('assoc_vertices index outside the coarse mesh')
