"""Real-looking broken inputs end to end: a bunny with holes, an open base, two shells.

The cut meshes come from the repair bench's cutters (:mod:`dftc_ros.bench.repair`), so the
bench measures the same defects the tests check.
"""

from dftc_ros.bench.repair import boundary_edge_count, cut_base, cut_holes
from dftc_ros.core.errors import DftcError
from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape, shared_mesh_folder
from dftc_ros.core.mesh.repair import load_for_tree
from dftc_ros.core.prepare import prepare_object, PreparedCache
from dftc_ros.core.scene import scene_from_mapping
from dftc_ros.core.spheretree.build import TreeParams
from dftc_ros.core.spheretree.coverage import coverage
from dftc_ros.core.spheretree.sampling import sample_surface
from dftc_ros.core.spheretree.standalone import build_standalone
import numpy as np
import pytest

QUICK_TREE = {'depth': 2, 'surface_samples': 2000, 'medial_samples': 500,
              'adaptive_rounds': 1, 'distance_grid_cells': 48}


def _write_obj(path, vertices, faces):
    lines = [f'v {x} {y} {z}' for x, y, z in vertices]
    lines += [f'f {a + 1} {b + 1} {c + 1}' for a, b, c in faces]
    path.write_text('\n'.join(lines) + '\n')


def test_cutters_open_the_surface():
    blob = load_shape('blob')
    holes = cut_holes(blob.vertices, blob.faces, count=3)
    base = cut_base(blob.vertices, blob.faces)
    assert holes.shape[0] < blob.faces.shape[0] and boundary_edge_count(holes) > 0
    assert base.shape[0] < blob.faces.shape[0] and boundary_edge_count(base) > 0
    assert boundary_edge_count(blob.faces) == 0


def test_an_open_base_scan_becomes_a_working_soft_object(tmp_path):
    """Dense mesh closed by MeshFix, lattice coarse model and a covering tree: a scene object."""
    pytest.importorskip('pymeshfix')
    blob = load_shape('blob')
    path = tmp_path / 'scan.obj'
    _write_obj(path, blob.vertices, cut_base(blob.vertices, blob.faces, 0.2, axis=2))
    raw = {'objects': [{'name': 'scan', 'mesh': str(path), 'coarse': {'target_faces': 200},
                        'sphere_tree': dict(QUICK_TREE)}]}
    spec = scene_from_mapping(raw).objects[0]
    prepared = prepare_object(spec, needs_tree=True, cache=PreparedCache(tmp_path / 'c'),
                              where='scene.yaml: objects[0]')
    assert any('MeshFix' in r for r in prepared.dense.repairs)
    assert prepared.coarse.tets.shape[0] > 0 and prepared.coarse.min_radius_ratio > 0.1
    tree = prepared.tree
    points, _ = sample_surface(prepared.dense.vertices, prepared.dense.faces, 20000, 1, seed=3)
    for level in range(tree.depth + 1):
        a, b = tree.level_offsets[level], tree.level_offsets[level + 1]
        gap = coverage(points, tree.rest_centers[a:b], tree.rest_radii[a:b])
        assert gap.outside_fraction == 0.0, level
    assert prepared.kernels_s >= 0.0


def test_two_shells_make_a_tree_but_not_one_scene_object(tmp_path):
    blob = load_shape('blob')
    width = np.ptp(blob.vertices[:, 0])
    v = np.concatenate([blob.vertices, blob.vertices + [2.5 * width, 0, 0]])
    f = np.concatenate([blob.faces, blob.faces + blob.vertices.shape[0]])
    path = tmp_path / 'pair.obj'
    _write_obj(path, v, f)
    dense = load_for_tree(path)
    result = build_standalone(dense, TreeParams(**QUICK_TREE))
    assert [fit.uncovered for fit in result.fits] == [0.0] * 3
    raw = {'objects': [{'name': 'pair', 'mesh': str(path), 'coarse': {'target_faces': 200}}]}
    spec = scene_from_mapping(raw).objects[0]
    with pytest.raises(DftcError) as info:
        prepare_object(spec, needs_tree=False, cache=PreparedCache(tmp_path / 'c'),
                       where='scene.yaml: objects[0]')
    text = str(info.value)
    assert 'objects[0] (pair)' in text and 'separate bodies' in text and 'split' in text


@pytest.mark.shared_meshes
@pytest.mark.skipif(not shared_mesh_folder(None).is_dir(), reason='shared models absent')
def test_the_bunny_with_holes_and_an_open_base_gets_a_covering_tree(tmp_path):
    pytest.importorskip('pymeshfix')
    bunny = load_mesh(shared_mesh_folder(None) / 'bunny-5000.obj')
    broken = cut_holes(bunny.vertices, cut_base(bunny.vertices, bunny.faces), count=4)
    path = tmp_path / 'scan.obj'
    _write_obj(path, bunny.vertices, broken)
    dense = load_for_tree(path)
    assert boundary_edge_count(dense.faces) == 0
    result = build_standalone(dense, TreeParams(**QUICK_TREE))
    assert [fit.uncovered for fit in result.fits] == [0.0] * 3
    assert result.fits[-1].worst < result.fits[1].worst
