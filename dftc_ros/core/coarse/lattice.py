"""Lattice coarse model: cube cells that cover the dense solid, split into well-shaped tets.

The coarse model only has to fill the shape (the dense mesh follows it through rigid links or
the barycentric embedding), so it need not be a simplified surface. A lattice of cube cells
has a guaranteed element quality, whatever the input, where a tetrahedralization of a
simplified surface leaves slivers (radius ratio 1e-3 and below on bunny, dragon and thin
parts, see ``shared/design.md`` section 7).

Construction (:func:`build_lattice_model`):

1. Cubic cells of edge ``h = longest bounding-box side / cells``, the grid centred on the
   bounding box.
2. Occupied cells: every cell inside the surface (the cells the surface does not touch form
   components that are wholly inside or outside; one winding-number test each; a cell the
   surface touches counts when its centre is inside) plus every cell holding a surface sample
   (samples at most h / 2 apart, nudged 1e-6 h inward so a face lying on a grid plane does
   not claim the outside cell), so parts thinner than a cell survive. Cavities are filled.
3. Cells are added until the cell set is *well-composed*: no two cells share only an edge or
   only a corner (and no two empty cells do), so neighbouring tets meet through full faces
   and the boundary is a closed 2-manifold; then the cells must form one face-connected body.
4. Each cell is split into five tets with alternating parity (:mod:`tet_grid`): conforming,
   mirror-symmetric, radius ratio 0.732. Corner tets whose apex is in no other tet are cut
   (that apex would carry 1/24 of a cell's mass: the lightest vertex sets the stable step of
   the penalty contact).
5. Boundary vertices (on or just outside the dense surface) are moved toward their closest
   dense surface point, each as far as every tet keeps a radius ratio of at least
   :data:`SNAP_MIN_RADIUS_RATIO` and half its unmoved volume (:data:`SNAP_MIN_VOLUME`), so
   the coarse surface comes closer to the dense one (at default sizes the lattice holds 1.3x
   the dense volume on smooth shapes, 1.5x on the bunny, 2.6x on the dragon) without
   shortening the stable step much.

Vertex numbering as for every coarse model: boundary vertices first (``0 .. K-1``).
"""

from typing import List, Tuple

from dftc_ros.core.coarse.tet_grid import split_cells
from dftc_ros.core.errors import PreparationError
import numpy as np
import scipy.ndimage

#: Smallest radius ratio a tet may get from moving boundary vertices onto the dense surface
#: (the unmoved five-split cells have 0.732).
SNAP_MIN_RADIUS_RATIO = 0.3
#: Smallest fraction of its unmoved volume a tet may keep when boundary vertices move: small
#: tets make light, stiff vertices and shorten the stable explicit step.
SNAP_MIN_VOLUME = 0.5

_SHRINK = 1e-7  # relative margin of the "interior" and "closed" cell overlap tests


def grid_for(vertices: np.ndarray, cells: int):
    """Return (origin (3,), h, counts (3,) int) of a cube grid over ``vertices``' bounding box.

    ``cells`` cells of edge h along the longest side; the other sides get
    ceil(side / h) cells; the grid is centred on the box.
    """
    lo = vertices.min(axis=0)
    hi = vertices.max(axis=0)
    extent = hi - lo
    h = float(extent.max()) / int(cells)
    counts = np.maximum(1, np.ceil(extent / h - 1e-9).astype(np.int64))
    origin = 0.5 * (lo + hi) - 0.5 * counts * h
    return origin, h, counts


def _overlap(tri: np.ndarray, centres: np.ndarray, half: float) -> np.ndarray:
    """(P,) bool: triangle tri[p] (P, 3, 3) overlaps the cube of half-edge ``half`` at centres."""
    v = tri - centres[:, None, :]
    separated = np.any(v.min(axis=1) > half, axis=1) | np.any(v.max(axis=1) < -half, axis=1)
    edges = [v[:, 1] - v[:, 0], v[:, 2] - v[:, 1], v[:, 0] - v[:, 2]]
    normal = np.cross(edges[0], edges[1])
    radius = half * np.abs(normal).sum(axis=1)
    separated |= np.abs(np.einsum('ij,ij->i', normal, v[:, 0])) > radius
    for edge in edges:
        for axis in range(3):
            unit = np.zeros(3)
            unit[axis] = 1.0
            a = np.cross(unit, edge)  # (P, 3)
            p = np.einsum('pkj,pj->pk', v, a)
            r = half * np.abs(a).sum(axis=1)
            separated |= (p.min(axis=1) > r) | (p.max(axis=1) < -r)
    return ~separated


def surface_cells(vertices, faces, origin, h, counts):
    """Return (open, closed) bool (nx, ny, nz): cells the surface meets inside / anywhere."""
    tri = vertices[faces]
    margin = _SHRINK * h
    lo = np.floor((tri.min(axis=1) - origin - margin) / h).astype(np.int64)
    hi = np.floor((tri.max(axis=1) - origin + margin) / h).astype(np.int64)
    lo = np.clip(lo, 0, counts - 1)
    hi = np.clip(hi, 0, counts - 1)
    span = hi - lo + 1
    per = span.prod(axis=1)
    open_cells = np.zeros(tuple(counts), dtype=bool)
    closed_cells = np.zeros(tuple(counts), dtype=bool)
    chunk = 200000
    face_ids = np.repeat(np.arange(faces.shape[0]), per)
    first = np.repeat(np.cumsum(per) - per, per)
    local = np.arange(face_ids.size) - first
    for start in range(0, face_ids.size, chunk):
        f = face_ids[start:start + chunk]
        k = local[start:start + chunk]
        s = span[f]
        offset = np.stack([k // (s[:, 1] * s[:, 2]), (k // s[:, 2]) % s[:, 1], k % s[:, 2]],
                          axis=1)
        ijk = lo[f] + offset
        centres = origin + (ijk + 0.5) * h
        inner = _overlap(tri[f], centres, 0.5 * h - margin)
        outer = _overlap(tri[f], centres, 0.5 * h + margin)
        open_cells[tuple(ijk[inner].T)] = True
        closed_cells[tuple(ijk[outer].T)] = True
    return open_cells, closed_cells


def _inside(query, points: np.ndarray) -> np.ndarray:
    from dftc_ros.core.spheretree.mesh_query import signed_distance

    if points.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    return signed_distance(query, points) < 0.0


def surface_samples(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> np.ndarray:
    """(P, 3) points on every triangle at most ``spacing`` apart (corners included)."""
    tri = vertices[faces]
    longest = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    levels = np.maximum(1, np.ceil(longest / spacing).astype(np.int64))
    points = [vertices]
    for n in np.unique(levels):
        group = tri[levels == n]
        a, b = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing='ij')
        keep = a + b <= n
        u = a[keep] / n
        w = b[keep] / n
        weights = np.stack([1.0 - u - w, u, w], axis=1)  # (Q, 3)
        points.append(np.einsum('qk,fkd->fqd', weights, group).reshape(-1, 3))
    return np.concatenate(points)


def occupied_cells(vertices, faces, origin, h, counts, query) -> np.ndarray:
    """Bool (nx, ny, nz): cells inside the surface plus the cells holding surface samples.

    Surface samples (at most h / 2 apart, nudged inward by 1e-6 h so a face on a grid plane
    does not claim the outside cell) keep parts thinner than a cell.
    """
    _, closed_cells = surface_cells(vertices, faces, origin, h, counts)
    # cells that do not touch the surface form components that are wholly inside or outside
    labels, count = scipy.ndimage.label(~closed_cells)
    occupied = np.zeros(tuple(counts), dtype=bool)
    if count:
        index = np.arange(1, count + 1)
        first = scipy.ndimage.minimum_position(labels, labels, index)
        centres = origin + (np.asarray(first, dtype=np.float64).reshape(-1, 3) + 0.5) * h
        inside = np.concatenate([[False], _inside(query, centres)])
        occupied |= inside[labels]
    touching = np.argwhere(closed_cells)
    if touching.size:
        occupied[tuple(touching[_inside(query, origin + (touching + 0.5) * h)].T)] = True
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    vertex_normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(vertex_normals, faces[:, k], normals)
    vertex_normals /= np.maximum(np.linalg.norm(vertex_normals, axis=1, keepdims=True), 1e-300)
    samples = surface_samples(vertices - 1e-6 * h * vertex_normals, faces, 0.5 * h)
    ijk = np.clip(np.floor((samples - origin) / h).astype(np.int64), 0, counts - 1)
    occupied[tuple(ijk.T)] = True
    return occupied


def _fix_critical(occupied: np.ndarray) -> int:
    """Add cells so no two cells (or two empty cells) meet only at an edge or a corner.

    Works in place on a grid padded by one empty layer; returns the number of cells added.
    """
    added = 0
    for _ in range(10000):
        grid = occupied
        changes = np.zeros_like(grid)
        # edge-critical: a 2x2 square of cells around an edge with exactly a diagonal pair
        for u, w in ((0, 1), (0, 2), (1, 2)):
            def part(du, dw):
                index = [slice(None)] * 3
                index[u] = slice(du, grid.shape[u] - 1 + du)
                index[w] = slice(dw, grid.shape[w] - 1 + dw)
                return tuple(index)
            a, b, c, d = (grid[part(0, 0)], grid[part(1, 0)], grid[part(0, 1)],
                          grid[part(1, 1)])
            first = a & d & ~b & ~c   # fill b
            second = b & c & ~a & ~d  # fill a
            changes[part(1, 0)] |= first
            changes[part(0, 0)] |= second
        # vertex-critical: 2x2x2 block with only an antipodal pair full (or only one empty)
        corners = {}
        for bits in np.ndindex(2, 2, 2):
            corners[bits] = grid[tuple(slice(b, grid.shape[k] - 1 + b)
                                       for k, b in enumerate(bits))]
        total = sum(c.astype(np.int8) for c in corners.values())
        for bits in ((0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)):
            opposite = tuple(1 - b for b in bits)
            pair_full = corners[bits] & corners[opposite] & (total == 2)
            pair_empty = ~corners[bits] & ~corners[opposite] & (total == 6)
            # fill a cell next to the first corner of the pair (or the empty corner itself)
            neighbour = (1 - bits[0], bits[1], bits[2])
            target = tuple(slice(b, grid.shape[k] - 1 + b) for k, b in enumerate(neighbour))
            changes[target] |= pair_full
            target = tuple(slice(b, grid.shape[k] - 1 + b) for k, b in enumerate(bits))
            changes[target] |= pair_empty
        changes &= ~occupied
        if not changes.any():
            return added
        occupied |= changes
        added += int(changes.sum())
    return added


def lattice_cells(vertices, faces, cells: int, source: str):
    """Return (ijk (C, 3) int64 occupied cells, origin (3,), h, counts (3,), notes)."""
    from dftc_ros.core.spheretree.mesh_query import build_mesh_query

    origin, h, counts = grid_for(vertices, cells)
    query = build_mesh_query(vertices, faces, source)
    occupied = occupied_cells(vertices, faces, origin, h, counts, query)
    # pad one empty layer so that the fix-up and the boundary see the outside
    padded = np.zeros(tuple(counts + 2), dtype=bool)
    padded[1:-1, 1:-1, 1:-1] = occupied
    added = _fix_critical(padded)
    notes: List[str] = []
    if added:
        notes.append(f'lattice: added {added} cells so that cells meet through full faces')
    labels, components = scipy.ndimage.label(padded)
    if components != 1:
        raise PreparationError(source, 'lattice', f'the {int(padded.sum())} cells of edge '
                               f'{h:.3g} m form {components} separate bodies; expected one '
                               '(is the mesh one connected body? raise coarse.cells)')
    # the padding layer may hold added cells: index cells on the padded grid
    return np.argwhere(padded), origin - h, h, counts + 2, notes


def _colour_classes(tets: np.ndarray, vertex_ids: np.ndarray) -> List[np.ndarray]:
    """Split ``vertex_ids`` into classes no two of which share a tet (greedy colouring)."""
    import scipy.sparse

    m = int(tets.max()) + 1
    rows = np.repeat(tets, 4, axis=1).reshape(-1)
    cols = np.tile(tets, (1, 4)).reshape(-1)
    adjacency = scipy.sparse.csr_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)),
                                        shape=(m, m))
    colour = np.full(m, -1, dtype=np.int64)
    for v in vertex_ids:
        taken = colour[adjacency.indices[adjacency.indptr[v]:adjacency.indptr[v + 1]]]
        free = np.setdiff1d(np.arange(taken.size + 1), taken)
        colour[v] = free[0]
    chosen = colour[vertex_ids]
    return [vertex_ids[chosen == c] for c in range(int(chosen.max()) + 1)]


def snap_boundary(nodes: np.ndarray, tets: np.ndarray, boundary: np.ndarray, query,
                  min_radius_ratio: float):
    """Move boundary vertices toward their closest dense surface point, keeping tet quality.

    nodes (M, 3) m; tets (T, 4) positive; boundary (K,) vertex ids. Vertices move one colour
    class at a time (no two of a class share a tet), each as far along its move as keeps all
    its tets at radius ratio >= ``min_radius_ratio`` with positive volume; two sweeps.
    Returns (moved nodes, fraction of the way each boundary vertex moved (K,)).
    """
    from dftc_ros.core.coarse.coarse import tet_radius_ratio, tet_signed_volumes
    from dftc_ros.core.spheretree.mesh_query import closest_points

    target, _ = closest_points(query, nodes[boundary])
    start = nodes[boundary].copy()
    cell_volumes = tet_signed_volumes(nodes, tets)
    fraction = np.zeros(boundary.shape[0])
    where = np.full(nodes.shape[0], -1, dtype=np.int64)
    where[boundary] = np.arange(boundary.shape[0])
    result = nodes.copy()
    incident = [[] for _ in range(nodes.shape[0])]
    for t, corners in enumerate(tets):
        for v in corners:
            incident[v].append(t)
    levels = (1.0, 0.75, 0.5, 0.25)
    for _ in range(2):
        for members in _colour_classes(tets, boundary):
            slots = where[members]
            pending = np.ones(members.size, dtype=bool)
            for level in levels:
                trial = pending & (level > fraction[slots])
                if not trial.any():
                    continue
                ids = members[trial]
                result[ids] = start[slots[trial]] + level * (target[slots[trial]]
                                                             - start[slots[trial]])
                owner = np.concatenate([np.full(len(incident[v]), k)
                                        for k, v in enumerate(ids)])
                tet_ids = np.concatenate([incident[v] for v in ids]).astype(np.int64)
                bad = (tet_radius_ratio(result, tets[tet_ids]) < min_radius_ratio) | \
                    (tet_signed_volumes(result, tets[tet_ids])
                     < SNAP_MIN_VOLUME * cell_volumes[tet_ids])
                failed = np.zeros(ids.size, dtype=bool)
                failed[owner[bad]] = True
                accepted = np.flatnonzero(trial)[~failed]
                fraction[slots[accepted]] = level
                pending[accepted] = False
                # put the refused ones back where they were
                back = ids[failed]
                result[back] = start[where[back]] + fraction[where[back]][:, None] * (
                    target[where[back]] - start[where[back]])
    return result, fraction


def remove_ears(tets: np.ndarray):
    """Drop the corner tets whose apex belongs to no other tet; return (tets, count).

    Such an apex is a convex lattice corner carrying 1/24 of a cell's mass, the lightest
    vertex of the model. One pass: the remaining tets keep their faces, so the boundary stays
    a closed manifold and the body face-connected.
    """
    valence = np.bincount(tets.reshape(-1))
    ear = np.any(valence[tets] == 1, axis=1)
    if ear.all():
        return tets, 0
    return tets[~ear], int(ear.sum())


def build_lattice_model(vertices: np.ndarray, faces: np.ndarray, cells: int, snap: bool,
                        source: str, min_radius_ratio: float = 0.0
                        ) -> Tuple[np.ndarray, np.ndarray, int, List[str]]:
    """Return (nodes (M, 3), tets (T, 4) int64 positive, boundary count K, notes).

    Boundary vertices are numbered first. Snapping keeps every tet's radius ratio at least
    max(SNAP_MIN_RADIUS_RATIO, min_radius_ratio) (< 0.732 of the unmoved cells), so the model
    always passes the tet check. See the module doc.
    """
    from dftc_ros.core.coarse.coarse import boundary_faces
    from dftc_ros.core.spheretree.mesh_query import build_mesh_query

    ijk, origin, h, counts, notes = lattice_cells(vertices, faces, cells, source)
    shape = counts + 1
    grid = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing='ij'),
                    axis=-1).reshape(-1, 3)
    positions = origin + grid * h
    tets = split_cells(ijk, shape, 'five', positions)
    tets, ears = remove_ears(tets)
    if ears:
        notes.append(f'lattice: cut {ears} corner tets whose apex is in no other tet (light '
                     'vertices shorten the stable step)')
    used = np.unique(tets)
    on_boundary = np.zeros(positions.shape[0], dtype=bool)
    on_boundary[np.unique(boundary_faces(tets))] = True
    order = np.concatenate([used[on_boundary[used]], used[~on_boundary[used]]])
    remap = np.full(positions.shape[0], -1, dtype=np.int64)
    remap[order] = np.arange(order.size)
    nodes = positions[order]
    tets = remap[tets]
    count = int(on_boundary[used].sum())
    notes.append(f'lattice: {ijk.shape[0]} cells of edge {h:.3g} m '
                 f'({counts[0] - 2} x {counts[1] - 2} x {counts[2] - 2} over the bounding box)')
    if snap:
        query = build_mesh_query(vertices, faces, source)
        floor = max(SNAP_MIN_RADIUS_RATIO, float(min_radius_ratio))
        nodes, fraction = snap_boundary(nodes, tets, np.arange(count), query, floor)
        partly = int(np.sum((fraction > 0) & (fraction < 1)))
        notes.append(f'lattice: {int(np.sum(fraction == 1.0))} of {count} boundary vertices '
                     f'moved onto the dense surface, {partly} part of the way (tet quality '
                     'kept)')
    return nodes, tets, count, notes
