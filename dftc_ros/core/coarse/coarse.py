"""Coarse model of an object: a lattice of cube cells (default) or a TetGen tetrahedralization.

``CoarseParams.method`` picks the construction per object:

* ``'lattice'`` (default, :mod:`dftc_ros.core.coarse.lattice`): cube cells covering the dense
  solid (``cells`` along its longest side, or a size from ``target_faces``), five tets each,
  boundary vertices moved onto the dense surface while the tets stay well shaped. Worst radius
  ratio >= 0.3 for every closed mesh; thin parts survive as one layer of cells. The
  lattice's volume differs from the dense volume (cells partly outside the surface), so
  :attr:`CoarseModel.density_scale` = dense volume / lattice volume scales the material
  density: the body's mass is rho x (dense volume). Stiffness is not scaled.
* ``'tetgen'``: the paper's pipeline below. TetGen keeps the simplified surface and leaves
  slivers on thin features; when its tets fail the quality check, the model falls back to the
  lattice and says so in :attr:`CoarseModel.notes` (the defect is in the tets we generated,
  not in the user's mesh).

TetGen pipeline (paper Sec. 5: Garland & Heckbert simplification, then a tetrahedral mesher):

1. ``fast_simplification`` (quadric error metrics) reduces the dense surface to about
   ``target_faces`` triangles; a result that is not a valid closed surface is retried at a
   gentler setting.
2. ``tetgen`` fills that surface with tetrahedra, keeping the surface exactly (``-Y``: no
   Steiner points on the boundary) and adding interior points for quality.
3. With the boundary fixed, the mesher leaves flat "cap" slivers whose four corners are all on
   the surface and two of whose faces are surface triangles. Removing such a cap flips one
   surface edge and removes a negligible volume; it is done while it keeps the surface closed
   and manifold, and the count is reported.
4. Every tetrahedron must have positive volume and a radius ratio of at least
   ``min_radius_ratio``; the boundary of the tet mesh must be a closed surface over exactly the
   coarse surface vertices.

Vertex numbering: coarse surface vertices come first (``0 .. K-1``), interior Steiner points
after, so :attr:`CoarseModel.surface_vertices` is ``arange(K)``.
"""

from dataclasses import asdict, dataclass, field, replace
from typing import Tuple

from dftc_ros.core.errors import MeshError, ParameterRangeError, PreparationError
from dftc_ros.core.mesh.mesh_io import DenseMesh, signed_volume, validate_surface
import numpy as np

#: Default size of the simplified surface (triangles): ~400 surface vertices, ~1500 tets.
DEFAULT_TARGET_FACES = 800
#: Coarse constructions, the default first.
METHODS = ('lattice', 'tetgen')


@dataclass(frozen=True)
class CoarseParams:
    """How the coarse tetrahedral model is built.

    method: 'lattice' (default) or 'tetgen' (see the module doc).
    cells: lattice cells along the longest side of the bounding box (2..100; lattice only);
    0 (default) derives the cell size from ``target_faces``: about target_faces / 4 boundary
    vertices, so about as many vertices in all as the TetGen model of target_faces triangles
    (:func:`lattice_cells_for`).
    target_faces: triangles of the simplified surface (>= 20; tetgen), or the lattice's
    resolution when ``cells`` is 0.
    snap: move the lattice's boundary vertices onto the dense surface (lattice only).
    aggressiveness: fast_simplification's ``agg`` (1..10; lower keeps better triangles).
    max_radius_edge: TetGen's radius-edge quality bound (>= 1.1).
    min_dihedral_deg: TetGen's dihedral angle target, degrees (0..25).
    min_radius_ratio: refuse a mesh whose worst tet has 3*inradius/circumradius below this
    (tetgen falls back to the lattice instead; the lattice always meets it).
    """

    method: str = 'lattice'
    cells: int = 0
    snap: bool = True
    target_faces: int = DEFAULT_TARGET_FACES
    aggressiveness: int = 3
    max_radius_edge: float = 1.5
    min_dihedral_deg: float = 15.0
    min_radius_ratio: float = 1e-3

    def __post_init__(self):
        if self.method not in METHODS:
            raise ParameterRangeError('method', self.method,
                                      'one of ' + ', '.join(repr(m) for m in METHODS))
        if self.cells == 1:
            raise ParameterRangeError('cells', self.cells, '0 (from target_faces) or 2..100')
        if not isinstance(self.snap, bool):
            raise ParameterRangeError('snap', self.snap, 'true or false')
        checks = (
            ('cells', self.cells, 0, 100),
            ('target_faces', self.target_faces, 20, 200000),
            ('aggressiveness', self.aggressiveness, 1, 10),
            ('max_radius_edge', self.max_radius_edge, 1.1, 10.0),
            ('min_dihedral_deg', self.min_dihedral_deg, 0.0, 25.0),
            ('min_radius_ratio', self.min_radius_ratio, 0.0, 0.5),
        )
        for name, value, low, high in checks:
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not low <= value <= high:
                raise ParameterRangeError(name, value, f'a number in [{low}, {high}]')

    def cache_key(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class CoarseModel:
    """A coarse tetrahedral model of one object, in the dense mesh's frame.

    vertices: (M, 3) float64, metres. tets: (T, 4) int64, positively oriented
    ((b-a) . ((c-a) x (d-a)) > 0). surface_vertices: (K,) int64 = arange(K).
    surface_faces: (G, 3) int64, outward, the tet mesh's boundary.
    min_radius_ratio / min_dihedral_deg: worst element quality.
    notes: what the builder did (retries, caps removed, lattice size, fallback).
    density_scale: factor on the material density so that the body's mass is
    density x (dense mesh volume) (1 for tetgen models, whose volume is the simplified
    surface's).
    """

    vertices: np.ndarray
    tets: np.ndarray
    surface_vertices: np.ndarray
    surface_faces: np.ndarray
    min_radius_ratio: float
    min_dihedral_deg: float
    notes: Tuple[str, ...] = field(default=())
    density_scale: float = 1.0


def coarse_quality(model: CoarseModel) -> dict:
    """Return {'coarse_vertices', 'tets', 'min_radius_ratio'} of a model (report columns)."""
    return {'coarse_vertices': int(model.vertices.shape[0]), 'tets': int(model.tets.shape[0]),
            'min_radius_ratio': float(model.min_radius_ratio)}


def tet_signed_volumes(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """(T,) signed volumes, cubic metres: (b-a) . ((c-a) x (d-a)) / 6."""
    p = vertices[tets]
    return np.einsum('ij,ij->i', p[:, 1] - p[:, 0],
                     np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0])) / 6.0


def tet_radius_ratio(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """(T,) 3 * inradius / circumradius: 1 for a regular tet, -> 0 for slivers and needles."""
    p = vertices[tets]
    a, b, c, d = p[:, 0], p[:, 1], p[:, 2], p[:, 3]
    volume = np.abs(np.einsum('ij,ij->i', b - a, np.cross(c - a, d - a))) / 6.0

    def area(x, y, z):
        return 0.5 * np.linalg.norm(np.cross(y - x, z - x), axis=1)

    surface = area(b, c, d) + area(a, c, d) + area(a, b, d) + area(a, b, c)
    inradius = 3.0 * volume / np.maximum(surface, 1e-300)
    edges = np.stack([b - a, c - a, d - a], axis=1)
    rhs = 0.5 * np.stack([np.sum(e * e, axis=1) for e in (b - a, c - a, d - a)], axis=1)
    with np.errstate(all='ignore'):
        det = np.linalg.det(edges)
        safe = np.abs(det) > 1e-300
        centre = np.zeros_like(a)
        if safe.any():
            centre[safe] = np.linalg.solve(edges[safe], rhs[safe][..., None])[..., 0]
        circumradius = np.where(safe, np.linalg.norm(centre, axis=1), np.inf)
    return 3.0 * inradius / circumradius


def tet_min_dihedral_deg(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """(T,) smallest dihedral angle of each tet, degrees."""
    p = vertices[tets]
    smallest = np.full(tets.shape[0], 180.0)
    for i, j, k, m in ((0, 1, 2, 3), (0, 2, 1, 3), (0, 3, 1, 2),
                       (1, 2, 0, 3), (1, 3, 0, 2), (2, 3, 0, 1)):
        axis = p[:, j] - p[:, i]
        axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-300)
        u = p[:, k] - p[:, i]
        w = p[:, m] - p[:, i]
        u -= np.sum(u * axis, axis=1)[:, None] * axis
        w -= np.sum(w * axis, axis=1)[:, None] * axis
        cosine = np.sum(u * w, axis=1) / np.maximum(
            np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1), 1e-300)
        smallest = np.minimum(smallest, np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))
    return smallest


# Faces of tet (a, b, c, d) wound outward for a positively oriented tet.
_TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])


def boundary_faces(tets: np.ndarray) -> np.ndarray:
    """(G, 3) outward faces used by exactly one tet of a positively oriented tet mesh."""
    faces = tets[:, _TET_FACES].reshape(-1, 3)
    keys = np.sort(faces, axis=1)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    return faces[counts[inverse.reshape(-1)] == 1]


def _drop_zero_area_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Remove triangles with a repeated corner or (numerically) zero area.

    Quadric simplification of flat regions can leave such slivers; removing them is only
    accepted if the result then passes the full surface validation.
    """
    tri = vertices[faces]
    twice_area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    scale = float(np.ptp(vertices, axis=0).max())
    repeated = ((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
                | (faces[:, 0] == faces[:, 2]))
    return faces[~repeated & (twice_area > 1e-10 * scale * scale)]


def simplify_surface(dense: DenseMesh, params: CoarseParams):
    """QEM-simplify ``dense`` to about ``params.target_faces`` triangles, validated.

    Returns (vertices (K, 3), faces (G, 3), notes). Retries with a larger target and a gentler
    aggressiveness when the simplifier breaks the surface.
    """
    import fast_simplification

    notes = []
    if dense.faces.shape[0] <= params.target_faces:
        notes.append(f'dense surface has {dense.faces.shape[0]} <= {params.target_faces} '
                     'triangles: used as the coarse surface unchanged')
        return dense.vertices.copy(), dense.faces.copy(), notes
    last_error = None
    factors = (1.0, 0.9, 1.1, 0.8, 1.25, 0.7, 1.4)
    for agg in (params.aggressiveness, max(1, params.aggressiveness - 2)):
        for factor in factors:
            target = max(20, int(round(params.target_faces * factor)))
            if target >= dense.faces.shape[0]:
                continue
            vertices, faces = fast_simplification.simplify(
                dense.vertices, dense.faces, target_count=target, agg=agg)
            faces = _drop_zero_area_faces(vertices, faces)
            try:
                surface = validate_surface(vertices, faces, f'{dense.source} (simplified)',
                                           repair=True)
            except MeshError as error:
                last_error = error
                notes.append(f'simplification to {target} triangles (agg {agg}) gave an '
                             f'invalid surface ({error.defect}); retrying')
                continue
            return surface.vertices, surface.faces, notes
    raise PreparationError(dense.source, 'simplification',
                           f'no valid simplified surface after retries: {last_error}')


def _remove_cap_slivers(vertices, tets, surface_count, threshold):
    """Remove surface-cap slivers (two boundary faces, four surface corners) below threshold."""
    removed = 0
    for _ in range(20):
        quality = tet_radius_ratio(vertices, tets)
        candidates = np.flatnonzero((quality < threshold) & np.all(tets < surface_count, axis=1))
        if candidates.size == 0:
            break
        faces = tets[:, _TET_FACES].reshape(-1, 3)
        keys = np.sort(faces, axis=1)
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        on_boundary = (counts[inverse.reshape(-1)] == 1).reshape(-1, 4)
        keep = np.ones(tets.shape[0], dtype=bool)
        touched = set()
        for t in candidates[np.argsort(quality[candidates])]:
            if on_boundary[t].sum() != 2:
                continue
            corners = tuple(int(v) for v in tets[t])
            if touched.intersection(corners):
                continue  # re-evaluate neighbours of a removed cap in the next round
            keep[t] = False
            touched.update(corners)
        trial = tets[keep]
        if trial.shape[0] == tets.shape[0]:
            break
        boundary = boundary_faces(trial)
        edges = np.sort(boundary[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        _, edge_counts = np.unique(edges, axis=0, return_counts=True)
        used = np.unique(boundary)
        if np.any(edge_counts != 2) or used.shape[0] != surface_count:
            break  # this round would break the surface: stop before it
        removed += tets.shape[0] - trial.shape[0]
        tets = trial
    return tets, removed


def tetrahedralize(vertices: np.ndarray, faces: np.ndarray, params: CoarseParams, source: str):
    """Fill a closed surface with tets keeping the surface; returns (nodes, tets, notes)."""
    import tetgen

    notes = []
    try:
        nodes, tets = tetgen.TetGen(vertices, faces).tetrahedralize(
            order=1, quality=True, nobisect=True, minratio=params.max_radius_edge,
            mindihedral=params.min_dihedral_deg, optmaxdihedral=160.0,
            opt_iterations=10)[:2]
    except Exception as error:  # tetgen raises RuntimeError and others
        raise PreparationError(source, 'tetrahedralization', f'TetGen failed: {error}') from None
    nodes = np.asarray(nodes, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    count = vertices.shape[0]
    if nodes.shape[0] < count or not np.allclose(nodes[:count], vertices, rtol=0, atol=1e-12):
        raise PreparationError(source, 'tetrahedralization',
                               'TetGen changed the surface vertices despite -Y')
    volumes = tet_signed_volumes(nodes, tets)
    if np.all(volumes < 0):
        tets = tets[:, [0, 2, 1, 3]]
    tets, removed = _remove_cap_slivers(nodes, tets, count, threshold=0.05)
    if removed:
        notes.append(f'removed {removed} flat surface-cap slivers (surface edge flips)')
    used = np.zeros(nodes.shape[0], dtype=bool)
    used[tets.reshape(-1)] = True
    if not used.all():
        interior_unused = np.flatnonzero(~used)
        if interior_unused.min() < count:
            raise PreparationError(source, 'tetrahedralization',
                                   'a surface vertex belongs to no tetrahedron')
        remap = np.cumsum(used) - 1
        nodes = nodes[used]
        tets = remap[tets]
        notes.append(f'dropped {interior_unused.shape[0]} unused Steiner points')
    return nodes, tets, notes


def check_tet_mesh(nodes, tets, surface_count, params: CoarseParams, source: str):
    """Raise PreparationError unless the tet mesh is valid; return (surface faces, q, dihedral)."""
    volumes = tet_signed_volumes(nodes, tets)
    scale = float(np.ptp(nodes, axis=0).max())
    if np.any(volumes <= 1e-15 * scale ** 3):
        bad = int(np.flatnonzero(volumes <= 1e-15 * scale ** 3)[0])
        raise PreparationError(source, 'tet check', f'tetrahedron {bad} has non-positive '
                               f'volume {volumes[bad]:.3g} m^3')
    quality = tet_radius_ratio(nodes, tets)
    worst = int(np.argmin(quality))
    if quality[worst] < params.min_radius_ratio:
        raise PreparationError(source, 'tet check', f'tetrahedron {worst} has radius ratio '
                               f'{quality[worst]:.2e} < coarse.min_radius_ratio '
                               f'{params.min_radius_ratio:.2e}',)
    surface_faces = boundary_faces(tets)
    on_surface = np.unique(surface_faces)
    if not np.array_equal(on_surface, np.arange(surface_count)):
        raise PreparationError(source, 'tet check', 'the tet mesh boundary is not exactly the '
                               'coarse surface vertices')
    edges = np.sort(surface_faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, edge_counts = np.unique(edges, axis=0, return_counts=True)
    if np.any(edge_counts != 2):
        raise PreparationError(source, 'tet check', 'the tet mesh boundary is not a closed '
                               'manifold surface')
    if signed_volume(nodes, surface_faces) <= 0:
        raise PreparationError(source, 'tet check', 'boundary faces are not outward')
    dihedral = float(tet_min_dihedral_deg(nodes, tets).min())
    return surface_faces, float(quality[worst]), dihedral


def _model(nodes, tets, count, params, source, notes, density_scale=1.0) -> CoarseModel:
    boundary, quality, dihedral = check_tet_mesh(nodes, tets, count, params, source)
    return CoarseModel(
        vertices=np.ascontiguousarray(nodes),
        tets=np.ascontiguousarray(tets, dtype=np.int64),
        surface_vertices=np.arange(count, dtype=np.int64),
        surface_faces=np.ascontiguousarray(boundary),
        min_radius_ratio=quality,
        min_dihedral_deg=dihedral,
        notes=tuple(notes),
        density_scale=density_scale,
    )


def lattice_cells_for(dense: DenseMesh, params: CoarseParams) -> int:
    """Return the lattice cells along the longest side: ``params.cells``, or from target_faces.

    Cell edge h = sqrt(dense area / (target_faces / 4)), so the lattice's surface has about
    target_faces / 4 vertices (measured: about 0.6 target_faces vertices in all, like TetGen's
    model); clipped to 2..100 cells.
    """
    if params.cells:
        return int(params.cells)
    tri = dense.vertices[dense.faces]
    area = 0.5 * float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                      axis=1).sum())
    h = np.sqrt(area / (0.25 * params.target_faces))
    return int(np.clip(round(float(np.ptp(dense.vertices, axis=0).max()) / h), 2, 100))


def build_lattice(dense: DenseMesh, params: CoarseParams, notes=()) -> CoarseModel:
    """Build the lattice coarse model of ``dense`` (see :mod:`lattice`)."""
    from dftc_ros.core.coarse.lattice import build_lattice_model

    nodes, tets, count, lattice_notes = build_lattice_model(
        dense.vertices, dense.faces, lattice_cells_for(dense, params), params.snap,
        dense.source, params.min_radius_ratio)
    volume = float(tet_signed_volumes(nodes, tets).sum())
    scale = float(dense.volume()) / volume
    lattice_notes.append(f'lattice volume {volume:.3g} m^3 = {1.0 / scale:.3f} x the dense '
                         f'volume: density scaled by {scale:.3f} to keep the mass')
    return _model(nodes, tets, count, params, dense.source, list(notes) + lattice_notes, scale)


def build_tetgen(dense: DenseMesh, params: CoarseParams) -> CoarseModel:
    """Simplify ``dense`` and tetrahedralize it with TetGen; raise PreparationError if bad."""
    surface_vertices, surface_faces, notes = simplify_surface(dense, params)
    nodes, tets, tet_notes = tetrahedralize(surface_vertices, surface_faces, params,
                                            dense.source)
    return _model(nodes, tets, surface_vertices.shape[0], params, dense.source,
                  notes + tet_notes)


def build_coarse_model(dense: DenseMesh, params: CoarseParams = CoarseParams()) -> CoarseModel:
    """Build the coarse model ``params.method`` asks for; see the module docstring.

    A TetGen model that fails the tet check (slivers) or a TetGen failure falls back to the
    lattice with a note naming the defect: no valid closed mesh is refused for tets we made.
    """
    if params.method == 'lattice':
        return build_lattice(dense, params)
    try:
        return build_tetgen(dense, params)
    except PreparationError as error:
        if error.stage not in ('simplification', 'tet check', 'tetrahedralization'):
            raise
        note = (f'TetGen model refused ({error.defect}): the defect is in the tets we '
                'generated, not in the mesh; used the lattice model instead (set '
                'coarse.method: lattice to choose it, or coarse.cells for its size)')
        return build_lattice(dense, replace(params, method='lattice'), [note])
