"""Open and multi-shell meshes: what is accepted, what is repaired, and the refusals.

Scanned and downloaded meshes are often open (holes) or made of several shells. This module
decides, before :func:`mesh_io.validate_surface` runs:

- *small holes* (each boundary loop shorter than :data:`HOLE_PERIMETER` x the largest
  extent) are closed by a fan of triangles around the loop's centroid, wound to match the
  faces around it. A fan is exact for a planar convex hole and a small cap otherwise; the
  repair is listed in the mesh's repairs with the holes' count and size.
- *larger holes* (an open base of a scan, a cut) are closed by MeshFix (``pymeshfix``, the
  optional ``repair`` extra; chosen by measurement against trimesh's hole filling and our fan,
  see ``dftc bench repair``) on a one-shell surface, and listed in the repairs. Without that
  library, or on several open shells, they are refused with a message saying how to close
  them. (The inside of an open surface is still defined by generalized winding numbers,
  :mod:`dftc_ros.core.mesh.winding`, but the sphere-tree builder needs a closed surface's
  signed distance, so open surfaces are closed rather than used open.)
- *several closed shells* are kept together for a sphere tree (``dftc tree``) when no shell
  lies partly inside another (then the signed distance the builder needs is the distance to
  the nearest shell). Overlapping shells are refused with what to do (union them in a mesh
  editor, or give each its own object).

Nothing here is used for a mesh that is already closed and single: those take the plain
path of :mod:`mesh_io` unchanged.
"""

import contextlib
import os
import sys
from typing import List, Tuple

from dftc_ros.core.errors import MeshError
from dftc_ros.core.mesh import mesh_io
import numpy as np

#: Longest boundary loop closed automatically, as a fraction of the largest extent.
HOLE_PERIMETER = 0.5


def boundary_loops(faces: np.ndarray) -> List[np.ndarray]:
    """Return the closed loops of boundary edges, each as vertex indices in face order.

    A boundary edge is used by one triangle; each loop follows the edges in the direction
    the triangles use them. Raises ValueError when a vertex starts two boundary edges (two
    holes touching at a vertex: not a simple loop).
    """
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    undirected = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(undirected, axis=0, return_inverse=True,
                                   return_counts=True)
    open_edges = directed[counts[inverse.reshape(-1)] == 1]
    following = {}
    for a, b in open_edges:
        if int(a) in following:
            raise ValueError(f'vertex {int(a)} starts two boundary edges')
        following[int(a)] = int(b)
    loops = []
    while following:
        start, nxt = following.popitem()
        loop = [start]
        while nxt != start:
            loop.append(nxt)
            if nxt not in following:
                raise ValueError(f'boundary through vertex {nxt} does not close')
            nxt = following.pop(nxt)
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops


def fill_small_holes(vertices: np.ndarray, faces: np.ndarray, source: str,
                     limit: float = HOLE_PERIMETER, use_meshfix: bool = True
                     ) -> Tuple[np.ndarray, np.ndarray, str]:
    """Close every boundary loop by a centroid fan if all loops are small.

    Returns vertices (a centroid appended per loop of more than three edges), faces and a
    repair note ('' when the surface had no holes or its boundary is not a set of simple
    loops -- then validation refuses it). When a hole is too large for a fan, the optional
    MeshFix library (:func:`meshfix_close`) closes every hole of a one-shell surface; without
    it (or on several shells) a MeshError names the source, the largest hole and the fix.
    use_meshfix=False: the fan alone (loops that are not simple are left to validation).
    """
    try:
        loops = boundary_loops(faces)
    except ValueError:   # not simple loops (holes meeting at a vertex, non-manifold edges)
        if use_meshfix and meshfix_available() and _manifold_edges(faces) \
                and len(_shells(faces, vertices.shape[0])) == 1:
            new_vertices, new_faces = meshfix_close(vertices, faces)
            if new_faces.shape[0] >= 4 and not has_boundary(new_faces):
                return new_vertices, new_faces, (
                    f'closed the holes of this file (boundary loops meeting at vertices) with '
                    f'MeshFix: {faces.shape[0]} -> {new_faces.shape[0]} triangles')
        return vertices, faces, ''   # validation names the defect
    if not loops:
        return vertices, faces, ''
    extent = float(np.ptp(vertices, axis=0).max())
    perimeters = [float(np.linalg.norm(vertices[np.roll(lp, -1)] - vertices[lp],
                                       axis=1).sum()) for lp in loops]
    worst = int(np.argmax(perimeters))
    if perimeters[worst] > limit * extent and use_meshfix:
        return _close_with_meshfix(vertices, faces, source, loops, perimeters[worst] / extent,
                                   limit)
    new_vertices = [vertices]
    new_faces = [faces]
    count = vertices.shape[0]
    for lp in loops:
        if lp.shape[0] == 3:   # a missing triangle: put it back, wound against its edges
            new_faces.append(lp[::-1][None])
            continue
        new_vertices.append(vertices[lp].mean(axis=0)[None])
        nxt = np.roll(lp, -1)
        # a boundary edge a -> b of the surface becomes b -> a in the patch
        new_faces.append(np.column_stack([nxt, lp, np.full(lp.shape[0], count)]))
        count += 1
    note = (f'closed {len(loops)} holes of this file (boundary loops of '
            f'{", ".join(str(lp.shape[0]) for lp in loops[:5])}{" ..." if len(loops) > 5 else ""}'
            f' edges, largest perimeter {perimeters[worst] / extent:.1%} of the extent) with '
            'fan patches')
    return (np.concatenate(new_vertices), np.ascontiguousarray(np.concatenate(new_faces)),
            note)


def meshfix_available() -> bool:
    """Tell whether the optional MeshFix binding (``pip install dftc_ros[repair]``) imports."""
    try:
        import pymeshfix  # noqa: F401
    except ImportError:
        return False
    return True


def meshfix_close(vertices: np.ndarray, faces: np.ndarray):
    """Close every hole of one open shell with MeshFix (pymeshfix); return vertices, faces.

    MeshFix (Attene 2010) fills each boundary loop with a patch that is refined and faired to
    the surrounding surface and removes self-intersections it meets. Only the largest
    connected component is kept (the callers pass one shell).
    """
    import pymeshfix

    # the library prints progress lines on the C stdout and a stray "could not fix
    # everything" on the C stderr even when the hole is closed: the caller checks the result
    with _quiet_library_output():
        v, f = pymeshfix.clean_from_arrays(np.ascontiguousarray(vertices, dtype=np.float64),
                                           np.ascontiguousarray(faces, dtype=np.int32))
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)


@contextlib.contextmanager
def _quiet_library_output():
    """Send file descriptors 1 and 2 to the null device for the duration (restored after)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved + [null]:
            os.close(fd)


def _close_with_meshfix(vertices, faces, source, loops, worst, limit):
    """Large holes: MeshFix when installed, else a refusal saying how to close them."""
    what = (f'open surface: {len(loops)} holes, the largest with a perimeter of '
            f'{worst:.0%} of the largest extent (holes up to {limit:.0%} are closed by a fan '
            'patch)')
    if not meshfix_available():
        raise MeshError(source, what, 'the defect is in this file: install the optional '
                        'repair library (pip install "dftc_ros[repair]", MeshFix) so dftc_ros '
                        'closes it, close the hole in a mesh editor (MeshLab: Filters > '
                        'Remeshing > Close Holes) or export the model as a closed solid')
    if len(_shells(faces, vertices.shape[0])) > 1:
        raise MeshError(source, what + ' in a file of several shells',
                        'the defect is in this file: close the holes in a mesh editor (MeshLab:'
                        ' Filters > Remeshing > Close Holes) or give each shell its own file')
    new_vertices, new_faces = meshfix_close(vertices, faces)
    if new_faces.shape[0] < 4 or has_boundary(new_faces):
        raise MeshError(source, what + '; MeshFix could not close it',
                        'the defect is in this file: close the hole in a mesh editor (MeshLab:'
                        ' Filters > Remeshing > Close Holes) or export a closed solid')
    note = (f'closed {len(loops)} holes of this file (largest perimeter {worst:.1%} of the '
            f'extent) with MeshFix: {faces.shape[0]} -> {new_faces.shape[0]} triangles, '
            'patches faired to the surface around them; check the patched region')
    return new_vertices, new_faces, note


def _manifold_edges(faces: np.ndarray) -> bool:
    """Tell whether no edge is used by more than two triangles."""
    undirected = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(undirected, axis=0, return_counts=True)
    return bool(np.all(counts <= 2))


def has_boundary(faces: np.ndarray) -> bool:
    """Tell whether the surface has any boundary edge (an edge used by one triangle)."""
    undirected = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(undirected, axis=0, return_counts=True)
    return bool(np.any(counts == 1))


def _shells(faces: np.ndarray, vertex_count: int) -> List[np.ndarray]:
    labels = mesh_io.face_components(faces, vertex_count)
    return [np.flatnonzero(labels == k) for k in range(int(labels.max()) + 1)]


def shells_overlap(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Tell whether some shell has a vertex inside another shell (winding number > 0.5)."""
    from dftc_ros.core.mesh.winding import inside_mask

    shells = _shells(faces, vertices.shape[0])
    for i, own in enumerate(shells):
        mine = np.unique(faces[own])
        for j, other in enumerate(shells):
            if i != j and inside_mask(vertices, faces[other], vertices[mine]).any():
                return True
    return False


def prepare_surface(vertices: np.ndarray, faces: np.ndarray, source: str,
                    several_shells: bool = False, check_extent: bool = True):
    """Fill small holes, then validate; with ``several_shells`` accept disjoint shells.

    Returns a :class:`~dftc_ros.core.mesh.mesh_io.DenseMesh` whose repairs list the holes
    closed. Several shells are validated one by one (each closed, consistent, outward) and
    refused when they overlap.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if vertices.shape[0] >= 4 and faces.shape[0] >= 4 and np.isfinite(vertices).all() \
            and faces.min() >= 0 and faces.max() < vertices.shape[0]:
        extent = float(np.ptp(vertices, axis=0).max())
        vertices, faces, merged = mesh_io.merge_duplicate_vertices(
            vertices, faces, mesh_io.MERGE_TOLERANCE * extent)
        vertices, faces, note = fill_small_holes(vertices, faces, source)
    else:
        merged, note = 0, ''
    notes = [f'merged {merged} duplicate vertices'] if merged else []
    notes += [note] if note else []
    shells = _shells(faces, vertices.shape[0]) if faces.shape[0] else []
    if not several_shells or len(shells) <= 1:
        dense = mesh_io.validate_surface(vertices, faces, source, check_extent=check_extent)
        return mesh_io.DenseMesh(dense.vertices, dense.faces, dense.source,
                                 tuple(notes) + dense.repairs)
    parts = []
    for k, own in enumerate(shells):
        sub_v, sub_f, _ = mesh_io.drop_unused_vertices(vertices, faces[own])
        part = mesh_io.validate_surface(sub_v, sub_f, f'{source} (shell {k + 1} of '
                                        f'{len(shells)})', check_extent=check_extent)
        parts.append(part)
    offsets = np.cumsum([0] + [p.vertices.shape[0] for p in parts])
    merged_v = np.concatenate([p.vertices for p in parts])
    merged_f = np.concatenate([p.faces + o for p, o in zip(parts, offsets)])
    if shells_overlap(merged_v, merged_f):
        raise MeshError(source, f'{len(shells)} shells that overlap',
                        'the defect is in this file: union the shells into one closed '
                        'surface in a mesh editor (a boolean union), or give each shell its '
                        'own object')
    notes.append(f'kept {len(shells)} separate closed shells together')
    return mesh_io.DenseMesh(merged_v, np.ascontiguousarray(merged_f), source,
                             tuple(notes) + tuple(r for p in parts for r in p.repairs))


def load_for_tree(path) -> mesh_io.DenseMesh:
    """Load a mesh file for ``dftc tree``: own units, small holes closed, disjoint shells."""
    vertices, faces = mesh_io.read_mesh_file(path)
    if vertices.shape[0] == 0 or faces.shape[0] == 0:
        raise MeshError(str(path), f'holds no triangles ({vertices.shape[0]} vertices, '
                        f'{faces.shape[0]} faces)', 'empty or not a mesh file')
    return prepare_surface(vertices, faces, str(path), several_shells=True,
                           check_extent=False)
