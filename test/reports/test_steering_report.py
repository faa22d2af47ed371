"""Smoke test of ``dftc report steering`` on a procedural blob (no shared meshes needed)."""

import argparse
import csv

from dftc_ros.core.mesh import shapes
from dftc_ros.reports import steering
import numpy as np
import trimesh


def test_report_on_a_blob(tmp_path):
    vertices, faces = shapes.blob(radius=0.05, subdivisions=3)
    path = tmp_path / 'blob.obj'
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    parser = argparse.ArgumentParser()
    steering.add_arguments(parser)
    args = parser.parse_args(['--out', str(tmp_path), '--mesh', str(path)])
    assert steering.run(args) == 0
    rows = list(csv.DictReader(open(tmp_path / 'steering.csv')))
    assert {r['deformation'] for r in rows} == {'bend', 'twist', 'squash', 'fem'}
    assert {r['method'] for r in rows} == {'rigid links', 'barycentric'}
    for row in rows:
        assert np.isfinite(float(row['roughness_deg']))
        if row['deformation'] != 'fem':
            assert 0.0 <= float(row['error_mean']) <= float(row['error_max']) < 0.2


def test_analytic_maps_are_smooth_and_not_rigid():
    rng = np.random.default_rng(0)
    points = rng.standard_normal((50, 3)) * 0.05
    for name, mapping in steering.analytic_maps(points).items():
        moved = mapping(points)
        assert np.all(np.isfinite(moved))
        distances = np.linalg.norm(points[:, None] - points[None], axis=2)
        moved_distances = np.linalg.norm(moved[:, None] - moved[None], axis=2)
        assert np.max(np.abs(moved_distances - distances)) > 1e-4, name
