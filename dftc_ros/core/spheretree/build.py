"""Build an object's sphere tree: the entry point the preparation stage calls.

``build_sphere_tree(vertices, faces, coarse_rest_vertices, params, method)`` samples the dense
surface, builds the levels (adaptive medial axis, :mod:`medial`, or a baseline,
:mod:`baselines`), certifies that every level covers the *whole* dense surface (not only the
samples, :mod:`cover`), associates each sphere with its nearest coarse vertices
(:mod:`associate`) and returns the flat :class:`~dftc_ros.core.spheretree.layout.SphereTree`.
Geometry is in metres, in the object's rest frame.
"""

from dataclasses import asdict, dataclass, fields
import time
from typing import Dict, Tuple

from dftc_ros.core.errors import MeshError, ParameterRangeError, PreparationError
from dftc_ros.core.spheretree import baselines, medial
from dftc_ros.core.spheretree.associate import associate
from dftc_ros.core.spheretree.cover import certify_cover
from dftc_ros.core.spheretree.distance_field import make_distance_grid
from dftc_ros.core.spheretree.layout import SphereTree, tree_from_levels, validate_tree
from dftc_ros.core.spheretree.mesh_query import build_mesh_query
from dftc_ros.core.spheretree.sampling import face_areas, sample_surface, sphere_directions
import numpy as np

# Bump when a change alters the trees built from the same inputs (cache key of prepare.py).
BUILDER_VERSION = 7  # 7: a split of a level of > 16 spheres tries <= 8000 candidates
# (6, never on main: adaptive rounds took the poles of their new samples only)
# (5: tables grown on demand, Voronoi-vertex signs remembered)
# (4: capped tables of the poles adaptive rounds add)
# (3: Delaunay poles, bounded pattern search -- trees differ in round-off)

METHODS = ('medial', 'octree', 'kmeans')


@dataclass(frozen=True)
class TreeParams:
    """How an object's sphere tree is built.

    branching: most children per sphere (2..16; the toolkit's default 8).
    depth: levels below the root (1..6; default 3).
    vertices_per_sphere: |V_i|, coarse vertices associated with each sphere (1..64).
    surface_samples: cover points spread over the dense surface by area (500..500000).
    min_samples_per_face: cover points every triangle gets at least (0..64).
    level_spheres: spheres allowed per level 1..depth; empty = branching ** level. Each
        must be <= branching x the level above (medial method only).
    reduction: how the medial builder reduces candidates to a level: 'expand' (set cover),
        'merge', 'burst' or 'best' (all three, keep the best).
    medial_samples: surface samples of the first Voronoi diagram (100..200000).
    adaptive_rounds: medial-axis refinements per level where points are hard to cover (0..10).
    error_reduction: the toolkit's erFact: points that no candidate covers within budget /
        error_reduction mark where to refine (1.05..10).
    distance_grid_cells: cells of the builder's distance grid along the largest extent
        (32..512).
    sphere_samples: icosphere subdivisions of the directions the builder samples spheres
        with while refitting (1..3: 42, 162, 642 directions).
    certify_edge: pieces of triangles are refined down to this fraction of the extent when
        proving coverage; smaller gaps are closed by growing a sphere (1e-5..1e-1).
    seed: seed of every random choice (sampling, subsets, k-means).
    """

    branching: int = 8
    depth: int = 3
    vertices_per_sphere: int = 8
    surface_samples: int = 20000
    min_samples_per_face: int = 1
    level_spheres: Tuple[int, ...] = ()
    reduction: str = 'expand'
    medial_samples: int = 4000
    adaptive_rounds: int = 3
    error_reduction: float = 2.0
    distance_grid_cells: int = 128
    sphere_samples: int = 2
    certify_edge: float = 1e-3
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, 'level_spheres', tuple(int(v) for v in self.level_spheres))
        ranges = (
            ('branching', 2, 16), ('depth', 1, 6), ('vertices_per_sphere', 1, 64),
            ('surface_samples', 500, 500000), ('min_samples_per_face', 0, 64),
            ('medial_samples', 100, 200000), ('adaptive_rounds', 0, 10),
            ('error_reduction', 1.05, 10.0), ('distance_grid_cells', 32, 512),
            ('sphere_samples', 1, 3), ('certify_edge', 1e-5, 1e-1), ('seed', 0, 2 ** 31 - 1),
        )
        for name, low, high in ranges:
            value = getattr(self, name)
            kind = 'an integer' if isinstance(low, int) else 'a number'
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or (isinstance(low, int) and not isinstance(value, int)) \
                    or not low <= value <= high:
                raise ParameterRangeError(name, value, f'{kind} in [{low}, {high}]')
        if self.reduction not in medial.REDUCTIONS:
            raise ParameterRangeError('reduction', self.reduction,
                                      'one of ' + ', '.join(medial.REDUCTIONS))
        if self.level_spheres:
            if len(self.level_spheres) != self.depth:
                raise ParameterRangeError('level_spheres', list(self.level_spheres),
                                          f'{self.depth} counts (one per level below the '
                                          'root, as depth says)')
            above = 1
            for level, count in enumerate(self.level_spheres, start=1):
                if not 1 <= count <= above * self.branching:
                    raise ParameterRangeError(f'level_spheres[{level - 1}]', count,
                                              f'a count in [1, {above * self.branching}] '
                                              '(branching x the level above)')
                above = count

    def budgets(self) -> Tuple[int, ...]:
        """Spheres allowed per level 1..depth."""
        if self.level_spheres:
            return self.level_spheres
        return tuple(self.branching ** level for level in range(1, self.depth + 1))

    def cache_key(self) -> Dict:
        """Return a JSON-able, stable description of every parameter (the cache key)."""
        key = asdict(self)
        key['level_spheres'] = list(self.level_spheres)
        return key

    @classmethod
    def field_names(cls):
        return [f.name for f in fields(cls)]


def _check_inputs(vertices, faces, coarse, source):
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    coarse = np.ascontiguousarray(coarse, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or not np.all(np.isfinite(vertices)):
        raise PreparationError(source, 'sphere tree',
                               f'vertices must be finite (N, 3), got {vertices.shape}')
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] < 4:
        raise PreparationError(source, 'sphere tree', f'faces must be (F >= 4, 3), got '
                               f'{faces.shape}')
    if coarse.ndim != 2 or coarse.shape[1] != 3 or coarse.shape[0] < 1 \
            or not np.all(np.isfinite(coarse)):
        raise PreparationError(source, 'sphere tree', f'coarse rest vertices must be finite '
                               f'(M >= 1, 3), got {coarse.shape}')
    return vertices, faces, coarse


def _no_progress(fraction, text):
    return None


def build_levels(vertices: np.ndarray, faces: np.ndarray, params: TreeParams,
                 method: str = 'medial', source: str = 'surface', progress=None):
    """Levels of a tree before certification and associations.

    progress: optional ``progress(fraction, stage text)`` callable (fractions 0 .. 0.9).
    Returns (centers per level, radii per level, parents per level, info dict). info holds
    ``cover_points`` and ``medial_budgets`` (metres, medial only).
    """
    progress = progress or _no_progress
    if method not in METHODS:
        raise ValueError(f'method {method!r}, expected one of {", ".join(METHODS)}')
    progress(0.0, 'sampling the surface')
    points, _ = sample_surface(vertices, faces, params.surface_samples,
                               params.min_samples_per_face, seed=params.seed)
    key = np.random.default_rng(params.seed).random(points.shape[0])
    info = {'cover_points': int(points.shape[0])}
    if method == 'octree':
        if params.branching < 8:
            raise ValueError(f'the octree baseline needs branching >= 8, got '
                             f'{params.branching}')
        lv = baselines.octree_levels(points, key, params.depth)
        return lv.centers, lv.radii, lv.parents, info
    if method == 'kmeans':
        lv = baselines.kmeans_levels(points, key, params.branching, params.depth,
                                     params.seed)
        return lv.centers, lv.radii, lv.parents, info
    progress(0.01, 'mesh query and distance grid')
    q = build_mesh_query(vertices, faces, source)
    extent = float(np.ptp(vertices, axis=0).max())
    spacing = float(np.sqrt(face_areas(vertices, faces).sum() / points.shape[0]))
    grid = make_distance_grid(vertices, params.distance_grid_cells)
    options = medial.MedialOptions(reduction=params.reduction,
                                   initial_samples=params.medial_samples,
                                   adaptive_rounds=params.adaptive_rounds,
                                   error_reduction=params.error_reduction)
    ctx = medial.Context(q, grid, sphere_directions(1), sphere_directions(params.sphere_samples),
                         points, key, spacing, extent, options)
    lv = medial.medial_levels(ctx, params.branching, params.depth, params.budgets(),
                              (vertices, faces, params.certify_edge * extent), progress)
    info['medial_budgets'] = [float(b) for b in lv.budgets]
    return lv.centers, lv.radii, lv.parents, info


def build_sphere_tree_with_info(vertices: np.ndarray, faces: np.ndarray,
                                coarse_rest_vertices: np.ndarray,
                                params: TreeParams = TreeParams(), method: str = 'medial',
                                source: str = 'surface', progress=None):
    """:func:`build_sphere_tree`, also returning a dict of what the build did.

    progress: optional ``progress(fraction, stage text)`` callable.
    info: build_s (seconds), cover_points, per-level ``certify_fixes`` and
    ``certify_growth_m`` (largest radius growth closing a coverage gap, metres).
    """
    progress = progress or _no_progress
    started = time.perf_counter()
    vertices, faces, coarse = _check_inputs(vertices, faces, coarse_rest_vertices, source)
    try:
        centers, radii, parents, info = build_levels(vertices, faces, params, method, source,
                                                     progress)
    except MeshError as error:
        raise PreparationError(source, 'sphere tree', str(error)) from None
    extent = float(np.ptp(vertices, axis=0).max())
    fixes, growth = [], []
    certified = []
    for level, (c, r) in enumerate(zip(centers, radii)):
        progress(0.9 + 0.08 * level / len(centers), f'certifying coverage of level {level}')
        r2, report = certify_cover(vertices, faces, c, r, params.certify_edge * extent)
        certified.append(r2)
        fixes.append(report.fixes)
        growth.append(report.max_growth)
    progress(0.98, 'associating coarse vertices')
    tree = tree_from_levels(centers, certified, parents)
    tree = associate(tree, coarse, params.vertices_per_sphere)
    validate_tree(tree, coarse.shape[0])
    info.update(build_s=time.perf_counter() - started, certify_fixes=fixes,
                certify_growth_m=growth, method=method,
                level_spheres=[int(c.shape[0]) for c in centers])
    return tree, info


def build_sphere_tree(vertices: np.ndarray, faces: np.ndarray,
                      coarse_rest_vertices: np.ndarray, params: TreeParams = TreeParams(),
                      method: str = 'medial', source: str = 'surface') -> SphereTree:
    """Build the sphere tree of a dense surface, associated with its coarse model.

    vertices: (N, 3) float64, metres; faces: (F, 3) int, outward, closed surface;
    coarse_rest_vertices: (M, 3) float64, metres, same frame. method: 'medial' (adaptive
    medial axis), 'octree' or 'kmeans' (baselines). Raises PreparationError naming
    ``source`` on unusable input, ValueError on bad parameters.
    """
    return build_sphere_tree_with_info(vertices, faces, coarse_rest_vertices, params, method,
                                       source)[0]
