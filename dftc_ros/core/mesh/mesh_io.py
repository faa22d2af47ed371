"""Load, validate and (safely) repair dense surface meshes.

Supported: OBJ (own parser: positions and faces only, so texture coordinates, normals, groups
and materials neither need Pillow nor reorder anything), STL, PLY and OFF (through trimesh with
``process=False``), and procedural shapes (:mod:`dftc_ros.core.mesh.shapes`).

The only repairs made are safe ones, each reported in :attr:`DenseMesh.repairs`: merging
duplicate vertices (positions equal within 1e-9 of the mesh extent, first occurrence kept, order
preserved), dropping vertices no face uses, making the winding consistent and outward. Anything
else (open or non-manifold surface, several bodies, degenerate faces, non-finite coordinates,
zero volume, insane scale) is refused with a :class:`~dftc_ros.core.errors.MeshError` naming
the file and the defect; :func:`load_mesh` first closes small holes (:mod:`repair`). All of
this happens before any data is bound to vertex indices; later
stages never renumber vertices.
"""

from dataclasses import dataclass, field
import os
from pathlib import Path
from typing import List, Optional, Tuple

from dftc_ros.core.errors import DftcError, MeshError
import numpy as np

SUPPORTED_SUFFIXES = ('.obj', '.stl', '.ply', '.off')

#: Largest extent a body may have after scaling, metres: outside this it is most likely in
#: the wrong unit (millimetres) or a scene typo.
MIN_EXTENT_M = 1e-3
MAX_EXTENT_M = 100.0

#: Relative thresholds, as fractions of the largest extent (or its square / cube).
MERGE_TOLERANCE = 1e-9
DEGENERATE_AREA = 1e-12
MIN_VOLUME = 1e-9


@dataclass(frozen=True)
class DenseMesh:
    """A validated closed triangle surface.

    vertices: (N, 3) float64, metres. faces: (F, 3) int64, outward (counter-clockwise).
    source: what it came from (file path or shape description). repairs: what was changed.
    """

    vertices: np.ndarray
    faces: np.ndarray
    source: str
    repairs: Tuple[str, ...] = field(default=())

    @property
    def extent(self) -> float:
        """Largest side of the axis-aligned bounding box, metres."""
        return float(np.ptp(self.vertices, axis=0).max())

    def volume(self) -> float:
        """Enclosed volume, cubic metres (positive for outward winding)."""
        return signed_volume(self.vertices, self.faces)


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed enclosed volume of a closed surface (divergence theorem), cubic metres."""
    tri = vertices[faces]
    return float(np.einsum('ij,ij->i', tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def read_obj(path: Path) -> Tuple[np.ndarray, np.ndarray]:
    """Parse the ``v`` and ``f`` records of a Wavefront OBJ, ignoring everything else.

    Faces with more than three corners are fan-triangulated; ``a/b/c`` corners and negative
    (relative) indices are understood. Returns vertices (N, 3) float64 and faces (F, 3) int64,
    in file order.
    """
    vertices: List[Tuple[float, float, float]] = []
    faces: List[Tuple[int, int, int]] = []
    try:
        text = path.read_text(errors='replace')
    except OSError as error:
        raise MeshError(str(path), f'cannot be read: {error.strerror}') from None
    for line_number, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        tag = parts[0]
        if tag == 'v':
            try:
                vertices.append((float(parts[1]), float(parts[2]), float(parts[3])))
            except (IndexError, ValueError):
                raise MeshError(str(path), f'line {line_number}: vertex record {line!r} '
                                'is not three numbers') from None
        elif tag == 'f':
            corners = []
            for token in parts[1:]:
                try:
                    index = int(token.split('/')[0])
                except ValueError:
                    raise MeshError(str(path), f'line {line_number}: face corner {token!r} '
                                    'is not an index') from None
                if index == 0:
                    raise MeshError(str(path), f'line {line_number}: face index 0 '
                                    '(OBJ indices start at 1)')
                corners.append(index - 1 if index > 0 else len(vertices) + index)
            if len(corners) < 3:
                raise MeshError(str(path), f'line {line_number}: face with fewer than '
                                'three corners')
            for k in range(1, len(corners) - 1):
                faces.append((corners[0], corners[k], corners[k + 1]))
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    return v, f


def _read_with_trimesh(path: Path) -> Tuple[np.ndarray, np.ndarray]:
    import trimesh

    try:
        loaded = trimesh.load(str(path), process=False, force='mesh')
    except Exception as error:  # trimesh raises many types for a broken file
        raise MeshError(str(path), f'cannot be parsed as {path.suffix[1:].upper()}: '
                        f'{error}') from None
    return (np.asarray(loaded.vertices, dtype=np.float64).reshape(-1, 3),
            np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3))


def read_mesh_file(path) -> Tuple[np.ndarray, np.ndarray]:
    """Read raw (vertices, faces) from a supported file, without any validation."""
    path = Path(path)
    if not path.exists():
        raise MeshError(str(path), 'file does not exist')
    if not path.is_file():
        raise MeshError(str(path), 'is not a regular file')
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise MeshError(str(path), f'unsupported format {suffix or "(no suffix)"!r}',
                        'expected one of ' + ', '.join(SUPPORTED_SUFFIXES))
    if suffix == '.obj':
        return read_obj(path)
    return _read_with_trimesh(path)


def merge_duplicate_vertices(vertices: np.ndarray, faces: np.ndarray,
                             tolerance: float) -> Tuple[np.ndarray, np.ndarray, int]:
    """Merge vertices closer than ``tolerance`` (metres) on a grid; keep first occurrences.

    Returns new vertices, remapped faces and the number of vertices removed. Order of the
    kept vertices is their original order.
    """
    if tolerance <= 0 or len(vertices) == 0:
        return vertices, faces, 0
    keys = np.round(vertices / tolerance).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    if first.shape[0] == vertices.shape[0]:
        return vertices, faces, 0
    # renumber unique groups in order of first appearance
    order = np.argsort(first, kind='stable')
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    new_vertices = vertices[first[order]]
    new_faces = rank[inverse][faces]
    return new_vertices, new_faces, int(vertices.shape[0] - new_vertices.shape[0])


def drop_unused_vertices(vertices: np.ndarray,
                         faces: np.ndarray) -> Tuple[np.ndarray, np.ndarray, int]:
    """Remove vertices no face references, keeping the order of the others."""
    used = np.zeros(vertices.shape[0], dtype=bool)
    used[faces.reshape(-1)] = True
    if used.all():
        return vertices, faces, 0
    remap = np.cumsum(used) - 1
    return vertices[used], remap[faces], int((~used).sum())


def _edge_use(faces: np.ndarray):
    """Undirected edges (E, 2), how many faces use each, and per-face-corner edge ids."""
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    undirected = np.sort(directed, axis=1)
    edges, inverse, counts = np.unique(undirected, axis=0, return_inverse=True,
                                       return_counts=True)
    return edges, counts, inverse.reshape(-1), directed


def winding_is_consistent(faces: np.ndarray) -> bool:
    """Tell whether every edge of a closed 2-manifold is used once in each direction."""
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    unique = np.unique(directed, axis=0)
    return unique.shape[0] == directed.shape[0]


def orient_consistently(faces: np.ndarray) -> np.ndarray:
    """Flip triangles so neighbours agree with the first triangle of each body (BFS).

    faces: (F, 3) int64 of a closed 2-manifold surface. Only corner order changes; vertex
    indices and triangle order are kept.
    """
    from collections import deque

    faces = faces.copy()
    count = faces.shape[0]
    undirected = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, edge_id = np.unique(undirected, axis=0, return_inverse=True)
    edge_id = edge_id.reshape(count, 3)
    owners = {}
    for f in range(count):
        for e in edge_id[f]:
            owners.setdefault(int(e), []).append(f)
    visited = np.zeros(count, dtype=bool)

    def directed_edges(f):
        a, b, c = faces[f]
        return {(a, b), (b, c), (c, a)}

    for seed in range(count):
        if visited[seed]:
            continue
        visited[seed] = True
        queue = deque([seed])
        while queue:
            f = queue.popleft()
            mine = directed_edges(f)
            for e in edge_id[f]:
                for g in owners[int(e)]:
                    if visited[g]:
                        continue
                    if mine & directed_edges(g):  # same direction on the shared edge
                        faces[g] = faces[g, ::-1]
                    visited[g] = True
                    queue.append(g)
    return faces


def face_components(faces: np.ndarray, vertex_count: int) -> np.ndarray:
    """Connected-component label of each face (faces sharing a vertex are connected)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = faces.shape[0]
    rows = np.repeat(np.arange(f), 3)
    graph = coo_matrix((np.ones(3 * f), (rows, faces.reshape(-1))),
                       shape=(f, vertex_count)).tocsr()
    adjacency = graph @ graph.T
    _, labels = connected_components(adjacency, directed=False)
    return labels


def validate_surface(vertices: np.ndarray, faces: np.ndarray, source: str,
                     repair: bool = True, check_extent: bool = True) -> DenseMesh:
    """Check (and safely repair) a surface; return it as a :class:`DenseMesh`.

    check_extent: refuse extents outside [MIN_EXTENT_M, MAX_EXTENT_M] (a scene's metres);
    False for tools that work in the mesh's own units (``dftc tree``).
    Raises MeshError naming ``source`` and the first defect found.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    repairs: List[str] = []
    if vertices.ndim != 2 or vertices.shape[1] != 3 or vertices.shape[0] < 4:
        raise MeshError(source, f'needs at least 4 vertices, got {vertices.shape[0]}')
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] < 4:
        raise MeshError(source, f'needs at least 4 triangles, got {faces.shape[0]}')
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise MeshError(source, f'{int(bad.sum())} vertices have non-finite coordinates '
                        f'(first: vertex {first} = {vertices[first].tolist()})')
    if faces.min() < 0 or faces.max() >= vertices.shape[0]:
        raise MeshError(source, f'face index out of range [0, {vertices.shape[0] - 1}] '
                        f'(found {int(faces.min())} .. {int(faces.max())})')
    extent = float(np.ptp(vertices, axis=0).max())
    if not extent > 0.0:
        raise MeshError(source, 'all vertices coincide (zero extent)')
    if check_extent and not MIN_EXTENT_M <= extent <= MAX_EXTENT_M:
        raise MeshError(source, f'largest extent {extent:.6g} m is outside the sane range '
                        f'[{MIN_EXTENT_M}, {MAX_EXTENT_M}] m',
                        "wrong unit? set the object's units: (mm, cm, m, inch), its size: "
                        '(largest extent in m) or its scale:')
    if repair:
        vertices, faces, merged = merge_duplicate_vertices(vertices, faces,
                                                           MERGE_TOLERANCE * extent)
        if merged:
            repairs.append(f'merged {merged} duplicate vertices')
        vertices, faces, dropped = drop_unused_vertices(vertices, faces)
        if dropped:
            repairs.append(f'dropped {dropped} unreferenced vertices')
    repeated = ((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
                | (faces[:, 0] == faces[:, 2]))
    tri = vertices[faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    degenerate = repeated | (area2 <= 2.0 * DEGENERATE_AREA * extent * extent)
    if degenerate.any():
        first = int(np.flatnonzero(degenerate)[0])
        raise MeshError(source, f'{int(degenerate.sum())} degenerate (zero-area) triangles '
                        f'(first: face {first} = {faces[first].tolist()})')
    edges, counts, _, _ = _edge_use(faces)
    if (counts == 1).any():
        first = edges[np.flatnonzero(counts == 1)[0]].tolist()
        raise MeshError(source, f'not watertight: {int((counts == 1).sum())} boundary edges '
                        f'(first: edge {first})', 'close the holes in a mesh editor '
                        '(MeshLab: Filters > Remeshing > Close Holes)')
    if (counts > 2).any():
        first = edges[np.flatnonzero(counts > 2)[0]].tolist()
        raise MeshError(source, f'non-manifold: {int((counts > 2).sum())} edges are shared '
                        f'by more than two triangles (first: edge {first})')
    labels = face_components(faces, vertices.shape[0])
    sizes = np.bincount(labels)
    if sizes.shape[0] > 1:
        listing = ', '.join(str(int(s)) for s in sorted(sizes, reverse=True)[:5])
        raise MeshError(source, f'{sizes.shape[0]} separate bodies (triangles per body: '
                        f'{listing}{", ..." if sizes.shape[0] > 5 else ""})',
                        'the defect is in this file: a scene object is one body; split the '
                        'file and list each body as its own object (dftc tree accepts '
                        'separate shells)')
    if not winding_is_consistent(faces):
        if not repair:
            raise MeshError(source, 'inconsistent triangle winding')
        faces = orient_consistently(faces)
        if not winding_is_consistent(faces):
            raise MeshError(source, 'triangle winding cannot be made consistent '
                            '(non-orientable surface)')
        repairs.append('made triangle winding consistent')
    volume = signed_volume(vertices, faces)
    if abs(volume) <= MIN_VOLUME * extent ** 3:
        raise MeshError(source, f'encloses no volume ({volume:.3g} m^3)')
    if volume < 0:
        if not repair:
            raise MeshError(source, 'triangles wound inward (negative volume)')
        faces = np.ascontiguousarray(faces[:, ::-1])
        repairs.append('flipped inward winding to outward')
    return DenseMesh(np.ascontiguousarray(vertices), np.ascontiguousarray(faces), source,
                     tuple(repairs))


def _size_scale(vertices: np.ndarray, size: Optional[float], scale: float, source: str):
    """Return the factor that gives the largest extent ``size`` (or ``scale`` if None)."""
    if size is None:
        return float(scale)
    extent = float(np.ptp(vertices, axis=0).max()) if vertices.size else 0.0
    if not extent > 0.0 or not np.isfinite(extent):
        raise MeshError(source, f'cannot be scaled to size {size} m: its extent is {extent}')
    return float(size) / extent


def load_mesh(path, scale: float = 1.0, repair: bool = True, size: Optional[float] = None,
              check_extent: bool = True) -> DenseMesh:
    """Read, scale (uniformly, about the file's origin) and validate a mesh file.

    size: when given, the scale that makes the largest extent ``size`` (``scale`` unused).
    """
    vertices, faces = read_mesh_file(path)
    if vertices.shape[0] == 0 or faces.shape[0] == 0:
        raise MeshError(str(path), f'holds no triangles ({vertices.shape[0]} vertices, '
                        f'{faces.shape[0]} faces)', 'empty or not a mesh file')
    factor = _size_scale(vertices[np.isfinite(vertices).all(axis=1)], size, scale, str(path))
    if repair:   # small holes closed too (see repair.py)
        from dftc_ros.core.mesh.repair import prepare_surface
        return prepare_surface(vertices * factor, faces, str(path), check_extent=check_extent)
    return validate_surface(vertices * factor, faces, str(path), repair=repair,
                            check_extent=check_extent)


def load_shape(kind: str, scale: float = 1.0, size: Optional[float] = None,
               **params) -> DenseMesh:
    """Build and validate a procedural shape (see :func:`dftc_ros.core.mesh.shapes.make_shape`)."""
    from dftc_ros.core.mesh.shapes import make_shape

    vertices, faces = make_shape(kind, **params)
    described = ', '.join(f'{k}={v}' for k, v in sorted(params.items()))
    source = f'shape {kind}({described})'
    return validate_surface(vertices * _size_scale(vertices, size, scale, source), faces,
                            source)


def mesh_from_spec(mesh_path: Optional[str], shape: Optional[dict],
                   scale: float = 1.0, size: Optional[float] = None) -> DenseMesh:
    """Load either a file or a procedural ``shape`` mapping (``{'type': kind, ...}``)."""
    if mesh_path is not None:
        return load_mesh(mesh_path, scale, size=size)
    if shape is None:
        raise MeshError('object', 'neither a mesh file nor a shape was given')
    params = dict(shape)
    kind = params.pop('type')
    return load_shape(kind, scale, size, **params)


def shared_mesh_folder(explicit=None, holding: Optional[str] = None) -> Path:
    """Folder of the shared test models (bunny, dragon) used by the reports and benchmarks.

    ``explicit`` (a ``--meshes`` argument) when given, else ``$DFTC_MESH_DIR``, else
    ``../shared/meshes`` beside the repository. With ``holding`` (what the caller needs
    there, for the message), a missing folder raises :class:`DftcError`.
    """
    if explicit:
        folder = Path(explicit)
    elif os.environ.get('DFTC_MESH_DIR'):
        folder = Path(os.environ['DFTC_MESH_DIR'])
    else:
        folder = Path(__file__).resolve().parents[4] / 'shared' / 'meshes'
    if holding is not None and not folder.is_dir():
        raise DftcError(f'{folder}: model folder not found; pass --meshes DIR or set '
                        f'DFTC_MESH_DIR to a folder holding {holding}')
    return folder
