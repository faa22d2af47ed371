"""``dftc tree`` and ``dftc prepare --all-trees``: trees of meshes in their own units."""

from dftc_ros.cli import main
from dftc_ros.core.mesh.repair import load_for_tree
from dftc_ros.core.mesh.shapes import make_shape
from dftc_ros.core.spheretree.build import TreeParams
from dftc_ros.core.spheretree.sph_format import read_sph, sph_to_tree
from dftc_ros.core.spheretree.standalone import build_standalone
import numpy as np
import pytest
import yaml

SMALL = TreeParams(depth=2, surface_samples=3000, medial_samples=600, adaptive_rounds=1,
                   distance_grid_cells=48)


def _write_obj(path, vertices, faces):
    lines = [f'v {x} {y} {z}' for x, y, z in vertices]
    lines += [f'f {a + 1} {b + 1} {c + 1}' for a, b, c in faces]
    path.write_text('\n'.join(lines) + '\n')


@pytest.fixture(scope='module')
def big_blob(tmp_path_factory):
    """Write a blob 2000 units across, far from the origin (a toolkit-style model)."""
    v, f = make_shape('blob')
    v = v / np.ptp(v, axis=0).max() * 2000.0 + [5000.0, -300.0, 40.0]
    path = tmp_path_factory.mktemp('tree') / 'blob2000.obj'
    _write_obj(path, v, f)
    return path, v


def test_tree_is_in_the_mesh_units_and_uses_the_budget(big_blob):
    path, v = big_blob
    result = build_standalone(load_for_tree(path), SMALL)
    tree = result.tree
    # in the file's coordinates: the root sits on the model and spans ~ its size
    assert np.linalg.norm(tree.rest_centers[0] - v.mean(axis=0)) < 500.0
    assert 800.0 < tree.rest_radii[0] < 2000.0
    fits = result.fits
    assert [fit.level for fit in fits] == [0, 1, 2]
    assert all(fit.uncovered == 0.0 for fit in fits)
    assert fits[2].spheres == SMALL.budgets()[1]          # the whole budget is used
    assert fits[2].worst < fits[1].worst < fits[0].worst  # in toolkit units (2000 extent)
    assert result.compile_s >= 0.0 and result.build_s > 0.0


def test_dftc_tree_writes_a_toolkit_sph_with_the_report(big_blob, tmp_path, capsys):
    path, _ = big_blob
    out = tmp_path / 'blob.sph'
    assert main(['tree', str(path), '--out', str(out), '--depth', '1', '--branching', '4',
                 '--quiet']) == 0
    printed = capsys.readouterr().out
    assert 'worst (2000)' in printed and 'uncovered' in printed and 'kernels' in printed
    sph = read_sph(out)
    assert (sph.levels, sph.branch) == (2, 4)
    assert 'Evaluation (dftc_ros' in sph.trailer
    tree = sph_to_tree(sph)
    assert tree.sphere_count == 1 + 4
    assert tree.rest_radii[0] > 500.0        # file units, not metres


def test_dftc_tree_refuses_bad_options_with_their_names(big_blob, tmp_path, capsys):
    path, _ = big_blob
    assert main(['tree', str(path), '--out', str(tmp_path / 'x.txt')]) == 2
    assert '.sph' in capsys.readouterr().err
    assert main(['tree', str(path), '--out', str(tmp_path / 'x.sph'), '--depth', '9']) == 2
    assert '--depth' in capsys.readouterr().err


def test_prepare_builds_trees_outside_collision_pairs_when_asked(tmp_path, capsys):
    tree = {'depth': 1, 'surface_samples': 600, 'medial_samples': 200, 'adaptive_rounds': 0,
            'distance_grid_cells': 32}
    scene = {'name': 'lonely', 'objects': [
        {'name': 'alone', 'shape': {'type': 'sphere'}, 'kind': 'static',
         'sphere_tree': tree},
        {'name': 'keeper', 'shape': {'type': 'sphere'}, 'kind': 'static',
         'pose': {'position': [1.0, 0, 0]}, 'sphere_tree': dict(tree, build='always')}]}
    path = tmp_path / 'lonely.yaml'
    path.write_text(yaml.safe_dump(scene))
    cache = ['--cache-dir', str(tmp_path / 'cache')]
    assert main(['prepare', str(path)] + cache) == 0
    table = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in table.splitlines()
            if line.startswith(('alone', 'keeper'))}
    assert rows['alone'][7] == '-' and rows['keeper'][7] != '-'
    assert 'sphere_tree.build: always' in table
    assert 's compiling or loading the numba kernels (once per process' in table
    assert main(['prepare', str(path), '--all-trees'] + cache) == 0
    table = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in table.splitlines()
            if line.startswith(('alone', 'keeper'))}
    assert rows['alone'][7] != '-'
