"""``dftc report sphere-tree``: how tight our sphere trees are, and whether updates keep covering.

For every model (default: bunny-1500/5000 and dragon-1500/5000 from the shared folder; two
procedural shapes when it is absent) and every method -- our adaptive medial-axis builder
(``medial``), the two baselines (``octree``, ``kmeans``), the toolkit's own tree from
``NAME.sph`` (``toolkit``) and that tree made to cover the whole surface by our certification
(``toolkit-certified``), and ours once more with the toolkit's sphere count on every level
(``medial@toolkit-counts``) -- and every level: sphere count, worst / mean / best fit error in the
toolkit's units (model scaled so its largest extent is 2000) with the toolkit's 42 sphere
samples and with 642 (``*_642``: the peak between sparse samples is often missed), the volume
of the level's union outside the object, the fraction of the dense surface left uncovered at
rest, and the build time. Every evaluation is ours, for every tree.

Coverage under deformation: the coarse model is deformed by smooth analytic maps (bend,
twist, squash at growing amplitude) and by a FEM drop on the ground; the dense surface is
steered by rigid links; spheres are updated by the paper's heuristic (mean and affine
weights) and by the conservative variant. Per level: the largest fraction of dense surface
points outside every sphere, the worst distance outside (toolkit units) and the mean radius
growth.

Writes ``sphere_tree.csv``, ``coverage.csv``, ``sphere_tree.md``, a picture per model and
method (``tree-MODEL-METHOD.png``, one panel per level) and every tree as ``.sph``.
"""

import csv
import os
from pathlib import Path
import time

from dftc_ros.core.coarse.coarse import build_coarse_model, CoarseParams
from dftc_ros.core.coarse.steering import bind_rigid_links, steer_rigid_links
from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape, shared_mesh_folder
from dftc_ros.core.spheretree import sph_format
from dftc_ros.core.spheretree.build import build_sphere_tree_with_info, TreeParams
from dftc_ros.core.spheretree.cover import certify_cover
from dftc_ros.core.spheretree.coverage import coverage, sample_positions, surface_samples
from dftc_ros.core.spheretree.fit_error import evaluate_levels, toolkit_scale
from dftc_ros.core.spheretree.mesh_query import build_mesh_query
from dftc_ros.core.spheretree.update import (bind_conservative, bind_heuristic,
                                             update_conservative, update_heuristic)
import numpy as np

DESCRIPTION = 'Sphere trees: fit error per level against the toolkit, coverage after updates.'

MODELS = ('bunny-1500', 'bunny-5000', 'dragon-1500', 'dragon-5000')
FALLBACK_SHAPES = ('blob', 'torus')
METHODS = ('medial', 'octree', 'kmeans')
COLUMNS = ['model', 'method', 'level', 'spheres', 'worst_error', 'mean_error', 'best_error',
           'worst_error_642', 'mean_error_642', 'volume_outside_m3', 'volume_outside_ratio',
           'uncovered_fraction', 'build_s']
COVERAGE_COLUMNS = ['model', 'variant', 'deformation', 'level', 'spheres',
                    'outside_fraction', 'worst_outside', 'worst_outside_m', 'radius_growth']


def add_arguments(parser) -> None:
    parser.add_argument('--out', required=True, help='output folder')
    parser.add_argument('--meshes', default=None,
                        help='folder of NAME.obj / NAME.sph (default: $DFTC_MESH_DIR, else '
                             '../shared/meshes beside the repository; procedural shapes when '
                             'absent)')
    parser.add_argument('--models', default=None,
                        help='comma-separated model names (default: the four shared models)')
    parser.add_argument('--methods', default=','.join(METHODS),
                        help='comma-separated builders among medial, octree, kmeans')
    parser.add_argument('--quick', action='store_true',
                        help='small trees (depth 2, few samples): a smoke run in seconds')


def _level_slices(tree):
    return [(int(tree.level_offsets[k]), int(tree.level_offsets[k + 1]))
            for k in range(tree.depth + 1)]


def _uncovered(points, tree, radii=None):
    radii = tree.rest_radii if radii is None else radii
    return [coverage(points, tree.rest_centers[a:b], radii[a:b]).outside_fraction
            for a, b in _level_slices(tree)]


def _rows(model, method, tree, dense, q, points, build_s, radii=None):
    radii = tree.rest_radii if radii is None else radii
    sparse = evaluate_levels(dense.vertices, dense.faces, tree.rest_centers, radii,
                             tree.level_offsets, 1, 48, q)
    dense_eval = evaluate_levels(dense.vertices, dense.faces, tree.rest_centers, radii,
                                 tree.level_offsets, 3, 8, q)
    uncovered = _uncovered(points, tree, radii)
    rows = []
    for level, (a, b) in enumerate(zip(sparse, dense_eval)):
        rows.append({'model': model, 'method': method, 'level': level, 'spheres': a['spheres'],
                     'worst_error': a['worst_error'], 'mean_error': a['mean_error'],
                     'best_error': a['best_error'], 'worst_error_642': b['worst_error'],
                     'mean_error_642': b['mean_error'],
                     'volume_outside_m3': a['volume_outside_m3'],
                     'volume_outside_ratio': a['volume_outside_ratio'],
                     'uncovered_fraction': uncovered[level], 'build_s': build_s})
    return rows


def _evaluation_text(rows):
    """Our evaluation in the toolkit's trailer layout (for the .sph files we write)."""
    lines = ['Evaluation (dftc_ros, 42 samples per sphere, toolkit units) :']
    for row in rows:
        lines += [f'\tLevel {row["level"]}', f'\t\tNum\t: {row["spheres"]}',
                  f'\t\tWorst\t: {row["worst_error"]:.3f}', f'\t\tBest\t: {row["best_error"]:.3f}',
                  f'\t\tMean\t: {row["mean_error"]:.3f}']
    return '\n'.join(lines)


def draw_tree(path: Path, title: str, vertices: np.ndarray, tree, radii=None) -> None:
    """One panel per level: the surface's vertices and the spheres, projected on x-z."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    radii = tree.rest_radii if radii is None else radii
    levels = _level_slices(tree)
    fig, axes = plt.subplots(1, len(levels), figsize=(3.2 * len(levels), 3.4))
    axes = np.atleast_1d(axes)
    for level, (ax, (a, b)) in enumerate(zip(axes, levels)):
        circles = [Circle((c[0], c[2]), r) for c, r in zip(tree.rest_centers[a:b], radii[a:b])]
        ax.add_collection(PatchCollection(circles, facecolor=(0.85, 0.1, 0.1, 0.05),
                                          edgecolor=(0.7, 0.0, 0.0, 0.5), linewidth=0.4))
        ax.scatter(vertices[:, 0], vertices[:, 2], s=0.15, color='0.2', zorder=3)
        ax.set_title(f'level {level}: {b - a} spheres', fontsize=9)
        ax.set_aspect('equal')
        ax.autoscale_view()
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def deformations(coarse: np.ndarray, tets: np.ndarray, fem_frames: int):
    """Yield (name, coarse positions): analytic maps at 3 amplitudes, then a FEM drop."""
    from dftc_ros.reports.steering import analytic_maps

    for name, mapping in analytic_maps(coarse).items():
        target = mapping(coarse)
        for amount in (0.25, 0.5, 1.0):
            yield f'{name} {amount:g}', np.ascontiguousarray(coarse + amount * (target - coarse))
    if fem_frames <= 0:
        return
    from dftc_ros.core.physics.deformable import DeformableBody
    from dftc_ros.core.physics.ground import GroundPlane
    from dftc_ros.core.physics.material import Material

    lift = np.array([0.0, 0.0, coarse[:, 2].min() - 0.002])
    body = DeformableBody(coarse - lift, tets, Material(5e4, 0.3, 1000.0, damping_psi=2.0),
                          ground=GroundPlane(0.0, 2e4, 20.0),
                          velocities=np.tile([0.0, 0.0, -3.0], (len(coarse), 1)))
    steps = 120
    for step in range(1, steps + 1):
        body.step(5e-4)
        if step % max(1, steps // fem_frames) == 0:
            yield f'fem drop {step * 0.5:g} ms', np.ascontiguousarray(body.positions + lift)


def coverage_study(model, dense, coarse_model, tree, fem_frames=6):
    """Rows of coverage.csv for one model's tree (see the module docstring)."""
    coarse = np.ascontiguousarray(coarse_model.vertices, dtype=np.float64)
    links = bind_rigid_links(dense.vertices, coarse, coarse_model.surface_vertices,
                             source=dense.source)
    variants = {
        'heuristic (paper, mean)': (bind_heuristic(tree, coarse, 'mean'), update_heuristic),
        'heuristic (affine)': (bind_heuristic(tree, coarse, 'affine'), update_heuristic),
        'conservative': (bind_conservative(tree, dense.vertices, dense.faces, coarse,
                                           coarse_model.surface_vertices, links),
                         update_conservative),
    }
    samples = surface_samples(dense.vertices, dense.faces, 40000)
    scale = toolkit_scale(dense.vertices)
    s = tree.sphere_count
    centers, radii = np.empty((s, 3)), np.empty(s)
    rows = []
    for name, moved in deformations(coarse, np.asarray(coarse_model.tets), fem_frames):
        steered, _ = steer_rigid_links(links, moved)
        points = sample_positions(samples, steered, dense.faces)
        for variant, (binding, update) in variants.items():
            update(binding, moved, centers, radii)
            for level, (a, b) in enumerate(_level_slices(tree)):
                result = coverage(points, centers[a:b], radii[a:b])
                rows.append({'model': model, 'variant': variant, 'deformation': name,
                             'level': level, 'spheres': b - a,
                             'outside_fraction': result.outside_fraction,
                             'worst_outside': result.worst_outside * scale,
                             'worst_outside_m': result.worst_outside,
                             'radius_growth': float(np.mean(radii[a:b] / tree.rest_radii[a:b]))})
    return rows


def _load_models(args):
    folder = shared_mesh_folder(args.meshes)
    if args.models:
        names = [n.strip() for n in args.models.split(',') if n.strip()]
    elif folder.is_dir():
        names = list(MODELS)
    else:
        names = list(FALLBACK_SHAPES)
    models = []
    for name in names:
        path = folder / f'{name}.obj'
        if path.is_file():
            models.append((name, load_mesh(path), folder / f'{name}.sph'))
        else:
            models.append((name, load_shape(name), None))
    return models


def _fmt(value, digits=1):
    if isinstance(value, str):
        return value
    if value is None or not np.isfinite(value):
        return '-'
    return f'{value:.{digits}f}'


def _markdown(rows, coverage_rows, notes):
    lines = ['# Sphere trees: fit error and coverage', '']
    lines += notes + ['']
    leaf = {}
    for row in rows:
        depth = max(r['level'] for r in rows if r['model'] == row['model']
                    and r['method'] == row['method'])
        if row['level'] == depth:
            leaf[(row['model'], row['method'])] = row
    models = sorted({r['model'] for r in rows}, key=lambda m: [r['model'] for r in rows].index(m))
    lines += ['## Leaf level: ours against the toolkit', '',
              'Errors in toolkit units (largest model extent = 2000), our evaluator for every '
              'tree; 42 = the sphere samples of the toolkit, 642 = dense sphere samples. '
              '"uncovered" is the fraction of the dense surface outside every leaf at rest.',
              '',
              '| model | method | spheres | worst 42 | mean 42 | worst 642 | mean 642 | '
              'uncovered | build s |', '|---|---|---|---|---|---|---|---|---|']
    for model in models:
        for method in ('toolkit', 'toolkit-certified', 'medial@toolkit-counts', 'medial',
                       'octree', 'kmeans'):
            row = leaf.get((model, method))
            if row is None:
                continue
            lines.append(f'| {model} | {method} | {row["spheres"]} | '
                         f'{_fmt(row["worst_error"])} | {_fmt(row["mean_error"])} | '
                         f'{_fmt(row["worst_error_642"])} | {_fmt(row["mean_error_642"])} | '
                         f'{100 * row["uncovered_fraction"]:.2f} % | '
                         f'{_fmt(row["build_s"])} |')
    lines += ['', '## Every level', '',
              '| model | method | level | spheres | worst 42 | mean 42 | worst 642 | '
              'mean 642 | volume outside / object volume | uncovered |',
              '|---|---|---|---|---|---|---|---|---|---|']
    for row in rows:
        lines.append(f'| {row["model"]} | {row["method"]} | {row["level"]} | '
                     f'{row["spheres"]} | {_fmt(row["worst_error"])} | '
                     f'{_fmt(row["mean_error"])} | {_fmt(row["worst_error_642"])} | '
                     f'{_fmt(row["mean_error_642"])} | {_fmt(row["volume_outside_ratio"], 3)} '
                     f'| {100 * row["uncovered_fraction"]:.2f} % |')
    if coverage_rows:
        lines += ['', '## Coverage of the deformed dense surface', '',
                  'Over all deformations (analytic bend/twist/squash at 3 amplitudes and the '
                  'frames of a FEM drop): the largest fraction of dense surface points outside '
                  'every sphere of the level, the worst distance outside (toolkit units) and '
                  'the mean radius growth (updated / rest).', '',
                  '| model | variant | level | max outside fraction | worst outside | '
                  'mean radius growth |', '|---|---|---|---|---|---|']
        keys = []
        for row in coverage_rows:
            key = (row['model'], row['variant'], row['level'])
            if key not in keys:
                keys.append(key)
        for key in keys:
            group = [r for r in coverage_rows if (r['model'], r['variant'], r['level']) == key]
            lines.append(f'| {key[0]} | {key[1]} | {key[2]} | '
                         f'{max(r["outside_fraction"] for r in group):.4f} | '
                         f'{max(r["worst_outside"] for r in group):.1f} | '
                         f'{np.mean([r["radius_growth"] for r in group]):.3f} |')
    return '\n'.join(lines) + '\n'


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    methods = [m.strip() for m in args.methods.split(',') if m.strip()]
    params = TreeParams()
    if args.quick:
        params = TreeParams(depth=2, surface_samples=2500, medial_samples=600,
                            adaptive_rounds=1, distance_grid_cells=48, sphere_samples=1)
    rows, coverage_rows = [], []
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    notes = [f'Parameters: {params.cache_key()}.',
             f'Load average at the start: {load:.2f} (build times are wall clock, one core).',
             'Every level of our trees is certified to cover the whole dense surface '
             '(triangles subdivided until each piece lies in one sphere; remaining gaps '
             'closed by growing the sphere that needs least), so their "uncovered" is 0; '
             'the toolkit fitted its spheres to sample points only, and '
             '"toolkit-certified" is its tree after the same certification.']
    _warm_up(methods)
    for name, dense, sph_path in _load_models(args):
        coarse_model = build_coarse_model(dense, CoarseParams())
        q = build_mesh_query(dense.vertices, dense.faces, dense.source)
        points, _ = _dense_points(dense)
        medial_tree = None
        for method in methods:
            tree, info = build_sphere_tree_with_info(dense.vertices, dense.faces,
                                                     coarse_model.vertices, params, method,
                                                     dense.source)
            new = _rows(name, method, tree, dense, q, points, info['build_s'])
            rows += new
            sph_format.write_sph(out / f'{name}-{method}.sph', sph_format.tree_to_sph(
                tree, params.branching, _evaluation_text(new)))
            draw_tree(out / f'tree-{name}-{method}.png', f'{name}: {method}', dense.vertices,
                      tree)
            if method == 'medial':
                medial_tree = tree
            print(f'{name} {method}: {info["build_s"]:.1f} s, levels {info["level_spheres"]}',
                  flush=True)
        if sph_path is not None and sph_path.is_file():
            sph = sph_format.read_sph(sph_path)
            tree = sph_format.sph_to_tree(sph)
            counts = tuple(int(v) for v in np.diff(tree.level_offsets)[1:])
            if 'medial' in methods and tree.depth == params.depth:
                # ours again with the toolkit's sphere count on every level
                same = TreeParams(**{**params.cache_key(), 'level_spheres': counts})
                ours, info = build_sphere_tree_with_info(dense.vertices, dense.faces,
                                                         coarse_model.vertices, same, 'medial',
                                                         dense.source)
                new = _rows(name, 'medial@toolkit-counts', ours, dense, q, points,
                            info['build_s'])
                rows += new
                sph_format.write_sph(out / f'{name}-medial-toolkit-counts.sph',
                                     sph_format.tree_to_sph(ours, params.branching,
                                                            _evaluation_text(new)))
                print(f'{name} medial at the toolkit counts {counts}: {info["build_s"]:.1f} s',
                      flush=True)
            rows += _rows(name, 'toolkit', tree, dense, q, points, float('nan'))
            extent = float(np.ptp(dense.vertices, axis=0).max())
            certified = tree.rest_radii.copy()
            for a, b in _level_slices(tree):
                certified[a:b], _ = certify_cover(dense.vertices, dense.faces,
                                                  tree.rest_centers[a:b], tree.rest_radii[a:b],
                                                  params.certify_edge * extent)
            rows += _rows(name, 'toolkit-certified', tree, dense, q, points, float('nan'),
                          certified)
            draw_tree(out / f'tree-{name}-toolkit.png', f'{name}: toolkit', dense.vertices, tree)
        if medial_tree is not None:
            started = time.perf_counter()
            coverage_rows += coverage_study(name, dense, coarse_model, medial_tree,
                                            fem_frames=2 if args.quick else 6)
            print(f'{name} coverage study: {time.perf_counter() - started:.1f} s', flush=True)
    with open(out / 'sphere_tree.csv', 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    with open(out / 'coverage.csv', 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=COVERAGE_COLUMNS)
        writer.writeheader()
        writer.writerows(coverage_rows)
    text = _markdown(rows, coverage_rows, notes)
    (out / 'sphere_tree.md').write_text(text)
    print(text)
    return 0


def _warm_up(methods):
    """Compile every kernel on a tiny shape first, so no build time includes compilation."""
    small = load_shape('sphere', subdivisions=2)
    quick = TreeParams(depth=2, surface_samples=600, medial_samples=200, adaptive_rounds=1,
                       distance_grid_cells=32, sphere_samples=1)
    for method in methods:
        build_sphere_tree_with_info(small.vertices, small.faces, small.vertices, quick, method)


def _dense_points(dense):
    """Check points of the rest surface: 100k area samples (seeded) plus the vertices."""
    from dftc_ros.core.spheretree.sampling import sample_surface

    return sample_surface(dense.vertices, dense.faces, 100000, 1, seed=99)
