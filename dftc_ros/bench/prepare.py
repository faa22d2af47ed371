"""``dftc bench prepare --out DIR``: what preparing an object costs, stage by stage.

For the shared models (bunny / dragon at 1500 and 5000 faces, when the folder is there) and
every procedural shape: seconds to load the dense mesh, build the coarse model and build the
sphere tree (default settings, no cache; wall seconds in the file, CPU seconds printed beside
them), the once-per-process kernel compile or cache load (measured before the first build, so
it is not inside any stage), the leaf level's worst and mean fit error in toolkit units
(model scaled to largest extent 2000, 42 samples per sphere) and the fraction of the surface
the leaves leave uncovered (the upper levels are printed too). Printed beside the target (tree
in <= 10 s of CPU) and, for the shared models, the toolkit's own errors from ``NAME.sph`` (every
level, same evaluation).

Writes ``prepare.csv`` with exactly the columns ``mesh, faces, dense_s, coarse_s, tree_s,
compile_s, leaf_worst, leaf_mean, uncovered``.
"""

import csv
from pathlib import Path
import time

DESCRIPTION = ('Preparation cost per mesh: dense, coarse, tree and compile seconds, leaf '
               'fit error and coverage (prepare.csv).')

COLUMNS = ['mesh', 'faces', 'dense_s', 'coarse_s', 'tree_s', 'compile_s', 'leaf_worst',
           'leaf_mean', 'uncovered']
MODELS = ('bunny-1500', 'bunny-5000', 'dragon-1500', 'dragon-5000')
TARGET_TREE_S = 10.0


def add_arguments(parser) -> None:
    """Add the benchmark's options."""
    parser.add_argument('--out', required=True, help='output folder for prepare.csv')
    parser.add_argument('--meshes', default=None,
                        help='folder of the shared NAME.obj / NAME.sph models (default: '
                             '$DFTC_MESH_DIR, else ../shared/meshes beside the repository; '
                             'skipped when absent)')
    parser.add_argument('--models', default=None,
                        help='comma-separated subset (bunny-5000, shape-blob, ...)')
    parser.add_argument('--quick', action='store_true',
                        help='small trees and coarse models (a smoke run, not the figures)')


def _warm_up() -> float:
    """Compile or load every preparation kernel once; return the seconds it took."""
    from dftc_ros.core.prepare import warm_up_kernels

    return warm_up_kernels('coarse') + warm_up_kernels('tree')


def _inputs(args):
    from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape, shared_mesh_folder
    from dftc_ros.core.mesh.shapes import SHAPES

    folder = shared_mesh_folder(args.meshes)
    wanted = set(args.models.split(',')) if args.models else None
    items = []
    if folder.is_dir():
        for name in MODELS:
            if (wanted is None or name in wanted) and (folder / f'{name}.obj').exists():
                items.append((name, lambda n=name: load_mesh(folder / f'{n}.obj'),
                              folder / f'{name}.sph'))
    for name in sorted(SHAPES):
        if wanted is None or f'shape-{name}' in wanted:
            items.append((f'shape-{name}', lambda n=name: load_shape(n), None))
    return items


def _toolkit_levels(dense, sph_path):
    from dftc_ros.core.spheretree.fit_error import evaluate_levels
    from dftc_ros.core.spheretree.sph_format import read_sph, sph_to_tree

    if sph_path is None or not sph_path.exists():
        return None
    tree = sph_to_tree(read_sph(sph_path))
    return evaluate_levels(dense.vertices, dense.faces, tree.rest_centers, tree.rest_radii,
                           tree.level_offsets, volume_cells=4)


def run(args) -> int:
    """Measure every mesh; write prepare.csv; return 0."""
    from dftc_ros.core.coarse.coarse import build_coarse_model, CoarseParams
    from dftc_ros.core.spheretree.build import build_sphere_tree_with_info, TreeParams
    from dftc_ros.core.spheretree.standalone import fit_report

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    compile_s = _warm_up()
    print(f'kernels compiled or loaded from the numba cache in {compile_s:.2f} s (once per '
          'process; not inside the stage times below)')
    rows = []
    params = TreeParams()
    coarse_params = CoarseParams()
    if args.quick:
        params = TreeParams(depth=2, surface_samples=2000, medial_samples=500,
                            adaptive_rounds=1, distance_grid_cells=48)
        coarse_params = CoarseParams(target_faces=200)
    for name, load, sph_path in _inputs(args):
        start = time.perf_counter()
        dense = load()
        dense_s = time.perf_counter() - start
        start = time.perf_counter()
        coarse = build_coarse_model(dense, coarse_params)
        coarse_s = time.perf_counter() - start
        start = time.perf_counter()
        cpu = time.process_time()
        tree, _ = build_sphere_tree_with_info(dense.vertices, dense.faces, coarse.vertices,
                                              params, source=name)
        tree_s = time.perf_counter() - start
        tree_cpu_s = time.process_time() - cpu
        fits = fit_report(dense, tree, params.budgets())
        leaf = fits[-1]
        rows.append({'mesh': name, 'faces': int(dense.faces.shape[0]), 'dense_s': dense_s,
                     'coarse_s': coarse_s, 'tree_s': tree_s, 'compile_s': compile_s,
                     'leaf_worst': leaf.worst, 'leaf_mean': leaf.mean,
                     'uncovered': leaf.uncovered})
        line = (f'{name:16s} {dense.faces.shape[0]:6d} faces: dense {dense_s:6.2f} s, coarse '
                f'{coarse_s:6.2f} s, tree {tree_s:6.2f} s ({tree_cpu_s:.2f} s CPU: '
                f'{tree_cpu_s / TARGET_TREE_S:.2f}x the {TARGET_TREE_S:g} s target); leaves '
                f'{leaf.spheres}: worst {leaf.worst:.1f}, mean {leaf.mean:.2f}, uncovered '
                f'{100 * leaf.uncovered:.4f} %')
        toolkit = _toolkit_levels(dense, sph_path)
        if toolkit is not None:
            line += (f'; toolkit ({toolkit[-1]["spheres"]} leaves) worst '
                     f'{toolkit[-1]["worst_error"]:.1f} '
                     f'({leaf.worst / toolkit[-1]["worst_error"]:.2f}x), mean '
                     f'{toolkit[-1]["mean_error"]:.2f}')
        print(line, flush=True)
        for fit in fits[1:-1]:
            text = (f'    level {fit.level}: {fit.spheres} spheres, worst {fit.worst:.1f}, mean '
                    f'{fit.mean:.2f}, uncovered {100 * fit.uncovered:.4f} %')
            if toolkit is not None and fit.level < len(toolkit):
                row = toolkit[fit.level]
                text += (f'; toolkit {row["spheres"]} spheres, worst {row["worst_error"]:.1f}, '
                         f'mean {row["mean_error"]:.2f}')
            print(text, flush=True)
    with open(out / 'prepare.csv', 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    print(f'wrote {out / "prepare.csv"} ({len(rows)} meshes; errors in toolkit units, model '
          'scaled to largest extent 2000)')
    return 0
