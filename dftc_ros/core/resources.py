"""How big every build of a scene will be, judged before any work starts (issue 11 D2).

:func:`estimate_object` turns an object's scene entry into the sizes of what preparing it
makes (dense vertices and faces, coarse tetrahedra, spheres) and the memory the largest of
its preparation stages needs, from the entry alone (procedural shapes exactly, mesh files by
their size on disk). :func:`resource_problems` compares every object with the scene's
``limits`` section; :func:`dftc_ros.core.scene.scene_from_mapping` refuses a scene that
breaks one, naming the object, the estimate and the limit, so ``dftc prepare``, the demo and
both nodes stop before spending minutes and gigabytes on a typo.
"""

from dataclasses import dataclass, fields
import math
import os
from typing import List, Optional, Tuple

#: Bytes per dense vertex a mesh file needs at least (binary STL: 50 bytes per triangle
#: and about two triangles per vertex; text formats take more), for the estimate.
MESH_BYTES_PER_VERTEX = 25.0
#: Tetrahedra per coarse surface triangle (TetGen with quality bounds, measured on the shipped
#: and test scenes: 1.3 .. 2.2), rounded up.
TETS_PER_SURFACE_FACE = 3.0


@dataclass(frozen=True)
class ResourceLimits:
    """Largest builds a scene may ask for (its ``limits`` section); see the module docstring.

    max_dense_vertices / max_tets / max_spheres: per object. max_memory_mb: estimated peak
    memory of one object's preparation, MiB.
    """

    max_dense_vertices: int = 2_000_000
    max_tets: int = 200_000
    max_spheres: int = 100_000
    max_memory_mb: float = 2048.0


#: Ranges of the ``limits`` keys: (low, high, integer).
LIMIT_RANGES = {'max_dense_vertices': (4, 1e9, True), 'max_tets': (1, 1e9, True),
                'max_spheres': (1, 1e9, True), 'max_memory_mb': (1.0, 1e7, False)}


@dataclass(frozen=True)
class BuildEstimate:
    """Estimated sizes of one object's preparation (see :func:`estimate_object`)."""

    dense_vertices: int
    dense_faces: int
    tets: int
    spheres: int
    memory_mb: float
    basis: str

    def describe(self) -> str:
        """Return the estimate as one line for messages."""
        return (f'about {self.dense_vertices} dense vertices, {self.dense_faces} faces, '
                f'{self.tets} tets, {self.spheres} spheres, {self.memory_mb:.0f} MiB '
                f'({self.basis})')


def _spheres(tree: dict) -> int:
    from dftc_ros.core.spheretree.build import TreeParams

    defaults = TreeParams()
    branching = int(tree.get('branching', defaults.branching))
    depth = int(tree.get('depth', defaults.depth))
    levels = tuple(tree.get('level_spheres', ()) or ())
    total, width = 1, 1
    for level in range(1, depth + 1):
        width = int(levels[level - 1]) if level <= len(levels) else width * branching
        total += width
    return total


def estimate_object(spec) -> BuildEstimate:
    """Return the estimated sizes of preparing one ObjectSpec (nothing is built)."""
    from dftc_ros.core.mesh.shapes import surface_size
    from dftc_ros.core.spheretree.build import TreeParams

    if spec.shape is not None:
        params = {k: v for k, v in spec.shape.items() if k != 'type'}
        vertices, faces = surface_size(spec.shape['type'], params)
        basis = f'procedural {spec.shape["type"]}'
    else:
        size = os.path.getsize(spec.mesh) if os.path.isfile(spec.mesh) else 0
        vertices = int(size / MESH_BYTES_PER_VERTEX)
        faces = 2 * vertices
        basis = (f'mesh file of {size / 2 ** 20:.1f} MiB' if size else
                 'mesh file not found yet: dense size unknown')
    target = int(spec.coarse.target_faces)
    surface = min(target, faces) if faces else target
    tets = int(math.ceil(TETS_PER_SURFACE_FACE * surface))
    tree = dict(spec.sphere_tree or {})
    defaults = TreeParams()
    spheres = _spheres(tree)
    cells = int(tree.get('distance_grid_cells', defaults.distance_grid_cells))
    samples = int(tree.get('surface_samples', defaults.surface_samples)) + int(
        tree.get('medial_samples', defaults.medial_samples))
    memory = (vertices * 24 * 12 + faces * 24 * 8  # dense arrays, trees and their copies
              + tets * 1600  # per-tet FEM matrices and the coarse model
              + (1.15 * cells) ** 3 * 8 * 1.5  # the tree builder's padded float64 grid
              + samples * 24 * 16 + spheres * 200)
    return BuildEstimate(vertices, faces, tets, spheres, memory / 2 ** 20, basis)


def resource_problems(objects, limits: ResourceLimits) -> List[Tuple[int, str, str, str]]:
    """Return (object index, field, problem, expected) for every build beyond ``limits``."""
    problems = []
    for index, spec in enumerate(objects):
        estimate = estimate_object(spec)
        checks = (
            ('shape' if spec.shape is not None else 'mesh', estimate.dense_vertices,
             'max_dense_vertices', 'dense vertices'),
            ('coarse.target_faces', estimate.tets, 'max_tets', 'tets'),
            ('sphere_tree', estimate.spheres, 'max_spheres', 'spheres'),
            ('sphere_tree', estimate.memory_mb, 'max_memory_mb', 'MiB of memory'),
        )
        for where, value, name, what in checks:
            limit = getattr(limits, name)
            if value > limit:
                problems.append((index, where, f'build too large: {estimate.describe()}',
                                 f'at most limits.{name} = {limit:.12g} {what} (raise it in the '
                                 "scene's limits section if this is meant)"))
                break
    return problems


def limit_names() -> Tuple[str, ...]:
    """Return the keys of the ``limits`` section."""
    return tuple(f.name for f in fields(ResourceLimits))


def first_problem(objects, limits: ResourceLimits) -> Optional[Tuple[int, str, str, str]]:
    """Return the first of :func:`resource_problems`, or None."""
    problems = resource_problems(objects, limits)
    return problems[0] if problems else None
