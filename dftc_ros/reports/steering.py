"""``dftc report steering``: rigid links (paper Eq. 1-10) against barycentric embedding.

Both steer the same dense mesh from the same coarse model under the same deformations of the
coarse vertices:

* ``bend``, ``twist``, ``squash`` -- smooth analytic maps applied to the coarse vertices,
  so the exact dense answer is the same map applied to the dense vertices;
* ``fem`` -- the coarse model simulated (DeformableBody, RK4) hitting the ground at 3 m/s,
  taken at its largest compression; no exact dense answer exists, the two are compared with
  each other.

Per method and deformation: surface error against the exact map (mean, 95th percentile and
maximum, as a fraction of the object's extent), roughness (mean change of the dihedral angle
between neighbouring dense faces beyond the exact map's, degrees; for ``fem`` the mean
dihedral change from rest), and the steering time (median). Writes ``DIR/steering.csv`` and
``DIR/steering.md``. The dense mesh is the shared bunny-5000 (``--mesh``) when present, else
a procedural blob, so the report runs without the shared folder.
"""

import csv
from pathlib import Path

from dftc_ros.bench.timing import median_time
from dftc_ros.core.coarse.coarse import build_coarse_model, CoarseParams
from dftc_ros.core.coarse.steering import (bind_barycentric, bind_rigid_links, steer_barycentric,
                                           steer_dense)
from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape, shared_mesh_folder
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.ground import GroundPlane
from dftc_ros.core.physics.material import Material
import numpy as np

DESCRIPTION = 'Dense steering: rigid links against barycentric embedding (error, smoothness).'

COLUMNS = ['deformation', 'method', 'error_mean', 'error_p95', 'error_max',
           'roughness_deg', 'steer_ms', 'dense_vertices', 'coarse_vertices']


def add_arguments(parser) -> None:
    parser.add_argument('--out', required=True, help='output folder')
    parser.add_argument('--mesh', default=None,
                        help='dense mesh file (default: $DFTC_MESH_DIR/bunny-5000.obj or '
                             '../shared/meshes/bunny-5000.obj, else a procedural blob)')


def _default_mesh():
    path = shared_mesh_folder() / 'bunny-5000.obj'
    if path.is_file():
        return load_mesh(path)
    return load_shape('blob', radius=0.08, subdivisions=5)


def analytic_maps(rest: np.ndarray):
    """Return {name: map} of smooth deformations scaled to the object (rest (N, 3), m)."""
    centre = rest.mean(axis=0)
    extent = float(np.ptp(rest, axis=0).max())

    def bend(p):
        q = p - centre
        curvature = 1.0 / (1.5 * extent)
        angle = curvature * q[:, 0]
        radius = 1.0 / curvature + q[:, 2]
        return centre + np.column_stack([radius * np.sin(angle), q[:, 1],
                                         radius * np.cos(angle) - 1.0 / curvature])

    def twist(p):
        q = p - centre
        angle = 0.5 * np.pi * q[:, 2] / extent
        return centre + np.column_stack([q[:, 0] * np.cos(angle) - q[:, 1] * np.sin(angle),
                                         q[:, 0] * np.sin(angle) + q[:, 1] * np.cos(angle),
                                         q[:, 2]])

    def squash(p):
        q = p - centre
        bulge = 1.0 + 0.3 * np.exp(-(q[:, 2] / (0.3 * extent)) ** 2)
        side = bulge / np.sqrt(0.6)
        return centre + np.column_stack([q[:, 0] * side, q[:, 1] * side, 0.6 * q[:, 2]])

    return {'bend': bend, 'twist': twist, 'squash': squash}


def dihedral_angles(vertices: np.ndarray, faces: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Angles (rad) between the normals of face pairs ((P, 2) face indices)."""
    corners = vertices[faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    cosines = np.einsum('ij,ij->i', normals[pairs[:, 0]], normals[pairs[:, 1]])
    return np.arccos(np.clip(cosines, -1.0, 1.0))


def face_pairs(faces: np.ndarray) -> np.ndarray:
    """(P, 2) indices of faces sharing an edge."""
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    owner = np.repeat(np.arange(len(faces)), 3)
    order = np.lexsort(edges.T[::-1])
    edges, owner = edges[order], owner[order]
    same = np.all(edges[1:] == edges[:-1], axis=1)
    return np.column_stack([owner[:-1][same], owner[1:][same]])


def fem_snapshot(coarse_vertices, tets):
    """Coarse positions of the model at its largest compression after a 3 m/s ground hit."""
    rest = coarse_vertices - np.array([0.0, 0.0, coarse_vertices[:, 2].min() - 0.002])
    material = Material(5e4, 0.3, 1000.0, damping_psi=2.0)
    body = DeformableBody(rest, tets, material, ground=GroundPlane(0.0, 2e4, 20.0),
                          velocities=np.tile([0.0, 0.0, -3.0], (len(rest), 1)))
    height = np.ptp(rest[:, 2])
    best, best_positions = np.inf, body.positions.copy()
    for _ in range(120):
        body.step(5e-4)
        now = np.ptp(body.positions[:, 2]) / height
        if now < best:
            best, best_positions = now, body.positions.copy()
    return rest, best_positions


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    dense = load_mesh(args.mesh) if args.mesh else _default_mesh()
    model = build_coarse_model(dense, CoarseParams())
    coarse = np.asarray(model.vertices, dtype=np.float64)
    tets = np.asarray(model.tets)
    vertices = dense.vertices
    extent = float(np.ptp(vertices, axis=0).max())
    links = bind_rigid_links(vertices, coarse, model.surface_vertices, source=dense.source)
    embedding = bind_barycentric(vertices, coarse, tets, source=dense.source)
    pairs = face_pairs(dense.faces)
    rest_angles = dihedral_angles(vertices, dense.faces, pairs)
    buffer = np.empty_like(vertices)
    methods = {'rigid links': lambda c: (steer_dense(links, c, buffer), buffer.copy())[1],
               'barycentric': lambda c: (steer_barycentric(embedding, c, buffer),
                                         buffer.copy())[1]}
    rows = []
    for name, mapping in analytic_maps(vertices).items():
        moved = np.ascontiguousarray(mapping(coarse))
        exact = mapping(vertices)
        exact_angles = dihedral_angles(exact, dense.faces, pairs)
        for method, steer in methods.items():
            steered = steer(moved)
            error = np.linalg.norm(steered - exact, axis=1) / extent
            angles = dihedral_angles(steered, dense.faces, pairs)
            rows.append({'deformation': name, 'method': method, 'error_mean': error.mean(),
                         'error_p95': np.percentile(error, 95), 'error_max': error.max(),
                         'roughness_deg': np.degrees(np.mean(np.abs(angles - exact_angles))),
                         'steer_ms': median_time(lambda: steer(moved), 30) * 1e3})
    rest, snapshot = fem_snapshot(coarse, tets)
    shift = rest[0] - coarse[0]
    results = {}
    for method, steer in methods.items():
        steered = steer(np.ascontiguousarray(snapshot - shift))
        results[method] = steered
        angles = dihedral_angles(steered, dense.faces, pairs)
        rows.append({'deformation': 'fem', 'method': method, 'error_mean': np.nan,
                     'error_p95': np.nan, 'error_max': np.nan,
                     'roughness_deg': np.degrees(np.mean(np.abs(angles - rest_angles))),
                     'steer_ms': np.nan})
    between = np.linalg.norm(results['rigid links'] - results['barycentric'], axis=1) / extent
    for row in rows:
        row['dense_vertices'] = len(vertices)
        row['coarse_vertices'] = len(coarse)
    with open(out / 'steering.csv', 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow(row)
    lines = ['# Dense steering: rigid links against barycentric embedding', '',
             f'Dense mesh {dense.source}: {len(vertices)} vertices, extent {extent:.3f} m; '
             f'coarse model {len(coarse)} vertices ({len(model.surface_vertices)} on the '
             f'surface), {len(tets)} tets. {int(np.sum(links.choice_rank > 0))} dense '
             'vertices had a degenerate closest triple and were bound to another; '
             f'{100 * embedding.inside.mean():.1f} % of the dense vertices lie inside a '
             'coarse tet (the rest extrapolate from the least-outside tet).', '',
             'Errors are distances to the exactly mapped dense vertices divided by the '
             'extent; roughness is the mean change of the angle between neighbouring dense '
             'faces beyond the exact map (for fem: from rest).', '',
             '| deformation | method | error mean | error p95 | error max | roughness deg '
             '| steer ms |', '|---|---|---|---|---|---|---|']
    for row in rows:
        lines.append('| ' + ' | '.join([row['deformation'], row['method']] + [
            '-' if not np.isfinite(row[k]) else f'{row[k]:.3g}'
            for k in ('error_mean', 'error_p95', 'error_max', 'roughness_deg', 'steer_ms')])
            + ' |')
    lines += ['', f'fem snapshot: the two methods differ by {between.mean():.3g} of the extent '
              f'on average ({np.percentile(between, 95):.3g} at the 95th percentile).', '']
    (out / 'steering.md').write_text('\n'.join(lines))
    print('\n'.join(lines))
    return 0
