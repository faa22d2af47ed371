"""Smoke test of ``dftc report sphere-tree`` on a procedural shape (no shared meshes needed)."""

import argparse
import csv

from dftc_ros.core.spheretree import sph_format
from dftc_ros.reports import sphere_tree


def test_report_on_a_procedural_shape(tmp_path):
    parser = argparse.ArgumentParser()
    sphere_tree.add_arguments(parser)
    args = parser.parse_args(['--out', str(tmp_path), '--models', 'capsule', '--quick',
                              '--methods', 'medial,octree', '--meshes', str(tmp_path)])
    assert sphere_tree.run(args) == 0
    rows = list(csv.DictReader(open(tmp_path / 'sphere_tree.csv')))
    assert {r['method'] for r in rows} == {'medial', 'octree'}
    for column in ('model', 'method', 'level', 'spheres', 'worst_error', 'mean_error',
                   'build_s', 'volume_outside_m3'):
        assert column in rows[0]
    for row in rows:
        assert float(row['uncovered_fraction']) == 0.0   # certified trees cover everything
        assert float(row['worst_error']) >= float(row['mean_error']) >= 0.0
    coverage = list(csv.DictReader(open(tmp_path / 'coverage.csv')))
    conservative = [r for r in coverage if r['variant'] == 'conservative']
    assert conservative and all(float(r['outside_fraction']) == 0.0 for r in conservative)
    for method in ('medial', 'octree'):
        tree = sph_format.sph_to_tree(sph_format.read_sph(tmp_path / f'capsule-{method}.sph'))
        assert tree.depth == 2
        assert (tmp_path / f'tree-capsule-{method}.png').stat().st_size > 1000
    assert 'Leaf level' in (tmp_path / 'sphere_tree.md').read_text()
