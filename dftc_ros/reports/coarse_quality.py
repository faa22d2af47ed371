"""``dftc report coarse-quality``: lattice against TetGen coarse models (size, slivers, step).

For every procedural shape at its default size, two thin-featured shapes (a 1 mm plate, a
torus with a 2 mm tube) and the shared bunny-5000 and dragon-5000 (scaled to 0.2 m, as in the
bunny_dragon scene) when present, builds the coarse model with each method at default
settings and reports vertices, tets, worst radius ratio, the predicted stable explicit step
(RK4, DeformableBody's prediction at rest, E = 50 kPa, rho = 1000 kg/m^3) and its ratio to
a regular cube lattice of the same volume and vertex count (issue 9 target: >= 0.5), the
model's volume over the dense volume, and the build time. A TetGen model that fails the tet
check is listed with its defect (``coarse.method: tetgen`` then falls back to the lattice).
Writes ``DIR/coarse_quality.csv`` and ``DIR/coarse_quality.md``.
"""

import csv
from pathlib import Path
import time

from dftc_ros.core.coarse.coarse import (build_lattice, build_tetgen, CoarseParams,
                                         tet_signed_volumes)
from dftc_ros.core.coarse.quality import quality_row
from dftc_ros.core.errors import PreparationError
from dftc_ros.core.mesh import shapes
from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape, shared_mesh_folder

DESCRIPTION = 'Coarse models: lattice against TetGen (vertices, tets, radius ratio, step).'

COLUMNS = ['object', 'method', 'coarse_vertices', 'tets', 'min_radius_ratio', 'stable_step_s',
           'regular_step_s', 'step_ratio', 'volume_ratio', 'build_s', 'defect']

THIN = {'thin_plate': ('box', {'extents': (0.1, 0.1, 0.001), 'resolution': 0.01}),
        'thin_torus': ('torus', {'major_radius': 0.05, 'minor_radius': 0.002,
                                 'major_sections': 64, 'minor_sections': 12})}


def add_arguments(parser) -> None:
    parser.add_argument('--out', required=True, help='output folder')
    parser.add_argument('--meshes', default=None,
                        help='folder holding bunny-5000.obj and dragon-5000.obj (default: '
                             '$DFTC_MESH_DIR or ../shared/meshes; skipped when absent)')


def objects(meshes=None):
    """Yield (name, DenseMesh) of every object of the report."""
    for kind in sorted(shapes.SHAPES):
        yield kind, load_shape(kind)
    for name, (kind, params) in THIN.items():
        yield name, load_shape(kind, **params)
    folder = shared_mesh_folder(meshes)
    for name, scale in (('bunny-5000', 1.0), ('dragon-5000', 0.2)):
        if (folder / f'{name}.obj').is_file():
            yield name, load_mesh(folder / f'{name}.obj', scale=scale)


def measure(name, dense, method):
    """Return one report row (dict of COLUMNS) of ``dense`` built with ``method``."""
    start = time.perf_counter()
    build = build_lattice if method == 'lattice' else build_tetgen
    try:
        model = build(dense, CoarseParams(method=method))
    except PreparationError as error:
        row = dict.fromkeys(COLUMNS, '')
        row.update(object=name, method=method, build_s=f'{time.perf_counter() - start:.2f}',
                   defect=f'{error.stage}: {error.defect}')
        return row
    seconds = time.perf_counter() - start
    figures = quality_row(model)
    volume = float(tet_signed_volumes(model.vertices, model.tets).sum())
    ratio = figures['min_radius_ratio']
    return {'object': name, 'method': method, 'coarse_vertices': figures['coarse_vertices'],
            'tets': figures['tets'],
            'min_radius_ratio': f'{ratio:.3f}' if ratio >= 0.01 else f'{ratio:.1e}',
            'stable_step_s': f'{figures["stable_step"]:.3e}',
            'regular_step_s': f'{figures["regular_step"]:.3e}',
            'step_ratio': f'{figures["step_ratio"]:.3f}',
            'volume_ratio': f'{volume / dense.volume():.3f}', 'build_s': f'{seconds:.2f}',
            'defect': ''}


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, dense in objects(args.meshes):
        for method in ('lattice', 'tetgen'):
            row = measure(name, dense, method)
            rows.append(row)
            print('  '.join(f'{k}={row[k]}' for k in COLUMNS if row[k] != ''), flush=True)
    with open(out / 'coarse_quality.csv', 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    lines = ['# Coarse models: lattice against TetGen', '',
             'Default settings (`coarse: {}`), RK4 stable step predicted at rest '
             '(E = 50 kPa, rho = 1000 kg/m^3); step_ratio = model step / step of a regular '
             'cube lattice of the same volume and vertex count (target >= 0.5).', '',
             '| ' + ' | '.join(COLUMNS) + ' |', '|' + '---|' * len(COLUMNS)]
    lines += ['| ' + ' | '.join(str(row[k]) for k in COLUMNS) + ' |' for row in rows]
    (out / 'coarse_quality.md').write_text('\n'.join(lines) + '\n')
    worst = [row for row in rows if row['method'] == 'lattice' and row['step_ratio'] != '']
    print(f'lattice: worst radius ratio {min(float(r["min_radius_ratio"]) for r in worst):.3f},'
          f' worst step ratio {min(float(r["step_ratio"]) for r in worst):.3f}; wrote '
          f'{out / "coarse_quality.csv"} and {out / "coarse_quality.md"}')
    return 0
