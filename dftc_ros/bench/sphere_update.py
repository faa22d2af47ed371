"""``dftc bench sphere-update``: cost of updating a whole sphere tree from the coarse mesh.

Measured side by side in one run, on the same tree and the same deformed coarse positions:
the paper's heuristic (Sec. 4.4; affine weights), the conservative variant, and for scale
the dense steering that the sphere update avoids (rigid links) and an exact refit from the
steered dense vertices (every sphere re-wrapped around the dense vertices it held at rest).
Prints medians (microseconds) and ratios. The tree is the shared bunny-5000's (built by
our medial builder, or read with ``--tree FILE.sph``), else a procedural blob's.
"""

import os

from dftc_ros.bench.timing import median_time
from dftc_ros.core.coarse.coarse import build_coarse_model, CoarseParams
from dftc_ros.core.coarse.steering import bind_rigid_links, steer_dense
from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape, shared_mesh_folder
from dftc_ros.core.spheretree import sph_format
from dftc_ros.core.spheretree.associate import associate
from dftc_ros.core.spheretree.build import build_sphere_tree, TreeParams
from dftc_ros.core.spheretree.update import (bind_conservative, bind_heuristic,
                                             update_conservative_kernel, update_heuristic_kernel)
from numba import njit
import numpy as np

DESCRIPTION = 'Sphere-tree update from the coarse mesh: heuristic, conservative, dense refit.'


def add_arguments(parser) -> None:
    parser.add_argument('--mesh', default=None,
                        help='dense mesh (default: $DFTC_MESH_DIR or ../shared/meshes '
                             'bunny-5000.obj, else a procedural blob)')
    parser.add_argument('--tree', default=None, help='use this .sph tree instead of building')
    parser.add_argument('--repeats', type=int, default=300, help='timed runs per kernel')


def _default_mesh():
    path = shared_mesh_folder() / 'bunny-5000.obj'
    return load_mesh(path) if path.is_file() else load_shape('blob', radius=0.08)


@njit(cache=True, nogil=True)
def refit_from_dense(start, vertex, dense, centers, radii):
    """Exact refit: centre = mean of the sphere's rest dense vertices, radius = farthest."""
    for s in range(start.shape[0] - 1):
        cx = cy = cz = 0.0
        n = start[s + 1] - start[s]
        for k in range(start[s], start[s + 1]):
            p = vertex[k]
            cx += dense[p, 0]
            cy += dense[p, 1]
            cz += dense[p, 2]
        cx /= max(n, 1)
        cy /= max(n, 1)
        cz /= max(n, 1)
        r2 = 0.0
        for k in range(start[s], start[s + 1]):
            p = vertex[k]
            r2 = max(r2, (dense[p, 0] - cx) ** 2 + (dense[p, 1] - cy) ** 2
                     + (dense[p, 2] - cz) ** 2)
        centers[s, 0] = cx
        centers[s, 1] = cy
        centers[s, 2] = cz
        radii[s] = np.sqrt(r2)


def run(args) -> int:
    dense = load_mesh(args.mesh) if args.mesh else _default_mesh()
    model = build_coarse_model(dense, CoarseParams())
    coarse = np.ascontiguousarray(model.vertices, dtype=np.float64)
    if args.tree:
        tree = sph_format.sph_to_tree(sph_format.read_sph(args.tree))
        tree = associate(tree, coarse, TreeParams().vertices_per_sphere)
    else:
        tree = build_sphere_tree(dense.vertices, dense.faces, coarse, TreeParams(),
                                 source=dense.source)
    links = bind_rigid_links(dense.vertices, coarse, model.surface_vertices)
    heuristic = bind_heuristic(tree, coarse, 'affine')
    conservative = bind_conservative(tree, dense.vertices, dense.faces, coarse,
                                     model.surface_vertices, links)
    # dense vertices each sphere holds at rest (for the exact refit)
    held = [np.flatnonzero(np.linalg.norm(dense.vertices - c, axis=1) <= r)
            for c, r in zip(tree.rest_centers, tree.rest_radii)]
    held = [h if h.size else np.array([int(np.argmin(np.linalg.norm(dense.vertices - c,
                                                                    axis=1)))])
            for h, c in zip(held, tree.rest_centers)]
    start = np.concatenate([[0], np.cumsum([h.size for h in held])]).astype(np.int64)
    vertex = np.concatenate(held).astype(np.int64)
    rng = np.random.default_rng(0)
    moved = np.ascontiguousarray(coarse + 0.01 * np.ptp(coarse) * rng.standard_normal(
        coarse.shape))
    s = tree.sphere_count
    centers, radii = np.empty((s, 3)), np.empty(s)
    steered = np.empty_like(dense.vertices)
    results = {
        'heuristic update': 1e6 * median_time(
            lambda: update_heuristic_kernel(heuristic, moved, centers, radii), args.repeats),
        'conservative update': 1e6 * median_time(
            lambda: update_conservative_kernel(conservative, moved, centers, radii),
            args.repeats),
        'dense steering (rigid links)': 1e6 * median_time(
            lambda: steer_dense(links, moved, steered), args.repeats),
        'exact refit from dense': 1e6 * median_time(
            lambda: refit_from_dense(start, vertex, steered, centers, radii), args.repeats),
    }
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'{dense.source}: {s} spheres, {tree.depth} levels below the root, '
          f'{coarse.shape[0]} coarse vertices, {dense.vertices.shape[0]} dense vertices, '
          f'{int(np.diff(heuristic.assoc_start).sum())} associations, '
          f'{conservative.support_vertex.shape[0]} conservative support entries; '
          f'load average {load:.2f}')
    base = results['heuristic update']
    for name, value in results.items():
        print(f'{name:32s} median {value:9.1f} us   x{value / base:6.2f} of the heuristic')
    steer_and_refit = results['dense steering (rigid links)'] + results['exact refit from dense']
    print(f'{"steering + exact refit":32s} median {steer_and_refit:9.1f} us   '
          f'x{steer_and_refit / base:6.2f} of the heuristic')
    return 0
