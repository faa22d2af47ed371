"""The sphere tree of a mesh file on its own, in the file's coordinates and units.

What ``dftc tree`` runs (the toolkit's main job): load any mesh (no metre-range check),
build the tree on a copy normalised to a unit extent around its box centre (the builder's
tolerances are relative, so this is only for numerical comfort), map the spheres back to the
file's coordinates, and measure the fit the toolkit's way: per level the worst and mean error
with the model scaled to largest extent 2000 (42 samples per sphere) and the fraction of the
surface left uncovered (dense surface samples independent of the builder's).
"""

from dataclasses import dataclass
import time
from typing import Callable, List, Optional

from dftc_ros.core.mesh.mesh_io import DenseMesh
from dftc_ros.core.spheretree import build as tree_build
from dftc_ros.core.spheretree.coverage import coverage
from dftc_ros.core.spheretree.fit_error import evaluate_levels
from dftc_ros.core.spheretree.layout import SphereTree
from dftc_ros.core.spheretree.sampling import sample_surface
from dftc_ros.core.spheretree.sph_format import SphFile, tree_to_sph
import numpy as np

#: Surface points of the coverage check (plus the mesh vertices).
COVERAGE_SAMPLES = 60000
#: Radius margin, fraction of the extent, for the round-off of mapping back to file units.
ROUND_OFF = 1e-9


@dataclass
class LevelFit:
    """One level's fit: spheres, worst / mean error (toolkit units), uncovered fraction."""

    level: int
    spheres: int
    budget: int
    worst: float
    mean: float
    uncovered: float


@dataclass
class StandaloneTree:
    """A tree in the mesh's own units with its fit report and timings (seconds)."""

    tree: SphereTree
    fits: List[LevelFit]
    compile_s: float
    build_s: float
    evaluate_s: float
    info: dict

    def to_sph(self, branch: int) -> SphFile:
        """Return the tree in the ``.sph`` slot layout, our evaluation as the trailer."""
        return tree_to_sph(self.tree, branch, evaluation_text(self.fits))


_WARM = {}


def warm_up(method: str = 'medial') -> float:
    """Compile (or load from numba's cache) every kernel a build uses; return the seconds.

    Builds the tree of a small sphere with the same array types as a real build, so the
    real build runs no compiler. Only the first call per process costs anything.
    """
    if method in _WARM:
        return 0.0
    from dftc_ros.core.mesh.mesh_io import load_shape

    start = time.perf_counter()
    shape = load_shape('sphere')
    params = tree_build.TreeParams(depth=2, surface_samples=600, medial_samples=200,
                                   adaptive_rounds=1, distance_grid_cells=32)
    tree_build.build_sphere_tree_with_info(shape.vertices, shape.faces, shape.vertices,
                                           params, method)
    evaluate_levels(shape.vertices, shape.faces, np.zeros((1, 3)), np.ones(1),
                    np.array([0, 1]), volume_cells=4)
    coverage(shape.vertices, np.zeros((1, 3)), np.ones(1))
    _WARM[method] = time.perf_counter() - start
    return _WARM[method]


def evaluation_text(fits: List[LevelFit]) -> str:
    """Our evaluation in the layout of the toolkit's ``.sph`` trailer."""
    lines = ['Evaluation (dftc_ros, 42 samples per sphere, model scaled to extent 2000) :']
    for fit in fits:
        lines += [f'\tLevel {fit.level}', f'\t\tNum\t: {fit.spheres}',
                  f'\t\tWorst\t: {fit.worst:.3f}', f'\t\tMean\t: {fit.mean:.3f}',
                  f'\t\tUncovered\t: {100.0 * fit.uncovered:.4f} %']
    return '\n'.join(lines)


def fit_report(dense: DenseMesh, tree: SphereTree, budgets) -> List[LevelFit]:
    """Per level: spheres, budget, worst / mean error (toolkit units), uncovered fraction."""
    rows = evaluate_levels(dense.vertices, dense.faces, tree.rest_centers, tree.rest_radii,
                           tree.level_offsets, volume_cells=4)
    points, _ = sample_surface(dense.vertices, dense.faces, COVERAGE_SAMPLES, 1, seed=9173)
    fits = []
    for level, row in enumerate(rows):
        a, b = int(tree.level_offsets[level]), int(tree.level_offsets[level + 1])
        gap = coverage(points, tree.rest_centers[a:b], tree.rest_radii[a:b])
        fits.append(LevelFit(level, b - a, 1 if level == 0 else int(budgets[level - 1]),
                             row['worst_error'], row['mean_error'], gap.outside_fraction))
    return fits


def build_standalone(dense: DenseMesh, params: tree_build.TreeParams = tree_build.TreeParams(),
                     method: str = 'medial',
                     progress: Optional[Callable[[float, str], None]] = None) -> StandaloneTree:
    """Build, map back to the mesh's coordinates and evaluate the tree of ``dense``.

    dense: a validated surface in any unit (``load_mesh(..., check_extent=False)``).
    """
    compile_s = warm_up(method)
    lo, hi = dense.vertices.min(axis=0), dense.vertices.max(axis=0)
    middle = 0.5 * (lo + hi)
    extent = float((hi - lo).max())
    unit = (dense.vertices - middle) / extent
    start = time.perf_counter()
    tree, info = tree_build.build_sphere_tree_with_info(unit, dense.faces, unit, params,
                                                        method, dense.source, progress)
    build_s = time.perf_counter() - start
    # back to file units; the radii grow by a round-off margin (1e-9 of the extent) so a
    # surface point the certified sphere held exactly is still held after the mapping
    tree = tree._replace(rest_centers=tree.rest_centers * extent + middle,
                         rest_radii=tree.rest_radii * extent + ROUND_OFF * extent,
                         assoc_rest_distance=tree.assoc_rest_distance * extent)
    if progress is not None:
        progress(0.99, 'evaluating the fit')
    start = time.perf_counter()
    fits = fit_report(dense, tree, params.budgets())
    return StandaloneTree(tree, fits, compile_s, build_s, time.perf_counter() - start, info)
