"""``dftc bench repair --out DIR``: hole repair by our fan, trimesh and MeshFix, side by side.

The same broken meshes go to every repairer: the shared bunny / dragon (when the folder is
there) and the procedural blob, each (a) with small holes cut around a few surface points and
(b) with its base cut off (a scan's open bottom: a hole of a large perimeter). Repairers:

- ``dftc_ros``: what our loader does (:func:`dftc_ros.core.mesh.repair.fill_small_holes`: a
  centroid fan per small loop, MeshFix for large holes when installed);
- ``fan``: our fan patch alone, also on large holes (what it would give there; loops that
  are not simple stay open);
- ``trimesh``: ``trimesh.repair.fill_holes`` (needs networkx);
- ``meshfix``: ``pymeshfix.clean_from_arrays`` (the optional ``repair`` extra).

Per case and repairer: CPU milliseconds, boundary edges left, triangles added, whether our
validator then accepts the surface as a closed solid, the relative volume error against the
intact model, and the largest distance of the repaired surface's vertices from the intact
surface (toolkit units: model scaled to largest extent 2000). Writes ``repair.csv``.
"""

import csv
from pathlib import Path
import time

import numpy as np

DESCRIPTION = ('Hole repair of broken bunny / dragon / blob meshes by our fan, trimesh and '
               'MeshFix: closed?, volume error, patch deviation, time (repair.csv).')

COLUMNS = ['mesh', 'case', 'repairer', 'cpu_ms', 'boundary_edges', 'faces_added', 'accepted',
           'volume_error', 'deviation', 'note']
MODELS = ('bunny-5000', 'dragon-5000')


def add_arguments(parser) -> None:
    """Add the benchmark's options."""
    parser.add_argument('--out', required=True, help='output folder for repair.csv')
    parser.add_argument('--meshes', default=None,
                        help='folder of the shared NAME.obj models (default: $DFTC_MESH_DIR, '
                             'else ../shared/meshes beside the repository; skipped when absent)')
    parser.add_argument('--repeats', type=int, default=3,
                        help='timed repeats per repair (median reported; default 3)')


def cut_holes(vertices: np.ndarray, faces: np.ndarray, count: int = 5,
              radius: float = 0.03, seed: int = 0) -> np.ndarray:
    """Faces left after removing those within ``radius`` x extent of ``count`` vertices."""
    rng = np.random.default_rng(seed)
    extent = float(np.ptp(vertices, axis=0).max())
    centroids = vertices[faces].mean(axis=1)
    keep = np.ones(faces.shape[0], dtype=bool)
    for v in rng.choice(vertices.shape[0], count, replace=False):
        keep &= np.linalg.norm(centroids - vertices[v], axis=1) > radius * extent
    return faces[keep]


def cut_base(vertices: np.ndarray, faces: np.ndarray, fraction: float = 0.08,
             axis: int = 1) -> np.ndarray:
    """Faces left after removing those whose centroid lies in the lowest ``fraction``."""
    low = vertices[:, axis].min()
    extent = float(np.ptp(vertices, axis=0).max())
    return faces[vertices[faces].mean(axis=1)[:, axis] > low + fraction * extent]


def boundary_edge_count(faces: np.ndarray) -> int:
    """Edges used by exactly one triangle."""
    undirected = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(undirected, axis=0, return_counts=True)
    return int(np.sum(counts == 1))


def _repairers():
    from dftc_ros.core.errors import MeshError
    from dftc_ros.core.mesh import repair

    def ours(v, f):
        try:
            v2, f2, note = repair.fill_small_holes(v, f, 'bench')
        except MeshError as error:
            return None, None, f'refused: {error}'[:120]
        return v2, f2, note[:60]

    def fan(v, f):
        v2, f2, _ = repair.fill_small_holes(v, f, 'bench', limit=np.inf, use_meshfix=False)
        return v2, f2, ''

    def with_trimesh(v, f):
        import trimesh

        mesh = trimesh.Trimesh(v.copy(), f.copy(), process=False)
        try:
            trimesh.repair.fill_holes(mesh)
        except ImportError as error:
            return None, None, f'not run: {error}'
        return np.asarray(mesh.vertices), np.asarray(mesh.faces), ''

    def with_meshfix(v, f):
        if not repair.meshfix_available():
            return None, None, 'not run: pymeshfix not installed (pip install "dftc_ros[repair]")'
        v2, f2 = repair.meshfix_close(v, f)
        return v2, f2, ''

    return (('dftc_ros', ours), ('fan', fan), ('trimesh', with_trimesh),
            ('meshfix', with_meshfix))


def _judge(name, case, intact, v, f, broken_faces, repaired, cpu_ms):
    from dftc_ros.core.errors import MeshError
    from dftc_ros.core.mesh.mesh_io import face_components, signed_volume, validate_surface
    from dftc_ros.core.spheretree.mesh_query import build_mesh_query, signed_distance

    v2, f2, note = repaired
    row = {'mesh': name, 'case': case, 'cpu_ms': cpu_ms, 'note': note}
    if v2 is None:
        return dict(row, boundary_edges='', faces_added='', accepted='no', volume_error='',
                    deviation='')
    f2 = np.asarray(f2, dtype=np.int64)
    pieces = int(face_components(broken_faces, v.shape[0]).max()) + 1
    kept = int(face_components(f2, v2.shape[0]).max()) + 1
    if kept < pieces:
        row['note'] = (f'kept {kept} of {pieces} pieces ' + note).strip()
        note = row['note']
    row.update(boundary_edges=boundary_edge_count(f2),
               faces_added=int(f2.shape[0] - broken_faces.shape[0]))
    try:
        validate_surface(v2, f2, 'bench', check_extent=False)
        row['accepted'] = 'yes'
    except MeshError as error:
        row['accepted'] = 'no'
        row['note'] = (note + ' ' + str(error).split(': ', 1)[-1])[:120]
    volume = signed_volume(intact.vertices, intact.faces)
    row['volume_error'] = abs(signed_volume(v2, f2) - volume) / volume
    extent = float(np.ptp(intact.vertices, axis=0).max())
    q = build_mesh_query(intact.vertices, intact.faces)
    row['deviation'] = float(np.abs(signed_distance(q, v2)).max()) * 2000.0 / extent
    return row


def _cases(args):
    from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape, shared_mesh_folder

    folder = shared_mesh_folder(args.meshes)
    meshes = []
    if folder.is_dir():
        meshes += [(n, load_mesh(folder / f'{n}.obj')) for n in MODELS
                   if (folder / f'{n}.obj').exists()]
    meshes.append(('shape-blob', load_shape('blob')))
    for name, intact in meshes:
        for case, broken in (('small holes', cut_holes(intact.vertices, intact.faces)),
                             ('open base', cut_base(intact.vertices, intact.faces))):
            yield name, case, intact, broken


def run(args) -> int:
    """Repair every broken mesh with every repairer; write repair.csv; return 0."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    repairers = _repairers()
    for name, case, intact, broken in _cases(args):
        for label, repair in repairers:
            times = []
            for _ in range(max(1, args.repeats)):
                start = time.process_time()
                result = repair(intact.vertices, broken)
                times.append(1000.0 * (time.process_time() - start))
            row = _judge(name, case, intact, intact.vertices, broken, broken, result,
                         float(np.median(times)))
            row['repairer'] = label
            rows.append(row)
            dev = row['deviation']
            vol = row['volume_error']
            print(f'{name:12s} {case:12s} {label:9s} {row["cpu_ms"]:8.1f} ms  open edges '
                  f'{row["boundary_edges"]!s:>4}  accepted {row["accepted"]:3s}  volume error '
                  f'{vol if vol == "" else f"{100 * vol:.2f} %"}  deviation '
                  f'{dev if dev == "" else f"{dev:.1f}"}  {row["note"]}', flush=True)
    with open(out / 'repair.csv', 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    print(f'wrote {out / "repair.csv"} ({len(rows)} rows; deviation in toolkit units, model '
          'scaled to largest extent 2000; volume error relative to the intact model)')
    return 0
